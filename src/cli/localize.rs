//! `vinept localize`: a campaign's trajectory against a prior map of trunks and poles.

use std::path::PathBuf;

use anyhow::{Context, Result};
use vinept::config::Config;
use vinept::landmarks::MapFile;
use vinept::localize::{localize_perceived, start_pose, write_localization, GnssUse};
use vinept::mapping::prior_map::{Change, PriorMap};
use vinept::pipeline::{Front, GnssNeed};

use super::args::{campaign_name, RecordingArgs, TopicArgs};
use super::run_set::{perceive_into_set, RunInput};

/// Localise a campaign against a prior map (GeoJSON: a `vinept map` of another season, or a
/// survey): the perception of `vinept map`, each track matched to one of the map's landmarks,
/// bearing–range factors to them in the iSAM2 graph with the IMU, heading, non-holonomic and
/// wheel factors; GNSS optional. Writes into DIR: trajectory.csv / .tum / .geojson,
/// change_hints.geojson (map landmarks passed but never seen, tracks where the map has none),
/// localization.mcap (Foxglove), localization.png, observations.csv and run_report.json (with each keyframe's matches).
#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    recording: RecordingArgs,
    /// The prior map: Point features with a class property (vinept's map.geojson, whose
    /// sigma_e / sigma_n and datum it uses, or a survey's, σ localize.map_sigma).
    #[arg(long, value_name = "GEOJSON")]
    map: PathBuf,
    /// Which of the campaign's GNSS fixes to use: off, as-recorded, or degrade=SIGMA (each fix
    /// moved by a Gauss–Markov error of σ SIGMA m, reported as a single-point fix).
    #[arg(long, value_name = "USE", default_value = "as-recorded", value_parser = parse_gnss)]
    gnss: GnssUse,
    /// Where the rover starts: east and north (m, in the map's ENU frame: its enu_datum, else
    /// its first landmark) and heading (degrees counter-clockwise from east). Needed with
    /// --gnss off; when given, the graph starts there whatever the GNSS, else at the first fix.
    #[arg(long, value_name = "E,N,YAW", value_parser = parse_start, allow_hyphen_values = true)]
    start: Option<(f64, f64, f64)>,
    /// Localise from the observations of an earlier run (its observations.csv) instead of
    /// running the perception stage.
    #[arg(long, value_name = "CSV")]
    observations: Option<PathBuf>,
    /// The seed of degrade=SIGMA's error.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[command(flatten)]
    topics: TopicArgs,
}

impl Args {
    pub(crate) fn model(&self) -> &super::args::ModelArgs {
        &self.recording.model
    }
}

fn parse_gnss(arg: &str) -> Result<GnssUse, String> {
    arg.parse()
}

fn parse_start(arg: &str) -> Result<(f64, f64, f64), String> {
    let [e, n, yaw] = super::args::parse_three(arg, "E,N,YAW")?;
    Ok((e, n, yaw))
}

pub fn run(config: &Config, args: Args) -> Result<()> {
    if args.gnss == GnssUse::Off && args.start.is_none() {
        anyhow::bail!("--gnss off needs --start E,N,YAW: without a fix the localisation starts only from a given pose");
    }
    let file = MapFile::read(&args.map, &config.ground_truth)
        .with_context(|| format!("the prior map (--map {})", args.map.display()))?;
    let datum = file
        .datum()
        .with_context(|| format!("the prior map {} has no landmarks", args.map.display()))?;
    let map = PriorMap::new(config, datum, &file.points, &file.sigmas);
    let start = args
        .start
        .map(|(e, n, yaw)| start_pose(config, &map, e, n, yaw));
    let path = &args.recording.campaign;
    let front = match &args.observations {
        Some(csv) => Front::Observations(csv.clone()),
        None => {
            let perception = args.recording.model.resolve()?;
            Front::Model {
                model: perception.model,
                library: perception.library,
            }
        }
    };
    let need = match args.gnss {
        GnssUse::Off => GnssNeed::NotUsed,
        _ => GnssNeed::Required,
    };
    let name = campaign_name(path);
    let out = args
        .recording
        .out
        .unwrap_or_else(|| PathBuf::from("out").join(format!("{name}_localized")));
    let topics = args.topics.overrides(config);
    let input = RunInput {
        config,
        campaign: path,
        topics: &topics,
        front: &front,
        gnss: need,
        out: &out,
        redo: "localise them again",
    };
    let (run, files) = perceive_into_set(
        input,
        |perceived, progress| {
            Ok(localize_perceived(
                config, perceived, map, start, args.gnss, args.seed, progress,
            )?)
        },
        |dir, run| Ok(write_localization(dir, run, &file.points, &name, config)?),
    )?;

    let r = &run.run.result.report;
    let m = &run.run.matching;
    println!(
        "{}: {:.1} s of traverse in {:.1} s ({:.2}× real time); {} keyframes, {} with a GNSS factor ({} of {} fixes given)",
        path.display(),
        run.report.traverse_s,
        run.report.timings_s.get("total").copied().unwrap_or(0.0),
        run.report.real_time_factor,
        r.localization.keyframes,
        r.localization.keyframes - r.localization.keyframes_without_gnss,
        run.gnss_used.0,
        run.gnss_used.1,
    );
    println!(
        "  tracks: {} matched one by one and {} by {} lock-ons, to {} of the map's {} landmarks; {} ambiguous ({} of them left out), {} where the map has none, {} refused (a shift unlike the other tracks')",
        m.tracks_matched,
        m.tracks_locked_on,
        m.lock_ons,
        m.landmarks_matched,
        file.points.len(),
        m.tracks_ambiguous,
        m.tracks_ambiguous - m.tracks_locked_on,
        m.tracks_unmatched,
        m.tracks_inconsistent
    );
    if let (Some(first), Some(start)) = (m.lock_on_moves.first(), run.run.result.trajectory.first())
    {
        println!(
            "  locked on to the map {:.1} s after the start: the waiting tracks moved ({:+.2}, {:+.2}) m E, N after a turn of {:+.2}° about the newest",
            first.stamp_ns.saturating_sub(start.stamp) as f64 * 1e-9,
            first.offset[0],
            first.offset[1],
            first.turn_deg
        );
    }
    let count = |c: Change| run.run.changes.iter().filter(|h| h.change == c).count();
    println!(
        "  change hints: {} map landmarks passed but never seen, {} places seen where the map has none",
        count(Change::Unseen),
        count(Change::Unmapped)
    );
    for w in &run.report.warnings {
        eprintln!("vinept: warning: {w}");
    }
    for f in &files {
        println!("  wrote {}", f.display());
    }
    Ok(())
}
