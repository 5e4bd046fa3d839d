//! Where vinept's native dependencies are, as `scripts/setup` installs them, and a self-check
//! that the linked GTSAM really solves a graph (`vinept doctor`).

use std::path::PathBuf;

use gtsam_sys::{FactorGraph, Key, LmParams, Marginals, NoiseModel, Values};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

/// The onnxruntime version `scripts/setup` installs.
pub const ONNXRUNTIME_VERSION: &str = "1.31.1";

/// The cache `scripts/setup` fills: `$VINEPT_CACHE`, else `$XDG_CACHE_HOME/vinept`, else
/// `~/.cache/vinept`.
pub fn cache_dir() -> Option<PathBuf> {
    if let Some(dir) = std::env::var_os("VINEPT_CACHE") {
        return Some(PathBuf::from(dir));
    }
    if let Some(dir) = std::env::var_os("XDG_CACHE_HOME").filter(|d| !d.is_empty()) {
        return Some(PathBuf::from(dir).join("vinept"));
    }
    std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache/vinept"))
}

/// The onnxruntime shared library: `ORT_DYLIB_PATH` (ort's own variable) when set, else the copy
/// in the cache. `None` when neither exists.
pub fn onnxruntime_library() -> Option<PathBuf> {
    if let Some(path) = std::env::var_os("ORT_DYLIB_PATH") {
        return Some(PathBuf::from(path)).filter(|p| p.is_file());
    }
    cache_dir()
        .map(|c| {
            c.join(format!(
                "onnxruntime-{ONNXRUNTIME_VERSION}/lib/libonnxruntime.so"
            ))
        })
        .filter(|p| p.is_file())
}

/// Solves a three-pose graph (a pose prior and two GPS fixes along a line) with the linked GTSAM
/// and checks the answer against the hand-worked one: poses at the fixes, σ shrinking to the
/// fixes' σ. Returns the largest position error in metres.
pub fn gtsam_self_check() -> Result<f64, gtsam_sys::Error> {
    let truth: Vec<Vector3<f64>> = (0..3)
        .map(|k| Vector3::new(k as f64, 0.5 * k as f64, 0.0))
        .collect();
    let mut graph = FactorGraph::new();
    let mut initial = Values::new();
    let prior = NoiseModel::diagonal(&[0.1, 0.1, 0.1, 1.0, 1.0, 1.0])?;
    let gps = NoiseModel::isotropic(3, 0.02)?;
    for (k, t) in truth.iter().enumerate() {
        let key = Key::pose(k as u64);
        let pose = Isometry3::from_parts(Translation3::from(*t), UnitQuaternion::identity());
        graph.add_prior_pose(key, &pose, &prior)?;
        graph.add_gps(key, t, &gps)?;
        let guess = Isometry3::from_parts(
            Translation3::from(t + Vector3::new(0.3, -0.2, 0.1)),
            UnitQuaternion::identity(),
        );
        initial.insert(key, &guess)?;
    }
    let solution = gtsam_sys::levenberg_marquardt(&graph, &initial, &LmParams::default())?;
    let marginals = Marginals::new(&graph, &solution)?;
    let mut worst: f64 = 0.0;
    for (k, t) in truth.iter().enumerate() {
        let key = Key::pose(k as u64);
        let pose: Isometry3<f64> = solution.get(key)?;
        worst = worst.max((pose.translation.vector - t).norm());
        let sigma_x = marginals.covariance(key)?[(3, 3)].sqrt();
        if (sigma_x - 0.02).abs() > 0.002 {
            return Err(gtsam_sys::Error {
                operation: "self-check",
                message: format!("marginal σ_x of {key} is {sigma_x:.4} m, expected ≈ 0.0200 m"),
            });
        }
    }
    Ok(worst)
}
