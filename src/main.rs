//! The `vinept` command line: parses arguments into a validated configuration, then hands over
//! to the library. Subcommands arrive with the pipeline stages.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use vinept::config::Config;
use vinept::environment;
use vinept::io::inspect::{inspect, InspectOptions};
use vinept::io::{Campaign, Role};
use vinept::sim::campaign::Season;

#[derive(Parser)]
#[command(name = "vinept", version, about = "Georeferenced maps of vine trunks and support poles from vineyard robot campaigns")]
struct Cli {
    /// Configuration file laid over the built-in defaults (see cli.toml in the repository).
    #[arg(long, global = true, value_name = "FILE")]
    config: Option<PathBuf>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Show what a campaign holds: format, duration, per topic the type, count, rate, largest
    /// gap and the role vinept gives it, and warnings for the pipeline.
    Inspect {
        /// An .mcap file, a ROS1 .bag, or a rosbag2 directory (or one of its .db3 files).
        campaign: PathBuf,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
        /// Choose a topic for a role, e.g. `--topic gnss=/gps/fix` (roles: color, depth,
        /// camera_info, imu, gnss, magnetometer, static_tf). Overrides [topics] of the config.
        #[arg(long = "topic", value_name = "ROLE=NAME", value_parser = parse_topic)]
        topics: Vec<(Role, String)>,
    },
    /// Simulate campaigns: each a ROS 2 MCAP (RGB-D, IMU/AHRS, magnetometer, RTK-GPS, static
    /// transforms, ground-truth instance masks) beside its ground truth (`<name>_gt.geojson`,
    /// `<name>_trajectory.tum`); optionally a YOLO-seg dataset and MOTChallenge ground truth.
    Simulate {
        /// Campaign files (see campaigns/); none: the built-in default campaign.
        campaigns: Vec<PathBuf>,
        /// The MCAP to write for one campaign, or the folder for several (default:
        /// campaigns/generated/<name>.mcap).
        #[arg(long, value_name = "PATH")]
        out: Option<PathBuf>,
        /// Override the campaigns' seed.
        #[arg(long)]
        seed: Option<u64>,
        /// Simulate a surveyed vineyard instead: a GeoJSON of WGS84 points with a class and a row
        /// property (names in [ground_truth] of the config); the traverse follows its inter-rows.
        #[arg(long, value_name = "GEOJSON")]
        layout: Option<PathBuf>,
        /// Override the campaigns' season.
        #[arg(long, value_enum)]
        season: Option<Season>,
        /// Write an ultralytics YOLO-seg dataset (images, polygon labels, data.yaml; train/val/test
        /// split) and MOTChallenge tracking ground truth of all the campaigns into DIR.
        #[arg(long, value_name = "DIR")]
        export_yolo: Option<PathBuf>,
        /// With --export-yolo: one training image every N camera frames.
        #[arg(long, value_name = "N", default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..))]
        every: u64,
        /// With --export-yolo: write only the dataset, no recording.
        #[arg(long, requires = "export_yolo")]
        no_recording: bool,
    },
    /// Render what the camera of each campaign sees at one moment of its traverse — colour,
    /// measured depth and ground-truth masks, a row per campaign — into one PNG contact sheet.
    Preview {
        /// Campaign files; none: the built-in default campaign.
        campaigns: Vec<PathBuf>,
        /// Seconds into the traverse.
        #[arg(long, default_value_t = 30.0)]
        at: f64,
        /// The PNG to write.
        #[arg(long, value_name = "FILE", default_value = "preview.png")]
        out: PathBuf,
    },
    /// Run the perception stage over a campaign: per RGB-D frame the trunks and poles the model
    /// segments, tracked with BoT-SORT, each with a 3-D reference point in the camera frame.
    /// Writes DIR/observations.csv and DIR/perception_report.json.
    Perceive {
        /// An .mcap file, a ROS1 .bag, or a rosbag2 directory.
        campaign: PathBuf,
        /// The YOLO-seg ONNX export.
        #[arg(long, value_name = "FILE", default_value = "models/vinept-yolov8n-seg.onnx")]
        model: PathBuf,
        /// Output folder (default: out/<campaign name>/).
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// Choose a topic for a role, e.g. `--topic color=/camera/color/image_raw`.
        #[arg(long = "topic", value_name = "ROLE=NAME", value_parser = parse_topic)]
        topics: Vec<(Role, String)>,
    },
    /// Check the installation: the linked GTSAM solves a graph, onnxruntime is found, the
    /// configuration is valid.
    Doctor {
        /// Also print the effective configuration as TOML.
        #[arg(long)]
        print_config: bool,
    },
}

