//! `vinept eval trajectory|coco|mot`: files of other tools' formats scored as those tools do.

use std::path::PathBuf;

use anyhow::{Context, Result};
use vinept::eval::perception::detection::IouType;
use vinept::eval::perception::formats::{
    coco_summary, mot_hota, read_coco_ground_truth, read_coco_results, read_mot,
};

/// A trajectory against a reference (e.g. the simulator's <campaign>_trajectory.tum): the
/// horizontal RMSE, mean, median, p90 and max, vertical RMSE and heading RMSE, without
/// alignment (datums from vinept's TUM comment line are reconciled through WGS84).
#[derive(clap::Args)]
pub struct TrajectoryArgs {
    /// The estimated trajectory (a vinept trajectory.tum, or any TUM file).
    trajectory: PathBuf,
    /// The reference trajectory (TUM).
    #[arg(long, value_name = "TUM")]
    gt: PathBuf,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

/// A segmenter's COCO results against COCO ground truth (categories trunk and pole), as
/// pycocotools' COCOeval computes it: per class box and mask AP50 and AP50:95.
#[derive(clap::Args)]
pub struct CocoArgs {
    /// The results list (`image_id`, `category_id`, `bbox`, `score`, `segmentation`).
    results: PathBuf,
    /// The ground truth (`images`, `categories`, `annotations` with polygons or RLE).
    #[arg(long, value_name = "JSON")]
    gt: PathBuf,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

/// A tracker's MOTChallenge output against MOTChallenge ground truth (one sequence, one
/// class), as TrackEval computes it: HOTA, DetA, AssA, LocA.
#[derive(clap::Args)]
pub struct MotArgs {
    /// The tracker's file (`frame,id,x,y,w,h,conf,…`).
    tracker: PathBuf,
    /// The ground truth (`frame,id,x,y,w,h,conf,class,visibility`; conf 0 = not evaluated).
    #[arg(long, value_name = "TXT")]
    gt: PathBuf,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

pub fn trajectory(args: TrajectoryArgs) -> Result<()> {
    let TrajectoryArgs {
        trajectory,
        gt,
        json,
    } = args;
    let (estimate_datum, estimate) = vinept::io::tum::read_tum(&trajectory)?;
    let (reference_datum, reference) = vinept::io::tum::read_tum(&gt)?;
    if estimate_datum.is_some() != reference_datum.is_some() {
        eprintln!("vinept: warning: only one of the trajectories names its datum; both are taken to be in the same ENU frame");
    }
    let e = vinept::eval::trajectory::trajectory_error(
        &estimate,
        estimate_datum,
        &reference,
        reference_datum,
    )
    .with_context(|| format!("{} against {}", trajectory.display(), gt.display()))?;
    if json {
        println!("{}", serde_json::to_string_pretty(&e)?);
    } else {
        println!(
            "{} against {}: {} poses ({} outside the reference's time span)",
            trajectory.display(),
            gt.display(),
            e.poses,
            e.outside_reference
        );
        println!(
            "  horizontal RMSE {:.4} m, mean {:.4}, median {:.4}, p90 {:.4}, max {:.4}",
            e.horizontal_rmse,
            e.horizontal_mean,
            e.horizontal_median,
            e.horizontal_p90,
            e.horizontal_max
        );
        println!(
            "  vertical RMSE {:.4} m, heading RMSE {:.3}°",
            e.vertical_rmse, e.heading_rmse_deg
        );
    }
    Ok(())
}

pub fn coco(args: CocoArgs) -> Result<()> {
    let CocoArgs { results, gt, json } = args;
    let images = read_coco_ground_truth(&gt)?;
    let found = read_coco_results(&results, &images)?;
    let [boxes, masks] = [IouType::Bbox, IouType::Segm].map(|t| coco_summary(&images, &found, t));
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(
                &serde_json::json!({"images": images.len(), "bbox": boxes, "segm": masks})
            )?
        );
        return Ok(());
    }
    let cell = |v: Option<f64>| v.map_or("–".to_string(), |v| format!("{v:.3}"));
    println!(
        "{} against {}: {} images",
        results.display(),
        gt.display(),
        images.len()
    );
    println!("| class | box AP50 | box AP | mask AP50 | mask AP |\n|---|---:|---:|---:|---:|");
    let rows = boxes
        .per_class
        .iter()
        .map(|(c, b)| (c.name(), *b, masks.per_class[c]))
        .chain([("all", boxes.all, masks.all)]);
    for (name, b, m) in rows {
        println!(
            "| {name} | {} | {} | {} | {} |",
            cell(b.ap50),
            cell(b.ap),
            cell(m.ap50),
            cell(m.ap)
        );
    }
    Ok(())
}

pub fn mot(args: MotArgs) -> Result<()> {
    let MotArgs { tracker, gt, json } = args;
    let scores = mot_hota(&read_mot(&gt)?, &read_mot(&tracker)?)?.scores();
    if json {
        println!("{}", serde_json::to_string_pretty(&scores)?);
    } else {
        println!("{} against {}", tracker.display(), gt.display());
        println!(
            "  HOTA {:.3}, DetA {:.3}, AssA {:.3}, LocA {:.3}",
            100.0 * scores.hota,
            100.0 * scores.det_a,
            100.0 * scores.ass_a,
            100.0 * scores.loc_a
        );
    }
    Ok(())
}
