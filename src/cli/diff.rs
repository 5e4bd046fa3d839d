//! `vinept diff`: what changed between two maps of one vineyard.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use vinept::config::Config;
use vinept::geo::Datum;
use vinept::io::tum::{read_tum, TumPose};
use vinept::mapping::rows::RowParams;
use vinept::mapping::CalibrationReport;
use vinept::output::diff_files::{write_diff, DiffInputs, SightlineReport};
use vinept::output::set::OutputSet;
use vinept::seasons::diff::{diff, Change, DiffParams, Side};
use vinept::seasons::recording::{look_along, CameraEstimate};
use vinept::seasons::sightline::{SightParams, Verdict};
use vinept::seasons::CLASSES;

use super::args::{map_names, SeasonArgs, TopicArgs};

/// What changed between two maps of one vineyard (two campaigns, or a survey and a campaign):
/// each landmark unchanged, moved (farther than the two points' σ and [seasons] moved_min
/// explain), removed, added, or outside what the other campaign mapped. The new map's datum
/// offset is estimated first. Writes into DIR diff.geojson (a `change` property on every
/// landmark), diff.csv, diff.png (row by row, the old map above the new with the changes
/// marked) and run_report.json, as a set, and prints the counts.
///
/// A map holds what its campaign detected. With a campaign's recording, each landmark its map
/// lacks on a stretch it mapped is looked for in its depth frames, along the camera's line of
/// sight to the place; where a trunk or post stands there it is `unmapped` (that campaign's
/// detector missed it), not removed or added; where the frames never saw it well enough,
/// `unconfirmed`. Each recording is also looked at where its own map has a landmark the other
/// lacks or moved: seen clear there, it is `spurious` (that map's false landmark).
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
    /// The new campaign's recording (as `vinept map` read it): each removal is looked for in
    /// its depth frames, and each addition checked, placed by the trajectory.tum beside NEW and
    /// the camera (latency, mount, depth scale) its run_report.json estimated.
    #[arg(long, value_name = "FILE")]
    new_recording: Option<PathBuf>,
    /// The old campaign's recording: each addition is looked for in it, and each removal
    /// checked, placed by the trajectory.tum and run_report.json beside OLD.
    #[arg(long, value_name = "FILE")]
    old_recording: Option<PathBuf>,
    #[command(flatten)]
    topics: TopicArgs,
}

/// A recording to look at, with the trajectory and the camera calibration of its campaign's map.
struct Recording {
    side: Side,
    path: PathBuf,
    trajectory_path: PathBuf,
    trajectory: Vec<TumPose>,
    datum: Datum,
    camera: CameraEstimate,
}

impl Recording {
    /// Everything a recording needs, checked before any work: the file, and the map folder's
    /// trajectory with its datum.
    fn check(side: Side, path: &Path, map: &Path) -> Result<Recording> {
        if !path.is_file() {
            bail!("{}: no such recording", path.display());
        }
        let folder = map.parent().unwrap_or(Path::new("."));
        let trajectory_path = folder.join("trajectory.tum");
        if !trajectory_path.is_file() {
            bail!(
                "{}: no trajectory.tum beside the map; a recording needs the map's folder as `vinept map` writes it",
                trajectory_path.display()
            );
        }
        let (datum, trajectory) = read_tum(&trajectory_path)?;
        let Some(datum) = datum else {
            bail!(
                "{}: no datum line (`# vinept ENU datum …`): the trajectory's frame is unknown",
                trajectory_path.display()
            );
        };
        Ok(Recording {
            side,
            path: path.to_path_buf(),
            camera: camera_estimate(&folder.join("run_report.json"))?,
            trajectory_path,
            trajectory,
            datum,
        })
    }
}

/// The camera as the map run estimated it (`mapping.calibration`: the time offset, the mount's
/// rotation and translation, the depth scale), each nominal where it estimated none (the
/// calibration switched off, or no run report).
fn camera_estimate(report: &Path) -> Result<CameraEstimate> {
    let mut camera = CameraEstimate::default();
    if !report.is_file() {
        return Ok(camera);
    }
    let text =
        std::fs::read_to_string(report).with_context(|| format!("reading {}", report.display()))?;
    let calibration = CalibrationReport::from_run_report(&text)
        .with_context(|| format!("{}: mapping.calibration", report.display()))?;
    if let Some(t) = calibration.camera_time_offset {
        camera.time_offset = t.estimate;
    }
    if let Some(r) = calibration.camera_rotation {
        camera.mount_rotation = [r.roll.estimate, r.pitch.estimate, r.yaw.estimate];
    }
    if let Some(t) = calibration.camera_translation {
        camera.mount_translation = [t.x.estimate, t.y.estimate, t.z.estimate];
    }
    if let Some(k) = calibration.depth_scale.map(|k| k.estimate) {
        if !(k.is_finite() && k > 0.0) {
            bail!(
                "{}: mapping.calibration.depth_scale.estimate is {k}, not a positive scale",
                report.display()
            );
        }
        camera.depth_scale = k;
    }
    Ok(camera)
}

