//! The campaign simulator (`vinept simulate`): a vineyard, the rover's traverse through it and
//! its sensors, written as a ROS 2 MCAP with ground truth beside it.
//!
//! Topics: `/camera/color/image_raw` (rgb8), `/camera/aligned_depth_to_color/image_raw` (16UC1,
//! mm, D435-like noise), `/camera/color/camera_info`, `/imu/data`, `/imu/mag`, `/fix`,
//! `/tf_static`, and the ground-truth instance masks on `/vinept/gt/instances` (16UC1: landmark
//! id + 1 per pixel, 0 = background; classes in `<stem>_gt.geojson`).
//!
//! The recording says only what a real rover's would: the nominal calibration, the factory
//! intrinsics, stamps as its drivers make them, covariances as they report them. What really
//! was — drawn from the campaign's `[errors]` — goes to `<stem>_truth.json` beside it, with the
//! exact landmark positions (`<stem>_gt_exact.geojson`); `<stem>_gt.geojson` is the survey.

pub mod campaign;
pub mod depth;
pub mod errors;
pub mod export;
pub mod layout;
pub mod lens;
pub mod preview;
pub mod randomise;
pub mod render;
pub mod scene;
pub mod sensors;
pub mod synthetic;
pub mod terrain;
pub mod trajectory;

use std::f64::consts::FRAC_PI_2;
use std::path::PathBuf;

use nalgebra::{Point3, UnitQuaternion, Vector2, Vector3};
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
use render::render;
use scene::{Dressing, Scene};
use sensors::{Gnss, Imu, SampleInterval};
use trajectory::Traverse;

#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error(transparent)]
    Io(#[from] crate::io::IoError),
    #[error(transparent)]
    Survey(#[from] layout::SurveyError),
    #[error("{path}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{topic}: the message does not serialise: {message}")]
    Serialise {
        topic: &'static str,
        message: String,
    },
}

/// What a simulation writes — the recording (an `.mcap`, with `<stem>_gt.geojson`,
/// `<stem>_gt_exact.geojson`, `<stem>_truth.json` and `<stem>_trajectory.tum` beside it) and/or
/// training and tracking data — and how it reads a surveyed layout.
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
    pub exact_ground_truth: Option<PathBuf>,
    pub truth: Option<PathBuf>,
    pub trajectory: Option<PathBuf>,
    pub duration_s: f64,
    pub camera_frames: u64,
    pub landmarks: usize,
    pub messages: std::collections::BTreeMap<String, u64>,
    /// `[changes]` made: vines removed, posts moved, posts added (fewer than asked when fewer
    /// stand in the camera's view).
    pub changes_made: [usize; 3],
}

/// A campaign's world as it truly is: the vineyard (poles leant), the traverse, the dressed
/// scene, and what was drawn for the rover's sensors.
pub struct World {
    pub layout: Layout,
    pub traverse: Traverse,
    pub scene: Scene,
    pub drawn: errors::Drawn,
    /// What `[changes]` changed in the vineyard since its `vineyard_seed`'s campaign.
    pub changes: layout::ChangeLog,
}

impl World {
    pub fn new(spec: &CampaignSpec, survey: &PropertyNames) -> Result<World, SimError> {
        let mut layout = match &spec.layout {
            Some(path) => Layout::from_survey(path, survey)?,
            None => spec.vineyard.generate(spec.vineyard_seed()),
        };
        // Posts lean as the vineyard was built, whichever season is recorded.
        layout.lean_poles(
            spec.errors.layout.pole_lean_deg,
            &mut errors::stream(spec.vineyard_seed(), "layout"),
        );
        let traverse = Traverse::plan(&layout, &spec.traverse, &spec.errors.terrain, spec.seed);
        let drawn = errors::Drawn::draw(spec);
        let changes = if spec.changes.any() {
            // Where the camera looks during the recording, every half second: in front of it,
            // within its horizontal field of view and `within_m`.
            let until = spec
                .duration
                .map_or(traverse.duration(), |d| d.min(traverse.duration()));
            let cameras: Vec<Isometry3<f64>> = (0..=(until / 0.5) as u64)
                .map(|k| optical_frame(&traverse, &drawn.optical_mount, k as f64 * 0.5))
                .collect();
            let (within, half_fov) = (
                spec.changes.within_m,
                (spec.camera.hfov_deg / 2.0).to_radians(),
            );
            let in_view = |p: Vector2<f64>| {
                cameras.iter().any(|c| {
                    // The landmark's foot, at the camera's height: only the bearing matters.
                    let q =
                        c.inverse_transform_point(&Point3::new(p.x, p.y, c.translation.vector.z));
                    q.z > 0.0 && q.z <= within && q.x.atan2(q.z).abs() <= half_fov
                })
            };
            layout.change(
                &spec.changes,
                in_view,
                &mut errors::stream(spec.seed, "changes"),
            )
        } else {
            layout::ChangeLog::default()
        };
        layout.drape(traverse.terrain());
        let scene = Scene::new(
            &layout,
            Dressing::of(spec.season),
            traverse.terrain().clone(),
            spec.seed,
        );
        Ok(World {
            layout,
            traverse,
            scene,
            drawn,
            changes,
        })
    }

