//! Landmark data association (paper §III-D2): observations buffered per tracker identity,
//! committed when the landmark leaves the camera's field of view (deferred commitment), filtered
//! with the MAD rule, then merged into an existing landmark of the same class within d_merge or
//! made a new landmark; each committed observation becomes a bearing–range factor with its
//! covariance propagated from the camera frame (with the camera's calibration estimated, one that
//! takes the observation back to the frame's exposure along the rover's motion and through the
//! true mount and depth scale).

use std::collections::BTreeMap;

use gtsam_sys::{
    BearingRangeMeasurement, CameraCalibration, CameraObservation, Key, NoiseModel, RobustKernel,
};
use nalgebra::{Isometry3, Matrix2, Matrix3, Matrix6, Vector3};
use serde::Serialize;

use super::localization::{
    Localizer, ScalarPrior, CAMERA_CLOCK_DRIFT, CAMERA_ROTATION, CAMERA_TIME_OFFSET,
    CAMERA_TRANSLATION, DEPTH_SCALE,
};
use super::prior_map::{
    lock_on, match_track, Agreement, LockOnMove, LockOnParams, Match, MatchParams, MatchTally,
    PriorMap, ShiftConsensus, UnmappedTrack, WaitingTrack,
};
use super::MappingError;
use crate::config::{Config, ReferencePoint};
use crate::io::sensors::CameraIntrinsics;
use crate::landmarks::LandmarkClass;
use crate::perception::observations::Observation;
use crate::stats::median;

/// Landmarks farther than this from the robot keep their last estimate until they come closer;
/// only nearby ones can take part in a merge.
const REFRESH_RADIUS: f64 = 20.0;
/// Smallest eigenvalue of a bearing–range covariance (keeps the model positive definite).
const EIGENVALUE_FLOOR: f64 = 1e-10;
/// Ambiguous tracks kept for a lock-on: a few rows' worth of trunks.
const AMBIGUOUS_KEPT: usize = 40;
/// 1.4826 MAD estimates σ for Gaussian data.
const MAD_SCALE: f64 = 1.4826;

#[derive(Clone, Debug)]
pub struct AssociationParams {
    pub deferred_commitment: bool,
    pub mad_lambda: f64,
    pub merge_distance_trunk: f64,
    pub merge_distance_pole: f64,
    pub commit_after_lost_ns: u64,
    pub min_observations: usize,
    pub point_sigma: f64,
    pub depth_sigma_coefficient: f64,
    pub huber: f64,
    pub depth_range: (f64, f64),
    pub axis_offset_trunk: f64,
    pub axis_offset_pole: f64,
    /// Which of an observation's reference points to use (the `rd` switch).
    pub reference_point: ReferencePoint,
    /// The priors of the camera's calibrations the graph estimates.
    pub camera_calibration: CameraPriors,
}

/// The prior of each of the camera's calibrations that the graph estimates.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CameraPriors {
    /// How late the frames' stamps are, s (at the clock drift's reference when it is
    /// estimated).
    pub time_offset: Option<ScalarPrior>,
    /// How much later per second, s/s (with the time offset only).
    pub clock_drift: Option<ScalarPrior>,
    /// Where the optical centre lies from the nominal one, per axis of base_link (nominal 0), m.
    pub translation: Option<ScalarPrior>,
    /// The mount's rotation from the nominal one, per axis of base_link (nominal 0), rad.
    pub rotation: Option<ScalarPrior>,
    /// Reported over true depth (nominal 1).
    pub depth_scale: Option<ScalarPrior>,
}

impl CameraPriors {
    fn variables(&self) -> CameraCalibration {
        CameraCalibration {
            time_offset: self.time_offset.map(|_| CAMERA_TIME_OFFSET),
            clock_drift: self.clock_drift.map(|_| CAMERA_CLOCK_DRIFT),
            mount_translation: self.translation.map(|_| CAMERA_TRANSLATION),
            mount_rotation: self.rotation.map(|_| CAMERA_ROTATION),
            depth_scale: self.depth_scale.map(|_| DEPTH_SCALE),
        }
    }
}

