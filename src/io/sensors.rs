//! ROS messages turned into the plain sensor data the pipeline works on: colour images as RGB,
//! depth as metres (invalid = NaN), intrinsics, IMU samples with "not provided" covariances
//! made explicit, GNSS fixes with their status, magnetic field, static transforms.
// Decoders of recorded bytes: a bad recording is an error, never a panic.
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)
)]

use image::RgbImage;
use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

use super::ros::msgs;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SensorError {
    #[error("unsupported image encoding {0:?} (colour: rgb8, bgr8, rgba8, bgra8, mono8, mono16; depth: 16UC1, mono16 in mm, 32FC1 in m)")]
    UnsupportedEncoding(String),
    #[error("image {width}×{height} with step {step}: {reason}")]
    BadLayout {
        width: u32,
        height: u32,
        step: u32,
        reason: String,
    },
    #[error("compressed image ({format}): {reason}")]
    Compressed { format: String, reason: String },
    #[error("image {width}×{height} is larger than input.max_image_pixels ({limit} pixels)")]
    TooLarge { width: u64, height: u64, limit: u64 },
}

/// The largest image a decoder accepts, so that a header's claimed size never reserves memory
/// the payload does not back (a corrupt 100000 × 100000 header, a PNG bomb).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ImageLimits {
    pub max_pixels: u64,
}

impl ImageLimits {
    /// Whether an image of this size may be decoded at all.
    pub fn check(&self, width: u64, height: u64) -> Result<(), SensorError> {
        if width == 0 || height == 0 {
            return Err(SensorError::BadLayout {
                width: width as u32,
                height: height as u32,
                step: 0,
                reason: "an image has no pixels".into(),
            });
        }
        match width.checked_mul(height) {
            Some(n) if n <= self.max_pixels => Ok(()),
            _ => Err(SensorError::TooLarge {
                width,
                height,
                limit: self.max_pixels,
            }),
        }
    }

    /// Decodes a JPEG or PNG after reading only its header for the size, with the decoder's
    /// own allocation capped at what that size needs.
    fn decode(
        &self,
        data: &[u8],
        format: Option<image::ImageFormat>,
    ) -> Result<image::DynamicImage, String> {
        let reader = || -> Result<image::ImageReader<std::io::Cursor<&[u8]>>, String> {
            let cursor = std::io::Cursor::new(data);
            match format {
                Some(f) => Ok(image::ImageReader::with_format(cursor, f)),
                None => image::ImageReader::new(cursor)
                    .with_guessed_format()
                    .map_err(|e| e.to_string()),
            }
        };
        let (width, height) = reader()?.into_dimensions().map_err(|e| e.to_string())?;
        self.check(width.into(), height.into())
            .map_err(|e| e.to_string())?;
        let mut reader = reader()?;
        reader.limits(Self::decoder_limits(width, height));
        reader.decode().map_err(|e| e.to_string())
    }

    /// What a decoder may allocate for an image of this (checked) size: up to 16-bit RGBA per
    /// pixel, and its row buffers.
    pub fn decoder_limits(width: u32, height: u32) -> image::Limits {
        let mut limits = image::Limits::default();
        limits.max_alloc = Some(u64::from(width) * u64::from(height) * 8 + (1 << 20));
        limits
    }
}

/// A colour frame, RGB.
#[derive(Clone, Debug, PartialEq)]
pub struct ColorImage {
    /// Header stamp, ns.
    pub stamp: u64,
    pub image: RgbImage,
}

/// A depth frame in metres, row-major; NaN where the sensor gave no measurement.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthImage {
    pub stamp: u64,
    pub width: u32,
    pub height: u32,
    pub meters: Vec<f32>,
}

impl DepthImage {
    /// NaN outside the image, as where the sensor gave no measurement.
    pub fn at(&self, u: u32, v: u32) -> f32 {
        if u >= self.width {
            return f32::NAN;
        }
        self.meters
            .get(v as usize * self.width as usize + u as usize)
            .copied()
            .unwrap_or(f32::NAN)
    }
}

/// Pinhole intrinsics of the colour camera (`sensor_msgs/CameraInfo`).
#[derive(Clone, Debug, PartialEq)]
pub struct CameraIntrinsics {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub distortion_model: String,
    pub distortion: Vec<f64>,
    /// The optical frame the intrinsics belong to (`header.frame_id`), to find its extrinsic.
    pub frame_id: String,
}

impl From<&msgs::CameraInfo<'_>> for CameraIntrinsics {
    fn from(m: &msgs::CameraInfo<'_>) -> Self {
        CameraIntrinsics {
            width: m.width,
            height: m.height,
            fx: m.k[0],
            fy: m.k[4],
            cx: m.k[2],
            cy: m.k[5],
            distortion_model: m.distortion_model.to_string(),
            distortion: m.d.clone(),
            frame_id: m.header.frame_id.trim_start_matches('/').to_string(),
        }
    }
}

