//! What a real rover's sensors, its calibration and its survey get wrong that the recording does
//! not say (a campaign file's `[errors]`). Each source is drawn per campaign from a random stream
//! of its own, so switching one off leaves the others' draws as they were (the error budget).
//! The simulator renders and moves with the true values, publishes the nominal ones, and writes
//! the truth only to the `<name>_truth.json` sidecar ([`Truth`]).
//!
//! Two presets: `realistic` (the default; magnitudes and their sources in campaigns/README.md)
//! and `ideal` (nothing is wrong: the recording holds the exact calibration, stamps and σ).

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use super::campaign::CampaignSpec;
use super::sensors::FieldDisturbance;
use crate::io::sensors::CameraIntrinsics;

/// The presets a campaign's `[errors]` starts from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Preset {
    Ideal,
    Realistic,
}

/// Mounting: the truth differs from the nominal `/tf_static` by these σ, per axis.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationErrors {
    /// Camera mount rotation (deg) and translation (m).
    pub camera_rotation_deg: f64,
    pub camera_translation_m: f64,
    /// GNSS antenna lever arm, m.
    pub antenna_m: f64,
    /// IMU mounting rotation against base_link, deg.
    pub imu_rotation_deg: f64,
}

/// The colour camera's lens: rendered with these errors, published with the factory values.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IntrinsicErrors {
    /// σ of the focal lengths as a share (fx and fy drawn together, with a tenth of it apart).
    pub focal_share: f64,
    /// σ of the principal point, px.
    pub principal_point_px: f64,
    /// σ of the plumb-bob k1 the lens really has (the published model has none).
    pub k1: f64,
}

/// Stamps: when a sensor's message says its data was taken, against when it was.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimingErrors {
    /// The camera's stamp is late by a latency drawn in this range (ms), with jitter σ (ms).
    pub camera_latency_ms: [f64; 2],
    pub camera_jitter_ms: f64,
    /// σ of the camera clock's drift against the IMU's, ppm.
    pub camera_clock_drift_ppm: f64,
    /// The GNSS driver stamps on receipt: late by a latency in this range (ms), jitter σ (ms).
    pub gnss_latency_ms: [f64; 2],
    pub gnss_jitter_ms: f64,
    /// Depth is captured apart from colour by up to this share of a frame period (either way).
    pub depth_offset_frames: f64,
}

/// The depth camera's systematic errors, on top of its per-pixel noise.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DepthErrors {
    /// σ of the campaign's depth scale error (a share).
    pub scale: f64,
    /// Share of the depth noise σ that is spatially correlated (the rest stays per pixel), and
    /// the correlation length of that part, px.
    pub correlated_share: f64,
    pub correlation_px: f64,
    /// Background pixels beside a nearer surface that take its depth (stereo matching window).
    pub edge_fattening_px: u32,
    /// The stereo baseline (m) that leaves a band without depth beside each foreground edge
    /// (the part of the background one imager sees and the other does not); 0 = none.
    pub stereo_baseline_m: f64,
}

/// How the GNSS driver fills NavSatFix's covariance.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CovarianceReport {
    /// The true σ of each fix (what no driver knows).
    True,
    /// nmea_navsat_driver's: (HDOP × the quality's accuracy)², 4 × that vertically, APPROXIMATED.
    Hdop,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GnssErrors {
    /// Time-correlated error of fixed solutions (first-order Gauss–Markov): σ (m, horizontal;
    /// 1.5 × vertically) and correlation time (s).
    pub correlated_m: f64,
    pub correlation_s: f64,
    /// Under canopy (seasons in leaf) the correlated σ and the rate of float episodes are
    /// multiplied by this.
    pub canopy_factor: f64,
    /// Wrong fixes reported as fixed: episodes per hour, horizontal σ of their offset (m), and
    /// how long each lasts (s).
    pub wrong_fixes_per_hour: f64,
    pub wrong_fix_m: f64,
    pub wrong_fix_s: [f64; 2],
    pub covariance: CovarianceReport,
    /// The base station's datum against the survey's: σ east/north and up, m.
    pub datum_offset_m: f64,
    pub datum_offset_up_m: f64,
}

