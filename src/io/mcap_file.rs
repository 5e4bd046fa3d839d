//! MCAP files through foxglove's `mcap` crate, memory-mapped.
//!
//! With a summary section the file is read through its chunk indexes: filtered by topic and in
//! log-time order even where chunks overlap in time. Without one (a recording that was cut
//! short), or when the summary is damaged, the file is scanned record by record from the start;
//! every complete message before the damage is kept and the byte offset where the scan stopped
//! is reported as a warning.
//!
//! Chunks are decompressed here, not by the `mcap` crate, so that every chunk's CRC is checked
//! when the writer stored one (the crate's indexed reader does not check them), and the
//! reader is handed them as uncompressed chunks.

use std::collections::{BTreeSet, HashMap};
use std::fs::File;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use mcap::records::Record;
use mcap::sans_io::indexed_reader::{
    IndexedReadEvent, IndexedReader, IndexedReaderOptions, ReadOrder,
};
use memmap2::Mmap;

use super::{Channel, Encoding, IoError, RawMessage, ReadReport};

const MAGIC: &[u8] = b"\x89MCAP0\r\n";
/// Why a chunk's stated sizes cannot be right, if they cannot: a corrupt size field must not
/// become an allocation that aborts the process (decompressing reserves what the header says),
/// so a chunk larger than `max_chunk` decompressed is not believed.
fn implausible_chunk(
    compression: &str,
    compressed: u64,
    uncompressed: u64,
    file_len: u64,
    max_chunk: u64,
) -> Option<String> {
    if compressed > file_len {
        Some(format!(
            "chunk of {compressed} compressed bytes in a file of {file_len}"
        ))
    } else if uncompressed > max_chunk {
        Some(format!("chunk claims {uncompressed} decompressed bytes, more than input.max_chunk_bytes ({max_chunk})"))
    } else if compression.is_empty() && compressed != uncompressed {
        Some(format!(
            "uncompressed chunk of {compressed} bytes claims {uncompressed}"
        ))
    } else {
        None
    }
}
/// Opcode, then the record's u64 length.
const RECORD_PREFIX: usize = 9;

pub(crate) fn has_magic(head: &[u8]) -> bool {
    head.starts_with(MAGIC)
}

pub(crate) struct McapFile {
    path: PathBuf,
    map: Mmap,
    summary: Option<mcap::Summary>,
    /// The summary as the indexed reader sees it: every chunk uncompressed; and the file's own
    /// chunk index by the data offset the reader asks for.
    reader_summary: Option<mcap::Summary>,
    chunk_by_offset: HashMap<u64, mcap::records::ChunkIndex>,
    /// Why the summary could not be used, when it exists but is damaged.
    summary_problem: Option<String>,
    channels: HashMap<u16, Channel>,
    max_chunk: u64,
}

fn channel_of(c: &mcap::Channel<'_>) -> Channel {
    Channel {
        topic: c.topic.clone(),
        schema: c
            .schema
            .as_ref()
            .map(|s| s.name.clone())
            .unwrap_or_default(),
        encoding: Encoding::from_name(&c.message_encoding),
    }
}

impl McapFile {
    pub fn open(path: &Path, max_chunk: u64) -> Result<McapFile, IoError> {
        let file = File::open(path).map_err(|source| IoError::Open {
            path: path.to_path_buf(),
            source,
        })?;
        // SAFETY: the map is read-only; a recording being rewritten under us is outside our model.
        let map = unsafe { Mmap::map(&file) }.map_err(|source| IoError::Open {
            path: path.to_path_buf(),
            source,
        })?;
        if !has_magic(&map) {
            return Err(IoError::UnknownFormat {
                path: path.to_path_buf(),
                reason: "no MCAP magic".into(),
            });
        }
        let (summary, summary_problem) = match mcap::Summary::read(&map) {
            Ok(Some(summary)) => {
                let len = map.len() as u64;
                let bad = summary.chunk_indexes.iter().find_map(|c| {
                    implausible_chunk(
                        &c.compression,
                        c.compressed_size,
                        c.uncompressed_size,
                        len,
                        max_chunk,
                    )
                });
                match bad {
                    Some(problem) => (None, Some(format!("chunk index: {problem}"))),
                    None => (Some(summary), None),
                }
            }
            Ok(None) => (None, None),
            Err(e) => (None, Some(e.to_string())),
        };
        let mut me = McapFile {
            path: path.to_path_buf(),
            map,
            summary,
            reader_summary: None,
            chunk_by_offset: HashMap::new(),
            summary_problem,
            channels: HashMap::new(),
            max_chunk,
        };
        match &me.summary {
            Some(s) => {
                me.channels = s
                    .channels
                    .iter()
                    .map(|(id, c)| (*id, channel_of(c)))
                    .collect();
                let mut uncompressed = s.clone();
                for c in &mut uncompressed.chunk_indexes {
                    let original = c.clone();
                    c.compression = String::new();
                    c.compressed_size = c.uncompressed_size;
                    let offset = c
                        .compressed_data_offset()
                        .map_err(|e| me.corrupt(format!("chunk index: {e}")))?;
                    me.chunk_by_offset.insert(offset, original);
                }
                me.reader_summary = Some(uncompressed);
            }
            // Without a summary the channels are only known by scanning the records.
            None => {
                me.scan(&mut |_, _| ControlFlow::Continue(()))?;
            }
        }
        Ok(me)
    }