impl AssociationParams {
    pub fn from_config(config: &Config) -> AssociationParams {
        let a = &config.association;
        let c = &config.calibration;
        AssociationParams {
            deferred_commitment: a.deferred_commitment,
            mad_lambda: a.mad_lambda,
            merge_distance_trunk: a.merge_distance_trunk,
            merge_distance_pole: a.merge_distance_pole,
            commit_after_lost_ns: (a.commit_after_lost * 1e9).round() as u64,
            min_observations: a.min_observations,
            point_sigma: a.point_sigma,
            depth_sigma_coefficient: a.depth_sigma_coefficient,
            huber: a.bearing_range_huber,
            depth_range: (config.perception.depth_min, config.perception.depth_max),
            axis_offset_trunk: a.axis_offset_trunk,
            axis_offset_pole: a.axis_offset_pole,
            reference_point: config.perception.reference_point,
            camera_calibration: CameraPriors {
                time_offset: c.camera_time_offset.then_some(ScalarPrior {
                    nominal: c.camera_time_offset_nominal,
                    sigma: c.camera_time_offset_sigma,
                }),
                clock_drift: (c.camera_time_offset && c.camera_clock_drift).then_some(
                    ScalarPrior {
                        nominal: 0.0,
                        sigma: c.camera_clock_drift_sigma * 1e-6,
                    },
                ),
                translation: c.camera_translation.then_some(ScalarPrior {
                    nominal: 0.0,
                    sigma: c.camera_translation_sigma,
                }),
                rotation: c.camera_rotation.then_some(ScalarPrior {
                    nominal: 0.0,
                    sigma: c.camera_rotation_sigma.to_radians(),
                }),
                depth_scale: c.depth_scale.then_some(ScalarPrior {
                    nominal: 1.0,
                    sigma: c.depth_scale_sigma,
                }),
            },
        }
    }

    fn axis_offset(&self, class: LandmarkClass) -> f64 {
        match class {
            LandmarkClass::Trunk => self.axis_offset_trunk,
            LandmarkClass::Pole => self.axis_offset_pole,
        }
    }

    fn merge_distance(&self, class: LandmarkClass) -> f64 {
        match class {
            LandmarkClass::Trunk => self.merge_distance_trunk,
            LandmarkClass::Pole => self.merge_distance_pole,
        }
    }
}

/// The camera as the association sees it: where it sits and what it sees.
#[derive(Clone, Debug)]
pub struct CameraModel {
    /// base_link → camera optical frame.
    pub mount: Isometry3<f64>,
    pub intrinsics: CameraIntrinsics,
}

impl CameraModel {
    /// Whether the world point `p` is inside the field of view (image and depth range) of the
    /// camera on base_link at `base`.
    pub fn sees(&self, base: &Isometry3<f64>, p: &Vector3<f64>, depth_range: (f64, f64)) -> bool {
        let c = (base * self.mount).inverse_transform_point(&(*p).into());
        let k = &self.intrinsics;
        if !(c.z >= depth_range.0 && c.z <= depth_range.1) {
            return false;
        }
        let (u, v) = (k.fx * c.x / c.z + k.cx, k.fy * c.y / c.z + k.cy);
        u >= -0.5 && u <= k.width as f64 - 0.5 && v >= -0.5 && v <= k.height as f64 - 0.5
    }
}

/// One buffered observation.
#[derive(Clone, Debug)]
struct Record {
    keyframe: u64,
    /// The reference point in the keyframe's base_link, m.
    point: Vector3<f64>,
    /// Its covariance in the same frame, m².
    covariance: Matrix3<f64>,
    /// ℓ̃ = T_t ∘ p^b, the approximate world position.
    world: Vector3<f64>,
    /// The body's rate at the frame's stamp and where base_link and the optical centre stood
    /// then, all in the keyframe's base_link: what the camera's calibration needs of the frame.
    turning: Vector3<f64>,
    stamp_position: Vector3<f64>,
    camera_centre: Vector3<f64>,
    /// base_link's rotation at the stamp in the keyframe's (a rotation vector).
    stamp_rotation: Vector3<f64>,
    /// How long after the clock drift's reference the frame was stamped, s.
    elapsed: f64,
    confidence: f32,
    class: LandmarkClass,
}

#[derive(Clone, Debug, Default)]
struct TrackBuffer {
    records: Vec<Record>,
    last_seen: u64,
}

/// A landmark variable L(j) of the graph.
#[derive(Clone, Debug)]
pub struct LandmarkVariable {
    pub key: Key,
    /// Σ confidence of its observations by class (trunk, pole).
    pub votes: [f64; 2],
    /// The latest estimate known to the association, ENU.
    pub position: Vector3<f64>,
    pub observations: usize,
    pub tracks: usize,
    /// Whether the variable is in the graph yet (a prior map's landmark joins at its first
    /// match).
    pub in_graph: bool,
}

impl LandmarkVariable {
    pub fn class(&self) -> LandmarkClass {
        if self.votes[1] > self.votes[0] {
            LandmarkClass::Pole
        } else {
            LandmarkClass::Trunk
        }
    }
}

fn vote(votes: &mut [f64; 2], class: LandmarkClass, confidence: f32) {
    votes[class.id() as usize] += f64::from(confidence);
}

