//! A campaign file (`campaigns/*.toml`): the season, the vineyard, the traverse, the sensors and
//! the seed — everything `vinept simulate` needs, so the same file gives the same recording.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::errors::ErrorSpec;
use super::layout::{LayoutParams, VineyardChanges};
use super::sensors::{GnssSpec, ImuSpec, WheelSpec};
use super::trajectory::TraverseParams;

/// The paper's four campaigns (its campaign table).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Season {
    /// 12/02: cloudy, bare stems, grass ≈ 5 cm.
    February,
    /// 20/03: sunny, bare stems, grass ≈ 20 cm.
    March,
    /// 14/08: sunny, branches, leaves and fruit, grass ≈ 5 cm.
    August,
    /// 11/09: cloudy, branches, leaves and fruit, grass ≈ 20 cm.
    September,
}

impl Season {
    pub fn sunny(self) -> bool {
        matches!(self, Season::March | Season::August)
    }
    pub fn foliage(self) -> bool {
        matches!(self, Season::August | Season::September)
    }
    /// Grass height, m.
    pub fn grass(self) -> f64 {
        match self {
            Season::February | Season::August => 0.05,
            Season::March | Season::September => 0.20,
        }
    }
}

/// The colour camera's optical frame, as the RealSense driver names it.
pub const OPTICAL_FRAME: &str = "camera_color_optical_frame";

/// The RGB-D camera (RealSense D435-like, depth aligned to colour) and where it sits.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraSpec {
    pub width: u32,
    pub height: u32,
    pub fps: f64,
    /// Horizontal field of view of the colour stream, degrees (D435 RGB: 69°).
    pub hfov_deg: f64,
    /// base_link → camera_link, m and roll/pitch/yaw rad; the optical frame follows the ROS
    /// convention (z forward, x right, y down).
    pub translation: [f64; 3],
    pub rpy: [f64; 3],
}

impl CameraSpec {
    /// The pinhole intrinsics of this camera (centred principal point, no distortion).
    pub fn intrinsics(&self) -> crate::io::sensors::CameraIntrinsics {
        let f = self.width as f64 / 2.0 / (self.hfov_deg.to_radians() / 2.0).tan();
        crate::io::sensors::CameraIntrinsics {
            width: self.width,
            height: self.height,
            fx: f,
            fy: f,
            cx: self.width as f64 / 2.0 - 0.5,
            cy: self.height as f64 / 2.0 - 0.5,
            distortion_model: "plumb_bob".into(),
            distortion: vec![0.0; 5],
            frame_id: OPTICAL_FRAME.into(),
        }
    }

    /// base_link → the optical frame (z forward, x right, y down).
    pub fn optical_mount(&self) -> nalgebra::Isometry3<f64> {
        use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
        let r = self.rpy;
        Isometry3::from_parts(
            Translation3::from(Vector3::from(self.translation)),
            UnitQuaternion::from_euler_angles(r[0], r[1], r[2]),
        ) * optical_in_camera_link()
    }
}

/// camera_link → its optical frame: the ROS convention's fixed rotation (roll −90°, yaw −90°).
pub fn optical_in_camera_link() -> nalgebra::Isometry3<f64> {
    let half_pi = std::f64::consts::FRAC_PI_2;
    nalgebra::Isometry3::from_parts(
        nalgebra::Translation3::identity(),
        nalgebra::UnitQuaternion::from_euler_angles(-half_pi, 0.0, -half_pi),
    )
}