/// What bends the magnetic field the AHRS takes its heading from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HeadingErrors {
    /// Hard iron left after calibration, σ per axis, µT.
    pub hard_iron_ut: f64,
    /// Soft iron: σ of each element of (matrix − identity).
    pub soft_iron: f64,
    /// Motor current's field: µT at 1 m/s (rolling) plus the same per 0.5 m/s² (accelerating),
    /// along a fixed direction of the body.
    pub motor_ut: f64,
    /// A steel-reinforced or metal post's field at 0.5 m, falling off with the cube of distance, µT.
    pub post_ut: f64,
    /// Time constant with which the AHRS filter follows its magnetometer, s.
    pub ahrs_time_constant_s: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LayoutErrors {
    /// σ of the lean of intermediate poles, deg (in a random direction).
    pub pole_lean_deg: f64,
}

/// The ground and how the rover moves on it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TerrainErrors {
    /// σ of the vineyard's slope across its rows (a hillside, drawn per campaign), deg.
    pub cross_slope_deg: f64,
    /// σ of the slowly wandering side-slip (heading minus direction of travel), deg, and the
    /// range its periods are drawn from, s.
    pub slip_deg: f64,
    pub slip_period_s: [f64; 2],
    /// Side-slip (nose uphill) per unit of cross-slope angle.
    pub slip_per_slope: f64,
    /// Side-slip out of turns per m/s² of lateral acceleration (skid steering), deg.
    pub turn_slip_deg_per_mps2: f64,
}

/// What the wheel odometry gets wrong: the wheels roll on an effective radius the driver does
/// not know, slip on the soil, and a skid-steer turns on wider a track than its wheels'.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WheelErrors {
    /// σ of the campaign's distance scale error (a share: effective rolling radius against the
    /// nominal one).
    pub scale: f64,
    /// σ of the longitudinal slip that wanders as the soil changes (a share), and its
    /// correlation time, s.
    pub slip: f64,
    pub slip_correlation_s: f64,
    /// The range the skid-steer's effective track width is drawn from, as a multiple of the
    /// wheels' own: the odometry's yaw rate over-reads every turn by it.
    pub track_factor: [f64; 2],
}

/// Where the ground-truth file's points were surveyed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SurveyModel {
    /// The exact base of each landmark.
    Exact,
    /// RTK rover pole at each landmark's base.
    RtkBase,
    /// Georeferenced aerial imagery: the top of each landmark as seen from above.
    AerialTop,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SurveyErrors {
    pub model: SurveyModel,
    /// σ of each surveyed point, per horizontal axis, m.
    pub sigma_m: f64,
}

/// Every error source of a campaign.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ErrorSpec {
    pub calibration: CalibrationErrors,
    pub intrinsics: IntrinsicErrors,
    pub timing: TimingErrors,
    pub depth: DepthErrors,
    pub gnss: GnssErrors,
    pub heading: HeadingErrors,
    pub terrain: TerrainErrors,
    pub wheels: WheelErrors,
    pub layout: LayoutErrors,
    pub survey: SurveyErrors,
}

/// The groups of [`ErrorSpec`], by their names in a campaign file.
pub const GROUPS: [&str; 10] = [
    "calibration",
    "intrinsics",
    "timing",
    "depth",
    "gnss",
    "heading",
    "terrain",
    "wheels",
    "layout",
    "survey",
];

impl Default for ErrorSpec {
    fn default() -> Self {
        ErrorSpec::preset(Preset::Realistic)
    }
}

