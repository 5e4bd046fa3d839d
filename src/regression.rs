//! The regression over a set of campaigns (`vinept regression campaigns/regression.toml`): each
//! campaign is simulated (or reused from the cache) or read as recorded, mapped with the default
//! model, scored against its ground truth, and every measured figure is held against the limits
//! the file states. What keeps a map good from one change to the next, in CI.
//!
//! The file lists `[[campaign]]` entries (the short CI variants) and `[[full]]` entries (the
//! full-size ones, run with `--full`); see `campaigns/regression.toml`.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::config::Config;
use crate::eval::map::{evaluate_map, Gates};
use crate::eval::trajectory::trajectory_error;
use crate::eval::EvalError;
use crate::io::tum::read_tum;
use crate::landmarks::{
    read_geojson, read_seen_geojson, LandmarkClass, PropertyNames, FRAMES_VISIBLE,
};
use crate::output::map_files::{MAP_GEOJSON, TRAJECTORY_TUM};
use crate::pipeline::{map_campaign, write_run, Front};
use crate::sim::campaign::CampaignSpec;
use crate::sim::{simulate, SimOptions};

#[derive(Debug, thiserror::Error)]
pub enum RegressionError {
    #[error("{path}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}")]
    Toml {
        path: PathBuf,
        source: toml::de::Error,
    },
    #[error("{path}: campaign {name:?}: {message}")]
    Campaign {
        path: PathBuf,
        name: String,
        message: String,
    },
}

/// The regression file.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RegressionSpec {
    /// The campaigns CI runs.
    #[serde(default, rename = "campaign")]
    pub campaigns: Vec<RegressionCampaign>,
    /// The full-size campaigns (`--full`).
    #[serde(default)]
    pub full: Vec<RegressionCampaign>,
}

/// One campaign and what its map must achieve.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RegressionCampaign {
    pub name: String,
    /// A `vinept simulate` campaign file; simulated into the cache unless a recording there is
    /// newer than both this file and the vinept executable.
    pub simulate: Option<PathBuf>,
    /// Or a recorded campaign (any format `vinept map` reads).
    pub recording: Option<PathBuf>,
    /// Ground-truth landmarks; default `<recording stem>_gt_exact.geojson` beside the recording
    /// (the simulator's exact positions), else `<recording stem>_gt.geojson`.
    pub ground_truth: Option<PathBuf>,
    /// Reference trajectory (TUM); default `<recording stem>_trajectory.tum` when it exists.
    pub trajectory_truth: Option<PathBuf>,
    /// Score only ground truth seen in this many camera frames or more (the simulator's
    /// `frames_visible` property); estimates of the others are neither true nor false positives.
    pub min_frames_visible: Option<u64>,
    #[serde(default)]
    pub limits: Limits,
}

/// Limits on the measured figures; a missing one is not checked.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Limits {
    /// Pole MAE (horizontal), m: at most.
    pub pole_mae: Option<f64>,
    /// Pole TP%: at least.
    pub pole_tp: Option<f64>,
    pub trunk_mae: Option<f64>,
    pub trunk_tp: Option<f64>,
    /// False positives, duplicates included: at most.
    pub pole_false_positives: Option<f64>,
    pub trunk_false_positives: Option<f64>,
    /// Horizontal trajectory RMSE against the reference, m: at most.
    pub trajectory_rmse: Option<f64>,
}

/// The figures a campaign's map reached.
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct Measured {
    pub pole_mae: f64,
    pub pole_tp: f64,
    pub trunk_mae: f64,
    pub trunk_tp: f64,
    pub pole_false_positives: f64,
    pub trunk_false_positives: f64,
    pub trajectory_rmse: Option<f64>,
}

/// One figure held against its limit.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Check {
    pub campaign: String,
    pub metric: &'static str,
    pub measured: Option<f64>,
    pub limit: f64,
    /// True: the figure must not exceed the limit; false: it must reach it.
    pub at_most: bool,
    pub passed: bool,
}