    /// The channels of the file, with their message counts when the summary states them.
    pub fn channels(&self) -> Vec<(Channel, Option<u64>)> {
        let counts = self
            .summary
            .as_ref()
            .and_then(|s| s.stats.as_ref())
            .map(|s| &s.channel_message_counts);
        super::channels_in_order(&self.channels, |id| {
            counts.and_then(|m| m.get(&id).copied())
        })
    }

    /// Visits the messages of `topics` (all when `None`) in log-time order.
    pub fn read(
        &mut self,
        topics: Option<&BTreeSet<String>>,
        visit: &mut dyn FnMut(RawMessage<'_>) -> ControlFlow<()>,
    ) -> Result<ReadReport, IoError> {
        if self.summary.is_none() {
            let mut report = ReadReport::default();
            if let Some(problem) = &self.summary_problem {
                report.warnings.push(format!(
                    "{}: summary unreadable ({problem}); scanning the file from the start",
                    self.path.display()
                ));
            } else {
                report.warnings.push(format!("{}: no summary section (unfinished recording?); scanning the file from the start", self.path.display()));
            }
            let scanned = self.scan(&mut |channel, message| match topics {
                Some(t) if !t.contains(&channel.topic) => ControlFlow::Continue(()),
                _ => visit(message),
            })?;
            report.messages = scanned.messages;
            report.warnings.extend(scanned.warnings);
            return Ok(report);
        }
        self.read_indexed(topics, visit)
    }

    fn corrupt(&self, message: String) -> IoError {
        IoError::Corrupt {
            path: self.path.clone(),
            message,
        }
    }

    fn read_indexed(
        &self,
        topics: Option<&BTreeSet<String>>,
        visit: &mut dyn FnMut(RawMessage<'_>) -> ControlFlow<()>,
    ) -> Result<ReadReport, IoError> {
        let summary = self
            .reader_summary
            .as_ref()
            .expect("read_indexed needs a summary");
        let mut options = IndexedReaderOptions::new().with_order(ReadOrder::LogTime);
        if let Some(t) = topics {
            options = options.include_topics(t.iter().cloned());
        }
        let mut reader = IndexedReader::new_with_options(summary, options)
            .map_err(|e| self.corrupt(format!("chunk indexes: {e}")))?;
        let mut report = ReadReport::default();
        let mut unknown_channels = BTreeSet::new();
        while let Some(event) = reader.next_event() {
            match event
                .map_err(|e| self.corrupt(format!("after {} messages: {e}", report.messages)))?
            {
                IndexedReadEvent::ReadChunkRequest { offset, .. } => {
                    let index = self.chunk_by_offset.get(&offset).ok_or_else(|| {
                        self.corrupt(format!("no chunk index for data at byte {offset}"))
                    })?;
                    let data = self.chunk_data(index)?;
                    reader
                        .insert_chunk_record_data(offset, &data)
                        .map_err(|e| {
                            self.corrupt(format!("chunk at byte {}: {e}", index.chunk_start_offset))
                        })?;
                    // The chunk is decompressed (or copied): let the kernel drop its mapped
                    // pages now, so resident memory stays flat over a long recording.
                    // SAFETY: a read-only file mapping; dropped pages are re-read if touched.
                    let _ = unsafe {
                        self.map.unchecked_advise_range(
                            memmap2::UncheckedAdvice::DontNeed,
                            index.chunk_start_offset as usize,
                            index.chunk_length as usize,
                        )
                    };
                }
                IndexedReadEvent::Message { header, data } => {
                    let Some(channel) = self.channels.get(&header.channel_id) else {
                        unknown_channels.insert(header.channel_id);
                        continue;
                    };
                    report.messages += 1;
                    if visit(RawMessage {
                        channel,
                        log_time: header.log_time,
                        data,
                    })
                    .is_break()
                    {
                        break;
                    }
                }
            }
        }
        if !unknown_channels.is_empty() {
            report.warnings.push(format!(
                "{}: messages on undeclared channel ids {unknown_channels:?} skipped",
                self.path.display()
            ));
        }
        Ok(report)
    }

    /// A chunk's records, decompressed, after checking that its bytes lie in the file and that
    /// they match the chunk's CRC when it has one.
    fn chunk_data(
        &self,
        index: &mcap::records::ChunkIndex,
    ) -> Result<std::borrow::Cow<'_, [u8]>, IoError> {
        let at = index.chunk_start_offset;
        let offset = index
            .compressed_data_offset()
            .map_err(|e| self.corrupt(format!("chunk at byte {at}: {e}")))?;
        let data = usize::try_from(offset)
            .ok()
            .zip(usize::try_from(index.compressed_size).ok())
            .and_then(|(start, len)| self.map.get(start..start.checked_add(len)?));
        let Some(data) = data else {
            return Err(self.corrupt(format!("chunk data at byte {offset} ({} bytes) runs past the end of the file ({} bytes): truncated", index.compressed_size, self.map.len())));
        };
        let chunk = decompress(
            &index.compression,
            &std::borrow::Cow::Borrowed(data),
            index.uncompressed_size as usize,
        )
        .map_err(|e| self.corrupt(format!("chunk at byte {at}: {e}")))?;
        // Chunk record: prefix, start/end time, uncompressed size (3 × u64), then the CRC.
        let crc_at = at as usize + RECORD_PREFIX + 24;
        let stored = self
            .map
            .get(crc_at..crc_at + 4)
            .and_then(|b| b.try_into().ok())
            .map(u32::from_le_bytes);
        check_crc(&chunk, stored.unwrap_or(0))
            .map_err(|e| self.corrupt(format!("chunk at byte {at}: {e}")))?;
        Ok(chunk)
    }

    /// Walks the records from the start, learning schemas and channels and visiting messages in
    /// file order, until the data section ends or the file stops making sense.
    fn scan(
        &mut self,
        visit: &mut dyn FnMut(&Channel, RawMessage<'_>) -> ControlFlow<()>,
    ) -> Result<ReadReport, IoError> {
        let mut report = ReadReport::default();
        let mut schemas: HashMap<u16, String> = HashMap::new();
        let map = &self.map;
        let channels = &mut self.channels;
        let mut pos = MAGIC.len();
        let damage = |pos: usize, what: String| {
            format!(
                "{}: stopped at byte {pos}: {what}; the messages before it are kept",
                self.path.display()
            )
        };
        'records: loop {
            let Some(prefix) = map.get(pos..pos + RECORD_PREFIX) else {
                if pos != map.len() {
                    report
                        .warnings
                        .push(damage(pos, "truncated record header".into()));
                } else {
                    report
                        .warnings
                        .push(damage(pos, "file ends without a data-end record".into()));
                }
                break;
            };
            let opcode = prefix[0];
            let len = u64::from_le_bytes(prefix[1..].try_into().expect("8 bytes"));
            let body_start = pos + RECORD_PREFIX;
            let Some(body) = usize::try_from(len)
                .ok()
                .and_then(|l| body_start.checked_add(l))
                .and_then(|end| map.get(body_start..end))
            else {
                report.warnings.push(damage(
                    pos,
                    format!("record (opcode {opcode:#04x}) of {len} bytes is truncated"),
                ));
                break;
            };
            let record = match mcap::parse_record(opcode, body) {
                Ok(r) => r,
                Err(e) => {
                    report.warnings.push(damage(pos, e.to_string()));
                    break;
                }
            };
            // Declared before `records`, which borrow from it, so that it outlives them.
            let chunk_data: std::borrow::Cow<'_, [u8]>;
            let mut records: Vec<Record<'_>> = Vec::new();
            let mut damaged = false;
            match record {
                Record::Chunk { header, data } => {
                    if let Some(problem) = implausible_chunk(
                        &header.compression,
                        data.len() as u64,
                        header.uncompressed_size,
                        map.len() as u64,
                        self.max_chunk,
                    ) {
                        report.warnings.push(damage(pos, problem));
                        break;
                    }
                    chunk_data = match decompress(
                        &header.compression,
                        &data,
                        header.uncompressed_size as usize,
                    ) {
                        Ok(d) => d,
                        Err(e) => {
                            report.warnings.push(damage(pos, format!("chunk: {e}")));
                            break;
                        }
                    };
                    if let Err(e) = check_crc(&chunk_data, header.uncompressed_crc) {
                        report.warnings.push(damage(pos, format!("chunk: {e}")));
                        break;
                    }
                    // A damaged chunk still yields the records before the damage.
                    if let Err(e) = chunk_records(&chunk_data, &mut records) {
                        report
                            .warnings
                            .push(damage(pos, format!("inside chunk: {e}")));
                        damaged = true;
                    }
                }
                Record::DataEnd(_) | Record::Footer(_) => break,
                other => records.push(other),
            }
            for record in records {
                match record {
                    Record::Schema { header, .. } => {
                        schemas.insert(header.id, header.name);
                    }
                    Record::Channel(c) => {
                        let schema = schemas.get(&c.schema_id).cloned().unwrap_or_default();
                        channels.insert(
                            c.id,
                            Channel {
                                topic: c.topic,
                                schema,
                                encoding: Encoding::from_name(&c.message_encoding),
                            },
                        );
                    }
                    Record::Message { header, data } => {
                        let Some(channel) = channels.get(&header.channel_id) else {
                            continue;
                        };
                        report.messages += 1;
                        if visit(
                            channel,
                            RawMessage {
                                channel,
                                log_time: header.log_time,
                                data: &data,
                            },
                        )
                        .is_break()
                        {
                            break 'records;
                        }
                    }
                    _ => {}
                }
            }
            if damaged {
                break;
            }
            // As on the indexed path: resident memory stays one record, not the whole file.
            // SAFETY: a read-only file mapping; dropped pages are re-read if touched.
            let _ = unsafe {
                map.unchecked_advise_range(
                    memmap2::UncheckedAdvice::DontNeed,
                    pos,
                    RECORD_PREFIX + body.len(),
                )
            };
            pos = body_start + body.len();
        }
        Ok(report)
    }
}

/// A chunk's records, decompressed, with the bounds of every length checked (the `mcap` crate's
/// chunk reader reserves whatever a corrupt inner length says).
fn decompress<'a>(
    compression: &str,
    data: &std::borrow::Cow<'a, [u8]>,
    size: usize,
) -> Result<std::borrow::Cow<'a, [u8]>, String> {
    let codec = match compression {
        "" => return Ok(data.clone()),
        "zstd" => super::Codec::Zstd,
        "lz4" => super::Codec::Lz4,
        other => return Err(format!("unsupported compression {other:?}")),
    };
    super::decompress(codec, data, size).map(std::borrow::Cow::Owned)
}

