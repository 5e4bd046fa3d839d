//! `vinept localize` as a library call: a campaign perceived as `vinept map` perceives it, its
//! traverse localised against a prior map of trunks and poles ([`crate::mapping::prior_map`])
//! with the campaign's GNSS off, as recorded, or degraded to a single-point receiver's, and the
//! trajectory, the change hints and the run report written.

use std::path::{Path, PathBuf};
use std::str::FromStr;

use geojson::{Feature, Geometry, JsonObject, JsonValue};
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::config::Config;
use crate::files::write_atomic;
use crate::geo::{Datum, Geodetic};
use crate::io::sensors::{CovarianceType, FixStatus, GnssFix};
use crate::landmarks::{geojson_position, MapPoint};
use crate::mapping::localization::StartPose;
use crate::mapping::prior_map::{Change, PriorMap};
use crate::mapping::{localize_traverse, LocalizationRun, TraverseInputs};
use crate::output::map_files::{
    feature_collection, file_notes, write_trajectory_outputs, OutputError,
};
use crate::output::plot::{map_view, plot_map};
use crate::output::set::RUN_REPORT;
use crate::perception::observations::Observation;
use crate::pipeline::{run_back_end, Perceived, PipelineError, Progress, RunReport};

/// Which of the campaign's GNSS fixes the localisation uses.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum GnssUse {
    /// None: the map, the IMU, the heading, the wheels.
    Off,
    /// Every fix as recorded (RTK, for reference).
    AsRecorded,
    /// Each fix moved by a Gauss–Markov error of this σ (m, east and north; twice it up) and
    /// reported with that σ as a single-point fix: a cheap receiver's, from an RTK recording.
    Degraded { sigma: f64 },
}

impl FromStr for GnssUse {
    type Err = String;

    fn from_str(s: &str) -> Result<GnssUse, String> {
        match s {
            "off" => Ok(GnssUse::Off),
            "as-recorded" => Ok(GnssUse::AsRecorded),
            _ => match s.strip_prefix("degrade=").map(str::parse::<f64>) {
                Some(Ok(sigma)) if sigma > 0.0 && sigma.is_finite() => {
                    Ok(GnssUse::Degraded { sigma })
                }
                Some(_) => Err(format!("{s:?}: degrade=SIGMA needs a positive σ in metres")),
                None => Err(format!(
                    "{s:?}: expected off, as-recorded or degrade=SIGMA (metres)"
                )),
            },
        }
    }
}

