//! A map against surveyed ground truth (paper §IV-C): per class, a one-to-one assignment
//! between estimated and true landmarks that minimises the total horizontal distance among pairs
//! closer than a gating radius ([`crate::landmarks::assign`]); then MAE (horizontal),
//! RMSE, median and p90 error, TP% (matched / ground truth), false positives (unmatched
//! estimates, duplicates of one landmark included) and false negatives. Distances are taken in
//! the local ENU frame whose datum is the first ground-truth landmark.
//!
//! By rows (the paper's Table III): the scores of the first N rows traversed, N = 1, 2, 3…, each
//! over the ground truth of those rows and the estimates in their area — an estimate belongs to
//! the row of its nearest ground-truth landmark, of any class, however far. The rows are taken
//! in ascending row number, or in the order the robot's trajectory reaches them: a trajectory
//! step counts towards the row of the ground-truth landmark nearest to where it ends when that
//! landmark is within [`ROW_REACH`], and a row is reached once [`ROW_DWELL`] of path has counted
//! towards it. Only the nearest row gains, so driving an inter-row reaches its two neighbouring
//! rows only (in the order of whichever the robot keeps closer to), and a headland crossing the
//! row ends gives each row about a row spacing of path, short of the dwell. Rows the trajectory
//! never reaches are left out. With a camera looking to one [`Side`], only the landmarks on that
//! side of the robot's heading count: a serpentine through consecutive inter-rows then faces
//! every other row, and the rows seen only across an inter-row (through the next row, if at all)
//! are not counted as traversed.

use std::collections::{BTreeMap, BTreeSet};

use nalgebra::Vector2;
use serde::Serialize;

use super::EvalError;
use crate::geo::{Datum, Geodetic};
use crate::io::tum::TumPose;
use crate::landmarks::{assign, LandmarkClass, MapPoint};
use crate::stats::quantile;

/// How close to a row's nearest landmark the trajectory must pass to count as alongside it, m:
/// an inter-row's half width (≈1.25 m) and a pole spacing's half (≈3 m along) with margin.
pub const ROW_REACH: f64 = 3.0;
/// How much path alongside a row reaches it, m: more than a row spacing (2–3 m).
pub const ROW_DWELL: f64 = 5.0;

/// The classes in the order the results list them.
const CLASSES: [LandmarkClass; 2] = [LandmarkClass::Pole, LandmarkClass::Trunk];

/// Gating radii, m.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Gates {
    pub pole: f64,
    pub trunk: f64,
}

impl Gates {
    fn of(&self, class: LandmarkClass) -> f64 {
        match class {
            LandmarkClass::Pole => self.pole,
            LandmarkClass::Trunk => self.trunk,
        }
    }
}

/// The scores of one class.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ClassScores {
    pub class: LandmarkClass,
    /// Gating radius used, m.
    pub gate: f64,
    pub ground_truth: usize,
    pub estimated: usize,
    pub matched: usize,
    /// Mean horizontal error of the matches, m (the paper's MAE).
    pub mae: f64,
    pub rmse: f64,
    pub median: f64,
    pub p90: f64,
    pub max: f64,
    /// matched / ground truth, %.
    pub tp_percent: f64,
    /// Estimates left unmatched.
    pub false_positives: usize,
    /// Of those, the ones within the gate of a matched true landmark (a second map point for it).
    pub duplicates: usize,
    pub false_negatives: usize,
    /// (estimate index, truth index, error) of every match, in estimate order.
    #[serde(skip)]
    pub matches: Vec<(usize, usize, f64)>,
}

