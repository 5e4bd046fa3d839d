//! Robot localisation (paper §III-D1): keyframes on an iSAM2 factor graph with IMU
//! preintegration between them, and per keyframe the RTK-GPS position (with the antenna's lever
//! arm), the AHRS attitude, the heading and the non-holonomic factor. A fix that comes between
//! keyframes is placed through the IMU motion preintegrated since the keyframe before it, so a
//! 5–10 Hz receiver is used in full while keyframes stay half a second apart. When the campaign
//! has wheel odometry, its twist is integrated and between each two keyframes the length the
//! wheels rolled enters as a wheel factor, with the wheels' distance scale as a variable. The
//! fixes' time offset and the antenna's offset from its nominal lever arm may be variables too
//! (`calibration.gnss_time_offset`, `calibration.gnss_lever_arm`), each shared by every fix.
//!
//! Sensor samples must arrive in stamp order. The graph starts at a valid GNSS fix with the
//! rover's orientation from, in order: an AHRS orientation of that instant; roll and pitch from
//! gravity (the accelerometer) with the heading from the magnetometer; or roll and pitch from
//! gravity with the heading from the fixes' course, once they have moved `start_course_distance`
//! (whose displacement over time also gives the starting velocity). A localisation against a
//! prior map may start instead at a given pose (`Localizer::start_at`), with roll and pitch from
//! the AHRS or gravity, and needs no fix at all. Until then samples are counted, not used. An AHRS orientation serves a keyframe only within `orientation_tolerance`
//! of it; without one that keyframe has no attitude or heading factor, and the skip is counted.

use gtsam_sys::{
    FactorGraph, Factorization, GnssCalibration, ImuBias, ImuParams, Isam2, Isam2Params, Key,
    NavState, NoiseModel, Preintegration, RobustKernel, Values,
};
use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use super::MappingError;
use crate::config::{Config, HeadingSource, NoiseSource};
use crate::geo::{Datum, Geodetic};
use crate::io::sensors::{FixStatus, GnssFix, ImuSample, MagneticSample, WheelSample};

/// Where the sensors sit on the robot (`base_link`).
#[derive(Clone, Debug, PartialEq)]
pub struct SensorMounts {
    /// base_link → IMU frame; only its rotation is applied to the samples (an IMU off the centre
    /// of rotation would see centripetal terms, which the rovers' slow turns keep small).
    pub imu: Isometry3<f64>,
    /// The GNSS antenna's position in base_link, m.
    pub gnss_antenna: Vector3<f64>,
}

/// A sample, rotated into base_link.
#[derive(Clone, Copy, Debug)]
struct Motion {
    acceleration: Vector3<f64>,
    angular_velocity: Vector3<f64>,
}

/// One keyframe of the graph.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Keyframe {
    pub index: u64,
    pub stamp: u64,
    pub gnss: bool,
}

/// The IMU's white-noise densities, from its messages' covariances or from the configuration.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ImuNoise {
    pub source: NoiseSource,
    /// m/s²/√Hz and rad/s/√Hz: the square roots of the covariances' mean diagonals.
    pub accelerometer_noise_density: f64,
    pub gyroscope_noise_density: f64,
    /// The configuration's densities for what the IMU does beyond its model, added in
    /// quadrature to the two above for preintegration.
    pub accelerometer_unmodelled_density: f64,
    pub gyroscope_unmodelled_density: f64,
    /// The configuration's share of the rate for the gyroscope's scale factor and misalignment.
    pub gyroscope_scale_sigma: f64,
}

/// What became of the localisation inputs.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct LocalizationTally {
    pub imu_samples: u64,
    pub imu_before_start: u64,
    /// Samples whose stamp did not advance (repeated or earlier than the previous one).
    pub imu_out_of_order: u64,
    /// IMU intervals longer than `max_imu_gap`, bridged by holding the last sample.
    pub imu_gaps: u64,
    pub longest_imu_gap_s: f64,
    pub imu_without_orientation: u64,
    /// Keyframes without an AHRS orientation of their instant: no attitude factor, or no
    /// heading factor.
    pub attitude_skipped: u64,
    pub heading_skipped: u64,
    /// Where the first keyframe's orientation came from.
    pub start: Option<StartOrientation>,
    /// The IMU white noise preintegration used, and where it came from.
    pub imu_noise: Option<ImuNoise>,
    pub gnss_fixes: u64,
    pub gnss_used: u64,
    pub gnss_no_fix: u64,
    pub gnss_before_start: u64,
    /// Valid fixes that fell between keyframes (keyframes are taken at most every
    /// `keyframe_distance` / `keyframe_interval`).
    pub gnss_between_keyframes: u64,
    /// Those of them placed in the graph through the IMU motion preintegrated since the
    /// keyframe before (`factors.gnss_between_keyframes`); the others were left out by the
    /// consistency gate or by the switch.
    pub gnss_preintegrated: u64,
    pub gnss_invalid: u64,
    /// Fixes without a usable covariance: σ by status from the configuration.
    pub gnss_without_covariance: u64,
    /// Fixes whose σ came from `gps_sigma_by_status`: those without a covariance, or every fix
    /// when `gps_covariance_source = "config"`.
    pub gnss_sigma_by_status: u64,
    /// RTK float fixes (a differential status with a σ above `gps_correlated_sigma`) and code
    /// solutions (single-point or SBAS with a σ above `gps_code_sigma`): their error is
    /// correlated over seconds, so they were down-weighted.
    pub gnss_correlated: u64,
    /// The largest variance factor applied to one of them.
    pub gnss_correlated_inflation: f64,
    /// Fixes farther from the IMU's prediction than the consistency gate allows (a wrong fix
    /// claiming RTK accuracy, a jump, a spike): no factor; the first of them for the report.
    pub gnss_rejected: u64,
    pub first_gnss_rejected: Option<String>,
    /// Runs of rejected fixes longer than `gnss_gate_reset`, ended by taking the fix: the
    /// prediction, not the receiver, had drifted.
    pub gnss_gate_resets: u64,
    /// The longest time between two keyframes with a GNSS factor, bridged by the IMU, s.
    pub longest_gnss_gap_s: f64,
    pub magnetometer_samples: u64,
    pub wheel_samples: u64,
    /// Wheel odometry messages whose stamp did not advance.
    pub wheel_out_of_order: u64,
    /// Intervals between wheel odometry messages longer than `max_wheel_gap`, and the
    /// keyframes in them, which got no wheel factor.
    pub wheel_gaps: u64,
    pub keyframes_in_wheel_gaps: u64,
    /// Wheel factors in the graph (one between each two keyframes the odometry covered).
    pub wheel_factors: u64,
    /// Intervals whose wheels disagreed with the graph's move by more than the gate
    /// (`localization.wheel_gate_*`: a wheel spinning in mud, a stuck encoder, a driver whose
    /// twist is not the wheels'): no factor; the first of them for the report.
    pub wheel_rejected: u64,
    pub first_wheel_rejected: Option<String>,
    /// The odometry's child frame when it is not base_link (or base_footprint, below it): its
    /// x axis was taken as base_link's.
    pub wheel_frame_not_base: Option<String>,
    pub keyframes: u64,
    pub keyframes_without_gnss: u64,
    /// Wall time of each iSAM2 update, s.
    #[serde(skip)]
    pub update_times: Vec<f64>,
}

/// Where the first keyframe's orientation came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StartOrientation {
    /// The AHRS orientation of that instant.
    Ahrs,
    /// Roll and pitch from gravity, heading from the magnetometer.
    GravityMagnetometer,
    /// Roll and pitch from gravity, heading from the course of the fixes.
    GravityCourse,
    /// A pose the user gave (`vinept localize --start`): its position and heading, with roll and
    /// pitch from the AHRS or from gravity.
    Given,
}

/// A start the user gives instead of a GNSS fix: where base_link stands in the ENU frame of the
/// datum, its heading (rad, counter-clockwise from east) and how well each is known.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StartPose {
    pub position: Vector3<f64>,
    pub yaw: f64,
    /// σ of east and north, of up, and of the heading (m, m, rad).
    pub sigma_horizontal: f64,
    pub sigma_up: f64,
    pub sigma_yaw: f64,
}