/// What became of the observations.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct AssociationTally {
    pub observations: u64,
    pub frames_with_observations: u64,
    /// With no pose to attach them to: before the graph started, or past the IMU's samples.
    pub observations_without_pose: u64,
    pub observations_committed: u64,
    pub observations_rejected_mad: u64,
    /// In tracks with fewer inliers than `min_observations`.
    pub observations_in_short_tracks: u64,
    pub tracks_committed: u64,
    pub tracks_rejected_short: u64,
    /// Commits triggered by the landmark leaving the field of view, by the track being lost for
    /// `commit_after_lost`, at the end of the traverse.
    pub commits_left_view: u64,
    pub commits_lost: u64,
    pub commits_at_end: u64,
    /// With deferred commitment off: every observation, committed as it comes.
    pub commits_immediate: u64,
    pub landmarks_created: u64,
    /// Bearing–range factors added: one per landmark and keyframe of its committed observations.
    pub bearing_range_factors: u64,
    /// Commits redirected to an existing landmark of the same class within d_merge.
    pub commits_merged: u64,
    /// Against a prior map: observations of tracks that matched no landmark (change hints), and
    /// of tracks left out as ambiguous (those a lock-on matched later are committed instead).
    pub observations_unmatched: u64,
    pub observations_ambiguous: u64,
}

/// Where a committed track's factors go.
enum Target {
    /// To the landmark of its class within d_merge, else to a new one (mapping).
    MergedOrNew,
    /// To the one landmark of a prior map it matches (localisation; see [`super::prior_map`]).
    PriorMap(PriorMapTarget),
}

struct PriorMapTarget {
    map: PriorMap,
    params: MatchParams,
    tally: MatchTally,
    unmapped: Vec<UnmappedTrack>,
    lock: LockOnParams,
    /// The latest ambiguous tracks, oldest first: class, horizontal covariance when committed
    /// (the track's and its pose's, m²) and kept observations. Their positions are taken anew at
    /// each lock-on attempt.
    ambiguous: Vec<(LandmarkClass, Matrix2<f64>, Vec<Record>)>,
    /// The marginal (6 × 6) of a keyframe's pose, once computed since the latest update:
    /// (keyframe, the latest keyframe then, marginal).
    pose_covariance: Option<(u64, u64, Matrix6<f64>)>,
    consensus: ShiftConsensus,
}

/// The association stage: track buffers and the landmark variables made so far.
pub struct Associator {
    params: AssociationParams,
    camera: CameraModel,
    target: Target,
    buffers: BTreeMap<u64, TrackBuffer>,
    pub landmarks: Vec<LandmarkVariable>,
    pub tally: AssociationTally,
    /// Whether the camera calibration's variables and priors are in the graph (from the first
    /// bearing–range factor on).
    camera_calibration_added: bool,
    /// The camera clock drift's reference: the stamp of the first frame with observations.
    drift_reference: Option<u64>,
}

/// Where a track (its kept observations `records`) is, through the current estimates of its
/// keyframes, which the matches and fixes since it was seen have corrected; with its last
/// keyframe and that keyframe's pose.
fn track_position(
    localizer: &Localizer,
    records: &[Record],
) -> Result<(Vector3<f64>, u64, Isometry3<f64>), MappingError> {
    let mut poses: BTreeMap<u64, Isometry3<f64>> = BTreeMap::new();
    let mut worlds = Vec::with_capacity(records.len());
    for r in records {
        let pose = match poses.get(&r.keyframe) {
            Some(p) => *p,
            None => {
                let p: Isometry3<f64> = localizer.isam.estimate_of(Key::pose(r.keyframe))?;
                poses.insert(r.keyframe, p);
                p
            }
        };
        worlds.push((pose * nalgebra::Point3::from(r.point)).coords);
    }
    let (&keyframe, &base) = poses.iter().next_back().expect("a track has observations");
    Ok((component_median(&worlds), keyframe, base))
}

/// The observations of one track attached to one keyframe, fused into one factor.
#[derive(Clone, Debug)]
struct KeyframeGroup {
    information: Matrix3<f64>,
    weighted: Vector3<f64>,
    turning: Vector3<f64>,
    stamp_position: Vector3<f64>,
    camera_centre: Vector3<f64>,
    stamp_rotation: Vector3<f64>,
    elapsed: f64,
    count: f64,
}

/// Why a buffer is committed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Trigger {
    LeftView,
    Lost,
    End,
    /// ¬rc: each observation on its own, as it comes.
    Immediate,
}

/// Component-wise median of points.
fn component_median(points: &[Vector3<f64>]) -> Vector3<f64> {
    let axis = |i: usize| median(&mut points.iter().map(|p| p[i]).collect::<Vec<_>>());
    Vector3::new(axis(0), axis(1), axis(2))
}

/// The paper's MAD filter: indices of the points whose distance to the component-wise median,
/// over 1.4826 × the median of those distances, is at most λ. All are kept when the distances'
/// median is zero (fewer than three distinct points).
pub fn mad_filter(points: &[Vector3<f64>], lambda: f64) -> Vec<usize> {
    if points.is_empty() {
        return Vec::new();
    }
    let centre = component_median(points);
    let distances: Vec<f64> = points.iter().map(|p| (p - centre).norm()).collect();
    let mad = median(&mut distances.clone());
    if mad <= f64::EPSILON {
        return (0..points.len()).collect();
    }
    (0..points.len())
        .filter(|&i| distances[i] / (MAD_SCALE * mad) <= lambda)
        .collect()
}

