//! Which topic plays which part in the pipeline: picked by message type and the names ROS
//! drivers use by default, or set by the user. Two equally good candidates are an error that
//! lists both, never a guess.

use std::collections::BTreeMap;
use std::fmt;

use serde::Serialize;

use super::ros::MessageKind;
use super::Topic;

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    Color,
    Depth,
    CameraInfo,
    Imu,
    Gnss,
    Magnetometer,
    WheelOdometry,
    StaticTf,
}

/// Words in the names of odometry topics that are estimates fused from other sensors.
const FUSED_ODOMETRY: [&str; 9] = [
    "filtered", "fused", "ekf", "ukf", "gps", "global", "visual", "lidar", "slam",
];

impl Role {
    pub const ALL: [Role; 8] = [
        Role::Color,
        Role::Depth,
        Role::CameraInfo,
        Role::Imu,
        Role::Gnss,
        Role::Magnetometer,
        Role::WheelOdometry,
        Role::StaticTf,
    ];

    /// The key of the role in `cli.toml`'s `[topics]` and in `--topic ROLE=NAME`.
    pub fn key(self) -> &'static str {
        match self {
            Role::Color => "color",
            Role::Depth => "depth",
            Role::CameraInfo => "camera_info",
            Role::Imu => "imu",
            Role::Gnss => "gnss",
            Role::Magnetometer => "magnetometer",
            Role::WheelOdometry => "wheel_odometry",
            Role::StaticTf => "static_tf",
        }
    }

    pub fn from_key(key: &str) -> Option<Role> {
        Role::ALL.into_iter().find(|r| r.key() == key)
    }

    fn kinds(self) -> &'static [MessageKind] {
        match self {
            Role::Color | Role::Depth => &[MessageKind::Image, MessageKind::CompressedImage],
            Role::CameraInfo => &[MessageKind::CameraInfo],
            Role::Imu => &[MessageKind::Imu],
            Role::Gnss => &[MessageKind::NavSatFix],
            Role::Magnetometer => &[MessageKind::MagneticField],
            Role::WheelOdometry => &[MessageKind::Odometry],
            Role::StaticTf => &[MessageKind::Tf],
        }
    }

    /// Whether `topic` can play this role at all, by its name.
    fn admits(self, topic: &str) -> bool {
        let depth = topic.contains("depth");
        match self {
            Role::Color => !depth && !topic.contains("infra"),
            Role::Depth => depth,
            Role::StaticTf => topic.ends_with("tf_static"),
            // The wheels' own odometry, never a filter's output that has fused the GNSS and the
            // IMU already (robot_localization's `odometry/filtered`, a SLAM's): the graph would
            // count them twice.
            Role::WheelOdometry => {
                topic.contains("odom") && !FUSED_ODOMETRY.iter().any(|word| topic.contains(word))
            }
            _ => true,
        }
    }

    /// How much a name looks like the usual one for the role: higher is better.
    fn preference(self, topic: &str) -> u8 {
        let has = |s: &str| topic.contains(s);
        match self {
            Role::Color => u8::from(has("color") || has("rgb")) + u8::from(has("image_raw")),
            Role::Depth => 2 * u8::from(has("aligned_depth_to_color")) + u8::from(has("image_raw")),
            // `/imu/data` carries the AHRS orientation; `data_raw` does not.
            Role::Imu => u8::from(topic.ends_with("/data") || topic.ends_with("imu")),
            Role::Gnss => u8::from(topic.ends_with("fix")),
            Role::CameraInfo => u8::from(has("color") || has("rgb")),
            Role::WheelOdometry => {
                u8::from(has("wheel") || has("controller")) + u8::from(topic.ends_with("odom"))
            }
            Role::Magnetometer | Role::StaticTf => 0,
        }
    }
}

