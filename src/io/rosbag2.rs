//! rosbag2 directories: `metadata.yaml` naming the storage plugin and the (split) files, and the
//! sqlite3 storage itself (`topics` and `messages` tables). The mcap storage plugin's files are
//! plain MCAP files and are read by [`super::mcap_file`].

use std::collections::{BTreeSet, HashMap};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use rusqlite::{Connection, OpenFlags};
use serde::Deserialize;

use super::{Channel, Encoding, IoError, RawMessage, ReadReport};

pub(crate) const SQLITE_MAGIC: &[u8] = b"SQLite format 3\0";

#[derive(Debug, Deserialize)]
struct MetadataFile {
    rosbag2_bagfile_information: Metadata,
}

/// The parts of `metadata.yaml` vinept needs; other keys (QoS profiles, durations…) are ignored.
#[derive(Debug, Deserialize)]
pub(crate) struct Metadata {
    pub storage_identifier: String,
    #[serde(default)]
    pub relative_file_paths: Vec<String>,
    #[serde(default)]
    pub compression_format: String,
    #[serde(default)]
    pub compression_mode: String,
}

impl Metadata {
    pub fn read(dir: &Path) -> Result<Metadata, IoError> {
        let path = dir.join("metadata.yaml");
        let text = std::fs::read_to_string(&path).map_err(|source| IoError::Open {
            path: path.clone(),
            source,
        })?;
        let file: MetadataFile = serde_yaml::from_str(&text).map_err(|e| IoError::Metadata {
            path: dir.to_path_buf(),
            message: e.to_string(),
        })?;
        let meta = file.rosbag2_bagfile_information;
        if !meta.compression_mode.is_empty() && meta.compression_mode != "none" {
            return Err(IoError::Metadata {
                path: dir.to_path_buf(),
                message: format!(
                    "compressed bag ({} {}): decompress it first with `ros2 bag decompress`",
                    meta.compression_mode, meta.compression_format
                ),
            });
        }
        if meta.relative_file_paths.is_empty() {
            return Err(IoError::Metadata {
                path: dir.to_path_buf(),
                message: "relative_file_paths lists no storage file".into(),
            });
        }
        Ok(meta)
    }
}

/// One `.db3` file of a rosbag2 sqlite3 bag.
pub(crate) struct SqliteFile {
    path: PathBuf,
    connection: Connection,
    channels: HashMap<i64, Channel>,
    counts: HashMap<i64, u64>,
}

impl SqliteFile {
    pub fn open(path: &Path) -> Result<SqliteFile, IoError> {
        let sqlite = |source| IoError::Sqlite {
            path: path.to_path_buf(),
            source,
        };
        if !path.is_file() {
            return Err(IoError::Open {
                path: path.to_path_buf(),
                source: std::io::Error::from(std::io::ErrorKind::NotFound),
            });
        }
        let connection = Connection::open_with_flags(
            path,
            OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX,
        )
        .map_err(sqlite)?;
        let mut channels = HashMap::new();
        {
            let mut statement = connection
                .prepare("SELECT id, name, type, serialization_format FROM topics")
                .map_err(sqlite)?;
            let rows = statement
                .query_map([], |row| {
                    Ok((
                        row.get::<_, i64>(0)?,
                        Channel {
                            topic: row.get(1)?,
                            schema: row.get(2)?,
                            encoding: Encoding::from_name(&row.get::<_, String>(3)?),
                        },
                    ))
                })
                .map_err(sqlite)?;
            for row in rows {
                let (id, channel) = row.map_err(sqlite)?;
                channels.insert(id, channel);
            }
        }
        let mut counts = HashMap::new();
        {
            let mut statement = connection
                .prepare("SELECT topic_id, COUNT(*) FROM messages GROUP BY topic_id")
                .map_err(sqlite)?;
            let rows = statement
                .query_map([], |row| {
                    Ok((row.get::<_, i64>(0)?, row.get::<_, i64>(1)? as u64))
                })
                .map_err(sqlite)?;
            for row in rows {
                let (id, n) = row.map_err(sqlite)?;
                counts.insert(id, n);
            }
        }
        Ok(SqliteFile {
            path: path.to_path_buf(),
            connection,
            channels,
            counts,
        })
    }

    pub fn channels(&self) -> Vec<(Channel, Option<u64>)> {
        super::channels_in_order(&self.channels, |id| {
            Some(self.counts.get(&id).copied().unwrap_or(0))
        })
    }

    /// Visits the messages of `topics` (all when `None`) ordered by timestamp. A read error part
    /// way (a damaged page) ends the read with a warning; the messages before it are kept.
    pub fn read(
        &self,
        topics: Option<&BTreeSet<String>>,
        visit: &mut dyn FnMut(RawMessage<'_>) -> ControlFlow<()>,
    ) -> Result<ReadReport, IoError> {
        let sqlite = |source| IoError::Sqlite {
            path: self.path.clone(),
            source,
        };
        let wanted: Vec<i64> = self
            .channels
            .iter()
            .filter(|(_, c)| topics.is_none_or(|t| t.contains(&c.topic)))
            .map(|(id, _)| *id)
            .collect();
        let list = wanted
            .iter()
            .map(i64::to_string)
            .collect::<Vec<_>>()
            .join(",");
        let sql = format!("SELECT topic_id, timestamp, data FROM messages WHERE topic_id IN ({list}) ORDER BY timestamp, id");
        let mut statement = self.connection.prepare(&sql).map_err(sqlite)?;
        let mut rows = statement.query([]).map_err(sqlite)?;
        let mut report = ReadReport::default();
        let orphans: std::collections::BTreeMap<i64, u64> = self
            .counts
            .iter()
            .filter(|(id, _)| !self.channels.contains_key(id))
            .map(|(id, n)| (*id, *n))
            .collect();
        if !orphans.is_empty() {
            let n: u64 = orphans.values().sum();
            let ids: Vec<i64> = orphans.keys().copied().collect();
            report.warnings.push(format!("{}: {n} messages on topic ids {ids:?} that the topics table does not declare, skipped", self.path.display()));
        }
        loop {
            let row = match rows.next() {
                Ok(Some(row)) => row,
                Ok(None) => break,
                Err(e) => {
                    report.warnings.push(format!(
                        "{}: stopped after {} messages: {e}; the messages before it are kept",
                        self.path.display(),
                        report.messages
                    ));
                    break;
                }
            };
            let decoded = (|| -> rusqlite::Result<(i64, i64, &[u8])> {
                Ok((row.get(0)?, row.get(1)?, row.get_ref(2)?.as_blob()?))
            })();
            let (topic_id, timestamp, data) = match decoded {
                Ok(v) => v,
                Err(e) => {
                    report.warnings.push(format!(
                        "{}: message {} unreadable ({e}), skipped",
                        self.path.display(),
                        report.messages + 1
                    ));
                    continue;
                }
            };
            let channel = &self.channels[&topic_id];
            report.messages += 1;
            if visit(RawMessage {
                channel,
                log_time: timestamp.max(0) as u64,
                data,
            })
            .is_break()
            {
                break;
            }
        }
        Ok(report)
    }
}
