//! The datum offset between two maps of one vineyard: the horizontal shift that brings the most
//! landmarks of one onto landmarks of their class in the other.
//!
//! 1. Every pair of same-class landmarks closer than `max_offset` proposes their difference as
//!    the shift; each proposal is scored by how many landmarks it brings within `tolerance` of a
//!    landmark of their class (a grid of `tolerance` cells keeps that linear in the map's size).
//!    A row of trunks at one spacing fits a shift of one spacing nearly as well as the true one,
//!    but its posts, standing between two vines, then fit none: the posts and the row ends tell
//!    the shifts apart, and `runner_up` says by how much.
//! 2. The best proposal is refined: a one-to-one assignment within `tolerance`, the shift the
//!    σ-weighted mean of the pairs' differences, repeated until it settles.
//!
//! Only a translation: an RTK base set up on another point shifts the whole map, and the
//! heading of every map is held by the same GNSS, so a rotation between two maps is an error of
//! one of them, not of the datum. Written by hand: a vote over a few thousand proposals.

use std::collections::HashMap;

use nalgebra::Vector2;
use serde::Serialize;

use super::{associate, ClassGates, SeasonLandmark};
use crate::landmarks::{AssignmentError, LandmarkClass};

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct AlignParams {
    /// The largest shift looked for, m.
    pub max_offset: f64,
    /// A landmark within this of one of its class in the other map supports a shift, m: two
    /// maps' errors of one landmark together, well under half the closest vine spacing.
    pub tolerance: f64,
    /// Fewest landmarks a shift needs to be taken.
    pub min_support: usize,
}

/// The shift that brings `other` onto `reference` (add it to `other`'s positions).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Alignment {
    /// East, north, m.
    pub offset: [f64; 2],
    /// Its standard error east and north (the pairs' spread over √n), m.
    pub sigma: [f64; 2],
    /// Landmarks paired within the tolerance at the shift.
    pub support: usize,
    /// The support of the best shift farther than two tolerances from it: how clearly the
    /// shift stands out.
    pub runner_up: usize,
}

impl Alignment {
    pub fn offset(&self) -> Vector2<f64> {
        Vector2::from(self.offset)
    }
}

/// Why no shift was taken.
#[derive(Debug, thiserror::Error)]
pub enum AlignError {
    #[error("no shift up to {max_offset} m brings {min_support} landmarks of one map within {tolerance} m of the other's (best: {best}): the maps do not overlap, or their datums differ by more")]
    NoOverlap {
        max_offset: f64,
        tolerance: f64,
        min_support: usize,
        best: usize,
    },
    #[error(transparent)]
    Assignment(#[from] AssignmentError),
}

/// Landmarks of one class bucketed by a square grid of cell `cell`.
struct Grid {
    cell: f64,
    buckets: HashMap<(i64, i64, LandmarkClass), Vec<Vector2<f64>>>,
}

impl Grid {
    fn new(landmarks: &[SeasonLandmark], cell: f64) -> Grid {
        let mut buckets: HashMap<_, Vec<_>> = HashMap::new();
        for l in landmarks {
            let (i, j) = Grid::key(l.xy(), cell);
            buckets.entry((i, j, l.class)).or_default().push(l.xy());
        }
        Grid { cell, buckets }
    }

    fn key(p: Vector2<f64>, cell: f64) -> (i64, i64) {
        ((p.x / cell).floor() as i64, (p.y / cell).floor() as i64)
    }

    /// The landmarks of `class` within `radius` (≤ the cell) of `p`, in a fixed order.
    fn near(
        &self,
        p: Vector2<f64>,
        class: LandmarkClass,
        radius: f64,
    ) -> impl Iterator<Item = Vector2<f64>> + '_ {
        let (i, j) = Grid::key(p, self.cell);
        (-1..=1)
            .flat_map(move |di| (-1..=1).map(move |dj| (i + di, j + dj, class)))
            .filter_map(|k| self.buckets.get(&k))
            .flatten()
            .copied()
            .filter(move |q| (q - p).norm() <= radius)
    }
}

/// How well a shift fits: landmarks supporting it, and their squared residuals' sum.
fn score(
    shift: Vector2<f64>,
    other: &[SeasonLandmark],
    grid: &Grid,
    tolerance: f64,
) -> (usize, f64) {
    let mut support = 0;
    let mut residual = 0.0;
    for l in other {
        let p = l.xy() + shift;
        if let Some(d) = grid
            .near(p, l.class, tolerance)
            .map(|q| (q - p).norm_squared())
            .min_by(f64::total_cmp)
        {
            support += 1;
            residual += d;
        }
    }
    (support, residual)
}

