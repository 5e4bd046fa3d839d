//! The paper's ablation (§IV-D, Fig. 5): one perception pass over a campaign, then the back-end
//! four times, with and without the base reference point (`rd`; without it the mask's centroid)
//! and the deferred commitment with MAD rejection (`rc`; without it every observation is
//! committed at once). Each map is written and scored against the ground truth; the scores go
//! into one table, the per-pole errors into a box plot grouped by campaign.

use std::path::{Path, PathBuf};

use serde::Serialize;

use super::map::{evaluate_map, ClassResult, Gates};
use super::EvalError;
use crate::config::{Config, ReferencePoint};
use crate::files::write_atomic;
use crate::landmarks::{read_geojson, read_seen_geojson, GeoJsonError, LandmarkClass, MapPoint};
use crate::output::boxplot::{plot_boxes, BoxGroup, BoxPlot, BoxSeries, DEFAULT_SIZE};
use crate::output::map_files::{map_point, OutputError};
use crate::perception::observations;
use crate::pipeline::{map_campaign, write_run, Front, PipelineError, Progress};

#[derive(Debug, thiserror::Error)]
pub enum AblationError {
    #[error(transparent)]
    Pipeline(#[from] PipelineError),
    #[error(transparent)]
    Output(#[from] OutputError),
    #[error("the ground truth")]
    GroundTruth(#[from] GeoJsonError),
    #[error("scoring")]
    Eval(#[from] EvalError),
    #[error("{}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
}

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> AblationError + '_ {
    move |source| AblationError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// One configuration of the ablation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct Configuration {
    /// Its folder under the campaign's.
    pub key: &'static str,
    /// As the paper names it.
    pub label: &'static str,
    pub rc: bool,
    pub rd: bool,
    #[serde(skip)]
    pub colour: [u8; 3],
}

/// The paper's order, (¬rc, ¬rd) to the full pipeline; matplotlib's tab:red, orange, purple, green.
pub const CONFIGURATIONS: [Configuration; 4] = [
    Configuration {
        key: "no_rc_no_rd",
        label: "(¬rc, ¬rd)",
        rc: false,
        rd: false,
        colour: [214, 39, 40],
    },
    Configuration {
        key: "no_rc",
        label: "(¬rc)",
        rc: false,
        rd: true,
        colour: [255, 127, 14],
    },
    Configuration {
        key: "no_rd",
        label: "(¬rd)",
        rc: true,
        rd: false,
        colour: [148, 103, 189],
    },
    Configuration {
        key: "full",
        label: "VinePT-Map",
        rc: true,
        rd: true,
        colour: [44, 160, 44],
    },
];

impl Configuration {
    /// `config` with this configuration's two switches; everything else as it is.
    pub fn apply(&self, config: &Config) -> Config {
        let mut config = config.clone();
        config.association.deferred_commitment = self.rc;
        config.perception.reference_point = if self.rd {
            ReferencePoint::Base
        } else {
            ReferencePoint::Centroid
        };
        config
    }
}

/// One configuration's map, scored.
#[derive(Clone, Debug, Serialize)]
pub struct ConfigurationResult {
    pub configuration: Configuration,
    /// Per class (poles first) the scores and the matches with their errors.
    pub classes: Vec<ClassResult>,
    /// The folder of its map files.
    pub dir: PathBuf,
}

impl ConfigurationResult {
    pub fn class(&self, class: LandmarkClass) -> Option<&ClassResult> {
        self.classes.iter().find(|c| c.scores.class == class)
    }

    /// The horizontal errors of the matched poles, m.
    pub fn pole_errors(&self) -> Vec<f64> {
        self.class(LandmarkClass::Pole)
            .map(|c| c.matches.iter().map(|m| m.error).collect())
            .unwrap_or_default()
    }
}

/// One campaign's ablation.
#[derive(Clone, Debug, Serialize)]
pub struct CampaignResult {
    pub name: String,
    pub campaign: PathBuf,
    pub ground_truth: PathBuf,
    /// Where the observations came from (the model, or an earlier run's file).
    pub front_end: String,
    pub configurations: Vec<ConfigurationResult>,
}

/// Runs the ablation of `campaign` into `out` (`out/observations.csv`, and per configuration
/// `out/<key>/`: the map files, `map.png`, `run_report.json`). Perception runs once, with the
/// first configuration, when `front` is the model; the other configurations read its
/// observations back from the file (lossless, so they see the same ones).
pub fn ablate_campaign(
    config: &Config,
    campaign: &Path,
    ground_truth: &Path,
    front: &Front,
    out: &Path,
    progress: Progress,
) -> Result<CampaignResult, AblationError> {
    let truth = read_geojson(ground_truth, &config.ground_truth)?;
    let seen = read_seen_geojson(ground_truth, &config.ground_truth)?;
    std::fs::create_dir_all(out).map_err(io_error(out))?;
    let csv = out.join(observations::FILE);
    let gates = Gates {
        pole: config.eval.gate_pole,
        trunk: config.eval.gate_trunk,
    };
    let name = campaign
        .file_stem()
        .unwrap_or(campaign.as_os_str())
        .to_string_lossy()
        .into_owned();
    let mut front = front.clone();
    let mut result = CampaignResult {
        name,
        campaign: campaign.to_path_buf(),
        ground_truth: ground_truth.to_path_buf(),
        front_end: String::new(),
        configurations: Vec::new(),
    };
    for configuration in CONFIGURATIONS {
        let config = configuration.apply(config);
        let run = map_campaign(
            &config,
            campaign,
            &config.topics.overrides(),
            &front,
            progress,
        )?;
        if result.front_end.is_empty() {
            result.front_end = run.report.front_end.clone();
        }
        if let Front::Model { .. } = front {
            write_atomic(&csv, observations::to_csv(&run.observations).as_bytes())
                .map_err(io_error(&csv))?;
            front = Front::Observations(csv.clone());
        }
        let dir = out.join(configuration.key);
        std::fs::create_dir_all(&dir).map_err(io_error(&dir))?;
        let title = format!("{} {}", result.name, configuration.label);
        write_run(&dir, &run, Some(&seen), &title, &config)?;
        let estimated: Vec<MapPoint> = run
            .result
            .landmarks
            .iter()
            .map(|l| map_point(&run.result.datum, l))
            .collect();
        let classes = evaluate_map(&estimated, &truth, gates, None)?.classes;
        result.configurations.push(ConfigurationResult {
            configuration,
            classes,
            dir,
        });
    }
    Ok(result)
}

/// The table of every campaign's configurations, Markdown: per class median, MAE, p90, TP% and
/// false positives.
pub fn table(results: &[CampaignResult]) -> String {
    let mut out = String::from("| campaign | configuration | class | truth | mapped | matched | median m | MAE m | p90 m | TP % | FP |\n|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|\n");
    let fixed = |v: f64, digits: usize| {
        if v.is_nan() {
            "–".to_string()
        } else {
            format!("{v:.digits$}")
        }
    };
    for campaign in results {
        for c in &campaign.configurations {
            for s in c.classes.iter().map(|r| &r.scores) {
                out += &format!(
                    "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
                    campaign.name,
                    c.configuration.label,
                    s.class.name(),
                    s.ground_truth,
                    s.estimated,
                    s.matched,
                    fixed(s.median, 3),
                    fixed(s.mae, 3),
                    fixed(s.p90, 3),
                    fixed(s.tp_percent, 1),
                    s.false_positives
                );
            }
        }
    }
    out
}

/// The box plot of the per-pole errors: a group per campaign, a box per configuration.
pub fn box_plot(results: &[CampaignResult]) -> BoxPlot {
    BoxPlot {
        title: "Ablation: pole mapping error".into(),
        y_label: "horizontal error of matched poles [m]".into(),
        width: DEFAULT_SIZE.0,
        height: DEFAULT_SIZE.1,
        series: CONFIGURATIONS
            .iter()
            .map(|c| BoxSeries {
                label: c.label.into(),
                colour: c.colour,
            })
            .collect(),
        groups: results
            .iter()
            .map(|r| BoxGroup {
                name: r.name.clone(),
                values: r
                    .configurations
                    .iter()
                    .map(ConfigurationResult::pole_errors)
                    .collect(),
            })
            .collect(),
    }
}

/// Writes `out/table.md`, `out/table.json` and `out/ablation.png`; returns their paths.
pub fn write_summary(
    out: &Path,
    config: &Config,
    results: &[CampaignResult],
) -> Result<Vec<PathBuf>, AblationError> {
    std::fs::create_dir_all(out).map_err(io_error(out))?;
    let (md, json, png) = (
        out.join("table.md"),
        out.join("table.json"),
        out.join("ablation.png"),
    );
    write_atomic(&md, table(results).as_bytes()).map_err(io_error(&md))?;
    let summary = serde_json::json!({"gates": {"pole": config.eval.gate_pole, "trunk": config.eval.gate_trunk}, "campaigns": results});
    write_atomic(
        &json,
        serde_json::to_string_pretty(&summary)
            .expect("the results serialise")
            .as_bytes(),
    )
    .map_err(io_error(&json))?;
    plot_boxes(&png, &box_plot(results))?;
    Ok(vec![md, json, png])
}
