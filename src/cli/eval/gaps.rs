//! `vinept eval gaps`: an inventory's gaps against a simulated layout's missing vines.

use std::path::PathBuf;

use anyhow::Result;
use nalgebra::Vector2;
use vinept::config::Config;
use vinept::eval::gaps::{read_missing_vines, score_places};
use vinept::landmarks::{read_landmarks, read_points, PropertyNames};

/// An inventory's gaps (`vinept inventory`'s gaps.geojson) against the missing vines of a
/// simulated campaign (`<campaign>_truth.json`): a one-to-one assignment within --radius,
/// precision and recall. Only the missing vines within --extent of a landmark of --map count:
/// the stretches of rows the campaign mapped.
#[derive(clap::Args)]
pub struct Args {
    /// The gaps: GeoJSON points (gaps.geojson).
    gaps: PathBuf,
    /// The campaign's truth sidecar, `<campaign>_truth.json` of `vinept simulate`.
    #[arg(long, value_name = "JSON")]
    truth: PathBuf,
    /// The map the inventory was made from (its landmarks mark the stretches mapped).
    #[arg(long, value_name = "MAP")]
    map: PathBuf,
    /// A gap within this of a missing vine matches it, m (half the usual vine spacing).
    #[arg(long, default_value_t = 0.5)]
    radius: f64,
    /// A missing vine counts when a mapped landmark stands within this, m (under a row spacing).
    #[arg(long, default_value_t = 1.5)]
    extent: f64,
    /// Print JSON instead of a line.
    #[arg(long)]
    json: bool,
}

pub fn run(config: &Config, args: Args) -> Result<()> {
    for (name, value) in [("--radius", args.radius), ("--extent", args.extent)] {
        if !(value > 0.0 && value.is_finite()) {
            anyhow::bail!("{name} must be positive and finite, got {value}");
        }
    }
    let (datum, missing) = read_missing_vines(&args.truth)?;
    let to_xy = |g: &vinept::geo::Geodetic| -> Vector2<f64> { datum.to_enu(g).xy() };
    let estimated: Vec<Vector2<f64>> = read_points(&args.gaps)?.iter().map(to_xy).collect();
    let mapped: Vec<Vector2<f64>> = read_landmarks(&args.map, &PropertyNames::default(), None)
        .or_else(|_| read_landmarks(&args.map, &config.ground_truth, None))?
        .iter()
        .map(|p| to_xy(&p.position))
        .collect();
    let s = score_places(&estimated, &missing, &mapped, args.radius, args.extent)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&s)?);
        return Ok(());
    }
    let percent =
        |v: Option<f64>| v.map_or_else(|| "-".to_string(), |v| format!("{:.1} %", v * 100.0));
    println!(
        "{} against {}: {} gaps, {} missing vines on the mapped stretches, {} matched within {} m; precision {}, recall {}{}",
        args.gaps.display(),
        args.truth.display(),
        s.estimated,
        s.truth,
        s.matched,
        s.radius,
        percent(s.precision),
        percent(s.recall),
        s.mean_error.map_or_else(String::new, |e| format!(", mean error {e:.3} m"))
    );
    Ok(())
}
