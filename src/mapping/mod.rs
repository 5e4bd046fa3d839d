//! The mapping back-end (paper §III-D): robot localisation on a factor graph solved with iSAM2
//! (IMU preintegration, RTK-GPS, attitude, heading, non-holonomic factors; the GNSS time offset
//! as online calibration), landmark data association (deferred per-track commitment, MAD
//! rejection, class-aware merging), bearing–range landmark factors, and the map refinement after
//! the traverse (DBSCAN, zero-displacement factors, full re-optimisation).
//!
//! Its output, a [`MapResult`], is plain data in the local ENU frame of its [`Datum`]; the
//! writers in `crate::output` turn it into files.

pub mod association;
pub mod localization;
pub mod prior_map;
pub mod refinement;
pub mod rows;

use std::time::Instant;

use gtsam_sys::{Key, LmParams, Marginals, NoiseModel, Values};
use nalgebra::{Isometry3, Matrix3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::config::Config;
use crate::geo::Datum;
use crate::io::sensors::{GnssFix, ImuSample, MagneticSample, WheelSample};
use crate::landmarks::LandmarkClass;
use crate::perception::observations::Observation;
use association::{AssociationParams, AssociationTally, Associator, CameraModel};
use localization::{
    HeadingBias, LocalizationParams, LocalizationTally, Localizer, ScalarPrior, SensorMounts,
    StartPose, CAMERA_CLOCK_DRIFT, CAMERA_ROTATION, CAMERA_TIME_OFFSET, CAMERA_TRANSLATION,
    DEPTH_SCALE, GNSS_LEVER_ARM, GNSS_TIME_OFFSET, TRAVEL_DIRECTION, WHEEL_SCALE,
};
use prior_map::{ChangeHint, LockOnParams, MatchParams, MatchTally, PriorMap};

#[derive(Debug, thiserror::Error)]
pub enum MappingError {
    #[error(transparent)]
    Gtsam(#[from] gtsam_sys::Error),
    /// The traverse ended before the graph could start.
    #[error("no keyframe could be made: {0}")]
    NotStarted(String),
    #[error("a covariance is not invertible: {0}")]
    Singular(String),
}

/// One landmark of the final map.
#[derive(Clone, Debug, PartialEq)]
pub struct LandmarkEstimate {
    /// The map's own id, from 0 in the order landmarks were created.
    pub id: u64,
    /// c_j: the class most of its observations voted for (weighted by confidence).
    pub class: LandmarkClass,
    /// ℓ_j* in ENU, m.
    pub enu: Vector3<f64>,
    /// Marginal covariance of `enu` (ENU axes), m².
    pub covariance: Matrix3<f64>,
    /// Bearing–range observations (factors) attached to it.
    pub observations: usize,
    /// Tracker identities whose observations were committed to it.
    pub tracks: usize,
    /// Landmark variables fused into this map point by the refinement (its own id first); one
    /// entry when refinement found no partner.
    pub members: Vec<u64>,
    /// The vineyard row it stands in, when known.
    pub row: Option<u32>,
}

impl LandmarkEstimate {
    /// Standard deviations east and north, m.
    pub fn sigma_en(&self) -> (f64, f64) {
        (
            self.covariance[(0, 0)].max(0.0).sqrt(),
            self.covariance[(1, 1)].max(0.0).sqrt(),
        )
    }

    /// Horizontal σ, m: √(σ_e² + σ_n²), the horizontal distance RMS (DRMS).
    pub fn sigma_horizontal(&self) -> f64 {
        (self.covariance[(0, 0)] + self.covariance[(1, 1)])
            .max(0.0)
            .sqrt()
    }
}

/// The optimised robot state at one keyframe.
#[derive(Clone, Debug, PartialEq)]
pub struct TrajectoryPose {
    /// Sensor time of the keyframe, ns.
    pub stamp: u64,
    /// T_k: `base_link` in ENU.
    pub pose: Isometry3<f64>,
    /// v_k in ENU, m/s.
    pub velocity: Vector3<f64>,
    /// Marginal σ of the position (ENU axes), m, when computed.
    pub position_sigma: Option<Vector3<f64>>,
    /// Whether an RTK-GPS factor constrains this keyframe.
    pub gnss: bool,
}

/// What the back-end made: the map, the trajectory and the account of the run.
#[derive(Clone, Debug, PartialEq)]
pub struct MapResult {
    /// Origin of the ENU frame of `landmarks` and `trajectory`.
    pub datum: Datum,
    pub landmarks: Vec<LandmarkEstimate>,
    pub trajectory: Vec<TrajectoryPose>,
    pub report: MappingReport,
}

/// What a localisation made: the trajectory and the matched map landmarks as a [`MapResult`]
/// (no refinement, no rows of its own: the map's), the association's account, the change hints.
#[derive(Clone, Debug, PartialEq)]
pub struct LocalizationRun {
    pub result: MapResult,
    pub matching: MatchTally,
    pub changes: Vec<ChangeHint>,
}

/// Counts and timings of a back-end run, for the run report.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct MappingReport {
    pub localization: LocalizationTally,
    pub association: AssociationTally,
    pub refinement: RefinementReport,
    /// Map points written (clusters fused when `fuse_clusters`).
    pub map_points: usize,
    pub map_points_by_class: std::collections::BTreeMap<String, usize>,
    pub rows: RowsReport,
    pub calibration: CalibrationReport,
    pub timings: BackendTimings,
}

impl MappingReport {
    /// `map_points` and `map_points_by_class` of the points written.
    fn count_map_points(&mut self, points: &[LandmarkEstimate]) {
        self.map_points = points.len();
        for l in points {
            *self
                .map_points_by_class
                .entry(l.class.name().into())
                .or_default() += 1;
        }
    }
}

/// What the graph estimated of the set-up (online calibration), each beside its prior.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CalibrationReport {
    /// How late the GNSS stamps were, s (`calibration.gnss_time_offset`).
    pub gnss_time_offset: Option<CalibrationEstimate>,
    /// Where the GNSS antenna truly sits from its nominal lever arm, m
    /// (`calibration.gnss_lever_arm`).
    pub gnss_lever_arm: Option<TranslationEstimate>,
    /// How late the camera's stamps were, s (`calibration.camera_time_offset`; this and the
    /// camera's other calibrations are none without a landmark factor).
    pub camera_time_offset: Option<CalibrationEstimate>,
    /// How much later the camera's stamps got per second, s/s (`calibration.camera_clock_drift`;
    /// the time offset is then the one at the first frame with observations).
    pub camera_clock_drift: Option<CalibrationEstimate>,
    /// Where the camera truly sits from the nominal mount, m (`calibration.camera_translation`).
    pub camera_translation: Option<TranslationEstimate>,
    /// How the camera's mount is rotated from the nominal one, rad (`calibration.camera_rotation`).
    pub camera_rotation: Option<RotationEstimate>,
    /// The depth camera's reported over its true depth (`calibration.depth_scale`).
    pub depth_scale: Option<CalibrationEstimate>,
    /// The AHRS heading's bias over the keyframes, rad (`calibration.heading_bias`).
    pub heading_bias: Option<HeadingBiasEstimate>,
    /// How the rover travelled off base_link's x axis (`calibration.travel_direction`).
    pub travel_direction: Option<TravelDirectionEstimate>,
    /// The wheels' true distance per distance the odometry reported (`calibration.wheel_scale`;
    /// none without wheel odometry).
    pub wheel_scale: Option<CalibrationEstimate>,
}