    /// The colour optical frame in ENU at traverse time `t`.
    pub fn camera(&self, t: f64) -> Isometry3<f64> {
        optical_frame(&self.traverse, &self.drawn.optical_mount, t)
    }

    pub fn depth_camera(&self, spec: &CampaignSpec) -> depth::DepthCamera {
        depth::DepthCamera::new(
            spec.season.sunny(),
            &spec.errors.depth,
            self.drawn.depth_scale_error,
            self.drawn.intrinsics.fx,
        )
    }
}

/// The colour optical frame in ENU at traverse time `t`, the camera mounted at `optical_mount`.
fn optical_frame(traverse: &Traverse, optical_mount: &Isometry3<f64>, t: f64) -> Isometry3<f64> {
    let state = traverse.state(t.clamp(0.0, traverse.duration()));
    Isometry3::from_parts(Translation3::from(state.position), state.orientation) * optical_mount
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

fn transform<'a>(
    t0: u64,
    parent: &'a str,
    child: &'a str,
    translation: [f64; 3],
    rpy: [f64; 3],
) -> msgs::TransformStamped<'a> {
    msgs::TransformStamped {
        header: msgs::Header {
            stamp: stamp(t0),
            frame_id: parent,
        },
        child_frame_id: child,
        transform: msgs::Transform {
            translation: msgs::Vector3 {
                x: translation[0],
                y: translation[1],
                z: translation[2],
            },
            rotation: quaternion(&UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2])),
        },
    }
}

/// The recorder: the MCAP writer when a recording is wanted, and the count per topic. Messages
/// are written in log-time order, as a recorder receives them: each waits in `pending` until the
/// simulation has passed its log time by more than any sensor's latency.
struct Recorder {
    writer: Option<CampaignWriter>,
    counts: std::collections::BTreeMap<String, u64>,
    pending: std::collections::BTreeMap<(u64, u64), (&'static str, MessageKind, Vec<u8>)>,
    sequence: u64,
}

/// How long a message may wait for ones logged before it, ns (above every latency drawn).
const REORDER_WINDOW: u64 = 500_000_000;
/// Where a ROS 2 diff_drive_controller publishes its odometry.
const WHEEL_ODOMETRY_TOPIC: &str = "/diff_drive_controller/odom";

impl Recorder {
    fn write<T: Serialize>(
        &mut self,
        topic: &'static str,
        kind: MessageKind,
        log_time: u64,
        message: &T,
    ) -> Result<(), SimError> {
        if self.writer.is_some() {
            let payload =
                crate::io::ros::wire::to_cdr(message).map_err(|e| SimError::Serialise {
                    topic,
                    message: e.to_string(),
                })?;
            self.write_raw(topic, kind, log_time, payload);
        }
        Ok(())
    }

    fn write_raw(
        &mut self,
        topic: &'static str,
        kind: MessageKind,
        log_time: u64,
        payload: Vec<u8>,
    ) {
        if self.writer.is_some() {
            self.pending
                .insert((log_time, self.sequence), (topic, kind, payload));
            self.sequence += 1;
        }
    }