/// A covariance as ROS sends it: element 0 = -1 means "not provided", all zeros "unknown".
fn covariance(c: &[f64; 9]) -> Option<Matrix3<f64>> {
    if c[0] == -1.0 || c.iter().all(|&x| x == 0.0) {
        None
    } else {
        Some(Matrix3::from_row_slice(c))
    }
}

fn vector(v: &msgs::Vector3) -> Vector3<f64> {
    Vector3::new(v.x, v.y, v.z)
}

/// One IMU / AHRS sample in the IMU frame.
#[derive(Clone, Debug, PartialEq)]
pub struct ImuSample {
    pub stamp: u64,
    /// AHRS orientation (sensor frame in the world frame), when the driver provides it.
    pub orientation: Option<UnitQuaternion<f64>>,
    pub orientation_covariance: Option<Matrix3<f64>>,
    pub angular_velocity: Vector3<f64>,
    pub angular_velocity_covariance: Option<Matrix3<f64>>,
    pub linear_acceleration: Vector3<f64>,
    pub linear_acceleration_covariance: Option<Matrix3<f64>>,
    /// The IMU's frame (`header.frame_id`).
    pub frame_id: String,
}

impl From<&msgs::Imu<'_>> for ImuSample {
    fn from(m: &msgs::Imu<'_>) -> Self {
        let q = m.orientation;
        let provided =
            m.orientation_covariance[0] != -1.0 && (q.x, q.y, q.z, q.w) != (0.0, 0.0, 0.0, 0.0);
        ImuSample {
            stamp: m.header.stamp.nanos(),
            orientation: provided
                .then(|| UnitQuaternion::from_quaternion(Quaternion::new(q.w, q.x, q.y, q.z))),
            orientation_covariance: covariance(&m.orientation_covariance),
            angular_velocity: vector(&m.angular_velocity),
            angular_velocity_covariance: covariance(&m.angular_velocity_covariance),
            linear_acceleration: vector(&m.linear_acceleration),
            linear_acceleration_covariance: covariance(&m.linear_acceleration_covariance),
            frame_id: m.header.frame_id.trim_start_matches('/').to_string(),
        }
    }
}

/// `sensor_msgs/NavSatStatus.status`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FixStatus {
    NoFix,
    Fix,
    /// Satellite-based augmentation.
    Sbas,
    /// Ground-based augmentation: RTK.
    Gbas,
}

/// `sensor_msgs/NavSatFix.position_covariance_type`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CovarianceType {
    Unknown,
    Approximated,
    DiagonalKnown,
    Known,
}

/// One GNSS fix, WGS84.
#[derive(Clone, Debug, PartialEq)]
pub struct GnssFix {
    pub stamp: u64,
    pub status: FixStatus,
    pub latitude: f64,
    pub longitude: f64,
    pub altitude: f64,
    /// ENU covariance in m², when the receiver reports one.
    pub covariance: Option<Matrix3<f64>>,
    pub covariance_type: CovarianceType,
    /// The antenna's frame (`header.frame_id`).
    pub frame_id: String,
}

impl From<&msgs::NavSatFix<'_>> for GnssFix {
    fn from(m: &msgs::NavSatFix<'_>) -> Self {
        let status = match m.status.status {
            s if s < 0 => FixStatus::NoFix,
            0 => FixStatus::Fix,
            1 => FixStatus::Sbas,
            _ => FixStatus::Gbas,
        };
        let covariance_type = match m.position_covariance_type {
            1 => CovarianceType::Approximated,
            2 => CovarianceType::DiagonalKnown,
            3 => CovarianceType::Known,
            _ => CovarianceType::Unknown,
        };
        GnssFix {
            stamp: m.header.stamp.nanos(),
            status,
            latitude: m.latitude,
            longitude: m.longitude,
            altitude: m.altitude,
            covariance: (covariance_type != CovarianceType::Unknown)
                .then(|| Matrix3::from_row_slice(&m.position_covariance)),
            covariance_type,
            frame_id: m.header.frame_id.trim_start_matches('/').to_string(),
        }
    }
}

/// Magnetic field in the sensor frame, tesla.
#[derive(Clone, Debug, PartialEq)]
pub struct MagneticSample {
    pub stamp: u64,
    pub field: Vector3<f64>,
    pub covariance: Option<Matrix3<f64>>,
}

impl From<&msgs::MagneticField<'_>> for MagneticSample {
    fn from(m: &msgs::MagneticField<'_>) -> Self {
        MagneticSample {
            stamp: m.header.stamp.nanos(),
            field: vector(&m.magnetic_field),
            covariance: covariance(&m.magnetic_field_covariance),
        }
    }
}

/// One wheel-odometry message (`nav_msgs/Odometry` of a base controller): the twist its
/// encoders measure, in the child frame, and the planar pose it integrated from them.
#[derive(Clone, Debug, PartialEq)]
pub struct WheelSample {
    pub stamp: u64,
    /// Speed along and across the child frame's x axis, m/s; yaw rate about its z, rad/s.
    pub forward: f64,
    pub lateral: f64,
    pub yaw_rate: f64,
    /// The integrated pose in the odometry frame: x, y (m) and yaw (rad).
    pub position: [f64; 2],
    pub yaw: f64,
    /// The odometry frame (`header.frame_id`) and the robot's (`child_frame_id`).
    pub frame_id: String,
    pub child_frame_id: String,
}

