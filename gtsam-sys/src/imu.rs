use cxx::UniquePtr;
use nalgebra::{DMatrix, Isometry3, Matrix3, Vector3};

use crate::error::{Context, Result};
use crate::ffi::bridge;
use crate::values::{pose_from_ffi, pose_to_ffi, vec3_from_ffi, vec3_to_ffi};

/// Accelerometer and gyroscope biases (`gtsam::imuBias::ConstantBias`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ImuBias {
    pub accelerometer: Vector3<f64>,
    pub gyroscope: Vector3<f64>,
}

impl ImuBias {
    pub(crate) fn to_ffi(self) -> bridge::Bias {
        bridge::Bias {
            accelerometer: self.accelerometer.into(),
            gyroscope: self.gyroscope.into(),
        }
    }
    pub(crate) fn from_ffi(b: &bridge::Bias) -> ImuBias {
        ImuBias {
            accelerometer: b.accelerometer.into(),
            gyroscope: b.gyroscope.into(),
        }
    }
}

/// A pose with its navigation-frame velocity (`gtsam::NavState`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NavState {
    pub pose: Isometry3<f64>,
    pub velocity: Vector3<f64>,
}

/// Continuous-time noise densities of the IMU, as GTSAM's `PreintegrationParams` take them.
///
/// Covariances are per unit time: an accelerometer with velocity random walk `n_a` in
/// (m/s²)/√Hz has `accelerometer_covariance = n_a² I`.
#[derive(Clone, Debug, PartialEq)]
pub struct ImuParams {
    /// Magnitude of gravity in m/s²; the navigation frame is ENU (`MakeSharedU`).
    pub gravity: f64,
    pub accelerometer_covariance: Matrix3<f64>,
    pub gyroscope_covariance: Matrix3<f64>,
    /// Error committed by integrating position from velocities.
    pub integration_covariance: Matrix3<f64>,
    /// Bias random walk (used by the combined factor only).
    pub bias_accelerometer_covariance: Matrix3<f64>,
    pub bias_gyroscope_covariance: Matrix3<f64>,
    /// Per sample the gyroscope's covariance grows by this × |ω|² (ω the sample's rate, rad/s):
    /// an error in proportion to the rate (scale factor, axis misalignment) as white noise,
    /// σ_scale² T for errors that persist over an interval T (s).
    pub gyroscope_rate_covariance: f64,
    /// `true` for `CombinedImuFactor` (bias evolves inside the factor), `false` for `ImuFactor`
    /// with separate bias random-walk between-factors.
    pub combined: bool,
}

impl ImuParams {
    /// Parameters from the white-noise densities and bias random walks of a spec sheet.
    pub fn from_densities(
        accelerometer_noise: f64,
        gyroscope_noise: f64,
        accelerometer_bias_walk: f64,
        gyroscope_bias_walk: f64,
        combined: bool,
    ) -> ImuParams {
        ImuParams {
            gravity: 9.81,
            accelerometer_covariance: Matrix3::identity() * accelerometer_noise.powi(2),
            gyroscope_covariance: Matrix3::identity() * gyroscope_noise.powi(2),
            integration_covariance: Matrix3::identity() * 1e-8,
            bias_accelerometer_covariance: Matrix3::identity() * accelerometer_bias_walk.powi(2),
            bias_gyroscope_covariance: Matrix3::identity() * gyroscope_bias_walk.powi(2),
            gyroscope_rate_covariance: 0.0,
            combined,
        }
    }

    fn to_ffi(&self) -> bridge::ImuParams {
        fn m3(m: &Matrix3<f64>) -> [f64; 9] {
            let mut out = [0.0; 9];
            for r in 0..3 {
                for c in 0..3 {
                    out[3 * r + c] = m[(r, c)];
                }
            }
            out
        }
        bridge::ImuParams {
            gravity: self.gravity,
            accelerometer_covariance: m3(&self.accelerometer_covariance),
            gyroscope_covariance: m3(&self.gyroscope_covariance),
            integration_covariance: m3(&self.integration_covariance),
            bias_accelerometer_covariance: m3(&self.bias_accelerometer_covariance),
            bias_gyroscope_covariance: m3(&self.bias_gyroscope_covariance),
            gyroscope_rate_covariance: self.gyroscope_rate_covariance,
            combined: self.combined,
        }
    }
}

/// IMU measurements between two keyframes compressed on-manifold (Forster et al.).
pub struct Preintegration {
    pub(crate) inner: UniquePtr<bridge::Preintegrated>,
}

impl Preintegration {
    /// Starts preintegrating with the bias estimate `bias`.
    pub fn new(params: &ImuParams, bias: &ImuBias) -> Result<Preintegration> {
        let inner = bridge::new_preintegrated(&params.to_ffi(), &bias.to_ffi())
            .during("PreintegrationParams")?;
        Ok(Preintegration { inner })
    }

    /// Adds one IMU sample: specific force (m/s²) and angular rate (rad/s), body frame, held for
    /// `dt` seconds.
    pub fn integrate(
        &mut self,
        acceleration: &Vector3<f64>,
        angular_velocity: &Vector3<f64>,
        dt: f64,
    ) -> Result<()> {
        self.inner
            .pin_mut()
            .integrate(
                &vec3_to_ffi(acceleration),
                &vec3_to_ffi(angular_velocity),
                dt,
            )
            .during("integrateMeasurement")
    }

    /// Empties the buffer, to start the next keyframe interval with a new bias estimate.
    pub fn reset(&mut self, bias: &ImuBias) {
        self.inner.pin_mut().reset(&bias.to_ffi());
    }

    /// Seconds integrated since the last reset.
    pub fn delta_t(&self) -> f64 {
        self.inner.delta_t()
    }

    /// The state reached from `state` under the integrated measurements: an initial guess.
    pub fn predict(&self, state: &NavState, bias: &ImuBias) -> Result<NavState> {
        let s = bridge::NavState {
            pose: pose_to_ffi(&state.pose),
            velocity: vec3_to_ffi(&state.velocity),
        };
        let out = self
            .inner
            .predict(&s, &bias.to_ffi())
            .during("PreintegrationBase::predict")?;
        Ok(NavState {
            pose: pose_from_ffi(&out.pose),
            velocity: vec3_from_ffi(&out.velocity),
        })
    }

    /// Covariance of the preintegrated measurement (9×9, or 15×15 for the combined factor).
    pub fn covariance(&self) -> DMatrix<f64> {
        crate::solvers::square_row_major(self.inner.covariance())
    }
}