impl fmt::Display for Role {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Role::Color => "colour image",
            Role::Depth => "aligned depth",
            Role::CameraInfo => "camera info",
            Role::Imu => "IMU / AHRS",
            Role::Gnss => "GNSS fix",
            Role::Magnetometer => "magnetometer",
            Role::WheelOdometry => "wheel odometry",
            Role::StaticTf => "static transforms",
        })
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RoleError {
    #[error("{role} topic is ambiguous: {candidates:?} fit equally; choose one with `--topic {key}=NAME` or [topics] {key} in the config", key = role.key())]
    Ambiguous { role: Role, candidates: Vec<String> },
    #[error("{role} topic {topic:?} was asked for but the campaign has no such topic (it has {available:?})")]
    Missing {
        role: Role,
        topic: String,
        available: Vec<String>,
    },
    #[error("{role} topic {topic:?} is a {found}, not a {expected}")]
    WrongType {
        role: Role,
        topic: String,
        found: String,
        expected: String,
    },
}

/// The topic chosen for each role the campaign can fill.
pub type Roles = BTreeMap<Role, String>;

/// Assigns topics to roles: `overrides` first (checked), then the best-named candidate of the
/// right type. A role without a candidate is left out; the stage that needs it says so.
pub fn assign_roles(
    topics: &[Topic],
    overrides: &BTreeMap<Role, String>,
) -> Result<Roles, RoleError> {
    let mut roles = Roles::new();
    for role in Role::ALL {
        if let Some(name) = overrides.get(&role) {
            let topic = topics
                .iter()
                .find(|t| &t.channel.topic == name)
                .ok_or_else(|| RoleError::Missing {
                    role,
                    topic: name.clone(),
                    available: topics.iter().map(|t| t.channel.topic.clone()).collect(),
                })?;
            let kind = MessageKind::from_schema(&topic.channel.schema);
            if !kind.is_some_and(|k| role.kinds().contains(&k)) {
                return Err(RoleError::WrongType {
                    role,
                    topic: name.clone(),
                    found: topic.channel.schema.clone(),
                    expected: role
                        .kinds()
                        .iter()
                        .map(|k| k.type_name())
                        .collect::<Vec<_>>()
                        .join(" or "),
                });
            }
            roles.insert(role, name.clone());
            continue;
        }
        let taken: Vec<&String> = roles.values().collect();
        let mut candidates: Vec<(u8, &str)> = topics
            .iter()
            .filter(|t| {
                MessageKind::from_schema(&t.channel.schema)
                    .is_some_and(|k| role.kinds().contains(&k))
            })
            .map(|t| t.channel.topic.as_str())
            .filter(|name| role.admits(name) && !taken.iter().any(|t| t.as_str() == *name))
            .map(|name| (role.preference(name), name))
            .collect();
        // Camera info belongs to the colour camera: same namespace wins.
        if role == Role::CameraInfo {
            if let Some(color) = roles.get(&Role::Color) {
                let namespace = color
                    .rsplit_once('/')
                    .map_or("", |(ns, _)| ns)
                    .trim_end_matches("/image_raw");
                for c in &mut candidates {
                    if !namespace.is_empty() && c.1.starts_with(namespace) {
                        c.0 += 10;
                    }
                }
            }
        }
        let Some(best) = candidates.iter().map(|c| c.0).max() else {
            continue;
        };
        let top: Vec<&str> = candidates
            .iter()
            .filter(|c| c.0 == best)
            .map(|c| c.1)
            .collect();
        if top.len() > 1 {
            return Err(RoleError::Ambiguous {
                role,
                candidates: top.iter().map(|s| s.to_string()).collect(),
            });
        }
        roles.insert(role, top[0].to_string());
    }
    Ok(roles)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::{Channel, Encoding};

    fn topic(name: &str, schema: &str) -> Topic {
        Topic {
            channel: Channel {
                topic: name.into(),
                schema: schema.into(),
                encoding: Encoding::Cdr,
            },
            message_count: Some(1),
        }
    }

    fn realsense() -> Vec<Topic> {
        vec![
            topic("/camera/color/image_raw", "sensor_msgs/msg/Image"),
            topic("/camera/color/camera_info", "sensor_msgs/msg/CameraInfo"),
            topic("/camera/depth/image_rect_raw", "sensor_msgs/msg/Image"),
            topic("/camera/depth/camera_info", "sensor_msgs/msg/CameraInfo"),
            topic(
                "/camera/aligned_depth_to_color/image_raw",
                "sensor_msgs/msg/Image",
            ),
            topic(
                "/camera/aligned_depth_to_color/camera_info",
                "sensor_msgs/msg/CameraInfo",
            ),
            topic("/imu/data", "sensor_msgs/msg/Imu"),
            topic("/imu/data_raw", "sensor_msgs/msg/Imu"),
            topic("/fix", "sensor_msgs/msg/NavSatFix"),
            topic("/imu/mag", "sensor_msgs/msg/MagneticField"),
            topic("/tf", "tf2_msgs/msg/TFMessage"),
            topic("/tf_static", "tf2_msgs/msg/TFMessage"),
            topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray"),
        ]
    }

    #[test]
    fn a_realsense_rover_recording_gets_the_expected_roles() {
        let roles = assign_roles(&realsense(), &BTreeMap::new()).unwrap();
        let get = |r| roles.get(&r).map(String::as_str);
        assert_eq!(get(Role::Color), Some("/camera/color/image_raw"));
        assert_eq!(
            get(Role::Depth),
            Some("/camera/aligned_depth_to_color/image_raw")
        );
        assert_eq!(get(Role::CameraInfo), Some("/camera/color/camera_info"));
        assert_eq!(get(Role::Imu), Some("/imu/data"));
        assert_eq!(get(Role::Gnss), Some("/fix"));
        assert_eq!(get(Role::Magnetometer), Some("/imu/mag"));
        assert_eq!(get(Role::StaticTf), Some("/tf_static"));
    }

    #[test]
    fn the_wheels_odometry_is_taken_never_a_filters_fused_output() {
        let mut topics = realsense();
        topics.extend([
            topic("/odometry/filtered", "nav_msgs/msg/Odometry"),
            topic("/odometry/gps", "nav_msgs/msg/Odometry"),
            topic("/husky_velocity_controller/odom", "nav_msgs/msg/Odometry"),
        ]);
        let roles = assign_roles(&topics, &BTreeMap::new()).unwrap();
        assert_eq!(
            roles.get(&Role::WheelOdometry).map(String::as_str),
            Some("/husky_velocity_controller/odom")
        );
        // Only fused estimates: no wheel odometry, rather than the filter's.
        topics.pop();
        let roles = assign_roles(&topics, &BTreeMap::new()).unwrap();
        assert_eq!(roles.get(&Role::WheelOdometry), None);
    }

    #[test]
    fn two_equal_candidates_are_an_error_listing_both() {
        let topics = vec![
            topic("/gps1/fix", "sensor_msgs/msg/NavSatFix"),
            topic("/gps2/fix", "sensor_msgs/msg/NavSatFix"),
        ];
        let err = assign_roles(&topics, &BTreeMap::new()).unwrap_err();
        assert_eq!(
            err,
            RoleError::Ambiguous {
                role: Role::Gnss,
                candidates: vec!["/gps1/fix".into(), "/gps2/fix".into()]
            }
        );
        assert!(err.to_string().contains("--topic gnss=NAME"));
        let overrides = BTreeMap::from([(Role::Gnss, "/gps2/fix".to_string())]);
        assert_eq!(
            assign_roles(&topics, &overrides).unwrap()[&Role::Gnss],
            "/gps2/fix"
        );
    }

    #[test]
    fn overrides_are_checked() {
        let overrides = BTreeMap::from([(Role::Imu, "/imu/typo".to_string())]);
        assert!(matches!(
            assign_roles(&realsense(), &overrides),
            Err(RoleError::Missing { .. })
        ));
        let overrides = BTreeMap::from([(Role::Imu, "/fix".to_string())]);
        let err = assign_roles(&realsense(), &overrides).unwrap_err();
        assert!(err.to_string().contains("not a sensor_msgs/Imu"), "{err}");
    }
}