/// The shift that brings `other` onto `reference`.
pub fn align(
    reference: &[SeasonLandmark],
    other: &[SeasonLandmark],
    params: &AlignParams,
) -> Result<Alignment, AlignError> {
    let proposals_grid = Grid::new(reference, params.max_offset);
    let fit_grid = Grid::new(reference, params.tolerance);
    // (support, residual, |shift|, shift), best first: most support, then least residual, then
    // the smaller shift, so ties resolve the same way every run.
    let mut scored: Vec<(usize, f64, f64, Vector2<f64>)> = Vec::new();
    for l in other {
        for q in proposals_grid.near(l.xy(), l.class, params.max_offset) {
            let shift = q - l.xy();
            let (support, residual) = score(shift, other, &fit_grid, params.tolerance);
            scored.push((support, residual, shift.norm(), shift));
        }
    }
    scored.sort_by(|a, b| {
        b.0.cmp(&a.0)
            .then(a.1.total_cmp(&b.1))
            .then(a.2.total_cmp(&b.2))
            .then(a.3.x.total_cmp(&b.3.x))
            .then(a.3.y.total_cmp(&b.3.y))
    });
    let best = scored.first().map_or(0, |s| s.0);
    let no_overlap = || AlignError::NoOverlap {
        max_offset: params.max_offset,
        tolerance: params.tolerance,
        min_support: params.min_support,
        best,
    };
    let &(_, _, _, start) = scored.first().ok_or_else(no_overlap)?;
    if best < params.min_support {
        return Err(no_overlap());
    }
    let gates = ClassGates {
        pole: params.tolerance,
        trunk: params.tolerance,
    };
    let mut shift = start;
    let mut differences = Vec::new();
    for _ in 0..20 {
        let shifted = shifted(other, shift);
        let pairs = associate(&shifted, reference, &gates)?;
        differences = pairs
            .iter()
            .map(|&(i, j)| {
                let (a, b) = (&shifted[i], &reference[j]);
                let w = (a.sigma.component_mul(&a.sigma) + b.sigma.component_mul(&b.sigma))
                    .map(|v| 1.0 / v);
                (b.xy() - a.xy(), w)
            })
            .collect();
        if differences.is_empty() {
            break;
        }
        let weight: Vector2<f64> = differences.iter().map(|(_, w)| w).sum();
        let step = differences
            .iter()
            .map(|(d, w)| d.component_mul(w))
            .sum::<Vector2<f64>>()
            .component_div(&weight);
        shift += step;
        if step.norm() < 1e-7 {
            break;
        }
    }
    if differences.len() < params.min_support {
        return Err(no_overlap());
    }
    let n = differences.len() as f64;
    let mean = differences.iter().map(|(d, _)| d).sum::<Vector2<f64>>() / n;
    let spread = differences
        .iter()
        .map(|(d, _)| (d - mean).component_mul(&(d - mean)))
        .sum::<Vector2<f64>>()
        / (n - 1.0).max(1.0);
    let sigma = spread.map(|v| (v / n).sqrt());
    let runner_up = scored
        .iter()
        .find(|s| (s.3 - shift).norm() > 2.0 * params.tolerance)
        .map_or(0, |s| s.0);
    Ok(Alignment {
        offset: [shift.x, shift.y],
        sigma: [sigma.x, sigma.y],
        support: differences.len(),
        runner_up,
    })
}

/// `landmarks` moved by `shift`.
pub fn shifted(landmarks: &[SeasonLandmark], shift: Vector2<f64>) -> Vec<SeasonLandmark> {
    landmarks
        .iter()
        .map(|l| SeasonLandmark {
            enu: l.enu + shift.push(0.0),
            ..*l
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::super::tests::landmark;
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::StandardNormal;

    /// Two rows 2.5 m apart along a bearing of 20°: a vine every 1.0 m, a post every 5 vines
    /// between two of them.
    fn vineyard() -> Vec<SeasonLandmark> {
        let along = Vector2::new(20f64.to_radians().cos(), 20f64.to_radians().sin());
        let across = Vector2::new(-along.y, along.x);
        let mut out = Vec::new();
        for row in 0..2 {
            for k in 0..30 {
                let p = along * k as f64 + across * (2.5 * row as f64);
                out.push(landmark(out.len() as u64, LandmarkClass::Trunk, p.x, p.y));
                if k % 5 == 0 {
                    let q = p + along * 0.5;
                    out.push(landmark(out.len() as u64, LandmarkClass::Pole, q.x, q.y));
                }
            }
        }
        out
    }

    /// `map` with 5 cm of noise per axis, shifted by `offset`, keeping every `keep`-th landmark
    /// of the first `of` (a campaign that saw part of the vineyard).
    fn season(
        map: &[SeasonLandmark],
        offset: Vector2<f64>,
        seed: u64,
        of: usize,
    ) -> Vec<SeasonLandmark> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        map.iter()
            .take(of)
            .map(|l| {
                let noise = Vector2::new(
                    rng.sample::<f64, _>(StandardNormal),
                    rng.sample(StandardNormal),
                ) * 0.05;
                SeasonLandmark {
                    enu: l.enu + (offset + noise).push(0.0),
                    ..*l
                }
            })
            .collect()
    }

    const PARAMS: AlignParams = AlignParams {
        max_offset: 2.0,
        tolerance: 0.25,
        min_support: 5,
    };

    #[test]
    fn recovers_a_datum_offset_larger_than_a_vine_spacing() {
        let truth = vineyard();
        let reference = season(&truth, Vector2::zeros(), 1, truth.len());
        // 1.3 m east and 0.6 m south: more than a vine spacing, so trunks alone fit other shifts.
        let offset = Vector2::new(1.3, -0.6);
        let other = season(&truth, offset, 2, 40);
        let a = align(&reference, &other, &PARAMS).unwrap();
        // 40 landmarks, each difference of two 5 cm errors: the mean to ≈ 7 cm / √40 ≈ 1.1 cm.
        assert!((a.offset() + offset).norm() < 0.035, "{a:?}");
        assert!(a.support >= 38, "{a:?}");
        assert!(a.runner_up < a.support, "{a:?}");
        assert!(a.sigma.iter().all(|s| *s > 0.005 && *s < 0.02), "{a:?}");
    }

    #[test]
    fn no_overlap_is_an_error_not_a_guess() {
        let truth = vineyard();
        let far: Vec<SeasonLandmark> = shifted(&truth, Vector2::new(100.0, 0.0));
        let e = align(&truth, &far, &PARAMS).unwrap_err().to_string();
        assert!(e.contains("do not overlap"), "{e}");
    }
}
