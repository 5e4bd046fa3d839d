//! The gaps of an inventory (`vinept inventory`'s gaps.geojson) against a simulated layout's
//! known missing vines (`missing_vines` of `<campaign>_truth.json`): a one-to-one assignment
//! within a radius, precision and recall.
//!
//! A campaign maps only the stretches of rows its camera faced, so only the missing vines on
//! them count: those with a mapped landmark within `extent` (less than a row spacing, so the
//! neighbouring row's landmarks do not pull in an unmapped row's gaps).

use std::path::Path;

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

use super::{field, read, EvalError};
use crate::geo::{Datum, Geodetic};
use crate::landmarks::assign;

#[derive(Deserialize)]
struct MissingVine {
    base_enu: [f64; 3],
}

#[derive(Deserialize)]
struct Truth {
    datum: Geodetic,
    missing_vines: Option<Vec<MissingVine>>,
}

/// The datum and the missing vines (horizontal ENU in it) of a `<campaign>_truth.json`.
pub fn read_missing_vines(path: &Path) -> Result<(Datum, Vec<Vector2<f64>>), EvalError> {
    let truth: Truth = serde_json::from_str(&read(path)?).map_err(|e| field(path, "(file)", e))?;
    let missing = truth.missing_vines.ok_or_else(|| {
        field(path, "missing_vines", "absent: the campaign was simulated before vinept recorded its missing vines; simulate it again")
    })?;
    Ok((
        Datum(truth.datum),
        missing
            .iter()
            .map(|m| Vector2::new(m.base_enu[0], m.base_enu[1]))
            .collect(),
    ))
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct PlaceScores {
    /// True places (missing vines, changes) on the mapped stretches.
    pub truth: usize,
    pub estimated: usize,
    pub matched: usize,
    /// matched / estimated, and matched / truth (None when there is nothing to divide by).
    pub precision: Option<f64>,
    pub recall: Option<f64>,
    /// Mean distance of the matched pairs, m.
    pub mean_error: Option<f64>,
    pub radius: f64,
    pub extent: f64,
}

/// Scores places found (gaps, changes) against the true places (`missing`) near the `mapped`
/// landmarks, all horizontal ENU positions in one frame.
pub fn score_places(
    estimated: &[Vector2<f64>],
    missing: &[Vector2<f64>],
    mapped: &[Vector2<f64>],
    radius: f64,
    extent: f64,
) -> Result<PlaceScores, EvalError> {
    let truth: Vec<Vector2<f64>> = missing
        .iter()
        .filter(|m| mapped.iter().any(|p| (*p - **m).norm() <= extent))
        .copied()
        .collect();
    let matches = assign(estimated, &truth, radius).map_err(|e| EvalError::Input(e.to_string()))?;
    let ratio = |a: usize, b: usize| (b > 0).then(|| a as f64 / b as f64);
    Ok(PlaceScores {
        truth: truth.len(),
        estimated: estimated.len(),
        matched: matches.len(),
        precision: ratio(matches.len(), estimated.len()),
        recall: ratio(matches.len(), truth.len()),
        mean_error: (!matches.is_empty())
            .then(|| matches.iter().map(|m| m.2).sum::<f64>() / matches.len() as f64),
        radius,
        extent,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_worked_by_hand() {
        // A mapped stretch along x from 0 to 10 m; missing vines at 3, 6 and 20 (beyond it).
        let mapped: Vec<Vector2<f64>> = (0..=10).map(|x| Vector2::new(x as f64, 0.0)).collect();
        let missing = [3.0, 6.0, 20.0].map(|x| Vector2::new(x, 0.0));
        // Found: 3.1 (right), 7.0 (a vine the map lacks, not a missing one), 6.4 (right).
        let estimated = [3.1, 7.0, 6.4].map(|x| Vector2::new(x, 0.0));
        let s = score_places(&estimated, &missing, &mapped, 0.5, 1.5).unwrap();
        assert_eq!((s.truth, s.estimated, s.matched), (2, 3, 2));
        assert!((s.precision.unwrap() - 2.0 / 3.0).abs() < 1e-12);
        assert_eq!(s.recall, Some(1.0));
        assert!((s.mean_error.unwrap() - 0.25).abs() < 1e-12);
        let none = score_places(&[], &missing, &[], 0.5, 1.5).unwrap();
        assert_eq!((none.truth, none.precision, none.recall), (0, None, None));
    }
}