impl LocalizationTally {
    /// What the localiser assumed or left out, one line each, for the terminal and the report.
    pub fn warnings(&self, config: &Config) -> Vec<String> {
        let l = self;
        let mut warnings = Vec::new();
        if l.imu_gaps > 0 || l.imu_out_of_order > 0 {
            warnings.push(format!("IMU: {} gaps over the limit (longest {:.2} s, bridged), {} samples out of order (skipped)", l.imu_gaps, l.longest_imu_gap_s, l.imu_out_of_order));
        }
        if l.keyframes_without_gnss > 0 {
            warnings.push(format!("{} keyframes without a GNSS fix, bridged by the IMU (longest gap between fixes {:.1} s)", l.keyframes_without_gnss, l.longest_gnss_gap_s));
        }
        match l.start {
            Some(StartOrientation::GravityMagnetometer) => warnings.push("no AHRS orientation at the start: roll and pitch from gravity, heading from the magnetometer".into()),
            Some(StartOrientation::GravityCourse) => {
                warnings.push(format!("no AHRS orientation at the start: roll and pitch from gravity, heading from the course of the fixes (after {} fixes)", l.gnss_before_start))
            }
            _ => {}
        }
        if l.attitude_skipped > 0 || l.heading_skipped > 0 {
            warnings.push(format!(
                "{} of {} keyframes without an AHRS orientation of their instant (localization.orientation_tolerance): no attitude factor; {} without a heading factor",
                l.attitude_skipped, l.keyframes, l.heading_skipped
            ));
        }
        if config.imu.noise_source == NoiseSource::Messages
            && l.imu_noise
                .as_ref()
                .is_some_and(|n| n.source == NoiseSource::Config)
        {
            warnings.push("the IMU messages carry no covariances: noise densities from [imu] of the configuration".to_string());
        }
        if l.gnss_without_covariance > 0 {
            warnings.push(format!("{} of {} fixes without a covariance: σ from localization.gps_sigma_by_status by their status", l.gnss_without_covariance, l.gnss_fixes));
        }
        if l.gnss_rejected > 0 || l.gnss_gate_resets > 0 {
            // A run that ends by taking the fix means the prediction, not the receiver, had
            // drifted: with a sound receiver, the IMU errs beyond the noise it was given.
            let drifted = if l.gnss_gate_resets > 0 {
                " (there the IMU's prediction had drifted beyond its σ: if the receiver is sound, the IMU is noisier than its model, [imu] *_unmodelled_density)"
            } else {
                ""
            };
            warnings.push(format!(
                "{} of {} fixes left out, inconsistent with the IMU's prediction (localization.gnss_gate_*); {} runs of them ended by taking the fix{drifted}; the first: {}",
                l.gnss_rejected,
                l.gnss_fixes,
                l.gnss_gate_resets,
                l.first_gnss_rejected.as_deref().unwrap_or("-")
            ));
        }
        if l.gnss_correlated > 0 {
            let c = &config.localization;
            warnings.push(format!(
                "{} of {} fixes were RTK float or code solutions (GBAS status with a horizontal σ above localization.gps_correlated_sigma = {} m, other statuses above gps_code_sigma = {} m): taken as correlated over {} s and their variance multiplied by up to {:.0}",
                l.gnss_correlated, l.gnss_fixes, c.gps_correlated_sigma, c.gps_code_sigma, c.gps_correlation_time, l.gnss_correlated_inflation
            ));
        }
        if l.wheel_gaps > 0 || l.wheel_out_of_order > 0 {
            warnings.push(format!(
                "wheel odometry: {} gaps longer than localization.max_wheel_gap ({} keyframes in them without a wheel factor), {} messages out of order (skipped)",
                l.wheel_gaps, l.keyframes_in_wheel_gaps, l.wheel_out_of_order
            ));
        }
        if l.wheel_rejected > 0 {
            warnings.push(format!(
                "{} of {} wheel odometry intervals left out, inconsistent with the graph's motion (localization.wheel_gate_*); the first: {}",
                l.wheel_rejected,
                l.wheel_rejected + l.wheel_factors,
                l.first_wheel_rejected.as_deref().unwrap_or("-")
            ));
        }
        if let Some(frame) = &l.wheel_frame_not_base {
            warnings.push(format!("the wheel odometry is of frame {frame:?}, not base_link: its x axis was taken as base_link's"));
        }
        warnings
    }
}

/// Everything the localiser needs from the configuration.
#[derive(Clone, Debug)]
pub struct LocalizationParams {
    keyframe_interval_ns: u64,
    keyframe_distance: f64,
    gps_sigma_floor: f64,
    gps_covariance_source: NoiseSource,
    gps_sigma_by_status: [f64; 3],
    gps_correlated_sigma: f64,
    gps_code_sigma: f64,
    /// How long an RTK float solution's error persists, s.
    gps_correlation_time: f64,
    gnss_gate: GnssGate,
    attitude_sigma: f64,
    heading_source: HeadingSource,
    heading_sigma: f64,
    declination: f64,
    hard_iron: Vector3<f64>,
    non_holonomic_sigma: f64,
    non_holonomic_huber: f64,
    max_imu_gap_ns: u64,
    initial_velocity_sigma: f64,
    orientation_tolerance_ns: u64,
    start_course_distance: f64,
    start_heading_sigma: f64,
    /// Preintegration's noise; its white-noise covariances hold the unmodelled densities too.
    imu: ImuParams,
    imu_noise_source: NoiseSource,
    /// The configuration's white-noise densities and unmodelled densities, accelerometer and
    /// gyroscope.
    imu_config_noise: [f64; 2],
    imu_unmodelled: [f64; 2],
    /// For the run report: `imu.gyroscope_rate_covariance` is this² × the keyframe interval.
    gyroscope_scale_sigma: f64,
    bias_sigmas: [f64; 6],
    isam: Isam2Params,
    factors: crate::config::Factors,
    /// The prior of the GNSS time offset, when the graph estimates it.
    gnss_time_offset: Option<ScalarPrior>,
    /// σ per axis of the prior of the antenna's offset from its nominal lever arm (m), when the
    /// graph estimates it.
    gnss_lever_arm: Option<f64>,
    /// The AHRS heading's bias, when the graph estimates it (and has heading factors).
    heading_bias: Option<HeadingBias>,
    /// The direction of travel's prior, when the graph estimates it (and has non-holonomic
    /// factors).
    travel_direction: Option<TravelDirectionPrior>,
    /// The wheel factor's noise, when the graph has wheel factors.
    wheel_odometry: Option<WheelOdometryParams>,
    /// The robot's body frame, whose x axis the wheel odometry's child frame should share.
    base_frame: String,
}

/// How the wheels' distance between keyframes enters the graph.
#[derive(Clone, Copy, Debug)]
struct WheelOdometryParams {
    sigma_floor: f64,
    sigma_share: f64,
    huber: f64,
    /// A move whose wheels' length (times the scale) misses the graph's by more than the floor
    /// (m) plus the share of its length is left out.
    gate_floor: f64,
    gate_share: f64,
    max_gap_ns: u64,
    /// The scale's prior (nominal 1); its σ the configured one when estimated, else
    /// `WHEEL_SCALE_HELD_SIGMA`.
    scale: ScalarPrior,
    scale_estimated: bool,
}

/// The prior of how the rover travels off base_link's x axis, at zero: σ of the misalignment's
/// yaw and pitch (rad) and of the side-slip per m/s² of lateral specific force (rad s²/m), when
/// the side-slip is estimated.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct TravelDirectionPrior {
    pub angle_sigma: f64,
    pub side_slip_sigma: Option<f64>,
}

/// How the AHRS heading's bias is modelled: a random walk from a prior at zero.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct HeadingBias {
    /// σ of the first keyframe's bias, rad.
    pub sigma: f64,
    /// Its random walk, rad/√s.
    pub walk: f64,
}

/// A calibration's prior: its nominal value and how far off a set-up may have it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScalarPrior {
    pub nominal: f64,
    pub sigma: f64,
}

/// The variable of the GNSS stamps' time offset (s): how late each stamp is.
pub const GNSS_TIME_OFFSET: Key = Key::time_offset(0);
/// The variable of the camera stamps' time offset (s).
pub const CAMERA_TIME_OFFSET: Key = Key::time_offset(1);
/// The variable of the camera clock's drift (s/s): how much later its stamps get per second.
pub const CAMERA_CLOCK_DRIFT: Key = Key::clock_drift(1);
/// Where the GNSS antenna truly lies from its nominal lever arm (base_link, m).
pub const GNSS_LEVER_ARM: Key = Key::mount_translation(1);
/// Where the camera's optical centre truly lies from its nominal one (base_link, m).
pub const CAMERA_TRANSLATION: Key = Key::mount_translation(0);
/// The camera mount's rotation from its nominal one (a rotation vector in base_link, rad).
pub const CAMERA_ROTATION: Key = Key::mount_rotation(0);
/// The depth camera's scale (reported over true depth).
pub const DEPTH_SCALE: Key = Key::depth_scale(0);
/// How the rover travels off base_link's x axis: (angle to the left, angle up, side-slip per
/// m/s² of lateral specific force).
pub const TRAVEL_DIRECTION: Key = Key::travel_direction(0);
/// The wheels' distance scale: true distance per distance the odometry reports.
pub const WHEEL_SCALE: Key = Key::wheel_scale(0);
/// σ that holds the wheels' scale at its nominal 1 when it is not estimated: a hundredth of a
/// per cent, a millimetre over 10 m.
const WHEEL_SCALE_HELD_SIGMA: f64 = 1e-4;

/// The consistency test a fix passes to enter the graph (see `Localizer::consistent`).
#[derive(Clone, Copy, Debug)]
struct GnssGate {
    sigmas: f64,
    floor: f64,
    drift: f64,
    reset_ns: u64,
}

