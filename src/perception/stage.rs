//! The perception stage as one runner (paper §III-C): per RGB-D frame, segment the colour image,
//! track the detections with BoT-SORT (optionally with sparse-optical-flow motion compensation),
//! and back-project each tracked mask through the depth to its reference point (the base, and
//! the centroid for the `rd` ablation), giving O_t = {(p_i^c, s_i, c_i, τ_i)}. Every frame,
//! detection and track is accounted for in a [`PerceptionTally`].

use std::collections::BTreeMap;
use std::ops::ControlFlow;
use std::path::Path;
use std::sync::mpsc::sync_channel;
use std::sync::Arc;
use std::time::Instant;

use serde::Serialize;

use super::frame_selection::Selection;
use super::motion::SparseOpticalFlow;
use super::observations::Observation;
use super::reference_point::{back_project, reference_points, NoReference, ProjectionOptions};
use super::segmenter::{Segmenter, SegmenterOptions};
use super::tracker::{BotSort, TrackerDetection, TrackerOptions};
use super::{Detection, PerceptionError};
use crate::config::{Config, MotionCompensation};
use crate::io::sensors::CameraIntrinsics;
use crate::io::stream::{RgbdFrame, SensorEvent, StreamTally};
use crate::landmarks::LandmarkClass;

/// ultralytics' GMC downscale for sparse optical flow.
const GMC_DOWNSCALE: u32 = 2;

/// Why a tracked object gave no observation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DropReason {
    /// Fewer valid depth points in the mask than N_min (the count).
    TooFewPoints(usize),
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Dropped {
    pub track_id: u64,
    pub class: LandmarkClass,
    pub reason: DropReason,
    /// Index of the matched detection in [`FrameResult::segmented`].
    pub detection: usize,
}

/// What one frame gave.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameResult {
    pub frame: u64,
    pub stamp: u64,
    /// Detections handed to the tracker (those above θ_conf): the first this many of `segmented`.
    pub detections: usize,
    /// The global motion compensation the tracker was given (previous image → this one).
    pub warp: Option<Warp>,
    pub observations: Vec<Observation>,
    pub dropped: Vec<Dropped>,
    /// The segmenter's detections of the frame with their masks, best first: those handed to
    /// the tracker, and with an evaluation confidence also the ones between it and θ_conf.
    pub segmented: Vec<Detection>,
    /// The RGB-D frame it was made from, for drawing it.
    pub input: FrameInput,
}

/// The RGB-D frame a result was made from, shared between the pipeline's threads, not copied.
/// Compared and printed by its stamps (its depth holds NaN, never equal to itself).
#[derive(Clone)]
pub struct FrameInput(pub Arc<RgbdFrame>);

impl FrameInput {
    fn stamps(&self) -> (u64, u64, u64) {
        (self.0.log_time, self.0.color.stamp, self.0.depth.stamp)
    }
}

impl PartialEq for FrameInput {
    fn eq(&self, other: &Self) -> bool {
        self.stamps() == other.stamps()
    }
}

impl std::fmt::Debug for FrameInput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (log_time, color, depth) = self.stamps();
        write!(
            f,
            "RgbdFrame {{ log_time: {log_time}, color stamp: {color}, depth stamp: {depth} }}"
        )
    }
}

impl std::ops::Deref for FrameInput {
    type Target = RgbdFrame;
    fn deref(&self) -> &RgbdFrame {
        &self.0
    }
}

/// Seconds spent per step.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct StageTimes {
    pub segmentation: f64,
    pub tracking: f64,
    pub motion: f64,
    pub projection: f64,
}

/// What became of every frame and detection. `detections = tracked + untracked`,
/// `tracked = observations + dropped_too_few_points`; the colour frames read are the frames
/// processed, the frames not selected, and the colour ones of `frames_skipped` (the stream
/// reader's skip reasons).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct PerceptionTally {
    pub color_frames: u64,
    pub depth_frames: u64,
    pub frames_processed: u64,
    /// The frames by motion ([`crate::perception::frame_selection`]), when frames were selected.
    pub frame_selection: Option<Selection>,
    /// Colour–depth pairs left undecoded by the frame selection.
    pub frames_not_selected: u64,
    pub frames_skipped: BTreeMap<String, u64>,
    pub detections: u64,
    pub tracked: u64,
    /// Detections no confirmed track was matched with this frame (new unconfirmed tracks,
    /// scores under the tracker's thresholds).
    pub untracked: u64,
    pub observations: u64,
    pub dropped_too_few_points: u64,
    /// Seconds spent in each step, summed over frames (in the pipelined run the steps overlap,
    /// so the sum exceeds the wall time).
    pub time_s: StageTimes,
    /// The tracker's frame rate (Hz): the camera's, given or estimated from the colour stamps.
    pub tracker_frame_rate: f32,
    /// The reader's repairs, the first problem of each kind and its warnings.
    pub repaired: BTreeMap<String, u64>,
    pub first_problems: BTreeMap<String, String>,
    pub warnings: Vec<String>,
}

