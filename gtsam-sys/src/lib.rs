//! Safe Rust bindings to the parts of [GTSAM](https://gtsam.org) 4.1/4.2 that vinept's factor
//! graph needs: values, factor graphs with the paper's factors, IMU preintegration, iSAM2,
//! Levenberg–Marquardt and marginals.
//!
//! Frames: the navigation frame is ENU (x east, y north, z up; gravity along -z); the body frame
//! is REP-103 `base_link` (x forward, y left, z up). Pose tangent vectors are GTSAM's
//! `[rotation; translation]`, with right (body-frame) perturbations.
//!
//! Every call that GTSAM may throw from returns [`Result`]; the C++ exception's text is kept.

mod bearing_range;
mod camera_observation;
mod error;
mod ffi;
mod graph;
mod imu;
mod keys;
mod noise;
mod solvers;
mod values;

pub use bearing_range::{bearing_local_coordinates, BearingRangeMeasurement};
pub use camera_observation::{CameraCalibration, CameraObservation};
pub use error::{Error, Result};
pub use graph::{FactorGraph, GnssCalibration, Linearization};
pub use imu::{ImuBias, ImuParams, NavState, Preintegration};
pub use keys::Key;
pub use noise::{NoiseModel, RobustKernel};
pub use solvers::{levenberg_marquardt, Factorization, Isam2, Isam2Params, LmParams, Marginals};
pub use values::{Value, Values};

/// The version of the GTSAM library this crate was built against, e.g. `4.1.1`.
pub fn gtsam_version() -> String {
    ffi::bridge::gtsam_version()
}
