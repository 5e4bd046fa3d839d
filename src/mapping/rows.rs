//! Row assignment: the vineyard row each map point stands in, from the map alone. Trunks and
//! poles of a vineyard stand on parallel, straight or gently bowed lines, so
//! 1. the rows' direction is the one across which the points' offsets bunch most tightly: over
//!    all directions, the sum of squared counts of a histogram of the offsets (a sharper
//!    histogram, a larger sum), searched coarsely and then finely around the best;
//! 2. the rows are the runs of sorted offsets that no gap wider than `gap` breaks; a run of
//!    fewer than `min_landmarks` points (a stray point between rows) gets no row.
//!
//! Rows are numbered from 0 across them, towards the left of the row direction that points
//! east (north for rows running due north–south), as `vinept simulate` numbers its rows.
//! Written by hand: a 1-D histogram search has no crate, and is a few lines.
//!
//! Rows bowed by more than about half the row spacing, or blocks of rows at different angles,
//! need a survey's row numbers instead.

use nalgebra::Vector2;

/// Histogram bin, m: below a plant's jitter across its row (a few cm) it would split rows into
/// bins; above the row spacing it would merge them.
const BIN: f64 = 0.1;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RowParams {
    /// Offsets across the rows farther apart than this start a new row, m.
    pub gap: f64,
    /// Fewest map points of a row.
    pub min_landmarks: usize,
}

/// The rows found: their direction and each point's row.
#[derive(Clone, Debug, PartialEq)]
pub struct RowAssignment {
    /// Azimuth of the rows, rad counter-clockwise from east, in (-π/2, π/2].
    pub azimuth: f64,
    /// Per input point, its row number, or None.
    pub rows: Vec<Option<u32>>,
    pub row_count: u32,
}

/// How tightly the offsets across direction `azimuth` bunch: Σ count² over bins of [`BIN`],
/// averaged over two bin phases so that a row on a bin edge scores as one in a bin's middle.
fn sharpness(points: &[Vector2<f64>], azimuth: f64) -> f64 {
    let normal = Vector2::new(-azimuth.sin(), azimuth.cos());
    let mut total = 0.0;
    for phase in [0.0, 0.5] {
        let mut bins: Vec<i64> = points
            .iter()
            .map(|p| (p.dot(&normal) / BIN + phase).floor() as i64)
            .collect();
        bins.sort_unstable();
        total += bins
            .chunk_by(|a, b| a == b)
            .map(|run| (run.len() * run.len()) as f64)
            .sum::<f64>();
    }
    total
}

/// The best azimuth in [from, from + span) at `steps` even steps (the first on a tie).
fn search(points: &[Vector2<f64>], from: f64, span: f64, steps: usize) -> f64 {
    (0..steps)
        .map(|i| from + span * i as f64 / steps as f64)
        .map(|a| (a, sharpness(points, a)))
        .fold((from, f64::NEG_INFINITY), |best, c| {
            if c.1 > best.1 {
                c
            } else {
                best
            }
        })
        .0
}

/// The principal direction of `points` (ENU east, north): the axis along which they spread most,
/// with a fixed sign (towards east; north for a line due north–south), so that the same row runs
/// the same way every time.
pub fn principal_direction(points: &[Vector2<f64>]) -> Vector2<f64> {
    let mean = points.iter().sum::<Vector2<f64>>() / points.len().max(1) as f64;
    let scatter = points
        .iter()
        .map(|p| (p - mean) * (p - mean).transpose())
        .sum::<nalgebra::Matrix2<f64>>();
    let eigen = scatter.symmetric_eigen();
    let along = eigen
        .eigenvectors
        .column(eigen.eigenvalues.imax())
        .into_owned();
    if along.x + 1e-12 * along.y < 0.0 {
        -along
    } else {
        along
    }
}