fn parse_topic(arg: &str) -> Result<(Role, String), String> {
    let (role, name) = arg.split_once('=').ok_or("expected ROLE=NAME")?;
    let role = Role::from_key(role).ok_or_else(|| {
        let keys: Vec<&str> = Role::ALL.iter().map(|r| r.key()).collect();
        format!("unknown role {role:?} (roles: {})", keys.join(", "))
    })?;
    Ok((role, name.to_string()))
}

fn inspect_command(config: &Config, path: &PathBuf, json: bool, topics: Vec<(Role, String)>) -> Result<()> {
    let mut overrides = config.topics.overrides();
    overrides.extend(topics);
    let options = InspectOptions { overrides, gnss_fix_within: config.input.gnss_fix_within, min_imu_rate: config.input.min_imu_rate };
    let mut campaign = Campaign::open(path)?;
    let report = inspect(&mut campaign, &options)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{report}");
    }
    Ok(())
}

struct SimulateArgs {
    campaigns: Vec<PathBuf>,
    out: Option<PathBuf>,
    seed: Option<u64>,
    layout: Option<PathBuf>,
    season: Option<Season>,
    export_yolo: Option<PathBuf>,
    every: u64,
    no_recording: bool,
}

fn simulate_command(config: &Config, args: SimulateArgs) -> Result<()> {
    use vinept::sim::campaign::CampaignSpec;
    // Every campaign file is read and checked before anything is simulated.
    let mut specs = Vec::new();
    if args.campaigns.is_empty() {
        let mut spec = CampaignSpec::default();
        if let Some(layout) = &args.layout {
            spec.name = layout.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or(spec.name);
        }
        specs.push(spec);
    }
    for path in &args.campaigns {
        specs.push(CampaignSpec::from_file(path)?);
    }
    for spec in &mut specs {
        spec.seed = args.seed.unwrap_or(spec.seed);
        spec.season = args.season.unwrap_or(spec.season);
        spec.layout = args.layout.clone().or(spec.layout.take());
    }
    let mut names: Vec<&str> = specs.iter().map(|s| s.name.as_str()).collect();
    names.sort();
    if names.windows(2).any(|w| w[0] == w[1]) {
        bail!("two campaigns share the name {:?}: their outputs would overwrite each other", names.windows(2).find(|w| w[0] == w[1]).map(|w| w[0]).unwrap_or_default());
    }
    let recording_path = |name: &str| -> Option<PathBuf> {
        if args.no_recording {
            return None;
        }
        Some(match &args.out {
            Some(out) if specs.len() == 1 && out.extension().is_some_and(|e| e == "mcap") => out.clone(),
            Some(dir) => dir.join(format!("{name}.mcap")),
            None => PathBuf::from("campaigns/generated").join(format!("{name}.mcap")),
        })
    };
    let mut dataset = match &args.export_yolo {
        Some(dir) => Some(vinept::sim::export::Dataset::create(dir, vinept::sim::export::DatasetOptions { every: args.every, ..Default::default() })?),
        None => None,
    };
    for spec in &specs {
        let recording = recording_path(&spec.name);
        if let Some(dir) = recording.as_ref().and_then(|p| p.parent()).filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        let bar = indicatif::ProgressBar::new(0)
            .with_style(indicatif::ProgressStyle::with_template("{prefix:>12} [{bar:30}] {pos}/{len} frames  {per_sec}  ETA {eta}").expect("a valid template").progress_chars("=> "));
        bar.set_prefix(spec.name.clone());
        let progress = |done: u64, total: u64| {
            bar.set_length(total);
            bar.set_position(done);
        };
        let started = std::time::Instant::now();
        let options = vinept::sim::SimOptions { recording, dataset: dataset.as_mut(), progress: Some(&progress), survey: config.ground_truth.clone() };
        let report = vinept::sim::simulate(spec, options)?;
        bar.finish_and_clear();
        let elapsed = started.elapsed().as_secs_f64();
        println!("{}: {:.1} s of traverse, {} camera frames, {} landmarks, simulated in {:.1} s", spec.name, report.duration_s, report.camera_frames, report.landmarks, elapsed);
        if let Some(mcap) = &report.mcap {
            let size = std::fs::metadata(mcap).map(|m| m.len()).unwrap_or(0);
            println!("  wrote {} ({:.1} MB)", mcap.display(), size as f64 / 1e6);
            for path in report.ground_truth.iter().chain(&report.trajectory) {
                println!("  wrote {}", path.display());
            }
            for (topic, n) in &report.messages {
                println!("    {topic:<40} {n}");
            }
        }
    }
    if let Some(dataset) = dataset {
        let report = dataset.finish()?;
        let images: Vec<String> = report.images.iter().map(|(split, n)| format!("{n} {}", serde_json::to_value(split).ok().and_then(|v| v.as_str().map(String::from)).unwrap_or_default())).collect();
        let labels: Vec<String> = report.labels.iter().map(|(class, n)| format!("{n} {}", class.name())).collect();
        println!("dataset {}: images {}; labels {}; {} tracking sequences", report.root.display(), images.join(", "), labels.join(", "), report.sequences.len());
    }
    Ok(())
}

