//! `vinept eval changes`: a change report against a simulated campaign's changes.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use nalgebra::Vector2;
use vinept::eval::changes::{read_changes, score_changes, Claims};
use vinept::geo::Geodetic;
use vinept::landmarks::{frames_visible, read_json, read_points};

/// A change report (`vinept diff`'s diff.geojson) against the changes of a simulated campaign
/// (`changes` of `<campaign>_truth.json`, the new map's campaign): per kind (removed, moved,
/// added) a one-to-one assignment within --radius, precision and recall. A true change counts
/// where the old map has a landmark within --extent and the new campaign looked (a landmark of
/// its `<campaign>_gt.geojson` within --extent in view for --min-frames frames).
#[derive(clap::Args)]
pub struct Args {
    /// The change report: diff.geojson.
    diff: PathBuf,
    /// The new campaign's truth sidecar, `<campaign>_truth.json` of `vinept simulate`.
    #[arg(long, value_name = "JSON")]
    truth: PathBuf,
    /// The new campaign's ground truth with `frames_visible` (default: the `<campaign>_gt.geojson`
    /// beside the sidecar).
    #[arg(long, value_name = "GEOJSON")]
    gt: Option<PathBuf>,
    /// A claim within this of a true change matches it, m (half the usual vine spacing).
    #[arg(long, default_value_t = 0.5)]
    radius: f64,
    /// How near a true change a mapped or seen landmark must be for it to count, m.
    #[arg(long, default_value_t = 1.5)]
    extent: f64,
    /// Frames a landmark of the new campaign must be in view for its stretch to count as seen.
    #[arg(long, default_value_t = 15)]
    min_frames: u64,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

/// `<campaign>_gt.geojson` beside `<campaign>_truth.json`.
fn gt_beside(truth: &Path) -> Result<PathBuf> {
    let name = truth
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or_default();
    let stem = name.strip_suffix("_truth.json").with_context(|| {
        format!(
            "{}: not a <campaign>_truth.json; give the ground truth with --gt",
            truth.display()
        )
    })?;
    Ok(truth.with_file_name(format!("{stem}_gt.geojson")))
}

pub fn run(args: Args) -> Result<()> {
    for (name, value) in [("--radius", args.radius), ("--extent", args.extent)] {
        if !(value > 0.0 && value.is_finite()) {
            anyhow::bail!("{name} must be positive and finite, got {value}");
        }
    }
    let truth = read_changes(&args.truth)?;
    let gt = match &args.gt {
        Some(gt) => gt.clone(),
        None => gt_beside(&args.truth)?,
    };
    let xy = |g: &Geodetic| -> Vector2<f64> { truth.datum.to_enu(g).xy() };
    let frames = frames_visible(&gt)?;
    let seen: Vec<Vector2<f64>> = read_points(&gt)?
        .iter()
        .zip(&frames)
        .filter(|(_, f)| f.is_some_and(|n| n >= args.min_frames))
        .map(|(p, _)| xy(p))
        .collect();
    if frames.iter().all(Option::is_none) {
        anyhow::bail!(
            "{}: no landmark says its frames_visible; give the simulator's <campaign>_gt.geojson",
            gt.display()
        );
    }
    let report = read_json(&args.diff)?;
    let points = read_points(&args.diff)?;
    let features = report["features"].as_array().map_or(&[][..], Vec::as_slice);
    let mut claims = Claims {
        removed: Vec::new(),
        moved: Vec::new(),
        added: Vec::new(),
        old: Vec::new(),
        seen,
    };
    for (i, (f, p)) in features.iter().zip(&points).enumerate() {
        let properties = &f["properties"];
        let change = properties["change"].as_str().with_context(|| {
            format!(
                "{}: feature {i}: no string property \"change\": not a vinept diff.geojson",
                args.diff.display()
            )
        })?;
        let at = xy(p);
        if properties["old_id"].is_u64() {
            let from = properties["from"].as_array().and_then(|c| {
                Some(Geodetic {
                    lon: c.first()?.as_f64()?,
                    lat: c.get(1)?.as_f64()?,
                    alt: 0.0,
                })
            });
            claims.old.push(from.map_or(at, |g| xy(&g)));
        }
        match change {
            "removed" => claims.removed.push(at),
            "moved" => claims.moved.push(at),
            "added" => claims.added.push(at),
            _ => {}
        }
    }
    let scores = score_changes(&claims, &truth, args.radius, args.extent)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&scores)?);
        return Ok(());
    }
    let percent =
        |v: Option<f64>| v.map_or_else(|| "-".to_string(), |v| format!("{:.1} %", v * 100.0));
    println!("{} against {}:", args.diff.display(), args.truth.display());
    println!("change   claimed  true in view  matched  precision  recall");
    for s in &scores {
        let c = &s.scores;
        println!(
            "{:<7}  {:>7}  {:>12}  {:>7}  {:>9}  {:>6}",
            s.change,
            c.estimated,
            c.truth,
            c.matched,
            percent(c.precision),
            percent(c.recall)
        );
    }
    Ok(())
}