impl ErrorSpec {
    pub fn preset(preset: Preset) -> ErrorSpec {
        match preset {
            Preset::Ideal => ErrorSpec {
                calibration: CalibrationErrors {
                    camera_rotation_deg: 0.0,
                    camera_translation_m: 0.0,
                    antenna_m: 0.0,
                    imu_rotation_deg: 0.0,
                },
                intrinsics: IntrinsicErrors {
                    focal_share: 0.0,
                    principal_point_px: 0.0,
                    k1: 0.0,
                },
                timing: TimingErrors {
                    camera_latency_ms: [0.0, 0.0],
                    camera_jitter_ms: 0.0,
                    camera_clock_drift_ppm: 0.0,
                    gnss_latency_ms: [0.0, 0.0],
                    gnss_jitter_ms: 0.0,
                    depth_offset_frames: 0.0,
                },
                depth: DepthErrors {
                    scale: 0.0,
                    correlated_share: 0.0,
                    correlation_px: 32.0,
                    edge_fattening_px: 0,
                    stereo_baseline_m: 0.0,
                },
                gnss: GnssErrors {
                    correlated_m: 0.0,
                    correlation_s: 120.0,
                    canopy_factor: 1.0,
                    wrong_fixes_per_hour: 0.0,
                    wrong_fix_m: 0.0,
                    wrong_fix_s: [2.0, 10.0],
                    covariance: CovarianceReport::True,
                    datum_offset_m: 0.0,
                    datum_offset_up_m: 0.0,
                },
                heading: HeadingErrors {
                    hard_iron_ut: 0.0,
                    soft_iron: 0.0,
                    motor_ut: 0.0,
                    post_ut: 0.0,
                    ahrs_time_constant_s: 10.0,
                },
                terrain: TerrainErrors {
                    cross_slope_deg: 0.0,
                    slip_deg: 0.0,
                    slip_period_s: [5.0, 20.0],
                    slip_per_slope: 0.0,
                    turn_slip_deg_per_mps2: 0.0,
                },
                wheels: WheelErrors {
                    scale: 0.0,
                    slip: 0.0,
                    slip_correlation_s: 3.0,
                    track_factor: [1.0, 1.0],
                },
                layout: LayoutErrors { pole_lean_deg: 0.0 },
                survey: SurveyErrors {
                    model: SurveyModel::Exact,
                    sigma_m: 0.0,
                },
            },
            Preset::Realistic => ErrorSpec {
                calibration: CalibrationErrors {
                    camera_rotation_deg: 0.7,
                    camera_translation_m: 0.015,
                    antenna_m: 0.015,
                    imu_rotation_deg: 0.7,
                },
                intrinsics: IntrinsicErrors {
                    focal_share: 0.007,
                    principal_point_px: 3.0,
                    k1: 0.03,
                },
                timing: TimingErrors {
                    camera_latency_ms: [15.0, 45.0],
                    camera_jitter_ms: 2.0,
                    camera_clock_drift_ppm: 30.0,
                    gnss_latency_ms: [50.0, 100.0],
                    gnss_jitter_ms: 5.0,
                    depth_offset_frames: 0.5,
                },
                depth: DepthErrors {
                    scale: 0.015,
                    correlated_share: 0.6,
                    correlation_px: 32.0,
                    edge_fattening_px: 2,
                    stereo_baseline_m: 0.05,
                },
                gnss: GnssErrors {
                    correlated_m: 0.02,
                    correlation_s: 120.0,
                    canopy_factor: 2.0,
                    wrong_fixes_per_hour: 3.0,
                    wrong_fix_m: 0.3,
                    wrong_fix_s: [2.0, 10.0],
                    covariance: CovarianceReport::Hdop,
                    datum_offset_m: 0.03,
                    datum_offset_up_m: 0.05,
                },
                heading: HeadingErrors {
                    hard_iron_ut: 0.5,
                    soft_iron: 0.02,
                    motor_ut: 1.0,
                    post_ut: 2.0,
                    ahrs_time_constant_s: 10.0,
                },
                terrain: TerrainErrors {
                    cross_slope_deg: 3.0,
                    slip_deg: 0.5,
                    slip_period_s: [5.0, 20.0],
                    slip_per_slope: 0.3,
                    turn_slip_deg_per_mps2: 2.0,
                },
                wheels: WheelErrors {
                    scale: 0.02,
                    slip: 0.02,
                    slip_correlation_s: 3.0,
                    track_factor: [1.3, 1.7],
                },
                layout: LayoutErrors { pole_lean_deg: 2.5 },
                survey: SurveyErrors {
                    model: SurveyModel::RtkBase,
                    sigma_m: 0.02,
                },
            },
        }
    }

