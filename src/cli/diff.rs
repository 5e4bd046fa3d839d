//! `vinept diff`: what changed between two maps of one vineyard.

use std::path::PathBuf;

use anyhow::{Context, Result};
use vinept::config::Config;
use vinept::mapping::rows::RowParams;
use vinept::output::diff_files::{write_diff, DiffInputs};
use vinept::output::set::OutputSet;
use vinept::seasons::diff::{diff, Change, DiffParams};
use vinept::seasons::CLASSES;

use super::args::{map_names, SeasonArgs};

/// What changed between two maps of one vineyard (two campaigns, or a survey and a campaign):
/// each landmark unchanged, moved (farther than the two points' σ and [seasons] moved_min
/// explain), removed, added, or outside what the other campaign mapped. The new map's datum
/// offset is estimated first. Writes into DIR diff.geojson (a `change` property on every
/// landmark), diff.csv, diff.png (row by row, the old map above the new with the changes
/// marked) and run_report.json, as a set, and prints the counts.
#[derive(clap::Args)]
pub struct Args {
    /// The earlier map: a vinept map.geojson, or any GeoJSON of points with a class property
    /// (names in [ground_truth]; σ from [seasons] default_sigma where it gives none).
    old: PathBuf,
    /// The later map, in the same form.
    new: PathBuf,
    #[arg(long, value_name = "DIR", default_value = "out/diff")]
    out: PathBuf,
    #[command(flatten)]
    seasons: SeasonArgs,
}

pub fn run(config: &Config, args: Args) -> Result<()> {
    let set = OutputSet::begin(&args.out)?;
    let maps = args
        .seasons
        .read(config, &[args.old.clone(), args.new.clone()])?;
    let params = DiffParams {
        gates: maps.gates,
        moved: maps.moved,
        coverage: config.seasons.coverage,
        lateral: config.seasons.lateral,
        rows: RowParams {
            gap: config.rows.gap,
            min_landmarks: config.rows.min_landmarks,
        },
        align: maps.align,
    };
    let (old, new) = (&maps.maps[0], &maps.maps[1]);
    let found = diff(old, new, &params).with_context(|| {
        format!(
            "the datum offset of {} to {}",
            args.new.display(),
            args.old.display()
        )
    })?;
    let names = map_names(&[args.old.clone(), args.new.clone()]);
    let inputs = DiffInputs {
        old_path: &args.old,
        new_path: &args.new,
        old_name: &names[0],
        new_name: &names[1],
        old,
        new,
        datum: &maps.datum,
    };
    let files = write_diff(set.dir(), &inputs, &found, &params)?;
    let files: Vec<PathBuf> = files.iter().map(|f| set.final_path(f)).collect();
    set.commit()?;
    println!(
        "{} ({} landmarks) → {} ({} landmarks)",
        args.old.display(),
        old.len(),
        args.new.display(),
        new.len()
    );
    match &found.alignment {
        Some(a) => println!(
            "  datum offset of the new map: east {:+.3} ± {:.3} m, north {:+.3} ± {:.3} m ({} landmarks; the next best shift {})",
            a.offset[0], a.sigma[0], a.offset[1], a.sigma[1], a.support, a.runner_up
        ),
        None => println!("  datums taken as they are (--no-align)"),
    }
    println!("  class  unchanged  moved  removed  added  outside");
    for class in CLASSES {
        let n = |c| found.count(class, c);
        println!(
            "  {:<5}  {:>9}  {:>5}  {:>7}  {:>5}  {:>7}",
            class.name(),
            n(Change::Unchanged),
            n(Change::Moved),
            n(Change::Removed),
            n(Change::Added),
            n(Change::Outside)
        );
    }
    for f in &files {
        println!("  wrote {}", f.display());
    }
    Ok(())
}