/// The direction of travel in base_link: its angles to the left of and above the x axis (rad;
/// the IMU's misalignment to the wheels) and the side-slip per m/s² of lateral specific force
/// (rad s²/m; the heading turned by it from the course, nose into the force), when estimated.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TravelDirectionEstimate {
    pub left: CalibrationEstimate,
    pub up: CalibrationEstimate,
    pub side_slip: Option<CalibrationEstimate>,
}

/// The AHRS heading's bias as estimated along the traverse (a random walk, one value per
/// keyframe): how far the AHRS was off, counter-clockwise.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct HeadingBiasEstimate {
    pub mean: f64,
    pub min: f64,
    pub max: f64,
    /// σ at the last keyframe, from the final marginals.
    pub sigma_last: f64,
    pub prior: HeadingBias,
}

/// One calibration's estimate and σ from the final marginals, with its prior.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CalibrationEstimate {
    pub estimate: f64,
    pub sigma: f64,
    pub prior: ScalarPrior,
}

/// A mount translation from its nominal one, along base_link's x, y and z axes.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TranslationEstimate {
    pub x: CalibrationEstimate,
    pub y: CalibrationEstimate,
    pub z: CalibrationEstimate,
}

/// A mount rotation from its nominal one: the components of its rotation vector about
/// base_link's x (roll), y (pitch) and z (yaw) axes.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RotationEstimate {
    pub roll: CalibrationEstimate,
    pub pitch: CalibrationEstimate,
    pub yaw: CalibrationEstimate,
}

impl CalibrationEstimate {
    /// Whether the data told the graph more than its prior: a σ under half the prior's. When
    /// not, the campaign did not make it observable and the estimate stays near the nominal.
    pub fn observed(&self) -> bool {
        self.sigma < 0.5 * self.prior.sigma
    }
}

/// How a calibration quantity is written in a warning.
struct Quantity<'a> {
    name: String,
    estimate: &'a CalibrationEstimate,
    unit: &'static str,
    scale: f64,
    /// What the campaign lacked when the quantity is unobserved.
    unobserved_because: &'static str,
    /// What to check when it is far from its nominal value.
    far: String,
}

impl CalibrationReport {
    /// The calibration a run report (`run_report.json`) gives under `mapping.calibration`, as a
    /// map run wrote it: what later stages (the evaluation, the seasons' sight lines) read back.
    pub fn from_run_report(text: &str) -> Result<Self, serde_json::Error> {
        #[derive(Deserialize)]
        struct Mapping {
            calibration: CalibrationReport,
        }
        #[derive(Deserialize)]
        struct RunReport {
            mapping: Mapping,
        }
        serde_json::from_str::<RunReport>(text).map(|r| r.mapping.calibration)
    }