    /// Sets one group (a name of [`GROUPS`]) to the ideal preset's: that source switched off.
    pub fn switch_off(&mut self, group: &str) -> Result<(), String> {
        let ideal = ErrorSpec::preset(Preset::Ideal);
        match group {
            "calibration" => self.calibration = ideal.calibration,
            "intrinsics" => self.intrinsics = ideal.intrinsics,
            "timing" => self.timing = ideal.timing,
            "depth" => self.depth = ideal.depth,
            "gnss" => self.gnss = ideal.gnss,
            "heading" => self.heading = ideal.heading,
            "terrain" => self.terrain = ideal.terrain,
            "wheels" => self.wheels = ideal.wheels,
            "layout" => self.layout = ideal.layout,
            "survey" => self.survey = ideal.survey,
            other => {
                return Err(format!(
                    "no error group {other:?} (groups: {})",
                    GROUPS.join(", ")
                ))
            }
        }
        Ok(())
    }

    /// An `[errors]` table: `preset` (default realistic), `off` (groups switched off), then any
    /// group's keys, which replace the preset's; unknown keys are errors.
    pub fn from_table(mut table: toml::Table) -> Result<ErrorSpec, String> {
        let preset = match table.remove("preset") {
            None => Preset::Realistic,
            Some(toml::Value::String(s)) => toml::Value::String(s.clone())
                .try_into::<Preset>()
                .map_err(|_| format!("preset {s:?}: expected \"ideal\" or \"realistic\""))?,
            Some(other) => return Err(format!("preset: expected a string, got {other}")),
        };
        let mut spec = ErrorSpec::preset(preset);
        match table.remove("off") {
            None => {}
            Some(toml::Value::Array(groups)) => {
                for g in groups {
                    let name = g
                        .as_str()
                        .ok_or_else(|| format!("off: expected group names, got {g}"))?;
                    spec.switch_off(name)?;
                }
            }
            Some(other) => return Err(format!("off: expected a list of group names, got {other}")),
        }
        let toml::Value::Table(mut merged) =
            toml::Value::try_from(&spec).map_err(|e| e.to_string())?
        else {
            unreachable!("a struct serialises to a table")
        };
        for (group, value) in table {
            let (Some(toml::Value::Table(base)), toml::Value::Table(keys)) =
                (merged.get_mut(&group), &value)
            else {
                return Err(format!(
                    "{group}: not an error group with keys (groups: {})",
                    GROUPS.join(", ")
                ));
            };
            base.extend(keys.clone());
        }
        let spec: ErrorSpec = toml::Value::Table(merged)
            .try_into()
            .map_err(|e: toml::de::Error| e.message().to_string())?;
        spec.validate()?;
        Ok(spec)
    }

    /// `ideal`, `realistic`, or a TOML file holding an `[errors]` table's keys.
    pub fn from_argument(argument: &str) -> Result<ErrorSpec, String> {
        match argument {
            "ideal" => Ok(ErrorSpec::preset(Preset::Ideal)),
            "realistic" => Ok(ErrorSpec::preset(Preset::Realistic)),
            path => {
                let text = std::fs::read_to_string(path).map_err(|e| format!("{path}: {e}"))?;
                let table: toml::Table =
                    toml::from_str(&text).map_err(|e| format!("{path}: {e}"))?;
                ErrorSpec::from_table(table).map_err(|e| format!("{path}: {e}"))
            }
        }
    }

