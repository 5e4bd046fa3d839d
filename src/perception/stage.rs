//! The perception stage as one runner (paper §III-C): per RGB-D frame, segment the colour image,
//! track the detections with BoT-SORT (optionally with sparse-optical-flow motion compensation),
//! and back-project each tracked mask through the depth to one reference point, giving
//! O_t = {(p_i^c, s_i, c_i, τ_i)}. Every frame, detection and track is accounted for in a
//! [`PerceptionTally`].

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use nalgebra::Vector3;
use serde::Serialize;

use super::motion::SparseOpticalFlow;
use super::reference_point::{back_project, reference_point, NoReference, ProjectionOptions};
use super::segmenter::{Segmenter, SegmenterOptions};
use super::tracker::{BotSort, TrackerDetection, TrackerOptions};
use super::PerceptionError;
use crate::config::{Config, MotionCompensation};
use crate::io::sensors::CameraIntrinsics;
use crate::io::stream::{RgbdFrame, StreamTally};
use crate::landmarks::LandmarkClass;

/// ultralytics' GMC downscale for sparse optical flow.
const GMC_DOWNSCALE: u32 = 2;

/// One landmark observation of one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Observation {
    /// Index of the frame in the campaign's paired RGB-D frames, from 0.
    pub frame: u64,
    /// The colour image's header stamp, ns.
    pub stamp: u64,
    /// τ_i.
    pub track_id: u64,
    /// c_i.
    pub class: LandmarkClass,
    /// s_i.
    pub confidence: f32,
    /// The matched detection's box, x0, y0, x1, y1 in image pixels.
    pub bbox: [f32; 4],
    /// p_i^c in the camera optical frame (x right, y down, z forward), m.
    pub reference_point: Vector3<f64>,
    /// Valid depth points of the mask.
    pub points: usize,
}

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
}

/// What one frame gave.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameResult {
    pub frame: u64,
    pub stamp: u64,
    pub detections: usize,
    pub observations: Vec<Observation>,
    pub dropped: Vec<Dropped>,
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
/// processed plus the colour ones of `frames_skipped` (the stream reader's skip reasons).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct PerceptionTally {
    pub color_frames: u64,
    pub depth_frames: u64,
    pub frames_processed: u64,
    pub frames_skipped: BTreeMap<String, u64>,
    pub detections: u64,
    pub tracked: u64,
    /// Detections no confirmed track was matched with this frame (new unconfirmed tracks,
    /// scores under the tracker's thresholds).
    pub untracked: u64,
    pub observations: u64,
    pub dropped_too_few_points: u64,
    pub time_s: StageTimes,
    /// The reader's first problem of each kind and its warnings.
    pub first_problems: Vec<String>,
    pub warnings: Vec<String>,
}

impl PerceptionTally {
    /// Takes the reader's frame counts and skip reasons.
    pub fn absorb_stream(&mut self, stream: &StreamTally) {
        self.color_frames = stream.color_frames;
        self.depth_frames = stream.depth_frames;
        self.frames_skipped = stream.skipped.clone();
        self.first_problems = stream.first_problems.clone();
        self.warnings = stream.warnings.clone();
    }
}

/// Segmenter, tracker and projection for one image sequence.
pub struct PerceptionStage {
    segmenter: Segmenter,
    tracker: BotSort,
    motion: Option<SparseOpticalFlow>,
    projection: ProjectionOptions,
    tally: PerceptionTally,
}

impl PerceptionStage {
    /// Loads `model` through the onnxruntime `library`, with the thresholds of `config`.
    pub fn new(config: &Config, model: &Path, library: &Path) -> Result<PerceptionStage, PerceptionError> {
        let motion = match config.tracking.gmc_method {
            MotionCompensation::SparseOpticalFlow => Some(SparseOpticalFlow::new(GMC_DOWNSCALE)),
            MotionCompensation::None => None,
            MotionCompensation::RobotMotion => return Err(PerceptionError::Unsupported("gmc_method = robot_motion needs the mapping stage's odometry; not available in `vinept perceive` yet".into())),
        };
        let p = &config.perception;
        let options = SegmenterOptions { confidence: p.confidence_threshold as f32, iou: p.iou_threshold as f32, allowed_classes: p.allowed_classes.clone(), ..Default::default() };
        let segmenter = Segmenter::load(model, library, options)?;
        let t = &config.tracking;
        let tracker = BotSort::new(TrackerOptions {
            track_high_thresh: t.track_high_thresh as f32,
            track_low_thresh: t.track_low_thresh as f32,
            new_track_thresh: t.new_track_thresh as f32,
            track_buffer: t.track_buffer,
            match_thresh: t.match_thresh as f32,
            fuse_score: t.fuse_score,
            ..Default::default()
        });
        let projection = ProjectionOptions { depth_range: (p.depth_min, p.depth_max), min_points: p.min_points, base_fraction: p.base_fraction, method: p.reference_point };
        Ok(PerceptionStage { segmenter, tracker, motion, projection, tally: PerceptionTally::default() })
    }

    pub fn tally(&self) -> &PerceptionTally {
        &self.tally
    }

    pub fn into_tally(self) -> PerceptionTally {
        self.tally
    }