impl Default for CameraSpec {
    fn default() -> Self {
        // Mounted frontally (as on the paper's Husky), turned towards the row on the right. The
        // D435's colour stream at 640 × 480 is a 4:3 crop of its 69° × 42° sensor: fx ≈ 607–615
        // px in the camera_info of real units (campaigns/README.md), 55.2° across.
        CameraSpec {
            width: 640,
            height: 480,
            fps: 30.0,
            hfov_deg: 55.2,
            translation: [0.45, 0.0, 0.55],
            rpy: [0.0, 0.12, -0.6],
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CampaignSpec {
    pub name: String,
    pub seed: u64,
    pub season: Season,
    /// Seconds of the traverse to record (`None`: all of it). Short CI variants set it.
    pub duration: Option<f64>,
    /// A surveyed vineyard (GeoJSON) to simulate instead of generating one.
    pub layout: Option<PathBuf>,
    /// The seed the vineyard (rows, posts, vines, the lean of the posts) is generated from,
    /// when it is not `seed`: another season's campaign in the same vineyard, with its own
    /// traverse, sensors and errors. Default: `seed`.
    pub vineyard_seed: Option<u64>,
    pub vineyard: LayoutParams,
    /// What changed in the vineyard since the `vineyard_seed`'s campaign (`[changes]`).
    pub changes: VineyardChanges,
    pub traverse: TraverseParams,
    pub camera: CameraSpec,
    pub imu: ImuSpec,
    pub gnss: GnssSpec,
    pub wheels: WheelSpec,
    /// What the campaign is for; `None` (a user's own campaign): anything.
    pub purpose: Option<Purpose>,
    /// What the recording gets wrong and does not say (`[errors]`: a preset, groups switched
    /// `off`, and any group's keys; default: the realistic preset).
    pub errors: ErrorSpec,
}

/// Training campaigns are exported for the detector and never scored; evaluation campaigns are
/// scored and never exported for training.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Purpose {
    Training,
    Evaluation,
}

impl Default for CampaignSpec {
    fn default() -> Self {
        CampaignSpec {
            name: "campaign".into(),
            seed: 1,
            season: Season::August,
            duration: None,
            layout: None,
            vineyard_seed: None,
            vineyard: LayoutParams::default(),
            changes: VineyardChanges::default(),
            traverse: TraverseParams::default(),
            camera: CameraSpec::default(),
            imu: ImuSpec::default(),
            gnss: GnssSpec::default(),
            wheels: WheelSpec::default(),
            purpose: None,
            errors: ErrorSpec::default(),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum CampaignError {
    #[error("{path}: {message}")]
    Invalid { path: String, message: String },
}

impl CampaignSpec {
    /// The seed of the vineyard's layout.
    pub fn vineyard_seed(&self) -> u64 {
        self.vineyard_seed.unwrap_or(self.seed)
    }

    /// Reads a campaign file; keys left out keep their defaults, unknown keys are errors. A
    /// relative `layout` path is taken relative to the campaign file.
    pub fn from_file(path: &Path) -> Result<CampaignSpec, CampaignError> {
        let invalid = |message: String| CampaignError::Invalid {
            path: path.display().to_string(),
            message,
        };
        let text = std::fs::read_to_string(path).map_err(|e| invalid(e.to_string()))?;
        let mut table: toml::Table = toml::from_str(&text).map_err(|e| invalid(e.to_string()))?;
        let errors = match table.remove("errors") {
            None => ErrorSpec::default(),
            Some(toml::Value::Table(t)) => {
                ErrorSpec::from_table(t).map_err(|e| invalid(format!("[errors] {e}")))?
            }
            Some(other) => return Err(invalid(format!("errors: expected a table, got {other}"))),
        };
        let mut spec: CampaignSpec = toml::Value::Table(table)
            .try_into()
            .map_err(|e: toml::de::Error| invalid(e.to_string()))?;
        spec.errors = errors;
        if let Some(layout) = &spec.layout {
            if layout.is_relative() {
                spec.layout = Some(path.parent().unwrap_or(Path::new(".")).join(layout));
            }
        }
        spec.validate().map_err(invalid)?;
        Ok(spec)
    }

    /// Every number finite, and every size, rate and duration in a range a campaign can have:
    /// checked before anything is simulated, so a typo is an error, not a hang or a panic.
    pub fn validate(&self) -> Result<(), String> {
        let value = toml::Value::try_from(self).map_err(|e| e.to_string())?;
        not_finite("", &value)?;
        let in_range = |key: &str, v: f64, lo: f64, hi: f64, unit: &str| -> Result<(), String> {
            if v > lo && v <= hi {
                Ok(())
            } else {
                Err(format!(
                    "{key} = {v} must be above {lo} and at most {hi}{unit}"
                ))
            }
        };
        let (c, l, t) = (&self.camera, &self.vineyard, &self.traverse);
        if let Some(d) = self.duration {
            in_range("duration", d, 0.0, 86_400.0, " s")?;
        }
        in_range("camera.width", c.width.into(), 15.0, 8192.0, " px")?;
        in_range("camera.height", c.height.into(), 15.0, 8192.0, " px")?;
        in_range("camera.fps", c.fps, 0.0, 240.0, " Hz")?;
        in_range("camera.hfov_deg", c.hfov_deg, 0.0, 170.0, "°")?;
        in_range("imu.rate_hz", self.imu.rate_hz, 0.0, 4000.0, " Hz")?;
        in_range("gnss.rate_hz", self.gnss.rate_hz, 0.0, 100.0, " Hz")?;
        in_range(
            "gnss.single_correlation_s",
            self.gnss.single_correlation_s,
            0.0,
            86_400.0,
            " s",
        )?;
        if self.gnss.single_sigma_h < 0.0 || self.gnss.single_noise_h < 0.0 {
            return Err("gnss.single_sigma_h and gnss.single_noise_h must be ≥ 0".into());
        }
        // 0 Hz is a rover without wheel odometry.
        if self.wheels.rate_hz != 0.0 {
            in_range("wheels.rate_hz", self.wheels.rate_hz, 0.0, 1000.0, " Hz")?;
        }
        if self.wheels.speed_noise < 0.0 || self.wheels.yaw_rate_noise < 0.0 {
            return Err("wheels.speed_noise and wheels.yaw_rate_noise must be ≥ 0".into());
        }
        in_range("vineyard.rows", l.rows.into(), 0.0, 1000.0, "")?;
        in_range("vineyard.row_length", l.row_length, 0.0, 5000.0, " m")?;
        in_range("vineyard.row_spacing", l.row_spacing, 0.0, 50.0, " m")?;
        in_range("vineyard.pole_spacing", l.pole_spacing, 0.0, 100.0, " m")?;
        in_range("vineyard.trunk_spacing", l.trunk_spacing, 0.05, 100.0, " m")?;
        in_range("traverse.speed", t.speed, 0.0, 10.0, " m/s")?;
        in_range("traverse.max_yaw_rate", t.max_yaw_rate, 0.0, 10.0, " rad/s")?;
        in_range(
            "traverse.max_acceleration",
            t.max_acceleration,
            0.0,
            20.0,
            " m/s²",
        )?;
        in_range(
            "traverse.max_lateral_acceleration",
            t.max_lateral_acceleration,
            0.0,
            20.0,
            " m/s²",
        )?;
        // A surveyed layout brings its own rows.
        if t.inter_rows == 0 || (self.layout.is_none() && t.inter_rows >= l.rows as usize) {
            return Err(format!(
                "traverse.inter_rows = {} must be at least 1 and fewer than vineyard.rows ({})",
                t.inter_rows, l.rows
            ));
        }
        let ch = &self.changes;
        if !(ch.post_move_m >= 0.0 && ch.post_move_m <= 100.0) {
            return Err(format!(
                "changes.post_move_m = {} must be in [0, 100] m",
                ch.post_move_m
            ));
        }
        in_range("changes.within_m", ch.within_m, 0.0, 1000.0, " m")?;
        for (key, p) in [
            ("vineyard.missing_pole", l.missing_pole),
            ("vineyard.replaced_pole", l.replaced_pole),
            ("vineyard.missing_vine", l.missing_vine),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(format!(
                    "{key} = {p} is a probability: it must be in [0, 1]"
                ));
            }
        }
        Ok(())
    }
}

/// The first number in `value` that is not finite, by its dotted key.
fn not_finite(key: &str, value: &toml::Value) -> Result<(), String> {
    let child = |k: &str| {
        if key.is_empty() {
            k.to_string()
        } else {
            format!("{key}.{k}")
        }
    };
    match value {
        toml::Value::Float(f) if !f.is_finite() => Err(format!("{key} = {f} must be finite")),
        toml::Value::Table(t) => t.iter().try_for_each(|(k, v)| not_finite(&child(k), v)),
        toml::Value::Array(a) => a
            .iter()
            .enumerate()
            .try_for_each(|(i, v)| not_finite(&format!("{key}[{i}]"), v)),
        _ => Ok(()),
    }
}