impl From<&msgs::Odometry<'_>> for WheelSample {
    fn from(m: &msgs::Odometry<'_>) -> Self {
        let p = &m.pose.pose;
        let q = p.orientation;
        let orientation = UnitQuaternion::from_quaternion(Quaternion::new(q.w, q.x, q.y, q.z));
        let t = &m.twist.twist;
        WheelSample {
            stamp: m.header.stamp.nanos(),
            forward: t.linear.x,
            lateral: t.linear.y,
            yaw_rate: t.angular.z,
            position: [p.position.x, p.position.y],
            yaw: orientation.euler_angles().2,
            frame_id: m.header.frame_id.trim_start_matches('/').to_string(),
            child_frame_id: m.child_frame_id.trim_start_matches('/').to_string(),
        }
    }
}

/// A transform `parent → child`: a point in the child frame maps to `rotation · p + translation`
/// in the parent frame.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameTransform {
    pub parent: String,
    pub child: String,
    pub translation: Vector3<f64>,
    pub rotation: UnitQuaternion<f64>,
}

impl From<&msgs::TransformStamped<'_>> for FrameTransform {
    fn from(t: &msgs::TransformStamped<'_>) -> Self {
        let q = t.transform.rotation;
        FrameTransform {
            parent: t.header.frame_id.trim_start_matches('/').to_string(),
            child: t.child_frame_id.trim_start_matches('/').to_string(),
            translation: vector(&t.transform.translation),
            rotation: UnitQuaternion::from_quaternion(Quaternion::new(q.w, q.x, q.y, q.z)),
        }
    }
}

/// Row `v` of an uncompressed image after checking `step` and the buffer's length.
/// Checked before anything is allocated: the size against the limits, the step against the
/// width, the payload against step × height.
fn rows<'a>(
    m: &'a msgs::Image<'_>,
    bytes_per_pixel: u32,
    limits: &ImageLimits,
) -> Result<impl Iterator<Item = &'a [u8]> + 'a, SensorError> {
    let bad = |reason: String| SensorError::BadLayout {
        width: m.width,
        height: m.height,
        step: m.step,
        reason,
    };
    limits.check(m.width.into(), m.height.into())?;
    let row_bytes = u64::from(m.width) * u64::from(bytes_per_pixel);
    if u64::from(m.step) < row_bytes {
        return Err(bad(format!(
            "step is shorter than width × {bytes_per_pixel} bytes"
        )));
    }
    let need = u64::from(m.step) * u64::from(m.height);
    if (m.data.len() as u64) < need {
        return Err(bad(format!(
            "{} data bytes, step × height needs {need}",
            m.data.len()
        )));
    }
    // Both fit in usize now: they are at most the payload's length.
    let (step, row_bytes) = (m.step as usize, row_bytes as usize);
    Ok(m.data
        .chunks_exact(step)
        .take(m.height as usize)
        .map(move |r| r.get(..row_bytes).unwrap_or(r)))
}

/// The first `N` bytes of a pixel (`chunks_exact` hands over at least that many).
fn pixel<const N: usize>(p: &[u8]) -> [u8; N] {
    p.first_chunk::<N>().copied().unwrap_or([0; N])
}

fn u16_at(bytes: &[u8], big_endian: bool) -> u16 {
    let b = pixel::<2>(bytes);
    if big_endian {
        u16::from_be_bytes(b)
    } else {
        u16::from_le_bytes(b)
    }
}

/// A colour frame from `sensor_msgs/Image` (with row padding and byte order honoured).
pub fn color_from_image(
    m: &msgs::Image<'_>,
    limits: &ImageLimits,
) -> Result<ColorImage, SensorError> {
    let (bpp, to_rgb): (u32, fn(&[u8], bool) -> [u8; 3]) = match m.encoding {
        "rgb8" | "rgba8" => (if m.encoding == "rgb8" { 3 } else { 4 }, |p, _| {
            pixel::<3>(p)
        }),
        "bgr8" | "bgra8" => (if m.encoding == "bgr8" { 3 } else { 4 }, |p, _| {
            let [b, g, r] = pixel::<3>(p);
            [r, g, b]
        }),
        "mono8" => (1, |p, _| [pixel::<1>(p)[0]; 3]),
        "mono16" => (2, |p, be| [(u16_at(p, be) >> 8) as u8; 3]),
        other => return Err(SensorError::UnsupportedEncoding(other.to_string())),
    };
    let big_endian = m.is_bigendian != 0;
    let rows = rows(m, bpp, limits)?;
    let mut pixels = Vec::with_capacity(m.width as usize * m.height as usize * 3);
    for row in rows {
        for p in row.chunks_exact(bpp as usize) {
            pixels.extend(to_rgb(p, big_endian));
        }
    }
    let image =
        RgbImage::from_raw(m.width, m.height, pixels).ok_or_else(|| SensorError::BadLayout {
            width: m.width,
            height: m.height,
            step: m.step,
            reason: "rows do not fill the image".into(),
        })?;
    Ok(ColorImage {
        stamp: m.header.stamp.nanos(),
        image,
    })
}