impl Associator {
    pub fn new(params: AssociationParams, camera: CameraModel) -> Associator {
        Associator {
            params,
            camera,
            buffers: BTreeMap::new(),
            target: Target::MergedOrNew,
            landmarks: Vec::new(),
            tally: AssociationTally::default(),
            camera_calibration_added: false,
            drift_reference: None,
        }
    }

    /// The association of a localisation against `map`: each committed track goes to the map
    /// landmark it matches, whose variable (landmark j of the map is `Key::landmark(j)`) joins
    /// the graph with its prior at the first match.
    pub fn with_prior_map(
        params: AssociationParams,
        camera: CameraModel,
        map: PriorMap,
        (match_params, lock_params): (MatchParams, LockOnParams),
    ) -> Associator {
        let landmarks = map
            .landmarks
            .iter()
            .enumerate()
            .map(|(j, l)| LandmarkVariable {
                key: PriorMap::key(j),
                votes: [0.0; 2],
                position: l.enu,
                observations: 0,
                tracks: 0,
                in_graph: false,
            })
            .collect();
        Associator {
            target: Target::PriorMap(PriorMapTarget {
                map,
                params: match_params,
                tally: MatchTally::default(),
                unmapped: Vec::new(),
                lock: lock_params,
                ambiguous: Vec::new(),
                pose_covariance: None,
                consensus: ShiftConsensus::default(),
            }),
            landmarks,
            ..Associator::new(params, camera)
        }
    }

    /// The prior map's account and its unmatched tracks, when localising against one.
    pub fn prior_map(&self) -> Option<(&PriorMap, &MatchTally, &[UnmappedTrack])> {
        match &self.target {
            Target::PriorMap(t) => Some((&t.map, &t.tally, &t.unmapped)),
            Target::MergedOrNew => None,
        }
    }

    /// Σxyz of a reference point in the camera frame: `point_sigma` across the optical axis,
    /// `point_sigma + c z²` along it.
    fn camera_covariance(&self, p: &Vector3<f64>) -> Matrix3<f64> {
        let lateral = self.params.point_sigma;
        let along = lateral + self.params.depth_sigma_coefficient * p.z * p.z;
        Matrix3::from_diagonal(&Vector3::new(
            lateral * lateral,
            lateral * lateral,
            along * along,
        ))
    }

    /// The observations of one frame at sensor time `stamp`.
    pub fn observe(
        &mut self,
        localizer: &mut Localizer,
        stamp: u64,
        observations: &[Observation],
    ) -> Result<(), MappingError> {
        self.tally.observations += observations.len() as u64;
        if observations.is_empty() {
            return Ok(());
        }
        self.tally.frames_with_observations += 1;
        let reference = *self.drift_reference.get_or_insert(stamp);
        let elapsed = (stamp as f64 - reference as f64) * 1e-9;
        let Some(at) = localizer.pose_at(stamp)? else {
            self.tally.observations_without_pose += observations.len() as u64;
            return Ok(());
        };
        let to_keyframe = at.from_keyframe * self.camera.mount;
        for o in observations {
            let c = o.reference.get(self.params.reference_point);
            // The camera sees the near surface; the landmark is its axis, behind it along the
            // horizontal line of sight.
            let mut body = self.camera.mount * nalgebra::Point3::from(c);
            let sight = Vector3::new(
                body.x - self.camera.mount.translation.x,
                body.y - self.camera.mount.translation.y,
                0.0,
            );
            if sight.norm() > 1e-6 {
                body += sight.normalize() * self.params.axis_offset(o.class);
            }
            let point = at.from_keyframe * body;
            let r = to_keyframe.rotation.to_rotation_matrix();
            let covariance = r.matrix() * self.camera_covariance(&c) * r.matrix().transpose();
            let world = at.world * body;
            let record = Record {
                keyframe: at.keyframe,
                point: point.coords,
                covariance,
                world: world.coords,
                turning: at.from_keyframe.rotation * at.angular_velocity,
                stamp_position: at.from_keyframe.translation.vector,
                camera_centre: to_keyframe.translation.vector,
                stamp_rotation: at.from_keyframe.rotation.scaled_axis(),
                elapsed,
                confidence: o.confidence,
                class: o.class,
            };
            if self.params.deferred_commitment {
                let buffer = self.buffers.entry(o.track_id).or_default();
                buffer.records.push(record);
                buffer.last_seen = stamp;
            } else {
                // ¬rc: every observation is committed at once, on its own.
                self.commit(localizer, vec![record], Trigger::Immediate)?;
            }
        }
        Ok(())
    }