impl LocalizationParams {
    pub fn from_config(config: &Config) -> LocalizationParams {
        let (l, i) = (&config.localization, &config.imu);
        let (a, g) = (i.accelerometer_bias_sigma, i.gyroscope_bias_sigma);
        let imu_unmodelled = [
            i.accelerometer_unmodelled_density,
            i.gyroscope_unmodelled_density,
        ];
        let mut imu = ImuParams::from_densities(
            i.accelerometer_noise_density,
            i.gyroscope_noise_density,
            i.accelerometer_bias_walk,
            i.gyroscope_bias_walk,
            true,
        );
        imu.accelerometer_covariance += unmodelled(imu_unmodelled[0]);
        imu.gyroscope_covariance += unmodelled(imu_unmodelled[1]);
        // A scale factor's error persists: over a keyframe interval T it turns the rover by
        // σ |ω| T, the white noise of density σ |ω| √T.
        imu.gyroscope_rate_covariance = i.gyroscope_scale_sigma.powi(2) * l.keyframe_interval;
        let heading_bias =
            (config.calibration.heading_bias && config.factors.heading).then_some(HeadingBias {
                sigma: config.calibration.heading_bias_sigma,
                walk: config.calibration.heading_bias_walk,
            });
        let travel_direction = (config.calibration.travel_direction
            && config.factors.non_holonomic)
            .then_some(TravelDirectionPrior {
                angle_sigma: config.calibration.travel_direction_sigma.to_radians(),
                side_slip_sigma: config
                    .calibration
                    .side_slip
                    .then_some(config.calibration.side_slip_sigma.to_radians()),
            });
        LocalizationParams {
            keyframe_interval_ns: (l.keyframe_interval * 1e9).round() as u64,
            keyframe_distance: l.keyframe_distance,
            gps_sigma_floor: l.gps_sigma_floor,
            gps_covariance_source: l.gps_covariance_source,
            gps_sigma_by_status: l.gps_sigma_by_status,
            gps_correlated_sigma: l.gps_correlated_sigma,
            gps_code_sigma: l.gps_code_sigma,
            gps_correlation_time: l.gps_correlation_time,
            gnss_gate: GnssGate {
                sigmas: l.gnss_gate_sigmas,
                floor: l.gnss_gate_floor,
                drift: l.gnss_gate_drift,
                reset_ns: (l.gnss_gate_reset * 1e9).round() as u64,
            },
            attitude_sigma: l.attitude_sigma,
            heading_source: l.heading_source,
            heading_sigma: l.heading_sigma,
            declination: l.magnetic_declination.to_radians(),
            hard_iron: Vector3::from(l.hard_iron),
            non_holonomic_sigma: l.non_holonomic_sigma,
            non_holonomic_huber: l.non_holonomic_huber,
            max_imu_gap_ns: (l.max_imu_gap * 1e9).round() as u64,
            initial_velocity_sigma: l.initial_velocity_sigma,
            orientation_tolerance_ns: (l.orientation_tolerance * 1e9).round() as u64,
            start_course_distance: l.start_course_distance,
            start_heading_sigma: l.start_heading_sigma,
            imu,
            imu_noise_source: i.noise_source,
            imu_config_noise: [i.accelerometer_noise_density, i.gyroscope_noise_density],
            imu_unmodelled,
            gyroscope_scale_sigma: i.gyroscope_scale_sigma,
            bias_sigmas: [a, a, a, g, g, g],
            isam: Isam2Params {
                type_thresholds: vec![
                    (Key::pose(0).chr(), config.isam2.pose_threshold.to_vec()),
                    (
                        Key::velocity(0).chr(),
                        config.isam2.velocity_threshold.to_vec(),
                    ),
                    (Key::bias(0).chr(), config.isam2.bias_threshold.to_vec()),
                    (
                        Key::landmark(0).chr(),
                        config.isam2.landmark_threshold.to_vec(),
                    ),
                    (
                        GNSS_TIME_OFFSET.chr(),
                        vec![config.isam2.time_offset_threshold],
                    ),
                    (
                        CAMERA_CLOCK_DRIFT.chr(),
                        vec![config.isam2.clock_drift_threshold],
                    ),
                    (
                        CAMERA_TRANSLATION.chr(),
                        vec![config.isam2.mount_translation_threshold; 3],
                    ),
                    (
                        CAMERA_ROTATION.chr(),
                        vec![config.isam2.mount_rotation_threshold; 3],
                    ),
                    (DEPTH_SCALE.chr(), vec![config.isam2.depth_scale_threshold]),
                    (
                        Key::heading_bias(0).chr(),
                        vec![config.isam2.heading_bias_threshold],
                    ),
                    (
                        TRAVEL_DIRECTION.chr(),
                        vec![config.isam2.travel_direction_threshold; 3],
                    ),
                    (WHEEL_SCALE.chr(), vec![config.isam2.wheel_scale_threshold]),
                ],
                relinearize_skip: config.isam2.relinearize_skip,
                // A time offset ties every fix (or every landmark factor) to one variable, and
                // along straight rows it is nearly one with an along-track shift of the whole
                // trajectory (or map), as the camera's rotation and depth scale are with the
                // map's, the heading bias with the heading where the rover barely moves, and
                // the direction of travel with the heading along a straight row: iSAM2's
                // Cholesky then finds the relinearised system indefinite, QR does not.
                factorization: if config.calibration.gnss_time_offset
                    || config.calibration.gnss_lever_arm
                    || (config.calibration.camera_calibrated() && config.factors.landmarks)
                    || heading_bias.is_some()
                    || travel_direction.is_some()
                {
                    Factorization::Qr
                } else {
                    Factorization::Cholesky
                },
                ..Isam2Params::default()
            },
            factors: config.factors.clone(),
            gnss_time_offset: config.calibration.gnss_time_offset.then_some(ScalarPrior {
                nominal: config.calibration.gnss_time_offset_nominal,
                sigma: config.calibration.gnss_time_offset_sigma,
            }),
            gnss_lever_arm: config
                .calibration
                .gnss_lever_arm
                .then_some(config.calibration.gnss_lever_arm_sigma),
            heading_bias,
            travel_direction,
            wheel_odometry: config.factors.wheel_odometry.then(|| {
                let c = &config.calibration;
                WheelOdometryParams {
                    sigma_floor: l.wheel_odometry_sigma_floor,
                    sigma_share: l.wheel_odometry_sigma_share,
                    huber: l.non_holonomic_huber,
                    gate_floor: l.wheel_gate_floor,
                    gate_share: l.wheel_gate_share,
                    max_gap_ns: (l.max_wheel_gap * 1e9).round() as u64,
                    scale: ScalarPrior {
                        nominal: 1.0,
                        sigma: if c.wheel_scale {
                            c.wheel_scale_sigma
                        } else {
                            WHEEL_SCALE_HELD_SIGMA
                        },
                    },
                    scale_estimated: c.wheel_scale,
                }
            }),
            base_frame: config.input.base_frame.clone(),
        }
    }
}

/// The incremental smoother of the robot's trajectory; landmarks share its graph.
pub struct Localizer {
    params: LocalizationParams,
    mounts: SensorMounts,
    pub(crate) isam: Isam2,
    datum: Option<Datum>,
    keyframes: Vec<Keyframe>,
    /// Estimate at the latest keyframe.
    state: NavState,
    bias: ImuBias,
    /// The GNSS time offset's latest estimate (its nominal value when not estimated), s.
    gnss_time_offset: f64,
    /// The antenna's latest estimated offset from its nominal lever arm (zero when not
    /// estimated), base_link, m.
    gnss_lever_arm: Vector3<f64>,
    /// The AHRS heading bias's latest estimate (0 when not estimated), rad, and the keyframe
    /// its variables start at (the first with a heading).
    heading_bias: f64,
    heading_bias_from: Option<u64>,
    pim: Option<Preintegration>,
    /// Sensor time the preintegration has reached.
    integrated_until: u64,
    last_motion: Option<Motion>,
    last_imu_stamp: Option<u64>,
    /// Before the start: the IMU's latest filled (accelerometer, gyroscope) covariances, and
    /// the sum and count of its sample intervals up to `max_imu_gap` (their mean; gaps left out).
    imu_covariances: Option<(Matrix3<f64>, Matrix3<f64>)>,
    imu_intervals: (u64, u64),
    /// Whether preintegration's noise is final: from the messages, or from the configuration
    /// by its choice. Until then the configuration's, and the messages are still looked at.
    imu_noise_settled: bool,
    /// The latest AHRS orientation of base_link in ENU, with its stamp.
    orientation: Option<(u64, UnitQuaternion<f64>)>,
    /// The latest magnetometer reading, in base_link, T.
    field: Option<(u64, Vector3<f64>)>,
    /// The specific force in base_link, low-passed (gravity's direction before the start).
    gravity: Option<Vector3<f64>>,
    /// The specific force across base_link (y), low-passed over a tyre's relaxation length: the
    /// lateral force per unit mass the tyres carry, m/s² (kept only when the side-slip is
    /// estimated).
    lateral_force: Option<f64>,
    /// The valid fixes of the last `START_HISTORY_NS` before the start: (stamp, ENU position,
    /// covariance), oldest first.
    fixes_before_start: std::collections::VecDeque<(u64, Vector3<f64>, Matrix3<f64>)>,
    last_gnss_keyframe: Option<u64>,
    /// The stamp of the last valid fix.
    last_fix: Option<u64>,
    /// When the current run of rejected fixes began.
    rejected_since: Option<u64>,
    /// The wheels' planar motion, integrated in the odometry's frame from their twist.
    wheels: Option<WheelTrack>,
    /// Keyframes (index, stamp) past the latest wheel message: the next message's twist covers
    /// the interval their stamps fall in.
    wheel_keyframes: std::collections::VecDeque<(u64, u64)>,
    /// The odometry's pose at the latest keyframe it covered: (keyframe, pose).
    wheel_at_keyframe: Option<(u64, WheelPose)>,
    wheel_scale_in_graph: bool,
    /// Where to start instead of at the first fix, when given.
    given_start: Option<StartPose>,
    /// The IMU samples' time that the gravity estimate has averaged, s (a given start waits
    /// for a time constant of it when there is no AHRS orientation).
    gravity_settled: f64,
    /// Factors and values of the next update, with the landmark factors added by association.
    pending: FactorGraph,
    pending_values: Values,
    pub tally: LocalizationTally,
}

/// A planar pose in the wheel odometry's frame: x, y (m), yaw (rad).
#[derive(Clone, Copy, Debug, PartialEq)]
struct WheelPose {
    x: f64,
    y: f64,
    yaw: f64,
}

impl WheelPose {
    /// Moved by the twist of `sample` held for `dt` s (the yaw rate's arc at its mid-point).
    fn advanced(self, sample: &WheelSample, dt: f64) -> WheelPose {
        let heading = self.yaw + 0.5 * sample.yaw_rate * dt;
        let (sin, cos) = heading.sin_cos();
        WheelPose {
            x: self.x + (sample.forward * cos - sample.lateral * sin) * dt,
            y: self.y + (sample.forward * sin + sample.lateral * cos) * dt,
            yaw: self.yaw + sample.yaw_rate * dt,
        }
    }

    /// How far `to` lies from this pose, m.
    fn distance_to(&self, to: &WheelPose) -> f64 {
        (to.x - self.x).hypot(to.y - self.y)
    }
}

