//! `vinept map` as a library call: read a campaign, run the perception front-end (or read its
//! observations), feed the back-end every sample in stamp order, and write the map. The stages
//! meet only here, through their plain data types.

use std::collections::BTreeMap;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;
use sha2::Digest;

use crate::config::Config;
use crate::files::write_atomic;
use crate::io::sensors::{CameraIntrinsics, GnssFix, ImuSample, MagneticSample, WheelSample};
use crate::io::stream::{sensor_events_of, FrameFilter, SensorEvent, StreamOptions, StreamTally};
use crate::io::transforms::{extrinsic, ExtrinsicSource, TransformTree};
use crate::io::{assign_roles, Campaign, IoError, Role, RoleError, Roles, Topic};
use crate::landmarks::MapPoint;
use crate::mapping::association::CameraModel;
use crate::mapping::localization::SensorMounts;
use crate::mapping::{map_traverse, MapResult, MappingError, TraverseInputs};
use crate::output::map_files::{write_map_outputs, OutputError};
use crate::output::plot::{map_view, plot_map};
use crate::output::set::RUN_REPORT;
use crate::perception::frame_selection::{select_frames, SelectionOptions};
use crate::perception::observations::Observation;
use crate::perception::observations::{self, ObservationsError};
use crate::perception::stage::{
    camera_rate_from_stamps, FrameResult, PerceptionStage, PerceptionTally, Schedule, StageOptions,
};
use crate::perception::PerceptionError;

#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error(transparent)]
    Io(#[from] IoError),
    #[error("{path}")]
    Roles { path: PathBuf, source: RoleError },
    #[error("{path}: {message}")]
    Input { path: PathBuf, message: String },
    #[error("{path}: perception")]
    Perception {
        path: PathBuf,
        source: PerceptionError,
    },
    #[error(transparent)]
    Observations(#[from] ObservationsError),
    #[error("{path}: mapping")]
    Mapping { path: PathBuf, source: MappingError },
}

/// Where the observations come from.
#[derive(Clone, Debug, PartialEq)]
pub enum Front {
    /// Run the perception stage with this YOLO-seg ONNX model through this onnxruntime library.
    Model { model: PathBuf, library: PathBuf },
    /// Read a previous run's `observations.csv`.
    Observations(PathBuf),
    /// No landmarks: the trajectory alone.
    TrajectoryOnly,
}

/// Whether the back-end needs the campaign's GNSS fixes: mapping starts at one and takes its
/// datum from it; a localisation against a map without GNSS does not.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GnssNeed {
    Required,
    NotUsed,
}