/// A colour frame from `sensor_msgs/CompressedImage` (JPEG or PNG).
pub fn color_from_compressed(
    m: &msgs::CompressedImage<'_>,
    limits: &ImageLimits,
) -> Result<ColorImage, SensorError> {
    let image = limits
        .decode(m.data, None)
        .map_err(|reason| SensorError::Compressed {
            format: m.format.to_string(),
            reason,
        })?
        .to_rgb8();
    Ok(ColorImage {
        stamp: m.header.stamp.nanos(),
        image,
    })
}

fn valid_or_nan(meters: f32) -> f32 {
    if meters.is_finite() && meters > 0.0 {
        meters
    } else {
        f32::NAN
    }
}

/// A depth frame from `sensor_msgs/Image`: 16UC1 / mono16 in millimetres, 32FC1 in metres.
pub fn depth_from_image(
    m: &msgs::Image<'_>,
    limits: &ImageLimits,
) -> Result<DepthImage, SensorError> {
    let big_endian = m.is_bigendian != 0;
    let bytes_per_pixel = match m.encoding {
        "16UC1" | "mono16" => 2,
        "32FC1" => 4,
        other => return Err(SensorError::UnsupportedEncoding(other.to_string())),
    };
    let rows = rows(m, bytes_per_pixel, limits)?;
    let mut meters = Vec::with_capacity(m.width as usize * m.height as usize);
    match bytes_per_pixel {
        2 => {
            for row in rows {
                meters.extend(
                    row.chunks_exact(2)
                        .map(|p| valid_or_nan(u16_at(p, big_endian) as f32 / 1000.0)),
                );
            }
        }
        _ => {
            for row in rows {
                meters.extend(row.chunks_exact(4).map(|p| {
                    let b = pixel::<4>(p);
                    valid_or_nan(if big_endian {
                        f32::from_be_bytes(b)
                    } else {
                        f32::from_le_bytes(b)
                    })
                }));
            }
        }
    }
    Ok(DepthImage {
        stamp: m.header.stamp.nanos(),
        width: m.width,
        height: m.height,
        meters,
    })
}

/// A per-pixel instance image (16UC1 / mono16): the simulator's ground truth on
/// `/vinept/gt/instances`, landmark id + 1 per pixel, 0 for none.
#[derive(Clone, Debug, PartialEq)]
pub struct InstanceImage {
    pub stamp: u64,
    pub width: u32,
    pub height: u32,
    /// Row-major, `width × height`.
    pub ids: Vec<u16>,
}

pub fn instances_from_image(
    m: &msgs::Image<'_>,
    limits: &ImageLimits,
) -> Result<InstanceImage, SensorError> {
    let big_endian = m.is_bigendian != 0;
    let ids = match m.encoding {
        "16UC1" | "mono16" => rows(m, 2, limits)?
            .flat_map(|row| row.chunks_exact(2).map(|p| u16_at(p, big_endian)))
            .collect(),
        other => return Err(SensorError::UnsupportedEncoding(other.to_string())),
    };
    Ok(InstanceImage {
        stamp: m.header.stamp.nanos(),
        width: m.width,
        height: m.height,
        ids,
    })
}

/// A depth frame from image_transport's `compressedDepth` format: a 12-byte header (format
/// enum, two quantisation parameters as f32) and a 16-bit PNG holding millimetres (16UC1) or
/// quantised inverse depth (32FC1: depth = a / (value − b)).
pub fn depth_from_compressed(
    m: &msgs::CompressedImage<'_>,
    limits: &ImageLimits,
) -> Result<DepthImage, SensorError> {
    let err = |reason: String| SensorError::Compressed {
        format: m.format.to_string(),
        reason,
    };
    if !m.format.contains("compressedDepth") {
        return Err(err("not a compressedDepth image".into()));
    }
    if m.format.contains("rvl") {
        return Err(err(
            "RVL-coded compressedDepth is not supported; republish with png".into(),
        ));
    }
    let (header, png) = m
        .data
        .split_first_chunk::<12>()
        .ok_or_else(|| err("shorter than its 12-byte header".into()))?;
    let [_, _, _, _, a0, a1, a2, a3, b0, b1, b2, b3] = *header;
    let (a, b) = (
        f32::from_le_bytes([a0, a1, a2, a3]),
        f32::from_le_bytes([b0, b1, b2, b3]),
    );
    let decoded = limits
        .decode(png, Some(image::ImageFormat::Png))
        .map_err(err)?;
    let gray = decoded.to_luma16();
    let inverse = m.format.trim_start().starts_with("32FC1");
    let meters = gray
        .as_raw()
        .iter()
        .map(|&v| match (inverse, v) {
            (_, 0) => f32::NAN,
            (true, v) => valid_or_nan(a / (v as f32 - b)),
            (false, v) => v as f32 / 1000.0,
        })
        .collect();
    Ok(DepthImage {
        stamp: m.header.stamp.nanos(),
        width: gray.width(),
        height: gray.height(),
        meters,
    })
}