    /// Every magnitude finite and non-negative, every range ordered.
    pub fn validate(&self) -> Result<(), String> {
        let c = &self.calibration;
        let i = &self.intrinsics;
        let t = &self.timing;
        let d = &self.depth;
        let g = &self.gnss;
        let h = &self.heading;
        let values = [
            ("calibration.camera_rotation_deg", c.camera_rotation_deg),
            ("calibration.camera_translation_m", c.camera_translation_m),
            ("calibration.antenna_m", c.antenna_m),
            ("calibration.imu_rotation_deg", c.imu_rotation_deg),
            ("intrinsics.focal_share", i.focal_share),
            ("intrinsics.principal_point_px", i.principal_point_px),
            ("intrinsics.k1", i.k1),
            ("timing.camera_jitter_ms", t.camera_jitter_ms),
            ("timing.camera_clock_drift_ppm", t.camera_clock_drift_ppm),
            ("timing.gnss_jitter_ms", t.gnss_jitter_ms),
            ("timing.depth_offset_frames", t.depth_offset_frames),
            ("depth.scale", d.scale),
            ("depth.correlated_share", d.correlated_share),
            ("depth.stereo_baseline_m", d.stereo_baseline_m),
            ("gnss.correlated_m", g.correlated_m),
            ("gnss.canopy_factor", g.canopy_factor),
            ("gnss.wrong_fixes_per_hour", g.wrong_fixes_per_hour),
            ("gnss.wrong_fix_m", g.wrong_fix_m),
            ("gnss.datum_offset_m", g.datum_offset_m),
            ("gnss.datum_offset_up_m", g.datum_offset_up_m),
            ("heading.hard_iron_ut", h.hard_iron_ut),
            ("heading.soft_iron", h.soft_iron),
            ("heading.motor_ut", h.motor_ut),
            ("heading.post_ut", h.post_ut),
            ("terrain.cross_slope_deg", self.terrain.cross_slope_deg),
            ("terrain.slip_deg", self.terrain.slip_deg),
            ("terrain.slip_per_slope", self.terrain.slip_per_slope),
            (
                "terrain.turn_slip_deg_per_mps2",
                self.terrain.turn_slip_deg_per_mps2,
            ),
            ("wheels.scale", self.wheels.scale),
            ("wheels.slip", self.wheels.slip),
            ("layout.pole_lean_deg", self.layout.pole_lean_deg),
            ("survey.sigma_m", self.survey.sigma_m),
        ];
        for (name, v) in values {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{name} = {v}: must be finite and ≥ 0"));
            }
        }
        for (name, v) in [
            ("depth.correlation_px", d.correlation_px),
            ("gnss.correlation_s", g.correlation_s),
            ("heading.ahrs_time_constant_s", h.ahrs_time_constant_s),
            ("wheels.slip_correlation_s", self.wheels.slip_correlation_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} = {v}: must be finite and > 0"));
            }
        }
        for (name, [a, b]) in [
            ("timing.camera_latency_ms", t.camera_latency_ms),
            ("timing.gnss_latency_ms", t.gnss_latency_ms),
            ("gnss.wrong_fix_s", g.wrong_fix_s),
            ("terrain.slip_period_s", self.terrain.slip_period_s),
            ("wheels.track_factor", self.wheels.track_factor),
        ] {
            if !(a.is_finite() && b.is_finite() && 0.0 <= a && a <= b) {
                return Err(format!(
                    "{name} = [{a}, {b}]: must be finite with 0 ≤ first ≤ second"
                ));
            }
        }
        if d.correlated_share > 1.0 || t.depth_offset_frames > 1.0 {
            return Err(
                "depth.correlated_share and timing.depth_offset_frames are at most 1".into(),
            );
        }
        // A σ beyond these draws slopes no rover drives and side-slips no tracker holds.
        if self.terrain.cross_slope_deg > 10.0 || self.terrain.slip_deg > 10.0 {
            return Err(
                "terrain.cross_slope_deg and terrain.slip_deg are at most 10 (σ, deg)".into(),
            );
        }
        // A scale or slip beyond these is a flat tyre or a wheel spinning in mud, not a campaign.
        if self.wheels.scale > 0.2 || self.wheels.slip > 0.2 || self.wheels.track_factor[0] < 1.0 {
            return Err(
                "wheels.scale and wheels.slip are at most 0.2 (σ, a share); wheels.track_factor is at least 1".into(),
            );
        }
        if self.terrain.slip_period_s[0] <= 0.0 {
            return Err("terrain.slip_period_s: periods must be longer than 0 s".into());
        }
        if g.wrong_fix_s[1] <= 0.0 && g.wrong_fixes_per_hour > 0.0 {
            return Err("gnss.wrong_fix_s: wrong fixes must last longer than 0 s".into());
        }
        Ok(())
    }
}

/// The random stream of one error source: the campaign seed and the source's own constant.
pub fn stream(seed: u64, source: &str) -> ChaCha8Rng {
    // FNV-1a of the name, so each source's stream is fixed by its name alone.
    let tag = source.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    });
    ChaCha8Rng::seed_from_u64(seed ^ tag)
}

pub fn normal(rng: &mut ChaCha8Rng) -> f64 {
    rng.sample(StandardNormal)
}

pub fn normal3(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    Vector3::new(normal(rng), normal(rng), normal(rng))
}

/// A uniform draw in [a, b] (a when the range is empty).
pub fn uniform(rng: &mut ChaCha8Rng, [a, b]: [f64; 2]) -> f64 {
    if b > a {
        rng.gen_range(a..=b)
    } else {
        a
    }
}

