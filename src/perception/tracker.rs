//! Multi-object tracking by BoT-SORT (Aharon et al., 2022) as ultralytics implements it
//! (`ultralytics/trackers/bot_sort.py` on top of `byte_tracker.py`, 8.4.x), configured as its
//! `botsort.yaml` with ReID off: a constant-velocity Kalman filter over (x, y, w, h) per track,
//! optional global motion compensation of the predictions, and ByteTrack's cascade of IoU
//! associations solved by the Jonker-Volgenant linear assignment with a cost limit:
//!
//! 1. high-score detections (s ≥ track_high_thresh) against the confirmed and lost tracks
//!    (IoU distance fused with the score, cost limit match_thresh);
//! 2. low-score detections (track_low_thresh < s < track_high_thresh) against the confirmed tracks
//!    left over from 1 (IoU distance only, limit 0.5); tracked ones still unmatched become lost;
//! 3. the high-score detections left against the unconfirmed tracks (tracks started on the previous
//!    frame; fused distance, limit 0.7); unconfirmed ones unmatched are removed;
//! 4. high-score detections left with s ≥ new_track_thresh start new (unconfirmed) tracks;
//! 5. lost tracks unseen for more than max_frames_lost frames are removed, and a tracked/lost pair
//!    overlapping with IoU > 0.85 keeps only the longer-lived track.
//!
//! The arithmetic follows the reference where it decides anything: boxes and IoU in f32 as numpy
//! computes them from the detector's float32 boxes, the Kalman filter in f64, thresholds compared
//! in f32 against f32 scores. tests/tracking.rs checks the whole against ultralytics' own output.

use std::collections::{HashSet, VecDeque};

use nalgebra::{DMatrix, Matrix2, Matrix4, SMatrix, SVector, Vector4};

/// BoT-SORT's parameters, as in ultralytics' `botsort.yaml`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackerOptions {
    /// Detections scoring at least this take part in the first association and may start tracks.
    pub track_high_thresh: f32,
    /// Detections scoring above this (and below `track_high_thresh`) take part in the second.
    pub track_low_thresh: f32,
    /// Unmatched high-score detections scoring at least this start a track.
    pub new_track_thresh: f32,
    /// Frames (at 30 fps) a lost track is kept for re-identification.
    pub track_buffer: u32,
    /// The cost limit of the first association (1 − IoU, or 1 − IoU·score with `fuse_score`).
    pub match_thresh: f32,
    /// Multiply the IoU by the detection score in the first and third associations.
    pub fuse_score: bool,
    /// Frames per second of the sequence; scales `track_buffer`.
    pub frame_rate: f32,
}

impl Default for TrackerOptions {
    fn default() -> Self {
        TrackerOptions {
            track_high_thresh: 0.25,
            track_low_thresh: 0.1,
            new_track_thresh: 0.25,
            track_buffer: 30,
            match_thresh: 0.8,
            fuse_score: true,
            frame_rate: 30.0,
        }
    }
}

/// One detection of one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackerDetection {
    /// x0, y0, x1, y1 in image pixels.
    pub bbox: [f32; 4],
    pub score: f32,
    pub class: usize,
}

/// One confirmed track, as output for the frame it was matched in.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackedObject {
    /// 1, 2, … in the order tracks were started (unconfirmed tracks that never output use ids too).
    pub track_id: u64,
    /// The track's Kalman state (after this frame's correction) as x0, y0, x1, y1.
    pub bbox: [f32; 4],
    /// The score and class of the detection matched this frame.
    pub score: f32,
    pub class: usize,
    /// Index of that detection in the frame's detections.
    pub detection: usize,
}

type Mean = SVector<f64, 8>;
type Covariance = SMatrix<f64, 8, 8>;

/// Ultralytics' KalmanFilterXYWH: state (x, y, w, h, vx, vy, vw, vh) with the box centre, width
/// and height; constant velocity over one frame; process and measurement noise proportional to
/// the box size (standard deviations w/20, h/20 for positions, w/160, h/160 for velocities).
mod kalman {
    use super::*;

    const STD_WEIGHT_POSITION: f64 = 1.0 / 20.0;
    const STD_WEIGHT_VELOCITY: f64 = 1.0 / 160.0;

    fn diagonal_squares<const N: usize>(std: [f64; N]) -> SMatrix<f64, N, N> {
        SMatrix::from_diagonal(&SVector::from(std.map(|s| s * s)))
    }

    /// A track from an unassociated measurement (x, y, w, h): zero velocity, the position
    /// uncertain by a tenth of the box size, the velocity by a sixteenth.
    pub fn initiate(measurement: Vector4<f64>) -> (Mean, Covariance) {
        let mut mean = Mean::zeros();
        mean.fixed_rows_mut::<4>(0).copy_from(&measurement);
        let (w, h) = (measurement[2], measurement[3]);
        let (p, v) = (2.0 * STD_WEIGHT_POSITION, 10.0 * STD_WEIGHT_VELOCITY);
        (
            mean,
            diagonal_squares([p * w, p * h, p * w, p * h, v * w, v * h, v * w, v * h]),
        )
    }

    /// x ← F x, P ← F P Fᵀ + Q with Q from the size before the step.
    pub fn predict(mean: &Mean, covariance: &Covariance) -> (Mean, Covariance) {
        let (w, h) = (mean[2], mean[3]);
        let (p, v) = (STD_WEIGHT_POSITION, STD_WEIGHT_VELOCITY);
        let motion_cov = diagonal_squares([p * w, p * h, p * w, p * h, v * w, v * h, v * w, v * h]);
        let mut motion = Covariance::identity();
        for i in 0..4 {
            motion[(i, 4 + i)] = 1.0;
        }
        (
            motion * mean,
            motion * covariance * motion.transpose() + motion_cov,
        )
    }