    /// An estimate the campaign did not make observable, or one far (beyond twice the prior's
    /// σ) from its nominal value, one line each.
    pub fn warnings(&self) -> Vec<String> {
        let both_sides = "few landmarks seen from both sides of a row";
        let mut quantities = Vec::new();
        for (sensor, estimate, unobserved_because, key) in [
            (
                "GNSS",
                &self.gnss_time_offset,
                "few turns or changes of speed",
                "gnss",
            ),
            (
                "camera",
                &self.camera_time_offset,
                "few landmarks seen from both sides of a row or in turns",
                "camera",
            ),
        ] {
            let Some(estimate) = estimate else { continue };
            quantities.push(Quantity {
                name: format!("the {sensor} time offset"),
                estimate,
                unit: " ms",
                scale: 1e3,
                unobserved_because,
                far: format!("the {sensor} stamps are late by this, far from calibration.{key}_time_offset_nominal: check the driver's stamping"),
            });
        }
        // Not z: the landmarks' heights are free, and the antenna's height shows only through
        // roll and pitch, so each stays at its prior in most campaigns.
        for (what, translation, unobserved_because) in [
            ("camera mount", &self.camera_translation, both_sides),
            ("GNSS antenna", &self.gnss_lever_arm, "few turns"),
        ] {
            let Some(t) = translation else { continue };
            for (axis, estimate) in [("x", &t.x), ("y", &t.y)] {
                quantities.push(Quantity {
                    name: format!("the {what}'s {axis} offset"),
                    estimate,
                    unit: " m",
                    scale: 1.0,
                    unobserved_because,
                    far: format!(
                        "the {what} sits this far from where /tf_static puts it: measure it again"
                    ),
                });
            }
        }
        if let Some(r) = &self.camera_rotation {
            for (axis, estimate) in [("roll", &r.roll), ("pitch", &r.pitch), ("yaw", &r.yaw)] {
                quantities.push(Quantity {
                    name: format!("the camera mount's {axis}"),
                    estimate,
                    unit: "°",
                    scale: 1f64.to_degrees(),
                    unobserved_because: both_sides,
                    far: "the camera's mount is turned this far from /tf_static's: check the mount and the published extrinsics".into(),
                });
            }
        }
        if let Some(t) = &self.travel_direction {
            let imu = "the IMU is turned this far from the wheels' axis: check the IMU's mount and /tf_static";
            let slip = "the tyres slip this much: soft or wet ground, tyre pressure";
            for (name, estimate, unobserved_because, far) in [
                (
                    "the direction of travel's angle to the left of base_link's x axis",
                    Some(&t.left),
                    "few turns, where the accelerations show the IMU's heading apart from the course",
                    imu,
                ),
                (
                    "the direction of travel's angle above base_link's x axis",
                    Some(&t.up),
                    "few fixes: the heights of the track show it",
                    imu,
                ),
                (
                    "the side-slip per m/s² of lateral force",
                    t.side_slip.as_ref(),
                    "little change of lateral force: a cross-slope driven both ways, turns",
                    slip,
                ),
            ] {
                let Some(estimate) = estimate else { continue };
                quantities.push(Quantity {
                    name: name.into(),
                    estimate,
                    unit: "°",
                    scale: 1f64.to_degrees(),
                    unobserved_because,
                    far: far.into(),
                });
            }
        }
        if let Some(estimate) = &self.camera_clock_drift {
            quantities.push(Quantity {
                name: "the camera clock's drift".into(),
                estimate,
                unit: " ppm",
                scale: 1e6,
                unobserved_because: "few turns spread over the campaign",
                far: "the camera's clock runs this far from the IMU's: sync it (e.g. RealSense global time)".into(),
            });
        }
        if let Some(estimate) = &self.wheel_scale {
            quantities.push(Quantity {
                name: "the wheels' distance scale".into(),
                estimate,
                unit: "",
                scale: 1.0,
                unobserved_because: "few GNSS fixes while the wheels rolled",
                far: "the wheels roll on a radius this far from the driver's: check the tyre pressure and the controller's wheel radius".into(),
            });
        }
        if let Some(estimate) = &self.depth_scale {
            quantities.push(Quantity {
                name: "the depth scale".into(),
                estimate,
                unit: "",
                scale: 1.0,
                unobserved_because: both_sides,
                far: "the depth camera's scale is this far off: run its self-calibration".into(),
            });
        }
        let mut warnings = Vec::new();
        if let Some(h) = &self.heading_bias {
            let worst = if h.max.abs() > h.min.abs() {
                h.max
            } else {
                h.min
            };
            if worst.abs() > 2.0 * h.prior.sigma {
                warnings.push(format!(
                    "the AHRS heading was off by up to {:.1}° (mean {:.1}°), beyond twice calibration.heading_bias_sigma: calibrate its magnetometer (hard and soft iron) on the rover",
                    worst.to_degrees(), h.mean.to_degrees()
                ));
            }
        }
        for q in quantities {
            let (e, u) = (q.estimate, q.unit);
            let at = |v: f64| v * q.scale;
            if !e.observed() {
                warnings.push(format!(
                    "{} was hardly observed (σ {:.3}{u} of the prior's {:.3}{u}: {}); its estimate {:.3}{u} stays near the nominal {:.3}{u}",
                    q.name, at(e.sigma), at(e.prior.sigma), q.unobserved_because, at(e.estimate), at(e.prior.nominal)
                ));
            }
            if (e.estimate - e.prior.nominal).abs() > 2.0 * e.prior.sigma {
                warnings.push(format!(
                    "{} is {:.3} ± {:.3}{u}, beyond twice the prior's σ from the nominal {:.3}{u} ({})",
                    q.name, at(e.estimate), at(e.sigma), at(e.prior.nominal), q.far
                ));
            }
        }
        warnings
    }
}

