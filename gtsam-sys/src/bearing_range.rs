use nalgebra::{DMatrix, Matrix3, Vector2, Vector3};

use crate::error::{Context, Result};
use crate::ffi::bridge;
use crate::noise::NoiseModel;
use crate::values::{vec3_from_ffi, vec3_to_ffi};

/// A body-frame landmark point turned into the bearing–range measurement of the paper.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BearingRangeMeasurement {
    /// Unit bearing u = p / ‖p‖.
    pub bearing: Vector3<f64>,
    /// Range r = ‖p‖.
    pub range: f64,
    /// Σ_BR = J Σxyz Jᵀ in (bearing tangent, range) coordinates, symmetrised and regularised.
    pub covariance: Matrix3<f64>,
}

impl BearingRangeMeasurement {
    /// Converts point `p` with covariance `point_covariance` (both in the body frame).
    ///
    /// J = [Bᵀ (I − u uᵀ) / r ; uᵀ] with B the tangent basis GTSAM's `Unit3` uses at u, so the
    /// covariance is expressed in the coordinates of `BearingRangeFactor`'s error. Eigenvalues
    /// below `eigenvalue_floor` are raised to it, guaranteeing a positive definite model.
    pub fn from_point(
        p: &Vector3<f64>,
        point_covariance: &Matrix3<f64>,
        eigenvalue_floor: f64,
    ) -> Result<Self> {
        let cov: Vec<f64> = point_covariance.transpose().iter().copied().collect();
        let m = bridge::bearing_range_from_point(&vec3_to_ffi(p), &cov, eigenvalue_floor)
            .during("bearing_range_from_point")?;
        Ok(BearingRangeMeasurement {
            bearing: vec3_from_ffi(&m.bearing),
            range: m.range,
            covariance: Matrix3::from_row_slice(&m.covariance),
        })
    }

    /// The Gaussian noise model with this covariance.
    pub fn noise(&self) -> Result<NoiseModel> {
        NoiseModel::covariance(&DMatrix::from_column_slice(
            3,
            3,
            self.covariance.as_slice(),
        ))
    }
}

/// GTSAM's `Unit3::localCoordinates`: the tangent-plane coordinates of direction `other` at
/// `reference` (both need not be unit length).
pub fn bearing_local_coordinates(
    reference: &Vector3<f64>,
    other: &Vector3<f64>,
) -> Result<Vector2<f64>> {
    let v = bridge::bearing_local_coordinates(&vec3_to_ffi(reference), &vec3_to_ffi(other))
        .during("Unit3::localCoordinates")?;
    Ok(Vector2::new(v[0], v[1]))
}
