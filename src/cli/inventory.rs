//! `vinept inventory`: per row the trunks and poles of a map in order, the vine spacing and the
//! gaps where a vine is missing.

use std::path::PathBuf;

use anyhow::{bail, Result};
use nalgebra::Vector2;
use vinept::config::Config;
use vinept::geo::Datum;
use vinept::inventory::{inventory, InventoryParams, RowPoint};
use vinept::landmarks::{read_landmarks, PropertyNames};
use vinept::mapping::rows::{assign_rows, RowParams};
use vinept::output::inventory_files::write_inventory;
use vinept::output::set::OutputSet;

/// The vineyard's inventory from a map: per row its trunks and poles in order along the row,
/// the vine spacing, and the gaps where the spacing says a vine is missing (a dead vine to
/// replant, or one the robot did not map). Writes into DIR inventory.csv, inventory_rows.csv,
/// gaps.geojson, inventory.png (each row as a strip) and run_report.json, as a set, and prints
/// the table of rows.
#[derive(clap::Args)]
pub struct Args {
    /// The map: a vinept map.geojson or map.csv, or any GeoJSON of points with a class property
    /// (names in [ground_truth]). Rows come from its row property; without one on every point,
    /// from the map alone ([rows] of the configuration).
    map: PathBuf,
    #[arg(long, value_name = "DIR", default_value = "out/inventory")]
    out: PathBuf,
}

pub fn run(config: &Config, args: Args) -> Result<()> {
    let set = OutputSet::begin(&args.out)?;
    let names: &PropertyNames = &config.ground_truth;
    let points = read_landmarks(&args.map, names, None)?;
    let Some(first) = points.first() else {
        bail!("{}: no map points", args.map.display());
    };
    let datum = Datum(first.position);
    let xy: Vec<Vector2<f64>> = points
        .iter()
        .map(|p| datum.to_enu(&p.position).xy())
        .collect();
    let rows: Vec<Option<u32>> = if points.iter().all(|p| p.row.is_some()) {
        points.iter().map(|p| p.row).collect()
    } else {
        let params = RowParams {
            gap: config.rows.gap,
            min_landmarks: config.rows.min_landmarks,
        };
        assign_rows(&xy, &params).rows
    };
    let row_points: Vec<RowPoint> = points
        .iter()
        .zip(&xy)
        .zip(&rows)
        .filter_map(|((p, xy), row)| {
            row.map(|row| RowPoint {
                id: p.id,
                class: p.class,
                row,
                position: *xy,
            })
        })
        .collect();
    let without_row = points.len() - row_points.len();
    let params = InventoryParams {
        tolerance: config.inventory.tolerance,
        min_trunks: config.inventory.min_trunks,
    };
    let found = inventory(&row_points, &params);
    let files = write_inventory(set.dir(), &args.map, &datum, &found, &params, without_row)?;
    let files: Vec<PathBuf> = files.iter().map(|f| set.final_path(f)).collect();
    set.commit()?;
    println!("{}: {} rows", args.map.display(), found.len());
    println!("row  trunks  poles  gaps  spacing m  length m  irregular");
    for r in &found {
        let spacing = r
            .vine_spacing
            .map_or_else(|| "-".to_string(), |s| format!("{s:.2}"));
        println!(
            "{:>3}  {:>6}  {:>5}  {:>4}  {:>9}  {:>8.1}  {:>9}",
            r.row, r.trunks, r.poles, r.gaps, spacing, r.length, r.irregular
        );
    }
    if without_row > 0 {
        eprintln!("vinept: warning: {without_row} map points stand in no row (strays between rows): left out");
    }
    for f in &files {
        println!("  wrote {}", f.display());
    }
    Ok(())
}