    /// One RGB-D frame, `frame_index` counting from 0.
    pub fn process(&mut self, frame_index: u64, frame: &RgbdFrame, k: &CameraIntrinsics) -> Result<FrameResult, PerceptionError> {
        let started = Instant::now();
        let detections = self.segmenter.segment(&frame.color.image)?;
        let segmented = Instant::now();
        let warp = self.motion.as_mut().map(|m| m.apply(&frame.color.image));
        let compensated = Instant::now();
        let inputs: Vec<TrackerDetection> = detections.iter().map(|d| TrackerDetection { bbox: d.bbox, score: d.confidence, class: d.class_index }).collect();
        let tracked = self.tracker.update(&inputs, warp);
        let tracked_at = Instant::now();

        let mut result = FrameResult { frame: frame_index, stamp: frame.color.stamp, detections: detections.len(), observations: Vec::new(), dropped: Vec::new() };
        for object in &tracked {
            // The tracker reports the index of the detection it matched this frame.
            let detection = &detections[object.detection];
            let points = back_project(&detection.mask, &frame.depth, k, self.projection.depth_range);
            match reference_point(&points, &self.projection) {
                Ok(p) => result.observations.push(Observation {
                    frame: frame_index,
                    stamp: frame.color.stamp,
                    track_id: object.track_id,
                    class: detection.class,
                    confidence: detection.confidence,
                    bbox: detection.bbox,
                    reference_point: p,
                    points: points.len(),
                }),
                Err(NoReference::TooFewPoints(n)) => result.dropped.push(Dropped { track_id: object.track_id, class: detection.class, reason: DropReason::TooFewPoints(n) }),
            }
        }
        let projected = Instant::now();

        let t = &mut self.tally;
        t.frames_processed += 1;
        t.detections += detections.len() as u64;
        t.tracked += tracked.len() as u64;
        t.untracked += (detections.len() - tracked.len()) as u64;
        t.observations += result.observations.len() as u64;
        t.dropped_too_few_points += result.dropped.len() as u64;
        t.time_s.segmentation += (segmented - started).as_secs_f64();
        t.time_s.motion += (compensated - segmented).as_secs_f64();
        t.time_s.tracking += (tracked_at - compensated).as_secs_f64();
        t.time_s.projection += (projected - tracked_at).as_secs_f64();
        Ok(result)
    }
}

#[cfg(test)]
mod tests {
    use std::path::PathBuf;

    use image::RgbImage;

    use super::*;
    use crate::io::sensors::{ColorImage, DepthImage};

    fn fixture() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/tiny_seg.onnx")
    }

    fn library() -> PathBuf {
        crate::environment::onnxruntime_library().expect("libonnxruntime.so (scripts/setup installs it)")
    }

    fn intrinsics() -> CameraIntrinsics {
        CameraIntrinsics { width: 128, height: 64, fx: 100.0, fy: 100.0, cx: 64.0, cy: 32.0, distortion_model: String::new(), distortion: Vec::new() }
    }

    /// A 128 × 64 frame: the tiny model finds a pole and a trunk at image x 32–48, y 16–48.
    fn frame(stamp: u64, depth: impl Fn(u32, u32) -> f32) -> RgbdFrame {
        let meters = (0..64).flat_map(|v| (0..128).map(move |u| (u, v))).map(|(u, v)| depth(u, v)).collect();
        RgbdFrame { log_time: stamp, color: ColorImage { stamp, image: RgbImage::new(128, 64) }, depth: DepthImage { stamp, width: 128, height: 64, meters } }
    }

    #[test]
    fn robot_motion_compensation_is_refused_clearly() {
        let mut config = Config::default();
        config.tracking.gmc_method = MotionCompensation::RobotMotion;
        let e = PerceptionStage::new(&config, &fixture(), Path::new("/unused")).err().expect("an error").to_string();
        assert!(e.contains("gmc_method = robot_motion") && e.contains("vinept perceive"), "{e}");
    }

    #[test]
    fn tracked_masks_become_reference_points_and_shallow_ones_are_dropped() {
        let mut config = Config::default();
        config.tracking.gmc_method = MotionCompensation::None;
        let mut stage = PerceptionStage::new(&config, &fixture(), &library()).unwrap();
        // A wall at 2 m: the base (lowest quarter, v 40–47) at [mean x, mean y, median z].
        let r = stage.process(0, &frame(10, |_, _| 2.0), &intrinsics()).unwrap();
        assert_eq!(r.detections, 2);
        assert_eq!(r.observations.iter().map(|o| (o.track_id, o.class, o.points)).collect::<Vec<_>>(), vec![(1, LandmarkClass::Pole, 512), (2, LandmarkClass::Trunk, 512)]);
        let p = r.observations[0].reference_point;
        // u 32–47: mean 39.5 → x = (39.5 − 64) · 2 / 100; v 40–47: mean 43.5 → y = 11.5 · 2 / 100.
        assert!((p - Vector3::new(-0.49, 0.23, 2.0)).norm() < 1e-9, "{p:?}");
        // No valid depth: both tracks continue but give no point.
        let r = stage.process(1, &frame(20, |_, _| f32::NAN), &intrinsics()).unwrap();
        assert!(r.observations.is_empty());
        assert_eq!(r.dropped.iter().map(|d| (d.track_id, d.reason)).collect::<Vec<_>>(), vec![(1, DropReason::TooFewPoints(0)), (2, DropReason::TooFewPoints(0))]);
        let t = stage.tally();
        assert_eq!((t.frames_processed, t.detections, t.tracked, t.untracked, t.observations, t.dropped_too_few_points), (2, 4, 4, 0, 2, 2));
    }
}
