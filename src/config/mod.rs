//! The validated configuration every stage reads: `cli.toml` and command-line overrides become
//! one [`Config`] before any work starts.
//!
//! The repository's `cli.toml` is compiled in and is the single source of the defaults; a user
//! file is laid over it key by key, so it only needs the keys it changes.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::io::Role;

const DEFAULTS: &str = include_str!("../../cli.toml");

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read {path}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{origin}: {message}")]
    Parse { origin: String, message: String },
    #[error("{origin}: {key} = {value}: {rule}")]
    Invalid {
        origin: String,
        key: &'static str,
        value: String,
        rule: &'static str,
    },
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReferencePoint {
    /// [mean x, mean y, median z] of the lowest quarter of the mask's points (the paper's method).
    /// Observations carry both points; the back-end uses the one chosen.
    Base,
    /// Mean of all the mask's points (the ablation without `rd`).
    Centroid,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MotionCompensation {
    SparseOpticalFlow,
    None,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Perception {
    pub confidence_threshold: f64,
    pub iou_threshold: f64,
    pub allowed_classes: Vec<String>,
    pub depth_min: f64,
    pub depth_max: f64,
    pub min_points: usize,
    pub base_fraction: f64,
    pub base_height: f64,
    pub surface_to_axis: bool,
    pub reference_point: ReferencePoint,
    pub execution_provider: ExecutionProvider,
}

/// Where ONNX Runtime runs the segmentation model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum ExecutionProvider {
    /// The CPU (every onnxruntime has it).
    Cpu,
    /// An NVIDIA GPU through CUDA (the onnxruntime-gpu build, with CUDA and cuDNN installed).
    Cuda,
    /// An NVIDIA GPU through TensorRT (an onnxruntime built with it, with TensorRT installed).
    #[serde(rename = "tensorrt")]
    #[value(name = "tensorrt")]
    TensorRt,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FrameSelection {
    /// A frame when the camera moved or turned enough since the last perceived one.
    Motion,
    /// Every frame (the paper).
    Every,
}

/// Which RGB-D frames `vinept map` perceives.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Frames {
    pub selection: FrameSelection,
    pub min_distance: f64,
    pub min_angle: f64,
    pub max_interval: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Tracking {
    pub track_high_thresh: f64,
    pub track_low_thresh: f64,
    pub new_track_thresh: f64,
    pub track_buffer: u32,
    pub match_thresh: f64,
    pub fuse_score: bool,
    pub gmc_method: MotionCompensation,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Localization {
    pub keyframe_interval: f64,
    pub keyframe_distance: f64,
    pub gps_sigma_floor: f64,
    /// Where a fix's σ comes from: its NavSatFix covariance when filled, else
    /// `gps_sigma_by_status`; or always `gps_sigma_by_status`.
    pub gps_covariance_source: NoiseSource,
    pub gps_sigma_by_status: [f64; 3],
    pub gps_correlated_sigma: f64,
    pub gps_code_sigma: f64,
    pub gps_correlation_time: f64,
    pub gnss_gate_sigmas: f64,
    pub gnss_gate_floor: f64,
    pub gnss_gate_drift: f64,
    pub gnss_gate_reset: f64,
    pub attitude_sigma: f64,
    pub heading_source: HeadingSource,
    pub heading_sigma: f64,
    pub magnetic_declination: f64,
    pub hard_iron: [f64; 3],
    pub non_holonomic_sigma: f64,
    pub non_holonomic_huber: f64,
    /// σ of the wheels' distance between two keyframes: a floor (m) and a share of the distance
    /// (the slip that no scale explains).
    pub wheel_odometry_sigma_floor: f64,
    pub wheel_odometry_sigma_share: f64,
    /// A keyframe interval whose wheels' length misses the graph's move by more than this floor
    /// (m) plus this share of the move gets no wheel factor (counted).
    pub wheel_gate_floor: f64,
    pub wheel_gate_share: f64,
    /// Wheel odometry messages farther apart than this leave the keyframes between them
    /// without a wheel factor (counted), s.
    pub max_wheel_gap: f64,
    pub max_imu_gap: f64,
    pub initial_velocity_sigma: f64,
    pub orientation_tolerance: f64,
    pub start_course_distance: f64,
    pub start_heading_sigma: f64,
    pub gnss_antenna: [f64; 3],
    pub datum: Vec<f64>,
}

impl Localization {
    /// The configured ENU origin, None for the first valid fix.
    pub fn datum(&self) -> Option<crate::geo::Datum> {
        match self.datum[..] {
            [lat, lon, alt] => Some(crate::geo::Datum(crate::geo::Geodetic { lat, lon, alt })),
            _ => None,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HeadingSource {
    Ahrs,
    Magnetometer,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
/// Where a sensor's noise comes from: what its driver wrote in the messages, or the
/// configuration.
pub enum NoiseSource {
    Messages,
    Config,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Imu {
    /// Where the white-noise densities come from: the IMU messages' covariances when they are
    /// filled, else the two densities below; or always the densities below.
    pub noise_source: NoiseSource,
    pub accelerometer_noise_density: f64,
    pub gyroscope_noise_density: f64,
    /// What a real IMU does beyond its white noise and bias walk (scale factor, axis
    /// misalignment, vibration), taken as white noise of these densities added to the white
    /// noise's in quadrature.
    pub accelerometer_unmodelled_density: f64,
    pub gyroscope_unmodelled_density: f64,
    /// A gyroscope's error in proportion to its rate (scale factor, axis misalignment), as a
    /// share of the rate.
    pub gyroscope_scale_sigma: f64,
    pub accelerometer_bias_walk: f64,
    pub gyroscope_bias_walk: f64,
    pub accelerometer_bias_sigma: f64,
    pub gyroscope_bias_sigma: f64,
}

/// Online calibration: the quantities the graph estimates, each from a prior at its nominal value.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Calibration {
    /// Estimate how late the GNSS stamps are (s).
    pub gnss_time_offset: bool,
    pub gnss_time_offset_nominal: f64,
    pub gnss_time_offset_sigma: f64,
    /// Estimate where the GNSS antenna truly sits from its nominal (`/tf_static`) lever arm; the
    /// prior's σ per axis, m.
    pub gnss_lever_arm: bool,
    pub gnss_lever_arm_sigma: f64,
    /// Estimate how late the camera's stamps are (s).
    pub camera_time_offset: bool,
    pub camera_time_offset_nominal: f64,
    pub camera_time_offset_sigma: f64,
    /// With the time offset (alone it has no effect), estimate the camera clock's drift (the
    /// offset's growth per second); the prior's σ, ppm.
    pub camera_clock_drift: bool,
    pub camera_clock_drift_sigma: f64,
    /// Estimate where the camera truly sits from its nominal (`/tf_static`) mount; the prior's
    /// σ per axis, m.
    pub camera_translation: bool,
    pub camera_translation_sigma: f64,
    /// Estimate how the camera's mount is rotated from its nominal (`/tf_static`) one; the
    /// prior's σ per axis, degrees.
    pub camera_rotation: bool,
    pub camera_rotation_sigma: f64,
    /// Estimate the depth camera's scale (reported over true depth) from a prior at 1.
    pub depth_scale: bool,
    pub depth_scale_sigma: f64,
    /// Estimate the AHRS heading's bias as a random walk from a prior at zero: σ (rad) and
    /// walk (rad/√s).
    pub heading_bias: bool,
    pub heading_bias_sigma: f64,
    pub heading_bias_walk: f64,
    /// Estimate how the rover travels off base_link's x axis (the non-holonomic factor's
    /// assumption): the IMU's yaw and pitch misalignment to the wheels (σ, degrees), the
    /// tyres' side-slip per m/s² of lateral specific force (σ, degrees per m/s²).
    pub travel_direction: bool,
    pub travel_direction_sigma: f64,
    /// With it, whether the side-slip is estimated too (else the misalignment alone).
    pub side_slip: bool,
    pub side_slip_sigma: f64,
    /// Estimate the wheels' distance scale (true distance per distance the odometry reports)
    /// from a prior at 1 with this σ (a share).
    pub wheel_scale: bool,
    pub wheel_scale_sigma: f64,
}

impl Calibration {
    /// Whether the graph estimates any of the camera's calibrations.
    pub fn camera_calibrated(&self) -> bool {
        self.camera_time_offset
            || self.camera_translation
            || self.camera_rotation
            || self.depth_scale
    }
}

/// Which factor types go into the graph (the ablation switches beyond the paper's).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Factors {
    pub gnss: bool,
    /// The fixes that come between keyframes, placed through the preintegrated IMU motion.
    pub gnss_between_keyframes: bool,
    pub attitude: bool,
    pub heading: bool,
    pub non_holonomic: bool,
    /// The wheels' distance between keyframes, when the campaign has wheel odometry.
    pub wheel_odometry: bool,
    pub landmarks: bool,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Association {
    pub deferred_commitment: bool,
    pub mad_lambda: f64,
    pub merge_distance_trunk: f64,
    pub merge_distance_pole: f64,
    pub commit_after_lost: f64,
    pub min_observations: usize,
    pub point_sigma: f64,
    pub depth_sigma_coefficient: f64,
    pub bearing_range_huber: f64,
    pub axis_offset_trunk: f64,
    pub axis_offset_pole: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Refinement {
    pub enabled: bool,
    pub epsilon_factor: f64,
    pub zero_displacement_sigma: f64,
    pub min_samples: usize,
    pub fuse_clusters: bool,
    pub trajectory_covariance: bool,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rows {
    pub enabled: bool,
    pub gap: f64,
    pub min_landmarks: usize,
}

/// `vinept inventory`: the gaps of a row's planting pattern.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Inventory {
    pub tolerance: f64,
    pub min_trunks: usize,
}

/// `vinept diff` and `vinept merge`: one vineyard's maps from several campaigns.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Seasons {
    pub gate_pole: f64,
    pub gate_trunk: f64,
    pub moved_probability: f64,
    pub moved_min: f64,
    pub coverage: f64,
    pub lateral: f64,
    pub max_offset: f64,
    pub align_tolerance: f64,
    pub align_min_support: usize,
    pub default_sigma: f64,
    /// `vinept diff --old-recording/--new-recording`: the sight lines to the places a map lacks.
    pub sight_heights: [f64; 2],
    pub sight_half_width: f64,
    pub sight_range_tolerance: f64,
    pub sight_max_range: f64,
    pub sight_min_frames: u32,
    pub sight_standing_share: f64,
}

/// `vinept localize`: association with a prior map, the start, degraded GNSS, change hints.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Localize {
    pub gate_probability: f64,
    pub map_sigma: f64,
    pub model_sigma: f64,
    pub height_sigma: f64,
    pub start_sigma: f64,
    pub start_up_sigma: f64,
    pub start_yaw_sigma: f64,
    pub degraded_correlation_time: f64,
    pub change_range: f64,
    pub change_min_keyframes: usize,
    pub lock_tolerance: f64,
    pub lock_min_tracks: usize,
    pub lock_margin: usize,
    pub consistency_tolerance: f64,
    pub consistency_horizon: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Eval {
    pub gate_pole: f64,
    pub gate_trunk: f64,
}

/// The map picture (`map.png`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Plot {
    /// [east0, north0, east1, north1] of the magnified area, ENU m; empty: chosen automatically
    /// when there is ground truth (`output::plot::auto_inset`), else none.
    pub inset: Vec<f64>,
}

impl Plot {
    pub fn inset(&self) -> Option<crate::geo::EnuRect> {
        match self.inset[..] {
            [e0, n0, e1, n1] => Some(crate::geo::EnuRect {
                x: e0.min(e1)..e0.max(e1),
                y: n0.min(n1)..n0.max(n1),
            }),
            _ => None,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Isam2 {
    /// Per variable type, GTSAM's per-symbol thresholds, one per tangent component.
    pub pose_threshold: [f64; 6],
    pub velocity_threshold: [f64; 3],
    pub bias_threshold: [f64; 6],
    pub landmark_threshold: [f64; 3],
    pub time_offset_threshold: f64,
    pub clock_drift_threshold: f64,
    pub mount_translation_threshold: f64,
    pub mount_rotation_threshold: f64,
    pub depth_scale_threshold: f64,
    pub heading_bias_threshold: f64,
    pub travel_direction_threshold: f64,
    pub wheel_scale_threshold: f64,
    pub relinearize_skip: i32,
}

/// Topic names per role; empty means "pick automatically".
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Topics {
    pub color: String,
    pub depth: String,
    pub camera_info: String,
    pub imu: String,
    pub gnss: String,
    pub magnetometer: String,
    pub wheel_odometry: String,
    pub static_tf: String,
}

impl Topics {
    /// The roles the configuration fixes, as the reader's overrides.
    pub fn overrides(&self) -> BTreeMap<Role, String> {
        [
            (Role::Color, &self.color),
            (Role::Depth, &self.depth),
            (Role::CameraInfo, &self.camera_info),
            (Role::Imu, &self.imu),
            (Role::Gnss, &self.gnss),
            (Role::Magnetometer, &self.magnetometer),
            (Role::WheelOdometry, &self.wheel_odometry),
            (Role::StaticTf, &self.static_tf),
        ]
        .into_iter()
        .filter(|(_, name)| !name.is_empty())
        .map(|(role, name)| (role, name.clone()))
        .collect()
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Input {
    pub pair_tolerance: f64,
    pub max_stamp_offset: f64,
    pub max_image_pixels: u64,
    pub max_chunk_bytes: u64,
    pub gnss_fix_within: f64,
    pub min_imu_rate: f64,
    pub camera_translation: [f64; 3],
    pub camera_rotation_rpy: [f64; 3],
    pub base_frame: String,
}

impl Input {
    /// What the campaign's reader believes of its stated sizes.
    pub fn read_limits(&self) -> crate::io::ReadLimits {
        crate::io::ReadLimits {
            max_chunk_bytes: self.max_chunk_bytes,
        }
    }

    /// How the campaign's stream is read.
    pub fn stream(&self) -> crate::io::stream::StreamOptions {
        crate::io::stream::StreamOptions {
            pair_tolerance_ns: (self.pair_tolerance * 1e9).round() as u64,
            max_stamp_offset_ns: (self.max_stamp_offset * 1e9).round() as u64,
            limits: crate::io::sensors::ImageLimits {
                max_pixels: self.max_image_pixels,
            },
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    pub perception: Perception,
    pub frames: Frames,
    pub tracking: Tracking,
    pub localization: Localization,
    pub imu: Imu,
    pub factors: Factors,
    pub calibration: Calibration,
    pub association: Association,
    pub refinement: Refinement,
    pub rows: Rows,
    pub inventory: Inventory,
    pub seasons: Seasons,
    pub localize: Localize,
    pub eval: Eval,
    pub plot: Plot,
    pub isam2: Isam2,
    pub topics: Topics,
    pub input: Input,
    pub ground_truth: crate::landmarks::PropertyNames,
}

impl Default for Config {
    fn default() -> Self {
        Config::from_toml(DEFAULTS, "built-in cli.toml").expect("the built-in cli.toml is valid")
    }
}

/// Lays `overlay` over `base`, table by table.
fn merge(base: &mut toml::Table, overlay: toml::Table) {
    for (key, value) in overlay {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
}

impl Config {
    /// The defaults with the keys of `text` laid over them, validated. `origin` names the source
    /// in error messages.
    pub fn from_toml(text: &str, origin: &str) -> Result<Config, ConfigError> {
        let parse = |text: &str, origin: &str| {
            text.parse::<toml::Table>().map_err(|e| ConfigError::Parse {
                origin: origin.to_string(),
                message: e.to_string(),
            })
        };
        let mut table = parse(DEFAULTS, "built-in cli.toml")?;
        merge(&mut table, parse(text, origin)?);
        let config: Config =
            toml::Value::Table(table)
                .try_into()
                .map_err(|e: toml::de::Error| ConfigError::Parse {
                    origin: origin.to_string(),
                    message: e.to_string(),
                })?;
        config.validate(origin)?;
        Ok(config)
    }

    pub fn from_file(path: &Path) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Config::from_toml(&text, &path.display().to_string())
    }

    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a Config always serialises")
    }

    /// Checks every key against its rule; `origin` names where the values came from.
    pub fn validate(&self, origin: &str) -> Result<(), ConfigError> {
        let check = |ok: bool, key: &'static str, value: String, rule: &'static str| {
            if ok {
                Ok(())
            } else {
                Err(ConfigError::Invalid {
                    origin: origin.to_string(),
                    key,
                    value,
                    rule,
                })
            }
        };
        let unit = |x: f64| x > 0.0 && x <= 1.0;
        let positive = |x: f64| x > 0.0 && x.is_finite();
        let (p, l, a, r) = (
            &self.perception,
            &self.localization,
            &self.association,
            &self.refinement,
        );
        check(
            unit(p.confidence_threshold),
            "perception.confidence_threshold",
            p.confidence_threshold.to_string(),
            "must be in (0, 1]",
        )?;
        check(
            unit(p.iou_threshold),
            "perception.iou_threshold",
            p.iou_threshold.to_string(),
            "must be in (0, 1]",
        )?;
        check(
            !p.allowed_classes.is_empty(),
            "perception.allowed_classes",
            "[]".into(),
            "must name at least one class",
        )?;
        check(
            p.depth_min >= 0.0 && p.depth_min < p.depth_max && p.depth_max.is_finite(),
            "perception.depth_min",
            format!("{} (depth_max {})", p.depth_min, p.depth_max),
            "must satisfy 0 ≤ depth_min < depth_max < ∞",
        )?;
        check(
            p.min_points >= 1,
            "perception.min_points",
            p.min_points.to_string(),
            "must be at least 1",
        )?;
        check(
            unit(p.base_fraction),
            "perception.base_fraction",
            p.base_fraction.to_string(),
            "must be in (0, 1]",
        )?;
        check(
            p.base_height > 0.0,
            "perception.base_height",
            p.base_height.to_string(),
            "must be positive (inf: no limit, the paper's quarter alone)",
        )?;
        let t = &self.tracking;
        check(
            t.track_low_thresh <= t.track_high_thresh,
            "tracking.track_low_thresh",
            t.track_low_thresh.to_string(),
            "must not exceed track_high_thresh",
        )?;
        check(
            unit(t.match_thresh),
            "tracking.match_thresh",
            t.match_thresh.to_string(),
            "must be in (0, 1]",
        )?;
        for (key, value) in [
            ("localization.keyframe_interval", l.keyframe_interval),
            ("localization.keyframe_distance", l.keyframe_distance),
            ("localization.gps_sigma_floor", l.gps_sigma_floor),
            ("localization.gps_correlated_sigma", l.gps_correlated_sigma),
            ("localization.gps_code_sigma", l.gps_code_sigma),
            ("localization.gps_correlation_time", l.gps_correlation_time),
            ("localization.gnss_gate_sigmas", l.gnss_gate_sigmas),
            ("localization.gnss_gate_floor", l.gnss_gate_floor),
            ("localization.gnss_gate_drift", l.gnss_gate_drift),
            ("localization.gnss_gate_reset", l.gnss_gate_reset),
            ("localization.attitude_sigma", l.attitude_sigma),
            ("localization.heading_sigma", l.heading_sigma),
            ("localization.non_holonomic_sigma", l.non_holonomic_sigma),
            ("localization.non_holonomic_huber", l.non_holonomic_huber),
            (
                "localization.wheel_odometry_sigma_floor",
                l.wheel_odometry_sigma_floor,
            ),
            (
                "localization.wheel_odometry_sigma_share",
                l.wheel_odometry_sigma_share,
            ),
            ("localization.max_wheel_gap", l.max_wheel_gap),
            ("localization.wheel_gate_floor", l.wheel_gate_floor),
            ("localization.wheel_gate_share", l.wheel_gate_share),
            ("localization.max_imu_gap", l.max_imu_gap),
            (
                "localization.initial_velocity_sigma",
                l.initial_velocity_sigma,
            ),
            (
                "localization.orientation_tolerance",
                l.orientation_tolerance,
            ),
            (
                "localization.start_course_distance",
                l.start_course_distance,
            ),
            ("localization.start_heading_sigma", l.start_heading_sigma),
            (
                "imu.accelerometer_noise_density",
                self.imu.accelerometer_noise_density,
            ),
            (
                "imu.gyroscope_noise_density",
                self.imu.gyroscope_noise_density,
            ),
            (
                "imu.accelerometer_bias_walk",
                self.imu.accelerometer_bias_walk,
            ),
            ("imu.gyroscope_bias_walk", self.imu.gyroscope_bias_walk),
            (
                "imu.accelerometer_bias_sigma",
                self.imu.accelerometer_bias_sigma,
            ),
            ("imu.gyroscope_bias_sigma", self.imu.gyroscope_bias_sigma),
            (
                "calibration.gnss_time_offset_sigma",
                self.calibration.gnss_time_offset_sigma,
            ),
            (
                "calibration.gnss_lever_arm_sigma",
                self.calibration.gnss_lever_arm_sigma,
            ),
            (
                "calibration.camera_time_offset_sigma",
                self.calibration.camera_time_offset_sigma,
            ),
            (
                "calibration.camera_clock_drift_sigma",
                self.calibration.camera_clock_drift_sigma,
            ),
            (
                "calibration.camera_translation_sigma",
                self.calibration.camera_translation_sigma,
            ),
            (
                "calibration.camera_rotation_sigma",
                self.calibration.camera_rotation_sigma,
            ),
            (
                "calibration.depth_scale_sigma",
                self.calibration.depth_scale_sigma,
            ),
            (
                "calibration.heading_bias_sigma",
                self.calibration.heading_bias_sigma,
            ),
            (
                "calibration.heading_bias_walk",
                self.calibration.heading_bias_walk,
            ),
            (
                "calibration.travel_direction_sigma",
                self.calibration.travel_direction_sigma,
            ),
            (
                "calibration.side_slip_sigma",
                self.calibration.side_slip_sigma,
            ),
            (
                "calibration.wheel_scale_sigma",
                self.calibration.wheel_scale_sigma,
            ),
            ("association.commit_after_lost", a.commit_after_lost),
            ("association.point_sigma", a.point_sigma),
            ("association.mad_lambda", a.mad_lambda),
            ("association.merge_distance_trunk", a.merge_distance_trunk),
            ("association.merge_distance_pole", a.merge_distance_pole),
            ("refinement.epsilon_factor", r.epsilon_factor),
            (
                "refinement.zero_displacement_sigma",
                r.zero_displacement_sigma,
            ),
            ("rows.gap", self.rows.gap),
            ("inventory.tolerance", self.inventory.tolerance),
            ("seasons.gate_pole", self.seasons.gate_pole),
            ("seasons.gate_trunk", self.seasons.gate_trunk),
            ("seasons.moved_min", self.seasons.moved_min),
            ("seasons.coverage", self.seasons.coverage),
            ("seasons.lateral", self.seasons.lateral),
            ("seasons.max_offset", self.seasons.max_offset),
            ("seasons.align_tolerance", self.seasons.align_tolerance),
            ("seasons.default_sigma", self.seasons.default_sigma),
            ("seasons.sight_half_width", self.seasons.sight_half_width),
            (
                "seasons.sight_range_tolerance",
                self.seasons.sight_range_tolerance,
            ),
            ("seasons.sight_max_range", self.seasons.sight_max_range),
            ("localize.map_sigma", self.localize.map_sigma),
            ("localize.model_sigma", self.localize.model_sigma),
            ("localize.height_sigma", self.localize.height_sigma),
            ("localize.start_sigma", self.localize.start_sigma),
            ("localize.start_up_sigma", self.localize.start_up_sigma),
            ("localize.start_yaw_sigma", self.localize.start_yaw_sigma),
            (
                "localize.degraded_correlation_time",
                self.localize.degraded_correlation_time,
            ),
            ("localize.change_range", self.localize.change_range),
            ("localize.lock_tolerance", self.localize.lock_tolerance),
            (
                "localize.consistency_tolerance",
                self.localize.consistency_tolerance,
            ),
            (
                "localize.consistency_horizon",
                self.localize.consistency_horizon,
            ),
            ("eval.gate_pole", self.eval.gate_pole),
            ("eval.gate_trunk", self.eval.gate_trunk),
            ("input.pair_tolerance", self.input.pair_tolerance),
            ("input.max_stamp_offset", self.input.max_stamp_offset),
            ("input.gnss_fix_within", self.input.gnss_fix_within),
            ("input.min_imu_rate", self.input.min_imu_rate),
            ("frames.min_distance", self.frames.min_distance),
            ("frames.min_angle", self.frames.min_angle),
            ("frames.max_interval", self.frames.max_interval),
        ] {
            check(
                positive(value),
                key,
                value.to_string(),
                "must be positive and finite",
            )?;
        }
        for (key, nominal) in [
            (
                "calibration.gnss_time_offset_nominal",
                self.calibration.gnss_time_offset_nominal,
            ),
            (
                "calibration.camera_time_offset_nominal",
                self.calibration.camera_time_offset_nominal,
            ),
        ] {
            check(
                nominal.abs() <= 1.0,
                key,
                nominal.to_string(),
                "must be within ±1 s (a stamp farther off is a clock, not a latency: input.max_stamp_offset)",
            )?;
        }
        check(
            self.localize.lock_min_tracks >= 2,
            "localize.lock_min_tracks",
            self.localize.lock_min_tracks.to_string(),
            "must be at least 2 (one track fits some landmark under many shifts)",
        )?;
        check(
            self.localize.gate_probability > 0.0 && self.localize.gate_probability < 1.0,
            "localize.gate_probability",
            self.localize.gate_probability.to_string(),
            "must be in (0, 1)",
        )?;
        check(
            self.seasons.moved_probability > 0.0 && self.seasons.moved_probability < 1.0,
            "seasons.moved_probability",
            self.seasons.moved_probability.to_string(),
            "must be in (0, 1)",
        )?;
        let [low, high] = self.seasons.sight_heights;
        check(
            low.is_finite() && high.is_finite() && low >= 0.0 && low < high,
            "seasons.sight_heights",
            format!("{:?}", self.seasons.sight_heights),
            "must be [low, high] with 0 ≤ low < high",
        )?;
        check(
            self.seasons.sight_standing_share > 0.0 && self.seasons.sight_standing_share <= 1.0,
            "seasons.sight_standing_share",
            self.seasons.sight_standing_share.to_string(),
            "must be in (0, 1]",
        )?;
        check(
            self.seasons.sight_min_frames >= 1,
            "seasons.sight_min_frames",
            self.seasons.sight_min_frames.to_string(),
            "must be at least 1",
        )?;
        check(
            self.seasons.align_min_support >= 2,
            "seasons.align_min_support",
            self.seasons.align_min_support.to_string(),
            "must be at least 2 (one landmark fits some landmark under many shifts)",
        )?;
        check(
            self.inventory.tolerance < 0.5,
            "inventory.tolerance",
            self.inventory.tolerance.to_string(),
            "must be below 0.5 (of a spacing): any distance is within half a spacing of a whole number",
        )?;
        check(
            self.inventory.min_trunks >= 2,
            "inventory.min_trunks",
            self.inventory.min_trunks.to_string(),
            "must be at least 2 (a spacing needs two trunks)",
        )?;
        check(
            a.depth_sigma_coefficient >= 0.0 && a.depth_sigma_coefficient.is_finite(),
            "association.depth_sigma_coefficient",
            a.depth_sigma_coefficient.to_string(),
            "must be finite and not negative",
        )?;
        for (key, v) in [
            (
                "imu.accelerometer_unmodelled_density",
                self.imu.accelerometer_unmodelled_density,
            ),
            (
                "imu.gyroscope_unmodelled_density",
                self.imu.gyroscope_unmodelled_density,
            ),
            ("imu.gyroscope_scale_sigma", self.imu.gyroscope_scale_sigma),
        ] {
            check(
                v >= 0.0 && v.is_finite(),
                key,
                v.to_string(),
                "must be finite and not negative",
            )?;
        }
        check(
            a.bearing_range_huber >= 0.0 && a.bearing_range_huber.is_finite(),
            "association.bearing_range_huber",
            a.bearing_range_huber.to_string(),
            "must be finite and not negative (0: no robust kernel)",
        )?;
        for (key, v) in [
            ("association.axis_offset_trunk", a.axis_offset_trunk),
            ("association.axis_offset_pole", a.axis_offset_pole),
        ] {
            check(
                (0.0..=0.5).contains(&v),
                key,
                v.to_string(),
                "must be in [0, 0.5] m",
            )?;
        }
        check(
            a.min_observations >= 1,
            "association.min_observations",
            a.min_observations.to_string(),
            "must be at least 1",
        )?;
        check(
            r.min_samples >= 1,
            "refinement.min_samples",
            r.min_samples.to_string(),
            "must be at least 1",
        )?;
        check(
            l.gps_sigma_by_status.iter().all(|&x| positive(x)),
            "localization.gps_sigma_by_status",
            format!("{:?}", l.gps_sigma_by_status),
            "must all be positive and finite",
        )?;
        let datum_ok = match l.datum[..] {
            [] => true,
            [lat, lon, alt] => lat.abs() <= 90.0 && lon.abs() <= 180.0 && alt.is_finite(),
            _ => false,
        };
        let inset_ok = match self.plot.inset[..] {
            [] => true,
            [e0, n0, e1, n1] => {
                [e0, n0, e1, n1].iter().all(|v| v.is_finite())
                    && (e1 - e0).abs() >= 1e-3
                    && (n1 - n0).abs() >= 1e-3
            }
            _ => false,
        };
        check(
            inset_ok,
            "plot.inset",
            format!("{:?}", self.plot.inset),
            "must be [] or [east0, north0, east1, north1], finite, sides of 1 mm or more",
        )?;
        check(
            datum_ok,
            "localization.datum",
            format!("{:?}", l.datum),
            "must be [] or [lat, lon, alt] with |lat| ≤ 90°, |lon| ≤ 180°",
        )?;
        check(
            l.magnetic_declination.abs() <= 180.0,
            "localization.magnetic_declination",
            l.magnetic_declination.to_string(),
            "must be in [-180, 180] degrees",
        )?;
        for (key, v) in [
            ("input.camera_translation", self.input.camera_translation),
            ("input.camera_rotation_rpy", self.input.camera_rotation_rpy),
            ("localization.hard_iron", l.hard_iron),
            ("localization.gnss_antenna", l.gnss_antenna),
        ] {
            check(
                v.iter().all(|x| x.is_finite()),
                key,
                format!("{v:?}"),
                "must be finite",
            )?;
        }
        let i = &self.isam2;
        for (key, values) in [
            ("isam2.pose_threshold", &i.pose_threshold[..]),
            ("isam2.velocity_threshold", &i.velocity_threshold[..]),
            ("isam2.bias_threshold", &i.bias_threshold[..]),
            ("isam2.landmark_threshold", &i.landmark_threshold[..]),
            (
                "isam2.time_offset_threshold",
                std::slice::from_ref(&i.time_offset_threshold),
            ),
            (
                "isam2.clock_drift_threshold",
                std::slice::from_ref(&i.clock_drift_threshold),
            ),
            (
                "isam2.mount_translation_threshold",
                std::slice::from_ref(&i.mount_translation_threshold),
            ),
            (
                "isam2.mount_rotation_threshold",
                std::slice::from_ref(&i.mount_rotation_threshold),
            ),
            (
                "isam2.depth_scale_threshold",
                std::slice::from_ref(&i.depth_scale_threshold),
            ),
            (
                "isam2.heading_bias_threshold",
                std::slice::from_ref(&i.heading_bias_threshold),
            ),
            (
                "isam2.travel_direction_threshold",
                std::slice::from_ref(&i.travel_direction_threshold),
            ),
            (
                "isam2.wheel_scale_threshold",
                std::slice::from_ref(&i.wheel_scale_threshold),
            ),
        ] {
            check(
                values.iter().all(|&v| v > 0.0 && v.is_finite()),
                key,
                format!("{values:?}"),
                "must all be positive and finite",
            )?;
        }
        check(
            !self.calibration.side_slip || self.calibration.travel_direction,
            "calibration.side_slip",
            "true".to_string(),
            "needs calibration.travel_direction = true (the side-slip is a part of the direction of travel)",
        )?;
        check(
            self.input.max_image_pixels >= 1,
            "input.max_image_pixels",
            self.input.max_image_pixels.to_string(),
            "must be at least 1",
        )?;
        check(
            self.input.max_chunk_bytes >= 1 << 20,
            "input.max_chunk_bytes",
            self.input.max_chunk_bytes.to_string(),
            "must be at least 1 MiB (writers use chunks of a few MB)",
        )?;
        check(
            self.isam2.relinearize_skip >= 1,
            "isam2.relinearize_skip",
            self.isam2.relinearize_skip.to_string(),
            "must be at least 1",
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_defaults_are_the_papers() {
        let c = Config::default();
        assert_eq!(c.perception.confidence_threshold, 0.8);
        assert_eq!(c.perception.base_fraction, 0.25);
        assert_eq!(c.perception.reference_point, ReferencePoint::Base);
        assert_eq!(c.association.mad_lambda, 1.5);
        assert_eq!(c.association.merge_distance_trunk, 0.5);
        assert_eq!(c.association.merge_distance_pole, 1.0);
        assert_eq!(c.refinement.epsilon_factor, 0.5);
        assert!(c.association.deferred_commitment && c.refinement.enabled);
    }

    #[test]
    fn a_user_file_changes_only_its_keys() {
        let c = Config::from_toml("[association]\nmad_lambda = 2.0\n", "user.toml").unwrap();
        assert_eq!(c.association.mad_lambda, 2.0);
        assert_eq!(c.association.merge_distance_pole, 1.0);
        assert_eq!(c.perception, Config::default().perception);
    }

    #[test]
    fn unknown_keys_and_bad_values_are_named() {
        let e = Config::from_toml("[association]\nmad_lamda = 2.0\n", "user.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("user.toml:") && e.contains("mad_lamda"),
            "{e}"
        );
        let e = Config::from_toml("[perception]\nconfidence_threshold = 1.5\n", "user.toml")
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "user.toml: perception.confidence_threshold = 1.5: must be in (0, 1]"
        );
        let e = Config::from_toml("[perception]\ndepth_min = 9.0\n", "u.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("perception.depth_min"), "{e}");
        let e = Config::from_toml("[localization]\ndatum = [44.5, 11.35]\n", "u.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("localization.datum"), "{e}");
        let c =
            Config::from_toml("[localization]\ndatum = [44.5, 11.35, 40.0]\n", "u.toml").unwrap();
        assert_eq!(
            c.localization.datum().map(|d| (d.0.lat, d.0.lon, d.0.alt)),
            Some((44.5, 11.35, 40.0))
        );
        assert_eq!(Config::default().localization.datum(), None);
        let e = Config::from_toml("[perception]\nreference_point = \"top\"\n", "u.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("top"), "{e}");
        // Not offered: compensation from the robot's own motion (see cli.toml).
        let e = Config::from_toml("[tracking]\ngmc_method = \"robot_motion\"\n", "u.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("robot_motion") && e.contains("sparse_optical_flow"),
            "{e}"
        );
        assert_eq!(Config::default().plot.inset(), None);
        let c = Config::from_toml("[plot]\ninset = [12.0, 4.0, 4.0, 0.0]\n", "u.toml").unwrap();
        assert_eq!(
            c.plot.inset(),
            Some(crate::geo::EnuRect {
                x: 4.0..12.0,
                y: 0.0..4.0
            })
        );
        for bad in [
            "[1.0, 2.0, 3.0]",
            "[0.0, 0.0, 0.0, 4.0]",
            "[0.0, 0.0, 8.0, nan]",
        ] {
            let e = Config::from_toml(&format!("[plot]\ninset = {bad}\n"), "u.toml")
                .unwrap_err()
                .to_string();
            assert!(e.contains("plot.inset"), "{e}");
        }
    }

    #[test]
    fn a_side_slip_without_the_direction_of_travel_is_refused() {
        let e = Config::from_toml(
            "[calibration]\ntravel_direction = false\nside_slip = true\n",
            "u.toml",
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("calibration.side_slip") && e.contains("travel_direction"),
            "{e}"
        );
        assert!(Config::from_toml("[calibration]\nside_slip = true\n", "u.toml").is_ok());
    }

    #[test]
    fn round_trips_through_toml() {
        let c = Config::default();
        assert_eq!(Config::from_toml(&c.to_toml(), "round trip").unwrap(), c);
    }
}