/// The wheels' integrated pose at the stamp of their latest message.
#[derive(Clone, Copy, Debug)]
struct WheelTrack {
    stamp: u64,
    pose: WheelPose,
}

/// A valid fix in the local ENU frame, with the covariance it enters the graph with.
#[derive(Clone, Copy, Debug)]
struct EnuFix {
    position: Vector3<f64>,
    covariance: Matrix3<f64>,
    /// An RTK float solution: its error persists for seconds (see `fix_enu`).
    correlated: bool,
}

/// The pose of base_link at an instant between keyframes, relative to the latest keyframe.
#[derive(Clone, Copy, Debug)]
pub struct PoseAt {
    pub keyframe: u64,
    /// T_k⁻¹ T_t: base_link at t in the keyframe's base_link.
    pub from_keyframe: Isometry3<f64>,
    /// T_t: base_link at t in ENU (current estimate).
    pub world: Isometry3<f64>,
    /// The body's rate at t less the gyroscope bias, rad/s, base_link at t.
    pub angular_velocity: Vector3<f64>,
}

/// White noise of `density` on each axis, as a covariance (density²·I).
fn unmodelled(density: f64) -> Matrix3<f64> {
    Matrix3::from_diagonal_element(density * density)
}

fn sigma_noise(sigmas: &[f64]) -> Result<NoiseModel, MappingError> {
    Ok(NoiseModel::diagonal(sigmas)?)
}

impl Localizer {
    /// `datum`: the ENU origin, or None to take the first valid fix.
    pub fn new(
        params: LocalizationParams,
        mounts: SensorMounts,
        datum: Option<Datum>,
    ) -> Localizer {
        let isam = Isam2::new(&params.isam);
        let gnss_time_offset = params.gnss_time_offset.map_or(0.0, |p| p.nominal);
        Localizer {
            params,
            mounts,
            isam,
            datum,
            keyframes: Vec::new(),
            state: NavState {
                pose: Isometry3::identity(),
                velocity: Vector3::zeros(),
            },
            bias: ImuBias::default(),
            gnss_time_offset,
            gnss_lever_arm: Vector3::zeros(),
            heading_bias: 0.0,
            heading_bias_from: None,
            pim: None,
            integrated_until: 0,
            last_motion: None,
            last_imu_stamp: None,
            imu_covariances: None,
            imu_intervals: (0, 0),
            imu_noise_settled: false,
            orientation: None,
            field: None,
            gravity: None,
            lateral_force: None,
            fixes_before_start: Default::default(),
            wheels: None,
            wheel_keyframes: Default::default(),
            wheel_at_keyframe: None,
            wheel_scale_in_graph: false,
            last_gnss_keyframe: None,
            last_fix: None,
            rejected_since: None,
            given_start: None,
            gravity_settled: 0.0,
            pending: FactorGraph::new(),
            pending_values: Values::new(),
            tally: LocalizationTally::default(),
        }
    }

    /// Starts the graph at `start` (at the first IMU sample with roll and pitch: an AHRS
    /// orientation, or a second of gravity) instead of at the first GNSS fix; fixes before then
    /// are counted, not used. Needs the datum given to [`Localizer::new`].
    pub fn start_at(&mut self, start: StartPose) {
        self.given_start = Some(start);
    }

    pub fn started(&self) -> bool {
        self.pim.is_some()
    }

    /// How far the fixes must move for a start from their course, m.
    pub fn start_course_distance(&self) -> f64 {
        self.params.start_course_distance
    }

    /// Whether the graph starts at a given pose rather than at a fix.
    pub fn start_given(&self) -> bool {
        self.given_start.is_some()
    }

    /// The GNSS time offset's prior, when the graph estimates it.
    pub fn gnss_time_offset_prior(&self) -> Option<ScalarPrior> {
        self.params.gnss_time_offset
    }

    /// σ per axis of the prior of the antenna's offset from its nominal lever arm, when the
    /// graph estimates it.
    pub fn gnss_lever_arm_prior(&self) -> Option<ScalarPrior> {
        self.params.gnss_lever_arm.map(|sigma| ScalarPrior {
            nominal: 0.0,
            sigma,
        })
    }

    /// The direction of travel's prior, when the graph estimates it.
    pub fn travel_direction_prior(&self) -> Option<TravelDirectionPrior> {
        self.params.travel_direction
    }

    /// The wheels' scale prior, when the graph estimates it (and has a wheel factor).
    pub fn wheel_scale_prior(&self) -> Option<ScalarPrior> {
        let params = self.params.wheel_odometry.as_ref()?;
        (params.scale_estimated && self.wheel_scale_in_graph).then_some(params.scale)
    }

    /// The AHRS heading bias's model and the keyframes that have its variable (from the first
    /// with a heading on), when the graph estimates it.
    pub fn heading_bias(&self) -> Option<(HeadingBias, &[Keyframe])> {
        let from = self.heading_bias_from?;
        let prior = self.params.heading_bias?;
        Some((prior, &self.keyframes[from as usize..]))
    }

    pub fn datum(&self) -> Option<Datum> {
        self.datum
    }

    pub fn keyframes(&self) -> &[Keyframe] {
        &self.keyframes
    }

    /// The latest keyframe's estimated pose (base_link in ENU).
    pub fn latest_pose(&self) -> Option<(Keyframe, Isometry3<f64>)> {
        self.keyframes.last().map(|k| (*k, self.state.pose))
    }

    /// The factor graph of the next update, for the landmark factors of the association.
    pub fn pending(&mut self) -> (&mut FactorGraph, &mut Values) {
        (&mut self.pending, &mut self.pending_values)
    }

    fn to_base(&self, sample: &ImuSample) -> Motion {
        let r = self.mounts.imu.rotation;
        Motion {
            acceleration: r * sample.linear_acceleration,
            angular_velocity: r * sample.angular_velocity,
        }
    }

    /// Preintegrates the held motion up to `stamp` (no-op before the start or backwards).
    fn integrate_to(&mut self, stamp: u64) -> Result<(), MappingError> {
        let (Some(pim), Some(m)) = (self.pim.as_mut(), self.last_motion) else {
            return Ok(());
        };
        if stamp > self.integrated_until {
            pim.integrate(
                &m.acceleration,
                &m.angular_velocity,
                (stamp - self.integrated_until) as f64 * 1e-9,
            )?;
            self.integrated_until = stamp;
        }
        Ok(())
    }

    /// One IMU/AHRS sample. Its motion is held from the previous sample's stamp to its own
    /// (the measurement over the interval that ends at it).
    pub fn imu(&mut self, sample: &ImuSample) -> Result<(), MappingError> {
        self.tally.imu_samples += 1;
        let previous = self.last_imu_stamp;
        if let Some(last) = self.last_imu_stamp {
            if sample.stamp <= last {
                self.tally.imu_out_of_order += 1;
                return Ok(());
            }
            let gap = sample.stamp - last;
            if gap > self.params.max_imu_gap_ns {
                self.tally.imu_gaps += 1;
                self.tally.longest_imu_gap_s = self.tally.longest_imu_gap_s.max(gap as f64 * 1e-9);
            }
        }
        self.last_imu_stamp = Some(sample.stamp);
        match sample.orientation {
            // The AHRS gives the IMU frame in ENU; base_link in ENU is that times IMU-in-base⁻¹.
            Some(q) => {
                self.orientation = Some((sample.stamp, q * self.mounts.imu.rotation.inverse()))
            }
            None => self.tally.imu_without_orientation += 1,
        }
        let motion = self.to_base(sample);
        let dt = previous.map_or(0.0, |p| (sample.stamp - p) as f64 * 1e-9);
        // Over the distance travelled, not the time: a tyre's slip builds up over its
        // relaxation length, whatever the speed.
        let side_slip = self
            .params
            .travel_direction
            .is_some_and(|t| t.side_slip_sigma.is_some());
        if side_slip {
            let travelled = self.state.velocity.norm() * dt;
            let share = 1.0 - (-travelled / RELAXATION_LENGTH).exp();
            self.lateral_force = Some(match self.lateral_force {
                Some(f) => f + (motion.acceleration.y - f) * share,
                None => motion.acceleration.y,
            });
        }
        if !self.imu_noise_settled {
            if let Some(interval) = previous
                .map(|p| sample.stamp - p)
                .filter(|&i| i <= self.params.max_imu_gap_ns)
            {
                self.imu_intervals = (self.imu_intervals.0 + interval, self.imu_intervals.1 + 1);
            }
            if let (Some(a), Some(g)) = (
                sample.linear_acceleration_covariance,
                sample.angular_velocity_covariance,
            ) {
                if (0..3).all(|i| a[(i, i)] > 0.0 && g[(i, i)] > 0.0)
                    && a.iter().chain(g.iter()).all(|x| x.is_finite())
                {
                    self.imu_covariances = Some((a, g));
                }
            }
        }
        if !self.started() {
            self.tally.imu_before_start += 1;
            // Gravity's direction: the specific force low-passed over about a second (the motion's
            // own accelerations mostly average out; what remains, the start's tilt prior covers).
            let share = 1.0 - (-dt / GRAVITY_TIME_CONSTANT).exp();
            self.gravity = Some(match self.gravity {
                Some(g) => g + (motion.acceleration - g) * share,
                None => motion.acceleration,
            });
            self.gravity_settled += dt;
            self.last_motion = Some(motion);
            if let Some(start) = self.given_start {
                return self.start_at_given(sample.stamp, start);
            }
            return Ok(());
        }
        self.last_motion = Some(motion);
        self.integrate_to(sample.stamp)?;
        // Without GNSS the IMU must bridge: a keyframe when one is overdue.
        let since = sample
            .stamp
            .saturating_sub(self.keyframes.last().map_or(0, |k| k.stamp));
        if since >= self.params.keyframe_interval_ns.saturating_mul(3) / 2 {
            self.keyframe(sample.stamp, None)?;
        }
        Ok(())
    }