    /// The state distribution in measurement space: H x and H P Hᵀ + R.
    pub fn project(mean: &Mean, covariance: &Covariance) -> (Vector4<f64>, Matrix4<f64>) {
        let (w, h) = (mean[2], mean[3]);
        let p = STD_WEIGHT_POSITION;
        let innovation_cov = diagonal_squares([p * w, p * h, p * w, p * h]);
        (
            mean.fixed_rows::<4>(0).into_owned(),
            covariance.fixed_view::<4, 4>(0, 0) + innovation_cov,
        )
    }

    /// The correction with a measurement (x, y, w, h): K = P Hᵀ S⁻¹ (solved by Cholesky, S being
    /// symmetric positive definite), x ← x + K (z − H x), P ← P − K S Kᵀ (no gating).
    pub fn update(
        mean: &Mean,
        covariance: &Covariance,
        measurement: Vector4<f64>,
    ) -> (Mean, Covariance) {
        let (projected_mean, projected_cov) = project(mean, covariance);
        // Kᵀ = S⁻¹ H P, H P being the first four rows of P (P symmetric).
        let hp = covariance.fixed_rows::<4>(0).into_owned();
        let gain_t = match projected_cov.cholesky() {
            Some(cholesky) => cholesky.solve(&hp),
            // Only for a degenerate (zero-size) box; numpy's solve would raise there.
            None => match projected_cov.lu().solve(&hp) {
                Some(gain_t) => gain_t,
                None => return (*mean, *covariance),
            },
        };
        let gain = gain_t.transpose();
        let innovation = measurement - projected_mean;
        (
            mean + gain * innovation,
            covariance - gain * projected_cov * gain_t,
        )
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum TrackState {
    Tracked,
    Lost,
    Removed,
}

/// A detection as the tracker sees it (ultralytics builds a BOTrack per detection). The box goes
/// through the reference's float32 conversions xyxy → xywh → tlwh so that IoU and measurement are
/// the same to the last bit.
#[derive(Clone, Copy, Debug)]
struct Candidate {
    tlwh: [f32; 4],
    score: f32,
    class: usize,
    detection: usize,
}

impl Candidate {
    /// None for a box without area (its measurement would have h = 0).
    fn new(detection: &TrackerDetection, index: usize) -> Option<Self> {
        let [x0, y0, x1, y1] = detection.bbox;
        let (cx, cy, w, h) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0, x1 - x0, y1 - y0);
        if !(w > 0.0 && h > 0.0) {
            return None;
        }
        // xywh2ltwh works on the f64 array parse_bboxes makes (it appends the index column).
        let left = (f64::from(cx) - f64::from(w) / 2.0) as f32;
        let top = (f64::from(cy) - f64::from(h) / 2.0) as f32;
        Some(Candidate {
            tlwh: [left, top, w, h],
            score: detection.score,
            class: detection.class,
            detection: index,
        })
    }

    fn xyxy(&self) -> [f32; 4] {
        let [l, t, w, h] = self.tlwh;
        [l, t, l + w, t + h]
    }

    /// (x, y, w, h), the centre computed in f32 from the tlwh box as BOTrack.tlwh_to_xywh does.
    fn measurement(&self) -> Vector4<f64> {
        let [l, t, w, h] = self.tlwh;
        Vector4::new(
            f64::from(l + w / 2.0),
            f64::from(t + h / 2.0),
            f64::from(w),
            f64::from(h),
        )
    }
}

#[derive(Clone, Debug)]
struct Track {
    track_id: u64,
    mean: Mean,
    covariance: Covariance,
    state: TrackState,
    /// False for a track started after the first frame until it is matched again (unconfirmed).
    is_activated: bool,
    score: f32,
    class: usize,
    detection: usize,
    /// The last frame the track was matched in (ultralytics' frame_id / end_frame).
    frame_id: u32,
    start_frame: u32,
}

impl Track {
    fn activate(candidate: &Candidate, track_id: u64, frame_id: u32) -> Self {
        let (mean, covariance) = kalman::initiate(candidate.measurement());
        Track {
            track_id,
            mean,
            covariance,
            state: TrackState::Tracked,
            is_activated: frame_id == 1,
            score: candidate.score,
            class: candidate.class,
            detection: candidate.detection,
            frame_id,
            start_frame: frame_id,
        }
    }

    /// STrack.update (a tracked track) and STrack.re_activate (a lost one, keeping its id) differ
    /// only in the tracklet length, which nothing here reads.
    fn update(&mut self, candidate: &Candidate, frame_id: u32) {
        (self.mean, self.covariance) =
            kalman::update(&self.mean, &self.covariance, candidate.measurement());
        self.state = TrackState::Tracked;
        self.is_activated = true;
        self.frame_id = frame_id;
        self.score = candidate.score;
        self.class = candidate.class;
        self.detection = candidate.detection;
    }

    /// BOTrack.multi_predict: a track not currently tracked keeps its position velocity but not
    /// its size velocity.
    fn predict(&mut self) {
        if self.state != TrackState::Tracked {
            self.mean[6] = 0.0;
            self.mean[7] = 0.0;
        }
        (self.mean, self.covariance) = kalman::predict(&self.mean, &self.covariance);
    }