// The other way: sensor data as the ROS messages a driver publishes (the simulator writes them).

/// A header stamp from nanoseconds.
pub fn stamp(ns: u64) -> msgs::Time {
    msgs::Time {
        sec: (ns / 1_000_000_000) as i32,
        nanosec: (ns % 1_000_000_000) as u32,
    }
}

fn to_vector(v: &Vector3<f64>) -> msgs::Vector3 {
    msgs::Vector3 {
        x: v.x,
        y: v.y,
        z: v.z,
    }
}

pub fn quaternion(q: &UnitQuaternion<f64>) -> msgs::Quaternion {
    msgs::Quaternion {
        x: q.i,
        y: q.j,
        z: q.k,
        w: q.w,
    }
}

/// A row-major covariance; `absent` in its first element when there is none (ROS: −1 = no
/// orientation estimate, 0 = unknown).
fn to_covariance(c: &Option<Matrix3<f64>>, absent: f64) -> [f64; 9] {
    match c {
        Some(m) => std::array::from_fn(|i| m[(i / 3, i % 3)]),
        None => {
            let mut out = [0.0; 9];
            out[0] = absent;
            out
        }
    }
}

impl ImuSample {
    /// The message a driver publishes for this sample, the inverse of `From<&msgs::Imu>`.
    pub fn to_msg<'a>(&self, frame: &'a str) -> msgs::Imu<'a> {
        let s = self;
        msgs::Imu {
            header: msgs::Header {
                stamp: stamp(s.stamp),
                frame_id: frame,
            },
            orientation: quaternion(&s.orientation.unwrap_or_default()),
            orientation_covariance: to_covariance(&s.orientation_covariance, -1.0),
            angular_velocity: to_vector(&s.angular_velocity),
            angular_velocity_covariance: to_covariance(&s.angular_velocity_covariance, 0.0),
            linear_acceleration: to_vector(&s.linear_acceleration),
            linear_acceleration_covariance: to_covariance(&s.linear_acceleration_covariance, 0.0),
        }
    }
}

impl MagneticSample {
    pub fn to_msg<'a>(&self, frame: &'a str) -> msgs::MagneticField<'a> {
        let s = self;
        msgs::MagneticField {
            header: msgs::Header {
                stamp: stamp(s.stamp),
                frame_id: frame,
            },
            magnetic_field: to_vector(&s.field),
            magnetic_field_covariance: to_covariance(&s.covariance, 0.0),
        }
    }
}

impl GnssFix {
    /// The message as nmea_navsat_driver publishes it, the inverse of `From<&msgs::NavSatFix>`.
    pub fn to_msg<'a>(&self, frame: &'a str) -> msgs::NavSatFix<'a> {
        let f = self;
        let status = match f.status {
            FixStatus::NoFix => -1,
            FixStatus::Fix => 0,
            FixStatus::Sbas => 1,
            FixStatus::Gbas => 2,
        };
        let covariance_type = match f.covariance_type {
            CovarianceType::Unknown => 0,
            CovarianceType::Approximated => 1,
            CovarianceType::DiagonalKnown => 2,
            CovarianceType::Known => 3,
        };
        msgs::NavSatFix {
            header: msgs::Header {
                stamp: stamp(f.stamp),
                frame_id: frame,
            },
            // GPS + Galileo, as a dual-constellation RTK receiver reports.
            status: msgs::NavSatStatus {
                status,
                service: 1 | 8,
            },
            latitude: f.latitude,
            longitude: f.longitude,
            altitude: f.altitude,
            position_covariance: to_covariance(&f.covariance, 0.0),
            position_covariance_type: covariance_type,
        }
    }
}

/// The diagonal a ROS 2 diff_drive_controller publishes with every odometry message unless
/// configured otherwise (`pose_covariance_diagonal`, `twist_covariance_diagonal`): fixed
/// placeholders, not estimates.
const WHEEL_COVARIANCE_DIAGONAL: [f64; 6] = [0.001, 0.001, 0.001, 0.001, 0.001, 0.01];

