//! ROS1 `.bag` files (format 2.0), read as a stream, one chunk in memory at a time.
//!
//! Read here rather than through the `rosbag` crate: it maps the whole file and every page it
//! reads stays resident (a map of a 1 GB bag peaked at 1.1 GB), trusts a chunk's stated size as an
//! allocation, and has no reader over `io::Read`. The format is small: after the magic line,
//! records of a header (`name=value` fields, `op` among them) and a data block, each prefixed by
//! its u32 length. Messages and their connections live in (optionally compressed) chunks; the
//! index section at `index_pos` lists every connection and, per chunk, the message count of each.
//!
//! A bag without a usable index (a recording cut short, before `rosbag reindex`) is scanned from
//! the start instead, and every message before the damage is kept.

use std::collections::{BTreeSet, HashMap};
use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use super::{Channel, Encoding, IoError, RawMessage, ReadReport};

pub(crate) const MAGIC: &[u8] = b"#ROSBAG V2.0\n";

const OP_MESSAGE_DATA: u8 = 0x02;
const OP_BAG_HEADER: u8 = 0x03;
const OP_CHUNK: u8 = 0x05;
const OP_CHUNK_INFO: u8 = 0x06;
const OP_CONNECTION: u8 = 0x07;
/// Record headers are a few short fields; a connection's message definition is in its data.
const MAX_HEADER_BYTES: u32 = 1 << 20;

/// A record's header fields, borrowed from its bytes.
struct Fields<'a>(Vec<(&'a [u8], &'a [u8])>);

impl<'a> Fields<'a> {
    /// Splits `len name=value` fields; a field without `=` or running past the end is damage.
    fn parse(mut bytes: &'a [u8]) -> Result<Fields<'a>, String> {
        let mut fields = Vec::new();
        while !bytes.is_empty() {
            let (len, rest) = split_u32(bytes).ok_or("header field length truncated")?;
            let field = rest
                .get(..len as usize)
                .ok_or("header field runs past its header")?;
            let eq = field
                .iter()
                .position(|&b| b == b'=')
                .ok_or("header field without '='")?;
            fields.push((&field[..eq], &field[eq + 1..]));
            bytes = &rest[len as usize..];
        }
        Ok(Fields(fields))
    }

    fn get(&self, name: &str) -> Option<&'a [u8]> {
        self.0
            .iter()
            .find(|(n, _)| *n == name.as_bytes())
            .map(|(_, v)| *v)
    }

    fn op(&self) -> Result<u8, String> {
        match self.get("op") {
            Some([op]) => Ok(*op),
            _ => Err("record without an op field".into()),
        }
    }

    fn u32(&self, name: &str) -> Result<u32, String> {
        let v = self
            .get(name)
            .ok_or_else(|| format!("record without {name}"))?;
        Ok(u32::from_le_bytes(v.try_into().map_err(|_| {
            format!("{name} is {} bytes, not 4", v.len())
        })?))
    }

    fn u64(&self, name: &str) -> Result<u64, String> {
        let v = self
            .get(name)
            .ok_or_else(|| format!("record without {name}"))?;
        Ok(u64::from_le_bytes(v.try_into().map_err(|_| {
            format!("{name} is {} bytes, not 8", v.len())
        })?))
    }

    /// A ROS time (u32 seconds, u32 nanoseconds) in nanoseconds.
    fn time(&self, name: &str) -> Result<u64, String> {
        let t = self.u64(name)?;
        Ok((t & 0xffff_ffff) * 1_000_000_000 + (t >> 32))
    }

    fn text(&self, name: &str) -> Result<String, String> {
        let v = self
            .get(name)
            .ok_or_else(|| format!("record without {name}"))?;
        String::from_utf8(v.to_vec()).map_err(|_| format!("{name} is not UTF-8"))
    }
}

fn split_u32(bytes: &[u8]) -> Option<(u32, &[u8])> {
    let (len, rest) = bytes.split_first_chunk::<4>()?;
    Some((u32::from_le_bytes(*len), rest))
}