    /// After each keyframe: refresh the nearby landmarks' estimates, then commit the buffers
    /// whose landmark left the field of view or whose track was lost.
    pub fn after_keyframe(
        &mut self,
        localizer: &mut Localizer,
        stamp: u64,
    ) -> Result<(), MappingError> {
        let Some((_, base)) = localizer.latest_pose() else {
            return Ok(());
        };
        let here = base.translation.vector;
        for landmark in &mut self.landmarks {
            if landmark.in_graph && (landmark.position - here).norm() < REFRESH_RADIUS {
                landmark.position = localizer.isam.estimate_of(landmark.key)?;
            }
        }
        let mut due = Vec::new();
        for (&track, buffer) in &self.buffers {
            let worlds: Vec<Vector3<f64>> = buffer.records.iter().map(|r| r.world).collect();
            let centre = component_median(&worlds);
            if stamp.saturating_sub(buffer.last_seen) >= self.params.commit_after_lost_ns {
                due.push((track, Trigger::Lost));
            } else if !self.camera.sees(&base, &centre, self.params.depth_range) {
                due.push((track, Trigger::LeftView));
            }
        }
        for (track, trigger) in due {
            let buffer = self.buffers.remove(&track).expect("a due buffer exists");
            self.commit(localizer, buffer.records, trigger)?;
        }
        Ok(())
    }

    /// The priors of the camera's calibrations whose variables are in the graph: those
    /// estimated, once a landmark factor came.
    pub fn camera_priors(&self) -> CameraPriors {
        if self.camera_calibration_added {
            self.params.camera_calibration
        } else {
            CameraPriors::default()
        }
    }

    /// The camera calibration's variables at their nominal values and their priors, with the
    /// first landmark factor (so a run without one has none).
    fn add_camera_calibration(&mut self, localizer: &mut Localizer) -> Result<(), MappingError> {
        let priors = self.params.camera_calibration;
        let (graph, values) = localizer.pending();
        for (key, prior) in [
            (CAMERA_TIME_OFFSET, priors.time_offset),
            (CAMERA_CLOCK_DRIFT, priors.clock_drift),
            (DEPTH_SCALE, priors.depth_scale),
        ] {
            let Some(prior) = prior else { continue };
            graph.add_prior_scalar(key, prior.nominal, &NoiseModel::isotropic(1, prior.sigma)?)?;
            values.insert(key, &prior.nominal)?;
        }
        for (key, prior) in [
            (CAMERA_TRANSLATION, priors.translation),
            (CAMERA_ROTATION, priors.rotation),
        ] {
            let Some(prior) = prior else { continue };
            let nominal = Vector3::repeat(prior.nominal);
            graph.add_prior_vector3(key, &nominal, &NoiseModel::isotropic(3, prior.sigma)?)?;
            values.insert(key, &nominal)?;
        }
        self.camera_calibration_added = true;
        Ok(())
    }

    /// Commits every buffer (the traverse is over).
    pub fn finish(&mut self, localizer: &mut Localizer) -> Result<(), MappingError> {
        for (_, buffer) in std::mem::take(&mut self.buffers) {
            self.commit(localizer, buffer.records, Trigger::End)?;
        }
        Ok(())
    }

    pub fn camera(&self) -> &CameraModel {
        &self.camera
    }

    /// d_merge of `class`, m.
    pub fn merge_distance(&self, class: LandmarkClass) -> f64 {
        self.params.merge_distance(class)
    }

