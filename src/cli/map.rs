//! `vinept map`: a campaign mapped.

use std::path::PathBuf;

use anyhow::{Context, Result};
use vinept::config::{Config, FrameSelection, ReferencePoint};
use vinept::pipeline::{map_perceived, write_run, Front, GnssNeed};

use super::args::{campaign_name, RecordingArgs, TopicArgs};
use super::run_set::{perceive_into_set, RunInput};

/// Map a campaign: perception, factor-graph localisation and landmark mapping, refinement.
/// Writes into DIR: map.geojson, map.csv, trajectory.csv / .tum / .geojson, rows.geojson,
/// map.png, observations.csv and run_report.json, as a set: the files go into `.<name>.partial`
/// beside DIR, which replaces it at the end, so it holds the old set or the new one, never a
/// mix. An existing DIR must be empty or an earlier output. When the back-end fails after
/// perception, its observations are kept in `.<name>.incomplete`.
#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub(crate) recording: RecordingArgs,
    /// Re-run the back-end on the observations of an earlier run (its observations.csv)
    /// instead of running the perception stage.
    #[arg(long, value_name = "CSV", conflicts_with = "trajectory_only")]
    observations: Option<PathBuf>,
    /// Only the trajectory (for a campaign without a camera).
    #[arg(long)]
    trajectory_only: bool,
    /// Perceive every RGB-D frame, as the paper does (the default), even where the
    /// configuration's [frames] selection is "motion" (a frame each time the camera has moved
    /// or turned enough).
    #[arg(long, conflicts_with_all = ["observations", "trajectory_only"])]
    every_frame: bool,
    /// Ground-truth landmarks (GeoJSON) to draw on the map picture (default:
    /// <campaign>_gt.geojson beside the campaign, when there).
    #[arg(long, value_name = "GEOJSON")]
    gt: Option<PathBuf>,
    #[command(flatten)]
    ablation: AblationArgs,
    #[command(flatten)]
    topics: TopicArgs,
}