fn preview_command(config: &Config, campaigns: &[PathBuf], at: f64, out: &PathBuf) -> Result<()> {
    let specs = if campaigns.is_empty() {
        vec![vinept::sim::campaign::CampaignSpec::default()]
    } else {
        campaigns.iter().map(|p| vinept::sim::campaign::CampaignSpec::from_file(p)).collect::<Result<_, _>>()?
    };
    if specs.iter().any(|s| (s.camera.width, s.camera.height) != (specs[0].camera.width, specs[0].camera.height)) {
        bail!("the campaigns' cameras differ in size; preview them one at a time");
    }
    let sheet = vinept::sim::preview::contact_sheet(&specs, at, &config.ground_truth)?;
    let mut png = Vec::new();
    sheet.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png).context("encoding the PNG")?;
    vinept::output::write_atomic(out, &png).with_context(|| format!("writing {}", out.display()))?;
    let names: Vec<&str> = specs.iter().map(|s| s.name.as_str()).collect();
    println!("wrote {} (rows: {}; columns: colour, measured depth, ground-truth masks)", out.display(), names.join(", "));
    Ok(())
}

fn perceive_command(config: &Config, path: &std::path::Path, model: &std::path::Path, out: Option<PathBuf>, topics: Vec<(Role, String)>) -> Result<()> {
    use std::fmt::Write as _;
    use std::ops::ControlFlow;
    use vinept::io::stream::{sensor_events, SensorEvent};
    use vinept::perception::stage::PerceptionStage;

    if !model.is_file() {
        bail!("no model at {}; pass --model or run scripts/train_detector", model.display());
    }
    let library = environment::onnxruntime_library()
        .with_context(|| format!("onnxruntime library not found: run scripts/setup, or set ORT_DYLIB_PATH to a libonnxruntime.so ≥ {}", environment::ONNXRUNTIME_VERSION))?;
    let mut campaign = Campaign::open(path)?;
    let all = campaign.topics();
    let mut overrides = config.topics.overrides();
    overrides.extend(topics);
    let roles = vinept::io::assign_roles(&all, &overrides).with_context(|| path.display().to_string())?;
    for role in [Role::Color, Role::Depth, Role::CameraInfo] {
        if !roles.contains_key(&role) {
            let names: Vec<&str> = all.iter().map(|t| t.channel.topic.as_str()).collect();
            bail!("{}: no {role} topic (topics: {}); choose one with `--topic {}=NAME`", path.display(), names.join(", "), role.key());
        }
    }
    let perceived: vinept::io::Roles = roles.iter().filter(|(r, _)| matches!(r, Role::Color | Role::Depth | Role::CameraInfo)).map(|(r, t)| (*r, t.clone())).collect();
    let (color, camera_info) = (roles[&Role::Color].clone(), roles[&Role::CameraInfo].clone());
    let out = out.unwrap_or_else(|| PathBuf::from("out").join(path.file_stem().unwrap_or(path.as_os_str())));
    let mut stage = PerceptionStage::new(config, model, &library)?;
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;

    let total = all.iter().find(|t| t.channel.topic == color).and_then(|t| t.message_count).unwrap_or(0);
    let bar = indicatif::ProgressBar::new(total)
        .with_style(indicatif::ProgressStyle::with_template("{prefix:>12} [{bar:30}] {pos}/{len} frames  {per_sec}  ETA {eta}").expect("a valid template").progress_chars("=> "));
    bar.set_prefix("perceive");
    let mut csv = String::from("frame,stamp_ns,track_id,class,confidence,x0,y0,x1,y1,x,y,z,points\n");
    let mut intrinsics = None;
    let mut failure: Option<anyhow::Error> = None;
    let mut index = 0u64;
    let tolerance_ns = (config.input.pair_tolerance * 1e9).round() as u64;
    let stream = sensor_events(&mut campaign, &perceived, tolerance_ns, |event| {
        match event {
            SensorEvent::Intrinsics(k) => intrinsics = Some(k),
            SensorEvent::Frame(frame) => {
                let Some(k) = &intrinsics else {
                    failure = Some(anyhow::anyhow!("{}: no intrinsics on {camera_info} before the first RGB-D frame (log time {})", path.display(), frame.log_time));
                    return ControlFlow::Break(());
                };
                match stage.process(index, &frame, k) {
                    Ok(result) => {
                        for o in &result.observations {
                            let (b, p) = (o.bbox, o.reference_point);
                            let _ = writeln!(
                                csv,
                                "{},{},{},{},{:.4},{:.2},{:.2},{:.2},{:.2},{:.4},{:.4},{:.4},{}",
                                o.frame,
                                o.stamp,
                                o.track_id,
                                o.class.name(),
                                o.confidence,
                                b[0],
                                b[1],
                                b[2],
                                b[3],
                                p.x,
                                p.y,
                                p.z,
                                o.points
                            );
                        }
                    }
                    Err(e) => {
                        failure = Some(e.into());
                        return ControlFlow::Break(());
                    }
                }
                index += 1;
                bar.inc(1);
            }
            _ => {}
        }
        ControlFlow::Continue(())
    })?;
    bar.finish_and_clear();
    if let Some(e) = failure {
        return Err(e);
    }
    let mut tally = stage.into_tally();
    tally.absorb_stream(&stream);
    let report = serde_json::json!({
        "campaign": path.display().to_string(),
        "model": model.display().to_string(),
        "topics": perceived.iter().map(|(r, t)| (r.key().to_string(), serde_json::Value::from(t.clone()))).collect::<serde_json::Map<_, _>>(),
        "tally": tally,
    });
    let (csv_path, report_path) = (out.join("observations.csv"), out.join("perception_report.json"));
    vinept::output::write_atomic(&csv_path, csv.as_bytes()).with_context(|| format!("writing {}", csv_path.display()))?;
    vinept::output::write_atomic(&report_path, serde_json::to_string_pretty(&report)?.as_bytes()).with_context(|| format!("writing {}", report_path.display()))?;
    let skipped: u64 = tally.frames_skipped.values().sum();
    println!(
        "{}: {} frames ({} skipped), {} detections, {} tracked, {} observations, {} dropped (too few depth points)",
        path.display(),
        tally.frames_processed,
        skipped,
        tally.detections,
        tally.tracked,
        tally.observations,
        tally.dropped_too_few_points
    );
    println!("  wrote {}", csv_path.display());
    println!("  wrote {}", report_path.display());
    Ok(())
}

