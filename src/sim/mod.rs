//! The campaign simulator (`vinept simulate`): a vineyard, the rover's traverse through it and
//! its sensors, written as a ROS 2 MCAP with ground truth beside it.
//!
//! Topics: `/camera/color/image_raw` (rgb8), `/camera/aligned_depth_to_color/image_raw` (16UC1,
//! mm, D435-like noise), `/camera/color/camera_info`, `/imu/data`, `/imu/mag`, `/fix`,
//! `/tf_static`, and the ground-truth instance masks on `/vinept/gt/instances` (16UC1: landmark
//! id + 1 per pixel, 0 = background; classes in `<stem>_gt.geojson`).

pub mod campaign;
pub mod export;
pub mod layout;
pub mod preview;
pub mod render;
pub mod scene;
pub mod sensors;
pub mod synthetic;
pub mod trajectory;

use std::f64::consts::FRAC_PI_2;
use std::path::PathBuf;

use nalgebra::UnitQuaternion;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::io::ros::msgs;
use crate::io::ros::MessageKind;
use crate::io::sensors::{quaternion, stamp};
use crate::io::writer::CampaignWriter;
use crate::landmarks::{to_geojson, PropertyNames, FRAMES_VISIBLE};
use campaign::{CampaignSpec, Season};
use layout::Layout;
use nalgebra::{Isometry3, Translation3};
use rand::Rng;
use rand_distr::StandardNormal;
use render::render;
use scene::{Dressing, Scene};
use sensors::{Gnss, Imu};
use trajectory::Traverse;

/// D435-like depth: σ grows with the square of range (≈1 % at 2 m, half as much again in sun),
/// no return beyond the range limit or under the minimum distance, mostly none on structures
/// thinner than the stereo matcher resolves (wires, spurs, shoots; grass, a textured mass, is measured), and at depth
/// discontinuities either no return or a flying pixel between the two surfaces; a few random
/// dropouts. Millimetres, 0 = no measurement.
pub fn depth_measurement(frame: &render::Frame, width: usize, sunny: bool, rng: &mut ChaCha8Rng) -> Vec<u8> {
    let k = if sunny { 0.0075 } else { 0.005 };
    let depth = &frame.depth;
    let mut out = Vec::with_capacity(depth.len() * 2);
    for (i, &z) in depth.iter().enumerate() {
        let (u, v) = (i % width, i / width);
        let neighbour = |j: usize| depth.get(j).copied().unwrap_or(z);
        let neighbours = [if u > 0 { neighbour(i - 1) } else { z }, if u + 1 < width { neighbour(i + 1) } else { z }, if v > 0 { neighbour(i - width) } else { z }, neighbour(i + width)];
        // The farthest neighbour across a jump, if any (sky counts as far).
        let across = neighbours.iter().copied().filter(|&n| (n - z).abs() > 0.25).fold(None, |far: Option<f32>, n| Some(far.map_or(n, |f| f.max(n))));
        let mut z = z as f64;
        let dropped = !z.is_finite()
            || (frame.thin[i] && rng.gen_bool(0.8))
            || match across {
                Some(far) => {
                    let roll: f64 = rng.gen();
                    if roll < 0.4 {
                        true
                    } else {
                        if roll < 0.65 {
                            // A flying pixel: stereo matching mixes the two surfaces.
                            let far = if far.is_finite() { far as f64 } else { z + 3.0 };
                            z += (far - z) * rng.gen_range(0.15..0.85);
                        }
                        false
                    }
                }
                None => false,
            }
            || rng.gen_bool(0.01);
        let mm = if dropped || z > 10.0 || z < 0.28 {
            0
        } else {
            let noisy = z + k * z * z * rng.sample::<f64, _>(StandardNormal);
            (noisy * 1000.0).round().clamp(1.0, 65535.0) as u16
        };
        out.extend(mm.to_le_bytes());
    }
    out
}