    pub fn magnetic(&mut self, sample: &MagneticSample) {
        self.tally.magnetometer_samples += 1;
        let field = self.mounts.imu.rotation * (sample.field - self.params.hard_iron);
        self.field = Some((sample.stamp, field));
    }

    /// The fix's ENU position and covariance, or None when it is no fix.
    /// One wheel odometry message. Its twist is the wheels' motion over the interval that ends
    /// at its stamp: integrated over it, it gives the odometry's pose at the keyframes in that
    /// interval, and between each two consecutive ones a wheel factor.
    pub fn wheel(&mut self, sample: &WheelSample) -> Result<(), MappingError> {
        self.tally.wheel_samples += 1;
        let Some(params) = self.params.wheel_odometry else {
            return Ok(());
        };
        let child = sample.child_frame_id.as_str();
        if child != self.params.base_frame
            && child != "base_footprint"
            && self.tally.wheel_frame_not_base.is_none()
        {
            self.tally.wheel_frame_not_base = Some(child.to_string());
        }
        let Some(mut track) = self.wheels else {
            self.wheels = Some(WheelTrack {
                stamp: sample.stamp,
                pose: WheelPose {
                    x: 0.0,
                    y: 0.0,
                    yaw: 0.0,
                },
            });
            return Ok(());
        };
        if sample.stamp <= track.stamp {
            self.tally.wheel_out_of_order += 1;
            return Ok(());
        }
        if sample.stamp - track.stamp > params.max_gap_ns {
            // Nothing measured the motion across the gap: no factor spans it.
            self.tally.wheel_gaps += 1;
            self.tally.keyframes_in_wheel_gaps += self.wheel_keyframes.len() as u64;
            self.wheel_keyframes.clear();
            self.wheel_at_keyframe = None;
            self.wheels = Some(WheelTrack {
                stamp: sample.stamp,
                pose: track.pose,
            });
            return Ok(());
        }
        while let Some(&(k, stamp)) = self.wheel_keyframes.front() {
            if stamp > sample.stamp {
                break;
            }
            self.wheel_keyframes.pop_front();
            let dt = stamp.saturating_sub(track.stamp) as f64 * 1e-9;
            track = WheelTrack {
                stamp: stamp.max(track.stamp),
                pose: track.pose.advanced(sample, dt),
            };
            self.add_wheel_factor(k, track.pose, &params)?;
        }
        let dt = (sample.stamp - track.stamp) as f64 * 1e-9;
        self.wheels = Some(WheelTrack {
            stamp: sample.stamp,
            pose: track.pose.advanced(sample, dt),
        });
        Ok(())
    }

    /// The wheel factor from the keyframe before `k` (when the odometry covered it) to `k`.
    fn add_wheel_factor(
        &mut self,
        k: u64,
        pose: WheelPose,
        params: &WheelOdometryParams,
    ) -> Result<(), MappingError> {
        if let Some((previous, from)) = self.wheel_at_keyframe.filter(|(p, _)| p + 1 == k) {
            let distance = from.distance_to(&pose);
            // Both keyframes are in iSAM2 by now: the graph's move between them, at the wheels'
            // scale as estimated so far.
            let scale = if self.wheel_scale_in_graph {
                self.isam.estimate_of::<f64>(WHEEL_SCALE)?
            } else {
                params.scale.nominal
            };
            let moved = (self
                .isam
                .estimate_of::<Isometry3<f64>>(Key::pose(k))?
                .translation
                .vector
                - self
                    .isam
                    .estimate_of::<Isometry3<f64>>(Key::pose(previous))?
                    .translation
                    .vector)
                .norm();
            let (miss, allowed) = (
                (moved - scale * distance).abs(),
                params.gate_floor + params.gate_share * moved,
            );
            if miss > allowed {
                self.tally.wheel_rejected += 1;
                let stamp = self.keyframes.get(k as usize).map_or(0, |f| f.stamp);
                self.tally.first_wheel_rejected.get_or_insert_with(|| {
                    format!(
                        "the wheels rolled {distance:.2} m to the keyframe at {:.3} s, the graph moved {moved:.2} m (allowed {allowed:.2} m apart)",
                        stamp as f64 * 1e-9
                    )
                });
                self.wheel_at_keyframe = Some((k, pose));
                return Ok(());
            }
            if !self.wheel_scale_in_graph {
                self.pending.add_prior_scalar(
                    WHEEL_SCALE,
                    params.scale.nominal,
                    &NoiseModel::isotropic(1, params.scale.sigma)?,
                )?;
                self.pending_values
                    .insert(WHEEL_SCALE, &params.scale.nominal)?;
                self.wheel_scale_in_graph = true;
            }
            let sigma = params.sigma_floor.hypot(params.sigma_share * distance);
            let noise =
                NoiseModel::isotropic(1, sigma)?.robust(RobustKernel::Huber(params.huber))?;
            self.pending.add_wheel_odometry(
                (Key::pose(previous), Key::pose(k)),
                WHEEL_SCALE,
                distance,
                &noise,
            )?;
            self.tally.wheel_factors += 1;
        }
        self.wheel_at_keyframe = Some((k, pose));
        Ok(())
    }

    fn fix_enu(&mut self, fix: &GnssFix, datum: &Datum) -> Option<EnuFix> {
        let geodetic = Geodetic {
            lat: fix.latitude,
            lon: fix.longitude,
            alt: fix.altitude,
        };
        let finite = [fix.latitude, fix.longitude, fix.altitude]
            .iter()
            .all(|x| x.is_finite());
        if fix.status == FixStatus::NoFix || !finite {
            return None;
        }
        let floor = self.params.gps_sigma_floor.powi(2);
        let from_messages = self.params.gps_covariance_source == NoiseSource::Messages;
        let mut covariance = match fix.covariance {
            Some(c) if from_messages && c.iter().all(|x| x.is_finite()) && c[(0, 0)] > 0.0 => c,
            _ => {
                self.tally.gnss_sigma_by_status += 1;
                if from_messages {
                    self.tally.gnss_without_covariance += 1;
                }
                let sigma = match fix.status {
                    FixStatus::Gbas => self.params.gps_sigma_by_status[2],
                    FixStatus::Sbas => self.params.gps_sigma_by_status[1],
                    _ => self.params.gps_sigma_by_status[0],
                };
                Matrix3::identity() * sigma * sigma
            }
        };
        // An RTK float solution (a differential status, decimetres of σ) keeps its ambiguity
        // offset for seconds, and a code solution (single point or SBAS, a metre) its
        // atmosphere's and multipath's error: taken at face value at every keyframe it would
        // count as that many independent fixes and pull the trajectory by the whole offset, so a
        // correlation time's worth of them weighs as one. Below those σ a fix's σ is its own
        // (the driver's) and is used as it is.
        let since_last = self
            .last_fix
            .map_or(0, |last| fix.stamp.saturating_sub(last));
        // Weighed by the spacing of the fixes that reach the graph: every one of them when
        // those between keyframes are placed too, else about one a keyframe interval.
        let spacing = if self.params.factors.gnss_between_keyframes && since_last > 0 {
            since_last
        } else {
            since_last.max(self.params.keyframe_interval_ns)
        };
        let interval = spacing as f64 * 1e-9;
        self.last_fix = Some(fix.stamp);
        let persists = match fix.status {
            FixStatus::Gbas => self.params.gps_correlated_sigma,
            _ => self.params.gps_code_sigma,
        };
        let correlated = covariance[(0, 0)].max(covariance[(1, 1)]) > persists.powi(2);
        if correlated {
            let inflation = (self.params.gps_correlation_time / interval).max(1.0);
            covariance *= inflation;
            self.tally.gnss_correlated += 1;
            self.tally.gnss_correlated_inflation =
                self.tally.gnss_correlated_inflation.max(inflation);
        }
        for i in 0..3 {
            covariance[(i, i)] = covariance[(i, i)].max(floor);
        }
        Some(EnuFix {
            position: datum.to_enu(&geodetic),
            covariance,
            correlated,
        })
    }

    /// Settles preintegration's white noise (at the start, or at a keyframe while the messages
    /// have not told it yet): a driver's per-sample variance σ² over the sample interval Δt is
    /// the density² σ²·Δt. From the messages when they carry covariances (and the configuration
    /// lets them), else the configuration's densities.
    fn imu_noise(&mut self) -> ImuNoise {
        let density = |c: &Matrix3<f64>| (c.trace() / 3.0).sqrt();
        let (sum, count) = self.imu_intervals;
        let interval = (count > 0).then(|| sum as f64 * 1e-9 / count as f64);
        let [accelerometer_unmodelled_density, gyroscope_unmodelled_density] =
            self.params.imu_unmodelled;
        let imu = &mut self.params.imu;
        let (source, [accelerometer_noise_density, gyroscope_noise_density]) =
            match (self.params.imu_noise_source, self.imu_covariances, interval) {
                (NoiseSource::Messages, Some((a, g)), Some(dt)) if dt > 0.0 => {
                    (imu.accelerometer_covariance, imu.gyroscope_covariance) = (
                        a * dt + unmodelled(accelerometer_unmodelled_density),
                        g * dt + unmodelled(gyroscope_unmodelled_density),
                    );
                    self.imu_noise_settled = true;
                    (
                        NoiseSource::Messages,
                        [density(&(a * dt)), density(&(g * dt))],
                    )
                }
                (source, ..) => {
                    self.imu_noise_settled = source == NoiseSource::Config;
                    (NoiseSource::Config, self.params.imu_config_noise)
                }
            };
        ImuNoise {
            source,
            accelerometer_noise_density,
            gyroscope_noise_density,
            accelerometer_unmodelled_density,
            gyroscope_unmodelled_density,
            gyroscope_scale_sigma: self.params.gyroscope_scale_sigma,
        }
    }