/// Scores one class.
pub fn score_class(
    class: LandmarkClass,
    estimated: &[Vector2<f64>],
    truth: &[Vector2<f64>],
    gate: f64,
) -> Result<ClassScores, EvalError> {
    let matches = assign(estimated, truth, gate).map_err(|e| EvalError::Input(e.to_string()))?;
    let mut errors: Vec<f64> = matches.iter().map(|m| m.2).collect();
    errors.sort_by(f64::total_cmp);
    let k = errors.len();
    let mut is_matched = vec![false; estimated.len()];
    let mut truth_matched = vec![false; truth.len()];
    for &(i, j, _) in &matches {
        is_matched[i] = true;
        truth_matched[j] = true;
    }
    let duplicates = (0..estimated.len())
        .filter(|&i| !is_matched[i])
        .filter(|&i| {
            (0..truth.len()).any(|j| truth_matched[j] && (estimated[i] - truth[j]).norm() <= gate)
        })
        .count();
    Ok(ClassScores {
        class,
        gate,
        ground_truth: truth.len(),
        estimated: estimated.len(),
        matched: k,
        mae: if k > 0 {
            errors.iter().sum::<f64>() / k as f64
        } else {
            f64::NAN
        },
        rmse: if k > 0 {
            (errors.iter().map(|e| e * e).sum::<f64>() / k as f64).sqrt()
        } else {
            f64::NAN
        },
        median: quantile(&errors, 0.5),
        p90: quantile(&errors, 0.9),
        max: quantile(&errors, 1.0),
        tp_percent: if truth.is_empty() {
            f64::NAN
        } else {
            100.0 * k as f64 / truth.len() as f64
        },
        false_positives: estimated.len() - k,
        duplicates,
        false_negatives: truth.len() - k,
        matches,
    })
}

/// One matched pair, by the landmarks' ids.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MatchedPair {
    pub estimate: u64,
    pub truth: u64,
    /// Horizontal distance, m.
    pub error: f64,
}

/// A class's scores with its matches by id.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ClassResult {
    #[serde(flatten)]
    pub scores: ClassScores,
    /// The assignment's cost, the sum of the matched errors, m: the same for every optimal
    /// assignment, though on tied distances another one may pair the landmarks differently.
    pub total_error: f64,
    pub matches: Vec<MatchedPair>,
}

/// A map scored against ground truth.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MapScores {
    /// The datum of the ENU frame the distances are taken in: the first ground-truth landmark.
    pub datum: Geodetic,
    pub gates: Gates,
    pub classes: Vec<ClassResult>,
}

/// Scores `estimated` against `truth`, per class, within the gating radii `gates`.
///
/// `counted`, per ground-truth landmark, says which count (None: all): an estimate matched to
/// one that does not is neither a true nor a false positive (COCO's "ignore" regions, for
/// landmarks the camera barely saw).
pub fn evaluate_map(
    estimated: &[MapPoint],
    truth: &[MapPoint],
    gates: Gates,
    counted: Option<&[bool]>,
) -> Result<MapScores, EvalError> {
    let frame = Frame::new(estimated, truth, counted)?;
    Ok(MapScores {
        datum: frame.datum.0,
        gates,
        classes: frame.score(gates, |_| true, |_| true)?,
    })
}

/// The side of the robot's heading a one-sided camera looks to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    Left,
    Right,
}

impl Side {
    /// Whether `offset` (from the robot, ENU) lies on this side of `forward`.
    fn holds(self, forward: &Vector2<f64>, offset: &Vector2<f64>) -> bool {
        let left = forward.perp(offset);
        match self {
            Side::Left => left > 0.0,
            Side::Right => left < 0.0,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Side::Left => "left",
            Side::Right => "right",
        }
    }
}

/// What decided the order of the rows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RowOrderBasis {
    /// When the trajectory reaches each row (on the camera's side when one is given).
    Trajectory,
    /// Ascending row number, for want of a trajectory.
    RowNumber,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TraversedRow {
    pub row: u32,
    /// When the trajectory reached the row, s after its first pose (None when ordered by number).
    pub reached_s: Option<f64>,
}

/// The rows of the ground truth in traversal order.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RowOrder {
    pub basis: RowOrderBasis,
    /// The only side of the trajectory whose rows count, when the camera looks to one.
    pub camera_side: Option<Side>,
    pub rows: Vec<TraversedRow>,
    /// Rows of the ground truth the trajectory never reached, ascending.
    pub not_reached: Vec<u32>,
}

/// The ground truth's rows in ascending number.
pub fn rows_by_number(truth: &[MapPoint]) -> Result<RowOrder, EvalError> {
    let rows: BTreeSet<u32> = truth_rows(truth)?.into_iter().collect();
    Ok(RowOrder {
        basis: RowOrderBasis::RowNumber,
        camera_side: None,
        rows: rows
            .into_iter()
            .map(|row| TraversedRow {
                row,
                reached_s: None,
            })
            .collect(),
        not_reached: Vec::new(),
    })
}

