use cxx::UniquePtr;
use nalgebra::DMatrix;

use crate::error::{Context, Result};
use crate::ffi::bridge;

/// A GTSAM noise model: Gaussian (diagonal or full covariance), optionally robust.
pub struct NoiseModel {
    pub(crate) inner: UniquePtr<bridge::Noise>,
}

/// M-estimators that down-weight large residuals; `k` is in units of the whitened residual.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RobustKernel {
    Huber(f64),
    Cauchy(f64),
}

impl NoiseModel {
    /// Independent components with the given standard deviations.
    pub fn diagonal(sigmas: &[f64]) -> Result<NoiseModel> {
        let inner = bridge::new_noise_diagonal(sigmas).during("noiseModel::Diagonal::Sigmas")?;
        Ok(NoiseModel { inner })
    }

    /// `dim` independent components with one standard deviation.
    pub fn isotropic(dim: usize, sigma: f64) -> Result<NoiseModel> {
        NoiseModel::diagonal(&vec![sigma; dim])
    }

    /// A full covariance; fails unless it is symmetric positive definite.
    pub fn covariance(covariance: &DMatrix<f64>) -> Result<NoiseModel> {
        let row_major: Vec<f64> = covariance.transpose().iter().copied().collect();
        let inner =
            bridge::new_noise_covariance(&row_major).during("noiseModel::Gaussian::Covariance")?;
        Ok(NoiseModel { inner })
    }

    /// This model wrapped in a robust kernel.
    pub fn robust(&self, kernel: RobustKernel) -> Result<NoiseModel> {
        let (code, k) = match kernel {
            RobustKernel::Huber(k) => (0, k),
            RobustKernel::Cauchy(k) => (1, k),
        };
        let inner =
            bridge::new_noise_robust(&self.inner, code, k).during("noiseModel::Robust::Create")?;
        Ok(NoiseModel { inner })
    }

    pub fn dim(&self) -> usize {
        self.inner.dim()
    }
}
