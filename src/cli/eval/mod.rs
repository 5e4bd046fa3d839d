//! `vinept eval`: a map scored against surveyed ground truth, or one stage against its own.

mod ablation;
mod calibration;
mod changes;
mod formats;
mod gaps;
mod perception;

use std::path::PathBuf;

use anyhow::{Context, Result};
use vinept::config::Config;
use vinept::eval::map::{
    evaluate_by_rows, evaluate_map, rows_by_number, rows_by_trajectory, Gates, Side,
};
use vinept::landmarks::{read_landmarks, PropertyNames};

use super::args::{parse_datum, ModelArgs};

/// Score a map against surveyed ground truth: `vinept eval --gt GT MAP`: per class a
/// one-to-one assignment within the gating radius ([eval] of the config), MAE, RMSE, median,
/// p90 and max error, TP%, false positives (duplicates counted) and negatives; with
/// `--by-rows` those of the first N rows traversed (the paper's Table III). Or score a stage:
/// `vinept eval perception …`, `vinept eval trajectory …`; or your own COCO or MOTChallenge
/// files: `vinept eval coco …`, `vinept eval mot …`.
#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct Args {
    #[command(subcommand)]
    what: Option<Stage>,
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
    /// Score only the ground truth the camera saw in at least N frames (the simulator's
    /// `frames_visible` property); estimates matched to the rest count neither way, as the
    /// regression scores its short campaigns.
    #[arg(long, value_name = "N")]
    min_frames_visible: Option<u64>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum CameraSide {
    Left,
    Right,
}

#[derive(clap::Subcommand)]
enum Stage {
    Trajectory(formats::TrajectoryArgs),
    Coco(formats::CocoArgs),
    Mot(formats::MotArgs),
    Perception(perception::Args),
    Ablation(ablation::Args),
    Gaps(gaps::Args),
    Changes(changes::Args),
    Calibration(calibration::Args),
}

impl Args {
    /// The model arguments of the stage that perceives, if it is one.
    pub(super) fn model(&self) -> Option<&ModelArgs> {
        match &self.what {
            Some(Stage::Perception(a)) => Some(&a.model),
            Some(Stage::Ablation(a)) => Some(&a.model),
            _ => None,
        }
    }
}

pub fn run(config: &Config, args: Args) -> Result<()> {
    match args.what {
        Some(Stage::Trajectory(a)) => formats::trajectory(a),
        Some(Stage::Coco(a)) => formats::coco(a),
        Some(Stage::Mot(a)) => formats::mot(a),
        Some(Stage::Perception(a)) => perception::run(config, a),
        Some(Stage::Ablation(a)) => ablation::run(config, a),
        Some(Stage::Gaps(a)) => gaps::run(config, a),
        Some(Stage::Changes(a)) => changes::run(a),
        Some(Stage::Calibration(a)) => calibration::run(a),
        None => score_map(config, args),
    }
}

fn score_map(config: &Config, args: Args) -> Result<()> {
    let (Some(map), Some(gt)) = (args.map.clone(), args.gt.clone()) else {
        anyhow::bail!("vinept eval needs a MAP and --gt FILE (or a subcommand: perception, trajectory, coco, mot, ablation, gaps, calibration)");
    };
    let truth = read_landmarks(&gt, &config.ground_truth, args.gt_datum)?;
    // A vinept map names its properties vinept's way; another file as the ground truth does.
    let estimated = read_landmarks(&map, &PropertyNames::default(), None)
        .or_else(|_| read_landmarks(&map, &config.ground_truth, None))?;
    let gates = Gates {
        pole: config.eval.gate_pole,
        trunk: config.eval.gate_trunk,
    };
    let counted = match args.min_frames_visible {
        Some(n) => {
            let seen = vinept::landmarks::frames_visible(&gt).with_context(|| {
                format!(
                    "--min-frames-visible reads the ground truth's `{}` property",
                    vinept::landmarks::FRAMES_VISIBLE
                )
            })?;
            if seen.len() != truth.len() || seen.iter().any(Option::is_none) {
                anyhow::bail!("{}: --min-frames-visible needs a `{}` property on every landmark (written by `vinept simulate`)", gt.display(), vinept::landmarks::FRAMES_VISIBLE);
            }
            Some(
                seen.iter()
                    .map(|v| v.is_some_and(|v| v >= n))
                    .collect::<Vec<bool>>(),
            )
        }
        None => None,
    };
    let against = format!("{} against {}", map.display(), gt.display());
    if let Some(why) = vinept::eval::map::far_from_truth(&estimated, &truth) {
        eprintln!("vinept: warning: {}: {why}", gt.display());
    }
    let (mut value, table) = if args.by_rows {
        let rows_of = || {
            format!(
                "{} (its row property: {:?})",
                gt.display(),
                config.ground_truth.row
            )
        };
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
        let scores = evaluate_by_rows(
            &estimated,
            &truth,
            gates,
            counted.as_deref(),
            order,
            args.rows as usize,
        )
        .with_context(|| against.clone())?;
        (serde_json::to_value(&scores)?, scores.table(args.markdown))
    } else {
        let scores = evaluate_map(&estimated, &truth, gates, counted.as_deref())
            .with_context(|| against.clone())?;
        (serde_json::to_value(&scores)?, scores.table(args.markdown))
    };
    if args.json {
        value["map"] = map.display().to_string().into();
        value["ground_truth"] = gt.display().to_string().into();
        value["trajectory"] = args
            .trajectory
            .as_ref()
            .map(|t| t.display().to_string())
            .into();
        value["min_frames_visible"] = args.min_frames_visible.into();
        println!("{}", serde_json::to_string_pretty(&value)?);
    } else {
        println!("{against}{}", if args.markdown { "\n" } else { "" });
        print!("{table}");
    }
    Ok(())
}