impl WheelSample {
    /// The message as a diff_drive_controller publishes it, the inverse of
    /// `From<&msgs::Odometry>`.
    pub fn to_msg(&self) -> msgs::Odometry<'_> {
        let s = self;
        // Row-major 6 × 6: the diagonal is every 7th element.
        let mut diagonal = [0.0; 36];
        for (d, v) in diagonal
            .iter_mut()
            .step_by(7)
            .zip(WHEEL_COVARIANCE_DIAGONAL)
        {
            *d = v;
        }
        msgs::Odometry {
            header: msgs::Header {
                stamp: stamp(s.stamp),
                frame_id: &s.frame_id,
            },
            child_frame_id: &s.child_frame_id,
            pose: msgs::PoseWithCovariance {
                pose: msgs::Pose {
                    position: msgs::Vector3 {
                        x: s.position[0],
                        y: s.position[1],
                        ..Default::default()
                    },
                    orientation: quaternion(&UnitQuaternion::from_euler_angles(0.0, 0.0, s.yaw)),
                },
                covariance: diagonal,
            },
            twist: msgs::TwistWithCovariance {
                twist: msgs::Twist {
                    linear: msgs::Vector3 {
                        x: s.forward,
                        y: s.lateral,
                        ..Default::default()
                    },
                    angular: msgs::Vector3 {
                        z: s.yaw_rate,
                        ..Default::default()
                    },
                },
                covariance: diagonal,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use msgs::{Header, Image, Time};

    const LIMITS: ImageLimits = ImageLimits {
        max_pixels: 1_000_000,
    };

    fn image<'a>(
        encoding: &'a str,
        width: u32,
        height: u32,
        step: u32,
        big: bool,
        data: &'a [u8],
    ) -> Image<'a> {
        Image {
            header: Header {
                stamp: Time { sec: 3, nanosec: 5 },
                frame_id: "cam",
            },
            height,
            width,
            encoding,
            is_bigendian: u8::from(big),
            step,
            data,
        }
    }

    #[test]
    fn sensor_samples_survive_the_round_trip_through_their_messages() {
        let cov = Some(Matrix3::from_diagonal(&Vector3::new(1e-4, 2e-4, 3e-4)));
        let imu = ImuSample {
            stamp: 1_700_000_000_123_456_789,
            orientation: Some(UnitQuaternion::from_euler_angles(0.1, -0.2, 1.3)),
            orientation_covariance: cov,
            angular_velocity: Vector3::new(0.01, -0.02, 0.3),
            angular_velocity_covariance: cov,
            linear_acceleration: Vector3::new(0.1, 0.2, 9.81),
            linear_acceleration_covariance: cov,
            frame_id: "imu_link".into(),
        };
        let back = ImuSample::from(&imu.to_msg("imu_link"));
        assert_eq!(back.stamp, imu.stamp);
        assert!(
            back.orientation
                .unwrap()
                .angle_to(&imu.orientation.unwrap())
                < 1e-12
        );
        assert_eq!(
            (
                back.angular_velocity,
                back.linear_acceleration,
                back.orientation_covariance
            ),
            (imu.angular_velocity, imu.linear_acceleration, cov)
        );
        // No AHRS estimate: ROS says so with −1 in the first covariance element.
        let bare = ImuSample {
            orientation: None,
            orientation_covariance: None,
            ..imu.clone()
        };
        assert_eq!(bare.to_msg("imu_link").orientation_covariance[0], -1.0);
        assert_eq!(ImuSample::from(&bare.to_msg("imu_link")).orientation, None);
        let fix = GnssFix {
            stamp: 5,
            status: FixStatus::Gbas,
            latitude: 44.5,
            longitude: 11.35,
            altitude: 40.0,
            covariance: cov,
            covariance_type: CovarianceType::DiagonalKnown,
            frame_id: "gps_link".into(),
        };
        assert_eq!(GnssFix::from(&fix.to_msg("gps_link")), fix);
        let mag = MagneticSample {
            stamp: 7,
            field: Vector3::new(2.3e-5, 0.0, -4.2e-5),
            covariance: cov,
        };
        assert_eq!(MagneticSample::from(&mag.to_msg("imu_link")), mag);
    }

    #[test]
    fn colour_encodings_with_row_padding() {
        // 2×2, rows padded to 8 bytes; pixel (x, y) = [10x + y, 100, 200].
        let rgb = [
            0, 100, 200, 10, 100, 200, 0xEE, 0xEE, 1, 100, 200, 11, 100, 200, 0xEE, 0xEE,
        ];
        let img = color_from_image(&image("rgb8", 2, 2, 8, false, &rgb), &LIMITS).unwrap();
        assert_eq!(img.image.get_pixel(1, 1).0, [11, 100, 200]);
        assert_eq!(img.stamp, 3_000_000_005);
        let bgr: Vec<u8> = rgb
            .chunks(8)
            .flat_map(|r| [r[2], r[1], r[0], r[5], r[4], r[3], 0, 0])
            .collect();
        assert_eq!(
            color_from_image(&image("bgr8", 2, 2, 8, false, &bgr), &LIMITS).unwrap(),
            img
        );
        let rgba = [
            0, 100, 200, 255, 10, 100, 200, 255, 1, 100, 200, 255, 11, 100, 200, 255,
        ];
        assert_eq!(
            color_from_image(&image("rgba8", 2, 2, 8, false, &rgba), &LIMITS).unwrap(),
            img
        );
        let err = color_from_image(&image("yuv422", 2, 2, 8, false, &rgb), &LIMITS).unwrap_err();
        assert!(err.to_string().contains("\"yuv422\""));
        let err = color_from_image(&image("rgb8", 2, 3, 8, false, &rgb), &LIMITS).unwrap_err();
        assert!(
            err.to_string()
                .contains("16 data bytes, step × height needs 24"),
            "{err}"
        );
    }