/// A small rotation with σ `deg` per axis.
pub fn small_rotation(rng: &mut ChaCha8Rng, deg: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(normal3(rng) * deg.to_radians())
}

/// A mount as the truth file writes it: translation (m) and roll, pitch, yaw (rad).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Mount {
    pub translation: [f64; 3],
    pub rpy: [f64; 3],
}

impl Mount {
    pub fn of(iso: &Isometry3<f64>) -> Mount {
        let (r, p, y) = iso.rotation.euler_angles();
        Mount {
            translation: iso.translation.vector.into(),
            rpy: [r, p, y],
        }
    }
    pub fn isometry(&self) -> Isometry3<f64> {
        let [r, p, y] = self.rpy;
        Isometry3::from_parts(
            Translation3::from(Vector3::from(self.translation)),
            UnitQuaternion::from_euler_angles(r, p, y),
        )
    }
}

/// The stamp errors of one campaign (seconds).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Timing {
    pub camera_latency_s: f64,
    pub camera_jitter_s: f64,
    pub camera_clock_drift_ppm: f64,
    pub gnss_latency_s: f64,
    pub gnss_jitter_s: f64,
    /// Depth capture minus colour capture.
    pub depth_offset_s: f64,
}

impl Timing {
    pub fn draw(spec: &TimingErrors, frame_period: f64, seed: u64) -> Timing {
        let mut rng = stream(seed, "timing");
        Timing {
            camera_latency_s: uniform(&mut rng, spec.camera_latency_ms) * 1e-3,
            camera_jitter_s: spec.camera_jitter_ms * 1e-3,
            camera_clock_drift_ppm: normal(&mut rng) * spec.camera_clock_drift_ppm,
            gnss_latency_s: uniform(&mut rng, spec.gnss_latency_ms) * 1e-3,
            gnss_jitter_s: spec.gnss_jitter_ms * 1e-3,
            depth_offset_s: rng.gen_range(-1.0..=1.0) * spec.depth_offset_frames * frame_period,
        }
    }

    /// The camera's stamp of data captured at `t` (s from the start): late by the latency, the
    /// jitter (never before the capture), and the clock's drift.
    pub fn camera_stamp(&self, t: f64, rng: &mut ChaCha8Rng) -> f64 {
        let late = (self.camera_latency_s + self.camera_jitter_s * normal(rng)).max(0.0);
        t * (1.0 + self.camera_clock_drift_ppm * 1e-6) + late
    }

    pub fn gnss_stamp(&self, t: f64, rng: &mut ChaCha8Rng) -> f64 {
        t + (self.gnss_latency_s + self.gnss_jitter_s * normal(rng)).max(0.0)
    }
}

/// The camera's lens as the truth file writes it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Lens {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// plumb_bob [k1, k2, p1, p2, k3].
    pub distortion: Vec<f64>,
}

impl Lens {
    pub fn of(k: &CameraIntrinsics) -> Lens {
        Lens {
            fx: k.fx,
            fy: k.fy,
            cx: k.cx,
            cy: k.cy,
            distortion: k.distortion.clone(),
        }
    }
}

/// What one campaign's rover truly is, drawn from its `[errors]`: the simulator renders and
/// moves with these, and publishes the nominal values of the campaign file.
#[derive(Clone, Debug)]
pub struct Drawn {
    /// base_link → camera_link, and → the colour optical frame.
    pub camera_link: Isometry3<f64>,
    pub optical_mount: Isometry3<f64>,
    pub intrinsics: CameraIntrinsics,
    /// base_link → the IMU frame.
    pub imu_mount: UnitQuaternion<f64>,
    /// The GNSS antenna in base_link.
    pub antenna: Vector3<f64>,
    pub timing: Timing,
    pub depth_scale_error: f64,
    pub field: FieldDisturbance,
    /// The wheels' true distance per nominal metre, and the skid-steer's track factor.
    pub wheel_scale: f64,
    pub track_factor: f64,
}