#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error(transparent)]
    Io(#[from] crate::io::IoError),
    #[error(transparent)]
    Survey(#[from] layout::SurveyError),
    #[error("{path}: {source}")]
    Write { path: PathBuf, source: std::io::Error },
}

/// What a simulation writes — the recording (an `.mcap`, with `<stem>_gt.geojson` and
/// `<stem>_trajectory.tum` beside it) and/or training and tracking data — and how it reads a
/// surveyed layout.
#[derive(Default)]
pub struct SimOptions<'a> {
    pub recording: Option<PathBuf>,
    pub dataset: Option<&'a mut export::Dataset>,
    /// Called after each camera frame with (frames done, frames in all).
    pub progress: Option<&'a dyn Fn(u64, u64)>,
    /// Property names of the survey GeoJSON (`layout`).
    pub survey: PropertyNames,
}

/// What a simulation wrote.
#[derive(Clone, Debug, Serialize)]
pub struct SimReport {
    pub mcap: Option<PathBuf>,
    pub ground_truth: Option<PathBuf>,
    pub trajectory: Option<PathBuf>,
    pub duration_s: f64,
    pub camera_frames: u64,
    pub landmarks: usize,
    pub messages: std::collections::BTreeMap<String, u64>,
}

/// 10:00 UTC on the paper's campaign dates (2025).
fn start_time_ns(season: Season) -> u64 {
    let s: u64 = match season {
        Season::February => 1_739_354_400,
        Season::March => 1_742_464_800,
        Season::August => 1_755_165_600,
        Season::September => 1_757_584_800,
    };
    s * 1_000_000_000
}

fn transform<'a>(t0: u64, parent: &'a str, child: &'a str, translation: [f64; 3], rpy: [f64; 3]) -> msgs::TransformStamped<'a> {
    msgs::TransformStamped {
        header: msgs::Header { stamp: stamp(t0), frame_id: parent },
        child_frame_id: child,
        transform: msgs::Transform {
            translation: msgs::Vector3 { x: translation[0], y: translation[1], z: translation[2] },
            rotation: quaternion(&UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2])),
        },
    }
}

/// The recorder: the MCAP writer when a recording is wanted, and the count per topic.
struct Recorder {
    writer: Option<CampaignWriter>,
    counts: std::collections::BTreeMap<String, u64>,
}

impl Recorder {
    fn write<T: Serialize>(&mut self, topic: &str, kind: MessageKind, log_time: u64, message: &T) -> Result<(), SimError> {
        if let Some(w) = &mut self.writer {
            w.write(topic, kind, log_time, message)?;
            *self.counts.entry(topic.to_string()).or_default() += 1;
        }
        Ok(())
    }

    fn write_raw(&mut self, topic: &str, kind: MessageKind, log_time: u64, payload: &[u8]) -> Result<(), SimError> {
        if let Some(w) = &mut self.writer {
            w.write_raw(topic, kind, log_time, payload)?;
            *self.counts.entry(topic.to_string()).or_default() += 1;
        }
        Ok(())
    }
}