/// The ground truth's rows in the order `trajectory` (in the ENU frame of `trajectory_datum`)
/// reaches them, as the module's documentation describes; with `camera_side`, only the rows on
/// that side of the robot's heading count.
pub fn rows_by_trajectory(
    truth: &[MapPoint],
    trajectory: &[TumPose],
    trajectory_datum: Datum,
    camera_side: Option<Side>,
) -> Result<RowOrder, EvalError> {
    let rows = truth_rows(truth)?;
    let frame = Frame::new(&[], truth, None)?;
    let Some(start) = trajectory.first() else {
        return Err(EvalError::Input("the trajectory has no poses".into()));
    };
    let xy: Vec<Vector2<f64>> = trajectory
        .iter()
        .map(|p| {
            frame
                .datum
                .to_enu(&trajectory_datum.to_geodetic(&p.position))
                .xy()
        })
        .collect();
    let (mut alongside, mut reached) = (BTreeMap::<u32, f64>::new(), BTreeMap::<u32, f64>::new());
    for i in 1..trajectory.len() {
        // The heading in the trajectory's ENU frame serves in the ground truth's: the two frames
        // turn apart by about 1e-4 rad a kilometre between their datums.
        let forward = (trajectory[i].rotation * nalgebra::Vector3::x()).xy();
        let Some((j, distance)) = frame.nearest_truth_where(&xy[i], |t| {
            camera_side.is_none_or(|side| side.holds(&forward, &(t - xy[i])))
        }) else {
            continue;
        };
        if distance > ROW_REACH || reached.contains_key(&rows[j]) {
            continue;
        }
        let path = alongside.entry(rows[j]).or_default();
        *path += (xy[i] - xy[i - 1]).norm();
        if *path >= ROW_DWELL {
            reached.insert(rows[j], trajectory[i].time - start.time);
        }
    }
    let mut by_time: Vec<(f64, u32)> = reached.iter().map(|(&row, &t)| (t, row)).collect();
    by_time.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let not_reached = rows
        .iter()
        .copied()
        .collect::<BTreeSet<u32>>()
        .into_iter()
        .filter(|r| !reached.contains_key(r))
        .collect();
    Ok(RowOrder {
        basis: RowOrderBasis::Trajectory,
        camera_side,
        rows: by_time
            .into_iter()
            .map(|(t, row)| TraversedRow {
                row,
                reached_s: Some(t),
            })
            .collect(),
        not_reached,
    })
}

/// The scores of the first N rows traversed.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RowsStep {
    /// Those rows in traversal order (N = their count).
    pub rows: Vec<u32>,
    pub classes: Vec<ClassResult>,
}

/// A map scored row by row (the paper's Table III).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RowsScores {
    pub datum: Geodetic,
    pub gates: Gates,
    pub order: RowOrder,
    pub steps: Vec<RowsStep>,
}

/// Scores the first N rows of `order` for N = 1 up to `max_rows` or the number of rows: the
/// ground truth of those rows against the estimates whose nearest ground-truth landmark is in them.
pub fn evaluate_by_rows(
    estimated: &[MapPoint],
    truth: &[MapPoint],
    gates: Gates,
    counted: Option<&[bool]>,
    order: RowOrder,
    max_rows: usize,
) -> Result<RowsScores, EvalError> {
    let rows = truth_rows(truth)?;
    let frame = Frame::new(estimated, truth, counted)?;
    if order.rows.is_empty() {
        return Err(EvalError::Input(format!("no row to score: the trajectory never runs {ROW_DWELL} m within {ROW_REACH} m of a row's landmarks")));
    }
    let estimate_rows: Vec<u32> = frame
        .estimated_xy
        .iter()
        .map(|p| rows[frame.nearest_truth(p).0])
        .collect();
    let steps = (1..=max_rows.min(order.rows.len()))
        .map(|n| {
            let first: Vec<u32> = order.rows[..n].iter().map(|r| r.row).collect();
            let classes = frame.score(
                gates,
                |i| first.contains(&estimate_rows[i]),
                |j| first.contains(&rows[j]),
            )?;
            Ok(RowsStep {
                rows: first,
                classes,
            })
        })
        .collect::<Result<_, EvalError>>()?;
    Ok(RowsScores {
        datum: frame.datum.0,
        gates,
        order,
        steps,
    })
}

/// The row of every ground-truth landmark, or an error naming one without.
fn truth_rows(truth: &[MapPoint]) -> Result<Vec<u32>, EvalError> {
    truth
        .iter()
        .map(|p| p.row.ok_or_else(|| EvalError::Input(format!("ground-truth landmark {} ({}) has no row: scoring by rows needs every ground-truth landmark's row", p.id, p.class.name()))))
        .collect()
}