    /// multi_gmc: the 2×3 affine warp [R | t] applied to the state: centre and centre velocity by
    /// R (plus t for the centre), width/height and their velocities by |R| (sizes never flip sign).
    fn compensate_motion(&mut self, warp: &[[f64; 3]; 2]) {
        let r = Matrix2::new(warp[0][0], warp[0][1], warp[1][0], warp[1][1]);
        let mut r8 = Covariance::zeros();
        for (block, m) in [(0, r), (2, r.abs()), (4, r), (6, r.abs())] {
            r8.fixed_view_mut::<2, 2>(block, block).copy_from(&m);
        }
        self.mean = r8 * self.mean;
        self.mean[0] += warp[0][2];
        self.mean[1] += warp[1][2];
        self.covariance = r8 * self.covariance * r8.transpose();
    }

    /// The Kalman box as x0, y0, x1, y1 (f64 arithmetic, then the float32 of the reference's arrays).
    fn xyxy(&self) -> [f32; 4] {
        let (w, h) = (self.mean[2], self.mean[3]);
        let (l, t) = (self.mean[0] - w / 2.0, self.mean[1] - h / 2.0);
        [l as f32, t as f32, (l + w) as f32, (t + h) as f32]
    }
}

/// The BoT-SORT tracker: feed it the detections of consecutive frames.
#[derive(Clone, Debug)]
pub struct BotSort {
    options: TrackerOptions,
    frame_id: u32,
    max_frames_lost: u32,
    last_id: u64,
    tracked: Vec<Track>,
    lost: Vec<Track>,
    /// Ids of the last REMOVED_BUFFER removals (ultralytics' removed_stracks, repetitions included):
    /// a track whose id is here is dropped from the lost pool.
    removed: VecDeque<u64>,
}

const REMOVED_BUFFER: usize = 1000;
/// The cost limits of the second (low-score) and third (unconfirmed) associations.
const SECOND_MATCH_THRESH: f64 = 0.5;
const UNCONFIRMED_MATCH_THRESH: f64 = 0.7;
/// IoU distance under which a tracked and a lost track are duplicates.
const DUPLICATE_THRESH: f32 = 0.15;

impl Default for BotSort {
    fn default() -> Self {
        BotSort::new(TrackerOptions::default())
    }
}

impl BotSort {
    pub fn new(options: TrackerOptions) -> Self {
        // ByteTrack's frame_rate / 30 · track_buffer, rounded rather than truncated: a 30 Hz
        // camera's rate estimated from jittered stamps (29.9 Hz) must keep 30 frames, not 29.
        // Ultralytics 8.4 takes track_buffer as is (it no longer knows the frame rate): the same
        // at about 30 fps.
        let max_frames_lost =
            (f64::from(options.frame_rate) / 30.0 * f64::from(options.track_buffer)).round() as u32;
        BotSort {
            options,
            frame_id: 0,
            max_frames_lost,
            last_id: 0,
            tracked: Vec::new(),
            lost: Vec::new(),
            removed: VecDeque::new(),
        }
    }

    pub fn options(&self) -> &TrackerOptions {
        &self.options
    }

    /// One frame; `motion` is the global motion compensation for this frame: a 2×3 affine
    /// [[a, b, tx], [c, d, ty]] mapping the previous image to this one (identity when None),
    /// applied to the predicted tracked and lost tracks and to the unconfirmed ones.
    ///
    /// Returns the confirmed tracks, each matched with one of `detections` this frame.
    pub fn update(
        &mut self,
        detections: &[TrackerDetection],
        motion: Option<[[f64; 3]; 2]>,
    ) -> Vec<TrackedObject> {
        self.update_after(detections, motion, 1)
    }

    /// [`BotSort::update`] for a frame `frames` camera frames after the previous one (frames
    /// between them were not perceived): the Kalman filter predicts that many constant-velocity
    /// steps and the lost tracks age by as many frames, so that the tracker runs in time, not
    /// in frames perceived. The first frame is frame 1 whatever `frames` says.
    pub fn update_after(
        &mut self,
        detections: &[TrackerDetection],
        motion: Option<[[f64; 3]; 2]>,
        frames: u32,
    ) -> Vec<TrackedObject> {
        let steps = if self.frame_id == 0 { 1 } else { frames.max(1) };
        self.frame_id += steps;
        let frame_id = self.frame_id;
        let options = self.options;

        let (mut high, mut low) = (Vec::new(), Vec::new());
        for candidate in detections
            .iter()
            .enumerate()
            .filter_map(|(i, d)| Candidate::new(d, i))
        {
            if candidate.score >= options.track_high_thresh {
                high.push(candidate);
            } else if candidate.score > options.track_low_thresh {
                low.push(candidate);
            }
        }

        // All tracks of this frame live in one arena; the pools are lists of indices into it,
        // like ultralytics' lists of shared STrack objects.
        let previously_tracked = self.tracked.len();
        let mut arena: Vec<Track> = std::mem::take(&mut self.tracked);
        arena.append(&mut self.lost);
        let tracked_before: Vec<usize> = (0..previously_tracked).collect();
        let lost_before: Vec<usize> = (previously_tracked..arena.len()).collect();
        let (unconfirmed, confirmed): (Vec<usize>, Vec<usize>) = tracked_before
            .iter()
            .partition(|&&i| !arena[i].is_activated);

        let (mut activated, mut refind, mut lost, mut removed) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());

        // The unconfirmed tracks are not predicted, only motion-compensated, as in ultralytics.
        let pool = joint_tracks(&arena, &confirmed, &lost_before);
        for &i in &pool {
            for _ in 0..steps {
                arena[i].predict();
            }
        }
        if let Some(warp) = motion {
            for &i in pool.iter().chain(&unconfirmed) {
                arena[i].compensate_motion(&warp);
            }
        }