/// The fixes `use_` leaves of `fixes`; degraded ones from the stream `seed`, the error's
/// correlation time `correlation_time` s.
pub fn fixes_to_use(
    fixes: &[GnssFix],
    use_: GnssUse,
    correlation_time: f64,
    seed: u64,
) -> Vec<GnssFix> {
    let sigma = match use_ {
        GnssUse::Off => return Vec::new(),
        GnssUse::AsRecorded => return fixes.to_vec(),
        GnssUse::Degraded { sigma } => sigma,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut draw = || -> f64 { StandardNormal.sample(&mut rng) };
    // The error starts from its stationary distribution.
    let mut error = Vector3::new(draw() * sigma, draw() * sigma, draw() * 2.0 * sigma);
    let mut last: Option<u64> = None;
    fixes
        .iter()
        .map(|f| {
            // A no-fix message stays one, for the localizer to count.
            if f.status == FixStatus::NoFix {
                return f.clone();
            }
            if let Some(t) = last {
                let dt = f.stamp.saturating_sub(t) as f64 * 1e-9;
                let step = |x: f64, s: f64, w: f64| {
                    crate::stats::gauss_markov(x, s, correlation_time, dt, w)
                };
                error = Vector3::new(
                    step(error.x, sigma, draw()),
                    step(error.y, sigma, draw()),
                    step(error.z, 2.0 * sigma, draw()),
                );
            }
            last = Some(f.stamp);
            let at = Geodetic {
                lat: f.latitude,
                lon: f.longitude,
                alt: f.altitude,
            };
            let moved = Datum(at).to_geodetic(&error);
            GnssFix {
                status: FixStatus::Fix,
                latitude: moved.lat,
                longitude: moved.lon,
                altitude: moved.alt,
                covariance: Some(nalgebra::Matrix3::from_diagonal(&Vector3::new(
                    sigma * sigma,
                    sigma * sigma,
                    4.0 * sigma * sigma,
                ))),
                covariance_type: CovarianceType::DiagonalKnown,
                ..f.clone()
            }
        })
        .collect()
}

/// A start at east, north (m, in the map's ENU frame) and yaw (degrees counter-clockwise from
/// east), its height the median of the map's five landmarks nearest to it, each with the
/// configured σ.
pub fn start_pose(
    config: &Config,
    map: &PriorMap,
    east: f64,
    north: f64,
    yaw_deg: f64,
) -> StartPose {
    let mut nearest: Vec<(f64, f64)> = map
        .landmarks
        .iter()
        .map(|l| ((l.enu.x - east).hypot(l.enu.y - north), l.enu.z))
        .collect();
    nearest.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut heights: Vec<f64> = nearest.iter().take(5).map(|n| n.1).collect();
    let up = if heights.is_empty() {
        0.0
    } else {
        crate::stats::median(&mut heights)
    };
    let c = &config.localize;
    StartPose {
        position: Vector3::new(east, north, up),
        yaw: yaw_deg.to_radians(),
        sigma_horizontal: c.start_sigma,
        sigma_up: c.start_up_sigma,
        sigma_yaw: c.start_yaw_sigma.to_radians(),
    }
}

/// What a localisation run made.
pub struct LocalizeRun {
    pub run: LocalizationRun,
    pub report: RunReport,
    pub observations: Vec<Observation>,
    /// Fixes the back-end was given, of those the campaign held.
    pub gnss_used: (usize, usize),
}

/// The back half of `vinept localize`: the perceived campaign localised against `map`.
pub fn localize_perceived(
    config: &Config,
    perceived: Perceived,
    map: PriorMap,
    start: Option<StartPose>,
    gnss: GnssUse,
    seed: u64,
    progress: Progress,
) -> Result<LocalizeRun, PipelineError> {
    // The GNSS calibrations are unobservable without fixes: left out rather than reported
    // "hardly observed".
    let mut config = config.clone();
    if gnss == GnssUse::Off {
        config.calibration.gnss_time_offset = false;
        config.calibration.gnss_lever_arm = false;
    }
    let config = &config;
    let mut gnss_used = (0, 0);
    let (run, report, observations) = run_back_end(
        config,
        perceived,
        progress,
        |mounts, camera, inputs, progress| {
            let fixes = fixes_to_use(
                inputs.gnss,
                gnss,
                config.localize.degraded_correlation_time,
                seed,
            );
            gnss_used = (fixes.len(), inputs.gnss.len());
            let inputs = TraverseInputs {
                gnss: &fixes,
                ..inputs
            };
            localize_traverse(config, mounts, camera, map, start, inputs, progress)
        },
        |run| &run.result,
    )?;
    Ok(LocalizeRun {
        run,
        report,
        observations,
        gnss_used,
    })
}

pub const CHANGE_HINTS_GEOJSON: &str = "change_hints.geojson";
/// The trajectory and the matched landmarks for Foxglove (as `map.mcap` is for a map).
pub const LOCALIZATION_MCAP: &str = "localization.mcap";

/// `change_hints.geojson`: one Point per hint with its `change` (`unseen`, `unmapped`), class,
/// the map's id and row (unseen ones), and the tracks, observations and keyframes behind it.
pub fn change_hints_geojson(run: &LocalizationRun) -> String {
    let datum = run.result.datum;
    let features = run
        .changes
        .iter()
        .map(|h| {
            let change = match h.change {
                Change::Unseen => "unseen",
                Change::Unmapped => "unmapped",
            };
            let mut properties = JsonObject::from_iter([
                ("change".to_string(), JsonValue::from(change)),
                ("class".to_string(), JsonValue::from(h.class.name())),
                ("tracks".to_string(), JsonValue::from(h.tracks)),
                ("observations".to_string(), JsonValue::from(h.observations)),
                (
                    "keyframes_in_view".to_string(),
                    JsonValue::from(h.keyframes_in_view),
                ),
            ]);
            if let Some(id) = h.map_id {
                properties.insert("map_id".into(), JsonValue::from(id));
            }
            if let Some(row) = h.row {
                properties.insert("row".into(), JsonValue::from(row));
            }
            Feature {
                geometry: Some(Geometry::new_point(geojson_position(
                    &datum.to_geodetic(&h.enu),
                ))),
                properties: Some(properties),
                ..Feature::default()
            }
        })
        .collect();
    feature_collection(features, file_notes(&run.result))
}

/// Writes a localisation's files into `dir`: the trajectory (CSV, TUM, GeoJSON), the change
/// hints, `localization.mcap` (Foxglove: the trajectory and the matched landmarks),
/// `localization.png` (the trajectory over the prior map, the landmarks it matched) and
/// `run_report.json` (the run, the back-end's report, the association's account per keyframe,
/// the datum and the effective configuration). Returns the paths written.
pub fn write_localization(
    dir: &Path,
    run: &LocalizeRun,
    map: &[MapPoint],
    title: &str,
    config: &Config,
) -> Result<Vec<PathBuf>, OutputError> {
    let result = &run.run.result;
    let mut files = write_trajectory_outputs(dir, result)?;
    let hints = dir.join(CHANGE_HINTS_GEOJSON);
    write_atomic(&hints, change_hints_geojson(&run.run).as_bytes())
        .map_err(OutputError::io(&hints))?;
    files.push(hints);
    let foxglove = dir.join(LOCALIZATION_MCAP);
    let bytes = crate::output::foxglove::map_mcap(result, &foxglove)?;
    write_atomic(&foxglove, &bytes).map_err(OutputError::io(&foxglove))?;
    files.push(foxglove);
    let picture = dir.join("localization.png");
    plot_map(
        &picture,
        &map_view(result, Some(map), title).with_inset(config.plot.inset()),
    )?;
    files.push(picture);
    let report_path = dir.join(RUN_REPORT);
    let report = serde_json::json!({
        "run": run.report,
        "mapping": result.report,
        "prior_map": run.run.matching,
        "gnss_fixes_used": run.gnss_used.0,
        "gnss_fixes_recorded": run.gnss_used.1,
        "datum": result.datum,
        "config": config,
    });
    let text =
        serde_json::to_string_pretty(&report).map_err(|e| OutputError::encode(&report_path, e))?;
    write_atomic(&report_path, text.as_bytes()).map_err(OutputError::io(&report_path))?;
    files.push(report_path);
    Ok(files)
}