    /// The nearest landmark of `class` whose xy lies within d_merge of `p`.
    fn merge_target(&self, class: LandmarkClass, p: &Vector3<f64>) -> Option<usize> {
        let limit = self.params.merge_distance(class);
        self.landmarks
            .iter()
            .enumerate()
            .filter(|(_, l)| l.class() == class)
            .map(|(i, l)| (i, (l.position.xy() - p.xy()).norm()))
            .filter(|&(_, d)| d < limit)
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(i, _)| i)
    }

    /// What a committed track (its kept observations `records`) matches in the prior map, and
    /// where it is. Its position is taken through the current estimates of its keyframes, which
    /// the matches since it was seen have corrected, and its uncertainty through the marginal
    /// of its last keyframe's pose.
    fn match_prior(
        &mut self,
        localizer: &mut Localizer,
        class: LandmarkClass,
        records: &[Record],
    ) -> Result<(Match, Vector3<f64>, Matrix2<f64>, u64), MappingError> {
        let Target::PriorMap(target) = &mut self.target else {
            unreachable!("only a prior map's association matches")
        };
        let (position, keyframe, base) = track_position(localizer, records)?;
        let latest = localizer
            .latest_pose()
            .map_or((0, 0), |(k, _)| (k.index, k.stamp));
        let pose_covariance = match target.pose_covariance {
            Some((k, at, c)) if k == keyframe && at == latest.0 => c,
            _ => {
                let c = localizer.isam.marginal_covariance(Key::pose(keyframe))?;
                let c = Matrix6::from_fn(|r, col| c[(r, col)]);
                target.pose_covariance = Some((keyframe, latest.0, c));
                c
            }
        };
        let stamp = latest.1;
        // The point moves with the pose: δℓ = R δt − R [b]× δθ, b the point in the pose's frame
        // (GTSAM's Pose3 tangent is [rotation; translation] in the body frame).
        let r = base.rotation.to_rotation_matrix().into_inner();
        let b = base.inverse_transform_point(&position.into()).coords;
        let mut jacobian = nalgebra::Matrix3x6::zeros();
        jacobian
            .fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(-r * b.cross_matrix()));
        jacobian.fixed_view_mut::<3, 3>(0, 3).copy_from(&r);
        let from_pose = jacobian * pose_covariance * jacobian.transpose();
        // The observations' own noise, averaged over the track, rotated like the pose.
        let mean =
            records.iter().map(|r| r.covariance).sum::<Matrix3<f64>>() / records.len() as f64;
        let from_observations = r * mean * r.transpose() / records.len() as f64;
        let covariance = (from_pose + from_observations)
            .fixed_view::<2, 2>(0, 0)
            .into_owned();
        let found = match_track(
            &target.map,
            class,
            &position.xy(),
            &covariance,
            &target.params,
        );
        Ok((found, position, covariance, stamp))
    }

    /// A committed track against the prior map: its factors on the landmark it matches, when
    /// its shift agrees with the other matches' ([`ShiftConsensus`]); kept as a change hint when
    /// it matches none or disagrees; when it matches several, kept with the other
    /// ambiguous tracks of late until one offset fits them onto the map ([`lock_on`]).
    fn commit_to_prior_map(
        &mut self,
        localizer: &mut Localizer,
        class: LandmarkClass,
        records: Vec<Record>,
    ) -> Result<(), MappingError> {
        let (found, position, covariance, stamp) = self.match_prior(localizer, class, &records)?;
        let Target::PriorMap(target) = &mut self.target else {
            unreachable!("only a prior map's association matches")
        };
        let found = match found {
            Match::Landmark(j) => {
                let shift = target.map.landmarks[j].enu.xy() - position.xy();
                match target.consensus.offer(stamp, shift, &target.params) {
                    Agreement::Agrees => Match::Landmark(j),
                    Agreement::Contradicts => Match::Inconsistent(j),
                    // Waits, and is counted, with the ambiguous tracks for a lock-on.
                    Agreement::Unconfirmed => Match::Ambiguous(1),
                }
            }
            other => other,
        };
        target.tally.count(stamp, found);
        match found {
            Match::Landmark(j) => {
                self.join_graph(localizer, j)?;
                self.attach(localizer, &records, j)
            }
            Match::Unmatched | Match::Inconsistent(_) => {
                self.tally.observations_unmatched += records.len() as u64;
                target.unmapped.push(UnmappedTrack {
                    class,
                    enu: position,
                    observations: records.len(),
                });
                Ok(())
            }
            Match::Ambiguous(_) => {
                self.tally.observations_ambiguous += records.len() as u64;
                if target.ambiguous.len() == AMBIGUOUS_KEPT {
                    target.ambiguous.remove(0);
                }
                target.ambiguous.push((class, covariance, records));
                // The older tracks where the graph now puts them: their poses have been revised
                // by the fixes since, and the lock-on needs them in one frame.
                let mut tracks = Vec::with_capacity(target.ambiguous.len());
                for (class, covariance, records) in &target.ambiguous {
                    let (position, ..) = track_position(localizer, records)?;
                    tracks.push(WaitingTrack {
                        class: *class,
                        position: position.xy(),
                        covariance: *covariance,
                    });
                }
                // The newest track's pose, its marginal taken by `match_prior`: the heading's σ
                // (the rotation about the body's up axis, for a rover near level).
                let heading_sigma = target
                    .pose_covariance
                    .map_or(0.0, |(.., c)| c[(2, 2)].sqrt());
                let Some(locked) = lock_on(
                    &target.map,
                    &tracks,
                    heading_sigma,
                    &target.params,
                    &target.lock,
                ) else {
                    return Ok(());
                };
                let ambiguous = std::mem::take(&mut target.ambiguous);
                target.tally.lock_ons += 1;
                target.tally.tracks_locked_on += locked.matches.len() as u64;
                target.tally.lock_on_moves.push(LockOnMove {
                    stamp_ns: localizer.latest_pose().map_or(0, |(k, _)| k.stamp),
                    offset: locked.offset.into(),
                    turn_deg: locked.turn.to_degrees(),
                    tracks: locked.matches.len(),
                });
                // The lock-on moves the pose by its offset: the shifts of the matches before it
                // say nothing of the tracks after it.
                target.consensus.reset();
                for (i, j) in locked.matches {
                    self.tally.observations_ambiguous -= ambiguous[i].2.len() as u64;
                    self.join_graph(localizer, j)?;
                    self.attach(localizer, &ambiguous[i].2, j)?;
                }
                Ok(())
            }
        }
    }

    /// Puts the prior map's landmark `j` into the graph with its prior, at its first match.
    fn join_graph(&mut self, localizer: &mut Localizer, j: usize) -> Result<(), MappingError> {
        let Target::PriorMap(target) = &mut self.target else {
            unreachable!("only a prior map's landmarks join the graph")
        };
        let landmark = &mut self.landmarks[j];
        if !landmark.in_graph {
            let prior = &target.map.landmarks[j];
            let noise = NoiseModel::covariance(&nalgebra::DMatrix::from_fn(3, 3, |r, c| {
                prior.covariance[(r, c)]
            }))?;
            let (graph, values) = localizer.pending();
            graph.add_prior_vector3(landmark.key, &prior.enu, &noise)?;
            values.insert(landmark.key, &prior.enu)?;
            landmark.in_graph = true;
            target.tally.landmarks_matched += 1;
        }
        Ok(())
    }

    fn commit(
        &mut self,
        localizer: &mut Localizer,
        records: Vec<Record>,
        trigger: Trigger,
    ) -> Result<(), MappingError> {
        match trigger {
            Trigger::LeftView => self.tally.commits_left_view += 1,
            Trigger::Lost => self.tally.commits_lost += 1,
            Trigger::End => self.tally.commits_at_end += 1,
            Trigger::Immediate => self.tally.commits_immediate += 1,
        }
        let mut votes = [0.0; 2];
        for r in &records {
            vote(&mut votes, r.class, r.confidence);
        }
        let class = if votes[1] > votes[0] {
            LandmarkClass::Pole
        } else {
            LandmarkClass::Trunk
        };
        let worlds: Vec<Vector3<f64>> = records.iter().map(|r| r.world).collect();
        let inliers = if self.params.deferred_commitment {
            mad_filter(&worlds, self.params.mad_lambda)
        } else {
            (0..records.len()).collect()
        };
        self.tally.observations_rejected_mad += (records.len() - inliers.len()) as u64;
        let min = if self.params.deferred_commitment {
            self.params.min_observations
        } else {
            1
        };
        if inliers.len() < min {
            self.tally.tracks_rejected_short += 1;
            self.tally.observations_in_short_tracks += inliers.len() as u64;
            return Ok(());
        }
        // The inliers, in order (the MAD filter keeps indices ascending).
        let kept: Vec<Record> = records
            .into_iter()
            .enumerate()
            .filter(|(i, _)| inliers.binary_search(i).is_ok())
            .map(|(_, r)| r)
            .collect();
        if let Target::PriorMap(_) = self.target {
            return self.commit_to_prior_map(localizer, class, kept);
        }
        let initial = component_median(&kept.iter().map(|r| r.world).collect::<Vec<_>>());
        let index = match self.merge_target(class, &initial) {
            Some(j) => {
                self.tally.commits_merged += 1;
                j
            }
            None => {
                let key = Key::landmark(self.landmarks.len() as u64);
                localizer.pending().1.insert(key, &initial)?;
                self.landmarks.push(LandmarkVariable {
                    key,
                    votes: [0.0; 2],
                    position: initial,
                    observations: 0,
                    tracks: 0,
                    in_graph: true,
                });
                self.tally.landmarks_created += 1;
                self.landmarks.len() - 1
            }
        };
        self.attach(localizer, &kept, index)
    }

    /// The factors of a committed track's kept observations `records` on landmark `index`.
    fn attach(
        &mut self,
        localizer: &mut Localizer,
        records: &[Record],
        index: usize,
    ) -> Result<(), MappingError> {
        let key = self.landmarks[index].key;
        let huber = self.params.huber;
        let calibration = self.params.camera_calibration.variables();
        if !calibration.is_empty() && !self.camera_calibration_added {
            self.add_camera_calibration(localizer)?;
        }
        let (graph, _) = localizer.pending();
        // Observations attached to one keyframe measure one point in one frame: their
        // information-weighted mean is one factor carrying the same information, and keeps the
        // graph (a 30 Hz camera gives a dozen frames per keyframe) small. The motion and optical
        // centre at their stamps, for the camera's calibration, are their mean.
        let mut by_keyframe: BTreeMap<u64, KeyframeGroup> = BTreeMap::new();
        for r in records {
            let information = r.covariance.try_inverse().ok_or_else(|| {
                MappingError::Singular(format!("observation covariance {:?}", r.covariance))
            })?;
            let group = by_keyframe.entry(r.keyframe).or_insert(KeyframeGroup {
                information: Matrix3::zeros(),
                weighted: Vector3::zeros(),
                turning: Vector3::zeros(),
                stamp_position: Vector3::zeros(),
                camera_centre: Vector3::zeros(),
                stamp_rotation: Vector3::zeros(),
                elapsed: 0.0,
                count: 0.0,
            });
            group.information += information;
            group.weighted += information * r.point;
            group.turning += r.turning;
            group.stamp_position += r.stamp_position;
            group.camera_centre += r.camera_centre;
            group.stamp_rotation += r.stamp_rotation;
            group.elapsed += r.elapsed;
            group.count += 1.0;
        }
        for (keyframe, group) in by_keyframe {
            let information = group.information;
            let covariance = information.try_inverse().ok_or_else(|| {
                MappingError::Singular(format!("fused information {information:?}"))
            })?;
            let point = covariance * group.weighted;
            let measurement =
                BearingRangeMeasurement::from_point(&point, &covariance, EIGENVALUE_FLOOR)?;
            let noise = measurement.noise()?;
            let noise = if huber > 0.0 {
                noise.robust(RobustKernel::Huber(huber))?
            } else {
                noise
            };
            if !calibration.is_empty() {
                let observation = CameraObservation {
                    bearing: measurement.bearing,
                    range: measurement.range,
                    angular_velocity: group.turning / group.count,
                    stamp_position: group.stamp_position / group.count,
                    camera_centre: group.camera_centre / group.count,
                    stamp_rotation: group.stamp_rotation / group.count,
                    elapsed: group.elapsed / group.count,
                };
                graph.add_camera_observation(
                    (Key::pose(keyframe), Key::velocity(keyframe)),
                    key,
                    calibration,
                    &observation,
                    &noise,
                )?;
            } else {
                graph.add_bearing_range(
                    Key::pose(keyframe),
                    key,
                    &measurement.bearing,
                    measurement.range,
                    &noise,
                )?;
            }
            self.tally.bearing_range_factors += 1;
        }
        let landmark = &mut self.landmarks[index];
        for r in records {
            vote(&mut landmark.votes, r.class, r.confidence);
        }
        landmark.observations += records.len();
        landmark.tracks += 1;
        self.tally.tracks_committed += 1;
        self.tally.observations_committed += records.len() as u64;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mad_filter_rejects_what_the_papers_rule_rejects() {
        // Five points on a line, worked by hand: component-wise median x = 0.1; distances 0.2,
        // 0, 0.1, 0.1, 2.9; their median 0.1; z = d / 0.14826 = 1.35, 0, 0.67, 0.67, 19.6 → the
        // 3 m outlier goes, the point 0.2 m away stays (z 1.35 ≤ 1.5).
        let points = [-0.1, 0.1, 0.0, 0.2, 3.0].map(|x| Vector3::new(x, 0.0, 0.0));
        assert_eq!(mad_filter(&points, 1.5), vec![0, 1, 2, 3]);
        // With λ = 1.3 it goes too.
        assert_eq!(mad_filter(&points, 1.3), vec![1, 2, 3]);
        // Two points: the median of the distances is their half-gap; z = 0.5/0.741 = 0.67.
        assert_eq!(
            mad_filter(&[Vector3::zeros(), Vector3::new(1.0, 0.0, 0.0)], 1.5),
            vec![0, 1]
        );
        assert_eq!(mad_filter(&[Vector3::new(1.0, 2.0, 3.0)], 1.5), vec![0]);
    }

    #[test]
    fn component_median_is_taken_per_axis() {
        let points = [
            Vector3::new(1.0, 10.0, -1.0),
            Vector3::new(2.0, 30.0, -3.0),
            Vector3::new(3.0, 20.0, -2.0),
            Vector3::new(4.0, 40.0, -4.0),
        ];
        assert_eq!(component_median(&points), Vector3::new(2.5, 25.0, -2.5));
    }

    #[test]
    fn the_field_of_view_is_the_image_and_the_depth_range() {
        let camera = CameraModel {
            mount: crate::sim::campaign::CameraSpec {
                width: 640,
                height: 480,
                fps: 30.0,
                hfov_deg: 90.0,
                translation: [0.0; 3],
                rpy: [0.0; 3],
            }
            .optical_mount(),
            intrinsics: crate::sim::campaign::CameraSpec {
                width: 640,
                height: 480,
                fps: 30.0,
                hfov_deg: 90.0,
                translation: [0.0; 3],
                rpy: [0.0; 3],
            }
            .intrinsics(),
        };
        let base = Isometry3::identity();
        // Optical axis = base x; a 90° horizontal field of view reaches 45° either side.
        assert!(camera.sees(&base, &Vector3::new(4.0, 0.0, 0.0), (0.3, 8.0)));
        assert!(camera.sees(&base, &Vector3::new(4.0, 3.9, 0.0), (0.3, 8.0)));
        assert!(!camera.sees(&base, &Vector3::new(4.0, 4.2, 0.0), (0.3, 8.0)));
        assert!(!camera.sees(&base, &Vector3::new(-4.0, 0.0, 0.0), (0.3, 8.0)));
        assert!(!camera.sees(&base, &Vector3::new(9.0, 0.0, 0.0), (0.3, 8.0)));
    }
}