/// A CRC of 0 means the writer stored none.
fn check_crc(chunk: &[u8], stored: u32) -> Result<(), String> {
    let actual = crc32fast::hash(chunk);
    if stored != 0 && actual != stored {
        return Err(format!(
            "CRC mismatch (stored {stored:#010x}, computed {actual:#010x})"
        ));
    }
    Ok(())
}

fn chunk_records<'a>(chunk: &'a [u8], records: &mut Vec<Record<'a>>) -> Result<(), String> {
    let mut pos = 0;
    while pos < chunk.len() {
        let prefix = chunk
            .get(pos..pos + RECORD_PREFIX)
            .ok_or_else(|| format!("record header truncated at chunk byte {pos}"))?;
        let len = u64::from_le_bytes(prefix[1..].try_into().expect("8 bytes"));
        let start = pos + RECORD_PREFIX;
        let body = usize::try_from(len)
            .ok()
            .and_then(|l| start.checked_add(l))
            .and_then(|end| chunk.get(start..end))
            .ok_or_else(|| {
                format!("record of {len} bytes at chunk byte {pos} runs past the chunk")
            })?;
        records.push(
            mcap::parse_record(prefix[0], body).map_err(|e| format!("at chunk byte {pos}: {e}"))?,
        );
        pos = start + body.len();
    }
    Ok(())
}