impl PerceptionTally {
    /// Why nothing could be perceived, when no frame was: the frames read and what became of
    /// them.
    pub fn no_frames(&self) -> Option<String> {
        if self.frames_processed > 0 {
            return None;
        }
        let problems = self.problems();
        Some(format!(
            "no usable RGB-D frame ({} colour, {} depth frames read: {})",
            self.color_frames,
            self.depth_frames,
            if problems.is_empty() {
                "none".to_string()
            } else {
                problems.join("; ")
            }
        ))
    }

    /// The reader's problems, one line each (see [`StreamTally::problems`]).
    pub fn problems(&self) -> Vec<String> {
        crate::io::stream::problems(
            &self.frames_skipped,
            &self.repaired,
            &self.first_problems,
            |_| true,
        )
    }

    /// Takes the reader's frame counts and skip reasons.
    pub fn absorb_stream(&mut self, stream: &StreamTally) {
        self.color_frames = stream.color_frames;
        self.depth_frames = stream.depth_frames;
        self.frames_not_selected = stream.not_selected;
        self.frames_skipped = stream.skipped.clone();
        self.repaired = stream.repaired.clone();
        self.first_problems = stream.first_problems.clone();
        self.warnings = stream.warnings.clone();
    }
}

/// How a [`PerceptionStage`] is built beyond the configuration.
#[derive(Clone, Debug, PartialEq)]
pub struct StageOptions {
    /// For evaluation: segment at this confidence when it is below θ_conf, so that
    /// [`FrameResult::segmented`] holds the low-score detections mAP needs; only those scoring
    /// above θ_conf go on to the tracker and count in the tally's `detections`. None: segment
    /// at θ_conf.
    pub evaluation_confidence: Option<f32>,
    /// The camera's frame rate (Hz); it scales the tracker's buffer as ultralytics' BYTETracker
    /// (`round(frame_rate / 30 · track_buffer)` frames). None: [`PerceptionStage::run`] estimates it
    /// from the first colour stamps; [`PerceptionStage::process`] alone assumes 30.
    pub camera_rate: Option<f64>,
    /// ONNX Runtime intra-op threads (0: its own choice, one per core).
    pub threads: usize,
}

impl Default for StageOptions {
    /// ONNX Runtime's own thread count, one per core: on the otherwise idle 2-core development
    /// machine (`cargo bench --bench perception`) two threads gave 1.4× the pipelined frame rate
    /// of one, although decoding and motion compensation share the cores with them. (Beside a
    /// training job one thread had been faster: the cores were not free.)
    fn default() -> Self {
        StageOptions {
            evaluation_confidence: None,
            camera_rate: None,
            threads: 0,
        }
    }
}

/// How [`PerceptionStage::run`] schedules the steps.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Schedule {
    /// Everything on the calling thread, one frame after the other.
    Serial,
    /// Reading and decoding on one thread, segmentation on another with the motion compensation
    /// of the same frame beside it on a third, tracking and projection on the calling thread:
    /// segmentation of frame t+1 overlaps tracking and projection of frame t. The results, in
    /// frame order, are those of `Serial`.
    Pipelined,
}

/// Frames whose colour stamps estimate the camera rate when it is not given.
const RATE_FRAMES: usize = 30;
/// Frames in flight between two pipeline steps.
const QUEUE: usize = 2;

/// The camera rate (Hz) from colour stamps (ns) in frame order: one over the mean interval,
/// leaving out gaps over 1.5 × the median (dropped frames), rounded to 0.01 Hz. The mean, not
/// the median, because stamps are often quantised to a driver's or bag's clock: a 30 Hz camera
/// stamped on a 100 Hz tick is 30, 30, 40 ms apart — median 33.33 Hz, mean 30 Hz. Rounding lets
/// 33 333 333 / 33 333 334 ns intervals give 30 and the tracker's int(30 / 30 · buffer) frames.
pub fn camera_rate_from_stamps(stamps: &[u64]) -> Option<f64> {
    let mut dt: Vec<u64> = stamps
        .windows(2)
        .filter(|w| w[1] > w[0])
        .map(|w| w[1] - w[0])
        .collect();
    if dt.is_empty() {
        return None;
    }
    dt.sort_unstable();
    let limit = dt[dt.len() / 2] as f64 * 1.5;
    let kept: Vec<f64> = dt
        .iter()
        .map(|&d| d as f64)
        .filter(|&d| d <= limit)
        .collect();
    let mean = kept.iter().sum::<f64>() / kept.len() as f64;
    Some((1e11 / mean).round() / 100.0)
}