        // 1. High-score detections against confirmed and lost tracks.
        let dists = self.distances(&arena, &pool, &high);
        let first = linear_assignment(&dists, decimal_f64(options.match_thresh));
        for &(t, d) in &first.matches {
            let track = &mut arena[pool[t]];
            if track.state == TrackState::Tracked {
                activated.push(pool[t]);
            } else {
                refind.push(pool[t]);
            }
            track.update(&high[d], frame_id);
        }

        // 2. Low-score detections against the tracked (not lost) tracks left.
        let remaining: Vec<usize> = first
            .unmatched_rows
            .iter()
            .map(|&t| pool[t])
            .filter(|&i| arena[i].state == TrackState::Tracked)
            .collect();
        let unmatched = if !remaining.is_empty() && !low.is_empty() {
            let dists = iou_distance(
                &boxes(&arena, &remaining),
                &low.iter().map(Candidate::xyxy).collect::<Vec<_>>(),
            );
            let second = linear_assignment(&dists, SECOND_MATCH_THRESH);
            for &(t, d) in &second.matches {
                arena[remaining[t]].update(&low[d], frame_id);
                activated.push(remaining[t]);
            }
            second.unmatched_rows
        } else {
            (0..remaining.len()).collect()
        };
        for t in unmatched {
            arena[remaining[t]].state = TrackState::Lost;
            lost.push(remaining[t]);
        }

        // 3. The high-score detections left against the unconfirmed tracks.
        let high: Vec<Candidate> = first.unmatched_cols.iter().map(|&d| high[d]).collect();
        let fresh: Vec<usize> = if unconfirmed.is_empty() {
            (0..high.len()).collect()
        } else {
            let dists = self.distances(&arena, &unconfirmed, &high);
            let third = linear_assignment(&dists, UNCONFIRMED_MATCH_THRESH);
            for &(t, d) in &third.matches {
                arena[unconfirmed[t]].update(&high[d], frame_id);
                activated.push(unconfirmed[t]);
            }
            for &t in &third.unmatched_rows {
                arena[unconfirmed[t]].state = TrackState::Removed;
                removed.push(arena[unconfirmed[t]].track_id);
            }
            third.unmatched_cols
        };

        // 4. New tracks.
        for d in fresh {
            if high[d].score < options.new_track_thresh {
                continue;
            }
            self.last_id += 1;
            arena.push(Track::activate(&high[d], self.last_id, frame_id));
            activated.push(arena.len() - 1);
        }

        // 5. Lost too long. This walks the lost pool as it was before this frame; a track removed
        // here stays in the pool until the next frame, since the pool is filtered below with the
        // removals of earlier frames only (as in ultralytics, where it can even be re-found then).
        for &i in &lost_before {
            if frame_id - arena[i].frame_id > self.max_frames_lost {
                arena[i].state = TrackState::Removed;
                removed.push(arena[i].track_id);
            }
        }

        // merge_track_pools.
        let still_tracked: Vec<usize> = tracked_before
            .into_iter()
            .filter(|&i| arena[i].state == TrackState::Tracked)
            .collect();
        let tracked = joint_tracks(
            &arena,
            &joint_tracks(&arena, &still_tracked, &activated),
            &refind,
        );
        let mut lost_pool = sub_tracks(
            &arena,
            &lost_before,
            tracked.iter().map(|&i| arena[i].track_id).collect(),
        );
        lost_pool.extend(lost);
        let lost_pool = sub_tracks(&arena, &lost_pool, self.removed.iter().copied().collect());
        let (tracked, lost_pool) = remove_duplicate_tracks(&arena, &tracked, &lost_pool);
        self.removed.extend(removed);
        if self.removed.len() > REMOVED_BUFFER {
            self.removed.drain(..self.removed.len() - REMOVED_BUFFER);
        }

        let mut slots: Vec<Option<Track>> = arena.into_iter().map(Some).collect();
        let mut take = |i: usize| {
            slots[i]
                .take()
                .expect("the tracked and lost pools are disjoint")
        };
        self.tracked = tracked.into_iter().map(&mut take).collect();
        self.lost = lost_pool.into_iter().map(&mut take).collect();

        self.tracked
            .iter()
            .filter(|t| t.is_activated)
            .map(|t| TrackedObject {
                track_id: t.track_id,
                bbox: t.xyxy(),
                score: t.score,
                class: t.class,
                detection: t.detection,
            })
            .collect()
    }

    /// BOTSORT.get_dists without ReID: the IoU distance, fused with the detection scores.
    fn distances(
        &self,
        arena: &[Track],
        tracks: &[usize],
        candidates: &[Candidate],
    ) -> DMatrix<f32> {
        let mut dists = iou_distance(
            &boxes(arena, tracks),
            &candidates.iter().map(Candidate::xyxy).collect::<Vec<_>>(),
        );
        if self.options.fuse_score {
            fuse_score(
                &mut dists,
                &candidates.iter().map(|c| c.score).collect::<Vec<_>>(),
            );
        }
        dists
    }
}

fn boxes(arena: &[Track], tracks: &[usize]) -> Vec<[f32; 4]> {
    tracks.iter().map(|&i| arena[i].xyxy()).collect()
}

/// `a` followed by the tracks of `b` whose id is not in `a`.
fn joint_tracks(arena: &[Track], a: &[usize], b: &[usize]) -> Vec<usize> {
    let ids: HashSet<u64> = a.iter().map(|&i| arena[i].track_id).collect();
    a.iter()
        .copied()
        .chain(
            b.iter()
                .copied()
                .filter(|&i| !ids.contains(&arena[i].track_id)),
        )
        .collect()
}