    /// Writes what was logged before `now` less the window (`None`: everything).
    fn flush(&mut self, now: Option<u64>) -> Result<(), SimError> {
        let Some(w) = &mut self.writer else {
            return Ok(());
        };
        while let Some(entry) = self.pending.first_entry() {
            if now.is_some_and(|now| entry.key().0 + REORDER_WINDOW > now) {
                break;
            }
            let ((log_time, _), (topic, kind, payload)) = entry.remove_entry();
            w.write_raw(topic, kind, log_time, &payload)?;
            *self.counts.entry(topic.to_string()).or_default() += 1;
        }
        Ok(())
    }
}

/// The truth of one campaign (`<stem>_truth.json`): what the recording does not say.
#[derive(Serialize)]
struct Truth<'a> {
    campaign: &'a str,
    seed: u64,
    vineyard_seed: u64,
    errors: &'a errors::ErrorSpec,
    /// base_link → camera_link, as published and as it is.
    camera_mount_nominal: errors::Mount,
    camera_mount_true: errors::Mount,
    intrinsics_nominal: errors::Lens,
    intrinsics_true: errors::Lens,
    /// base_link → imu_link (roll, pitch, yaw, rad), published as zero.
    imu_rotation_true: [f64; 3],
    imu_accel_bias_initial: [f64; 3],
    imu_gyro_bias_initial: [f64; 3],
    magnetic_disturbance: &'a sensors::FieldDisturbance,
    antenna_nominal: [f64; 3],
    antenna_true: [f64; 3],
    /// What `[changes]` changed since the `vineyard_seed`'s campaign (ENU of the layout).
    changes: &'a layout::ChangeLog,
    gnss_receiver: sensors::Receiver,
    gnss_datum_offset_enu: [f64; 3],
    gnss_wrong_fixes: &'a [sensors::WrongFix],
    timing: &'a errors::Timing,
    depth_scale: f64,
    /// The wheels' true distance per distance their odometry reports, and the factor by which
    /// their yaw rate over-reads turns (skid steering).
    wheel_scale: f64,
    wheel_track_factor: f64,
    /// The ground's tilt (dz/dx, dz/dy in ENU) under its relief.
    ground_slope: [f64; 2],
    datum: crate::geo::Geodetic,
    /// Every landmark exactly: base and top in the local ENU frame of `datum`.
    landmarks: Vec<LandmarkTruth>,
    /// The places of the planting pattern without a vine (the gaps an inventory should find),
    /// in the same frame.
    missing_vines: Vec<MissingVineTruth>,
}

#[derive(Serialize)]
struct MissingVineTruth {
    row: u32,
    base_enu: [f64; 3],
}

#[derive(Serialize)]
struct LandmarkTruth {
    id: u64,
    class: &'static str,
    row: u32,
    base_enu: [f64; 3],
    top_enu: [f64; 3],
}