/// An affine image warp, 2 × 3, as ultralytics' GMC returns it.
pub type Warp = [[f64; 3]; 2];

/// One RGB-D frame to perceive, shared between the pipeline's threads.
#[derive(Clone)]
struct Job {
    index: u64,
    frame: Arc<RgbdFrame>,
    k: Arc<CameraIntrinsics>,
}

enum Item {
    /// The camera rate estimated from the first frames, before any of them.
    Rate(f64),
    Job(Job),
}

/// Turns sensor events into numbered jobs with the intrinsics in force; while the camera rate
/// is to be estimated, holds back the first `RATE_FRAMES` frames and emits the rate before them.
struct Jobs<F: FnMut(Item) -> ControlFlow<()>> {
    emit: F,
    k: Option<Arc<CameraIntrinsics>>,
    index: u64,
    held: Option<Vec<Job>>,
    error: Option<PerceptionError>,
}

impl<F: FnMut(Item) -> ControlFlow<()>> Jobs<F> {
    fn new(estimate_rate: bool, emit: F) -> Self {
        Jobs {
            emit,
            k: None,
            index: 0,
            held: estimate_rate.then(Vec::new),
            error: None,
        }
    }

    fn event(&mut self, event: SensorEvent) -> ControlFlow<()> {
        match event {
            SensorEvent::Intrinsics(k) => self.k = Some(Arc::new(k)),
            SensorEvent::Frame(frame) => {
                let Some(k) = self.k.clone() else {
                    self.error = Some(PerceptionError::Unsupported(format!(
                        "no camera intrinsics before the first RGB-D frame (log time {})",
                        frame.log_time
                    )));
                    return ControlFlow::Break(());
                };
                let job = Job {
                    index: self.index,
                    frame: Arc::new(frame),
                    k,
                };
                self.index += 1;
                match &mut self.held {
                    Some(held) => {
                        held.push(job);
                        if held.len() >= RATE_FRAMES {
                            return self.release();
                        }
                    }
                    None => return (self.emit)(Item::Job(job)),
                }
            }
            _ => {}
        }
        ControlFlow::Continue(())
    }

    /// Emits the held frames, preceded by the rate they give.
    fn release(&mut self) -> ControlFlow<()> {
        let Some(held) = self.held.take() else {
            return ControlFlow::Continue(());
        };
        let stamps: Vec<u64> = held.iter().map(|j| j.frame.color.stamp).collect();
        if let Some(hz) = camera_rate_from_stamps(&stamps) {
            (self.emit)(Item::Rate(hz))?;
        }
        held.into_iter()
            .try_for_each(|job| (self.emit)(Item::Job(job)))
    }
}

/// What a frame's segmentation and motion compensation gave, with their times (s).
struct Segmented {
    detections: Vec<Detection>,
    segmentation_s: f64,
    warp: Option<Warp>,
    motion_s: f64,
}

/// Tracking, projection and the tally: the sequential part of the stage.
struct Back {
    tracker: BotSort,
    tracker_options: TrackerOptions,
    /// θ_conf when the segmenter runs lower for evaluation.
    track_confidence: Option<f32>,
    projection: ProjectionOptions,
    tally: PerceptionTally,
    /// The colour stamp of the last frame perceived.
    last_stamp: Option<u64>,
}

impl Back {
    /// The camera rate, before the first frame.
    fn set_camera_rate(&mut self, hz: f64) {
        if self.tally.frames_processed == 0 {
            self.tracker_options.frame_rate = hz as f32;
            self.tracker = BotSort::new(self.tracker_options);
            self.tally.tracker_frame_rate = self.tracker_options.frame_rate;
        }
    }