/// Farther than this from every ground-truth landmark, a map is not of the surveyed vineyard.
const FAR: f64 = 1000.0;

/// When no estimate lies within a kilometre of the ground truth, why the scores will be zero:
/// the distance, and whether the ground truth's latitude and longitude look swapped.
pub fn far_from_truth(estimated: &[MapPoint], truth: &[MapPoint]) -> Option<String> {
    let nearest = |truth: &[MapPoint]| -> Option<f64> {
        let frame = Frame::new(estimated, truth, None).ok()?;
        frame
            .estimated_xy
            .iter()
            .flat_map(|e| frame.truth_xy.iter().map(move |t| (e - t).norm()))
            .min_by(f64::total_cmp)
    };
    let distance = nearest(truth)?;
    if distance <= FAR {
        return None;
    }
    let swapped: Vec<MapPoint> = truth
        .iter()
        .map(|p| MapPoint {
            position: Geodetic {
                lat: p.position.lon,
                lon: p.position.lat,
                ..p.position
            },
            ..p.clone()
        })
        .collect();
    let hint = match nearest(&swapped) {
        Some(d) if d <= FAR => ": its latitude and longitude look swapped (GeoJSON coordinates are [longitude, latitude])",
        _ => "",
    };
    Some(format!(
        "no estimate lies within {:.0} m of the ground truth (the nearest is {:.1} km away){hint}",
        FAR,
        distance / 1000.0
    ))
}

/// Landmarks in the ENU frame of the first ground-truth landmark.
struct Frame<'a> {
    datum: Datum,
    estimated: &'a [MapPoint],
    truth: &'a [MapPoint],
    estimated_xy: Vec<Vector2<f64>>,
    truth_xy: Vec<Vector2<f64>>,
    /// Per ground-truth landmark: whether it counts.
    counted: Vec<bool>,
}

impl<'a> Frame<'a> {
    fn new(
        estimated: &'a [MapPoint],
        truth: &'a [MapPoint],
        counted: Option<&[bool]>,
    ) -> Result<Self, EvalError> {
        let datum = Datum(
            truth
                .first()
                .ok_or_else(|| EvalError::Input("no ground-truth landmarks".into()))?
                .position,
        );
        let xy = |points: &[MapPoint]| {
            points
                .iter()
                .map(|p| datum.to_enu(&p.position).xy())
                .collect()
        };
        let counted = match counted {
            Some(c) if c.len() != truth.len() => {
                return Err(EvalError::Input(format!(
                    "{} counted flags for {} ground-truth landmarks",
                    c.len(),
                    truth.len()
                )))
            }
            Some(c) => c.to_vec(),
            None => vec![true; truth.len()],
        };
        Ok(Frame {
            datum,
            estimated,
            truth,
            estimated_xy: xy(estimated),
            truth_xy: xy(truth),
            counted,
        })
    }

    /// Each class scored over the estimates and ground-truth landmarks the filters keep (by index).
    fn score(
        &self,
        gates: Gates,
        keep_estimate: impl Fn(usize) -> bool,
        keep_truth: impl Fn(usize) -> bool,
    ) -> Result<Vec<ClassResult>, EvalError> {
        CLASSES
            .iter()
            .map(|&class| {
                let select = |points: &[MapPoint], keep: &dyn Fn(usize) -> bool| -> Vec<usize> {
                    (0..points.len())
                        .filter(|&i| points[i].class == class && keep(i))
                        .collect()
                };
                let (mut e, t) = (
                    select(self.estimated, &keep_estimate),
                    select(self.truth, &keep_truth),
                );
                let xy = |indices: &[usize], all: &[Vector2<f64>]| -> Vec<Vector2<f64>> {
                    indices.iter().map(|&i| all[i]).collect()
                };
                let (e_xy, t_xy) = (xy(&e, &self.estimated_xy), xy(&t, &self.truth_xy));
                if t.iter().any(|&j| !self.counted[j]) {
                    // The estimates the joint assignment gives to truth that does not count leave.
                    let all = score_class(class, &e_xy, &t_xy, gates.of(class))?;
                    let ignored: Vec<usize> = all
                        .matches
                        .iter()
                        .filter(|m| !self.counted[t[m.1]])
                        .map(|m| e[m.0])
                        .collect();
                    e.retain(|i| !ignored.contains(i));
                }
                let t: Vec<usize> = t.into_iter().filter(|&j| self.counted[j]).collect();
                // As many matches as the joint assignment kept: an augmenting path here would be one there.
                let scores = score_class(
                    class,
                    &xy(&e, &self.estimated_xy),
                    &xy(&t, &self.truth_xy),
                    gates.of(class),
                )?;
                let matches = scores
                    .matches
                    .iter()
                    .map(|&(i, j, error)| MatchedPair {
                        estimate: self.estimated[e[i]].id,
                        truth: self.truth[t[j]].id,
                        error,
                    })
                    .collect();
                Ok(ClassResult {
                    total_error: scores.matches.iter().map(|m| m.2).sum(),
                    matches,
                    scores,
                })
            })
            .collect()
    }

