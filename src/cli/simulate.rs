//! `vinept simulate`: synthetic campaigns and training datasets.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use vinept::config::Config;
use vinept::sim::campaign::{CampaignSpec, Purpose, Season};
use vinept::sim::errors::ErrorSpec;
use vinept::sim::export::{Dataset, DatasetOptions, LabelRule};
use vinept::sim::sensors::Receiver;

use super::args::parse_share;
use super::progress::frame_bar;

/// Simulate campaigns: each a ROS 2 MCAP (RGB-D, IMU/AHRS, magnetometer, RTK-GPS, static
/// transforms, ground-truth instance masks) beside its ground truth (`<name>_gt.geojson`,
/// `<name>_trajectory.tum`); optionally a YOLO-seg dataset and MOTChallenge ground truth.
#[derive(clap::Args)]
pub struct Args {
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
    /// Override the campaigns' GNSS receiver ([gnss] receiver): `rtk` (fixed to centimetres,
    /// float episodes, outages), `single` (single-point: an error of about a metre that wanders
    /// over minutes) or `off` (no fixes recorded).
    #[arg(long, value_enum)]
    gnss: Option<Receiver>,
    /// Write an ultralytics YOLO-seg dataset (images, polygon labels, data.yaml; train/val/test
    /// split) and MOTChallenge tracking ground truth of all the campaigns into DIR.
    #[arg(long, value_name = "DIR")]
    export_yolo: Option<PathBuf>,
    /// With --export-yolo: one training image every N camera frames.
    #[arg(long, value_name = "N", default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..))]
    every: u64,
    /// With --export-yolo: label a landmark only when it shows at least this many pixels
    /// (smaller ones are "ignore" in the tracking ground truth).
    #[arg(long, value_name = "PX", default_value_t = LabelRule::default().min_area, requires = "export_yolo")]
    label_min_area: u32,
    /// With --export-yolo: label a landmark only when at least this share of its unoccluded
    /// silhouette is visible.
    #[arg(long, value_name = "SHARE", default_value_t = LabelRule::default().min_visibility, value_parser = parse_share, requires = "export_yolo")]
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
    errors: Option<Box<ErrorSpec>>,
}

fn parse_errors(s: &str) -> Result<Box<ErrorSpec>, String> {
    ErrorSpec::from_argument(s).map(Box::new)
}

pub fn run(config: &Config, args: Args) -> Result<()> {
    // Every campaign file is read and checked before anything is simulated.
    let mut specs = Vec::new();
    if args.campaigns.is_empty() {
        let mut spec = CampaignSpec::default();
        if let Some(layout) = &args.layout {
            spec.name = layout
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or(spec.name);
        }
        specs.push(spec);
    }
    for path in &args.campaigns {
        specs.push(CampaignSpec::from_file(path)?);
    }
    for spec in &mut specs {
        spec.seed = args.seed.unwrap_or(spec.seed);
        spec.season = args.season.unwrap_or(spec.season);
        spec.gnss.receiver = args.gnss.unwrap_or(spec.gnss.receiver);
        spec.layout = args.layout.clone().or(spec.layout.take());
        if let Some(errors) = &args.errors {
            spec.errors = (**errors).clone();
        }
        if args.export_yolo.is_some() && spec.purpose == Some(Purpose::Evaluation) {
            bail!("{}: an evaluation campaign (purpose = \"evaluation\") is never exported for training: its scores would be on training data", spec.name);
        }
    }
    let mut names: Vec<&str> = specs.iter().map(|s| s.name.as_str()).collect();
    names.sort();
    if names.windows(2).any(|w| w[0] == w[1]) {
        bail!(
            "two campaigns share the name {:?}: their outputs would overwrite each other",
            names
                .windows(2)
                .find(|w| w[0] == w[1])
                .map(|w| w[0])
                .unwrap_or_default()
        );
    }
    let recording_path = |name: &str| -> Option<PathBuf> {
        if args.no_recording {
            return None;
        }
        Some(match &args.out {
            Some(out) if specs.len() == 1 && out.extension().is_some_and(|e| e == "mcap") => {
                out.clone()
            }
            Some(dir) => dir.join(format!("{name}.mcap")),
            None => PathBuf::from("campaigns/generated").join(format!("{name}.mcap")),
        })
    };
    let mut dataset = match &args.export_yolo {
        Some(dir) => Some(Dataset::create(
            dir,
            DatasetOptions {
                every: args.every,
                label: LabelRule {
                    min_area: args.label_min_area,
                    min_visibility: args.label_min_visibility,
                },
                randomise: args.randomise,
                ..Default::default()
            },
        )?),
        None => None,
    };
    for spec in &specs {
        let recording = recording_path(&spec.name);
        if let Some(dir) = recording
            .as_ref()
            .and_then(|p| p.parent())
            .filter(|d| !d.as_os_str().is_empty())
        {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        let bar = frame_bar(&spec.name, 0);
        let progress = |done: u64, total: u64| {
            bar.set_length(total);
            bar.set_position(done);
        };
        let started = std::time::Instant::now();
        let options = vinept::sim::SimOptions {
            recording,
            dataset: dataset.as_mut(),
            progress: Some(&progress),
            survey: config.ground_truth.clone(),
        };
        let report = vinept::sim::simulate(spec, options)?;
        bar.finish_and_clear();
        let elapsed = started.elapsed().as_secs_f64();
        println!(
            "{}: {:.1} s of traverse, {} camera frames, {} landmarks, simulated in {:.1} s",
            spec.name, report.duration_s, report.camera_frames, report.landmarks, elapsed
        );
        let ch = &spec.changes;
        let asked = [ch.vines_removed, ch.posts_moved, ch.posts_added].map(|n| n as usize);
        if report.changes_made != asked {
            eprintln!(
                "vinept: warning: {}: [changes] asked for {} vines removed, {} posts moved, {} added; the camera's view held enough for {}, {}, {} (within_m = {} m): {}_truth.json lists those made",
                spec.name, asked[0], asked[1], asked[2], report.changes_made[0], report.changes_made[1], report.changes_made[2], ch.within_m, spec.name
            );
        }
        if let Some(mcap) = &report.mcap {
            let size = std::fs::metadata(mcap).map(|m| m.len()).unwrap_or(0);
            println!("  wrote {} ({:.1} MB)", mcap.display(), size as f64 / 1e6);
            for path in report
                .ground_truth
                .iter()
                .chain(&report.exact_ground_truth)
                .chain(&report.truth)
                .chain(&report.trajectory)
            {
                println!("  wrote {}", path.display());
            }
            for (topic, n) in &report.messages {
                println!("    {topic:<40} {n}");
            }
        }
    }
    if let Some(dataset) = dataset {
        let report = dataset.finish()?;
        let images: Vec<String> = report
            .images
            .iter()
            .map(|(split, n)| {
                format!(
                    "{n} {}",
                    serde_json::to_value(split)
                        .ok()
                        .and_then(|v| v.as_str().map(String::from))
                        .unwrap_or_default()
                )
            })
            .collect();
        let labels: Vec<String> = report
            .labels
            .iter()
            .map(|(class, n)| format!("{n} {}", class.name()))
            .collect();
        println!(
            "dataset {}: images {}; labels {}; {} tracking sequences",
            report.root.display(),
            images.join(", "),
            labels.join(", "),
            report.sequences.len()
        );
    }
    Ok(())
}