    fn finish(&mut self, job: &Job, s: Segmented) -> FrameResult {
        let (frame, k) = (&*job.frame, &*job.k);
        let started = Instant::now();
        // The segmenter keeps scores > its confidence and its greedy NMS goes by score, so that a
        // box above θ_conf is only ever suppressed by a better one, also above θ_conf: keeping the
        // detections above θ_conf of a lower-confidence run gives exactly a run at θ_conf.
        let handed: Vec<usize> = (0..s.detections.len())
            .filter(|&i| {
                self.track_confidence
                    .is_none_or(|c| s.detections[i].confidence > c)
            })
            .collect();
        let inputs: Vec<TrackerDetection> = handed
            .iter()
            .map(|&i| &s.detections[i])
            .map(|d| TrackerDetection {
                bbox: d.bbox,
                score: d.confidence,
                class: d.class_index,
            })
            .collect();
        // Camera frames since the last perceived one, at the tracker's frame rate.
        let stamp = frame.color.stamp;
        let frames = self.last_stamp.map_or(1, |last| {
            (stamp.saturating_sub(last) as f64 * 1e-9 * f64::from(self.tracker_options.frame_rate))
                .round()
                .max(1.0) as u32
        });
        self.last_stamp = Some(stamp);
        let tracked = self.tracker.update_after(&inputs, s.warp, frames);
        let tracked_at = Instant::now();

        let mut result = FrameResult {
            frame: job.index,
            stamp: frame.color.stamp,
            detections: handed.len(),
            warp: s.warp,
            observations: Vec::new(),
            dropped: Vec::new(),
            segmented: Vec::new(),
            input: FrameInput(job.frame.clone()),
        };
        for object in &tracked {
            // The tracker reports the index of the detection it matched this frame.
            let index = handed[object.detection];
            let detection = &s.detections[index];
            let points = back_project(
                &detection.mask,
                &frame.depth,
                k,
                self.projection.depth_range,
            );
            match reference_points(&points, &self.projection, k.fx) {
                Ok(reference) => result.observations.push(Observation {
                    frame: job.index,
                    stamp: frame.color.stamp,
                    track_id: object.track_id,
                    class: detection.class,
                    confidence: detection.confidence,
                    bbox: detection.bbox,
                    reference,
                    points: points.len(),
                    detection: index,
                }),
                Err(NoReference::TooFewPoints(n)) => result.dropped.push(Dropped {
                    track_id: object.track_id,
                    class: detection.class,
                    reason: DropReason::TooFewPoints(n),
                    detection: index,
                }),
            }
        }
        let projected = Instant::now();
        result.segmented = s.detections;

        let t = &mut self.tally;
        t.frames_processed += 1;
        t.detections += handed.len() as u64;
        t.tracked += tracked.len() as u64;
        t.untracked += (handed.len() - tracked.len()) as u64;
        t.observations += result.observations.len() as u64;
        t.dropped_too_few_points += result.dropped.len() as u64;
        t.time_s.segmentation += s.segmentation_s;
        t.time_s.motion += s.motion_s;
        t.time_s.tracking += (tracked_at - started).as_secs_f64();
        t.time_s.projection += (projected - tracked_at).as_secs_f64();
        result
    }
}

fn segment(segmenter: &mut Segmenter, job: &Job) -> Result<(Vec<Detection>, f64), PerceptionError> {
    let t = Instant::now();
    let detections = segmenter.segment(&job.frame.color.image)?;
    Ok((detections, t.elapsed().as_secs_f64()))
}

fn compensate(motion: Option<&mut SparseOpticalFlow>, job: &Job) -> (Option<Warp>, f64) {
    let t = Instant::now();
    let warp = motion.map(|m| m.apply(&job.frame.color.image));
    (warp, t.elapsed().as_secs_f64())
}

/// Segmenter, tracker and projection for one image sequence.
pub struct PerceptionStage {
    segmenter: Segmenter,
    motion: Option<SparseOpticalFlow>,
    back: Back,
    /// The camera rate was given (not to be estimated).
    camera_rate_known: bool,
}

impl PerceptionStage {
    /// Loads `model` through the onnxruntime `library`, with the thresholds of `config`.
    pub fn new(
        config: &Config,
        model: &Path,
        library: &Path,
    ) -> Result<PerceptionStage, PerceptionError> {
        Self::with_options(config, model, library, StageOptions::default())
    }

    pub fn with_options(
        config: &Config,
        model: &Path,
        library: &Path,
        options: StageOptions,
    ) -> Result<PerceptionStage, PerceptionError> {
        let motion = match config.tracking.gmc_method {
            MotionCompensation::SparseOpticalFlow => Some(SparseOpticalFlow::new(GMC_DOWNSCALE)),
            MotionCompensation::None => None,
        };
        let p = &config.perception;
        let theta = p.confidence_threshold as f32;
        let (confidence, track_confidence) = match options.evaluation_confidence {
            Some(c) if c < theta => (c, Some(theta)),
            _ => (theta, None),
        };
        let segmenter_options = SegmenterOptions {
            confidence,
            iou: p.iou_threshold as f32,
            allowed_classes: p.allowed_classes.clone(),
            threads: options.threads,
            execution_provider: p.execution_provider,
            ..Default::default()
        };
        let segmenter = Segmenter::load(model, library, segmenter_options)?;
        let t = &config.tracking;
        let tracker_options = TrackerOptions {
            track_high_thresh: t.track_high_thresh as f32,
            track_low_thresh: t.track_low_thresh as f32,
            new_track_thresh: t.new_track_thresh as f32,
            track_buffer: t.track_buffer,
            match_thresh: t.match_thresh as f32,
            fuse_score: t.fuse_score,
            frame_rate: options
                .camera_rate
                .map_or(TrackerOptions::default().frame_rate, |hz| hz as f32),
        };
        let projection = ProjectionOptions {
            depth_range: (p.depth_min, p.depth_max),
            min_points: p.min_points,
            base_fraction: p.base_fraction,
            base_height: p.base_height,
            surface_to_axis: p.surface_to_axis,
        };
        let tally = PerceptionTally {
            tracker_frame_rate: tracker_options.frame_rate,
            ..Default::default()
        };
        let back = Back {
            tracker: BotSort::new(tracker_options),
            tracker_options,
            track_confidence,
            projection,
            tally,
            last_stamp: None,
        };
        Ok(PerceptionStage {
            segmenter,
            motion,
            back,
            camera_rate_known: options.camera_rate.is_some(),
        })
    }