impl Drawn {
    pub fn draw(spec: &CampaignSpec) -> Drawn {
        let e = &spec.errors;
        let c = &spec.camera;
        let mut rng = stream(spec.seed, "calibration");
        let nominal = Mount {
            translation: c.translation,
            rpy: c.rpy,
        }
        .isometry();
        let camera_link = Isometry3::from_parts(
            Translation3::from(
                nominal.translation.vector + normal3(&mut rng) * e.calibration.camera_translation_m,
            ),
            nominal.rotation * small_rotation(&mut rng, e.calibration.camera_rotation_deg),
        );
        let antenna =
            Vector3::from(spec.gnss.antenna) + normal3(&mut rng) * e.calibration.antenna_m;
        let imu_mount = small_rotation(&mut rng, e.calibration.imu_rotation_deg);
        let optical_mount = camera_link * super::campaign::optical_in_camera_link();

        let mut rng = stream(spec.seed, "intrinsics");
        let mut intrinsics = c.intrinsics();
        let i = &e.intrinsics;
        let common = normal(&mut rng) * i.focal_share;
        intrinsics.fx *= 1.0 + common + 0.1 * i.focal_share * normal(&mut rng);
        intrinsics.fy *= 1.0 + common + 0.1 * i.focal_share * normal(&mut rng);
        intrinsics.cx += normal(&mut rng) * i.principal_point_px;
        intrinsics.cy += normal(&mut rng) * i.principal_point_px;
        intrinsics.distortion = vec![normal(&mut rng) * i.k1, 0.0, 0.0, 0.0, 0.0];
        if e.intrinsics.k1 == 0.0 {
            intrinsics.distortion = vec![0.0; 5];
        }

        let depth_scale_error = normal(&mut stream(spec.seed, "depth")) * e.depth.scale;
        let mut rng = stream(spec.seed, "wheels");
        let wheel_scale = 1.0 + normal(&mut rng) * e.wheels.scale;
        let track_factor = uniform(&mut rng, e.wheels.track_factor);
        Drawn {
            camera_link,
            optical_mount,
            intrinsics,
            imu_mount,
            antenna,
            timing: Timing::draw(&e.timing, 1.0 / c.fps, spec.seed),
            depth_scale_error,
            field: FieldDisturbance::draw(&e.heading, spec.seed),
            wheel_scale,
            track_factor,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_table_starts_from_its_preset_and_replaces_only_the_keys_it_names() {
        let table: toml::Table =
            toml::from_str("preset = \"ideal\"\n[gnss]\nwrong_fixes_per_hour = 10.0\n").unwrap();
        let spec = ErrorSpec::from_table(table).unwrap();
        let mut want = ErrorSpec::preset(Preset::Ideal);
        want.gnss.wrong_fixes_per_hour = 10.0;
        assert_eq!(spec, want);
        let table: toml::Table = toml::from_str("off = [\"gnss\", \"depth\"]\n").unwrap();
        let spec = ErrorSpec::from_table(table).unwrap();
        let ideal = ErrorSpec::preset(Preset::Ideal);
        assert_eq!((&spec.gnss, &spec.depth), (&ideal.gnss, &ideal.depth));
        assert_eq!(spec.timing, ErrorSpec::preset(Preset::Realistic).timing);
    }

    #[test]
    fn bad_tables_say_what_is_wrong() {
        let err = |text: &str| ErrorSpec::from_table(toml::from_str(text).unwrap()).unwrap_err();
        assert!(err("preset = \"kind\"").contains("\"kind\""));
        assert!(err("off = [\"weather\"]").contains("no error group \"weather\""));
        assert!(err("[gnss]\nwrong_fixes = 1.0").contains("wrong_fixes"));
        assert!(err("[depth]\nscale = -0.1").contains("depth.scale = -0.1"));
        assert!(err("[timing]\ngnss_latency_ms = [100.0, 50.0]").contains("timing.gnss_latency_ms"));
        assert!(err("[terrain]\ncross_slope_deg = 45.0").contains("terrain.cross_slope_deg"));
        assert!(err("[terrain]\nslip_period_s = [0.0, 5.0]").contains("terrain.slip_period_s"));
        assert!(err("seasons = 3").contains("seasons"));
    }

    #[test]
    fn each_source_has_its_own_stream() {
        let a: f64 = stream(7, "timing").gen();
        let b: f64 = stream(7, "gnss").gen();
        assert_ne!(a, b);
        assert_eq!(a, stream(7, "timing").gen::<f64>());
    }
}