impl RegressionSpec {
    /// Reads and checks the file; paths in it become relative to its folder.
    pub fn from_file(path: &Path) -> Result<RegressionSpec, RegressionError> {
        let text = std::fs::read_to_string(path).map_err(|source| RegressionError::Io {
            path: path.into(),
            source,
        })?;
        let mut spec: RegressionSpec =
            toml::from_str(&text).map_err(|source| RegressionError::Toml {
                path: path.into(),
                source,
            })?;
        let base = path.parent().unwrap_or(Path::new(""));
        for c in spec.campaigns.iter_mut().chain(spec.full.iter_mut()) {
            let fail = |message: &str| RegressionError::Campaign {
                path: path.into(),
                name: c.name.clone(),
                message: message.into(),
            };
            if c.simulate.is_some() == c.recording.is_some() {
                return Err(fail(
                    "give exactly one of `simulate` (a campaign file) and `recording`",
                ));
            }
            for p in [
                &mut c.simulate,
                &mut c.recording,
                &mut c.ground_truth,
                &mut c.trajectory_truth,
            ]
            .into_iter()
            .flatten()
            {
                if p.is_relative() {
                    *p = base.join(&*p);
                }
            }
        }
        let mut names: Vec<&str> = spec
            .campaigns
            .iter()
            .chain(&spec.full)
            .map(|c| c.name.as_str())
            .collect();
        names.sort();
        if let Some(w) = names.windows(2).find(|w| w[0] == w[1]) {
            return Err(RegressionError::Campaign {
                path: path.into(),
                name: w[0].into(),
                message: "named twice: their outputs would overwrite each other".into(),
            });
        }
        Ok(spec)
    }
}