/// The records of a decompressed chunk: `(header, data)` pairs, bounds checked.
fn records_in(mut chunk: &[u8]) -> impl Iterator<Item = Result<(Fields<'_>, &[u8]), String>> {
    std::iter::from_fn(move || {
        if chunk.is_empty() {
            return None;
        }
        let record = (|| {
            let (header_len, rest) = split_u32(chunk).ok_or("record truncated")?;
            let header = rest
                .get(..header_len as usize)
                .ok_or("record header runs past the chunk")?;
            let (data_len, rest) = split_u32(&rest[header.len()..]).ok_or("record truncated")?;
            let data = rest
                .get(..data_len as usize)
                .ok_or("record data runs past the chunk")?;
            chunk = &rest[data.len()..];
            Ok((Fields::parse(header)?, data))
        })();
        if record.is_err() {
            chunk = &[];
        }
        Some(record)
    })
}

/// The connection record's topic and message type (its data is the connection header).
fn channel_of(header: &Fields<'_>, data: &[u8]) -> Result<(u32, Channel), String> {
    let connection = Fields::parse(data)?;
    Ok((
        header.u32("conn")?,
        Channel {
            topic: header.text("topic")?,
            schema: connection.text("type")?,
            encoding: Encoding::Ros1,
        },
    ))
}

/// Reads records one at a time from the file, into buffers reused between them.
struct RecordReader {
    file: BufReader<File>,
    pos: u64,
    len: u64,
    max_data: u64,
    header: Vec<u8>,
    data: Vec<u8>,
}

impl RecordReader {
    fn open(path: &Path, max_data: u64) -> Result<RecordReader, IoError> {
        let open = |source| IoError::Open {
            path: path.to_path_buf(),
            source,
        };
        let file = File::open(path).map_err(open)?;
        let len = file.metadata().map_err(open)?.len();
        Ok(RecordReader {
            file: BufReader::with_capacity(1 << 16, file),
            pos: 0,
            len,
            max_data,
            header: Vec::new(),
            data: Vec::new(),
        })
    }

    fn seek(&mut self, pos: u64) -> Result<(), String> {
        self.file
            .seek(SeekFrom::Start(pos))
            .map_err(|e| e.to_string())?;
        self.pos = pos;
        Ok(())
    }

    fn exact(&self, n: u64, what: &str) -> Result<(), String> {
        if self.pos + n > self.len {
            return Err(format!(
                "{what} of {n} bytes at byte {} runs past the end of the file ({} bytes)",
                self.pos, self.len
            ));
        }
        Ok(())
    }

    fn read_u32(&mut self) -> Result<u32, String> {
        self.exact(4, "length")?;
        let mut b = [0; 4];
        self.file.read_exact(&mut b).map_err(|e| e.to_string())?;
        self.pos += 4;
        Ok(u32::from_le_bytes(b))
    }

    /// Reads `n` bytes into `buffer` (`self.header` or `self.data`).
    fn read_block(&mut self, n: u32, limit: u64, what: &str, header: bool) -> Result<(), String> {
        if n as u64 > limit {
            return Err(format!(
                "{what} of {n} bytes at byte {} is more than the {limit} believed",
                self.pos
            ));
        }
        self.exact(n as u64, what)?;
        let buffer = if header {
            &mut self.header
        } else {
            &mut self.data
        };
        buffer.resize(n as usize, 0);
        self.file.read_exact(buffer).map_err(|e| e.to_string())?;
        self.pos += n as u64;
        Ok(())
    }

    /// The next record's header fields and data; `None` at the end of the file.
    fn next_record(&mut self) -> Result<Option<(Fields<'_>, &[u8])>, String> {
        if self.pos >= self.len {
            return Ok(None);
        }
        let at = self.pos;
        let n = self.read_u32()?;
        self.read_block(n, MAX_HEADER_BYTES as u64, "record header", true)?;
        let n = self.read_u32()?;
        self.read_block(n, self.max_data, "record data", false)?;
        let fields =
            Fields::parse(&self.header).map_err(|e| format!("record at byte {at}: {e}"))?;
        Ok(Some((fields, &self.data)))
    }
}

