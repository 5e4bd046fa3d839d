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
        /// With --export-yolo: label a landmark only when it shows at least this many pixels
        /// (smaller ones are "ignore" in the tracking ground truth).
        #[arg(long, value_name = "PX", default_value_t = vinept::sim::export::LabelRule::default().min_area, requires = "export_yolo")]
        label_min_area: u32,
        /// With --export-yolo: label a landmark only when at least this share of its unoccluded
        /// silhouette is visible.
        #[arg(long, value_name = "SHARE", default_value_t = vinept::sim::export::LabelRule::default().min_visibility, value_parser = parse_share, requires = "export_yolo")]
        label_min_visibility: f64,
        /// With --export-yolo: render this share of the training images as domain-randomised
        /// variants — scenery, colours, light, sky, camera mount and lens, image effects drawn
        /// afresh per image — for a detector that must work beyond this simulator. Variants
        /// belong to no tracking sequence.
        #[arg(long, value_name = "SHARE", default_value_t = 0.0, value_parser = parse_share, requires = "export_yolo")]
        randomise: f64,
        /// With --export-yolo: write only the dataset, no recording.
        #[arg(long, requires = "export_yolo")]
        no_recording: bool,
        /// What the recording gets wrong and does not say, instead of the campaigns' [errors]:
        /// `ideal` (exact calibration, stamps and σ), `realistic`, or a TOML file of [errors] keys
        /// (`preset`, `off = [groups]`, any group's keys). The truth goes to <name>_truth.json.
        #[arg(long, value_name = "ideal|realistic|FILE", value_parser = parse_errors)]
        errors: Option<vinept::sim::errors::ErrorSpec>,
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
        /// Also write annotated frames (masks in their track's colour, boxes, class, track id,
        /// confidence) as DIR/frame_NNNNNN.png.
        #[arg(long, value_name = "DIR")]
        annotate: Option<PathBuf>,
        /// With --annotate: every N-th frame.
        #[arg(long, value_name = "N", default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..), requires = "annotate")]
        annotate_every: u64,
        /// Choose a topic for a role, e.g. `--topic color=/camera/color/image_raw`.
        #[arg(long = "topic", value_name = "ROLE=NAME", value_parser = parse_topic)]
        topics: Vec<(Role, String)>,
    },
    /// Run the segmenter on photographs (JPEG, PNG, any size; folders take the images directly
    /// in them): writes DIR/detections.json (COCO results, for `vinept eval coco` against your
    /// own labels), DIR/images.json (the COCO images they refer to) and, with --annotate, each
    /// image with its masks, classes and scores drawn (DIR/annotated/).
    Detect {
        /// Images, or folders of them.
        #[arg(required = true, value_name = "IMAGE|DIR")]
        inputs: Vec<PathBuf>,
        /// The YOLO-seg ONNX export.
        #[arg(long, value_name = "FILE", default_value = "models/vinept-yolov8n-seg.onnx")]
        model: PathBuf,
        /// Output folder.
        #[arg(long, value_name = "DIR", default_value = "out/detect")]
        out: PathBuf,
        /// Also write each image with its detections drawn, as DIR/annotated/<name>.png.
        #[arg(long)]
        annotate: bool,
        /// Lowest confidence kept (default: the configuration's θ_conf, what a map is made
        /// from); for AP against your labels use a low one, as ultralytics' val does (0.001).
        #[arg(long)]
        confidence: Option<f32>,
        /// Number the images as this COCO file does (matched by file name; sizes checked), so
        /// that `vinept eval coco DIR/detections.json --gt FILE` scores them.
        #[arg(long, value_name = "COCO")]
        images: Option<PathBuf>,
    },
    /// Map a campaign: perception, factor-graph localisation and landmark mapping, refinement.
    /// Writes into DIR: map.geojson, map.csv, trajectory.csv / .tum / .geojson, map.png,
    /// observations.csv and run_report.json.
    Map {
        /// An .mcap file, a ROS1 .bag, or a rosbag2 directory.
        campaign: PathBuf,
        /// The YOLO-seg ONNX export.
        #[arg(long, value_name = "FILE", default_value = "models/vinept-yolov8n-seg.onnx")]
        model: PathBuf,
        /// Output folder (default: out/<campaign name>/), written as a set: the files go into
        /// `.<name>.partial` beside it, which replaces it at the end, so it holds the old set or
        /// the new one, never a mix. An existing folder must be empty or an earlier output. When
        /// the back-end fails after perception, its observations are kept in `.<name>.incomplete`.
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// Re-run the back-end on the observations of an earlier run (its observations.csv)
        /// instead of running the perception stage.
        #[arg(long, value_name = "CSV", conflicts_with = "trajectory_only")]
        observations: Option<PathBuf>,
        /// Only the trajectory (for a campaign without a camera).
        #[arg(long)]
        trajectory_only: bool,
        /// Ground-truth landmarks (GeoJSON) to draw on the map picture (default:
        /// <campaign>_gt.geojson beside the campaign, when there).
        #[arg(long, value_name = "GEOJSON")]
        gt: Option<PathBuf>,
        /// Ablation: reference point = centroid of the whole mask instead of the lowest quarter
        /// (the paper's ¬rd).
        #[arg(long)]
        no_rd: bool,
        /// Ablation: commit every observation at once, without deferred commitment and MAD
        /// rejection (the paper's ¬rc).
        #[arg(long)]
        no_rc: bool,
        /// Ablation: no DBSCAN refinement after the traverse.
        #[arg(long)]
        no_refinement: bool,
        /// Ablation: leave one factor type out of the graph (repeatable).
        #[arg(long = "no-factor", value_enum, value_name = "FACTOR")]
        no_factor: Vec<FactorKind>,
        /// Choose a topic for a role, e.g. `--topic gnss=/gps/fix`.
        #[arg(long = "topic", value_name = "ROLE=NAME", value_parser = parse_topic)]
        topics: Vec<(Role, String)>,
    },
    /// Score a map against surveyed ground truth: `vinept eval --gt GT MAP`: per class a
    /// one-to-one assignment within the gating radius ([eval] of the config), MAE, RMSE, median,
    /// p90 and max error, TP%, false positives (duplicates counted) and negatives; with
    /// `--by-rows` those of the first N rows traversed (the paper's Table III). Or score a stage:
    /// `vinept eval perception …`, `vinept eval trajectory …`; or your own COCO or MOTChallenge
    /// files: `vinept eval coco …`, `vinept eval mot …`.
    #[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
    Eval {
        #[command(subcommand)]
        what: Option<EvalCommand>,
        /// The map to score: a vinept map.geojson or map.csv, or any GeoJSON of points with a
        /// class property.
        #[arg(required = true)]
        map: Option<PathBuf>,
        /// Ground-truth landmarks: WGS84 GeoJSON points with class and row properties (names in
        /// [ground_truth]), or a CSV with columns id,class,row,east,north[,up] in the ENU frame of
        /// its first line `# vinept ENU datum lat lon alt: LAT LON ALT` (or of --gt-datum), or
        /// with lat,lon[,alt] columns.
        #[arg(long, value_name = "FILE", required = true)]
        gt: Option<PathBuf>,
        /// The datum of an ENU CSV ground truth without the datum line.
        #[arg(long, value_name = "LAT,LON,ALT", value_parser = parse_datum)]
        gt_datum: Option<vinept::geo::Datum>,
        /// Score the first N rows traversed, N = 1, 2, …: the ground truth of those rows against
        /// the estimates whose nearest ground-truth landmark (any class) stands in them.
        #[arg(long)]
        by_rows: bool,
        /// With --by-rows: the largest N.
        #[arg(long, value_name = "N", default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..), requires = "by_rows")]
        rows: u32,
        /// With --by-rows: the robot's trajectory (a vinept trajectory.tum or the simulator's
        /// <campaign>_trajectory.tum, with vinept's datum line), to take the rows in the order it
        /// reaches them (5 m of path within 3 m of a row's landmarks); without it, in ascending
        /// row number.
        #[arg(long, value_name = "TUM", requires = "by_rows")]
        trajectory: Option<PathBuf>,
        /// With --trajectory: the camera looks to this side of the robot, so only the rows on
        /// that side count as traversed (a serpentine then faces every other row).
        #[arg(long, value_enum, requires = "trajectory")]
        camera_side: Option<CameraSide>,
        /// Print JSON instead of a table.
        #[arg(long, conflicts_with = "markdown")]
        json: bool,
        /// Print a Markdown table.
        #[arg(long)]
        markdown: bool,
    },
    /// The regression over a set of campaigns (campaigns/regression.toml: the four seasons):
    /// each is simulated (or reused from --cache) or read as recorded, mapped with the model,
    /// scored against its ground truth and held against the file's limits; fails with a table
    /// naming every figure beyond its limit.
    Regression {
        /// The regression file.
        #[arg(default_value = "campaigns/regression.toml")]
        spec: PathBuf,
        /// Run the file's full-size campaigns (`[[full]]`) instead of the short ones.
        #[arg(long)]
        full: bool,
        /// The YOLO-seg ONNX model.
        #[arg(long, value_name = "FILE", default_value = "models/vinept-yolov8n-seg.onnx")]
        model: PathBuf,
        /// Where simulated recordings are kept and reused.
        #[arg(long, value_name = "DIR", default_value = "campaigns/generated")]
        cache: PathBuf,
        /// Each campaign's map outputs go to OUT/<name>/, the summary to OUT/regression.json.
        #[arg(long, value_name = "DIR", default_value = "out/regression")]
        out: PathBuf,
    },
    /// Check the installation: the linked GTSAM solves a graph, onnxruntime is found, the
    /// configuration is valid.
    Doctor {
        /// Also print the effective configuration as TOML.
        #[arg(long)]
        print_config: bool,
    },
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum FactorKind {
    Gnss,
    Attitude,
    Heading,
    NonHolonomic,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum CameraSide {
    Left,
    Right,
}

#[derive(Subcommand)]
enum EvalCommand {
    /// A trajectory against a reference (e.g. the simulator's <campaign>_trajectory.tum): the
    /// horizontal RMSE, mean, median, p90 and max, vertical RMSE and heading RMSE, without
    /// alignment (datums from vinept's TUM comment line are reconciled through WGS84).
    Trajectory {
        /// The estimated trajectory (a vinept trajectory.tum, or any TUM file).
        trajectory: PathBuf,
        /// The reference trajectory (TUM).
        #[arg(long, value_name = "TUM")]
        gt: PathBuf,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// A segmenter's COCO results against COCO ground truth (categories trunk and pole), as
    /// pycocotools' COCOeval computes it: per class box and mask AP50 and AP50:95.
    Coco {
        /// The results list (`image_id`, `category_id`, `bbox`, `score`, `segmentation`).
        results: PathBuf,
        /// The ground truth (`images`, `categories`, `annotations` with polygons or RLE).
        #[arg(long, value_name = "JSON")]
        gt: PathBuf,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// A tracker's MOTChallenge output against MOTChallenge ground truth (one sequence, one
    /// class), as TrackEval computes it: HOTA, DetA, AssA, LocA.
    Mot {
        /// The tracker's file (`frame,id,x,y,w,h,conf,…`).
        tracker: PathBuf,
        /// The ground truth (`frame,id,x,y,w,h,conf,class,visibility`; conf 0 = not evaluated).
        #[arg(long, value_name = "TXT")]
        gt: PathBuf,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// The perception front-end against per-pixel ground truth (the paper's Table II): per class
    /// and campaign Box and Mask mAP50 (as pycocotools) and HOTA, AssA, DetA (as TrackEval).
    /// Campaigns are simulated ones, or any with an instance-image topic (16UC1, landmark id + 1
    /// per pixel) and a GeoJSON giving each id's class. Writes DIR/table.md, DIR/table.json and
    /// DIR/metrics.json.
    Perception {
        /// Campaigns (.mcap, .bag, rosbag2 directories), e.g. one per season.
        #[arg(required = true)]
        campaigns: Vec<PathBuf>,
        /// The YOLO-seg ONNX export.
        #[arg(long, value_name = "FILE", default_value = "models/vinept-yolov8n-seg.onnx")]
        model: PathBuf,
        /// Output folder.
        #[arg(long, value_name = "DIR", default_value = "out/eval_perception")]
        out: PathBuf,
        /// The ground-truth instance-image topic.
        #[arg(long, value_name = "TOPIC", default_value = "/vinept/gt/instances")]
        gt_topic: String,
        /// Ground-truth classes by landmark id (default: <campaign>_gt.geojson beside each campaign).
        #[arg(long, value_name = "GEOJSON")]
        gt: Vec<PathBuf>,
        /// Lowest confidence kept for mAP (the tracker still gets θ_conf and above), as
        /// ultralytics' val.
        #[arg(long, default_value_t = 0.001)]
        confidence: f32,
        /// Ground truth smaller than this many visible pixels is left out (the dataset export's
        /// labelling threshold; a recording has no silhouettes, so its visibility rule is not
        /// applied here).
        #[arg(long, value_name = "PX", default_value_t = vinept::sim::export::LabelRule::default().min_area as usize)]
        min_area: usize,
        /// mAP over every N-th frame (neighbouring frames of a 30 Hz camera are near duplicates);
        /// HOTA always over every frame.
        #[arg(long, value_name = "N", default_value_t = 5, value_parser = clap::value_parser!(u64).range(1..))]
        every: u64,
        /// Also write the inputs of the metrics as COCO and MOTChallenge files under DIR/export,
        /// for scripts/check_perception_metrics.py --check.
        #[arg(long)]
        export: bool,
        /// Choose a topic for a role, e.g. `--topic color=/camera/color/image_raw`.
        #[arg(long = "topic", value_name = "ROLE=NAME", value_parser = parse_topic)]
        topics: Vec<(Role, String)>,
    },
    /// The paper's ablation (Fig. 5): per campaign one perception pass, then the back-end
    /// without and with the base reference point (rd) and the deferred commitment with MAD
    /// rejection (rc), each map scored against the ground truth. Writes per campaign
    /// DIR/<campaign>/observations.csv (reused instead of perception when there) and per
    /// configuration DIR/<campaign>/<configuration>/ (the map files, map.png), then
    /// DIR/table.md, DIR/table.json and DIR/ablation.png (box plots of the per-pole errors).
    Ablation {
        /// Campaigns (.mcap, .bag, rosbag2 directories), e.g. February and August.
        #[arg(required = true)]
        campaigns: Vec<PathBuf>,
        /// Ground-truth landmarks, once per campaign in their order (default: <campaign>_gt.geojson
        /// beside each campaign).
        #[arg(long, value_name = "GEOJSON")]
        gt: Vec<PathBuf>,
        /// Output folder.
        #[arg(long, value_name = "DIR", default_value = "out/eval_ablation")]
        out: PathBuf,
        /// The YOLO-seg ONNX export (not needed for campaigns whose observations are reused).
        #[arg(long, value_name = "FILE", default_value = "models/vinept-yolov8n-seg.onnx")]
        model: PathBuf,
    },
}

fn parse_share(arg: &str) -> Result<f64, String> {
    match arg.parse::<f64>() {
        Ok(share) if (0.0..=1.0).contains(&share) => Ok(share),
        _ => Err(format!("expected a number from 0 to 1, got {arg:?}")),
    }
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
    let options = InspectOptions { overrides, gnss_fix_within: config.input.gnss_fix_within, min_imu_rate: config.input.min_imu_rate, stream: config.input.stream() };
    let mut campaign = Campaign::open_with(path, &config.input.read_limits())?;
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
    label: vinept::sim::export::LabelRule,
    randomise: f64,
    no_recording: bool,
    errors: Option<vinept::sim::errors::ErrorSpec>,
}

fn parse_errors(s: &str) -> Result<vinept::sim::errors::ErrorSpec, String> {
    vinept::sim::errors::ErrorSpec::from_argument(s)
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
        if let Some(errors) = &args.errors {
            spec.errors = errors.clone();
        }
        if args.export_yolo.is_some() && spec.purpose == Some(vinept::sim::campaign::Purpose::Evaluation) {
            bail!("{}: an evaluation campaign (purpose = \"evaluation\") is never exported for training: its scores would be on training data", spec.name);
        }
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
        Some(dir) => Some(vinept::sim::export::Dataset::create(dir, vinept::sim::export::DatasetOptions { every: args.every, label: args.label, randomise: args.randomise, ..Default::default() })?),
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
            for path in report.ground_truth.iter().chain(&report.exact_ground_truth).chain(&report.truth).chain(&report.trajectory) {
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

/// A campaign opened for the perception stage, with the topics of its colour, depth and camera
/// info roles.
struct PerceptionInput {
    campaign: Campaign,
    roles: vinept::io::Roles,
    /// Colour messages, when the storage says.
    frames: u64,
}

fn open_for_perception(config: &Config, path: &std::path::Path, topics: Vec<(Role, String)>) -> Result<PerceptionInput> {
    let campaign = Campaign::open_with(path, &config.input.read_limits())?;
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
    let frames = all.iter().find(|t| t.channel.topic == roles[&Role::Color]).and_then(|t| t.message_count).unwrap_or(0);
    Ok(PerceptionInput { campaign, roles: perceived, frames })
}

/// The onnxruntime library, once the model is known to exist.
fn perception_library(model: &std::path::Path) -> Result<PathBuf> {
    if !model.is_file() {
        bail!("no model at {}; pass --model or run scripts/train_detector", model.display());
    }
    environment::onnxruntime_library().with_context(|| format!("onnxruntime library not found: run scripts/setup, or set ORT_DYLIB_PATH to a libonnxruntime.so ≥ {}", environment::ONNXRUNTIME_VERSION))
}

/// A bar for a run of phases, its prefix `width` wide: [`show_phase`] moves it.
fn phase_bar(width: usize) -> indicatif::ProgressBar {
    let template = format!("{{prefix:>{width}}} [{{bar:30}}] {{pos}}/{{len}}  {{per_sec}}  ETA {{eta}}");
    indicatif::ProgressBar::new(0).with_style(indicatif::ProgressStyle::with_template(&template).expect("a valid template").progress_chars("=> "))
}

/// Progress of `phase`; a new phase restarts the bar (and its rate and ETA).
fn show_phase(bar: &indicatif::ProgressBar, phase: &str, done: u64, total: u64) {
    if bar.prefix() != phase {
        bar.set_prefix(phase.to_string());
        bar.reset();
    }
    bar.set_length(total);
    bar.set_position(done);
}

fn frame_bar(prefix: &'static str, total: u64) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(total)
        .with_style(indicatif::ProgressStyle::with_template("{prefix:>12} [{bar:30}] {pos}/{len} frames  {per_sec}  ETA {eta}").expect("a valid template").progress_chars("=> "));
    bar.set_prefix(prefix);
    bar
}

/// Draws one frame's detections and tracks and writes it as DIR/frame_NNNNNN.png.
fn annotated_frame(dir: &std::path::Path, result: &vinept::perception::stage::FrameResult) -> Result<()> {
    use vinept::output::annotate::{annotate, Annotation};
    let mut tracks = vec![None; result.segmented.len()];
    for (detection, id) in result.observations.iter().map(|o| (o.detection, o.track_id)).chain(result.dropped.iter().map(|d| (d.detection, d.track_id))) {
        tracks[detection] = Some(id);
    }
    let items: Vec<Annotation> = result.segmented.iter().zip(tracks).map(|(d, track_id)| Annotation { mask: &d.mask, bbox: d.bbox, class: d.class, confidence: d.confidence, track_id }).collect();
    let image = annotate(&result.input.color.image, &items);
    let path = dir.join(format!("frame_{:06}.png", result.frame));
    vinept::output::write_png(&path, &image).with_context(|| format!("writing {}", path.display()))
}

fn perceive_command(config: &Config, path: &std::path::Path, model: &std::path::Path, out: Option<PathBuf>, annotate: Option<(PathBuf, u64)>, topics: Vec<(Role, String)>) -> Result<()> {
    use std::ops::ControlFlow;
    use vinept::io::stream::sensor_events;
    use vinept::perception::stage::{PerceptionStage, Schedule};

    let library = perception_library(model)?;
    let PerceptionInput { mut campaign, roles: perceived, frames: total } = open_for_perception(config, path, topics)?;
    let out = out.unwrap_or_else(|| PathBuf::from("out").join(path.file_stem().unwrap_or(path.as_os_str())));
    let mut stage = PerceptionStage::new(config, model, &library)?;
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    if let Some((dir, _)) = &annotate {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }

    let bar = frame_bar("perceive", total);
    let mut failure = None;
    let mut observations = Vec::new();
    let stream_options = config.input.stream();
    let stream = stage
        .run(
            Schedule::Pipelined,
            |emit| sensor_events(&mut campaign, &perceived, &stream_options, emit),
            |result| {
                observations.extend(result.observations.iter().cloned());
                bar.inc(1);
                match &annotate {
                    Some((dir, every)) if result.frame % every == 0 => match annotated_frame(dir, &result) {
                        Ok(()) => ControlFlow::Continue(()),
                        Err(e) => {
                            failure = Some(e);
                            ControlFlow::Break(())
                        }
                    },
                    _ => ControlFlow::Continue(()),
                }
            },
        )
        .with_context(|| path.display().to_string())??;
    bar.finish_and_clear();
    if let Some(e) = failure {
        return Err(e);
    }
    let mut tally = stage.into_tally();
    tally.absorb_stream(&stream);
    if let Some(why) = tally.no_frames() {
        bail!("{}: {why}", path.display());
    }
    for w in tally.problems().iter().chain(&tally.warnings) {
        eprintln!("vinept: warning: {w}");
    }
    let report = serde_json::json!({
        "campaign": path.display().to_string(),
        "model": model.display().to_string(),
        "topics": perceived.iter().map(|(r, t)| (r.key().to_string(), serde_json::Value::from(t.clone()))).collect::<serde_json::Map<_, _>>(),
        "tally": tally,
    });
    let (csv_path, report_path) = (out.join("observations.csv"), out.join("perception_report.json"));
    let csv = vinept::perception::observations::to_csv(&observations);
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

struct MapArgs {
    campaign: PathBuf,
    model: PathBuf,
    out: Option<PathBuf>,
    observations: Option<PathBuf>,
    trajectory_only: bool,
    gt: Option<PathBuf>,
    topics: Vec<(Role, String)>,
}

/// The ablation flags laid over the configuration, before any work starts.
fn ablate(mut config: Config, no_rd: bool, no_rc: bool, no_refinement: bool, no_factor: &[FactorKind]) -> Config {
    if no_rd {
        config.perception.reference_point = vinept::config::ReferencePoint::Centroid;
    }
    if no_rc {
        config.association.deferred_commitment = false;
    }
    if no_refinement {
        config.refinement.enabled = false;
    }
    for f in no_factor {
        let switch = match f {
            FactorKind::Gnss => &mut config.factors.gnss,
            FactorKind::Attitude => &mut config.factors.attitude,
            FactorKind::Heading => &mut config.factors.heading,
            FactorKind::NonHolonomic => &mut config.factors.non_holonomic,
        };
        *switch = false;
    }
    config
}

fn map_command(config: &Config, args: MapArgs) -> Result<()> {
    use vinept::pipeline::Front;
    let path = &args.campaign;
    let front = match (&args.observations, args.trajectory_only) {
        (Some(csv), _) => Front::Observations(csv.clone()),
        (None, true) => Front::TrajectoryOnly,
        (None, false) => Front::Model { library: perception_library(&args.model)?, model: args.model.clone() },
    };
    let name = path.file_stem().unwrap_or(path.as_os_str()).to_string_lossy().into_owned();
    let out = args.out.unwrap_or_else(|| PathBuf::from("out").join(&name));
    let gt_path = args.gt.clone().or_else(|| Some(path.with_file_name(format!("{name}_gt.geojson"))).filter(|p| p.is_file()));
    let ground_truth = match &gt_path {
        Some(p) => Some(vinept::landmarks::read_geojson(p, &config.ground_truth).with_context(|| format!("the ground truth for the map picture (--gt {})", p.display()))?),
        None => None,
    };
    // Checked before the work: a folder that cannot take the set fails now, not after it.
    let set = vinept::output::set::OutputSet::begin(&out)?;
    let mut overrides = config.topics.overrides();
    overrides.extend(args.topics);

    let bar = phase_bar(12);
    let progress = |phase: &'static str, done: u64, total: u64| show_phase(&bar, phase, done, total);
    let perceived = vinept::pipeline::perceive_campaign(config, path, &overrides, &front, &progress)?;
    let mut files = Vec::new();
    if let Front::Model { .. } = front {
        // The observations, for a later `--observations` run of the back-end alone; written
        // first, so that a back-end or a write that fails later does not lose them.
        let csv_path = set.dir().join("observations.csv");
        let observations = vinept::perception::observations::to_csv(&perceived.observations);
        vinept::output::write_atomic(&csv_path, observations.as_bytes()).with_context(|| format!("writing {}", csv_path.display()))?;
        files.push(csv_path);
    }
    let written = vinept::pipeline::map_perceived(config, perceived, &progress).map_err(anyhow::Error::from).and_then(|run| {
        bar.finish_and_clear();
        files.extend(vinept::output::map_files::write_map_outputs(set.dir(), &run.result)?);
        let picture = set.dir().join("map.png");
        vinept::output::plot::plot_map(&picture, &vinept::output::plot::map_view(&run.result, ground_truth.as_deref(), &name).with_inset(config.plot.inset()))?;
        files.push(picture);
        let report_path = set.dir().join("run_report.json");
        let report = serde_json::json!({"run": run.report, "mapping": run.result.report, "datum": run.result.datum, "config": config});
        vinept::output::write_atomic(&report_path, serde_json::to_string_pretty(&report)?.as_bytes()).with_context(|| format!("writing {}", report_path.display()))?;
        files.push(report_path);
        Ok(run)
    });
    bar.finish_and_clear();
    let run = match written {
        Ok(run) => run,
        Err(e) if matches!(front, Front::Model { .. }) => {
            let kept = set.keep_incomplete()?;
            let csv = kept.join("observations.csv");
            return Err(e.context(format!("{} is unchanged; the observations are kept in {}: map them again with --observations {}", out.display(), csv.display(), csv.display())));
        }
        Err(e) => return Err(e),
    };
    let files: Vec<PathBuf> = files.iter().map(|f| set.final_path(f)).collect();
    set.commit()?;

    let r = &run.result.report;
    let by_class: Vec<String> = r.map_points_by_class.iter().map(|(c, n)| format!("{n} {c}s")).collect();
    println!(
        "{}: {:.1} s of traverse in {:.1} s ({:.2}× real time); {} keyframes ({} without GNSS); {} map points ({})",
        path.display(),
        run.report.traverse_s,
        run.report.timings_s.get("total").copied().unwrap_or(0.0),
        run.report.real_time_factor,
        r.localization.keyframes,
        r.localization.keyframes_without_gnss,
        r.map_points,
        by_class.join(", ")
    );
    let a = &r.association;
    println!(
        "  observations: {} ({} without a pose: before the graph started or past the IMU), {} committed, {} rejected by MAD, {} in tracks too short; {} landmarks created, {} commits merged",
        a.observations, a.observations_without_pose, a.observations_committed, a.observations_rejected_mad, a.observations_in_short_tracks, a.landmarks_created, a.commits_merged
    );
    println!("  iSAM2 update median {:.1} ms, p99 {:.1} ms; refinement {:.2} s", r.timings.isam2_update_median * 1e3, r.timings.isam2_update_p99 * 1e3, r.timings.refinement);
    for w in &run.report.warnings {
        eprintln!("vinept: warning: {w}");
    }
    for f in &files {
        println!("  wrote {}", f.display());
    }
    Ok(())
}

struct EvalPerceptionArgs {
    campaigns: Vec<PathBuf>,
    model: PathBuf,
    out: PathBuf,
    gt_topic: String,
    gt: Vec<PathBuf>,
    confidence: f32,
    min_area: usize,
    every: u64,
    export: bool,
    topics: Vec<(Role, String)>,
}

fn eval_perception_command(config: &Config, args: EvalPerceptionArgs) -> Result<()> {
    use std::collections::{BTreeMap, BTreeSet};
    use std::ops::ControlFlow;
    use vinept::eval::perception::detection::ScoredRegion;
    use vinept::eval::perception::table::{truth_regions, FrameOutput, PerceptionEvaluation, TrackerInput, TrackerInputDetection, TruthRegion};
    use vinept::io::ros::{Message, MessageKind};
    use vinept::io::stream::sensor_events;
    use vinept::perception::stage::{PerceptionStage, Schedule, StageOptions};

    if !args.gt.is_empty() && args.gt.len() != args.campaigns.len() {
        bail!("--gt given {} times for {} campaigns: give it once per campaign, in their order, or not at all", args.gt.len(), args.campaigns.len());
    }
    let library = perception_library(&args.model)?;
    let mut evaluation = PerceptionEvaluation::new(args.every, args.export);
    let mut reports = Vec::new();
    for (k, path) in args.campaigns.iter().enumerate() {
        let name = path.file_stem().unwrap_or(path.as_os_str()).to_string_lossy().into_owned();
        let gt_map = args.gt.get(k).cloned().unwrap_or_else(|| path.with_file_name(format!("{name}_gt.geojson")));
        let classes: BTreeMap<u64, vinept::landmarks::LandmarkClass> = vinept::landmarks::read_geojson(&gt_map, &config.ground_truth)
            .with_context(|| format!("the ground truth of {} (pass --gt)", path.display()))?
            .into_iter()
            .map(|p| (p.id, p.class))
            .collect();
        let PerceptionInput { mut campaign, roles, frames } = open_for_perception(config, path, args.topics.clone())?;
        let Some(topic) = campaign.topics().into_iter().find(|t| t.channel.topic == args.gt_topic) else {
            bail!("{}: no ground-truth topic {} (choose it with --gt-topic)", path.display(), args.gt_topic);
        };
        let dialect = topic.channel.encoding.dialect().with_context(|| format!("{}: {} is not CDR or ROS1-encoded", path.display(), args.gt_topic))?;

        // Pass 1: the ground truth, kept as regions (a few kB a frame) by stamp.
        let mut truth: BTreeMap<u64, Vec<TruthRegion>> = BTreeMap::new();
        let (mut size, mut problem) = (None, None);
        campaign.read(Some(&BTreeSet::from([args.gt_topic.clone()])), |m| {
            let decoded = MessageKind::Image.decode(m.data, dialect).map_err(|e| e.to_string()).and_then(|msg| match msg {
                Message::Image(image) => vinept::io::sensors::instances_from_image(&image, &config.input.stream().limits).map_err(|e| e.to_string()),
                _ => Err("not an image".into()),
            });
            match decoded {
                Ok(image) => {
                    size = Some((image.width, image.height));
                    truth.insert(image.stamp, truth_regions(&image.ids, image.width, |id| classes.get(&id).copied(), args.min_area));
                    ControlFlow::Continue(())
                }
                Err(e) => {
                    problem = Some(format!("{}: {} at log time {}: {e}", path.display(), args.gt_topic, m.log_time));
                    ControlFlow::Break(())
                }
            }
        })?;
        if let Some(problem) = problem {
            bail!(problem);
        }
        let Some((width, height)) = size else { bail!("{}: {} has no messages", path.display(), args.gt_topic) };

        // Pass 2: the front-end, frame by frame against the ground truth of the same stamp.
        let options = StageOptions { evaluation_confidence: Some(args.confidence), ..Default::default() };
        let mut stage = PerceptionStage::with_options(config, &args.model, &library, options)?;
        evaluation.begin_sequence(&name, width, height);
        let bar = frame_bar("evaluate", frames);
        let (mut evaluated, mut without_truth, mut failure) = (0u64, 0u64, None);
        let stream_options = config.input.stream();
        let stream = stage
            .run(
                Schedule::Pipelined,
                |emit| sensor_events(&mut campaign, &roles, &stream_options, emit),
                |result| {
                    bar.inc(1);
                    let Some(gt) = truth.get(&result.stamp) else {
                        without_truth += 1;
                        return ControlFlow::Continue(());
                    };
                    let detections = result.segmented.iter().map(ScoredRegion::from).collect();
                    let tracked: BTreeMap<usize, u64> = result.observations.iter().map(|o| (o.detection, o.track_id)).chain(result.dropped.iter().map(|d| (d.detection, d.track_id))).collect();
                    let tracks = tracked.iter().map(|(&d, &id)| (id, result.segmented[d].class, result.segmented[d].bbox.map(f64::from))).collect();
                    let handed = result.segmented[..result.detections].iter().enumerate();
                    let tracker_input = TrackerInput {
                        detections: handed
                            .map(|(i, d)| TrackerInputDetection { bbox: d.bbox, score: d.confidence, class_index: d.class_index, class: d.class, track_id: tracked.get(&i).copied() })
                            .collect(),
                        warp: result.warp,
                    };
                    match evaluation.add_frame(gt, &FrameOutput { detections, tracks, tracker_input }) {
                        Ok(()) => evaluated += 1,
                        Err(e) => {
                            failure = Some(e);
                            return ControlFlow::Break(());
                        }
                    }
                    ControlFlow::Continue(())
                },
            )
            .with_context(|| path.display().to_string())??;
        bar.finish_and_clear();
        if let Some(e) = failure {
            return Err(e).with_context(|| path.display().to_string());
        }
        let mut tally = stage.into_tally();
        tally.absorb_stream(&stream);
        evaluation.set_tracker_settings(serde_json::json!({"options": config.tracking, "frame_rate": tally.tracker_frame_rate, "frames_without_ground_truth": without_truth}));
        eprintln!("{}: {evaluated} frames evaluated, {without_truth} without ground truth, {} ground-truth images", path.display(), truth.len());
        reports.push(serde_json::json!({"campaign": path.display().to_string(), "ground_truth": gt_map.display().to_string(), "frames_evaluated": evaluated, "frames_without_ground_truth": without_truth, "tally": tally}));
    }

    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let table = evaluation.markdown();
    let summary = serde_json::json!({
        "model": args.model.display().to_string(),
        "evaluation_confidence": args.confidence,
        "min_area": args.min_area,
        "detection_every": args.every,
        "rows": evaluation.table(),
        "campaigns": reports,
    });
    for (file, bytes) in [("table.md", table.clone().into_bytes()), ("table.json", serde_json::to_vec_pretty(&summary)?), ("metrics.json", serde_json::to_vec_pretty(&evaluation.metrics_json())?)] {
        let path = args.out.join(file);
        vinept::output::write_atomic(&path, &bytes).with_context(|| format!("writing {}", path.display()))?;
    }
    if args.export {
        evaluation.export(&args.out.join("export"))?;
    }
    print!("{table}");
    println!("  wrote {}/table.md, table.json, metrics.json{}", args.out.display(), if args.export { " and export/" } else { "" });
    Ok(())
}

struct EvalMapArgs {
    map: PathBuf,
    gt: PathBuf,
    gt_datum: Option<vinept::geo::Datum>,
    by_rows: bool,
    rows: u32,
    trajectory: Option<PathBuf>,
    camera_side: Option<CameraSide>,
    json: bool,
    markdown: bool,
}

fn eval_ablation_command(config: &Config, campaigns: &[PathBuf], gt: &[PathBuf], out: &std::path::Path, model: &std::path::Path) -> Result<()> {
    use vinept::eval::ablation::{ablate_campaign, table, write_summary};
    use vinept::pipeline::Front;
    if !gt.is_empty() && gt.len() != campaigns.len() {
        bail!("--gt given {} times for {} campaigns: give it once per campaign, in their order, or not at all", gt.len(), campaigns.len());
    }
    let names: Vec<String> = campaigns.iter().map(|p| p.file_stem().unwrap_or(p.as_os_str()).to_string_lossy().into_owned()).collect();
    if let Some(twice) = names.iter().enumerate().find_map(|(i, n)| names[..i].contains(n).then_some(n)) {
        bail!("two campaigns share the name {twice:?}: their outputs would overwrite each other in {}", out.display());
    }
    let bar = frame_bar("perception", 0);
    let progress = |phase: &'static str, done: u64, total: u64| {
        if phase == "perception" {
            bar.set_length(total);
            bar.set_position(done);
        }
    };
    let mut results = Vec::new();
    for (k, (path, name)) in campaigns.iter().zip(&names).enumerate() {
        let dir = out.join(name);
        let earlier = dir.join(vinept::perception::observations::FILE);
        let front = if earlier.is_file() {
            bar.suspend(|| println!("{name}: reusing {} of an earlier run instead of running perception", earlier.display()));
            Front::Observations(earlier)
        } else {
            Front::Model { library: perception_library(model)?, model: model.to_path_buf() }
        };
        let gt_path = gt.get(k).cloned().unwrap_or_else(|| path.with_file_name(format!("{name}_gt.geojson")));
        let result = ablate_campaign(config, path, &gt_path, &front, &dir, &progress).with_context(|| format!("the ablation of {}", path.display()))?;
        bar.suspend(|| println!("{name}: four maps from {} in {}/", result.front_end, dir.display()));
        results.push(result);
    }
    bar.finish_and_clear();
    let files = write_summary(out, config, &results)?;
    print!("{}", table(&results));
    for f in &files {
        println!("  wrote {}", f.display());
    }
    Ok(())
}

fn parse_datum(arg: &str) -> Result<vinept::geo::Datum, String> {
    let values: Vec<f64> = arg.split(',').map(|v| v.trim().parse::<f64>().ok().filter(|v| v.is_finite())).collect::<Option<_>>().ok_or("expected three numbers LAT,LON,ALT")?;
    match values[..] {
        [lat, lon, alt] if lat.abs() <= 90.0 && lon.abs() <= 180.0 => Ok(vinept::geo::Datum(vinept::geo::Geodetic { lat, lon, alt })),
        _ => Err("expected LAT,LON,ALT: latitude and longitude in degrees, ellipsoidal height in metres".into()),
    }
}

fn eval_map_command(config: &Config, args: EvalMapArgs) -> Result<()> {
    use vinept::eval::map::{evaluate_by_rows, evaluate_map, rows_by_number, rows_by_trajectory, Gates, Side};
    use vinept::landmarks::{read_landmarks, PropertyNames};
    let truth = read_landmarks(&args.gt, &config.ground_truth, args.gt_datum)?;
    // A vinept map names its properties vinept's way; another file as the ground truth does.
    let estimated = read_landmarks(&args.map, &PropertyNames::default(), None).or_else(|_| read_landmarks(&args.map, &config.ground_truth, None))?;
    let gates = Gates { pole: config.eval.gate_pole, trunk: config.eval.gate_trunk };
    let against = format!("{} against {}", args.map.display(), args.gt.display());
    if let Some(why) = vinept::eval::map::far_from_truth(&estimated, &truth) {
        eprintln!("vinept: warning: {}: {why}", args.gt.display());
    }
    let (mut value, table) = if args.by_rows {
        let rows_of = || format!("{} (its row property: {:?})", args.gt.display(), config.ground_truth.row);
        let order = match &args.trajectory {
            Some(path) => {
                let (datum, poses) = vinept::io::tum::read_tum(path)?;
                let datum = datum.with_context(|| format!("{}: no datum line (# vinept ENU datum lat lon alt: …), so it cannot be placed on the ground truth", path.display()))?;
                let side = args.camera_side.map(|side| match side {
                    CameraSide::Left => Side::Left,
                    CameraSide::Right => Side::Right,
                });
                rows_by_trajectory(&truth, &poses, datum, side).with_context(rows_of)?
            }
            None => rows_by_number(&truth).with_context(rows_of)?,
        };
        let scores = evaluate_by_rows(&estimated, &truth, gates, order, args.rows as usize).with_context(|| against.clone())?;
        (serde_json::to_value(&scores)?, scores.table(args.markdown))
    } else {
        let scores = evaluate_map(&estimated, &truth, gates).with_context(|| against.clone())?;
        (serde_json::to_value(&scores)?, scores.table(args.markdown))
    };
    if args.json {
        value["map"] = args.map.display().to_string().into();
        value["ground_truth"] = args.gt.display().to_string().into();
        value["trajectory"] = args.trajectory.map(|t| t.display().to_string()).into();
        println!("{}", serde_json::to_string_pretty(&value)?);
    } else {
        println!("{against}{}", if args.markdown { "\n" } else { "" });
        print!("{table}");
    }
    Ok(())
}

fn eval_trajectory_command(trajectory: &std::path::Path, gt: &std::path::Path, json: bool) -> Result<()> {
    let (estimate_datum, estimate) = vinept::io::tum::read_tum(trajectory)?;
    let (reference_datum, reference) = vinept::io::tum::read_tum(gt)?;
    if estimate_datum.is_some() != reference_datum.is_some() {
        eprintln!("vinept: warning: only one of the trajectories names its datum; both are taken to be in the same ENU frame");
    }
    let e = vinept::eval::trajectory::trajectory_error(&estimate, estimate_datum, &reference, reference_datum).with_context(|| format!("{} against {}", trajectory.display(), gt.display()))?;
    if json {
        println!("{}", serde_json::to_string_pretty(&e)?);
    } else {
        println!("{} against {}: {} poses ({} outside the reference's time span)", trajectory.display(), gt.display(), e.poses, e.outside_reference);
        println!("  horizontal RMSE {:.4} m, mean {:.4}, median {:.4}, p90 {:.4}, max {:.4}", e.horizontal_rmse, e.horizontal_mean, e.horizontal_median, e.horizontal_p90, e.horizontal_max);
        println!("  vertical RMSE {:.4} m, heading RMSE {:.3}°", e.vertical_rmse, e.heading_rmse_deg);
    }
    Ok(())
}

fn detect_command(config: &Config, inputs: &[PathBuf], model: &std::path::Path, confidence: Option<f32>, options: vinept::detect::DetectOptions) -> Result<()> {
    use vinept::perception::segmenter::{Segmenter, SegmenterOptions};
    let p = &config.perception;
    let confidence = confidence.unwrap_or(p.confidence_threshold as f32);
    if !(confidence.is_finite() && (0.0..=1.0).contains(&confidence)) {
        bail!("--confidence {confidence}: must lie in [0, 1]");
    }
    let library = perception_library(model)?;
    let mut segmenter = Segmenter::load(model, &library, SegmenterOptions { confidence, iou: p.iou_threshold as f32, allowed_classes: p.allowed_classes.clone(), ..Default::default() })?;
    let bar = phase_bar(6);
    let report = vinept::detect::detect(&mut segmenter, inputs, &options, |done, total| show_phase(&bar, "detect", done as u64, total as u64))?;
    bar.finish_and_clear();
    let counts: Vec<String> = report.detections.iter().map(|(class, n)| format!("{n} {class}")).collect();
    println!("{} images: {} at confidence ≥ {confidence}", report.images, counts.join(", "));
    for path in &report.written {
        if path.extension().is_some_and(|e| e == "json") {
            println!("  wrote {}", path.display());
        }
    }
    if options.annotate {
        println!("  wrote {} annotated images into {}", report.images, options.out.join("annotated").display());
    }
    Ok(())
}

fn eval_coco_command(results: &std::path::Path, gt: &std::path::Path, json: bool) -> Result<()> {
    use vinept::eval::perception::detection::IouType;
    use vinept::eval::perception::formats::{coco_summary, read_coco_ground_truth, read_coco_results};
    let images = read_coco_ground_truth(gt)?;
    let found = read_coco_results(results, &images)?;
    let [boxes, masks] = [IouType::Bbox, IouType::Segm].map(|t| coco_summary(&images, &found, t));
    if json {
        println!("{}", serde_json::to_string_pretty(&serde_json::json!({"images": images.len(), "bbox": boxes, "segm": masks}))?);
        return Ok(());
    }
    let cell = |v: Option<f64>| v.map_or("–".to_string(), |v| format!("{v:.3}"));
    println!("{} against {}: {} images", results.display(), gt.display(), images.len());
    println!("| class | box AP50 | box AP | mask AP50 | mask AP |\n|---|---:|---:|---:|---:|");
    let rows = boxes.per_class.iter().map(|(c, b)| (c.name(), *b, masks.per_class[c])).chain([("all", boxes.all, masks.all)]);
    for (name, b, m) in rows {
        println!("| {name} | {} | {} | {} | {} |", cell(b.ap50), cell(b.ap), cell(m.ap50), cell(m.ap));
    }
    Ok(())
}

fn eval_mot_command(tracker: &std::path::Path, gt: &std::path::Path, json: bool) -> Result<()> {
    use vinept::eval::perception::formats::{mot_hota, read_mot};
    let scores = mot_hota(&read_mot(gt)?, &read_mot(tracker)?)?.scores();
    if json {
        println!("{}", serde_json::to_string_pretty(&scores)?);
    } else {
        println!("{} against {}", tracker.display(), gt.display());
        println!("  HOTA {:.3}, DetA {:.3}, AssA {:.3}, LocA {:.3}", 100.0 * scores.hota, 100.0 * scores.det_a, 100.0 * scores.ass_a, 100.0 * scores.loc_a);
    }
    Ok(())
}

fn regression_command(config: &Config, spec_path: &std::path::Path, full: bool, options: vinept::regression::RegressionOptions) -> Result<()> {
    use vinept::regression::{run_campaign, table, RegressionSpec};
    let spec = RegressionSpec::from_file(spec_path)?;
    let campaigns = if full { &spec.full } else { &spec.campaigns };
    if campaigns.is_empty() {
        bail!("{}: no {} campaigns", spec_path.display(), if full { "[[full]]" } else { "[[campaign]]" });
    }
    let bar = phase_bar(28);
    let progress = |name: &str, phase: &'static str, done: u64, total: u64| show_phase(&bar, &format!("{name} {phase}"), done, total);
    let mut outcomes = Vec::new();
    for campaign in campaigns {
        let outcome = run_campaign(config, campaign, &options, &progress).with_context(|| format!("regression campaign {:?}", campaign.name))?;
        bar.suspend(|| println!("{}: {} {}, mapped and scored in {:.0} s", outcome.name, outcome.source, outcome.recording.display(), outcome.wall_s));
        outcomes.push(outcome);
    }
    bar.finish_and_clear();
    let checks: Vec<_> = outcomes.iter().flat_map(|o| o.checks.clone()).collect();
    let summary = options.out.join("regression.json");
    vinept::output::write_atomic(&summary, serde_json::to_string_pretty(&serde_json::json!({"spec": spec_path, "full": full, "campaigns": outcomes}))?.as_bytes())
        .with_context(|| format!("writing {}", summary.display()))?;
    print!("{}", table(&checks));
    println!("  wrote {}", summary.display());
    let failed = checks.iter().filter(|c| !c.passed).count();
    if failed > 0 {
        bail!("{failed} of {} figures beyond their limits in {}", checks.len(), spec_path.display());
    }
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
        Command::Regression { spec, full, model, cache, out } => {
            let library = perception_library(&model)?;
            regression_command(&config, &spec, full, vinept::regression::RegressionOptions { model, library, cache, out })
        }
        Command::Inspect { campaign, json, topics } => inspect_command(&config, &campaign, json, topics),
        Command::Perceive { campaign, model, out, annotate, annotate_every, topics } => perceive_command(&config, &campaign, &model, out, annotate.map(|dir| (dir, annotate_every)), topics),
        Command::Eval { what: None, map, gt, gt_datum, by_rows, rows, trajectory, camera_side, json, markdown } => match (map, gt) {
            (Some(map), Some(gt)) => eval_map_command(&config, EvalMapArgs { map, gt, gt_datum, by_rows, rows, trajectory, camera_side, json, markdown }),
            _ => bail!("vinept eval needs a MAP and --gt FILE (or a subcommand: perception, trajectory, coco, mot)"),
        },
        Command::Eval { what: Some(EvalCommand::Trajectory { trajectory, gt, json }), .. } => eval_trajectory_command(&trajectory, &gt, json),
        Command::Eval { what: Some(EvalCommand::Coco { results, gt, json }), .. } => eval_coco_command(&results, &gt, json),
        Command::Eval { what: Some(EvalCommand::Mot { tracker, gt, json }), .. } => eval_mot_command(&tracker, &gt, json),
        Command::Eval { what: Some(EvalCommand::Perception { campaigns, model, out, gt_topic, gt, confidence, min_area, every, export, topics }), .. } => {
            eval_perception_command(&config, EvalPerceptionArgs { campaigns, model, out, gt_topic, gt, confidence, min_area, every, export, topics })
        }
        Command::Eval { what: Some(EvalCommand::Ablation { campaigns, gt, out, model }), .. } => eval_ablation_command(&config, &campaigns, &gt, &out, &model),
        Command::Preview { campaigns, at, out } => preview_command(&config, &campaigns, at, &out),
        Command::Detect { inputs, model, out, annotate, confidence, images } => {
            detect_command(&config, &inputs, &model, confidence, vinept::detect::DetectOptions { out, annotate, images, limits: config.input.stream().limits })
        }
        Command::Map { campaign, model, out, observations, trajectory_only, gt, no_rd, no_rc, no_refinement, no_factor, topics } => {
            let config = ablate(config, no_rd, no_rc, no_refinement, &no_factor);
            map_command(&config, MapArgs { campaign, model, out, observations, trajectory_only, gt, topics })
        }
        Command::Simulate { campaigns, out, seed, layout, season, export_yolo, every, label_min_area, label_min_visibility, randomise, no_recording, errors } => {
            let label = vinept::sim::export::LabelRule { min_area: label_min_area, min_visibility: label_min_visibility };
            simulate_command(&config, SimulateArgs { campaigns, out, seed, layout, season, export_yolo, every, label, randomise, no_recording, errors })
        }
    }
}

/// The error and its causes on one line, each cause once: the library's errors already name
/// their source in their own message (for callers that print only that), so a cause whose text
/// the line holds already is not repeated.
fn error_line(e: &anyhow::Error) -> String {
    e.chain().skip(1).fold(e.to_string(), |mut line, cause| {
        let cause = cause.to_string();
        if !line.contains(&cause) {
            line = format!("{line}: {cause}");
        }
        line
    })
}

fn main() -> ExitCode {
    // A reader that closes the pipe (`vinept inspect X | head -1`) ends the command quietly, as
    // it ends `cat`, instead of a panic in the next print.
    #[cfg(unix)]
    // SAFETY: restoring the default disposition of one signal before any thread is started.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    // Before any thread starts, so that every thread inherits the blocked signals.
    vinept::output::temporary::clean_up_on_termination();
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("vinept: error: {}", error_line(&e));
            ExitCode::FAILURE
        }
    }
}