    #[test]
    fn instance_ids_either_byte_order_and_padded_rows() {
        // 2 × 2 with a step of 6 bytes: 2 bytes of padding per row are skipped.
        let rows = |to: fn(u16) -> [u8; 2]| -> Vec<u8> {
            [[0u16, 301], [65535, 2]]
                .iter()
                .flat_map(|r| r.iter().flat_map(move |&v| to(v)).chain([9, 9]))
                .collect()
        };
        for (data, big) in [
            (rows(u16::to_le_bytes), false),
            (rows(u16::to_be_bytes), true),
        ] {
            let i = instances_from_image(&image("16UC1", 2, 2, 6, big, &data), &LIMITS).unwrap();
            assert_eq!((i.width, i.height, i.ids), (2, 2, vec![0, 301, 65535, 2]));
        }
        assert!(matches!(
            instances_from_image(&image("rgb8", 2, 2, 6, false, &[0; 12]), &LIMITS),
            Err(SensorError::UnsupportedEncoding(_))
        ));
    }

    #[test]
    fn depth_in_millimetres_and_metres_either_byte_order() {
        let le: Vec<u8> = [1500u16, 0, 65535, 7]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        let be: Vec<u8> = [1500u16, 0, 65535, 7]
            .iter()
            .flat_map(|v| v.to_be_bytes())
            .collect();
        for (data, big) in [(&le, false), (&be, true)] {
            let d = depth_from_image(&image("16UC1", 2, 2, 4, big, data), &LIMITS).unwrap();
            assert_eq!(d.at(0, 0), 1.5);
            assert!(d.at(1, 0).is_nan(), "0 mm means no measurement");
            assert_eq!(d.at(0, 1), 65.535);
            assert_eq!(d.at(1, 1), 0.007);
        }
        let f: Vec<u8> = [2.5f32, f32::NAN, -1.0, 0.0]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        let d = depth_from_image(&image("32FC1", 2, 2, 8, false, &f), &LIMITS).unwrap();
        assert_eq!(d.at(0, 0), 2.5);
        assert!(d.meters[1..].iter().all(|m| m.is_nan()), "{:?}", d.meters);
    }

    #[test]
    fn compressed_colour_jpeg_and_png() {
        let mut original = RgbImage::new(16, 8);
        for (x, y, p) in original.enumerate_pixels_mut() {
            *p = image::Rgb([(x * 16) as u8, (y * 32) as u8, 128]);
        }
        let header = Header {
            stamp: Time { sec: 2, nanosec: 0 },
            frame_id: "cam",
        };
        for (format, kind) in [
            ("jpeg", image::ImageFormat::Jpeg),
            ("rgb8; png compressed bgr8", image::ImageFormat::Png),
        ] {
            let mut bytes = std::io::Cursor::new(Vec::new());
            original.write_to(&mut bytes, kind).unwrap();
            let data = bytes.into_inner();
            let m = msgs::CompressedImage {
                header: header.clone(),
                format,
                data: &data,
            };
            let decoded = color_from_compressed(&m, &LIMITS).unwrap();
            assert_eq!(decoded.image.dimensions(), (16, 8));
            let worst = decoded
                .image
                .pixels()
                .zip(original.pixels())
                .flat_map(|(a, b)| (0..3).map(move |c| a[c].abs_diff(b[c])))
                .max()
                .unwrap();
            // PNG is lossless; JPEG at the encoder's default quality stays within a few levels.
            assert!(
                worst
                    <= if kind == image::ImageFormat::Png {
                        0
                    } else {
                        24
                    },
                "{format}: worst channel error {worst}"
            );
        }
        let m = msgs::CompressedImage {
            header,
            format: "jpeg",
            data: b"not a jpeg",
        };
        assert!(color_from_compressed(&m, &LIMITS)
            .unwrap_err()
            .to_string()
            .starts_with("compressed image (jpeg)"));
    }

    #[test]
    fn compressed_depth_png_in_both_quantisations() {
        use image::{ImageBuffer, Luma};
        let encode = |values: [u16; 4]| {
            let img: ImageBuffer<Luma<u16>, Vec<u16>> =
                ImageBuffer::from_raw(2, 2, values.to_vec()).unwrap();
            let mut png = std::io::Cursor::new(Vec::new());
            img.write_to(&mut png, image::ImageFormat::Png).unwrap();
            png.into_inner()
        };
        let with_header = |a: f32, b: f32, png: Vec<u8>| {
            let mut d = 0i32.to_le_bytes().to_vec();
            d.extend(a.to_le_bytes());
            d.extend(b.to_le_bytes());
            d.extend(png);
            d
        };
        let header = Header {
            stamp: Time { sec: 1, nanosec: 0 },
            frame_id: "cam",
        };
        let mm = with_header(0.0, 0.0, encode([1200, 0, 3000, 500]));
        let m = msgs::CompressedImage {
            header: header.clone(),
            format: "16UC1; compressedDepth",
            data: &mm,
        };
        let d = depth_from_compressed(&m, &LIMITS).unwrap();
        assert_eq!((d.at(0, 0), d.at(0, 1), d.at(1, 1)), (1.2, 3.0, 0.5));
        assert!(d.at(1, 0).is_nan());
        // Inverse depth: depth = a / (v - b); a = 100, b = -20: v = 30 → 2 m.
        let inv = with_header(100.0, -20.0, encode([30, 0, 180, 80]));
        let m = msgs::CompressedImage {
            header: header.clone(),
            format: "32FC1; compressedDepth png",
            data: &inv,
        };
        let d = depth_from_compressed(&m, &LIMITS).unwrap();
        assert_eq!((d.at(0, 0), d.at(0, 1), d.at(1, 1)), (2.0, 0.5, 1.0));
        let m = msgs::CompressedImage {
            header,
            format: "16UC1; compressedDepth rvl",
            data: &mm,
        };
        assert!(depth_from_compressed(&m, &LIMITS)
            .unwrap_err()
            .to_string()
            .contains("RVL"));
    }