/// Where the file's records start and what its bag header says of the index.
fn bag_header(records: &mut RecordReader) -> Result<(u64, Option<u64>), String> {
    let mut magic = [0; MAGIC.len()];
    records
        .file
        .read_exact(&mut magic)
        .map_err(|_| "ROS1 bag header unreadable")?;
    records.pos = MAGIC.len() as u64;
    let (header, _padding) = records.next_record()?.ok_or("ROS1 bag header unreadable")?;
    if header.op()? != OP_BAG_HEADER {
        return Err("the first record is not a bag header".into());
    }
    let index_pos = header.u64("index_pos")?;
    let first = records.pos;
    // A writer that never finished leaves 0 (or an offset past a cut) here.
    Ok((
        first,
        (index_pos >= first && index_pos < records.len).then_some(index_pos),
    ))
}

pub(crate) struct Ros1Bag {
    path: PathBuf,
    max_chunk: u64,
    first_record: u64,
    /// Where the chunks end: the index section, or the end of a file without one.
    chunks_end: u64,
    /// Why the index was not used, when it was not.
    index_problem: Option<String>,
    channels: HashMap<u32, Channel>,
    counts: Option<HashMap<u32, u64>>,
}

impl Ros1Bag {
    pub fn open(path: &Path, max_chunk: u64) -> Result<Ros1Bag, IoError> {
        let corrupt = |message: String| IoError::Corrupt {
            path: path.to_path_buf(),
            message,
        };
        let mut records = RecordReader::open(path, max_chunk)?;
        let (first_record, index_pos) = bag_header(&mut records).map_err(corrupt)?;
        let chunks_end = index_pos.unwrap_or(records.len);
        let mut bag = Ros1Bag {
            path: path.to_path_buf(),
            max_chunk,
            first_record,
            chunks_end,
            index_problem: None,
            channels: HashMap::new(),
            counts: None,
        };
        let index = match index_pos {
            Some(pos) => read_index(&mut records, pos)
                .map_err(|e| format!("index section at byte {pos}: {e}")),
            None => Err("not indexed (the recording was cut short?)".into()),
        };
        match index {
            Ok((channels, counts)) => {
                bag.channels = channels;
                bag.counts = Some(counts);
            }
            Err(problem) => {
                bag.index_problem = Some(problem);
                // Without the index the connections are known only from the chunks.
                let mut channels = HashMap::new();
                bag.scan(None, &mut channels, &mut |_| ControlFlow::Continue(()))?;
                bag.channels = channels;
            }
        }
        Ok(bag)
    }

    pub fn channels(&self) -> Vec<(Channel, Option<u64>)> {
        super::channels_in_order(&self.channels, |id| {
            self.counts
                .as_ref()
                .map(|c| c.get(&id).copied().unwrap_or(0))
        })
    }