fn load_config(path: Option<&PathBuf>) -> Result<Config> {
    Ok(match path {
        Some(p) => Config::from_file(p)?,
        None => Config::default(),
    })
}

fn doctor(config: &Config, print_config: bool) -> Result<()> {
    let worst = environment::gtsam_self_check().context("GTSAM self-check failed")?;
    println!("gtsam        {} (self-check solved, largest error {:.1e} m)", gtsam_sys::gtsam_version(), worst);
    match environment::onnxruntime_library() {
        Some(path) => println!("onnxruntime  {}", path.display()),
        None => bail!("onnxruntime library not found: run scripts/setup, or set ORT_DYLIB_PATH to a libonnxruntime.so ≥ {}", environment::ONNXRUNTIME_VERSION),
    }
    println!("config       valid");
    if print_config {
        print!("\n{}", config.to_toml());
    }
    Ok(())
}

fn run(cli: Cli) -> Result<()> {
    let config = load_config(cli.config.as_ref())?;
    match cli.command {
        Command::Doctor { print_config } => doctor(&config, print_config),
        Command::Inspect { campaign, json, topics } => inspect_command(&config, &campaign, json, topics),
        Command::Perceive { campaign, model, out, topics } => perceive_command(&config, &campaign, &model, out, topics),
        Command::Preview { campaigns, at, out } => preview_command(&config, &campaigns, at, &out),
        Command::Simulate { campaigns, out, seed, layout, season, export_yolo, every, no_recording } => {
            simulate_command(&config, SimulateArgs { campaigns, out, seed, layout, season, export_yolo, every, no_recording })
        }
    }
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("vinept: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