    pub fn tally(&self) -> &PerceptionTally {
        &self.back.tally
    }

    pub fn into_tally(self) -> PerceptionTally {
        self.back.tally
    }

    /// One RGB-D frame, `frame_index` counting from 0 (the camera rate as given, else 30 Hz).
    pub fn process(
        &mut self,
        frame_index: u64,
        frame: &RgbdFrame,
        k: &CameraIntrinsics,
    ) -> Result<FrameResult, PerceptionError> {
        self.process_job(&Job {
            index: frame_index,
            frame: Arc::new(frame.clone()),
            k: Arc::new(k.clone()),
        })
    }

    fn process_job(&mut self, job: &Job) -> Result<FrameResult, PerceptionError> {
        let (detections, segmentation_s) = segment(&mut self.segmenter, job)?;
        let (warp, motion_s) = compensate(self.motion.as_mut(), job);
        Ok(self.back.finish(
            job,
            Segmented {
                detections,
                segmentation_s,
                warp,
                motion_s,
            },
        ))
    }

    /// The whole stage over a stream of sensor events: `source` feeds the events it reads to the
    /// function it is given (stopping when that says Break), e.g.
    /// `|emit| sensor_events(&mut campaign, &roles, tolerance, emit)`; frames are numbered from 0
    /// with the latest intrinsics, the camera rate (unless given) estimated from the first
    /// frames' colour stamps, and `sink` receives each frame's result in frame order (Break
    /// stops). Returns what `source` returned. With [`Schedule::Pipelined`] `source` runs on a
    /// thread of its own.
    pub fn run<R: Send>(
        &mut self,
        schedule: Schedule,
        source: impl FnOnce(&mut dyn FnMut(SensorEvent) -> ControlFlow<()>) -> R + Send,
        mut sink: impl FnMut(FrameResult) -> ControlFlow<()>,
    ) -> Result<R, PerceptionError> {
        let estimate_rate = !self.camera_rate_known && self.back.tally.frames_processed == 0;
        match schedule {
            Schedule::Serial => {
                let mut failure = None;
                let mut jobs = Jobs::new(estimate_rate, |item| match item {
                    Item::Rate(hz) => {
                        self.back.set_camera_rate(hz);
                        ControlFlow::Continue(())
                    }
                    Item::Job(job) => match self.process_job(&job) {
                        Ok(result) => sink(result),
                        Err(e) => {
                            failure = Some(e);
                            ControlFlow::Break(())
                        }
                    },
                });
                let returned = source(&mut |event| jobs.event(event));
                if jobs.error.is_none() {
                    let _ = jobs.release();
                }
                let error = jobs.error.take();
                drop(jobs);
                match failure.or(error) {
                    Some(e) => Err(e),
                    None => Ok(returned),
                }
            }
            Schedule::Pipelined => self.run_pipelined(estimate_rate, source, sink),
        }
    }