    /// The ground-truth landmark nearest to `p` (any class), and how far it is.
    fn nearest_truth(&self, p: &Vector2<f64>) -> (usize, f64) {
        self.nearest_truth_where(p, |_| true)
            .expect("a frame has ground truth")
    }

    /// The nearest of the ground-truth landmarks whose position `keep` accepts, if any.
    fn nearest_truth_where(
        &self,
        p: &Vector2<f64>,
        keep: impl Fn(&Vector2<f64>) -> bool,
    ) -> Option<(usize, f64)> {
        self.truth_xy
            .iter()
            .enumerate()
            .filter(|(_, t)| keep(t))
            .map(|(j, t)| (j, (t - p).norm()))
            .min_by(|a, b| a.1.total_cmp(&b.1))
    }
}

impl MapScores {
    /// The scores as a table: Markdown, or aligned for a terminal.
    pub fn table(&self, markdown: bool) -> String {
        let header = [
            "class",
            "gate m",
            "truth",
            "mapped",
            "matched",
            "MAE m",
            "RMSE m",
            "median m",
            "p90 m",
            "max m",
            "TP %",
            "FP (dup.)",
            "FN",
        ]
        .map(String::from);
        let rows: Vec<Vec<String>> = self
            .classes
            .iter()
            .map(|c| {
                let s = &c.scores;
                let mut row = vec![
                    s.class.name().to_string(),
                    format!("{:.2}", s.gate),
                    s.ground_truth.to_string(),
                    s.estimated.to_string(),
                    s.matched.to_string(),
                ];
                row.extend([s.mae, s.rmse, s.median, s.p90, s.max].map(|v| fixed(v, 3)));
                row.extend([
                    fixed(s.tp_percent, 1),
                    format!("{} ({})", s.false_positives, s.duplicates),
                    s.false_negatives.to_string(),
                ]);
                row
            })
            .collect();
        render(&header, &rows, markdown)
    }
}

