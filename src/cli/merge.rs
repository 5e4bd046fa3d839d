//! `vinept merge`: one map from several campaigns' maps of one vineyard.

use std::path::PathBuf;

use anyhow::{Context, Result};
use nalgebra::Vector2;
use vinept::config::Config;
use vinept::mapping::rows::{assign_rows, RowParams};
use vinept::output::merge_files::{write_merge, MergeInput};
use vinept::output::set::OutputSet;
use vinept::seasons::merge::{merge, MergeFrame, MergeParams};

use super::args::{map_names, SeasonArgs};

/// One map from several campaigns' maps of one vineyard, oldest first: each map's datum offset
/// estimated, its landmarks associated with those merged before (class by class, within
/// [seasons] gate_pole / gate_trunk) and fused by their σ; a landmark that moved takes the later
/// map's point. Writes into DIR map.geojson (with `maps` and `sources`: which campaigns saw each
/// landmark), map.csv, map.png and run_report.json, as a set: a map every other command reads.
#[derive(clap::Args)]
pub struct Args {
    /// The maps, oldest first: vinept map.geojson files, or any GeoJSON of points with a class
    /// property. Each is named in `sources` by its folder (out/february_short/map.geojson:
    /// february_short), with the folders above it that tell two maps apart.
    #[arg(required = true, num_args = 2..)]
    maps: Vec<PathBuf>,
    #[arg(long, value_name = "DIR", default_value = "out/merged")]
    out: PathBuf,
    /// The merged map's frame: the mean of the maps' datums (each campaign's datum error
    /// averaged), or the first map's.
    #[arg(long, value_enum, default_value_t = MergeFrame::Mean)]
    frame: MergeFrame,
    #[command(flatten)]
    seasons: SeasonArgs,
}

pub fn run(config: &Config, args: Args) -> Result<()> {
    let set = OutputSet::begin(&args.out)?;
    let maps = args.seasons.read(config, &args.maps)?;
    let params = MergeParams {
        gates: maps.gates,
        moved: maps.moved,
        align: maps.align,
        frame: args.frame,
    };
    let merged = merge(&maps.maps, &params).map_err(|(k, e)| {
        anyhow::Error::new(e).context(format!(
            "the datum offset of {} to the maps before it",
            args.maps[k].display()
        ))
    })?;
    let names = map_names(&args.maps);
    let inputs: Vec<MergeInput<'_>> = args
        .maps
        .iter()
        .zip(names)
        .map(|(path, name)| MergeInput { path, name })
        .collect();
    let xy: Vec<Vector2<f64>> = merged.landmarks.iter().map(|l| l.enu.xy()).collect();
    let rows = assign_rows(
        &xy,
        &RowParams {
            gap: config.rows.gap,
            min_landmarks: config.rows.min_landmarks,
        },
    )
    .rows;
    let files = write_merge(set.dir(), &inputs, &maps.datum, &merged, &rows, &params)
        .context("writing the merged map")?;
    let files: Vec<PathBuf> = files.iter().map(|f| set.final_path(f)).collect();
    set.commit()?;
    println!("map                              landmarks  fused  joined  moved  datum offset east, north (m)");
    for (input, m) in inputs.iter().zip(&merged.maps) {
        let offset = m.alignment.map_or_else(
            || "-".to_string(),
            |a| {
                format!(
                    "{:+.3} ± {:.3}, {:+.3} ± {:.3}",
                    a.offset[0], a.sigma[0], a.offset[1], a.sigma[1]
                )
            },
        );
        println!(
            "{:<32} {:>9}  {:>5}  {:>6}  {:>5}  {offset}",
            input.name, m.landmarks, m.fused, m.joined, m.moved
        );
    }
    println!(
        "{} landmarks; the frame moved {:+.3} m east, {:+.3} m north from the first map's",
        merged.landmarks.len(),
        merged.frame_shift.x,
        merged.frame_shift.y
    );
    for f in &files {
        println!("  wrote {}", f.display());
    }
    Ok(())
}