    fn run_pipelined<R: Send>(
        &mut self,
        estimate_rate: bool,
        source: impl FnOnce(&mut dyn FnMut(SensorEvent) -> ControlFlow<()>) -> R + Send,
        mut sink: impl FnMut(FrameResult) -> ControlFlow<()>,
    ) -> Result<R, PerceptionError> {
        enum Out {
            Rate(f64),
            Frame(Job, Result<(Vec<Detection>, f64), PerceptionError>),
        }
        let (segmenter, motion, back) = (&mut self.segmenter, self.motion.as_mut(), &mut self.back);
        std::thread::scope(|scope| {
            let (seg_tx, seg_rx) = sync_channel::<Item>(QUEUE);
            let (out_tx, out_rx) = sync_channel::<Out>(QUEUE);
            // The motion thread gets every frame too (only the colour image matters to it).
            let (gmc_tx, warp_rx) = match motion {
                Some(motion) => {
                    let (gmc_tx, gmc_rx) = sync_channel::<Job>(QUEUE);
                    let (warp_tx, warp_rx) = sync_channel::<(Option<Warp>, f64)>(QUEUE);
                    std::thread::Builder::new()
                        .name("perceive-motion".into())
                        .spawn_scoped(scope, move || {
                            for job in gmc_rx {
                                if warp_tx.send(compensate(Some(&mut *motion), &job)).is_err() {
                                    break;
                                }
                            }
                        })
                        .expect("a thread");
                    (Some(gmc_tx), Some(warp_rx))
                }
                None => (None, None),
            };
            let reader = std::thread::Builder::new()
                .name("perceive-read".into())
                .spawn_scoped(scope, move || {
                    let mut jobs = Jobs::new(estimate_rate, |item| {
                        if let (Item::Job(job), Some(tx)) = (&item, &gmc_tx) {
                            if tx.send(job.clone()).is_err() {
                                return ControlFlow::Break(());
                            }
                        }
                        if seg_tx.send(item).is_err() {
                            return ControlFlow::Break(());
                        }
                        ControlFlow::Continue(())
                    });
                    let returned = source(&mut |event| jobs.event(event));
                    if jobs.error.is_none() {
                        let _ = jobs.release();
                    }
                    (returned, jobs.error.take())
                })
                .expect("a thread");
            std::thread::Builder::new()
                .name("perceive-segment".into())
                .spawn_scoped(scope, move || {
                    for item in seg_rx {
                        let out = match item {
                            Item::Rate(hz) => Out::Rate(hz),
                            Item::Job(job) => {
                                let segmented = segment(segmenter, &job);
                                Out::Frame(job, segmented)
                            }
                        };
                        if out_tx.send(out).is_err() {
                            break;
                        }
                    }
                })
                .expect("a thread");

            // Tracking and projection here, in frame order; leaving the loop drops the receivers,
            // which stops the other threads at their next send.
            let failure = (|| {
                for out in out_rx {
                    match out {
                        Out::Rate(hz) => back.set_camera_rate(hz),
                        Out::Frame(job, segmented) => {
                            let (detections, segmentation_s) = segmented?;
                            let (warp, motion_s) = match &warp_rx {
                                Some(rx) => {
                                    rx.recv().expect("the motion thread answers every frame")
                                }
                                None => (None, 0.0),
                            };
                            if sink(back.finish(
                                &job,
                                Segmented {
                                    detections,
                                    segmentation_s,
                                    warp,
                                    motion_s,
                                },
                            ))
                            .is_break()
                            {
                                break;
                            }
                        }
                    }
                }
                Ok(())
            })();
            drop(warp_rx);
            let (returned, error) = reader.join().expect("the reader thread does not panic");
            failure?;
            match error {
                Some(e) => Err(e),
                None => Ok(returned),
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use std::path::PathBuf;

    use image::RgbImage;
    use nalgebra::Vector3;

    use super::*;
    use crate::io::sensors::{ColorImage, DepthImage};

    fn fixture() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/tiny_seg.onnx")
    }

    fn library() -> PathBuf {
        crate::environment::onnxruntime_library()
            .expect("libonnxruntime.so (scripts/setup installs it)")
    }

    fn intrinsics() -> CameraIntrinsics {
        CameraIntrinsics {
            width: 128,
            height: 64,
            fx: 100.0,
            fy: 100.0,
            cx: 64.0,
            cy: 32.0,
            distortion_model: String::new(),
            distortion: Vec::new(),
            frame_id: String::new(),
        }
    }

    /// A 128 × 64 frame: the tiny model finds a pole and a trunk at image x 32–48, y 16–48.
    fn frame(stamp: u64, depth: impl Fn(u32, u32) -> f32) -> RgbdFrame {
        let meters = (0..64)
            .flat_map(|v| (0..128).map(move |u| (u, v)))
            .map(|(u, v)| depth(u, v))
            .collect();
        RgbdFrame {
            log_time: stamp,
            color: ColorImage {
                stamp,
                image: RgbImage::new(128, 64),
            },
            depth: DepthImage {
                stamp,
                width: 128,
                height: 64,
                meters,
            },
        }
    }

    /// Frames 1/15 s apart with a texture sliding 2 px per frame (so that the motion
    /// compensation has corners to follow) and a wall at 2 m.
    fn events(n: u64) -> Vec<SensorEvent> {
        let mut events = vec![SensorEvent::Intrinsics(intrinsics())];
        for i in 0..n {
            let stamp = 1_000_000_000 + i * 66_666_667;
            let mut f = frame(stamp, |u, _| if u % 7 == 0 { f32::NAN } else { 2.0 });
            f.color.image = RgbImage::from_fn(128, 64, |x, y| {
                let v =
                    ((((x + 2 * i as u32) / 6 + y / 5) % 2) * 150 + (x * 7 + y * 13) % 40) as u8;
                image::Rgb([v, v / 2, 255 - v])
            });
            events.push(SensorEvent::Frame(f));
        }
        events
    }

    fn run(
        stage: &mut PerceptionStage,
        schedule: Schedule,
        events: &[SensorEvent],
    ) -> Vec<FrameResult> {
        let mut results = Vec::new();
        let fed = stage
            .run(
                schedule,
                |emit| {
                    events
                        .iter()
                        .cloned()
                        .take_while(|e| emit(e.clone()).is_continue())
                        .count()
                },
                |r| {
                    results.push(r);
                    ControlFlow::Continue(())
                },
            )
            .unwrap();
        assert_eq!(fed, events.len());
        results
    }

    #[test]
    fn the_pipelined_run_gives_the_serial_results_and_estimates_the_camera_rate() {
        let config = Config::default();
        assert_eq!(
            config.tracking.gmc_method,
            MotionCompensation::SparseOpticalFlow
        );
        let events = events(14);
        let mut serial = PerceptionStage::new(&config, &fixture(), &library()).unwrap();
        let a = run(&mut serial, Schedule::Serial, &events);
        let mut pipelined = PerceptionStage::new(&config, &fixture(), &library()).unwrap();
        let b = run(&mut pipelined, Schedule::Pipelined, &events);
        assert_eq!(a.len(), 14);
        assert!(
            a.iter().map(|r| r.observations.len()).sum::<usize>() > 10,
            "{a:?}"
        );
        assert_eq!(a, b);
        assert_eq!(
            a.iter().map(|r| r.frame).collect::<Vec<_>>(),
            (0..14).collect::<Vec<_>>()
        );
        let (ta, tb) = (serial.tally(), pipelined.tally());
        assert_eq!(
            (ta.frames_processed, ta.detections, ta.observations),
            (tb.frames_processed, tb.detections, tb.observations)
        );
        assert!(
            (ta.tracker_frame_rate - 15.0).abs() < 1e-3
                && ta.tracker_frame_rate == tb.tracker_frame_rate,
            "{}",
            ta.tracker_frame_rate
        );
        // Each observation points at its detection in `segmented`.
        for o in a
            .iter()
            .flat_map(|r| r.observations.iter().map(move |o| (r, o)))
        {
            let d = &o.0.segmented[o.1.detection];
            assert_eq!(
                (d.bbox, d.confidence, d.class),
                (o.1.bbox, o.1.confidence, o.1.class)
            );
        }
        // A given rate is taken as is; fewer frames than the estimate needs still get through.
        let mut given = PerceptionStage::with_options(
            &config,
            &fixture(),
            &library(),
            StageOptions {
                camera_rate: Some(6.0),
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(run(&mut given, Schedule::Pipelined, &events[..4]), a[..3]);
        assert_eq!(given.tally().tracker_frame_rate, 6.0);
    }

    #[test]
    fn the_camera_rate_is_the_mean_interval_without_gaps_rounded() {
        assert_eq!(
            camera_rate_from_stamps(&[0, 33_333_334, 66_666_667, 100_000_000]),
            Some(30.0)
        );
        // A dropped frame (133 ms) is left out.
        assert_eq!(
            camera_rate_from_stamps(&[0, 33_366_700, 66_733_400, 200_000_000]),
            Some(29.97)
        );
        // Stamped on a 100 Hz clock, as the simulator's are: 40, 30, 30, 40, 30, 30 ms.
        let ms = [0u64, 40, 70, 100, 140, 170, 200];
        assert_eq!(
            camera_rate_from_stamps(&ms.map(|t| t * 1_000_000)),
            Some(30.0)
        );
        assert_eq!(camera_rate_from_stamps(&[5, 5]), None);
    }

    #[test]
    fn a_campaign_can_be_read_on_the_pipeline_thread() {
        // `run`'s source borrows the campaign from another thread: `|emit| sensor_events(&mut campaign, …, emit)`.
        fn send<T: Send>() {}
        send::<crate::io::Campaign>();
    }

    #[test]
    fn a_sink_can_stop_the_pipeline_and_frames_need_intrinsics() {
        let config = Config::default();
        let events = events(30);
        let mut stage = PerceptionStage::new(&config, &fixture(), &library()).unwrap();
        let mut seen = 0;
        let fed = stage.run(
            Schedule::Pipelined,
            |emit| {
                events
                    .iter()
                    .cloned()
                    .take_while(|e| emit(e.clone()).is_continue())
                    .count()
            },
            |_| {
                seen += 1;
                if seen == 12 {
                    ControlFlow::Break(())
                } else {
                    ControlFlow::Continue(())
                }
            },
        );
        assert_eq!(seen, 12);
        assert!(fed.unwrap() < events.len());
        for schedule in [Schedule::Serial, Schedule::Pipelined] {
            let mut stage = PerceptionStage::new(&config, &fixture(), &library()).unwrap();
            let e = stage
                .run(
                    schedule,
                    |emit| {
                        events[1..]
                            .iter()
                            .cloned()
                            .take_while(|e| emit(e.clone()).is_continue())
                            .count()
                    },
                    |_| ControlFlow::Continue(()),
                )
                .unwrap_err();
            assert!(
                e.to_string()
                    .contains("no camera intrinsics before the first RGB-D frame"),
                "{e}"
            );
        }
    }

    #[test]
    fn an_evaluation_confidence_keeps_low_scores_for_evaluation_but_not_for_the_tracker() {
        let mut config = Config::default();
        let events = events(8);
        // The tiny model scores its pole 0.95 and its trunk 0.9: θ_conf 0.92 keeps only the pole.
        config.perception.confidence_threshold = 0.92;
        let mut at_theta = PerceptionStage::new(&config, &fixture(), &library()).unwrap();
        let b = run(&mut at_theta, Schedule::Serial, &events);
        let options = StageOptions {
            evaluation_confidence: Some(0.01),
            ..Default::default()
        };
        let mut evaluating =
            PerceptionStage::with_options(&config, &fixture(), &library(), options).unwrap();
        let c = run(&mut evaluating, Schedule::Pipelined, &events);
        assert!(
            b.iter()
                .all(|r| r.segmented.len() == 1 && r.detections == 1),
            "{b:?}"
        );
        assert!(
            c.iter().all(|r| r.segmented.len() == 2
                && r.segmented[1].confidence == 0.9
                && r.detections == 1),
            "{c:?}"
        );
        for (b, c) in b.iter().zip(&c) {
            assert_eq!(
                (&b.observations, &b.dropped, b.detections),
                (&c.observations, &c.dropped, c.detections)
            );
            assert_eq!(b.segmented[..], c.segmented[..b.segmented.len()]);
        }
        assert_eq!(at_theta.tally().detections, evaluating.tally().detections);
        // An evaluation confidence above θ_conf changes nothing.
        let options = StageOptions {
            evaluation_confidence: Some(0.99),
            ..Default::default()
        };
        let mut above =
            PerceptionStage::with_options(&config, &fixture(), &library(), options).unwrap();
        assert_eq!(run(&mut above, Schedule::Serial, &events), b);
    }

    #[test]
    fn tracked_masks_become_reference_points_and_shallow_ones_are_dropped() {
        let mut config = Config::default();
        config.tracking.gmc_method = MotionCompensation::None;
        // The paper's points, on the surface (reference_point's tests move a cylinder's).
        config.perception.surface_to_axis = false;
        let mut stage = PerceptionStage::new(&config, &fixture(), &library()).unwrap();
        // A wall at 2 m: the base (lowest quarter, v 40–47) at [mean x, mean y, median z].
        let r = stage
            .process(0, &frame(10, |_, _| 2.0), &intrinsics())
            .unwrap();
        assert_eq!(r.detections, 2);
        assert_eq!(
            r.observations
                .iter()
                .map(|o| (o.track_id, o.class, o.points))
                .collect::<Vec<_>>(),
            vec![
                (1, LandmarkClass::Pole, 512),
                (2, LandmarkClass::Trunk, 512)
            ]
        );
        let p = r.observations[0].reference;
        // u 32–47: mean 39.5 → x = (39.5 − 64) · 2 / 100; v 40–47: mean 43.5 → y = 11.5 · 2 / 100.
        assert!(
            (p.base - Vector3::new(-0.49, 0.23, 2.0)).norm() < 1e-9,
            "{p:?}"
        );
        // The centroid of the whole mask, v 16–47: mean 31.5 → y = −0.5 · 2 / 100.
        assert!(
            (p.centroid - Vector3::new(-0.49, -0.01, 2.0)).norm() < 1e-9,
            "{p:?}"
        );
        // No valid depth: both tracks continue but give no point.
        let r = stage
            .process(1, &frame(20, |_, _| f32::NAN), &intrinsics())
            .unwrap();
        assert!(r.observations.is_empty());
        assert_eq!(
            r.dropped
                .iter()
                .map(|d| (d.track_id, d.reason))
                .collect::<Vec<_>>(),
            vec![
                (1, DropReason::TooFewPoints(0)),
                (2, DropReason::TooFewPoints(0))
            ]
        );
        let t = stage.tally();
        assert_eq!(
            (
                t.frames_processed,
                t.detections,
                t.tracked,
                t.untracked,
                t.observations,
                t.dropped_too_few_points
            ),
            (2, 4, 4, 0, 2, 2)
        );
    }
}