/// Simulates `spec` into `outputs`. The same spec gives byte-identical files.
pub fn simulate(spec: &CampaignSpec, mut outputs: SimOptions) -> Result<SimReport, SimError> {
    let world = World::new(spec, &outputs.survey)?;
    let (layout, scene, drawn) = (&world.layout, &world.scene, &world.drawn);
    let duration = spec.duration.map_or(world.traverse.duration(), |d| {
        d.min(world.traverse.duration())
    });
    let mut imu_noise = ChaCha8Rng::seed_from_u64(spec.seed ^ 0x5e75_0125);
    // Posts of steel or reinforced concrete bend the magnetometer's field.
    let posts = layout
        .landmarks
        .iter()
        .filter(|l| {
            l.class == crate::landmarks::LandmarkClass::Pole && l.material != layout::Material::Wood
        })
        .map(|l| l.base.xy())
        .collect();
    let mut imu = Imu::mounted(
        &spec.imu,
        drawn.imu_mount,
        drawn.field.clone(),
        posts,
        &mut imu_noise,
    );
    let (accel_bias, gyro_bias) = imu.biases();
    let mut wheels = sensors::Wheels::new(
        &spec.wheels,
        &spec.errors.wheels,
        drawn.wheel_scale,
        drawn.track_factor,
    );
    let mut gnss = Gnss::with_errors(
        &spec.gnss,
        layout.datum,
        drawn.antenna,
        &spec.errors.gnss,
        spec.season.foliage(),
        spec.seed,
    );
    let depth_camera = world.depth_camera(spec);
    // Every noise draws from a stream of its own, so that what one source draws (the depth
    // noise, a pixel at a time) never shifts another's realisation.
    let (mut jitter, mut depth_field, mut depth_noise) = (
        errors::stream(spec.seed, "jitter"),
        errors::stream(spec.seed, "depth_field"),
        errors::stream(spec.seed, "depth_noise"),
    );
    let mut gnss_noise = errors::stream(spec.seed, "gnss_noise");
    let mut wheel_noise = errors::stream(spec.seed, "wheel_noise");
    let timing = &drawn.timing;
    let t0 = start_time_ns(spec.season);
    // Signed: a depth frame captured just before the first colour frame is stamped before t0.
    let ns = |t: f64| (t0 as i64 + (t * 1e9).round() as i64) as u64;
    let mut rec = Recorder {
        writer: outputs
            .recording
            .as_deref()
            .map(CampaignWriter::create)
            .transpose()?,
        counts: Default::default(),
        pending: Default::default(),
        sequence: 0,
    };
    let class_of: std::collections::HashMap<u64, crate::landmarks::LandmarkClass> =
        layout.landmarks.iter().map(|l| (l.id, l.class)).collect();
    let mut sequence = outputs.dataset.as_ref().map(|d| {
        d.sequence(
            &spec.name,
            spec.camera.width,
            spec.camera.height,
            spec.camera.fps,
        )
    });
    let mut randomiser = outputs
        .dataset
        .as_ref()
        .map(|d| d.randomise())
        .filter(|&share| share > 0.0)
        .map(|share| randomise::Randomiser::new(spec.seed, share));
    let total_frames = (duration * spec.camera.fps).floor() as u64 + 1;
    let mut frames = 0u64;
    // Frames in which each landmark shows ≥ MIN_AREA pixels: what a short campaign can be scored on.
    let mut frames_visible: std::collections::BTreeMap<u64, u64> = Default::default();

    let c = &spec.camera;
    // The nominal calibration, as a user's URDF would give it.
    let transforms = msgs::TfMessage {
        transforms: vec![
            transform(t0, "base_link", "camera_link", c.translation, c.rpy),
            transform(
                t0,
                "camera_link",
                campaign::OPTICAL_FRAME,
                [0.0; 3],
                [-FRAC_PI_2, 0.0, -FRAC_PI_2],
            ),
            transform(
                t0,
                "base_link",
                sensors::GNSS_FRAME,
                spec.gnss.antenna,
                [0.0; 3],
            ),
            transform(t0, "base_link", sensors::IMU_FRAME, [0.0; 3], [0.0; 3]),
        ],
    };
    rec.write("/tf_static", MessageKind::Tf, t0, &transforms)?;
    // The factory intrinsics, published; the lens renders with the true ones.
    let published = c.intrinsics();
    let lens = &lens::Lens::new(&drawn.intrinsics);

    let imu_dt = 1.0 / spec.imu.rate_hz;
    let (mut next_gnss, mut next_camera, mut next_wheels) = (0.0, 0.0, 0.0);
    // The truth trajectory (base_link in the layout's ENU at every IMU step, dense enough for
    // evo's nearest-stamp association) and the first fix the recording holds: the mapper's
    // datum unless it is configured otherwise.
    let mut poses: Vec<(u64, Vector3<f64>, UnitQuaternion<f64>)> = Vec::new();
    let mut first_fix: Option<crate::geo::Geodetic> = None;
    let steps = (duration / imu_dt).floor() as u64;
    for k in 0..=steps {
        let t = k as f64 * imu_dt;
        let interval = SampleInterval::ending_at(t, imu_dt, |t| world.traverse.state(t));
        let (imu_sample, mag) = imu.sample(&interval, ns(t), &mut imu_noise);
        let state = interval.end;
        poses.push((ns(t), state.position, state.orientation));
        // Log time: when the driver's message arrived, a little after its stamp.
        rec.write(
            "/imu/data",
            MessageKind::Imu,
            ns(t) + 1_500_000,
            &imu_sample.to_msg(sensors::IMU_FRAME),
        )?;
        rec.write(
            "/imu/mag",
            MessageKind::MagneticField,
            ns(t) + 1_500_000,
            &mag.to_msg(sensors::IMU_FRAME),
        )?;
        if spec.wheels.rate_hz > 0.0 && t + 1e-9 >= next_wheels {
            let sample = wheels.sample(&state, ns(t), &mut wheel_noise);
            rec.write(
                WHEEL_ODOMETRY_TOPIC,
                MessageKind::Odometry,
                ns(t) + 1_000_000,
                &sample.to_msg(),
            )?;
            next_wheels += 1.0 / spec.wheels.rate_hz;
        }
        if spec.gnss.receiver != sensors::Receiver::Off && t + 1e-9 >= next_gnss {
            let stamp = ns(timing.gnss_stamp(t, &mut jitter));
            let fix = gnss.sample(&state, stamp, &mut gnss_noise);
            if fix.status != crate::io::sensors::FixStatus::NoFix {
                first_fix.get_or_insert(crate::geo::Geodetic {
                    lat: fix.latitude,
                    lon: fix.longitude,
                    alt: fix.altitude,
                });
            }
            rec.write(
                "/fix",
                MessageKind::NavSatFix,
                stamp + 40_000_000,
                &fix.to_msg(sensors::GNSS_FRAME),
            )?;
            next_gnss += 1.0 / spec.gnss.rate_hz;
        }
        if t + 1e-9 >= next_camera {
            let (color_stamp, depth_stamp) = (
                ns(timing.camera_stamp(t, &mut jitter)),
                ns(timing.camera_stamp(t + timing.depth_offset_s, &mut jitter)),
            );
            let info = msgs::CameraInfo {
                header: msgs::Header {
                    stamp: stamp(color_stamp),
                    frame_id: campaign::OPTICAL_FRAME,
                },
                height: c.height,
                width: c.width,
                distortion_model: &published.distortion_model,
                d: published.distortion.clone(),
                k: [
                    published.fx,
                    0.0,
                    published.cx,
                    0.0,
                    published.fy,
                    published.cy,
                    0.0,
                    0.0,
                    1.0,
                ],
                r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                p: [
                    published.fx,
                    0.0,
                    published.cx,
                    0.0,
                    0.0,
                    published.fy,
                    published.cy,
                    0.0,
                    0.0,
                    0.0,
                    1.0,
                    0.0,
                ],
                binning_x: 0,
                binning_y: 0,
                roi: msgs::RegionOfInterest::default(),
            };
            rec.write(
                "/camera/color/camera_info",
                MessageKind::CameraInfo,
                color_stamp + 30_000_000,
                &info,
            )?;
            let camera =
                Isometry3::from_parts(Translation3::from(state.position), state.orientation)
                    * drawn.optical_mount;
            let kept = outputs.dataset.as_ref().is_some_and(|d| d.keeps(frames));
            let variant = if kept {
                randomiser.as_mut().and_then(|r| r.draw(spec.season, c))
            } else {
                None
            };
            // Without a recording only the frames the dataset keeps in the campaign's look are
            // worth rendering.
            let wanted = rec.writer.is_some() || (kept && variant.is_none());
            let frame = if wanted {
                Some(render(scene, &camera, lens, 20.0))
            } else {
                None
            };
            let image = |at: u64, encoding: &'static str, step: u32, data: &[u8]| -> Vec<u8> {
                let header = msgs::Header {
                    stamp: stamp(at),
                    frame_id: campaign::OPTICAL_FRAME,
                };
                let img = msgs::Image {
                    header,
                    height: c.height,
                    width: c.width,
                    encoding,
                    is_bigendian: 0,
                    step,
                    data,
                };
                crate::io::ros::wire::to_cdr(&img).expect("an image always serialises")
            };
            if let (Some(frame), true) = (&frame, rec.writer.is_some()) {
                let depth = if timing.depth_offset_s == 0.0 {
                    depth_camera.measure(
                        &frame.depth,
                        &frame.thin,
                        c.width as usize,
                        &mut depth_noise,
                        &mut depth_field,
                    )
                } else {
                    let (moved, thin) = depth::capture_offset(
                        &frame.depth,
                        &frame.thin,
                        lens,
                        &camera,
                        &world.camera(t + timing.depth_offset_s),
                    );
                    depth_camera.measure(
                        &moved,
                        &thin,
                        c.width as usize,
                        &mut depth_noise,
                        &mut depth_field,
                    )
                };
                let instances: Vec<u8> = frame
                    .instance
                    .iter()
                    .flat_map(|&id| (id.min(65535) as u16).to_le_bytes())
                    .collect();
                for (topic, at, payload) in [
                    (
                        "/camera/color/image_raw",
                        color_stamp,
                        image(color_stamp, "rgb8", c.width * 3, frame.color.as_raw()),
                    ),
                    (
                        "/camera/aligned_depth_to_color/image_raw",
                        depth_stamp,
                        image(depth_stamp, "16UC1", c.width * 2, &depth),
                    ),
                    (
                        "/vinept/gt/instances",
                        color_stamp,
                        image(color_stamp, "16UC1", c.width * 2, &instances),
                    ),
                ] {
                    rec.write_raw(topic, MessageKind::Image, at + 33_000_000, payload);
                }
            }
            if let Some(frame) = &frame {
                let seen = export::instances(frame, c.width, &|id| class_of.get(&id).copied());
                for inst in seen.iter().filter(|i| i.area >= export::MIN_AREA) {
                    *frames_visible.entry(inst.id).or_default() += 1;
                }
                if let (Some(dataset), Some(seq), None) =
                    (outputs.dataset.as_deref_mut(), sequence.as_mut(), &variant)
                {
                    dataset.add(seq, frames, frame, &seen, |id| {
                        scene.silhouette_area(id, &camera, lens)
                    })?;
                }
            }
            if let (Some(dataset), Some(seq), Some(variant)) =
                (outputs.dataset.as_deref_mut(), sequence.as_ref(), variant)
            {
                let scene = Scene::new(
                    layout,
                    variant.dressing,
                    world.traverse.terrain().clone(),
                    spec.seed,
                );
                let camera =
                    Isometry3::from_parts(Translation3::from(state.position), state.orientation)
                        * variant.camera.optical_mount();
                let lens = lens::Lens::new(&crate::io::sensors::CameraIntrinsics {
                    distortion: variant.distortion.to_vec(),
                    ..variant.camera.intrinsics()
                });
                let mut frame = render::render_with(&scene, &camera, &lens, 20.0, &variant.palette);
                frame.color = variant
                    .effects
                    .apply(&frame.color)
                    .map_err(|e| SimError::Write {
                        path: PathBuf::from(&spec.name),
                        source: std::io::Error::other(e),
                    })?;
                let seen = export::instances(&frame, c.width, &|id| class_of.get(&id).copied());
                dataset.add_variant(seq, frames, &frame, &seen, |id| {
                    scene.silhouette_area(id, &camera, &lens)
                })?;
            }
            frames += 1;
            if let Some(progress) = outputs.progress {
                progress(frames, total_frames);
            }
            next_camera += 1.0 / c.fps;
        }
        rec.flush(Some(ns(t)))?;
    }
    rec.flush(None)?;
    // Counted only when every frame was rendered (a recording), never from a dataset's subset.
    let visible = |p: &crate::landmarks::MapPoint| {
        let mut extra = geojson::JsonObject::new();
        if rec.writer.is_some() {
            extra.insert(
                FRAMES_VISIBLE.into(),
                frames_visible.get(&p.id).copied().unwrap_or(0).into(),
            );
        }
        extra
    };
    let exact = to_geojson(&layout.ground_truth(), visible, Default::default());
    let surveyed = to_geojson(
        &layout.surveyed(
            &spec.errors.survey,
            &mut errors::stream(spec.seed, "survey"),
        ),
        visible,
        Default::default(),
    );
    let write = |path: PathBuf, text: &str| {
        crate::files::write_atomic(&path, text.as_bytes())
            .map(|_| path.clone())
            .map_err(|source| SimError::Write { path, source })
    };
    let mut report = SimReport {
        mcap: None,
        ground_truth: None,
        exact_ground_truth: None,
        truth: None,
        trajectory: None,
        duration_s: duration,
        camera_frames: frames,
        landmarks: layout.landmarks.len(),
        messages: Default::default(),
        changes_made: [
            world.changes.removed.len(),
            world.changes.moved.len(),
            world.changes.added.len(),
        ],
    };
    if let (Some(writer), Some(out)) = (rec.writer.take(), &outputs.recording) {
        report.mcap = Some(writer.finish()?);
        let sidecar = |suffix: &str| {
            let stem = out
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "campaign".into());
            out.with_file_name(format!("{stem}{suffix}"))
        };
        let rpy = |q: &nalgebra::UnitQuaternion<f64>| {
            let (r, p, y) = q.euler_angles();
            [r, p, y]
        };
        let truth = Truth {
            campaign: &spec.name,
            seed: spec.seed,
            vineyard_seed: spec.vineyard_seed(),
            errors: &spec.errors,
            camera_mount_nominal: errors::Mount {
                translation: c.translation,
                rpy: c.rpy,
            },
            camera_mount_true: errors::Mount::of(&drawn.camera_link),
            intrinsics_nominal: errors::Lens::of(&published),
            intrinsics_true: errors::Lens::of(&drawn.intrinsics),
            imu_rotation_true: rpy(&drawn.imu_mount),
            imu_accel_bias_initial: accel_bias.into(),
            imu_gyro_bias_initial: gyro_bias.into(),
            magnetic_disturbance: &drawn.field,
            antenna_nominal: spec.gnss.antenna,
            antenna_true: drawn.antenna.into(),
            changes: &world.changes,
            gnss_receiver: spec.gnss.receiver,
            gnss_datum_offset_enu: gnss.datum_offset().into(),
            gnss_wrong_fixes: gnss.wrong_fixes(),
            timing,
            depth_scale: 1.0 + drawn.depth_scale_error,
            wheel_scale: drawn.wheel_scale,
            wheel_track_factor: drawn.track_factor,
            ground_slope: world.traverse.terrain().slope().into(),
            datum: layout.datum.0,
            landmarks: layout
                .landmarks
                .iter()
                .map(|l| LandmarkTruth {
                    id: l.id,
                    class: l.class.name(),
                    row: l.row,
                    base_enu: l.base.into(),
                    top_enu: (l.base + l.axis * (l.height / l.axis.z)).into(),
                })
                .collect(),
            missing_vines: layout
                .missing_vines
                .iter()
                .map(|m| MissingVineTruth {
                    row: m.row,
                    base_enu: m.base.into(),
                })
                .collect(),
        };
        let mut json = serde_json::to_string_pretty(&truth).expect("the truth serialises");
        json.push('\n');
        report.ground_truth = Some(write(sidecar("_gt.geojson"), &surveyed)?);
        report.exact_ground_truth = Some(write(sidecar("_gt_exact.geojson"), &exact)?);
        report.truth = Some(write(sidecar("_truth.json"), &json)?);
        report.trajectory = Some(write(
            sidecar("_trajectory.tum"),
            &truth_trajectory(&layout.datum, first_fix, &poses),
        )?);
    }
    if let (Some(dataset), Some(seq)) = (outputs.dataset.as_deref_mut(), sequence) {
        dataset.finish_sequence(seq, &exact)?;
    }
    report.messages = rec.counts;
    Ok(report)
}