    /// One GNSS fix: starts the graph, or makes a keyframe when one is due.
    pub fn gnss(&mut self, fix: &GnssFix) -> Result<(), MappingError> {
        self.tally.gnss_fixes += 1;
        if fix.status == FixStatus::NoFix {
            self.tally.gnss_no_fix += 1;
            return Ok(());
        }
        let datum = *self.datum.get_or_insert(Datum(Geodetic {
            lat: fix.latitude,
            lon: fix.longitude,
            alt: fix.altitude,
        }));
        let Some(measured) = self.fix_enu(fix, &datum) else {
            self.tally.gnss_invalid += 1;
            return Ok(());
        };
        if !self.started() {
            if self.given_start.is_some() {
                self.tally.gnss_before_start += 1;
                return Ok(());
            }
            return self.start(fix.stamp, measured);
        }
        self.integrate_to(fix.stamp)?;
        let last = *self
            .keyframes
            .last()
            .expect("a started graph has a keyframe");
        let predicted = self.predict()?;
        let moved = predicted.pose.translation.vector - self.state.pose.translation.vector;
        let due = fix.stamp.saturating_sub(last.stamp) >= self.params.keyframe_interval_ns
            || moved.norm() >= self.params.keyframe_distance;
        if due && fix.stamp > last.stamp {
            let accepted = self.consistent(fix.stamp, &measured, &predicted)?;
            self.keyframe(fix.stamp, accepted.then_some(measured))
        } else {
            self.tally.gnss_between_keyframes += 1;
            let factors = &self.params.factors;
            if factors.gnss
                && factors.gnss_between_keyframes
                && fix.stamp > last.stamp
                && self.consistent(fix.stamp, &measured, &predicted)?
            {
                self.add_fix(last.index, true, measured)?;
                self.tally.gnss_preintegrated += 1;
            }
            Ok(())
        }
    }

    /// The factor of a fix at keyframe `k`, or after it (`through_motion`: at the instant the
    /// preintegration has reached, placed through the motion preintegrated since `k`); with the
    /// GNSS time offset estimated, the antenna is taken back along its velocity by the offset,
    /// and with the lever arm estimated, the antenna is its nominal one plus that offset.
    /// Through the motion, its noise is the fix's plus the preintegration's own position
    /// uncertainty, rotated into ENU (GTSAM orders that covariance rotation, position, velocity,
    /// in keyframe k's body frame).
    ///
    /// An RTK float fix's error persists for seconds; it would pull the time offset, and so the
    /// whole trajectory along its track (along a straight row the two are one), and the lever
    /// arm, so it is taken back by the offset's current estimate and placed at the lever arm's
    /// instead, without informing either.
    fn add_fix(&mut self, k: u64, through_motion: bool, fix: EnuFix) -> Result<(), MappingError> {
        let EnuFix {
            mut position,
            covariance,
            correlated,
        } = fix;
        let calibration = if correlated {
            GnssCalibration::default()
        } else {
            GnssCalibration {
                time_offset: self.params.gnss_time_offset.map(|_| GNSS_TIME_OFFSET),
                lever_arm: self.params.gnss_lever_arm.map(|_| GNSS_LEVER_ARM),
            }
        };
        let mut antenna = self.mounts.gnss_antenna;
        if correlated {
            if self.params.gnss_time_offset.is_some() {
                position += self.predict()?.velocity * self.gnss_time_offset;
            }
            antenna += self.gnss_lever_arm;
        }
        let antenna = &antenna;
        let (keys, bias) = ((Key::pose(k), Key::velocity(k)), Key::bias(k));
        let pim = self
            .pim
            .as_ref()
            .expect("a fix's factor comes after the start");
        let total = if through_motion {
            let r = self.state.pose.rotation.to_rotation_matrix();
            let motion: Matrix3<f64> = pim.covariance().fixed_view::<3, 3>(3, 3).into_owned();
            covariance + r.matrix() * motion * r.matrix().transpose()
        } else {
            covariance
        };
        let noise = NoiseModel::covariance(&nalgebra::DMatrix::from_column_slice(
            3,
            3,
            total.as_slice(),
        ))?;
        let turning = self.turning();
        let graph = &mut self.pending;
        match (calibration.is_empty(), through_motion) {
            (true, true) => {
                graph.add_gps_preintegrated(keys, bias, pim, &position, antenna, &noise)?
            }
            (true, false) => graph.add_gps_with_lever_arm(keys.0, &position, antenna, &noise)?,
            (false, _) => {
                // At the keyframe itself the fix is placed through no motion at all.
                let at_keyframe;
                let motion = if through_motion {
                    pim
                } else {
                    at_keyframe = Preintegration::new(&self.params.imu, &self.bias)?;
                    &at_keyframe
                };
                graph.add_gps_antenna(
                    keys,
                    bias,
                    calibration,
                    motion,
                    &position,
                    antenna,
                    &turning,
                    &noise,
                )?;
            }
        }
        Ok(())
    }

    /// The consistency test of a fix against the IMU's prediction of the antenna (at the lever
    /// arm's estimate) at its stamp (less the GNSS time offset's estimate):
    /// the miss within `sigmas` of the combined σ of the fix and the prediction (at least
    /// `floor`). The prediction's σ comes from iSAM2's marginals of the last keyframe (its
    /// position; its heading and velocity carried over the time since) plus `drift` · t² of IMU
    /// drift. A fix outside is counted and left out; a run of them longer than `reset` ends by
    /// taking the fix.
    fn consistent(
        &mut self,
        stamp: u64,
        EnuFix {
            position,
            covariance,
            ..
        }: &EnuFix,
        predicted: &NavState,
    ) -> Result<bool, MappingError> {
        let gate = self.params.gnss_gate;
        let antenna =
            predicted.pose * nalgebra::Point3::from(self.mounts.gnss_antenna + self.gnss_lever_arm);
        let miss = (position - antenna.coords + predicted.velocity * self.gnss_time_offset)
            .xy()
            .norm();
        let last = *self
            .keyframes
            .last()
            .expect("a started graph has a keyframe");
        let dt = stamp.saturating_sub(last.stamp) as f64 * 1e-9;
        // GTSAM's Pose3 tangent: rotation then translation, both in the body frame.
        let pose = self.isam.marginal_covariance(Key::pose(last.index))?;
        let velocity = self.isam.marginal_covariance(Key::velocity(last.index))?;
        let r = self.state.pose.rotation.to_rotation_matrix();
        let translation = r.matrix() * pose.fixed_view::<3, 3>(3, 3) * r.matrix().transpose();
        let yaw = (r.matrix() * pose.fixed_view::<3, 3>(0, 0) * r.matrix().transpose())[(2, 2)];
        let travelled = self.state.velocity.xy().norm() * dt;
        let drift = gate.drift * dt * dt;
        let predicted_var = translation[(0, 0)].max(translation[(1, 1)])
            + yaw * travelled * travelled
            + velocity[(0, 0)].max(velocity[(1, 1)]) * dt * dt
            + drift * drift;
        let fix_var = covariance[(0, 0)].max(covariance[(1, 1)]);
        let allowed = (gate.sigmas * (fix_var + predicted_var).sqrt()).max(gate.floor);
        if miss <= allowed {
            self.rejected_since = None;
            return Ok(true);
        }
        let since_rejected = *self.rejected_since.get_or_insert(stamp);
        if stamp.saturating_sub(since_rejected) > gate.reset_ns {
            self.tally.gnss_gate_resets += 1;
            self.rejected_since = None;
            return Ok(true);
        }
        self.tally.gnss_rejected += 1;
        self.tally.first_gnss_rejected.get_or_insert_with(|| format!("the fix at {:.3} s lies {miss:.2} m from the IMU's prediction (allowed {allowed:.2} m)", stamp as f64 * 1e-9));
        Ok(false)
    }

    /// The body's rate now (the held gyroscope sample less the bias), base_link.
    fn turning(&self) -> Vector3<f64> {
        self.last_motion
            .map_or(Vector3::zeros(), |m| m.angular_velocity)
            - self.bias.gyroscope
    }

    fn predict(&self) -> Result<NavState, MappingError> {
        let pim = self.pim.as_ref().expect("predict after start");
        Ok(pim.predict(&self.state, &self.bias)?)
    }

    /// The AHRS orientation of base_link at `stamp`, if one was given within the tolerance.
    fn orientation_at(&self, stamp: u64) -> Option<UnitQuaternion<f64>> {
        self.orientation
            .filter(|(t, _)| t.abs_diff(stamp) <= self.params.orientation_tolerance_ns)
            .map(|(_, q)| q)
    }

    /// base_link's roll and pitch from gravity (yaw zero), once the accelerometer has spoken.
    fn tilt_from_gravity(&self) -> Option<UnitQuaternion<f64>> {
        let f = self.gravity?;
        // At rest the accelerometer reads the reaction to gravity: +g along the body's up.
        (f.norm() > 1.0 && f.iter().all(|x| x.is_finite())).then(|| {
            UnitQuaternion::from_euler_angles(
                f.y.atan2(f.z),
                (-f.x).atan2((f.y * f.y + f.z * f.z).sqrt()),
                0.0,
            )
        })
    }