pub fn run(config: &Config, args: Args) -> Result<()> {
    let recordings = [
        (Side::Old, &args.old_recording, &args.old),
        (Side::New, &args.new_recording, &args.new),
    ]
    .into_iter()
    .filter_map(|(side, path, map)| path.as_ref().map(|p| Recording::check(side, p, map)))
    .collect::<Result<Vec<_>>>()?;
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
    let mut found = diff(old, new, &params).with_context(|| {
        format!(
            "the datum offset of {} to {}",
            args.new.display(),
            args.old.display()
        )
    })?;
    let sight = sight_params(config);
    let overrides = args.topics.overrides(config);
    let (mut sightlines, mut looks) = (Vec::new(), Vec::new());
    for r in &recordings {
        // A window twice its half-width from a landmark of the campaign's own map would see that
        // landmark.
        let places = found.sight_places(r.side, old, new, 2.0 * sight.half_width);
        // The campaign's trajectory into the frame the maps are compared in: the old map's
        // datum, and for the new campaign the shift its map was given.
        let shift = match (r.side, &found.alignment) {
            (Side::New, Some(a)) => a.offset().push(0.0),
            _ => nalgebra::Vector3::zeros(),
        };
        let trajectory: Vec<TumPose> = r
            .trajectory
            .iter()
            .map(|p| TumPose {
                position: maps.datum.to_enu(&r.datum.to_geodetic(&p.position)) + shift,
                ..p.clone()
            })
            .collect();
        let looked = look_along(
            config,
            &r.path,
            &overrides,
            &trajectory,
            &r.camera,
            &places.iter().map(|p| p.place).collect::<Vec<_>>(),
            &sight,
        )
        .with_context(|| format!("looking at {}", r.path.display()))?;
        let verdicts = |own: bool, v: Option<Verdict>| {
            places
                .iter()
                .zip(&looked.sightings)
                .filter(|(p, s)| p.own == own && v.is_none_or(|v| s.verdict(&sight) == v))
                .count()
        };
        sightlines.push(SightlineReport {
            campaign: match r.side {
                Side::Old => "old",
                Side::New => "new",
            },
            recording: r.path.clone(),
            trajectory: r.trajectory_path.clone(),
            camera: r.camera,
            camera_mount: looked.mount,
            frames: looked.frames,
            frames_looked_at: looked.frames_looked_at,
            places: verdicts(false, None),
            standing: verdicts(false, Some(Verdict::Standing)),
            clear: verdicts(false, Some(Verdict::Clear)),
            unseen: verdicts(false, Some(Verdict::Unseen)),
            own_places: verdicts(true, None),
            own_standing: verdicts(true, Some(Verdict::Standing)),
            own_clear: verdicts(true, Some(Verdict::Clear)),
            own_unseen: verdicts(true, Some(Verdict::Unseen)),
            params: sight,
        });
        looks.push((r.side, places, looked.sightings));
    }
    found.take_sightings(&looks, &sight);
    let names = map_names(&[args.old.clone(), args.new.clone()]);
    let inputs = DiffInputs {
        old_path: &args.old,
        new_path: &args.new,
        old_name: &names[0],
        new_name: &names[1],
        old,
        new,
        datum: &maps.datum,
        sightlines: &sightlines,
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
    for s in &sightlines {
        println!(
            "  looked along {} of the {} campaign's sight lines in {} of its {} frames (camera latency {:.3} s): {} standing, {} clear, {} unseen; and at {} of its own map's points the other lacks or moved: {} standing, {} clear (spurious), {} unseen",
            s.places, s.campaign, s.frames_looked_at, s.frames, s.camera.time_offset, s.standing, s.clear, s.unseen,
            s.own_places, s.own_standing, s.own_clear, s.own_unseen
        );
    }
    println!("  class  unchanged  moved  removed  added  outside  unmapped  unconfirmed  spurious");
    for class in CLASSES {
        let n = |c| found.count(class, c);
        println!(
            "  {:<5}  {:>9}  {:>5}  {:>7}  {:>5}  {:>7}  {:>8}  {:>11}  {:>8}",
            class.name(),
            n(Change::Unchanged),
            n(Change::Moved),
            n(Change::Removed),
            n(Change::Added),
            n(Change::Outside),
            n(Change::Unmapped),
            n(Change::Unconfirmed),
            n(Change::Spurious)
        );
    }
    for f in &files {
        println!("  wrote {}", f.display());
    }
    Ok(())
}

fn sight_params(config: &Config) -> SightParams {
    let s = &config.seasons;
    SightParams {
        heights: (s.sight_heights[0], s.sight_heights[1]),
        half_width: s.sight_half_width,
        range_tolerance: s.sight_range_tolerance,
        max_range: s.sight_max_range,
        min_frames: s.sight_min_frames,
        standing_share: s.sight_standing_share,
    }
}