/// Assigns each of `points` (ENU east, north) a row. Fewer than two points: no rows.
pub fn assign_rows(points: &[Vector2<f64>], params: &RowParams) -> RowAssignment {
    use std::f64::consts::{FRAC_PI_2, PI};
    if points.len() < 2 {
        return RowAssignment {
            azimuth: 0.0,
            rows: vec![None; points.len()],
            row_count: 0,
        };
    }
    // 0.5° then 0.01° steps: at 100 m a 0.01° error moves a row end by 2 cm.
    let coarse = search(points, -FRAC_PI_2, PI, 360);
    let step = PI / 360.0;
    let mut azimuth = search(points, coarse - step, 2.0 * step, 100);
    if azimuth <= -FRAC_PI_2 {
        azimuth += PI;
    } else if azimuth > FRAC_PI_2 {
        azimuth -= PI;
    }
    let normal = Vector2::new(-azimuth.sin(), azimuth.cos());
    let mut order: Vec<(f64, usize)> = points
        .iter()
        .enumerate()
        .map(|(i, p)| (p.dot(&normal), i))
        .collect();
    order.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let mut rows = vec![None; points.len()];
    let mut row_count = 0;
    for run in order.chunk_by(|a, b| b.0 - a.0 <= params.gap) {
        if run.len() >= params.min_landmarks.max(1) {
            for &(_, i) in run {
                rows[i] = Some(row_count);
            }
            row_count += 1;
        }
    }
    RowAssignment {
        azimuth,
        rows,
        row_count,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PARAMS: RowParams = RowParams {
        gap: 1.0,
        min_landmarks: 3,
    };

    /// Rows `spacing` apart at `azimuth`, plants every metre, each row bowed by `bow` at its
    /// middle and jittered ±2 cm across (a fixed pattern, no randomness).
    fn vineyard(
        azimuth_deg: f64,
        rows: u32,
        spacing: f64,
        bow: f64,
        plants: u32,
    ) -> Vec<(Vector2<f64>, u32)> {
        let a = azimuth_deg.to_radians();
        let (along, across) = (
            Vector2::new(a.cos(), a.sin()),
            Vector2::new(-a.sin(), a.cos()),
        );
        let mut points = Vec::new();
        for r in 0..rows {
            for k in 0..plants {
                let s = k as f64;
                let sideways = bow * (std::f64::consts::PI * s / (plants - 1) as f64).sin()
                    + 0.02 * ((k * 7 + r * 3) % 5) as f64 / 2.0
                    - 0.02;
                points.push((
                    Vector2::new(100.0, -40.0)
                        + along * s
                        + across * (r as f64 * spacing + sideways),
                    r,
                ));
            }
        }
        points
    }

    fn check(azimuth_deg: f64, bow: f64) {
        let truth = vineyard(azimuth_deg, 4, 2.5, bow, 60);
        let points: Vec<Vector2<f64>> = truth.iter().map(|t| t.0).collect();
        let found = assign_rows(&points, &PARAMS);
        assert_eq!(found.row_count, 4, "azimuth {azimuth_deg}°, bow {bow} m");
        for ((_, row), got) in truth.iter().zip(&found.rows) {
            assert_eq!(*got, Some(*row), "azimuth {azimuth_deg}°, bow {bow} m");
        }
        // The search finds the row direction to within the bow's tilt.
        let error = (found.azimuth - azimuth_deg.to_radians()).to_degrees();
        assert!(
            error.abs() < 0.6,
            "azimuth {} found as {}°",
            azimuth_deg,
            found.azimuth.to_degrees()
        );
    }

    #[test]
    fn straight_and_bowed_rows_at_any_heading_are_numbered_as_the_simulator_numbers_them() {
        for azimuth in [0.0, 20.0, 47.3, 89.0, -35.0] {
            check(azimuth, 0.0);
            check(azimuth, 0.4);
        }
    }

    #[test]
    fn rows_pointing_west_are_numbered_towards_the_left_of_east() {
        // The same vineyard described from its other end: rows at 200° are rows at 20°, and the
        // left of 20° is where the numbering grows, so row r of the 200° description (which
        // grows to the left of 200°) is row 3 − r.
        let truth = vineyard(200.0, 4, 2.5, 0.0, 40);
        let points: Vec<Vector2<f64>> = truth.iter().map(|t| t.0).collect();
        let found = assign_rows(&points, &PARAMS);
        assert!(
            (found.azimuth.to_degrees() - 20.0).abs() < 0.1,
            "{}",
            found.azimuth.to_degrees()
        );
        for ((_, row), got) in truth.iter().zip(&found.rows) {
            assert_eq!(*got, Some(3 - row));
        }
    }

    #[test]
    fn a_stray_point_between_rows_gets_no_row() {
        let mut points: Vec<Vector2<f64>> = vineyard(0.0, 2, 2.5, 0.0, 20)
            .into_iter()
            .map(|t| t.0)
            .collect();
        // Rows at north −40 and −37.5; the stray point halfway, 1.25 m from both.
        points.push(Vector2::new(110.0, -38.75));
        let found = assign_rows(&points, &PARAMS);
        assert_eq!(found.row_count, 2);
        assert_eq!(found.rows.last(), Some(&None));
        assert_eq!(found.rows.iter().filter(|r| r.is_none()).count(), 1);
    }

    #[test]
    fn too_few_points_make_no_rows() {
        assert_eq!(assign_rows(&[], &PARAMS).rows, Vec::<Option<u32>>::new());
        assert_eq!(
            assign_rows(&[Vector2::new(1.0, 2.0)], &PARAMS).rows,
            vec![None]
        );
    }
}