/// Simulates `spec` into `outputs`. The same spec gives byte-identical files.
pub fn simulate(spec: &CampaignSpec, mut outputs: SimOptions) -> Result<SimReport, SimError> {
    let layout = match &spec.layout {
        Some(path) => Layout::from_survey(path, &outputs.survey)?,
        None => spec.vineyard.generate(spec.seed),
    };
    let traverse = Traverse::plan(&layout, &spec.traverse, spec.seed);
    let scene = Scene::new(&layout, Dressing::of(spec.season), spec.seed);
    let duration = spec.duration.map_or(traverse.duration(), |d| d.min(traverse.duration()));
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed ^ 0x5e75_0125);
    let mut imu = Imu::new(&spec.imu, &mut rng);
    let mut gnss = Gnss::new(&spec.gnss, layout.datum);
    let t0 = start_time_ns(spec.season);
    let ns = |t: f64| t0 + (t * 1e9).round() as u64;
    let mut rec = Recorder { writer: outputs.recording.as_deref().map(CampaignWriter::create).transpose()?, counts: Default::default() };
    let class_of: std::collections::HashMap<u64, crate::landmarks::LandmarkClass> = layout.landmarks.iter().map(|l| (l.id, l.class)).collect();
    let mut sequence = outputs.dataset.as_ref().map(|d| d.sequence(&spec.name, spec.camera.width, spec.camera.height, spec.camera.fps));
    let total_frames = (duration * spec.camera.fps).floor() as u64 + 1;
    let mut frames = 0u64;
    // Frames in which each landmark shows ≥ MIN_AREA pixels: what a short campaign can be scored on.
    let mut frames_visible: std::collections::BTreeMap<u64, u64> = Default::default();

    let c = &spec.camera;
    let transforms = msgs::TfMessage {
        transforms: vec![
            transform(t0, "base_link", "camera_link", c.translation, c.rpy),
            transform(t0, "camera_link", campaign::OPTICAL_FRAME, [0.0; 3], [-FRAC_PI_2, 0.0, -FRAC_PI_2]),
            transform(t0, "base_link", sensors::GNSS_FRAME, spec.gnss.antenna, [0.0; 3]),
            transform(t0, "base_link", sensors::IMU_FRAME, [0.0; 3], [0.0; 3]),
        ],
    };
    rec.write("/tf_static", MessageKind::Tf, t0, &transforms)?;
    let intrinsics = c.intrinsics();
    let mount = c.optical_mount();

    let imu_dt = 1.0 / spec.imu.rate_hz;
    let (mut next_gnss, mut next_camera) = (0.0, 0.0);
    let mut trajectory = crate::io::tum::datum_line(&layout.datum);
    let steps = (duration / imu_dt).floor() as u64;
    for k in 0..=steps {
        let t = k as f64 * imu_dt;
        let state = traverse.state(t);
        let (imu_sample, mag) = imu.sample(&state, ns(t), &mut rng);
        // Log time: when the driver's message arrived, a little after its stamp.
        rec.write("/imu/data", MessageKind::Imu, ns(t) + 1_500_000, &imu_sample.to_msg(sensors::IMU_FRAME))?;
        rec.write("/imu/mag", MessageKind::MagneticField, ns(t) + 1_500_000, &mag.to_msg(sensors::IMU_FRAME))?;
        if t + 1e-9 >= next_gnss {
            let fix = gnss.sample(&state, ns(t), &mut rng);
            rec.write("/fix", MessageKind::NavSatFix, ns(t) + 40_000_000, &fix.to_msg(sensors::GNSS_FRAME))?;
            next_gnss += 1.0 / spec.gnss.rate_hz;
        }
        if t + 1e-9 >= next_camera {
            let info = msgs::CameraInfo {
                header: msgs::Header { stamp: stamp(ns(t)), frame_id: campaign::OPTICAL_FRAME },
                height: c.height,
                width: c.width,
                distortion_model: &intrinsics.distortion_model,
                d: intrinsics.distortion.clone(),
                k: [intrinsics.fx, 0.0, intrinsics.cx, 0.0, intrinsics.fy, intrinsics.cy, 0.0, 0.0, 1.0],
                r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                p: [intrinsics.fx, 0.0, intrinsics.cx, 0.0, 0.0, intrinsics.fy, intrinsics.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
                binning_x: 0,
                binning_y: 0,
                roi: msgs::RegionOfInterest::default(),
            };
            rec.write("/camera/color/camera_info", MessageKind::CameraInfo, ns(t) + 30_000_000, &info)?;
            let camera = Isometry3::from_parts(Translation3::from(state.position), state.orientation) * mount;
            // Without a recording only the frames the dataset keeps are worth rendering.
            let wanted = rec.writer.is_some() || outputs.dataset.as_ref().is_some_and(|d| d.keeps(frames));
            let frame = if wanted { Some(render(&scene, &camera, &intrinsics, 20.0)) } else { None };
            let image = |encoding: &'static str, step: u32, data: &[u8]| -> Vec<u8> {
                let header = msgs::Header { stamp: stamp(ns(t)), frame_id: campaign::OPTICAL_FRAME };
                let img = msgs::Image { header, height: c.height, width: c.width, encoding, is_bigendian: 0, step, data };
                crate::io::ros::wire::to_cdr(&img).expect("an image always serialises")
            };
            if let (Some(frame), true) = (&frame, rec.writer.is_some()) {
                let depth = depth_measurement(&frame, c.width as usize, spec.season.sunny(), &mut rng);
                let instances: Vec<u8> = frame.instance.iter().flat_map(|&id| (id.min(65535) as u16).to_le_bytes()).collect();
                for (topic, payload) in [
                    ("/camera/color/image_raw", image("rgb8", c.width * 3, frame.color.as_raw())),
                    ("/camera/aligned_depth_to_color/image_raw", image("16UC1", c.width * 2, &depth)),
                    ("/vinept/gt/instances", image("16UC1", c.width * 2, &instances)),
                ] {
                    rec.write_raw(topic, MessageKind::Image, ns(t) + 33_000_000, &payload)?;
                }
            }
            if let Some(frame) = &frame {
                let seen = export::instances(frame, c.width, &|id| class_of.get(&id).copied());
                for inst in seen.iter().filter(|i| i.area >= export::MIN_AREA) {
                    *frames_visible.entry(inst.id).or_default() += 1;
                }
                if let (Some(dataset), Some(seq)) = (outputs.dataset.as_deref_mut(), sequence.as_mut()) {
                    dataset.add(seq, frames, frame, &seen, |id| scene.silhouette_area(id, &camera, &intrinsics))?;
                }
            }
            frames += 1;
            if let Some(progress) = outputs.progress {
                progress(frames, total_frames);
            }
            let (p, q) = (state.position, state.orientation);
            trajectory += &format!("{:.6} {:.6} {:.6} {:.6} {:.9} {:.9} {:.9} {:.9}\n", ns(t) as f64 * 1e-9, p.x, p.y, p.z, q.i, q.j, q.k, q.w);
            next_camera += 1.0 / c.fps;
        }
    }
    let gt = to_geojson(&layout.ground_truth(), |p| {
        // Counted only when every frame was rendered (a recording), never from a dataset's subset.
        let mut extra = geojson::JsonObject::new();
        if rec.writer.is_some() {
            extra.insert(FRAMES_VISIBLE.into(), frames_visible.get(&p.id).copied().unwrap_or(0).into());
        }
        extra
    });
    let write = |path: PathBuf, text: &str| crate::output::write_atomic(&path, text.as_bytes()).map(|_| path.clone()).map_err(|source| SimError::Write { path, source });
    let (mut mcap, mut ground_truth, mut trajectory_file) = (None, None, None);
    if let (Some(writer), Some(out)) = (rec.writer.take(), &outputs.recording) {
        mcap = Some(writer.finish()?);
        let sidecar = |suffix: &str| {
            let stem = out.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "campaign".into());
            out.with_file_name(format!("{stem}{suffix}"))
        };
        ground_truth = Some(write(sidecar("_gt.geojson"), &gt)?);
        trajectory_file = Some(write(sidecar("_trajectory.tum"), &trajectory)?);
    }
    if let (Some(dataset), Some(seq)) = (outputs.dataset.as_deref_mut(), sequence) {
        dataset.finish_sequence(seq, &gt)?;
    }
    Ok(SimReport { mcap, ground_truth, trajectory: trajectory_file, duration_s: duration, camera_frames: frames, landmarks: layout.landmarks.len(), messages: rec.counts })
}