/// Every limit of `limits` held against `measured`. A figure that could not be measured (no
/// match, so no MAE; no reference trajectory) fails its limit.
pub fn check(campaign: &str, limits: &Limits, measured: &Measured) -> Vec<Check> {
    let finite = |x: f64| Some(x).filter(|x| x.is_finite());
    let figures: [(&'static str, Option<f64>, Option<f64>, bool); 7] = [
        (
            "pole MAE m",
            limits.pole_mae,
            finite(measured.pole_mae),
            true,
        ),
        ("pole TP %", limits.pole_tp, finite(measured.pole_tp), false),
        (
            "pole FP",
            limits.pole_false_positives,
            finite(measured.pole_false_positives),
            true,
        ),
        (
            "trunk MAE m",
            limits.trunk_mae,
            finite(measured.trunk_mae),
            true,
        ),
        (
            "trunk TP %",
            limits.trunk_tp,
            finite(measured.trunk_tp),
            false,
        ),
        (
            "trunk FP",
            limits.trunk_false_positives,
            finite(measured.trunk_false_positives),
            true,
        ),
        (
            "trajectory RMSE m",
            limits.trajectory_rmse,
            measured.trajectory_rmse.and_then(finite),
            true,
        ),
    ];
    figures
        .into_iter()
        .filter_map(|(metric, limit, value, at_most)| {
            let limit = limit?;
            let passed = value.is_some_and(|v| if at_most { v <= limit } else { v >= limit });
            Some(Check {
                campaign: campaign.into(),
                metric,
                measured: value,
                limit,
                at_most,
                passed,
            })
        })
        .collect()
}

/// The checks as a Markdown table, the failed ones marked.
pub fn table(checks: &[Check]) -> String {
    let mut out = String::from(
        "| campaign | figure | measured | limit | margin | |\n|---|---|---:|---:|---:|---|\n",
    );
    for c in checks {
        let (measured, margin) = match c.measured {
            Some(v) => (
                format!("{v:.3}"),
                format!("{:+.3}", if c.at_most { c.limit - v } else { v - c.limit }),
            ),
            None => ("—".into(), "—".into()),
        };
        let bound = if c.at_most { "≤" } else { "≥" };
        out += &format!(
            "| {} | {} | {} | {bound} {:.3} | {} | {} |\n",
            c.campaign,
            c.metric,
            measured,
            c.limit,
            margin,
            if c.passed { "ok" } else { "FAILED" }
        );
    }
    out
}

/// Where the regression reads and writes, and with which model.
pub struct RegressionOptions {
    /// The YOLO-seg ONNX model and the onnxruntime library that runs it.
    pub model: PathBuf,
    pub library: PathBuf,
    /// Simulated recordings are kept here and reused.
    pub cache: PathBuf,
    /// Each campaign's map outputs go to `out/<name>/`.
    pub out: PathBuf,
}

/// How one campaign went.
#[derive(Clone, Debug, Serialize)]
pub struct CampaignOutcome {
    pub name: String,
    pub recording: PathBuf,
    /// "simulated", "reused" or "recorded".
    pub source: &'static str,
    pub measured: Measured,
    pub checks: Vec<Check>,
    pub wall_s: f64,
}

/// Progress: (campaign, phase, done, total).
pub type RegressionProgress<'a> = &'a (dyn Fn(&str, &'static str, u64, u64) + Sync);

/// Runs one campaign: simulate or reuse, map, score, check.
pub fn run_campaign(
    config: &Config,
    campaign: &RegressionCampaign,
    options: &RegressionOptions,
    progress: RegressionProgress,
) -> Result<CampaignOutcome, RunError> {
    let started = std::time::Instant::now();
    let (recording, source) = recording_of(config, campaign, options, progress)?;
    let stem = |suffix: &str| {
        let stem = recording
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        recording.with_file_name(format!("{stem}{suffix}"))
    };
    // The simulator's exact positions when it wrote them: the limits measure the mapper, not the survey.
    let gt_path = campaign.ground_truth.clone().unwrap_or_else(|| {
        Some(stem("_gt_exact.geojson"))
            .filter(|p| p.is_file())
            .unwrap_or_else(|| stem("_gt.geojson"))
    });
    let trajectory_truth = campaign
        .trajectory_truth
        .clone()
        .or_else(|| Some(stem("_trajectory.tum")).filter(|p| p.is_file()));

    let front = Front::Model {
        model: options.model.clone(),
        library: options.library.clone(),
    };
    let run = map_campaign(
        config,
        &recording,
        &config.topics.overrides(),
        &front,
        &|phase, done, total| progress(&campaign.name, phase, done, total),
    )?;
    let dir = options.out.join(&campaign.name);
    std::fs::create_dir_all(&dir).map_err(|source| RunError::Write {
        path: dir.clone(),
        source,
    })?;
    // The observations first, so that the back-end can be mapped again alone
    // (`vinept map --observations`) without perceiving the campaign again.
    let observations = dir.join(crate::perception::observations::FILE);
    crate::files::write_atomic(
        &observations,
        crate::perception::observations::to_csv(&run.observations).as_bytes(),
    )
    .map_err(|source| RunError::Write {
        path: observations,
        source,
    })?;
    let truth = read_geojson(&gt_path, &config.ground_truth)?;
    write_run(
        &dir,
        &run,
        Some(&read_seen_geojson(&gt_path, &config.ground_truth)?),
        &campaign.name,
        config,
    )?;

    // Scored on the files written, as a user would score them.
    let estimated = read_geojson(&dir.join(MAP_GEOJSON), &PropertyNames::default())?;
    let scored = match campaign.min_frames_visible {
        Some(n) => frames_visible(&gt_path)?
            .iter()
            .map(|v| v.is_some_and(|v| v >= n))
            .collect(),
        None => vec![true; truth.len()],
    };
    let gates = Gates {
        pole: config.eval.gate_pole,
        trunk: config.eval.gate_trunk,
    };
    let mut measured = Measured::default();
    for result in evaluate_map(&estimated, &truth, gates, Some(&scored))?.classes {
        let s = result.scores;
        if s.class == LandmarkClass::Pole {
            (
                measured.pole_mae,
                measured.pole_tp,
                measured.pole_false_positives,
            ) = (s.mae, s.tp_percent, s.false_positives as f64);
        } else {
            (
                measured.trunk_mae,
                measured.trunk_tp,
                measured.trunk_false_positives,
            ) = (s.mae, s.tp_percent, s.false_positives as f64);
        }
    }
    if let Some(reference) = &trajectory_truth {
        let (estimate_datum, estimate) = read_tum(&dir.join(TRAJECTORY_TUM))?;
        let (reference_datum, reference) = read_tum(reference)?;
        measured.trajectory_rmse = Some(
            trajectory_error(&estimate, estimate_datum, &reference, reference_datum)?
                .horizontal_rmse,
        );
    }
    let checks = check(&campaign.name, &campaign.limits, &measured);
    Ok(CampaignOutcome {
        name: campaign.name.clone(),
        recording,
        source,
        measured,
        checks,
        wall_s: started.elapsed().as_secs_f64(),
    })
}

/// The recording to map: recorded, reused from the cache, or simulated into it.
fn recording_of(
    config: &Config,
    campaign: &RegressionCampaign,
    options: &RegressionOptions,
    progress: RegressionProgress,
) -> Result<(PathBuf, &'static str), RunError> {
    let Some(spec_path) = &campaign.simulate else {
        return Ok((
            campaign
                .recording
                .clone()
                .expect("RegressionSpec::from_file checks one is given"),
            "recorded",
        ));
    };
    let spec = CampaignSpec::from_file(spec_path)?;
    if spec.purpose == Some(crate::sim::campaign::Purpose::Training) {
        return Err(RunError::Input(format!("{}: a training campaign (purpose = \"training\") is never scored: the detector has seen it", spec_path.display())));
    }
    let recording = options.cache.join(format!("{}.mcap", spec.name));
    // Reused only when newer than the campaign file and this executable (a changed simulator
    // would make another recording).
    let modified = |p: &Path| std::fs::metadata(p).and_then(|m| m.modified()).ok();
    let newest_input = [Some(spec_path.clone()), std::env::current_exe().ok()]
        .into_iter()
        .flatten()
        .filter_map(|p| modified(&p))
        .max();
    let gt = recording.with_file_name(format!("{}_gt.geojson", spec.name));
    if let (Some(made), Some(input)) = (modified(&recording), newest_input) {
        if made > input && gt.is_file() {
            return Ok((recording, "reused"));
        }
    }
    std::fs::create_dir_all(&options.cache).map_err(|source| RunError::Write {
        path: options.cache.clone(),
        source,
    })?;
    let frames = |done: u64, total: u64| progress(&campaign.name, "simulate", done, total);
    simulate(
        &spec,
        SimOptions {
            recording: Some(recording.clone()),
            progress: Some(&frames),
            survey: config.ground_truth.clone(),
            ..SimOptions::default()
        },
    )?;
    Ok((recording, "simulated"))
}

/// The simulator's `frames_visible` of each feature of a ground-truth GeoJSON, in file order.
fn frames_visible(path: &Path) -> Result<Vec<Option<u64>>, RunError> {
    let values = crate::landmarks::frames_visible(path)?;
    if values.iter().all(Option::is_none) {
        return Err(RunError::Input(format!("{}: min_frames_visible needs the `{FRAMES_VISIBLE}` property (written by `vinept simulate`)", path.display())));
    }
    Ok(values)
}

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Sim(#[from] crate::sim::SimError),
    #[error(transparent)]
    Campaign(#[from] crate::sim::campaign::CampaignError),
    #[error(transparent)]
    Pipeline(#[from] crate::pipeline::PipelineError),
    #[error(transparent)]
    Output(#[from] crate::output::map_files::OutputError),
    #[error(transparent)]
    GeoJson(#[from] crate::landmarks::GeoJsonError),
    #[error(transparent)]
    Eval(#[from] EvalError),
    #[error(transparent)]
    Tum(#[from] crate::io::tum::TumError),
    #[error("{path}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{0}")]
    Input(String),
}

#[cfg(test)]
mod tests {
    use super::*;

    fn measured() -> Measured {
        Measured {
            pole_mae: 0.031,
            pole_tp: 75.0,
            trunk_mae: 0.02,
            trunk_tp: 100.0,
            pole_false_positives: 1.0,
            trunk_false_positives: 0.0,
            trajectory_rmse: None,
        }
    }

    #[test]
    fn limits_are_upper_bounds_on_errors_and_lower_bounds_on_tp() {
        let limits = Limits {
            pole_mae: Some(0.03),
            pole_tp: Some(75.0),
            trunk_false_positives: Some(0.0),
            trajectory_rmse: Some(0.1),
            ..Limits::default()
        };
        let checks = check("feb", &limits, &measured());
        let verdicts: Vec<(&str, bool)> = checks.iter().map(|c| (c.metric, c.passed)).collect();
        // 0.031 > 0.03 fails; 75 ≥ 75 and 0 ≤ 0 pass; no trajectory reference → fails.
        assert_eq!(
            verdicts,
            vec![
                ("pole MAE m", false),
                ("pole TP %", true),
                ("trunk FP", true),
                ("trajectory RMSE m", false)
            ]
        );
        let t = table(&checks);
        assert!(
            t.contains("| feb | pole MAE m | 0.031 | ≤ 0.030 | -0.001 | FAILED |"),
            "{t}"
        );
        assert!(
            t.contains("| feb | pole TP % | 75.000 | ≥ 75.000 | +0.000 | ok |"),
            "{t}"
        );
        assert!(
            t.contains("| feb | trajectory RMSE m | — | ≤ 0.100 | — | FAILED |"),
            "{t}"
        );
    }

    #[test]
    fn no_match_means_no_mae_and_a_failed_limit() {
        let m = Measured {
            pole_mae: f64::NAN,
            ..measured()
        };
        let checks = check(
            "x",
            &Limits {
                pole_mae: Some(1.0),
                ..Limits::default()
            },
            &m,
        );
        assert_eq!((checks[0].measured, checks[0].passed), (None, false));
    }

    #[test]
    fn the_file_resolves_paths_beside_itself_and_refuses_ambiguity() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("regression.toml");
        std::fs::write(&path, "[[campaign]]\nname = \"a\"\nsimulate = \"a.toml\"\n[campaign.limits]\npole_mae = 0.05\n[[full]]\nname = \"b\"\nrecording = \"/data/b.mcap\"\n").unwrap();
        let spec = RegressionSpec::from_file(&path).unwrap();
        assert_eq!(
            spec.campaigns[0].simulate.as_deref(),
            Some(dir.path().join("a.toml").as_path())
        );
        assert_eq!(spec.campaigns[0].limits.pole_mae, Some(0.05));
        assert_eq!(
            spec.full[0].recording.as_deref(),
            Some(Path::new("/data/b.mcap"))
        );
        std::fs::write(
            &path,
            "[[campaign]]\nname = \"a\"\nsimulate = \"a.toml\"\nrecording = \"a.mcap\"\n",
        )
        .unwrap();
        assert!(RegressionSpec::from_file(&path)
            .unwrap_err()
            .to_string()
            .contains("exactly one of"));
        std::fs::write(&path, "[[campaign]]\nname = \"a\"\nsimulate = \"a.toml\"\n[[full]]\nname = \"a\"\nsimulate = \"a.toml\"\n").unwrap();
        assert!(RegressionSpec::from_file(&path)
            .unwrap_err()
            .to_string()
            .contains("named twice"));
        std::fs::write(
            &path,
            "[[campaign]]\nname = \"a\"\nsimulate = \"a.toml\"\n[campaign.limits]\npole_mea = 1\n",
        )
        .unwrap();
        let e = RegressionSpec::from_file(&path).unwrap_err();
        assert!(
            std::error::Error::source(&e).is_some_and(|toml| toml.to_string().contains("pole_mea")),
            "{e:?}"
        );
    }
}