/// What the row assignment found (see [`rows`]).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct RowsReport {
    pub enabled: bool,
    pub rows: u32,
    /// Azimuth of the rows, degrees counter-clockwise from east.
    pub azimuth_deg: f64,
    /// Map points in no row.
    pub without_row: usize,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct RefinementReport {
    pub enabled: bool,
    /// Landmark variables before refinement, per class.
    pub landmarks_by_class: std::collections::BTreeMap<String, usize>,
    /// ε_cluster per class, m.
    pub epsilon: std::collections::BTreeMap<String, f64>,
    pub clusters: usize,
    /// Landmark variables inside clusters.
    pub clustered_landmarks: usize,
    pub zero_displacement_factors: usize,
    /// Cost ½Σ‖e‖² of the graph before and after the re-optimisation.
    pub error_before: f64,
    pub error_after: f64,
}

/// Wall times of the back-end, s.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct BackendTimings {
    pub isam2_updates: usize,
    pub isam2_update_median: f64,
    pub isam2_update_p99: f64,
    pub isam2_update_max: f64,
    pub isam2_total: f64,
    pub refinement: f64,
    pub marginals: f64,
}

impl BackendTimings {
    fn from_updates(times: &[f64]) -> BackendTimings {
        let mut sorted = times.to_vec();
        sorted.sort_by(f64::total_cmp);
        let at = |q: f64| {
            if sorted.is_empty() {
                0.0
            } else {
                crate::stats::quantile(&sorted, q)
            }
        };
        BackendTimings {
            isam2_updates: sorted.len(),
            isam2_update_median: at(0.5),
            isam2_update_p99: at(0.99),
            isam2_update_max: at(1.0),
            isam2_total: sorted.iter().sum(),
            ..Default::default()
        }
    }
}

/// A traverse's inputs to the back-end, each in any order.
#[derive(Clone, Copy, Debug)]
pub struct TraverseInputs<'a> {
    pub imu: &'a [ImuSample],
    pub gnss: &'a [GnssFix],
    pub magnetic: &'a [MagneticSample],
    /// The wheel odometry's messages (none when the campaign has no wheel odometry).
    pub wheels: &'a [WheelSample],
    /// The perception stage's observations (a frame's share the stamp of its colour image).
    pub observations: &'a [Observation],
}

/// Maps a whole traverse: the inputs fed to a [`Backend`] (see [`feed`]), then finished.
/// `progress(done, total)` is called every thousand inputs.
pub fn map_traverse(
    config: &Config,
    mounts: SensorMounts,
    camera: CameraModel,
    inputs: TraverseInputs,
    progress: impl FnMut(u64, u64),
) -> Result<MapResult, MappingError> {
    let mut backend = Backend::new(config, mounts, camera, config.localization.datum());
    feed(&mut backend, inputs, progress)?;
    backend.finish()
}

/// Localises a whole traverse against `map` (see [`prior_map`]), from `start` when given, else
/// from the first GNSS fix among `inputs`.
pub fn localize_traverse(
    config: &Config,
    mounts: SensorMounts,
    camera: CameraModel,
    map: PriorMap,
    start: Option<StartPose>,
    inputs: TraverseInputs,
    progress: impl FnMut(u64, u64),
) -> Result<LocalizationRun, MappingError> {
    let mut backend = Backend::localizing(config, mounts, camera, map, start);
    feed(&mut backend, inputs, progress)?;
    backend.finish_localization()
}