/// The truth trajectory as TUM in the ENU frame of the recording's first fix (the layout's own
/// datum when it has none): the frame `vinept map` puts its trajectory in by default, so that
/// `evo_ape tum` compares the two files as they are. Positions go through WGS84; orientations
/// turn by the fixed rotation between the two tangent frames.
fn truth_trajectory(
    layout: &crate::geo::Datum,
    first_fix: Option<crate::geo::Geodetic>,
    poses: &[(u64, Vector3<f64>, UnitQuaternion<f64>)],
) -> String {
    let datum = first_fix.map_or(*layout, crate::geo::Datum);
    let to_datum = |p: &Vector3<f64>| datum.to_enu(&layout.to_geodetic(p));
    // Each axis of the layout's frame, 100 m long, as seen in the datum's frame.
    let origin = to_datum(&Vector3::zeros());
    let axes = nalgebra::Matrix3::from_columns(
        &[0, 1, 2].map(|i| (to_datum(&(100.0 * Vector3::ith(i, 1.0))) - origin) / 100.0),
    );
    let turn = UnitQuaternion::from_matrix(&axes);
    let mut text = crate::io::tum::datum_line(&datum);
    for (stamp, p, q) in poses {
        let (p, q) = (to_datum(p), turn * q);
        text += &format!(
            "{:.6} {:.6} {:.6} {:.6} {:.9} {:.9} {:.9} {:.9}\n",
            *stamp as f64 * 1e-9,
            p.x,
            p.y,
            p.z,
            q.i,
            q.j,
            q.k,
            q.w
        );
    }
    text
}
