//! Campaign input: standalone MCAP files, rosbag2 directories (sqlite3 or mcap storage, split
//! files) and ROS1 bags, all read as one time-ordered stream of raw messages, plus the ROS
//! message decoders ([`ros`]).
//!
//! Reading is a visitor over borrowed messages, so payloads are never copied out of the mapped
//! file or the decompressed chunk they live in, and memory stays bounded by one chunk.

mod campaign;
pub mod inspect;
mod mcap_file;
mod pairing;
mod roles;
pub mod ros;
mod ros1;
mod rosbag2;
pub mod sensors;
pub mod stream;
pub mod transforms;
pub mod tum;
pub mod validate;
pub mod writer;

use std::path::PathBuf;

pub use campaign::{Campaign, Format, Topic};
pub use pairing::Unpaired;
pub use roles::{assign_roles, Role, RoleError, Roles};

/// A chunk compression both a reader and its writer know.
#[derive(Clone, Copy, Debug)]
enum Codec {
    Bzip2,
    Lz4,
    Zstd,
}

/// A chunk decompressed to exactly `size` bytes, no more read than that plus one (a corrupt
/// chunk must not grow past what its header claims, which the caller has checked).
fn decompress(codec: Codec, data: &[u8], size: usize) -> Result<Vec<u8>, String> {
    use std::io::Read;
    let mut out = Vec::with_capacity(size);
    let read = match codec {
        Codec::Zstd => zstd::bulk::decompress(data, size).map(|d| out = d),
        Codec::Lz4 => lz4::Decoder::new(data)
            .and_then(|d| d.take(size as u64 + 1).read_to_end(&mut out))
            .map(drop),
        Codec::Bzip2 => bzip2::read::BzDecoder::new(data)
            .take(size as u64 + 1)
            .read_to_end(&mut out)
            .map(drop),
    };
    let name = match codec {
        Codec::Bzip2 => "bz2",
        Codec::Lz4 => "lz4",
        Codec::Zstd => "zstd",
    };
    read.map_err(|e| format!("{name}: {e}"))?;
    if out.len() != size {
        return Err(format!(
            "decompressed to {} bytes, the chunk says {size}",
            out.len()
        ));
    }
    Ok(out)
}

/// What a reader believes of a recording's stated sizes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ReadLimits {
    /// An MCAP chunk claiming more decompressed bytes is damage, not data.
    pub max_chunk_bytes: u64,
}

impl Default for ReadLimits {
    /// Writers use chunks of a few MB; 2 GiB is far beyond any of them.
    fn default() -> Self {
        ReadLimits {
            max_chunk_bytes: 2 << 30,
        }
    }
}

/// How a channel's payloads are serialised.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub enum Encoding {
    Cdr,
    Ros1,
    Other(String),
}

impl Encoding {
    pub fn from_name(name: &str) -> Encoding {
        match name {
            "cdr" => Encoding::Cdr,
            "ros1" => Encoding::Ros1,
            other => Encoding::Other(other.to_string()),
        }
    }

    /// The ROS wire dialect, when vinept can decode this encoding.
    pub fn dialect(&self) -> Option<ros::Dialect> {
        match self {
            Encoding::Cdr => Some(ros::Dialect::Cdr),
            Encoding::Ros1 => Some(ros::Dialect::Ros1),
            Encoding::Other(_) => None,
        }
    }
}

/// A topic as recorded: its name, message type and serialisation.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct Channel {
    pub topic: String,
    /// The schema (message type) name as stored, e.g. `sensor_msgs/msg/Image`.
    pub schema: String,
    pub encoding: Encoding,
}

/// A storage's channels in id order, with their message counts.
fn channels_in_order<K: Ord + std::hash::Hash + Copy>(
    channels: &std::collections::HashMap<K, Channel>,
    counts: impl Fn(K) -> Option<u64>,
) -> Vec<(Channel, Option<u64>)> {
    let mut ids: Vec<K> = channels.keys().copied().collect();
    ids.sort();
    ids.into_iter()
        .map(|id| (channels[&id].clone(), counts(id)))
        .collect()
}

/// One message as stored, borrowed from the recording.
#[derive(Clone, Copy, Debug)]
pub struct RawMessage<'a> {
    pub channel: &'a Channel,
    /// Receive time in nanoseconds since the epoch.
    pub log_time: u64,
    pub data: &'a [u8],
}

/// What a read met besides messages: recoverable damage, ordering problems.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ReadReport {
    pub messages: u64,
    pub warnings: Vec<String>,
}

/// Whether the visitor wants more messages.
pub use std::ops::ControlFlow;

#[derive(Debug, thiserror::Error)]
pub enum IoError {
    #[error("{path}")]
    Open {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: not a campaign vinept reads ({reason})")]
    UnknownFormat { path: PathBuf, reason: String },
    #[error("{path}: {message}")]
    Corrupt { path: PathBuf, message: String },
    #[error("{path}: metadata.yaml: {message}")]
    Metadata { path: PathBuf, message: String },
    #[error("{path}: sqlite")]
    Sqlite {
        path: PathBuf,
        source: rusqlite::Error,
    },
}