    /// Visits the messages of `topics` chunk by chunk, each chunk in time order (a recorder
    /// writes chunks in arrival order; the campaign reader reports any step back in time).
    pub fn read(
        &self,
        topics: Option<&BTreeSet<String>>,
        visit: &mut dyn FnMut(RawMessage<'_>) -> ControlFlow<()>,
    ) -> Result<ReadReport, IoError> {
        let mut warnings = Vec::new();
        if let Some(problem) = &self.index_problem {
            warnings.push(format!(
                "{}: {problem}; scanning the file from the start",
                self.path.display()
            ));
        }
        let mut channels = self.channels.clone();
        let mut report = self.scan(topics, &mut channels, visit)?;
        warnings.append(&mut report.warnings);
        report.warnings = warnings;
        Ok(report)
    }

    /// Reads the chunks in file order up to the index, learning
    /// connections into `channels` as they appear. Damage stops the scan with a warning that
    /// names its byte offset; the messages before it are kept.
    fn scan(
        &self,
        topics: Option<&BTreeSet<String>>,
        channels: &mut HashMap<u32, Channel>,
        visit: &mut dyn FnMut(RawMessage<'_>) -> ControlFlow<()>,
    ) -> Result<ReadReport, IoError> {
        let mut records = RecordReader::open(&self.path, self.max_chunk)?;
        records
            .seek(self.first_record)
            .map_err(|e| IoError::Corrupt {
                path: self.path.clone(),
                message: e,
            })?;
        let mut report = ReadReport::default();
        let mut chunk = Vec::new();
        let mut messages = Vec::new();
        while records.pos < self.chunks_end {
            let at = records.pos;
            let step = next_chunk(&mut records, self.max_chunk, &mut chunk).and_then(|found| {
                if found {
                    messages_of(&chunk, channels, &mut messages)?;
                }
                Ok(found)
            });
            match step {
                Ok(true) => {}
                Ok(false) => continue,
                Err(e) => {
                    report.warnings.push(format!("{}: stopped at byte {at} after {} messages: {e}; the messages before it are kept", self.path.display(), report.messages));
                    break;
                }
            }
            for &(time, conn, ref range) in &messages {
                let Some(channel) = channels.get(&conn) else {
                    continue;
                };
                if topics.is_some_and(|t| !t.contains(&channel.topic)) {
                    continue;
                }
                report.messages += 1;
                if visit(RawMessage {
                    channel,
                    log_time: time,
                    data: &chunk[range.clone()],
                })
                .is_break()
                {
                    return Ok(report);
                }
            }
        }
        Ok(report)
    }
}

/// The connections and per-connection message counts of the index section.
type Index = (HashMap<u32, Channel>, HashMap<u32, u64>);

fn read_index(records: &mut RecordReader, index_pos: u64) -> Result<Index, String> {
    records.seek(index_pos)?;
    let mut channels = HashMap::new();
    let mut counts: HashMap<u32, u64> = HashMap::new();
    while let Some((header, data)) = records.next_record()? {
        match header.op()? {
            OP_CONNECTION => {
                let (conn, channel) = channel_of(&header, data)?;
                channels.insert(conn, channel);
            }
            OP_CHUNK_INFO => {
                for entry in data.chunks(8) {
                    let [c0, c1, c2, c3, n0, n1, n2, n3] =
                        entry.try_into().map_err(|_| "chunk info entry truncated")?;
                    *counts
                        .entry(u32::from_le_bytes([c0, c1, c2, c3]))
                        .or_default() += u32::from_le_bytes([n0, n1, n2, n3]) as u64;
                }
            }
            _ => {}
        }
    }
    Ok((channels, counts))
}

/// Reads the next record; when it is a chunk, its records decompressed into `chunk` and `true`.
fn next_chunk(
    records: &mut RecordReader,
    max_chunk: u64,
    chunk: &mut Vec<u8>,
) -> Result<bool, String> {
    let (header, data) = records.next_record()?.ok_or("end of file")?;
    if header.op()? != OP_CHUNK {
        return Ok(false);
    }
    let compression = header.text("compression")?;
    let size = header.u32("size")? as u64;
    if size > max_chunk {
        return Err(format!(
            "chunk claims {size} decompressed bytes, more than input.max_chunk_bytes ({max_chunk})"
        ));
    }
    match compression.as_str() {
        "none" => {
            chunk.clear();
            chunk.extend_from_slice(data);
        }
        "bz2" => *chunk = super::decompress(super::Codec::Bzip2, data, size as usize)?,
        "lz4" => *chunk = super::decompress(super::Codec::Lz4, data, size as usize)?,
        other => return Err(format!("unsupported chunk compression {other:?}")),
    }
    if chunk.len() as u64 != size {
        return Err(format!(
            "chunk holds {} bytes, its header says {size}",
            chunk.len()
        ));
    }
    Ok(true)
}

/// The chunk's messages as (time, connection, byte range) in time order; its connection records
/// into `channels`.
fn messages_of(
    chunk: &[u8],
    channels: &mut HashMap<u32, Channel>,
    messages: &mut Vec<(u64, u32, std::ops::Range<usize>)>,
) -> Result<(), String> {
    messages.clear();
    for record in records_in(chunk) {
        let (header, data) = record?;
        match header.op()? {
            OP_MESSAGE_DATA => {
                let start = data.as_ptr() as usize - chunk.as_ptr() as usize;
                messages.push((
                    header.time("time")?,
                    header.u32("conn")?,
                    start..start + data.len(),
                ));
            }
            OP_CONNECTION => {
                let (conn, channel) = channel_of(&header, data)?;
                channels.entry(conn).or_insert(channel);
            }
            _ => {}
        }
    }
    // Stable, so equal stamps keep the recorder's order.
    messages.sort_by_key(|m| m.0);
    Ok(())
}