/// The tracks of `a` whose id is not in `ids`.
fn sub_tracks(arena: &[Track], a: &[usize], ids: HashSet<u64>) -> Vec<usize> {
    a.iter()
        .copied()
        .filter(|&i| !ids.contains(&arena[i].track_id))
        .collect()
}

/// Of a tracked and a lost track overlapping with IoU > 0.85, the one tracked for fewer frames
/// (since its start to its last match) goes; on a tie, the tracked one.
fn remove_duplicate_tracks(arena: &[Track], a: &[usize], b: &[usize]) -> (Vec<usize>, Vec<usize>) {
    let dists = iou_distance(&boxes(arena, a), &boxes(arena, b));
    let (mut drop_a, mut drop_b) = (vec![false; a.len()], vec![false; b.len()]);
    for p in 0..a.len() {
        for q in 0..b.len() {
            if dists[(p, q)] < DUPLICATE_THRESH {
                let age = |t: &Track| i64::from(t.frame_id) - i64::from(t.start_frame);
                if age(&arena[a[p]]) > age(&arena[b[q]]) {
                    drop_b[q] = true;
                } else {
                    drop_a[p] = true;
                }
            }
        }
    }
    let keep = |list: &[usize], drop: &[bool]| {
        list.iter()
            .zip(drop)
            .filter(|(_, &d)| !d)
            .map(|(&i, _)| i)
            .collect()
    };
    (keep(a, &drop_a), keep(b, &drop_b))
}

/// 1 − IoU of every pair of boxes (x0, y0, x1, y1), computed as ultralytics' bbox_ioa in float32
/// (with its ε = 1e-7 in the denominator).
fn iou_distance(a: &[[f32; 4]], b: &[[f32; 4]]) -> DMatrix<f32> {
    DMatrix::from_fn(a.len(), b.len(), |i, j| {
        let ([ax0, ay0, ax1, ay1], [bx0, by0, bx1, by1]) = (a[i], b[j]);
        let inter = (ax1.min(bx1) - ax0.max(bx0)).max(0.0) * (ay1.min(by1) - ay0.max(by0)).max(0.0);
        let union = (bx1 - bx0) * (by1 - by0) + (ax1 - ax0) * (ay1 - ay0) - inter;
        1.0 - inter / (union + 1e-7)
    })
}

/// The fused cost 1 − IoU·s of each pair, s the detection's (column's) score.
fn fuse_score(dists: &mut DMatrix<f32>, scores: &[f32]) {
    for (mut column, &score) in dists.column_iter_mut().zip(scores) {
        column.apply(|d| *d = 1.0 - (1.0 - *d) * score);
    }
}

/// The value Python has for a threshold written in decimal in the YAML (0.8, not the f32 0.8).
fn decimal_f64(x: f32) -> f64 {
    x.to_string().parse().unwrap_or(f64::from(x))
}

#[derive(Debug, PartialEq)]
struct Assignment {
    /// (row, column), by increasing row.
    matches: Vec<(usize, usize)>,
    unmatched_rows: Vec<usize>,
    unmatched_cols: Vec<usize>,
}

