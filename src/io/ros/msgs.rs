//! The ROS message types vinept reads, field for field as their `.msg` definitions (the same
//! layout in ROS1 and ROS 2 but for the header's `seq`, see [`super::wire`]). Large byte and
//! string fields borrow from the recording.

use serde::{Deserialize, Serialize};
use serde_big_array::BigArray;

/// `builtin_interfaces/Time` (ROS1 `time`: `secs`, `nsecs`, read as the same 8 bytes).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Deserialize, Serialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    /// Nanoseconds since the epoch; negative times (never recorded by a sane driver) clamp to 0.
    pub fn nanos(&self) -> u64 {
        (self.sec.max(0) as u64) * 1_000_000_000 + self.nanosec as u64
    }
}

/// `std_msgs/Header` (the name matters: the ROS1 deserializer skips `seq` for it).
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
pub struct Header<'a> {
    pub stamp: Time,
    #[serde(borrow)]
    pub frame_id: &'a str,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Deserialize, Serialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Deserialize, Serialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

/// `geometry_msgs/Pose`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Deserialize, Serialize)]
pub struct Pose {
    pub position: Vector3,
    pub orientation: Quaternion,
}

/// `sensor_msgs/Image`.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
pub struct Image<'a> {
    #[serde(borrow)]
    pub header: Header<'a>,
    pub height: u32,
    pub width: u32,
    pub encoding: &'a str,
    pub is_bigendian: u8,
    pub step: u32,
    pub data: &'a [u8],
}

/// `sensor_msgs/CompressedImage` (also image_transport's `compressedDepth`).
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
pub struct CompressedImage<'a> {
    #[serde(borrow)]
    pub header: Header<'a>,
    pub format: &'a str,
    pub data: &'a [u8],
}

/// `sensor_msgs/RegionOfInterest`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Deserialize, Serialize)]
pub struct RegionOfInterest {
    pub x_offset: u32,
    pub y_offset: u32,
    pub height: u32,
    pub width: u32,
    pub do_rectify: bool,
}

/// `sensor_msgs/CameraInfo`.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
pub struct CameraInfo<'a> {
    #[serde(borrow)]
    pub header: Header<'a>,
    pub height: u32,
    pub width: u32,
    pub distortion_model: &'a str,
    pub d: Vec<f64>,
    pub k: [f64; 9],
    pub r: [f64; 9],
    pub p: [f64; 12],
    pub binning_x: u32,
    pub binning_y: u32,
    pub roi: RegionOfInterest,
}

/// `sensor_msgs/Imu`. A covariance whose first element is -1 means "not provided".
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
pub struct Imu<'a> {
    #[serde(borrow)]
    pub header: Header<'a>,
    pub orientation: Quaternion,
    pub orientation_covariance: [f64; 9],
    pub angular_velocity: Vector3,
    pub angular_velocity_covariance: [f64; 9],
    pub linear_acceleration: Vector3,
    pub linear_acceleration_covariance: [f64; 9],
}

/// `sensor_msgs/NavSatStatus`.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize, Serialize)]
pub struct NavSatStatus {
    /// -1 no fix, 0 fix, 1 SBAS-augmented, 2 GBAS-augmented (RTK).
    pub status: i8,
    /// Bit mask: 1 GPS, 2 GLONASS, 4 COMPASS, 8 GALILEO.
    pub service: u16,
}

/// `sensor_msgs/NavSatFix`.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
pub struct NavSatFix<'a> {
    #[serde(borrow)]
    pub header: Header<'a>,
    pub status: NavSatStatus,
    pub latitude: f64,
    pub longitude: f64,
    pub altitude: f64,
    /// ENU, row-major, m².
    pub position_covariance: [f64; 9],
    /// 0 unknown, 1 approximated, 2 diagonal known, 3 known.
    pub position_covariance_type: u8,
}

/// `sensor_msgs/MagneticField` (tesla).
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
pub struct MagneticField<'a> {
    #[serde(borrow)]
    pub header: Header<'a>,
    pub magnetic_field: Vector3,
    pub magnetic_field_covariance: [f64; 9],
}

/// `geometry_msgs/Transform`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Deserialize, Serialize)]
pub struct Transform {
    pub translation: Vector3,
    pub rotation: Quaternion,
}

/// `geometry_msgs/TransformStamped`.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
pub struct TransformStamped<'a> {
    #[serde(borrow)]
    pub header: Header<'a>,
    pub child_frame_id: &'a str,
    pub transform: Transform,
}

/// `tf2_msgs/TFMessage` (ROS1 `tf/tfMessage` has the same layout).
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
pub struct TfMessage<'a> {
    #[serde(borrow)]
    pub transforms: Vec<TransformStamped<'a>>,
}

/// `geometry_msgs/PoseWithCovariance`.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize, Serialize)]
pub struct PoseWithCovariance {
    pub pose: Pose,
    #[serde(with = "BigArray")]
    pub covariance: [f64; 36],
}

/// `geometry_msgs/Twist`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Deserialize, Serialize)]
pub struct Twist {
    pub linear: Vector3,
    pub angular: Vector3,
}

/// `geometry_msgs/TwistWithCovariance`.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize, Serialize)]
pub struct TwistWithCovariance {
    pub twist: Twist,
    #[serde(with = "BigArray")]
    pub covariance: [f64; 36],
}

/// `nav_msgs/Odometry`.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
pub struct Odometry<'a> {
    #[serde(borrow)]
    pub header: Header<'a>,
    pub child_frame_id: &'a str,
    pub pose: PoseWithCovariance,
    pub twist: TwistWithCovariance,
}

/// `geometry_msgs/PoseStamped`.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
pub struct PoseStamped<'a> {
    #[serde(borrow)]
    pub header: Header<'a>,
    pub pose: Pose,
}
