//! One campaign, whatever it was recorded as: a standalone MCAP, a rosbag2 directory (sqlite3 or
//! mcap storage, possibly split) or a ROS1 bag.

use std::collections::BTreeSet;
use std::fmt;
use std::io::Read;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use super::mcap_file::{self, McapFile};
use super::ros1::{self, Ros1Bag};
use super::rosbag2::{self, Metadata, SqliteFile};
use super::{Channel, IoError, RawMessage, ReadReport};

#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Format {
    Mcap,
    Rosbag2 { storage: String, files: usize },
    Ros1,
}

impl fmt::Display for Format {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Format::Mcap => write!(f, "MCAP"),
            Format::Rosbag2 { storage, files } => write!(
                f,
                "rosbag2 ({storage}, {files} file{})",
                if *files == 1 { "" } else { "s" }
            ),
            Format::Ros1 => write!(f, "ROS1 bag"),
        }
    }
}

enum Part {
    Mcap(McapFile),
    Sqlite(SqliteFile),
    Ros1(Ros1Bag),
}

impl Part {
    fn channels(&self) -> Vec<(Channel, Option<u64>)> {
        match self {
            Part::Mcap(p) => p.channels(),
            Part::Sqlite(p) => p.channels(),
            Part::Ros1(p) => p.channels(),
        }
    }

    fn read(
        &mut self,
        topics: Option<&BTreeSet<String>>,
        visit: &mut dyn FnMut(RawMessage<'_>) -> ControlFlow<()>,
    ) -> Result<ReadReport, IoError> {
        match self {
            Part::Mcap(p) => p.read(topics, visit),
            Part::Sqlite(p) => p.read(topics, visit),
            Part::Ros1(p) => p.read(topics, visit),
        }
    }
}

/// A topic of the campaign across all its files.
#[derive(Clone, Debug, PartialEq)]
pub struct Topic {
    pub channel: Channel,
    /// Messages recorded, when the storage says without reading them.
    pub message_count: Option<u64>,
}

pub struct Campaign {
    path: PathBuf,
    format: Format,
    parts: Vec<Part>,
}

fn file_head(path: &Path) -> Result<Vec<u8>, IoError> {
    let open = |source| IoError::Open {
        path: path.to_path_buf(),
        source,
    };
    let mut head = Vec::new();
    std::fs::File::open(path)
        .map_err(open)?
        .take(16)
        .read_to_end(&mut head)
        .map_err(open)?;
    Ok(head)
}

impl Campaign {
    /// Opens `path`: an `.mcap` file, a ROS1 `.bag`, a rosbag2 directory or one of its `.db3`
    /// files. The format is told by content, not by name.
    pub fn open(path: &Path) -> Result<Campaign, IoError> {
        Campaign::open_with(path, &super::ReadLimits::default())
    }

    /// [`Campaign::open`] with the reader's limits from the configuration.
    pub fn open_with(path: &Path, limits: &super::ReadLimits) -> Result<Campaign, IoError> {
        let meta = std::fs::metadata(path).map_err(|source| IoError::Open {
            path: path.to_path_buf(),
            source,
        })?;
        if meta.is_dir() {
            return Campaign::open_rosbag2(path, limits);
        }
        let head = file_head(path)?;
        let (format, part) = if mcap_file::has_magic(&head) {
            (
                Format::Mcap,
                Part::Mcap(McapFile::open(path, limits.max_chunk_bytes)?),
            )
        } else if head.starts_with(ros1::MAGIC) {
            (
                Format::Ros1,
                Part::Ros1(Ros1Bag::open(path, limits.max_chunk_bytes)?),
            )
        } else if head.starts_with(rosbag2::SQLITE_MAGIC) {
            (
                Format::Rosbag2 {
                    storage: "sqlite3".into(),
                    files: 1,
                },
                Part::Sqlite(SqliteFile::open(path)?),
            )
        } else {
            return Err(IoError::UnknownFormat {
                path: path.to_path_buf(),
                reason: "neither MCAP, a ROS1 bag, a rosbag2 directory nor a rosbag2 .db3 file"
                    .into(),
            });
        };
        Ok(Campaign {
            path: path.to_path_buf(),
            format,
            parts: vec![part],
        })
    }

    fn open_rosbag2(dir: &Path, limits: &super::ReadLimits) -> Result<Campaign, IoError> {
        if !dir.join("metadata.yaml").is_file() {
            return Err(IoError::UnknownFormat { path: dir.to_path_buf(), reason: "a directory without metadata.yaml; a rosbag2 directory needs one (`ros2 bag reindex` rebuilds it)".into() });
        }
        let meta = Metadata::read(dir)?;
        let mut parts = Vec::new();
        for name in &meta.relative_file_paths {
            let file = dir.join(name);
            parts.push(match meta.storage_identifier.as_str() {
                "sqlite3" => Part::Sqlite(SqliteFile::open(&file)?),
                "mcap" => Part::Mcap(McapFile::open(&file, limits.max_chunk_bytes)?),
                other => {
                    return Err(IoError::Metadata {
                        path: dir.to_path_buf(),
                        message: format!(
                            "storage plugin {other:?} is not supported (sqlite3 and mcap are)"
                        ),
                    })
                }
            });
        }
        let files = parts.len();
        Ok(Campaign {
            path: dir.to_path_buf(),
            format: Format::Rosbag2 {
                storage: meta.storage_identifier,
                files,
            },
            parts,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn format(&self) -> &Format {
        &self.format
    }

    /// Every topic, in the order first seen, with counts summed over split files.
    pub fn topics(&self) -> Vec<Topic> {
        let mut topics: Vec<Topic> = Vec::new();
        for part in &self.parts {
            for (channel, count) in part.channels() {
                match topics.iter_mut().find(|t| t.channel == channel) {
                    Some(t) => t.message_count = t.message_count.zip(count).map(|(a, b)| a + b),
                    None => topics.push(Topic {
                        channel,
                        message_count: count,
                    }),
                }
            }
        }
        topics
    }

    /// Visits every message of `topics` (all when `None`) in log-time order, file after file.
    /// A message stamped before its predecessor is still delivered, and counted in a warning.
    pub fn read(
        &mut self,
        topics: Option<&BTreeSet<String>>,
        mut visit: impl FnMut(RawMessage<'_>) -> ControlFlow<()>,
    ) -> Result<ReadReport, IoError> {
        let mut report = ReadReport::default();
        let mut last = 0u64;
        let mut backwards = 0u64;
        let mut stopped = false;
        for part in &mut self.parts {
            let part_report = part.read(topics, &mut |m| {
                if m.log_time < last {
                    backwards += 1;
                }
                last = last.max(m.log_time);
                let flow = visit(m);
                stopped = flow.is_break();
                flow
            })?;
            report.messages += part_report.messages;
            report.warnings.extend(part_report.warnings);
            if stopped {
                break;
            }
        }
        if backwards > 0 {
            report.warnings.push(format!(
                "{}: log time went backwards {backwards} times",
                self.path.display()
            ));
        }
        Ok(report)
    }
}