/// The minimum-cost assignment in which no pair costs more than `cost_limit`, as
/// `lap.lapjv(cost, extend_cost=True, cost_limit=cost_limit)`: the n×m costs are extended to a
/// square (n+m)×(n+m) matrix whose extra entries cost cost_limit/2 (row or column left alone)
/// and 0 (dummy with dummy), so that leaving a row and a column unmatched costs cost_limit, and
/// the optimum of the square problem (Jonker-Volgenant) holds only pairs cheaper than that.
fn linear_assignment(cost: &DMatrix<f32>, cost_limit: f64) -> Assignment {
    let (n, m) = cost.shape();
    if n == 0 || m == 0 {
        return Assignment {
            matches: Vec::new(),
            unmatched_rows: (0..n).collect(),
            unmatched_cols: (0..m).collect(),
        };
    }
    let extended = lapjv::Matrix::from_shape_fn((n + m, n + m), |(i, j)| match (i < n, j < m) {
        // A NaN (from a NaN box) or infinite cost would break the solver's arithmetic: never match it.
        (true, true) => Some(f64::from(cost[(i, j)]))
            .filter(|c| c.is_finite())
            .unwrap_or(2.0 * cost_limit.abs() + 1.0),
        (false, false) => 0.0,
        _ => cost_limit / 2.0,
    });
    let Ok((row_to_col, col_to_row)) = lapjv::lapjv(&extended) else {
        return Assignment {
            matches: Vec::new(),
            unmatched_rows: (0..n).collect(),
            unmatched_cols: (0..m).collect(),
        };
    };
    Assignment {
        matches: (0..n)
            .filter(|&i| row_to_col[i] < m)
            .map(|i| (i, row_to_col[i]))
            .collect(),
        unmatched_rows: (0..n).filter(|&i| row_to_col[i] >= m).collect(),
        unmatched_cols: (0..m).filter(|&j| col_to_row[j] >= n).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-9 * (1.0 + b.abs())
    }

    #[test]
    fn initiate_then_project_gives_the_documented_covariance() {
        let (mean, cov) = kalman::initiate(Vector4::new(100.0, 50.0, 20.0, 40.0));
        assert_eq!(
            mean,
            Mean::from([100.0, 50.0, 20.0, 40.0, 0.0, 0.0, 0.0, 0.0])
        );
        // std = (2/20 w, 2/20 h, 2/20 w, 2/20 h, 10/160 w, 10/160 h, 10/160 w, 10/160 h)
        let expected = [4.0, 16.0, 4.0, 16.0, 1.5625, 6.25, 1.5625, 6.25];
        for i in 0..8 {
            for j in 0..8 {
                assert!(
                    close(cov[(i, j)], if i == j { expected[i] } else { 0.0 }),
                    "P[{i},{j}] = {}",
                    cov[(i, j)]
                );
            }
        }
        // R = diag((w/20)², (h/20)², …) = diag(1, 4, 1, 4).
        let (z, s) = kalman::project(&mean, &cov);
        assert_eq!(z, Vector4::new(100.0, 50.0, 20.0, 40.0));
        assert!(
            (s - Matrix4::from_diagonal(&Vector4::new(5.0, 20.0, 5.0, 20.0)))
                .abs()
                .max()
                < 1e-12
        );
    }

    #[test]
    fn predict_then_update_by_hand() {
        let (mut mean, cov) = kalman::initiate(Vector4::new(100.0, 50.0, 20.0, 40.0));
        mean[4] = 2.0; // vx
        let (mean, cov) = kalman::predict(&mean, &cov);
        assert!(close(mean[0], 102.0) && close(mean[1], 50.0));
        // x: P_xx + P_vv + (w/20)² = 4 + 1.5625 + 1; x–vx: P_vv; vx: P_vv + (w/160)².
        let (pxx, pxv, pvv) = (6.5625, 1.5625, 1.5625 + 0.015625);
        assert!(
            close(cov[(0, 0)], pxx)
                && close(cov[(0, 4)], pxv)
                && close(cov[(4, 0)], pxv)
                && close(cov[(4, 4)], pvv)
        );
        assert!(close(cov[(1, 1)], 16.0 + 6.25 + 4.0));

        // The axes are independent: in x, S = P_xx + 1, K = (P_xx, P_xv) / S.
        let s = pxx + 1.0;
        let measured = Vector4::new(102.0 + s, 50.0, 20.0, 40.0); // innovation S in x only
        let (new_mean, new_cov) = kalman::update(&mean, &cov, measured);
        assert!(close(new_mean[0], 102.0 + pxx), "{}", new_mean[0]);
        assert!(close(new_mean[4], 2.0 + pxv), "{}", new_mean[4]);
        for i in [1, 2, 3, 5, 6, 7] {
            assert!(close(new_mean[i], mean[i]), "mean[{i}]");
        }
        assert!(close(new_cov[(0, 0)], pxx - pxx * pxx / s));
        assert!(close(new_cov[(0, 4)], pxv - pxx * pxv / s));
        assert!(close(new_cov[(4, 4)], pvv - pxv * pxv / s));
        assert!(close(
            new_cov[(2, 2)],
            cov[(2, 2)] - cov[(2, 2)] * cov[(2, 2)] / (cov[(2, 2)] + 1.0)
        ));
    }

    #[test]
    fn lost_tracks_keep_their_position_velocity_but_not_their_size_velocity() {
        let candidate = Candidate::new(
            &TrackerDetection {
                bbox: [0.0, 0.0, 10.0, 20.0],
                score: 0.9,
                class: 0,
            },
            0,
        )
        .unwrap();
        let mut track = Track::activate(&candidate, 1, 1);
        track.mean[4] = 1.0;
        track.mean[6] = 0.5;
        track.state = TrackState::Lost;
        track.predict();
        assert_eq!(
            (track.mean[0], track.mean[2], track.mean[6]),
            (6.0, 10.0, 0.0)
        );
    }

    #[test]
    fn motion_compensation_rotates_centres_and_velocities_and_scales_sizes() {
        let candidate = Candidate::new(
            &TrackerDetection {
                bbox: [0.0, 0.0, 10.0, 20.0],
                score: 0.9,
                class: 0,
            },
            0,
        )
        .unwrap();
        let mut track = Track::activate(&candidate, 1, 1);
        track.mean[4] = 1.0;
        let before = track.covariance;
        // A quarter turn then (3, 4): (5, 10) → (−10 + 3, 5 + 4); sizes swap through |R|.
        track.compensate_motion(&[[0.0, -1.0, 3.0], [1.0, 0.0, 4.0]]);
        assert_eq!(
            track.mean,
            Mean::from([-7.0, 9.0, 20.0, 10.0, 0.0, 1.0, 0.0, 0.0])
        );
        assert_eq!(
            (track.covariance[(0, 0)], track.covariance[(1, 1)]),
            (before[(1, 1)], before[(0, 0)])
        );
    }

    #[test]
    fn iou_distance_and_fused_score() {
        let a = [[0.0, 0.0, 10.0, 10.0], [20.0, 20.0, 30.0, 30.0]];
        let b = [
            [5.0, 5.0, 15.0, 15.0],
            [0.0, 0.0, 10.0, 10.0],
            [100.0, 100.0, 110.0, 120.0],
        ];
        let d = iou_distance(&a, &b);
        assert_eq!(d.shape(), (2, 3));
        assert!((d[(0, 0)] - 6.0 / 7.0).abs() < 1e-6); // 25 / (100 + 100 − 25)
        assert!(d[(0, 1)].abs() < 1e-6 && d[(1, 1)] == 1.0 && d[(0, 2)] == 1.0);
        assert!(d[(1, 0)] == 1.0 && d[(1, 2)] == 1.0);

        let mut fused = d.clone();
        fuse_score(&mut fused, &[0.5, 0.8, 1.0]);
        assert!((fused[(0, 0)] - (1.0 - 0.5 / 7.0)).abs() < 1e-6); // 1 − IoU·s
        assert!((fused[(0, 1)] - 0.2).abs() < 1e-6 && fused[(1, 1)] == 1.0);
        assert!(iou_distance(&a, &[]).is_empty() && iou_distance(&[], &b).is_empty());
    }

    #[test]
    fn candidates_without_area_are_dropped() {
        let det = |bbox| TrackerDetection {
            bbox,
            score: 0.9,
            class: 0,
        };
        assert!(Candidate::new(&det([5.0, 5.0, 5.0, 9.0]), 0).is_none());
        assert!(Candidate::new(&det([5.0, 9.0, 6.0, 9.0]), 0).is_none());
        let c = Candidate::new(&det([1.0, 2.0, 4.0, 8.0]), 3).unwrap();
        assert_eq!(
            (c.tlwh, c.xyxy(), c.measurement(), c.detection),
            (
                [1.0, 2.0, 3.0, 6.0],
                [1.0, 2.0, 4.0, 8.0],
                Vector4::new(2.5, 5.0, 3.0, 6.0),
                3
            )
        );
    }

    fn assignment(cost: &[&[f32]], limit: f64) -> Assignment {
        let (n, m) = (cost.len(), cost.first().map_or(0, |r| r.len()));
        linear_assignment(&DMatrix::from_fn(n, m, |i, j| cost[i][j]), limit)
    }

    #[test]
    fn assignment_is_optimal_under_the_cost_limit() {
        // Greedy would take (0, 0); the optimum pairs across.
        let a = assignment(&[&[0.3, 0.4], &[0.35, 0.79]], 0.8);
        assert_eq!(
            a,
            Assignment {
                matches: vec![(0, 1), (1, 0)],
                unmatched_rows: vec![],
                unmatched_cols: vec![]
            }
        );
        // Above the limit nothing pairs.
        let a = assignment(&[&[0.1, 0.9], &[0.9, 0.95]], 0.8);
        assert_eq!(
            a,
            Assignment {
                matches: vec![(0, 0)],
                unmatched_rows: vec![1],
                unmatched_cols: vec![1]
            }
        );
        // Row 1 could pair with column 0 under the limit, but (0,0) alone costs less than
        // (0,1) + (1,0) counted against the limit: (0.1 − 0.8) < (0.75 − 0.8) + (0.2 − 0.8).
        let a = assignment(&[&[0.1, 0.75], &[0.2, 0.9]], 0.8);
        assert_eq!(
            a,
            Assignment {
                matches: vec![(0, 0)],
                unmatched_rows: vec![1],
                unmatched_cols: vec![1]
            }
        );
        // Rectangular, and the empty cases.
        let a = assignment(&[&[0.5, 0.1, 0.6]], 0.8);
        assert_eq!(
            a,
            Assignment {
                matches: vec![(0, 1)],
                unmatched_rows: vec![],
                unmatched_cols: vec![0, 2]
            }
        );
        assert_eq!(
            assignment(&[], 0.8),
            Assignment {
                matches: vec![],
                unmatched_rows: vec![],
                unmatched_cols: vec![]
            }
        );
        let a = linear_assignment(&DMatrix::zeros(2, 0), 0.8);
        assert_eq!(
            (a.matches.len(), a.unmatched_rows, a.unmatched_cols),
            (0, vec![0, 1], vec![])
        );
    }

    /// Brute force: the partial matching minimising Σ (c − limit) over its pairs.
    fn best(cost: &DMatrix<f32>, limit: f64, row: usize, used: &mut Vec<bool>) -> f64 {
        if row == cost.nrows() {
            return 0.0;
        }
        let mut best_value = best(cost, limit, row + 1, used);
        for j in 0..cost.ncols() {
            if !used[j] {
                used[j] = true;
                best_value = best_value
                    .min(f64::from(cost[(row, j)]) - limit + best(cost, limit, row + 1, used));
                used[j] = false;
            }
        }
        best_value
    }

    #[test]
    fn assignment_matches_brute_force_on_random_costs() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for _ in 0..500 {
            let (n, m) = (rng.gen_range(1..=5), rng.gen_range(1..=5));
            // Coarse values, so that ties (the hard case for Jonker-Volgenant) are common.
            let cost = DMatrix::from_fn(n, m, |_, _| rng.gen_range(0..=10) as f32 / 10.0);
            let limit = [0.5, 0.7, 0.8][rng.gen_range(0..3)];
            let a = linear_assignment(&cost, limit);
            let value: f64 = a
                .matches
                .iter()
                .map(|&(i, j)| f64::from(cost[(i, j)]) - limit)
                .sum();
            assert!(
                (value - best(&cost, limit, 0, &mut vec![false; m])).abs() < 1e-6,
                "{cost} limit {limit}: {a:?}"
            );
            assert_eq!(a.matches.len() + a.unmatched_rows.len(), n);
            assert_eq!(a.matches.len() + a.unmatched_cols.len(), m);
        }
    }

    #[test]
    fn a_track_is_confirmed_on_its_second_frame_and_removed_after_the_buffer() {
        let mut tracker = BotSort::new(TrackerOptions {
            track_buffer: 3,
            ..Default::default()
        });
        let det = |x: f32, score| TrackerDetection {
            bbox: [x, 10.0, x + 20.0, 50.0],
            score,
            class: 1,
        };
        // Frame 1 confirms at once.
        let out = tracker.update(&[det(0.0, 0.9)], None);
        assert_eq!(
            out.iter()
                .map(|o| (o.track_id, o.detection, o.class))
                .collect::<Vec<_>>(),
            vec![(1, 0, 1)]
        );
        assert_eq!(out[0].bbox, [0.0, 10.0, 20.0, 50.0]);
        // Later tracks output from their second match on; low scores only extend tracks.
        assert_eq!(
            tracker
                .update(&[det(300.0, 0.9), det(1.0, 0.2)], None)
                .iter()
                .map(|o| (o.track_id, o.detection))
                .collect::<Vec<_>>(),
            vec![(1, 1)]
        );
        assert_eq!(
            tracker
                .update(&[det(2.0, 0.9), det(301.0, 0.9)], None)
                .iter()
                .map(|o| (o.track_id, o.detection))
                .collect::<Vec<_>>(),
            vec![(1, 0), (2, 1)]
        );
        // Unseen: lost for track_buffer frames, then re-found with its id...
        for _ in 0..3 {
            assert!(tracker.update(&[], None).is_empty());
        }
        assert_eq!(
            tracker
                .update(&[det(3.0, 0.9)], None)
                .iter()
                .map(|o| o.track_id)
                .collect::<Vec<_>>(),
            vec![1]
        );
        // ...but not after more: a new track (id 3, as track 2 was started too).
        for _ in 0..5 {
            tracker.update(&[], None);
        }
        assert!(tracker.update(&[det(3.0, 0.9)], None).is_empty());
        assert_eq!(
            tracker
                .update(&[det(3.0, 0.9)], None)
                .iter()
                .map(|o| o.track_id)
                .collect::<Vec<_>>(),
            vec![3]
        );
    }

    #[test]
    fn a_track_removed_as_stale_can_be_refound_on_the_next_frame_only_as_in_ultralytics() {
        let mut tracker = BotSort::new(TrackerOptions {
            track_buffer: 3,
            ..Default::default()
        });
        let det = [TrackerDetection {
            bbox: [0.0, 10.0, 20.0, 50.0],
            score: 0.9,
            class: 0,
        }];
        tracker.update(&det, None);
        // Frames 2..=5 unseen: removed on frame 5 (5 − 1 > 3) but still in the lost pool on frame 6.
        for _ in 2..=5 {
            tracker.update(&[], None);
        }
        assert_eq!(
            tracker
                .update(&det, None)
                .iter()
                .map(|o| o.track_id)
                .collect::<Vec<_>>(),
            vec![1]
        );
        // Its id being among the removed ones, losing it again drops it at once.
        tracker.update(&[], None);
        assert!(tracker.lost.is_empty() && tracker.tracked.is_empty());
        assert!(tracker.update(&det, None).is_empty());
        assert_eq!(
            tracker
                .update(&det, None)
                .iter()
                .map(|o| o.track_id)
                .collect::<Vec<_>>(),
            vec![2]
        );
    }

    #[test]
    fn skipped_frames_age_a_lost_track_in_camera_frames() {
        let det = [TrackerDetection {
            bbox: [0.0, 10.0, 20.0, 50.0],
            score: 0.9,
            class: 0,
        }];
        let ids = |out: Vec<TrackedObject>| out.iter().map(|o| o.track_id).collect::<Vec<_>>();
        // Unseen for four perceived frames: 4 camera frames, kept (4 ≤ 10)...
        let mut tracker = BotSort::new(TrackerOptions {
            track_buffer: 10,
            ..Default::default()
        });
        tracker.update(&det, None);
        for _ in 0..4 {
            tracker.update_after(&[], None, 1);
        }
        assert_eq!(ids(tracker.update_after(&det, None, 1)), vec![1]);
        // ...but 16 camera frames when each came 4 frames after the last: removed, a new track.
        let mut tracker = BotSort::new(TrackerOptions {
            track_buffer: 10,
            ..Default::default()
        });
        tracker.update(&det, None);
        for _ in 0..4 {
            tracker.update_after(&[], None, 4);
        }
        assert!(tracker.update_after(&det, None, 4).is_empty());
        assert_eq!(ids(tracker.update_after(&det, None, 4)), vec![2]);
    }

    #[test]
    fn a_box_at_constant_speed_keeps_its_id_across_uneven_gaps() {
        // 20 px wide, 6 px a camera frame; perceived after gaps of 1 to 7 frames.
        let gaps = [1, 1, 1, 1, 5, 1, 6, 2, 7, 3, 5];
        let det = |frame: u32| {
            [TrackerDetection {
                bbox: [6.0 * frame as f32, 10.0, 6.0 * frame as f32 + 20.0, 50.0],
                score: 0.9,
                class: 0,
            }]
        };
        let run = |in_time: bool| {
            let mut tracker = BotSort::default();
            let mut frame = 0;
            let mut ids = vec![tracker
                .update(&det(frame), None)
                .iter()
                .map(|o| o.track_id)
                .collect::<Vec<_>>()];
            for gap in gaps {
                frame += gap;
                ids.push(
                    tracker
                        .update_after(&det(frame), None, if in_time { gap } else { 1 })
                        .iter()
                        .map(|o| o.track_id)
                        .collect(),
                );
            }
            ids
        };
        assert_eq!(run(true), vec![vec![1]; gaps.len() + 1]);
        // Counting perceived frames instead, the first long gap jumps past the prediction.
        assert_ne!(run(false), vec![vec![1]; gaps.len() + 1]);
    }

    #[test]
    fn thresholds_read_as_python_reads_the_yaml() {
        assert_eq!(decimal_f64(0.8), 0.8);
        assert_eq!(decimal_f64(0.25), 0.25);
        assert_eq!(
            BotSort::new(TrackerOptions {
                frame_rate: 15.0,
                ..Default::default()
            })
            .max_frames_lost,
            15
        );
        assert_eq!(BotSort::default().max_frames_lost, 30);
        // A 30 Hz camera whose rate was estimated a little low still keeps 30 frames.
        assert_eq!(
            BotSort::new(TrackerOptions {
                frame_rate: 29.9,
                ..Default::default()
            })
            .max_frames_lost,
            30
        );
    }
}