/// Progress of the long phases: (phase, done, total); total 0 when unknown.
pub type Progress<'a> = &'a (dyn Fn(&'static str, u64, u64) + Sync);

/// The sensor samples the back-end needs, in the order read.
#[derive(Default)]
struct Sensors {
    imu: Vec<ImuSample>,
    gnss: Vec<GnssFix>,
    magnetic: Vec<MagneticSample>,
    wheels: Vec<WheelSample>,
    intrinsics: Option<CameraIntrinsics>,
    transforms: TransformTree,
    /// The colour frames' header stamps, when the frames are to be selected by motion.
    color_stamps: Vec<u64>,
}

/// Everything `vinept map` reports besides the map.
#[derive(Clone, Debug, Serialize)]
pub struct RunReport {
    /// The vinept that made the run.
    pub vinept_version: &'static str,
    pub campaign: String,
    pub topics: BTreeMap<String, String>,
    pub front_end: String,
    /// SHA-256 of the model file, when the front-end ran one.
    pub model_sha256: Option<String>,
    pub extrinsics: BTreeMap<String, ExtrinsicSource>,
    /// Every message of every topic, by what became of it.
    pub messages: BTreeMap<String, TopicAccount>,
    /// The sensor pass over the campaign (IMU, GNSS, magnetometer, wheel odometry, intrinsics,
    /// static tf).
    pub sensor_stream: StreamTally,
    pub perception: Option<PerceptionTally>,
    /// Sensor time covered by the campaign's IMU, s.
    pub traverse_s: f64,
    pub timings_s: BTreeMap<String, f64>,
    /// Traverse time over wall time of the whole run.
    pub real_time_factor: f64,
    /// What was skipped, repaired or assumed, one line each with a count and the first example.
    pub warnings: Vec<String>,
}

/// What became of one topic's messages.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TopicAccount {
    pub schema: String,
    /// The role vinept gave the topic, if any.
    pub role: Option<String>,
    /// Messages the storage holds (None where it does not say without reading them).
    pub messages: Option<u64>,
    /// Each message once: `used`, `repeated` (the same camera info again), `skipped: <reason>`,
    /// or `not read: <why>`.
    pub accounted: BTreeMap<String, u64>,
    /// Messages the storage holds beyond those accounted for; 0 when every one is.
    pub unaccounted: u64,
}

/// Every topic's messages accounted for from the two passes' tallies: the sensor pass for the
/// sensors, the perception pass (None when the observations came from a file, or there were
/// none) for colour and depth.
fn account_messages(
    topics: &[Topic],
    roles: &Roles,
    sensors: &StreamTally,
    perception: Option<&PerceptionTally>,
) -> BTreeMap<String, TopicAccount> {
    let role_of: BTreeMap<&str, Role> = roles.iter().map(|(r, t)| (t.as_str(), *r)).collect();
    topics
        .iter()
        .map(|t| {
            let role = role_of.get(t.channel.topic.as_str()).copied();
            let mut accounted = BTreeMap::new();
            let mut add = |key: String, n: u64| {
                if n > 0 {
                    *accounted.entry(key).or_default() += n;
                }
            };
            // A message its role's reader refused: `undecodable_imu`, `invalid_gnss`, … (a refused
            // static transform is one transform of a message that was used, so it is not one).
            let skipped_of = |skipped: &BTreeMap<String, u64>, role: Role, add: &mut dyn FnMut(String, u64)| {
                let kinds: &[&str] = if role == Role::StaticTf { &["undecodable"] } else { &["undecodable", "invalid"] };
                for reason in kinds.iter().map(|kind| format!("{kind}_{}", role.key())) {
                    add(format!("skipped: {reason}"), skipped.get(&reason).copied().unwrap_or(0));
                }
            };
            match role {
                None => add("not read: no role".into(), t.message_count.unwrap_or(0)),
                Some(Role::Color | Role::Depth) => match perception {
                    Some(p) => {
                        let r = role.expect("matched");
                        add("used".into(), p.frames_processed);
                        add("not perceived: the camera moved too little (frames.selection)".into(), p.frames_not_selected);
                        let unpaired = if r == Role::Color { "color_without_depth" } else { "depth_without_color" };
                        // A pair refused for its sizes is one colour and one depth message.
                        for reason in [unpaired, "depth_size_differs_from_color", "color_size_differs_from_camera_info"] {
                            add(format!("skipped: {reason}"), p.frames_skipped.get(reason).copied().unwrap_or(0));
                        }
                        skipped_of(&p.frames_skipped, r, &mut add);
                    }
                    None => add("not read: no perception (observations from a file, or the trajectory only)".into(), t.message_count.unwrap_or(0)),
                },
                Some(r) => {
                    let kind = match r {
                        Role::Imu => "imu",
                        Role::Gnss => "gnss",
                        Role::Magnetometer => "magnetic",
                        Role::WheelOdometry => "wheel",
                        Role::CameraInfo => "intrinsics",
                        _ => "static_transforms",
                    };
                    add("used".into(), sensors.events.get(kind).copied().unwrap_or(0));
                    add("repeated".into(), sensors.repeated.get(r.key()).copied().unwrap_or(0));
                    skipped_of(&sensors.skipped, r, &mut add);
                }
            }
            let total: u64 = accounted.values().sum();
            let unaccounted = t.message_count.map_or(0, |n| n.saturating_sub(total));
            (t.channel.topic.clone(), TopicAccount { schema: t.channel.schema.clone(), role: role.map(|r| r.key().to_string()), messages: t.message_count, accounted, unaccounted })
        })
        .collect()
}

/// What a map run made.
pub struct MapRun {
    pub result: MapResult,
    pub report: RunReport,
    /// The front-end's observations in stamp order.
    pub observations: Vec<Observation>,
}

fn input_error(path: &Path, message: impl Into<String>) -> PipelineError {
    PipelineError::Input {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// Reads the IMU, GNSS, magnetometer, wheel odometry, intrinsics and static transforms (no images decoded),
/// and with `color_stamps` the colour frames' header stamps.
fn read_sensors(
    campaign: &mut Campaign,
    roles: &Roles,
    options: &StreamOptions,
    color_stamps: bool,
) -> Result<(Sensors, StreamTally), IoError> {
    let wanted: Roles = roles
        .iter()
        .filter(|(r, _)| {
            !matches!(r, Role::Color | Role::Depth) || (color_stamps && **r == Role::Color)
        })
        .map(|(r, t)| (*r, t.clone()))
        .collect();
    let mut sensors = Sensors::default();
    let tally = sensor_events_of(
        campaign,
        &wanted,
        options,
        FrameFilter::StampsOnly,
        |event| {
            match event {
                SensorEvent::Imu(s) => sensors.imu.push(s),
                SensorEvent::Gnss(f) => sensors.gnss.push(f),
                SensorEvent::Magnetic(m) => sensors.magnetic.push(m),
                SensorEvent::Wheel(w) => sensors.wheels.push(w),
                SensorEvent::Intrinsics(k) => {
                    sensors.intrinsics.get_or_insert(k);
                }
                SensorEvent::StaticTransforms(t) => sensors.transforms.extend(t),
                SensorEvent::ColorStamp(t) => sensors.color_stamps.push(t),
                SensorEvent::Frame(_) => {}
            }
            ControlFlow::Continue(())
        },
    )?;
    Ok((sensors, tally))
}

/// The roles the perception stage reads.
const CAMERA_ROLES: [Role; 3] = [Role::Color, Role::Depth, Role::CameraInfo];

/// A campaign's topics for the perception stage (colour, depth, camera info) and its number of
/// colour frames (0 when the storage does not say).
pub struct CameraTopics {
    pub roles: Roles,
    pub frames: u64,
}

/// The camera topics of the campaign at `path`; `overrides` choose topics for roles. An error
/// names a role without a topic.
pub fn camera_topics(
    config: &Config,
    path: &Path,
    overrides: &BTreeMap<Role, String>,
) -> Result<CameraTopics, PipelineError> {
    let campaign = Campaign::open_with(path, &config.input.read_limits())?;
    let topics = campaign.topics();
    let roles = assign_roles(&topics, overrides).map_err(|source| PipelineError::Roles {
        path: path.to_path_buf(),
        source,
    })?;
    for role in CAMERA_ROLES {
        if !roles.contains_key(&role) {
            let names: Vec<&str> = topics.iter().map(|t| t.channel.topic.as_str()).collect();
            return Err(input_error(
                path,
                format!(
                    "no {role} topic (topics: {}); choose one with `--topic {}=NAME`",
                    names.join(", "),
                    role.key()
                ),
            ));
        }
    }
    Ok(camera_topics_of(&roles, &topics))
}

fn camera_topics_of(roles: &Roles, topics: &[Topic]) -> CameraTopics {
    let frames = topics
        .iter()
        .find(|t| Some(&t.channel.topic) == roles.get(&Role::Color))
        .and_then(|t| t.message_count)
        .unwrap_or(0);
    CameraTopics {
        roles: roles
            .iter()
            .filter(|(r, _)| CAMERA_ROLES.contains(r))
            .map(|(r, t)| (*r, t.clone()))
            .collect(),
        frames,
    }
}

/// Runs `stage` over the campaign's RGB-D frames that `frames` says, handing each frame's
/// result to `on_frame` in frame order (`Break` stops the run); returns the stage's tally with
/// the reader's counts.
pub fn run_perception(
    config: &Config,
    path: &Path,
    camera: &CameraTopics,
    frames: FrameFilter<'_>,
    mut stage: PerceptionStage,
    on_frame: impl FnMut(FrameResult) -> ControlFlow<()>,
) -> Result<PerceptionTally, PipelineError> {
    let perception_error = |source| PipelineError::Perception {
        path: path.to_path_buf(),
        source,
    };
    let mut campaign = Campaign::open_with(path, &config.input.read_limits())?;
    let stream_options = config.input.stream();
    let stream = stage
        .run(
            Schedule::Pipelined,
            |emit| sensor_events_of(&mut campaign, &camera.roles, &stream_options, frames, emit),
            on_frame,
        )
        .map_err(perception_error)??;
    let mut tally = stage.into_tally();
    tally.absorb_stream(&stream);
    Ok(tally)
}

/// Maps one campaign. `overrides` choose topics for roles.
pub fn map_campaign(
    config: &Config,
    path: &Path,
    overrides: &BTreeMap<Role, String>,
    front: &Front,
    progress: Progress,
) -> Result<MapRun, PipelineError> {
    let perceived =
        perceive_campaign(config, path, overrides, front, GnssNeed::Required, progress)?;
    map_perceived(config, perceived, progress)
}

/// A campaign read and perceived: what the back-end takes.
pub struct Perceived {
    path: PathBuf,
    started: Instant,
    timings: BTreeMap<String, f64>,
    roles: Roles,
    needs_camera: bool,
    sensors: Sensors,
    sensor_stream: StreamTally,
    perception: Option<PerceptionTally>,
    front_end: String,
    model_sha256: Option<String>,
    topics: Vec<Topic>,
    /// The front-end's observations in stamp order.
    pub observations: Vec<Observation>,
}

/// The front half of [`map_campaign`]: the sensors read and checked, the observations made
/// (or read). A caller can keep the costly observations before the back-end runs.
pub fn perceive_campaign(
    config: &Config,
    path: &Path,
    overrides: &BTreeMap<Role, String>,
    front: &Front,
    gnss: GnssNeed,
    progress: Progress,
) -> Result<Perceived, PipelineError> {
    let started = Instant::now();
    let mut timings = BTreeMap::new();
    let mut campaign = Campaign::open_with(path, &config.input.read_limits())?;
    let topics = campaign.topics();
    let roles = assign_roles(&topics, overrides).map_err(|source| PipelineError::Roles {
        path: path.to_path_buf(),
        source,
    })?;
    let names = || {
        topics
            .iter()
            .map(|t| t.channel.topic.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    };
    let required: &[Role] = match gnss {
        GnssNeed::Required => &[Role::Imu, Role::Gnss],
        GnssNeed::NotUsed => &[Role::Imu],
    };
    for &role in required {
        if !roles.contains_key(&role) {
            let without = match role {
                Role::Gnss => "; a campaign recorded without GNSS is localised against a prior map: `vinept localize --map MAP --gnss off --start E,N,YAW`",
                _ => "",
            };
            return Err(input_error(
                path,
                format!(
                    "no {role} topic (topics: {}); choose one with `--topic {}=NAME`{without}",
                    names(),
                    role.key()
                ),
            ));
        }
    }
    let needs_camera = !matches!(front, Front::TrajectoryOnly);
    if needs_camera {
        let wanted: &[Role] = if matches!(front, Front::Model { .. }) {
            &[Role::Color, Role::Depth, Role::CameraInfo]
        } else {
            &[Role::CameraInfo]
        };
        for role in wanted {
            if !roles.contains_key(role) {
                return Err(input_error(path, format!("no {role} topic (topics: {}); choose one with `--topic {}=NAME`, or map with --trajectory-only", names(), role.key())));
            }
        }
    }
    let stream_options = config.input.stream();

    progress("sensors", 0, 0);
    let t = Instant::now();
    let selection_options =
        SelectionOptions::of(&config.frames).filter(|_| matches!(front, Front::Model { .. }));
    let (sensors, sensor_stream) = read_sensors(
        &mut campaign,
        &roles,
        &stream_options,
        selection_options.is_some(),
    )?;
    timings.insert("read_sensors".to_string(), t.elapsed().as_secs_f64());
    // Without any of these there is nothing to estimate: fail with what was wrong.
    let none_usable = |role: Role, stream: &StreamTally| {
        let topic = &roles[&role];
        let problems = crate::io::stream::problems(
            &stream.skipped,
            &stream.repaired,
            &stream.first_problems,
            |key| key.ends_with(role.key()),
        );
        input_error(
            path,
            format!(
                "{topic}: no usable {role} message{}",
                if problems.is_empty() {
                    String::new()
                } else {
                    format!(" ({})", problems.join("; "))
                }
            ),
        )
    };
    if sensors.imu.is_empty() {
        return Err(none_usable(Role::Imu, &sensor_stream));
    }
    if sensors.gnss.is_empty() && gnss == GnssNeed::Required {
        return Err(none_usable(Role::Gnss, &sensor_stream));
    }

    if needs_camera && sensors.intrinsics.is_none() {
        return Err(none_usable(Role::CameraInfo, &sensor_stream));
    }

    let t = Instant::now();
    let camera = camera_topics_of(&roles, &topics);
    let (observations, perception, front_end, model_sha256) = match front {
        Front::Model { model, library } => {
            // Selecting frames, the tracker's frame rate comes from every colour stamp, not
            // from the first frames perceived.
            let selection = selection_options.map(|options| {
                select_frames(&sensors.color_stamps, &sensors.imu, &sensors.gnss, &options)
            });
            let camera_rate = selection.as_ref().and_then(|_| {
                let mut stamps = sensors.color_stamps.clone();
                stamps.sort_unstable();
                camera_rate_from_stamps(&stamps)
            });
            let stage = PerceptionStage::with_options(
                config,
                model,
                library,
                StageOptions {
                    camera_rate,
                    ..Default::default()
                },
            )
            .map_err(|source| PipelineError::Perception {
                path: path.to_path_buf(),
                source,
            })?;
            let frames = selection
                .as_ref()
                .map_or(FrameFilter::All, |s| FrameFilter::Selected(&s.stamps));
            let total = selection.as_ref().map_or(camera.frames, |s| s.perceived);
            let mut o = Vec::new();
            let mut tally = run_perception(config, path, &camera, frames, stage, |result| {
                progress("perception", result.frame + 1, total);
                o.extend(result.observations);
                ControlFlow::Continue(())
            })?;
            tally.frame_selection = selection;
            if let Some(why) = tally.no_frames() {
                return Err(input_error(
                    path,
                    format!("{} and {}: {why}", roles[&Role::Color], roles[&Role::Depth]),
                ));
            }
            let bytes = std::fs::read(model).map_err(|e| {
                input_error(path, format!("reading the model {}: {e}", model.display()))
            })?;
            (
                o,
                Some(tally),
                format!("model {}", model.display()),
                Some(format!("{:x}", sha2::Sha256::digest(bytes))),
            )
        }
        Front::Observations(file) => (
            observations::read_csv(file)?,
            None,
            format!("observations {}", file.display()),
            None,
        ),
        Front::TrajectoryOnly => (Vec::new(), None, "none (trajectory only)".to_string(), None),
    };
    timings.insert("perception".to_string(), t.elapsed().as_secs_f64());
    Ok(Perceived {
        path: path.to_path_buf(),
        started,
        timings,
        roles,
        needs_camera,
        sensors,
        sensor_stream,
        perception,
        front_end,
        model_sha256,
        topics,
        observations,
    })
}

/// The back half of [`map_campaign`]: localization and mapping from what was perceived.
pub fn map_perceived(
    config: &Config,
    perceived: Perceived,
    progress: Progress,
) -> Result<MapRun, PipelineError> {
    let (result, report, observations) = run_back_end(
        config,
        perceived,
        progress,
        |mounts, camera, inputs, progress| map_traverse(config, mounts, camera, inputs, progress),
        |result| result,
    )?;
    Ok(MapRun {
        result,
        report,
        observations,
    })
}

/// A back-end over what was perceived: the sensors' mounts found, `back_end` run on them and
/// on the traverse's inputs, and the run report made (with the warnings of the input, the
/// perception and the back-end's `result_of` its outcome).
pub(crate) fn run_back_end<R>(
    config: &Config,
    perceived: Perceived,
    progress: Progress,
    back_end: impl FnOnce(
        SensorMounts,
        CameraModel,
        TraverseInputs,
        &mut dyn FnMut(u64, u64),
    ) -> Result<R, MappingError>,
    result_of: impl Fn(&R) -> &MapResult,
) -> Result<(R, RunReport, Vec<Observation>), PipelineError> {
    let Perceived {
        path,
        started,
        mut timings,
        roles,
        needs_camera,
        sensors,
        sensor_stream,
        perception,
        front_end,
        model_sha256,
        topics,
        observations,
    } = perceived;
    let path = path.as_path();

    // The sensors' mounts on base_link.
    let base = config.input.base_frame.as_str();
    let tree = &sensors.transforms;
    let mut extrinsics = BTreeMap::new();
    let imu_frame = sensors.imu[0].frame_id.as_str();
    let (imu, source) = extrinsic(tree, base, imu_frame, [0.0; 3], [0.0; 3]);
    extrinsics.insert("imu".to_string(), source);
    let gnss_frame = sensors.gnss.first().map_or("", |f| f.frame_id.as_str());
    let (antenna, source) = extrinsic(
        tree,
        base,
        gnss_frame,
        config.localization.gnss_antenna,
        [0.0; 3],
    );
    extrinsics.insert("gnss_antenna".to_string(), source);
    // perceive_campaign made sure a camera that is needed has its intrinsics.
    let intrinsics = sensors.intrinsics.clone().unwrap_or(CameraIntrinsics {
        width: 1,
        height: 1,
        fx: 1.0,
        fy: 1.0,
        cx: 0.0,
        cy: 0.0,
        distortion_model: String::new(),
        distortion: Vec::new(),
        frame_id: String::new(),
    });
    let (camera, source) = extrinsic(
        tree,
        base,
        &intrinsics.frame_id,
        config.input.camera_translation,
        config.input.camera_rotation_rpy,
    );
    extrinsics.insert("camera".to_string(), source);
    let mounts = SensorMounts {
        imu,
        gnss_antenna: antenna.translation.vector,
    };
    let mut warnings: Vec<String> = sensor_stream
        .problems()
        .into_iter()
        .chain(perception.iter().flat_map(|p| p.problems()))
        .collect();
    warnings.extend(
        sensor_stream
            .warnings
            .iter()
            .chain(perception.iter().flat_map(|p| &p.warnings))
            .cloned(),
    );
    let assumed = [
        ("imu", imu_frame, "taken as the identity"),
        (
            "gnss_antenna",
            gnss_frame,
            "taken from localization.gnss_antenna",
        ),
        (
            "camera",
            intrinsics.frame_id.as_str(),
            "taken from input.camera_translation and input.camera_rotation_rpy",
        ),
    ];
    for (mount, frame, instead) in assumed {
        if extrinsics.get(mount) == Some(&ExtrinsicSource::Config)
            && frame != base
            && (mount != "camera" || needs_camera)
        {
            let source = roles
                .get(&Role::StaticTf)
                .map_or("the recording (no /tf_static topic)", String::as_str);
            warnings.push(format!("no static transform {base} → {frame:?} in {source}: the {mount} mount is {instead}"));
        }
    }

    let t = Instant::now();
    let inputs = TraverseInputs {
        imu: &sensors.imu,
        gnss: &sensors.gnss,
        magnetic: &sensors.magnetic,
        wheels: &sensors.wheels,
        observations: &observations,
    };
    let outcome = back_end(
        mounts,
        CameraModel {
            mount: camera,
            intrinsics,
        },
        inputs,
        &mut |done, total| progress("mapping", done, total),
    )
    .map_err(|source| PipelineError::Mapping {
        path: path.to_path_buf(),
        source,
    })?;
    timings.insert("backend".to_string(), t.elapsed().as_secs_f64());
    let result = result_of(&outcome);
    warnings.extend(result.report.localization.warnings(config));
    warnings.extend(result.report.calibration.warnings());
    let wall = started.elapsed().as_secs_f64();
    timings.insert("total".to_string(), wall);

    let traverse_s = match (sensors.imu.first(), sensors.imu.last()) {
        (Some(a), Some(b)) => b.stamp.saturating_sub(a.stamp) as f64 * 1e-9,
        _ => 0.0,
    };
    let messages = account_messages(&topics, &roles, &sensor_stream, perception.as_ref());
    for (topic, a) in messages.iter().filter(|(_, a)| a.unaccounted > 0) {
        warnings.push(format!(
            "{topic}: {} of {} messages not accounted for by the reader's tallies",
            a.unaccounted,
            a.messages.unwrap_or(0)
        ));
    }
    let report = RunReport {
        vinept_version: env!("CARGO_PKG_VERSION"),
        campaign: path.display().to_string(),
        topics: roles
            .iter()
            .map(|(r, t)| (r.key().to_string(), t.clone()))
            .collect(),
        front_end,
        model_sha256,
        messages,
        extrinsics,
        sensor_stream,
        perception,
        traverse_s,
        timings_s: timings,
        real_time_factor: if wall > 0.0 { traverse_s / wall } else { 0.0 },
        warnings,
    };
    Ok((outcome, report, observations))
}

/// The file every map run writes into `dir`: the map files, `map.png` (with `ground_truth`
/// drawn when given, and the configured inset) and `run_report.json` (the run, the mapping
/// report, the datum and the effective configuration). Returns the paths written.
pub fn write_run(
    dir: &Path,
    run: &MapRun,
    ground_truth: Option<&[MapPoint]>,
    title: &str,
    config: &Config,
) -> Result<Vec<PathBuf>, OutputError> {
    let mut files = write_map_outputs(dir, &run.result)?;
    let picture = dir.join("map.png");
    plot_map(
        &picture,
        &map_view(&run.result, ground_truth, title).with_inset(config.plot.inset()),
    )?;
    files.push(picture);
    let report_path = dir.join(RUN_REPORT);
    let report = serde_json::json!({"run": run.report, "mapping": run.result.report, "datum": run.result.datum, "config": config});
    let text = serde_json::to_string_pretty(&report).map_err(|e| OutputError::Encode {
        path: report_path.clone(),
        message: e.to_string(),
    })?;
    write_atomic(&report_path, text.as_bytes()).map_err(|source| OutputError::Io {
        path: report_path.clone(),
        source,
    })?;
    files.push(report_path);
    Ok(files)
}
