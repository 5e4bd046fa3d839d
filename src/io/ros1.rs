//! ROS1 `.bag` files (format 2.0) through the `rosbag` crate.

use std::collections::{BTreeSet, HashMap};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use rosbag::{ChunkRecord, IndexRecord, MessageRecord, RosBag};

use super::{Channel, Encoding, IoError, RawMessage, ReadReport};

pub(crate) const MAGIC: &[u8] = b"#ROSBAG V2.0\n";

pub(crate) struct Ros1Bag {
    path: PathBuf,
    bag: RosBag,
    channels: HashMap<u32, Channel>,
    counts: HashMap<u32, u64>,
}

/// `index_pos` from the bag header record, read here because `rosbag` slices the file with it
/// unchecked: a bag whose recording was cut short has 0 there, or an offset past its end.
fn index_pos(data: &[u8]) -> Option<u64> {
    let rest = data.strip_prefix(MAGIC)?;
    let header_len = u32::from_le_bytes(rest.get(..4)?.try_into().ok()?) as usize;
    let mut header = rest.get(4..4 + header_len)?;
    while header.len() >= 4 {
        let n = u32::from_le_bytes(header[..4].try_into().ok()?) as usize;
        let field = header.get(4..4 + n)?;
        if let Some(value) = field.strip_prefix(b"index_pos=") {
            return Some(u64::from_le_bytes(value.try_into().ok()?));
        }
        header = &header[4 + n..];
    }
    None
}

impl Ros1Bag {
    pub fn open(path: &Path) -> Result<Ros1Bag, IoError> {
        let corrupt = |message: String| IoError::Corrupt { path: path.to_path_buf(), message };
        let open = |source| IoError::Open { path: path.to_path_buf(), source };
        let mut head = Vec::with_capacity(4096);
        let file = std::fs::File::open(path).map_err(open)?;
        let len = file.metadata().map_err(open)?.len();
        std::io::Read::read_to_end(&mut std::io::Read::take(file, 4096), &mut head).map_err(open)?;
        match index_pos(&head) {
            Some(pos) if pos > MAGIC.len() as u64 && pos < len => {}
            Some(pos) => return Err(corrupt(format!("ROS1 bag not indexed (index at byte {pos} of {len}): the recording was cut short; run `rosbag reindex` on it"))),
            None => return Err(corrupt("ROS1 bag header unreadable".into())),
        }
        let bag = RosBag::new(path).map_err(open)?;
        let mut channels = HashMap::new();
        let mut counts: HashMap<u32, u64> = HashMap::new();
        for record in bag.index_records() {
            match record.map_err(|e| corrupt(format!("index section: {e}")))? {
                IndexRecord::Connection(c) => {
                    channels.insert(c.id, Channel { topic: c.topic.to_string(), schema: c.tp.to_string(), encoding: Encoding::Ros1 });
                }
                IndexRecord::ChunkInfo(info) => {
                    for entry in info.entries() {
                        *counts.entry(entry.conn_id).or_default() += entry.count as u64;
                    }
                }
                IndexRecord::IndexData(_) => {}
            }
        }
        Ok(Ros1Bag { path: path.to_path_buf(), bag, channels, counts })
    }

    pub fn channels(&self) -> Vec<(Channel, Option<u64>)> {
        super::channels_in_order(&self.channels, |id| Some(self.counts.get(&id).copied().unwrap_or(0)))
    }

    /// Visits the messages of `topics` chunk by chunk, each chunk in time order (a recorder
    /// writes chunks in arrival order; the campaign reader reports any step back in time).
    pub fn read(&self, topics: Option<&BTreeSet<String>>, visit: &mut dyn FnMut(RawMessage<'_>) -> ControlFlow<()>) -> Result<ReadReport, IoError> {
        let mut report = ReadReport::default();
        let stop = |report: &mut ReadReport, e: rosbag::Error| {
            report.warnings.push(format!("{}: stopped after {} messages: {e}; the messages before it are kept", self.path.display(), report.messages));
        };
        for record in self.bag.chunk_records() {
            let chunk = match record {
                Ok(ChunkRecord::Chunk(chunk)) => chunk,
                Ok(ChunkRecord::IndexData(_)) => continue,
                Err(e) => {
                    stop(&mut report, e);
                    break;
                }
            };
            let mut messages = Vec::new();
            for m in chunk.messages() {
                match m {
                    Ok(MessageRecord::MessageData(m)) => messages.push(m),
                    Ok(MessageRecord::Connection(_)) => {}
                    Err(e) => {
                        stop(&mut report, e);
                        break;
                    }
                }
            }
            messages.sort_by_key(|m| m.time);
            for m in messages {
                let Some(channel) = self.channels.get(&m.conn_id) else { continue };
                if topics.is_some_and(|t| !t.contains(&channel.topic)) {
                    continue;
                }
                report.messages += 1;
                if visit(RawMessage { channel, log_time: m.time, data: m.data }).is_break() {
                    return Ok(report);
                }
            }
        }
        Ok(report)
    }
}