impl RowsScores {
    /// The scores of each N as a table (Markdown: the paper's Table III, MAE and TP% per class),
    /// after lines saying how the rows were ordered and the gates.
    pub fn table(&self, markdown: bool) -> String {
        let listed = |rows: &[u32]| {
            rows.iter()
                .map(u32::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        };
        let order = &self.order;
        let mut out = match order.basis {
            RowOrderBasis::Trajectory => {
                let reached: Vec<String> = order
                    .rows
                    .iter()
                    .map(|r| format!("{} ({:.1} s)", r.row, r.reached_s.unwrap_or(f64::NAN)))
                    .collect();
                let side = order.camera_side.map_or(String::new(), |side| {
                    format!(" on its {} (the camera's side)", side.name())
                });
                let mut line = format!(
                    "Rows in the order the trajectory reaches them{side}: {}",
                    reached.join(", ")
                );
                if !order.not_reached.is_empty() {
                    line += &format!(
                        "; never reached{}: {}",
                        if side.is_empty() { "" } else { " on that side" },
                        listed(&order.not_reached)
                    );
                }
                line
            }
            RowOrderBasis::RowNumber => format!(
                "Rows in ascending row number (no trajectory given): {}",
                listed(&order.rows.iter().map(|r| r.row).collect::<Vec<_>>())
            ),
        };
        out += &format!(".\nGating radius: pole {:.2} m, trunk {:.2} m; an estimate belongs to the row of its nearest ground-truth landmark.\n\n", self.gates.pole, self.gates.trunk);
        let mut header = vec!["N".to_string(), "rows".to_string()];
        for class in CLASSES {
            let c = class.name();
            if markdown {
                header.extend([format!("{c} MAE [m]"), format!("{c} TP (%)")]);
            } else {
                header.extend(
                    ["matched/truth", "MAE m", "TP %", "FP (dup.)", "FN"]
                        .map(|h| format!("{c} {h}")),
                );
            }
        }
        let rows: Vec<Vec<String>> = self
            .steps
            .iter()
            .map(|step| {
                let mut row = vec![step.rows.len().to_string(), listed(&step.rows)];
                for s in step.classes.iter().map(|c| &c.scores) {
                    if markdown {
                        row.extend([fixed(s.mae, 3), fixed(s.tp_percent, 1)]);
                    } else {
                        row.extend([
                            format!("{}/{}", s.matched, s.ground_truth),
                            fixed(s.mae, 3),
                            fixed(s.tp_percent, 1),
                        ]);
                        row.extend([
                            format!("{} ({})", s.false_positives, s.duplicates),
                            s.false_negatives.to_string(),
                        ]);
                    }
                }
                row
            })
            .collect();
        out + &render(&header, &rows, markdown)
    }
}

/// `v` with `digits` decimals; a dash for NaN (no matches, or no ground truth).
fn fixed(v: f64, digits: usize) -> String {
    if v.is_nan() {
        "–".into()
    } else {
        format!("{v:.digits$}")
    }
}

/// A table as Markdown, or aligned for a terminal (the first column to the left, the others to
/// the right).
fn render(header: &[String], rows: &[Vec<String>], markdown: bool) -> String {
    let lines: Vec<&[String]> = std::iter::once(header)
        .chain(rows.iter().map(Vec::as_slice))
        .collect();
    if markdown {
        let rule: String = (0..header.len())
            .map(|c| if c == 0 { "---|" } else { "---:|" })
            .collect();
        let mut out: Vec<String> = lines
            .iter()
            .map(|cells| format!("| {} |", cells.join(" | ")))
            .collect();
        out.insert(1, format!("|{rule}"));
        return out.join("\n") + "\n";
    }
    let widths: Vec<usize> = (0..header.len())
        .map(|c| {
            lines
                .iter()
                .map(|cells| cells[c].chars().count())
                .max()
                .unwrap_or(0)
        })
        .collect();
    lines
        .iter()
        .map(|cells| {
            let padded: Vec<String> = cells
                .iter()
                .zip(&widths)
                .enumerate()
                .map(|(c, (s, &w))| {
                    if c == 0 {
                        format!("{s:<w$}")
                    } else {
                        format!("{s:>w$}")
                    }
                })
                .collect();
            padded.join("  ").trim_end().to_string() + "\n"
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn estimates_of_uncounted_truth_are_neither_true_nor_false_positives() {
        // Trunks 1 m apart east of the datum, at x = 0 (counted) and 1 (not counted); estimates
        // at 0.1, 1.05 and 3: one match (0.1 m), 1.05 ignored with its landmark, 3 a false
        // positive.
        let datum = Datum(Geodetic {
            lat: 44.5,
            lon: 11.3,
            alt: 40.0,
        });
        let point = |id, x: f64| MapPoint {
            id,
            class: LandmarkClass::Trunk,
            row: None,
            position: datum.to_geodetic(&nalgebra::Vector3::new(x, 0.0, 0.0)),
        };
        let truth = [point(0, 0.0), point(1, 1.0)];
        let estimated = [point(10, 0.1), point(11, 1.05), point(12, 3.0)];
        let gates = Gates {
            pole: 0.5,
            trunk: 0.5,
        };
        let scores = evaluate_map(&estimated, &truth, gates, Some(&[true, false])).unwrap();
        let trunks = scores
            .classes
            .iter()
            .find(|c| c.scores.class == LandmarkClass::Trunk)
            .unwrap();
        let s = &trunks.scores;
        assert_eq!(
            (
                s.ground_truth,
                s.estimated,
                s.matched,
                s.false_positives,
                s.false_negatives
            ),
            (1, 2, 1, 1, 0)
        );
        assert!((s.mae - 0.1).abs() < 1e-9 && s.tp_percent == 100.0);
        assert_eq!(
            trunks
                .matches
                .iter()
                .map(|m| (m.estimate, m.truth))
                .collect::<Vec<_>>(),
            [(10, 0)]
        );
        // Counting all, 1.05 matches the second trunk.
        let all = evaluate_map(&estimated, &truth, gates, None).unwrap();
        assert_eq!(
            all.classes
                .iter()
                .find(|c| c.scores.class == LandmarkClass::Trunk)
                .unwrap()
                .scores
                .matched,
            2
        );
        assert!(evaluate_map(&estimated, &truth, gates, Some(&[true])).is_err());
    }

    #[test]
    fn the_assignment_is_one_to_one_and_optimal_within_the_gate() {
        // Truth at x = 0 and 1, estimates at 0.4 and 0.45, gate 0.5: both estimates are 0.55 m
        // or more from x = 1, so one match only, the cheaper 0.4→0; the other estimate is a
        // duplicate false positive and x = 1 a false negative.
        let truth = [Vector2::new(0.0, 0.0), Vector2::new(1.0, 0.0)];
        let estimated = [Vector2::new(0.4, 0.0), Vector2::new(0.45, 0.0)];
        let s = score_class(LandmarkClass::Pole, &estimated, &truth, 0.5).unwrap();
        assert_eq!(s.matches, vec![(0, 0, 0.4)]);
        assert_eq!(
            (s.false_positives, s.duplicates, s.false_negatives),
            (1, 1, 1)
        );
        assert_eq!(s.tp_percent, 50.0);
        // With a 0.6 m gate both match: 0.4→0 (0.4) + 0.45→1 (0.55) = 0.95 beats 0.45→0 + 0.4→1
        // (0.45 + 0.6 = 1.05).
        let s = score_class(LandmarkClass::Pole, &estimated, &truth, 0.6).unwrap();
        assert_eq!(
            s.matches.iter().map(|m| (m.0, m.1)).collect::<Vec<_>>(),
            vec![(0, 0), (1, 1)]
        );
        assert!(
            (s.mae - 0.475).abs() < 1e-12
                && (s.rmse - ((0.16f64 + 0.3025) / 2.0).sqrt()).abs() < 1e-12
        );
        assert_eq!(
            (
                s.false_positives,
                s.duplicates,
                s.false_negatives,
                s.tp_percent
            ),
            (0, 0, 0, 100.0)
        );
    }

    #[test]
    fn a_row_is_reached_by_driving_alongside_it_not_by_crossing_its_end() {
        // Rows 0–3 along east at north 0, 2.5, 5, 7.5, a trunk every 2 m from east 0 to 10.
        let datum = Datum(Geodetic {
            lat: 44.5,
            lon: 11.35,
            alt: 40.0,
        });
        let truth: Vec<MapPoint> = (0..4u32)
            .flat_map(|row| (0..6).map(move |k| (row, 2.0 * k as f64)))
            .map(|(row, east)| MapPoint {
                id: 0,
                class: LandmarkClass::Trunk,
                row: Some(row),
                position: datum.to_geodetic(&nalgebra::Vector3::new(east, 2.5 * row as f64, 0.0)),
            })
            .collect();
        // A pose a second: north across the row ends 2 m past them (east 12, north −2 to 14, 1 m
        // steps), west far beyond row 3, south far from the west ends, then east along north 6
        // (1 m from row 2) in 1.2 m steps from east −3.4.
        let mut path: Vec<(f64, f64)> = (-2..=14).map(|n| (12.0, n as f64)).collect();
        path.extend((-4..=11).rev().map(|e| (e as f64, 14.0)));
        path.extend((6..=13).rev().map(|n| (-4.0, n as f64)));
        path.extend((0..14).map(|j| (-3.4 + 1.2 * j as f64, 6.0)));
        let trajectory: Vec<TumPose> = path
            .iter()
            .enumerate()
            .map(|(t, &(e, n))| TumPose {
                time: 100.0 + t as f64,
                position: nalgebra::Vector3::new(e, n, 0.0),
                rotation: Default::default(),
            })
            .collect();
        let order = rows_by_trajectory(&truth, &trajectory, datum, None).unwrap();
        // The crossing gives each row the steps ending nearest to its end: row 0 north −1, 0, 1
        // (3 m), row 1 north 2, 3, row 2 north 4, 5, 6, row 3 north 7, 8, 9: none reaches 5 m.
        // Along north 6 row 2 is nearest, within 3 m from east −2.2 (pose 42): its 3 m from the
        // crossing and two steps of 1.2 m make 5.4 m at pose 43.
        assert_eq!(
            order.rows,
            vec![TraversedRow {
                row: 2,
                reached_s: Some(43.0)
            }]
        );
        assert_eq!(order.not_reached, vec![0, 1, 3]);
        assert_eq!(
            rows_by_number(&truth)
                .unwrap()
                .rows
                .iter()
                .map(|r| r.row)
                .collect::<Vec<_>>(),
            vec![0, 1, 2, 3]
        );
    }

    #[test]
    fn a_one_sided_camera_counts_only_the_rows_on_its_side() {
        // Rows 0–3 along east at north 0, 2.5, 5, 7.5, a trunk every metre from east 0 to 20.
        let datum = Datum(Geodetic {
            lat: 44.5,
            lon: 11.35,
            alt: 40.0,
        });
        let truth: Vec<MapPoint> = (0..4u32)
            .flat_map(|row| (0..=20).map(move |k| (row, k as f64)))
            .map(|(row, east)| MapPoint {
                id: 0,
                class: LandmarkClass::Trunk,
                row: Some(row),
                position: datum.to_geodetic(&nalgebra::Vector3::new(east, 2.5 * row as f64, 0.0)),
            })
            .collect();
        // A pose a second, heading along the path: east along north 1 in 1.2 m steps (t 0–17, to
        // east 20.4), north on the headland at east 22 (t 18–20: north 1, 2.25, 3.5), then west
        // along north 3.5 in 1.2 m steps from east 20.4 (t 21–38). The 1.2 m steps keep every sum
        // of path clear of the 5 m dwell, whatever the round-off through WGS84.
        let yaw = |degrees: f64| {
            nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, degrees.to_radians())
        };
        let mut path: Vec<(f64, f64, f64)> = (0..18).map(|k| (1.2 * k as f64, 1.0, 0.0)).collect();
        path.extend([(22.0, 1.0, 90.0), (22.0, 2.25, 90.0), (22.0, 3.5, 90.0)]);
        path.extend((0..18).map(|k| (20.4 - 1.2 * k as f64, 3.5, 180.0)));
        let trajectory: Vec<TumPose> = path
            .iter()
            .enumerate()
            .map(|(t, &(e, n, heading))| TumPose {
                time: t as f64,
                position: nalgebra::Vector3::new(e, n, 0.0),
                rotation: yaw(heading),
            })
            .collect();
        let reached = |side| rows_by_trajectory(&truth, &trajectory, datum, side).unwrap();
        // Both sides: row 0 (1.0–1.1 m away; row 1 1.5 m) gains 1.2 m a step: 6.0 m at t 5. The
        // headland gives row 1 (nearest at north 2.25 and 3.5, 2.0 and 2.2 m from its end) 2.5 m,
        // the 1.6 m step onto north 3.5 (row 1 1.1 m away, row 2 1.6 m) 4.1 m, t 22 5.3 m.
        let both = reached(None);
        assert_eq!(
            both.rows,
            vec![
                TraversedRow {
                    row: 0,
                    reached_s: Some(5.0)
                },
                TraversedRow {
                    row: 1,
                    reached_s: Some(22.0)
                }
            ]
        );
        // Right: south of the eastward pass row 0, as above; nothing east of the headland; north
        // of the westward pass row 2 (1.6 m away) from the 1.6 m step at t 21: 5.2 m at t 24.
        // Row 3 is 4 m away, row 1 on the left.
        let right = reached(Some(Side::Right));
        assert_eq!(
            right.rows,
            vec![
                TraversedRow {
                    row: 0,
                    reached_s: Some(5.0)
                },
                TraversedRow {
                    row: 2,
                    reached_s: Some(24.0)
                }
            ]
        );
        assert_eq!(
            (right.camera_side, right.not_reached),
            (Some(Side::Right), vec![1, 3])
        );
        // Left: north of the eastward pass row 1 (1.5 m), reached at t 5; west of the headland,
        // row 0's end (2.2 m) gains only the 1.6 m step onto it, then row 1 is nearest; south of
        // the westward pass row 1 again (1.1 m).
        let left = reached(Some(Side::Left));
        assert_eq!(
            left.rows,
            vec![TraversedRow {
                row: 1,
                reached_s: Some(5.0)
            }]
        );
        assert_eq!(left.not_reached, vec![0, 2, 3]);
    }
}
