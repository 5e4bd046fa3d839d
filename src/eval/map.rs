//! A map against surveyed ground truth (paper §IV-C): per class, a one-to-one assignment
//! between estimated and true landmarks that minimises the total horizontal distance among pairs
//! closer than a gating radius (Hungarian method, the `lapjv` crate); then MAE (horizontal),
//! RMSE, median and p90 error, TP% (matched / ground truth), false positives (unmatched
//! estimates, duplicates of one landmark included) and false negatives.

use nalgebra::Vector2;
use serde::Serialize;

use super::EvalError;
use crate::landmarks::LandmarkClass;
use crate::stats::quantile;

/// Cost of a pair beyond the gate (and of padding): larger than any sum of gated distances.
const INFEASIBLE: f64 = 1e9;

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

/// The optimal one-to-one assignment between `estimated` and `truth` (horizontal positions)
/// among pairs within `gate`: (estimate index, truth index, distance), in estimate order.
pub fn assign(estimated: &[Vector2<f64>], truth: &[Vector2<f64>], gate: f64) -> Result<Vec<(usize, usize, f64)>, EvalError> {
    let (n, m) = (estimated.len(), truth.len());
    if n == 0 || m == 0 {
        return Ok(Vec::new());
    }
    let k = n.max(m);
    let distance = |i: usize, j: usize| (estimated[i] - truth[j]).norm();
    let cost = lapjv::Matrix::from_shape_fn((k, k), |(i, j)| {
        if i < n && j < m {
            let d = distance(i, j);
            if d <= gate {
                d
            } else {
                INFEASIBLE
            }
        } else {
            INFEASIBLE
        }
    });
    let (row_to_col, _) = lapjv::lapjv(&cost).map_err(|e| EvalError::Input(format!("assignment failed: {e:?}")))?;
    Ok((0..n)
        .filter_map(|i| {
            let j = row_to_col[i];
            (j < m && distance(i, j) <= gate).then(|| (i, j, distance(i, j)))
        })
        .collect())
}

/// Scores one class.
pub fn score_class(class: LandmarkClass, estimated: &[Vector2<f64>], truth: &[Vector2<f64>], gate: f64) -> Result<ClassScores, EvalError> {
    let matches = assign(estimated, truth, gate)?;
    let mut errors: Vec<f64> = matches.iter().map(|m| m.2).collect();
    errors.sort_by(f64::total_cmp);
    let k = errors.len();
    let mut is_matched = vec![false; estimated.len()];
    let mut truth_matched = vec![false; truth.len()];
    for &(i, j, _) in &matches {
        is_matched[i] = true;
        truth_matched[j] = true;
    }
    let duplicates = (0..estimated.len()).filter(|&i| !is_matched[i]).filter(|&i| (0..truth.len()).any(|j| truth_matched[j] && (estimated[i] - truth[j]).norm() <= gate)).count();
    Ok(ClassScores {
        class,
        gate,
        ground_truth: truth.len(),
        estimated: estimated.len(),
        matched: k,
        mae: if k > 0 { errors.iter().sum::<f64>() / k as f64 } else { f64::NAN },
        rmse: if k > 0 { (errors.iter().map(|e| e * e).sum::<f64>() / k as f64).sqrt() } else { f64::NAN },
        median: quantile(&errors, 0.5),
        p90: quantile(&errors, 0.9),
        max: quantile(&errors, 1.0),
        tp_percent: if truth.is_empty() { f64::NAN } else { 100.0 * k as f64 / truth.len() as f64 },
        false_positives: estimated.len() - k,
        duplicates,
        false_negatives: truth.len() - k,
        matches,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_assignment_is_one_to_one_and_optimal_within_the_gate() {
        // Truth at x = 0 and 1, estimates at 0.4 and 0.45, gate 0.5: both estimates are 0.55 m
        // or more from x = 1, so one match only, the cheaper 0.4→0; the other estimate is a
        // duplicate false positive and x = 1 a false negative.
        let truth = [Vector2::new(0.0, 0.0), Vector2::new(1.0, 0.0)];
        let estimated = [Vector2::new(0.4, 0.0), Vector2::new(0.45, 0.0)];
        let s = score_class(LandmarkClass::Pole, &estimated, &truth, 0.5).unwrap();
        assert_eq!(s.matches, vec![(0, 0, 0.4)]);
        assert_eq!((s.false_positives, s.duplicates, s.false_negatives), (1, 1, 1));
        assert_eq!(s.tp_percent, 50.0);
        // With a 0.6 m gate both match: 0.4→0 (0.4) + 0.45→1 (0.55) = 0.95 beats 0.45→0 + 0.4→1
        // (0.45 + 0.6 = 1.05).
        let s = score_class(LandmarkClass::Pole, &estimated, &truth, 0.6).unwrap();
        assert_eq!(s.matches.iter().map(|m| (m.0, m.1)).collect::<Vec<_>>(), vec![(0, 0), (1, 1)]);
        assert!((s.mae - 0.475).abs() < 1e-12 && (s.rmse - ((0.16f64 + 0.3025) / 2.0).sqrt()).abs() < 1e-12);
        assert_eq!((s.false_positives, s.duplicates, s.false_negatives, s.tp_percent), (0, 0, 0, 100.0));
    }
}
