use cxx::UniquePtr;
use nalgebra::DMatrix;

use crate::error::{Context, Result};
use crate::ffi::bridge;
use crate::graph::FactorGraph;
use crate::keys::Key;
use crate::values::{Value, Values};

pub(crate) fn square_row_major(data: Vec<f64>) -> DMatrix<f64> {
    let n = (data.len() as f64).sqrt().round() as usize;
    DMatrix::from_row_slice(n, n, &data)
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Factorization {
    Cholesky,
    Qr,
}

/// `gtsam::ISAM2Params`, defaults as GTSAM's.
#[derive(Clone, Debug, PartialEq)]
pub struct Isam2Params {
    /// Relinearise a variable when a component of its delta exceeds this (tangent space).
    pub relinearize_threshold: f64,
    /// Per variable type instead: (key character, one threshold per tangent component, e.g.
    /// `('x', [rx, ry, rz, tx, ty, tz])` for `Pose3`). When not empty it replaces
    /// `relinearize_threshold` and must cover every type: [`Isam2::update`] refuses a new
    /// variable whose type has no entry of its dimension.
    pub type_thresholds: Vec<(u8, Vec<f64>)>,
    /// Check for relinearisation every this many updates.
    pub relinearize_skip: i32,
    pub enable_relinearization: bool,
    pub factorization: Factorization,
}

impl Default for Isam2Params {
    fn default() -> Self {
        Isam2Params {
            relinearize_threshold: 0.1,
            type_thresholds: Vec::new(),
            relinearize_skip: 10,
            enable_relinearization: true,
            factorization: Factorization::Cholesky,
        }
    }
}

/// The incremental smoother (`gtsam::ISAM2`).
pub struct Isam2 {
    inner: UniquePtr<bridge::Isam>,
}

impl Isam2 {
    pub fn new(params: &Isam2Params) -> Isam2 {
        let p = bridge::IsamParams {
            relinearize_threshold: params.relinearize_threshold,
            type_thresholds: params
                .type_thresholds
                .iter()
                .map(|(c, t)| bridge::TypeThreshold {
                    symbol: *c,
                    threshold: t.clone(),
                })
                .collect(),
            relinearize_skip: params.relinearize_skip,
            enable_relinearization: params.enable_relinearization,
            use_qr: params.factorization == Factorization::Qr,
        };
        Isam2 {
            inner: bridge::new_isam(&p),
        }
    }

    /// Adds new factors and the initial guesses of the new variables they involve.
    pub fn update(&mut self, factors: &FactorGraph, new_values: &Values) -> Result<()> {
        self.inner
            .pin_mut()
            .update(&factors.inner, &new_values.inner)
            .during("ISAM2::update")
    }

    /// One more relinearisation/elimination pass without new factors.
    pub fn iterate(&mut self) -> Result<()> {
        self.inner.pin_mut().update_again().during("ISAM2::update")
    }

    pub fn estimate(&self) -> Result<Values> {
        Ok(Values {
            inner: self.inner.estimate().during("ISAM2::calculateEstimate")?,
        })
    }

    /// One variable's current estimate (`ISAM2::calculateEstimate<T>(key)`): the same value as
    /// `estimate()?.get(key)`, without copying every variable of the smoother. Fails if the key
    /// is not in the smoother or holds another type.
    pub fn estimate_of<T: Value>(&self, key: Key) -> Result<T> {
        T::estimate(&self.inner, key.0).during("ISAM2::calculateEstimate")
    }

    /// Marginal covariance of one variable in its tangent space.
    pub fn marginal_covariance(&self, key: Key) -> Result<DMatrix<f64>> {
        self.inner
            .marginal_covariance(key.0)
            .map(square_row_major)
            .during("ISAM2::marginalCovariance")
    }

    /// Every factor the smoother holds, for a batch re-optimisation.
    pub fn factors(&self) -> FactorGraph {
        FactorGraph {
            inner: self.inner.factors(),
        }
    }
}

/// `gtsam::LevenbergMarquardtParams` (the subset vinept tunes), defaults as GTSAM's.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LmParams {
    pub max_iterations: u32,
    pub relative_error_tol: f64,
    pub absolute_error_tol: f64,
}

impl Default for LmParams {
    fn default() -> Self {
        LmParams {
            max_iterations: 100,
            relative_error_tol: 1e-5,
            absolute_error_tol: 1e-5,
        }
    }
}

/// Batch Levenberg–Marquardt from `initial`.
pub fn levenberg_marquardt(
    graph: &FactorGraph,
    initial: &Values,
    params: &LmParams,
) -> Result<Values> {
    let p = bridge::LmParams {
        max_iterations: params.max_iterations,
        relative_error_tol: params.relative_error_tol,
        absolute_error_tol: params.absolute_error_tol,
    };
    let inner = bridge::levenberg_marquardt(&graph.inner, &initial.inner, &p)
        .during("LevenbergMarquardtOptimizer")?;
    Ok(Values { inner })
}

/// Marginal covariances of a solved graph (`gtsam::Marginals`).
pub struct Marginals {
    inner: UniquePtr<bridge::Marginals>,
}

impl Marginals {
    pub fn new(graph: &FactorGraph, solution: &Values) -> Result<Marginals> {
        Ok(Marginals {
            inner: bridge::new_marginals(&graph.inner, &solution.inner).during("Marginals")?,
        })
    }

    pub fn covariance(&self, key: Key) -> Result<DMatrix<f64>> {
        self.inner
            .covariance(key.0)
            .map(square_row_major)
            .during("Marginals::marginalCovariance")
    }
}