    /// The first keyframe at a fix: its orientation from the AHRS, or from gravity with the
    /// magnetometer's or the course's heading (see the module's documentation); its velocity
    /// from the previous fix when one is recent, else zero, with a wide prior; zero bias.
    /// Waits (counting the fix) while no orientation can be had.
    fn start(&mut self, stamp: u64, fix: EnuFix) -> Result<(), MappingError> {
        let EnuFix {
            position,
            covariance,
            ..
        } = fix;
        let p = &self.params;
        let history = &mut self.fixes_before_start;
        while history
            .front()
            .is_some_and(|(t, _, _)| stamp.saturating_sub(*t) > START_HISTORY_NS)
        {
            history.pop_front();
        }
        // Velocity: the displacement from the previous fix over its time, when it is recent;
        // its σ grows with that time by what an acceleration could have changed meanwhile.
        let from_fixes = history
            .back()
            .filter(|(t, _, _)| stamp > *t && stamp - t <= VELOCITY_FROM_FIXES_NS)
            .map(|(t, p0, c0)| {
                let dt = (stamp - t) as f64 * 1e-9;
                (
                    (position - p0) / dt,
                    ((c0[(0, 0)] + covariance[(0, 0)]).sqrt() / dt)
                        .hypot(p.initial_velocity_sigma)
                        .hypot(START_ACCELERATION * dt / 2.0),
                )
            });
        // Course: towards the newest fix at least start_course_distance behind this one.
        let course = history
            .iter()
            .rev()
            .map(|(_, p0, _)| (position - p0).xy())
            .find(|moved| moved.norm() >= p.start_course_distance)
            .map(|moved| moved.y.atan2(moved.x));
        let tilt = self.tilt_from_gravity();
        let magnetic = tilt
            .zip(self.field)
            .and_then(|(t, (_, field))| magnetic_heading(&field, &t, p.declination));
        let level = |yaw: f64, tilt: UnitQuaternion<f64>| {
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw) * tilt
        };
        let (rotation, source, tilt_sigma, heading_sigma) =
            match (self.orientation_at(stamp), tilt, magnetic, course) {
                (Some(q), ..) => (
                    q,
                    StartOrientation::Ahrs,
                    p.attitude_sigma * 3.0,
                    p.heading_sigma * 3.0,
                ),
                (None, Some(tilt), Some(yaw), _) => (
                    level(yaw, tilt),
                    StartOrientation::GravityMagnetometer,
                    GRAVITY_TILT_SIGMA,
                    p.heading_sigma * 3.0,
                ),
                (None, Some(tilt), None, Some(yaw)) => (
                    level(yaw, tilt),
                    StartOrientation::GravityCourse,
                    GRAVITY_TILT_SIGMA,
                    p.start_heading_sigma,
                ),
                _ => {
                    self.tally.gnss_before_start += 1;
                    self.fixes_before_start
                        .push_back((stamp, position, covariance));
                    return Ok(());
                }
            };
        let (velocity, velocity_sigma) =
            from_fixes.unwrap_or((Vector3::zeros(), p.initial_velocity_sigma));
        let pose = Isometry3::from_parts(
            Translation3::from(position - rotation * self.mounts.gnss_antenna),
            rotation,
        );
        let sigma_xy = covariance[(0, 0)].max(covariance[(1, 1)]).sqrt();
        let sigmas = [
            tilt_sigma,
            tilt_sigma,
            heading_sigma,
            sigma_xy,
            sigma_xy,
            covariance[(2, 2)].sqrt(),
        ];
        self.begin(
            stamp,
            (pose, sigmas),
            (velocity, velocity_sigma),
            source,
            Some(fix),
        )
    }

    /// The first keyframe at a given start (see [`Localizer::start_at`]), once roll and pitch
    /// can be had: from the AHRS orientation of the instant, else from gravity once it has been
    /// averaged over a time constant. At rest or rolling, the velocity starts at zero with the
    /// wide prior.
    fn start_at_given(&mut self, stamp: u64, start: StartPose) -> Result<(), MappingError> {
        let p = &self.params;
        let (tilt, tilt_sigma) = match self.orientation_at(stamp) {
            Some(q) => (q, p.attitude_sigma * 3.0),
            None => match self.tilt_from_gravity() {
                Some(t) if self.gravity_settled >= GRAVITY_TIME_CONSTANT => (t, GRAVITY_TILT_SIGMA),
                _ => return Ok(()),
            },
        };
        let (roll, pitch, _) = tilt.euler_angles();
        let rotation = UnitQuaternion::from_euler_angles(roll, pitch, start.yaw);
        let pose = Isometry3::from_parts(Translation3::from(start.position), rotation);
        let sigmas = [
            tilt_sigma,
            tilt_sigma,
            start.sigma_yaw,
            start.sigma_horizontal,
            start.sigma_horizontal,
            start.sigma_up,
        ];
        let velocity_sigma = p.initial_velocity_sigma;
        self.begin(
            stamp,
            (pose, sigmas),
            (Vector3::zeros(), velocity_sigma),
            StartOrientation::Given,
            None,
        )
    }

    /// Keyframe 0 at `pose` (with the σ of its rotation's and translation's axes, GTSAM's
    /// order, base_link) and `velocity` (with an isotropic σ), zero bias, the calibrations'
    /// priors, and the fix it was started at, if any.
    fn begin(
        &mut self,
        stamp: u64,
        (pose, sigmas): (Isometry3<f64>, [f64; 6]),
        (velocity, velocity_sigma): (Vector3<f64>, f64),
        source: StartOrientation,
        fix: Option<EnuFix>,
    ) -> Result<(), MappingError> {
        let p = &self.params;
        let x0 = Key::pose(0);
        let graph = &mut self.pending;
        graph.add_prior_pose(x0, &pose, &sigma_noise(&sigmas)?)?;
        graph.add_prior_vector3(
            Key::velocity(0),
            &velocity,
            &NoiseModel::isotropic(3, velocity_sigma)?,
        )?;
        graph.add_prior_bias(
            Key::bias(0),
            &ImuBias::default(),
            &sigma_noise(&p.bias_sigmas)?,
        )?;
        if let Some(prior) = p.travel_direction {
            // Without the side-slip its component meets no lateral force: the prior alone holds
            // it, at any σ.
            let a = prior.angle_sigma;
            let k = prior.side_slip_sigma.unwrap_or(a);
            graph.add_prior_vector3(
                TRAVEL_DIRECTION,
                &Vector3::zeros(),
                &sigma_noise(&[a, a, k])?,
            )?;
            self.pending_values
                .insert(TRAVEL_DIRECTION, &Vector3::zeros())?;
        }
        if let Some(prior) = p.gnss_time_offset {
            graph.add_prior_scalar(
                GNSS_TIME_OFFSET,
                prior.nominal,
                &NoiseModel::isotropic(1, prior.sigma)?,
            )?;
            self.pending_values
                .insert(GNSS_TIME_OFFSET, &prior.nominal)?;
        }
        if let Some(sigma) = p.gnss_lever_arm {
            graph.add_prior_vector3(
                GNSS_LEVER_ARM,
                &Vector3::zeros(),
                &sigma_noise(&[sigma; 3])?,
            )?;
            self.pending_values
                .insert(GNSS_LEVER_ARM, &Vector3::zeros())?;
        }
        self.tally.start = Some(source);
        self.state = NavState { pose, velocity };
        self.bias = ImuBias::default();
        self.tally.imu_noise = Some(self.imu_noise());
        self.pim = Some(Preintegration::new(&self.params.imu, &self.bias)?);
        self.integrated_until = stamp;
        let with_gnss = fix.is_some() && self.params.factors.gnss;
        self.add_keyframe_factors(0, stamp, fix)?;
        self.pending_values.insert(x0, &self.state.pose)?;
        self.pending_values
            .insert(Key::velocity(0), &self.state.velocity)?;
        self.pending_values.insert(Key::bias(0), &self.bias)?;
        self.keyframes.push(Keyframe {
            index: 0,
            stamp,
            gnss: with_gnss,
        });
        self.await_wheels(0, stamp);
        if with_gnss {
            self.tally.gnss_used += 1;
            self.last_gnss_keyframe = Some(stamp);
        } else {
            self.tally.keyframes_without_gnss += 1;
        }
        self.commit_update(0)
    }

    /// The per-keyframe factors: GPS, attitude and heading (from an orientation of that instant
    /// only; with its bias, when estimated), non-holonomic.
    fn add_keyframe_factors(
        &mut self,
        k: u64,
        stamp: u64,
        gnss: Option<EnuFix>,
    ) -> Result<(), MappingError> {
        let (x, v) = (Key::pose(k), Key::velocity(k));
        if let (Some(fix), true) = (gnss, self.params.factors.gnss) {
            self.add_fix(k, false, fix)?;
        }
        let orientation = self.orientation_at(stamp);
        let p = &self.params;
        let graph = &mut self.pending;
        if let (Some(q), true) = (orientation, p.factors.attitude) {
            graph.add_attitude(x, &q, &NoiseModel::isotropic(2, p.attitude_sigma)?)?;
        } else if p.factors.attitude {
            self.tally.attitude_skipped += 1;
        }
        if p.factors.heading {
            let yaw = match p.heading_source {
                HeadingSource::Ahrs => orientation.map(|q| yaw_of(&q)),
                HeadingSource::Magnetometer => match (self.field, orientation) {
                    (Some((_, field)), Some(q)) => magnetic_heading(&field, &q, p.declination),
                    _ => None,
                },
            };
            // The bias from the first heading on, at every keyframe after it, heading factor
            // or not, so that its walk is unbroken.
            let h = Key::heading_bias(k);
            if let Some(bias) = p
                .heading_bias
                .filter(|_| yaw.is_some() || self.heading_bias_from.is_some())
            {
                match (self.heading_bias_from, self.keyframes.last()) {
                    (Some(_), Some(previous)) => {
                        let dt = (stamp - previous.stamp) as f64 * 1e-9;
                        let sigma = (bias.walk * dt.sqrt()).max(1e-9);
                        graph.add_scalar_random_walk(
                            Key::heading_bias(k - 1),
                            h,
                            &NoiseModel::isotropic(1, sigma)?,
                        )?;
                    }
                    _ => {
                        graph.add_prior_scalar(h, 0.0, &NoiseModel::isotropic(1, bias.sigma)?)?;
                        self.heading_bias_from = Some(k);
                    }
                }
                self.pending_values.insert(h, &self.heading_bias)?;
            }
            let noise = NoiseModel::isotropic(2, p.heading_sigma)?;
            match (yaw, p.heading_bias) {
                (Some(yaw), Some(_)) => graph.add_biased_heading(x, h, yaw, &noise)?,
                (Some(yaw), None) => graph.add_heading(x, yaw, &noise)?,
                (None, _) => self.tally.heading_skipped += 1,
            }
        }
        if p.factors.non_holonomic {
            let noise = NoiseModel::isotropic(2, p.non_holonomic_sigma)?
                .robust(RobustKernel::Huber(p.non_holonomic_huber))?;
            if let Some(prior) = p.travel_direction {
                let force = match prior.side_slip_sigma {
                    Some(_) => self.lateral_force.unwrap_or(0.0) - self.bias.accelerometer.y,
                    None => 0.0,
                };
                graph.add_non_holonomic_slip((x, v), TRAVEL_DIRECTION, force, &noise)?;
            } else {
                graph.add_non_holonomic(x, v, &noise)?;
            }
        }
        Ok(())
    }

    /// A keyframe at `stamp`, with the IMU factor from the previous one.
    fn keyframe(&mut self, stamp: u64, gnss: Option<EnuFix>) -> Result<(), MappingError> {
        self.integrate_to(stamp)?;
        let k = self.keyframes.len() as u64;
        let predicted = self.predict()?;
        let pim = self.pim.as_ref().expect("keyframe after start");
        self.pending.add_combined_imu(
            (Key::pose(k - 1), Key::velocity(k - 1)),
            (Key::pose(k), Key::velocity(k)),
            (Key::bias(k - 1), Key::bias(k)),
            pim,
        )?;
        self.add_keyframe_factors(k, stamp, gnss)?;
        self.pending_values.insert(Key::pose(k), &predicted.pose)?;
        self.pending_values
            .insert(Key::velocity(k), &predicted.velocity)?;
        self.pending_values.insert(Key::bias(k), &self.bias)?;
        let with_gnss = gnss.is_some() && self.params.factors.gnss;
        self.keyframes.push(Keyframe {
            index: k,
            stamp,
            gnss: with_gnss,
        });
        self.await_wheels(k, stamp);
        if with_gnss {
            self.tally.gnss_used += 1;
            if let Some(last) = self.last_gnss_keyframe {
                self.tally.longest_gnss_gap_s = self
                    .tally
                    .longest_gnss_gap_s
                    .max((stamp - last) as f64 * 1e-9);
            }
            self.last_gnss_keyframe = Some(stamp);
        } else {
            self.tally.keyframes_without_gnss += 1;
        }
        self.commit_update(k)
    }

    /// Keyframe `k` at `stamp` waits for the wheel message whose interval holds it, once the
    /// campaign has wheel odometry.
    fn await_wheels(&mut self, k: u64, stamp: u64) {
        if self.params.wheel_odometry.is_some() && self.wheels.is_some() {
            self.wheel_keyframes.push_back((k, stamp));
        }
    }

    /// Hands the pending factors to iSAM2 and reads back the newest state.
    fn commit_update(&mut self, k: u64) -> Result<(), MappingError> {
        let started = std::time::Instant::now();
        self.isam.update(&self.pending, &self.pending_values)?;
        self.tally
            .update_times
            .push(started.elapsed().as_secs_f64());
        self.pending = FactorGraph::new();
        self.pending_values = Values::new();
        self.tally.keyframes += 1;
        self.state = NavState {
            pose: self.isam.estimate_of(Key::pose(k))?,
            velocity: self.isam.estimate_of(Key::velocity(k))?,
        };
        self.bias = self.isam.estimate_of(Key::bias(k))?;
        if self.params.gnss_time_offset.is_some() {
            self.gnss_time_offset = self.isam.estimate_of(GNSS_TIME_OFFSET)?;
        }
        if self.params.gnss_lever_arm.is_some() {
            self.gnss_lever_arm = self.isam.estimate_of(GNSS_LEVER_ARM)?;
        }
        if self.heading_bias_from.is_some() {
            self.heading_bias = self.isam.estimate_of(Key::heading_bias(k))?;
        }
        if self.imu_noise_settled {
            self.pim.as_mut().expect("started").reset(&self.bias);
        } else {
            // Started before the IMU's sample interval was known: its messages' noise from now on.
            self.tally.imu_noise = Some(self.imu_noise());
            self.pim = Some(Preintegration::new(&self.params.imu, &self.bias)?);
        }
        Ok(())
    }

    /// Where base_link is at `stamp` (not before the latest keyframe, nor past the IMU): the
    /// latest keyframe's estimate moved by the IMU preintegrated since.
    pub fn pose_at(&mut self, stamp: u64) -> Result<Option<PoseAt>, MappingError> {
        let Some(last) = self.keyframes.last().copied() else {
            return Ok(None);
        };
        // Not before the keyframe, and not so far past the last IMU sample that the held motion
        // would be extrapolated (observations of another campaign, a camera beyond the IMU).
        let beyond_imu = self
            .last_imu_stamp
            .is_none_or(|imu| stamp.saturating_sub(imu) > self.params.max_imu_gap_ns);
        if stamp < last.stamp || beyond_imu {
            return Ok(None);
        }
        self.integrate_to(stamp)?;
        let world = self.predict()?.pose;
        Ok(Some(PoseAt {
            keyframe: last.index,
            from_keyframe: self.state.pose.inverse() * world,
            world,
            angular_velocity: self.turning(),
        }))
    }

    /// Runs one more update with whatever factors are pending (landmark factors after the last
    /// keyframe). Keyframes still waiting for wheel odometry that stopped more than
    /// `max_wheel_gap` before them are counted as in a gap.
    pub fn flush(&mut self) -> Result<(), MappingError> {
        if let (Some(params), Some(track)) = (&self.params.wheel_odometry, self.wheels) {
            let stopped = self
                .wheel_keyframes
                .iter()
                .filter(|(_, stamp)| stamp.saturating_sub(track.stamp) > params.max_gap_ns)
                .count() as u64;
            if stopped > 0 {
                self.tally.wheel_gaps += 1;
                self.tally.keyframes_in_wheel_gaps += stopped;
            }
            self.wheel_keyframes.clear();
        }
        if !self.pending.is_empty() || !self.pending_values.is_empty() {
            let started = std::time::Instant::now();
            self.isam.update(&self.pending, &self.pending_values)?;
            self.tally
                .update_times
                .push(started.elapsed().as_secs_f64());
            self.pending = FactorGraph::new();
            self.pending_values = Values::new();
        }
        Ok(())
    }
}