/// Feeds a traverse to `backend`: the inputs merged by sensor stamp (at equal stamps the IMU
/// first, so a frame sees the motion up to it, then magnetometer and wheels, GNSS and frames).
pub fn feed(
    backend: &mut Backend,
    inputs: TraverseInputs,
    mut progress: impl FnMut(u64, u64),
) -> Result<(), MappingError> {
    enum Input<'a> {
        Imu(&'a ImuSample),
        Magnetic(&'a MagneticSample),
        Wheel(&'a WheelSample),
        Gnss(&'a GnssFix),
        Frame(&'a [Observation]),
    }
    let mut observations: Vec<&Observation> = inputs.observations.iter().collect();
    observations.sort_by_key(|o| (o.stamp, o.track_id));
    let owned: Vec<Observation> = observations.into_iter().cloned().collect();
    let frames: Vec<&[Observation]> = owned.chunk_by(|a, b| a.stamp == b.stamp).collect();
    let mut events: Vec<(u64, u8, Input)> = Vec::with_capacity(
        inputs.imu.len()
            + inputs.gnss.len()
            + inputs.magnetic.len()
            + inputs.wheels.len()
            + frames.len(),
    );
    events.extend(inputs.imu.iter().map(|s| (s.stamp, 0, Input::Imu(s))));
    events.extend(
        inputs
            .magnetic
            .iter()
            .map(|s| (s.stamp, 1, Input::Magnetic(s))),
    );
    events.extend(inputs.wheels.iter().map(|s| (s.stamp, 1, Input::Wheel(s))));
    events.extend(inputs.gnss.iter().map(|f| (f.stamp, 2, Input::Gnss(f))));
    events.extend(frames.iter().map(|f| (f[0].stamp, 3, Input::Frame(f))));
    events.sort_by_key(|(stamp, order, _)| (*stamp, *order));
    let total = events.len() as u64;
    for (i, (stamp, _, input)) in events.iter().enumerate() {
        match input {
            Input::Imu(s) => backend.imu(s)?,
            Input::Magnetic(m) => backend.magnetic(m),
            Input::Wheel(w) => backend.wheel(w)?,
            Input::Gnss(f) => backend.gnss(f)?,
            Input::Frame(o) => backend.frame(*stamp, o)?,
        }
        if i % 1000 == 0 {
            progress(i as u64, total);
        }
    }
    Ok(())
}

/// The refinement's settings.
#[derive(Clone, Debug)]
struct RefinementParams {
    enabled: bool,
    epsilon_factor: f64,
    zero_displacement_sigma: f64,
    min_samples: usize,
    fuse_clusters: bool,
}

/// The back-end over one traverse: feed it the sensor samples and the perception's observations
/// in stamp order, then [`Backend::finish`].
pub struct Backend {
    localizer: Localizer,
    associator: Associator,
    refinement: RefinementParams,
    landmarks_on: bool,
    trajectory_covariance: bool,
    rows: Option<rows::RowParams>,
    /// The change hints' range (m) and keyframes in view (localisation).
    change_range: f64,
    change_min_keyframes: usize,
}

impl Backend {
    /// `datum`: the ENU origin, or None to take the first valid fix.
    pub fn new(
        config: &Config,
        mounts: SensorMounts,
        camera: CameraModel,
        datum: Option<Datum>,
    ) -> Backend {
        let r = &config.refinement;
        Backend {
            localizer: Localizer::new(LocalizationParams::from_config(config), mounts, datum),
            associator: Associator::new(AssociationParams::from_config(config), camera),
            refinement: RefinementParams {
                enabled: r.enabled,
                epsilon_factor: r.epsilon_factor,
                zero_displacement_sigma: r.zero_displacement_sigma,
                min_samples: r.min_samples,
                fuse_clusters: r.fuse_clusters,
            },
            landmarks_on: config.factors.landmarks,
            trajectory_covariance: config.refinement.trajectory_covariance,
            rows: config.rows.enabled.then_some(rows::RowParams {
                gap: config.rows.gap,
                min_landmarks: config.rows.min_landmarks,
            }),
            change_range: config.localize.change_range,
            change_min_keyframes: config.localize.change_min_keyframes,
        }
    }

    /// The back-end of a localisation against `map`, in its datum, from `start` when given.
    pub fn localizing(
        config: &Config,
        mounts: SensorMounts,
        camera: CameraModel,
        map: PriorMap,
        start: Option<StartPose>,
    ) -> Backend {
        let mut backend = Backend::new(config, mounts, camera.clone(), Some(map.datum));
        backend.associator = Associator::with_prior_map(
            AssociationParams::from_config(config),
            camera,
            map,
            (
                MatchParams::from_config(config),
                LockOnParams::from_config(config),
            ),
        );
        if let Some(start) = start {
            backend.localizer.start_at(start);
        }
        backend
    }

    /// Runs `step`, then lets the association react to a keyframe it made.
    fn step(
        &mut self,
        stamp: u64,
        step: impl FnOnce(&mut Localizer) -> Result<(), MappingError>,
    ) -> Result<(), MappingError> {
        let before = self.localizer.keyframes().len();
        step(&mut self.localizer)?;
        if self.localizer.keyframes().len() > before {
            self.associator.after_keyframe(&mut self.localizer, stamp)?;
        }
        Ok(())
    }

    pub fn imu(&mut self, sample: &ImuSample) -> Result<(), MappingError> {
        self.step(sample.stamp, |l| l.imu(sample))
    }

    pub fn gnss(&mut self, fix: &GnssFix) -> Result<(), MappingError> {
        self.step(fix.stamp, |l| l.gnss(fix))
    }

    pub fn magnetic(&mut self, sample: &MagneticSample) {
        self.localizer.magnetic(sample);
    }

    pub fn wheel(&mut self, sample: &WheelSample) -> Result<(), MappingError> {
        self.localizer.wheel(sample)
    }

    /// The observations of one camera frame stamped `stamp`.
    pub fn frame(&mut self, stamp: u64, observations: &[Observation]) -> Result<(), MappingError> {
        if self.landmarks_on {
            self.associator
                .observe(&mut self.localizer, stamp, observations)
        } else {
            Ok(())
        }
    }

    /// Commits what is still buffered, refines the map and re-optimises.
    /// Ends a localisation: the trajectory, the map landmarks it matched (their estimates
    /// after this traverse), the association's account and the change hints.
    pub fn finish_localization(mut self) -> Result<LocalizationRun, MappingError> {
        let (datum, mut report) = self.close()?;
        let started = Instant::now();
        let solution = self.localizer.isam.estimate()?;
        let marginals = Marginals::new(&self.localizer.isam.factors(), &solution)?;
        report.calibration = self.calibration(&solution, &marginals)?;
        let trajectory = self.trajectory(&solution, &marginals)?;
        let (map, matching, unmapped) = self
            .associator
            .prior_map()
            .expect("a localising back-end has a prior map");
        let mut landmarks = Vec::new();
        for (j, v) in self.associator.landmarks.iter().enumerate() {
            if !v.in_graph {
                continue;
            }
            let prior = &map.landmarks[j];
            let covariance = marginals.covariance(v.key)?;
            landmarks.push(LandmarkEstimate {
                id: prior.id,
                class: prior.class,
                enu: solution.get(v.key)?,
                covariance: Matrix3::from_fn(|r, c| covariance[(r, c)]),
                observations: v.observations,
                tracks: v.tracks,
                members: vec![j as u64],
                row: prior.row,
            });
        }
        report.timings.marginals = started.elapsed().as_secs_f64();
        report.count_map_points(&landmarks);
        // In view: within change_range of the camera and inside its field of view.
        let camera = self.associator.camera();
        let range = (0.0, self.change_range);
        let in_view: Vec<usize> = map
            .landmarks
            .iter()
            .map(|l| {
                trajectory
                    .iter()
                    .filter(|k| camera.sees(&k.pose, &l.enu, range))
                    .count()
            })
            .collect();
        let matched: Vec<bool> = self
            .associator
            .landmarks
            .iter()
            .map(|v| v.in_graph)
            .collect();
        let changes = prior_map::change_hints(
            map,
            &matched,
            &in_view,
            self.change_min_keyframes,
            unmapped,
            |class| self.associator.merge_distance(class),
        );
        Ok(LocalizationRun {
            matching: matching.clone(),
            changes,
            result: MapResult {
                datum,
                landmarks,
                trajectory,
                report,
            },
        })
    }

    /// Commits what is still buffered and runs the last update: the report's tallies and
    /// timings so far, or why the graph never started.
    fn close(&mut self) -> Result<(Datum, MappingReport), MappingError> {
        let Some(datum) = self.localizer.datum() else {
            return Err(MappingError::NotStarted(
                "no valid GNSS fix in the campaign".into(),
            ));
        };
        if !self.localizer.started() {
            let t = &self.localizer.tally;
            let why = if t.imu_samples == 0 {
                "no IMU sample to take roll and pitch from gravity".to_string()
            } else {
                format!(
                    "neither a magnetometer nor fixes {} m apart for a heading",
                    self.localizer.start_course_distance()
                )
            };
            return Err(MappingError::NotStarted(if self.localizer.start_given() {
                format!("a start pose was given, but {why}")
            } else {
                format!("{} GNSS fixes came, but no orientation to start from: no AHRS orientation within localization.orientation_tolerance of a fix, and {why}", t.gnss_before_start)
            }));
        }
        self.associator.finish(&mut self.localizer)?;
        self.localizer.flush()?;
        let mut report = MappingReport {
            localization: std::mem::take(&mut self.localizer.tally),
            association: self.associator.tally.clone(),
            ..Default::default()
        };
        report.timings = BackendTimings::from_updates(&report.localization.update_times);
        Ok((datum, report))
    }

    pub fn finish(mut self) -> Result<MapResult, MappingError> {
        let (datum, mut report) = self.close()?;
        let started = Instant::now();
        let estimate = self.localizer.isam.estimate()?;
        let landmarks = &self.associator.landmarks;
        let positions: Vec<Vector3<f64>> = landmarks
            .iter()
            .map(|l| estimate.get(l.key))
            .collect::<Result<_, _>>()?;
        let mut refinement = RefinementReport {
            enabled: self.refinement.enabled,
            ..Default::default()
        };
        for l in landmarks {
            *refinement
                .landmarks_by_class
                .entry(l.class().name().into())
                .or_default() += 1;
        }
        // Clusters as lists of landmark indices, whatever their class.
        let mut clusters: Vec<Vec<usize>> = Vec::new();
        let (graph, solution) = if self.refinement.enabled {
            let mut graph = self.localizer.isam.factors();
            let noise = NoiseModel::isotropic(3, self.refinement.zero_displacement_sigma)?;
            for class in [LandmarkClass::Trunk, LandmarkClass::Pole] {
                let members: Vec<usize> = (0..landmarks.len())
                    .filter(|&i| landmarks[i].class() == class)
                    .collect();
                let xy: Vec<Vector2<f64>> = members.iter().map(|&i| positions[i].xy()).collect();
                let found = refinement::cluster(
                    &xy,
                    self.refinement.epsilon_factor,
                    self.refinement.min_samples,
                );
                if let Some(e) = found.epsilon {
                    refinement.epsilon.insert(class.name().into(), e);
                }
                for c in found.clusters {
                    let c: Vec<usize> = c.into_iter().map(|k| members[k]).collect();
                    for (a, b) in refinement::pairs(&c) {
                        graph.add_zero_displacement(landmarks[a].key, landmarks[b].key, &noise)?;
                        refinement.zero_displacement_factors += 1;
                    }
                    refinement.clustered_landmarks += c.len();
                    clusters.push(c);
                }
            }
            refinement.clusters = clusters.len();
            refinement.error_before = graph.error(&estimate)?;
            let solution = gtsam_sys::levenberg_marquardt(&graph, &estimate, &LmParams::default())?;
            refinement.error_after = graph.error(&solution)?;
            (graph, solution)
        } else {
            (self.localizer.isam.factors(), estimate)
        };
        report.timings.refinement = started.elapsed().as_secs_f64();

        let started = Instant::now();
        let marginals = Marginals::new(&graph, &solution)?;
        let mut result_landmarks = self.map_points(&solution, &marginals, &clusters)?;
        if let Some(params) = &self.rows {
            let xy: Vec<Vector2<f64>> = result_landmarks.iter().map(|l| l.enu.xy()).collect();
            let found = rows::assign_rows(&xy, params);
            for (l, row) in result_landmarks.iter_mut().zip(&found.rows) {
                l.row = *row;
            }
            report.rows = RowsReport {
                enabled: true,
                rows: found.row_count,
                azimuth_deg: found.azimuth.to_degrees(),
                without_row: found.rows.iter().filter(|r| r.is_none()).count(),
            };
        }
        report.calibration = self.calibration(&solution, &marginals)?;
        let trajectory = self.trajectory(&solution, &marginals)?;
        report.timings.marginals = started.elapsed().as_secs_f64();
        report.refinement = refinement;
        report.count_map_points(&result_landmarks);
        Ok(MapResult {
            datum,
            landmarks: result_landmarks,
            trajectory,
            report,
        })
    }

    /// What the graph estimated of the set-up, each beside its prior.
    fn calibration(
        &self,
        solution: &Values,
        marginals: &Marginals,
    ) -> Result<CalibrationReport, MappingError> {
        let mut calibration = CalibrationReport::default();
        let estimate =
            |key: Key, prior: ScalarPrior| -> Result<CalibrationEstimate, MappingError> {
                Ok(CalibrationEstimate {
                    estimate: solution.get(key)?,
                    sigma: marginals.covariance(key)?[(0, 0)].sqrt(),
                    prior,
                })
            };
        if let Some(prior) = self.localizer.gnss_time_offset_prior() {
            calibration.gnss_time_offset = Some(estimate(GNSS_TIME_OFFSET, prior)?);
        }
        if let Some((prior, keyframes)) = self.localizer.heading_bias() {
            let biases = keyframes
                .iter()
                .map(|k| solution.get::<f64>(Key::heading_bias(k.index)))
                .collect::<Result<Vec<f64>, _>>()?;
            let last = keyframes.last().expect("the bias starts at a keyframe");
            calibration.heading_bias = Some(HeadingBiasEstimate {
                mean: biases.iter().sum::<f64>() / biases.len() as f64,
                min: biases.iter().copied().fold(f64::INFINITY, f64::min),
                max: biases.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                sigma_last: marginals.covariance(Key::heading_bias(last.index))?[(0, 0)].sqrt(),
                prior,
            });
        }
        if let Some(prior) = self.localizer.travel_direction_prior() {
            let s: Vector3<f64> = solution.get(TRAVEL_DIRECTION)?;
            let covariance = marginals.covariance(TRAVEL_DIRECTION)?;
            let component = |i: usize, sigma: f64| CalibrationEstimate {
                estimate: s[i],
                sigma: covariance[(i, i)].sqrt(),
                prior: ScalarPrior {
                    nominal: 0.0,
                    sigma,
                },
            };
            calibration.travel_direction = Some(TravelDirectionEstimate {
                left: component(0, prior.angle_sigma),
                up: component(1, prior.angle_sigma),
                side_slip: prior.side_slip_sigma.map(|sigma| component(2, sigma)),
            });
        }
        if let Some(prior) = self.localizer.wheel_scale_prior() {
            calibration.wheel_scale = Some(estimate(WHEEL_SCALE, prior)?);
        }
        let camera = self.associator.camera_priors();
        if let Some(prior) = camera.time_offset {
            calibration.camera_time_offset = Some(estimate(CAMERA_TIME_OFFSET, prior)?);
        }
        if let Some(prior) = camera.clock_drift {
            calibration.camera_clock_drift = Some(estimate(CAMERA_CLOCK_DRIFT, prior)?);
        }
        if let Some(prior) = camera.depth_scale {
            calibration.depth_scale = Some(estimate(DEPTH_SCALE, prior)?);
        }
        let vector =
            |key: Key, prior: ScalarPrior| -> Result<[CalibrationEstimate; 3], MappingError> {
                let value: Vector3<f64> = solution.get(key)?;
                let covariance = marginals.covariance(key)?;
                Ok([0, 1, 2].map(|i| CalibrationEstimate {
                    estimate: value[i],
                    sigma: covariance[(i, i)].sqrt(),
                    prior,
                }))
            };
        if let Some(prior) = self.localizer.gnss_lever_arm_prior() {
            let [x, y, z] = vector(GNSS_LEVER_ARM, prior)?;
            calibration.gnss_lever_arm = Some(TranslationEstimate { x, y, z });
        }
        if let Some(prior) = camera.translation {
            let [x, y, z] = vector(CAMERA_TRANSLATION, prior)?;
            calibration.camera_translation = Some(TranslationEstimate { x, y, z });
        }
        if let Some(prior) = camera.rotation {
            let [roll, pitch, yaw] = vector(CAMERA_ROTATION, prior)?;
            calibration.camera_rotation = Some(RotationEstimate { roll, pitch, yaw });
        }
        Ok(calibration)
    }

    /// The map points: every landmark variable, or with `fuse_clusters` one per cluster at the
    /// members' mean, with the covariance of its best-observed member.
    fn map_points(
        &self,
        solution: &Values,
        marginals: &Marginals,
        clusters: &[Vec<usize>],
    ) -> Result<Vec<LandmarkEstimate>, MappingError> {
        let landmarks = &self.associator.landmarks;
        let mut groups: Vec<Vec<usize>> = Vec::new();
        let mut in_cluster = vec![false; landmarks.len()];
        if self.refinement.fuse_clusters {
            for c in clusters {
                c.iter().for_each(|&i| in_cluster[i] = true);
                groups.push(c.clone());
            }
        }
        groups.extend(
            (0..landmarks.len())
                .filter(|&i| !in_cluster[i])
                .map(|i| vec![i]),
        );
        groups.sort_by_key(|g| g[0]);
        let mut points = Vec::with_capacity(groups.len());
        for group in groups {
            let mut enu = Vector3::zeros();
            let mut votes = [0.0; 2];
            let (mut observations, mut tracks) = (0, 0);
            for &i in &group {
                enu += solution.get::<Vector3<f64>>(landmarks[i].key)?;
                votes[0] += landmarks[i].votes[0];
                votes[1] += landmarks[i].votes[1];
                observations += landmarks[i].observations;
                tracks += landmarks[i].tracks;
            }
            enu /= group.len() as f64;
            let best = *group
                .iter()
                .max_by_key(|&&i| (landmarks[i].observations, std::cmp::Reverse(i)))
                .expect("groups are not empty");
            let covariance = marginals.covariance(landmarks[best].key)?;
            points.push(LandmarkEstimate {
                id: points.len() as u64,
                class: if votes[1] > votes[0] {
                    LandmarkClass::Pole
                } else {
                    LandmarkClass::Trunk
                },
                enu,
                covariance: Matrix3::from_fn(|r, c| covariance[(r, c)]),
                observations,
                tracks,
                members: group.iter().map(|&i| landmarks[i].key.index()).collect(),
                row: None,
            });
        }
        Ok(points)
    }

    fn trajectory(
        &self,
        solution: &Values,
        marginals: &Marginals,
    ) -> Result<Vec<TrajectoryPose>, MappingError> {
        self.localizer
            .keyframes()
            .iter()
            .map(|k| {
                let pose: Isometry3<f64> = solution.get(Key::pose(k.index))?;
                // Pose3 tangent order is [rotation; translation] in the body frame: rotate the
                // translation block to ENU.
                let position_sigma = if self.trajectory_covariance {
                    let c = marginals.covariance(Key::pose(k.index))?;
                    let body = Matrix3::from_fn(|r, col| c[(3 + r, 3 + col)]);
                    let r = pose.rotation.to_rotation_matrix();
                    let enu = r.matrix() * body * r.matrix().transpose();
                    Some(Vector3::new(
                        enu[(0, 0)].max(0.0).sqrt(),
                        enu[(1, 1)].max(0.0).sqrt(),
                        enu[(2, 2)].max(0.0).sqrt(),
                    ))
                } else {
                    None
                };
                Ok(TrajectoryPose {
                    stamp: k.stamp,
                    pose,
                    velocity: solution.get(Key::velocity(k.index))?,
                    position_sigma,
                    gnss: k.gnss,
                })
            })
            .collect()
    }
}
