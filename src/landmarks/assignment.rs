//! The optimal one-to-one assignment between two sets of points within a gate: the Hungarian
//! method (Jonker–Volgenant, the `lapjv` crate), shared by map scoring, gap scoring and the
//! association of one season's map with another's.

use nalgebra::Vector2;

/// The solver refused the cost matrix (a NaN position).
#[derive(Debug, thiserror::Error)]
#[error("assignment failed: {0}")]
pub struct AssignmentError(String);

/// The optimal one-to-one assignment between `estimated` and `truth` (horizontal positions)
/// among pairs within `gate`: (estimate index, truth index, distance), in estimate order. As many
/// pairs as possible, and among those the least total distance.
pub fn assign(
    estimated: &[Vector2<f64>],
    truth: &[Vector2<f64>],
    gate: f64,
) -> Result<Vec<(usize, usize, f64)>, AssignmentError> {
    let (n, m) = (estimated.len(), truth.len());
    if n == 0 || m == 0 {
        return Ok(Vec::new());
    }
    let k = n.max(m);
    // The cost of a pair beyond the gate (and of padding) exceeds any sum of gated distances, so
    // one more pair always wins; no larger, so the sums keep the distances' precision.
    let infeasible = 1.0 + gate * k as f64;
    let distance = |i: usize, j: usize| (estimated[i] - truth[j]).norm();
    let cost = lapjv::Matrix::from_shape_fn((k, k), |(i, j)| {
        if i < n && j < m {
            let d = distance(i, j);
            if d <= gate {
                d
            } else {
                infeasible
            }
        } else {
            infeasible
        }
    });
    let (row_to_col, _) = lapjv::lapjv(&cost).map_err(|e| AssignmentError(format!("{e:?}")))?;
    Ok((0..n)
        .filter_map(|i| {
            let j = row_to_col[i];
            (j < m && distance(i, j) <= gate).then(|| (i, j, distance(i, j)))
        })
        .collect())
}