    #[test]
    fn a_claimed_size_the_payload_does_not_back_is_refused_before_anything_is_allocated() {
        // 100000² rgb8 would reserve 30 GB; the limit refuses it from the header alone.
        let err = color_from_image(
            &image("rgb8", 100_000, 100_000, 300_000, false, &[0; 12]),
            &LIMITS,
        )
        .unwrap_err();
        assert_eq!(
            err,
            SensorError::TooLarge {
                width: 100_000,
                height: 100_000,
                limit: 1_000_000
            }
        );
        let err = depth_from_image(
            &image("16UC1", u32::MAX, u32::MAX, u32::MAX, false, &[0; 12]),
            &LIMITS,
        )
        .unwrap_err();
        assert!(matches!(err, SensorError::TooLarge { .. }), "{err}");
        // Within the limit, the payload is checked against step × height before the pixels are.
        let err = color_from_image(&image("rgb8", 1000, 1000, 3000, false, &[0; 12]), &LIMITS)
            .unwrap_err();
        assert!(
            err.to_string()
                .contains("12 data bytes, step × height needs 3000000"),
            "{err}"
        );
        let err = color_from_image(&image("rgb8", 0, 0, 0, false, &[]), &LIMITS).unwrap_err();
        assert!(err.to_string().contains("no pixels"), "{err}");
    }

    #[test]
    fn a_png_bomb_is_refused_from_its_header() {
        // 4000 × 4000 black pixels compress to a few hundred kB and would decode to 48 MB.
        let mut png = std::io::Cursor::new(Vec::new());
        RgbImage::new(4000, 4000)
            .write_to(&mut png, image::ImageFormat::Png)
            .unwrap();
        let data = png.into_inner();
        assert!(data.len() < 1_000_000, "{} bytes", data.len());
        let header = Header {
            stamp: Time { sec: 1, nanosec: 0 },
            frame_id: "cam",
        };
        let m = msgs::CompressedImage {
            header: header.clone(),
            format: "png",
            data: &data,
        };
        let err = color_from_compressed(&m, &LIMITS).unwrap_err();
        assert!(
            err.to_string()
                .contains("4000×4000 is larger than input.max_image_pixels (1000000 pixels)"),
            "{err}"
        );
        let mut depth = vec![0u8; 12];
        depth.extend(&data);
        let m = msgs::CompressedImage {
            header,
            format: "16UC1; compressedDepth",
            data: &depth,
        };
        assert!(depth_from_compressed(&m, &LIMITS)
            .unwrap_err()
            .to_string()
            .contains("larger than input.max_image_pixels"));
    }

    proptest::proptest! {
        /// Whatever a header claims and whatever the payload holds, a decoder answers with an
        /// image or an error, never a panic or an allocation the payload does not back.
        #[test]
        fn decoders_never_panic(width in proptest::prop_oneof![0u32..8, proptest::num::u32::ANY], height in proptest::prop_oneof![0u32..8, proptest::num::u32::ANY],
                                step in proptest::prop_oneof![0u32..40, proptest::num::u32::ANY], encoding in 0usize..9, big in proptest::bool::ANY,
                                data in proptest::collection::vec(proptest::num::u8::ANY, 0..256)) {
            let encoding = ["rgb8", "bgr8", "rgba8", "bgra8", "mono8", "mono16", "16UC1", "32FC1", "yuv422"][encoding];
            let m = image(encoding, width, height, step, big, &data);
            if let Ok(c) = color_from_image(&m, &LIMITS) {
                proptest::prop_assert_eq!(c.image.dimensions(), (width, height));
            }
            if let Ok(d) = depth_from_image(&m, &LIMITS) {
                proptest::prop_assert_eq!(d.meters.len() as u64, u64::from(width) * u64::from(height));
            }
            let _ = instances_from_image(&m, &LIMITS);
            let header = Header { stamp: Time { sec: 1, nanosec: 0 }, frame_id: "cam" };
            for format in ["jpeg", "png", "16UC1; compressedDepth", "32FC1; compressedDepth png"] {
                let c = msgs::CompressedImage { header: header.clone(), format, data: &data };
                let _ = color_from_compressed(&c, &LIMITS);
                let _ = depth_from_compressed(&c, &LIMITS);
            }
        }
    }
}