/// How long fixes before the start are kept for its course, ns.
const START_HISTORY_NS: u64 = 30_000_000_000;
/// A fix at most this long before the start gives its velocity, ns.
const VELOCITY_FROM_FIXES_NS: u64 = 5_000_000_000;
/// The acceleration the start's velocity from two fixes allows for between them, m/s² (a
/// car pulling away; a field rover's is a fraction).
const START_ACCELERATION: f64 = 1.0;
/// Time constant of the low-pass that takes gravity's direction from the accelerometer, s.
const GRAVITY_TIME_CONSTANT: f64 = 1.0;
/// The distance over which the lateral force is low-passed, m: a tyre's relaxation length, the
/// distance its slip takes to build up after the force changes (about half a tyre's
/// circumference for car and field tyres alike); the relief's bumps and the accelerometer's
/// noise average out over it too.
const RELAXATION_LENGTH: f64 = 0.3;
/// σ of the roll and pitch taken from gravity, rad: an accelerating rover's specific force
/// leans by atan(a / g), 3° at 0.5 m/s², 10° as a car pulls away.
const GRAVITY_TILT_SIGMA: f64 = 0.15;

/// ENU yaw of base_link's forward axis (0 east, counter-clockwise).
pub fn yaw_of(q: &UnitQuaternion<f64>) -> f64 {
    let forward = q * Vector3::x();
    forward.y.atan2(forward.x)
}

/// The heading from the magnetometer: the field in base_link, levelled with the AHRS's roll and
/// pitch; magnetic north lies at ENU angle 90° − declination, so yaw = (90° − D) − (angle of
/// magnetic north from the forward axis). None when the horizontal field vanishes.
pub fn magnetic_heading(
    field: &Vector3<f64>,
    orientation: &UnitQuaternion<f64>,
    declination: f64,
) -> Option<f64> {
    let yaw = yaw_of(orientation);
    // Levelled body frame: the orientation with its yaw taken out.
    let tilt = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -yaw) * orientation;
    let level = tilt * field;
    let horizontal = level.xy().norm();
    (horizontal > 1e-9 && horizontal.is_finite()).then(|| {
        let north_from_forward = level.y.atan2(level.x);
        let heading = std::f64::consts::FRAC_PI_2 - declination - north_from_forward;
        (heading + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn magnetic_heading_undoes_tilt_and_declination() {
        // Earth's field at the simulator's datum: 23 µT horizontal toward magnetic north, which
        // lies 3° east of true north (ENU angle 87°), 42 µT down.
        let d = 3f64.to_radians();
        let world = Vector3::new(23e-6 * d.sin(), 23e-6 * d.cos(), -42e-6);
        for (roll, pitch, yaw) in [(0.0, 0.0, 0.3), (0.1, -0.05, 2.9), (-0.08, 0.12, -1.7)] {
            let q = UnitQuaternion::from_euler_angles(roll, pitch, yaw);
            let body = q.inverse() * world;
            let heading = magnetic_heading(&body, &q, d).unwrap();
            assert!((heading - yaw).abs() < 1e-9, "yaw {yaw}: {heading}");
        }
        assert_eq!(
            magnetic_heading(
                &Vector3::new(0.0, 0.0, -4e-5),
                &UnitQuaternion::identity(),
                d
            ),
            None
        );
    }
}
