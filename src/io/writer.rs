//! Writing campaigns: a standalone MCAP with ROS 2 CDR messages and `ros2msg` schemas, as
//! `ros2 bag record -s mcap` and Foxglove tools lay them out. The file appears whole at the end
//! (written to a temporary file beside it, renamed on `finish`; removed when SIGINT or SIGTERM
//! ends the process, left by SIGKILL).

use std::collections::{BTreeMap, HashMap};
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use serde::Serialize;
use tempfile::NamedTempFile;

use super::ros::{definitions, wire, MessageKind};
use super::IoError;

pub struct CampaignWriter {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<NamedTempFile>>,
    schemas: HashMap<MessageKind, u16>,
    channels: HashMap<String, (u16, MessageKind)>,
    sequence: u32,
    _temporary: crate::files::temporary::Temporary,
}

impl CampaignWriter {
    pub fn create(path: &Path) -> Result<CampaignWriter, IoError> {
        let io = |source| IoError::Open {
            path: path.to_path_buf(),
            source,
        };
        let dir = path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        let tmp = NamedTempFile::new_in(dir).map_err(io)?;
        let temporary = crate::files::temporary::Temporary::new(tmp.path());
        let writer = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("vinept ", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(4 << 20))
            .create(BufWriter::new(tmp))
            .map_err(|e| IoError::Corrupt {
                path: path.to_path_buf(),
                message: e.to_string(),
            })?;
        Ok(CampaignWriter {
            path: path.to_path_buf(),
            writer,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            sequence: 0,
            _temporary: temporary,
        })
    }

    fn fail(&self, e: impl std::fmt::Display) -> IoError {
        IoError::Corrupt {
            path: self.path.clone(),
            message: format!("writing: {e}"),
        }
    }

    fn channel(&mut self, topic: &str, kind: MessageKind) -> Result<u16, IoError> {
        if let Some(&(id, known)) = self.channels.get(topic) {
            return if known == kind {
                Ok(id)
            } else {
                Err(self.fail(format!(
                    "topic {topic} already carries {}",
                    known.type_name()
                )))
            };
        }
        let schema = match self.schemas.get(&kind) {
            Some(&id) => id,
            None => {
                let text = definitions::ros2msg(kind).ok_or_else(|| {
                    self.fail(format!("vinept does not write {}", kind.type_name()))
                })?;
                let name = kind.type_name().replacen('/', "/msg/", 1);
                let id = self
                    .writer
                    .add_schema(&name, "ros2msg", text.as_bytes())
                    .map_err(|e| self.fail(e))?;
                self.schemas.insert(kind, id);
                id
            }
        };
        let id = self
            .writer
            .add_channel(schema, topic, "cdr", &BTreeMap::new())
            .map_err(|e| self.fail(e))?;
        self.channels.insert(topic.to_string(), (id, kind));
        Ok(id)
    }

    /// Appends one message; `log_time` and the publish time are the same, in ns.
    pub fn write<T: Serialize>(
        &mut self,
        topic: &str,
        kind: MessageKind,
        log_time: u64,
        message: &T,
    ) -> Result<(), IoError> {
        let data = wire::to_cdr(message).map_err(|e| self.fail(format!("{topic}: {e}")))?;
        self.write_raw(topic, kind, log_time, &data)
    }

    /// Appends one message already serialised as CDR.
    pub fn write_raw(
        &mut self,
        topic: &str,
        kind: MessageKind,
        log_time: u64,
        data: &[u8],
    ) -> Result<(), IoError> {
        let channel_id = self.channel(topic, kind)?;
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: self.sequence,
            log_time,
            publish_time: log_time,
        };
        self.sequence = self.sequence.wrapping_add(1);
        self.writer
            .write_to_known_channel(&header, data)
            .map_err(|e| self.fail(e))
    }

    /// Writes the summary and puts the file in place.
    pub fn finish(mut self) -> Result<PathBuf, IoError> {
        self.writer.finish().map_err(|e| self.fail(e))?;
        let path = self.path.clone();
        let tmp = self
            .writer
            .into_inner()
            .into_inner()
            .map_err(|e| IoError::Open {
                path: path.clone(),
                source: e.into_error(),
            })?;
        crate::files::publish(tmp, &path).map_err(|source| IoError::Open {
            path: path.clone(),
            source,
        })?;
        Ok(path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::ros::msgs::{Header, Imu, NavSatFix, NavSatStatus, Quaternion, Time, Vector3};
    use crate::io::ros::Message;
    use std::ops::ControlFlow;

    #[test]
    fn written_campaigns_read_back_with_their_values_and_rates() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("out.mcap");
        let mut w = CampaignWriter::create(&path).unwrap();
        for k in 0..200u64 {
            let t = 1_000_000_000 + k * 10_000_000;
            let header = Header {
                stamp: Time {
                    sec: (t / 1_000_000_000) as i32,
                    nanosec: (t % 1_000_000_000) as u32,
                },
                frame_id: "imu_link",
            };
            let imu = Imu {
                header: header.clone(),
                orientation: Quaternion {
                    x: 0.0,
                    y: 0.0,
                    z: 0.0,
                    w: 1.0,
                },
                orientation_covariance: [0.0; 9],
                angular_velocity: Vector3 {
                    x: 0.0,
                    y: 0.0,
                    z: k as f64 * 0.01,
                },
                angular_velocity_covariance: [0.0; 9],
                linear_acceleration: Vector3 {
                    x: 0.0,
                    y: 0.0,
                    z: 9.81,
                },
                linear_acceleration_covariance: [0.0; 9],
            };
            w.write("/imu/data", MessageKind::Imu, t, &imu).unwrap();
            if k % 20 == 0 {
                let fix = NavSatFix {
                    header,
                    status: NavSatStatus {
                        status: 2,
                        service: 1,
                    },
                    latitude: 44.5,
                    longitude: 11.35 + k as f64 * 1e-7,
                    altitude: 40.0,
                    position_covariance: [1e-4, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 2.25e-4],
                    position_covariance_type: 2,
                };
                w.write("/fix", MessageKind::NavSatFix, t, &fix).unwrap();
            }
        }
        // Nothing at the final path until the file is complete.
        assert!(!path.exists());
        w.finish().unwrap();
        let mut campaign = crate::io::Campaign::open(&path).unwrap();
        let topics = campaign.topics();
        assert_eq!(
            topics
                .iter()
                .map(|t| (
                    t.channel.topic.as_str(),
                    t.channel.schema.as_str(),
                    t.message_count
                ))
                .collect::<Vec<_>>(),
            vec![
                ("/imu/data", "sensor_msgs/msg/Imu", Some(200)),
                ("/fix", "sensor_msgs/msg/NavSatFix", Some(10))
            ]
        );
        let mut gyro_z = Vec::new();
        campaign
            .read(None, |m| {
                if let Ok(Message::Imu(imu)) =
                    MessageKind::Imu.decode(m.data, crate::io::ros::Dialect::Cdr)
                {
                    gyro_z.push(imu.angular_velocity.z);
                }
                ControlFlow::Continue(())
            })
            .unwrap();
        assert_eq!(
            gyro_z,
            (0..200).map(|k| k as f64 * 0.01).collect::<Vec<_>>()
        );
        assert_eq!(
            std::fs::read_dir(dir.path()).unwrap().count(),
            1,
            "no temporary left behind"
        );
    }
}