/// The paper's ablation switches, laid over the configuration before any work starts.
#[derive(clap::Args)]
struct AblationArgs {
    /// Ablation: reference point = centroid of the whole mask instead of the lowest quarter
    /// (the paper's ¬rd).
    #[arg(long)]
    no_rd: bool,
    /// Ablation: commit every observation at once, without deferred commitment and MAD
    /// rejection (the paper's ¬rc).
    #[arg(long)]
    no_rc: bool,
    /// Ablation: no DBSCAN refinement after the traverse.
    #[arg(long)]
    no_refinement: bool,
    /// Ablation: leave one factor type out of the graph (repeatable).
    #[arg(long = "no-factor", value_enum, value_name = "FACTOR")]
    no_factor: Vec<FactorKind>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum FactorKind {
    Gnss,
    /// The fixes between keyframes (through the preintegrated motion); `gnss` leaves out both.
    GnssBetweenKeyframes,
    Attitude,
    Heading,
    NonHolonomic,
    /// The wheels' distance between keyframes (when the campaign has wheel odometry).
    WheelOdometry,
}

impl AblationArgs {
    fn apply(&self, mut config: Config) -> Result<Config> {
        if self.no_rd {
            config.perception.reference_point = ReferencePoint::Centroid;
        }
        if self.no_rc {
            config.association.deferred_commitment = false;
        }
        if self.no_refinement {
            config.refinement.enabled = false;
        }
        for f in &self.no_factor {
            let switch = match f {
                FactorKind::Gnss => &mut config.factors.gnss,
                FactorKind::GnssBetweenKeyframes => &mut config.factors.gnss_between_keyframes,
                FactorKind::Attitude => &mut config.factors.attitude,
                FactorKind::Heading => &mut config.factors.heading,
                FactorKind::NonHolonomic => &mut config.factors.non_holonomic,
                FactorKind::WheelOdometry => &mut config.factors.wheel_odometry,
            };
            *switch = false;
        }
        config.validate("the ablation flags")?;
        Ok(config)
    }
}

pub fn run(mut config: Config, args: Args) -> Result<()> {
    if args.every_frame {
        config.frames.selection = FrameSelection::Every;
    }
    let config = &args.ablation.apply(config)?;
    let path = &args.recording.campaign;
    let front = match (&args.observations, args.trajectory_only) {
        (Some(csv), _) => Front::Observations(csv.clone()),
        (None, true) => Front::TrajectoryOnly,
        (None, false) => {
            let perception = args.recording.model.resolve()?;
            Front::Model {
                model: perception.model,
                library: perception.library,
            }
        }
    };
    let name = campaign_name(path);
    let out = args
        .recording
        .out
        .unwrap_or_else(|| PathBuf::from("out").join(&name));
    let gt_path = args.gt.clone().or_else(|| {
        Some(path.with_file_name(format!("{name}_gt.geojson"))).filter(|p| p.is_file())
    });
    let ground_truth = match &gt_path {
        Some(p) => Some(
            vinept::landmarks::read_seen_geojson(p, &config.ground_truth).with_context(|| {
                format!(
                    "the ground truth for the map picture (--gt {})",
                    p.display()
                )
            })?,
        ),
        None => None,
    };
    let topics = args.topics.overrides(config);
    let input = RunInput {
        config,
        campaign: path,
        topics: &topics,
        front: &front,
        gnss: GnssNeed::Required,
        out: &out,
        redo: "map them again",
    };
    let (run, files) = perceive_into_set(
        input,
        |perceived, progress| Ok(map_perceived(config, perceived, progress)?),
        |dir, run| Ok(write_run(dir, run, ground_truth.as_deref(), &name, config)?),
    )?;

    let r = &run.result.report;
    let by_class: Vec<String> = r
        .map_points_by_class
        .iter()
        .map(|(c, n)| format!("{n} {c}s"))
        .collect();
    println!(
        "{}: {:.1} s of traverse in {:.1} s ({:.2}× real time); {} keyframes ({} without GNSS); {} map points ({})",
        path.display(),
        run.report.traverse_s,
        run.report.timings_s.get("total").copied().unwrap_or(0.0),
        run.report.real_time_factor,
        r.localization.keyframes,
        r.localization.keyframes_without_gnss,
        r.map_points,
        by_class.join(", ")
    );
    let l = &r.localization;
    if l.wheel_samples > 0 {
        println!(
            "  wheel odometry: {} messages, {} wheel factors between keyframes{}",
            l.wheel_samples,
            l.wheel_factors,
            if config.factors.wheel_odometry {
                ""
            } else {
                " (factors.wheel_odometry is off)"
            }
        );
    }
    let a = &r.association;
    println!(
        "  observations: {} ({} without a pose: before the graph started or past the IMU), {} committed, {} rejected by MAD, {} in tracks too short; {} landmarks created, {} commits merged",
        a.observations, a.observations_without_pose, a.observations_committed, a.observations_rejected_mad, a.observations_in_short_tracks, a.landmarks_created, a.commits_merged
    );
    println!(
        "  iSAM2 update median {:.1} ms, p99 {:.1} ms; refinement {:.2} s",
        r.timings.isam2_update_median * 1e3,
        r.timings.isam2_update_p99 * 1e3,
        r.timings.refinement
    );
    let offsets = [
        ("GNSS", &r.calibration.gnss_time_offset),
        ("camera", &r.calibration.camera_time_offset),
    ];
    for (sensor, e) in offsets {
        let Some(e) = e else { continue };
        println!(
            "  calibration: {sensor} stamps {:.1} ± {:.1} ms late (prior {:.1} ± {:.1} ms)",
            e.estimate * 1e3,
            e.sigma * 1e3,
            e.prior.nominal * 1e3,
            e.prior.sigma * 1e3
        );
    }
    if let Some(e) = &r.calibration.camera_clock_drift {
        println!(
            "  calibration: camera clock drifts {:.1} ± {:.1} ppm, the offset above at its first frame with observations (prior {:.1} ± {:.1} ppm)",
            e.estimate * 1e6,
            e.sigma * 1e6,
            e.prior.nominal * 1e6,
            e.prior.sigma * 1e6
        );
    }
    let deg = |e: &vinept::mapping::CalibrationEstimate| {
        format!(
            "{:.2} ± {:.2}°",
            e.estimate.to_degrees(),
            e.sigma.to_degrees()
        )
    };
    let mounts = [
        ("GNSS antenna", &r.calibration.gnss_lever_arm),
        ("camera mount", &r.calibration.camera_translation),
    ];
    for (what, t) in mounts {
        let Some(t) = t else { continue };
        let cm = |e: &vinept::mapping::CalibrationEstimate| {
            format!("{:.1} ± {:.1} cm", e.estimate * 1e2, e.sigma * 1e2)
        };
        println!(
            "  calibration: {what} off x {}, y {}, z {} from /tf_static's (prior ± {:.1} cm)",
            cm(&t.x),
            cm(&t.y),
            cm(&t.z),
            t.x.prior.sigma * 1e2
        );
    }
    if let Some(m) = &r.calibration.camera_rotation {
        println!(
            "  calibration: camera mount turned roll {}, pitch {}, yaw {} from /tf_static's (prior ± {:.1}°)",
            deg(&m.roll),
            deg(&m.pitch),
            deg(&m.yaw),
            m.yaw.prior.sigma.to_degrees()
        );
    }
    if let Some(t) = &r.calibration.travel_direction {
        let slip = t.side_slip.as_ref().map_or(String::new(), |k| {
            format!(
                "; side-slip {} per m/s² of lateral force (prior ± {:.1}°)",
                deg(k),
                k.prior.sigma.to_degrees()
            )
        });
        println!(
            "  calibration: travel {} left of and {} above base_link's x (prior ± {:.1}°){slip}",
            deg(&t.left),
            deg(&t.up),
            t.left.prior.sigma.to_degrees(),
        );
    }
    if let Some(h) = &r.calibration.heading_bias {
        println!(
            "  calibration: AHRS heading off by {:.2}° on average ({:.2}° to {:.2}°; σ {:.2}° at the end)",
            h.mean.to_degrees(),
            h.min.to_degrees(),
            h.max.to_degrees(),
            h.sigma_last.to_degrees()
        );
    }
    if let Some(e) = &r.calibration.depth_scale {
        println!(
            "  calibration: depth reported × {:.4} ± {:.4} of the true depth (prior {:.2} ± {:.2})",
            e.estimate, e.sigma, e.prior.nominal, e.prior.sigma
        );
    }
    if let Some(e) = &r.calibration.wheel_scale {
        println!(
            "  calibration: the wheels roll {:.4} ± {:.4} m per metre their odometry reports (prior {:.2} ± {:.2})",
            e.estimate, e.sigma, e.prior.nominal, e.prior.sigma
        );
    }
    for w in &run.report.warnings {
        eprintln!("vinept: warning: {w}");
    }
    for f in &files {
        println!("  wrote {}", f.display());
    }
    Ok(())
}
