use cxx::UniquePtr;
use nalgebra::{DMatrix, DVector, Isometry3, UnitQuaternion, Vector3};

use crate::camera_observation::{CameraCalibration, CameraObservation};
use crate::error::{Context, Result};
use crate::ffi::bridge;
use crate::imu::{ImuBias, Preintegration};
use crate::keys::Key;
use crate::noise::NoiseModel;
use crate::values::{pose_to_ffi, vec3_to_ffi, Values};

/// A nonlinear factor graph (`gtsam::NonlinearFactorGraph`) with the factors of the paper.
pub struct FactorGraph {
    pub(crate) inner: UniquePtr<bridge::Graph>,
}

/// One factor's unwhitened error and its Jacobian with respect to each of its keys.
#[derive(Clone, Debug)]
pub struct Linearization {
    pub error: DVector<f64>,
    pub jacobians: Vec<DMatrix<f64>>,
}

/// The variables of the GNSS set-up that a GPS antenna factor involves.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct GnssCalibration {
    /// How late the fixes' stamps are (a scalar, s).
    pub time_offset: Option<Key>,
    /// Where the antenna lies from its nominal lever arm in base_link (a Vector3, m).
    pub lever_arm: Option<Key>,
}

impl GnssCalibration {
    pub fn is_empty(&self) -> bool {
        *self == GnssCalibration::default()
    }

    fn to_ffi(self) -> bridge::GnssCalibrationKeys {
        bridge::GnssCalibrationKeys {
            time_offset: self.time_offset.map_or(0, |k| k.0),
            lever_arm: self.lever_arm.map_or(0, |k| k.0),
            with_time_offset: self.time_offset.is_some(),
            with_lever_arm: self.lever_arm.is_some(),
        }
    }
}

/// Gravity's direction in the ENU navigation frame.
const DOWN: Vector3<f64> = Vector3::new(0.0, 0.0, -1.0);

impl Default for FactorGraph {
    fn default() -> Self {
        FactorGraph {
            inner: bridge::new_graph(),
        }
    }
}

impl FactorGraph {
    pub fn new() -> FactorGraph {
        FactorGraph::default()
    }

    pub fn len(&self) -> usize {
        self.inner.size()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn clear(&mut self) {
        self.inner.pin_mut().clear();
    }

    /// Appends every factor of `other` (factors are shared, not copied).
    pub fn extend(&mut self, other: &FactorGraph) {
        self.inner.pin_mut().add_graph(&other.inner);
    }

    /// The total cost ½ Σ ‖whitened error‖² (robust kernels applied).
    pub fn error(&self, values: &Values) -> Result<f64> {
        self.inner
            .error(&values.inner)
            .during("NonlinearFactorGraph::error")
    }

    /// Factor `index`'s unwhitened error and analytic Jacobians at `values`.
    pub fn linearize_factor(&self, index: usize, values: &Values) -> Result<Linearization> {
        let lin = self
            .inner
            .linearize_factor(index, &values.inner)
            .during("NoiseModelFactor::unwhitenedError")?;
        let rows = lin.error.len();
        let mut offset = 0;
        let jacobians = lin
            .columns
            .iter()
            .map(|&cols| {
                let block = DMatrix::from_row_slice(
                    rows,
                    cols,
                    &lin.jacobians[offset..offset + rows * cols],
                );
                offset += rows * cols;
                block
            })
            .collect();
        Ok(Linearization {
            error: DVector::from_vec(lin.error),
            jacobians,
        })
    }

    pub fn add_prior_pose(
        &mut self,
        key: Key,
        pose: &Isometry3<f64>,
        noise: &NoiseModel,
    ) -> Result<()> {
        self.inner
            .pin_mut()
            .add_prior_pose(key.0, &pose_to_ffi(pose), &noise.inner)
            .during("PriorFactor<Pose3>")
    }

    /// A prior on a velocity or a point.
    pub fn add_prior_vector3(
        &mut self,
        key: Key,
        value: &Vector3<f64>,
        noise: &NoiseModel,
    ) -> Result<()> {
        self.inner
            .pin_mut()
            .add_prior_vector3(key.0, &vec3_to_ffi(value), &noise.inner)
            .during("PriorFactor<Vector3>")
    }

    pub fn add_prior_bias(&mut self, key: Key, bias: &ImuBias, noise: &NoiseModel) -> Result<()> {
        self.inner
            .pin_mut()
            .add_prior_bias(key.0, &bias.to_ffi(), &noise.inner)
            .during("PriorFactor<ConstantBias>")
    }

    /// A prior on a scalar variable (a calibration's nominal value); `noise` is 1-dimensional.
    pub fn add_prior_scalar(&mut self, key: Key, value: f64, noise: &NoiseModel) -> Result<()> {
        self.inner
            .pin_mut()
            .add_prior_scalar(key.0, value, &noise.inner)
            .during("PriorFactor<double>")
    }

    /// Bias random walk between consecutive keyframes (with `ImuFactor`): zero expected change.
    pub fn add_bias_random_walk(&mut self, from: Key, to: Key, noise: &NoiseModel) -> Result<()> {
        self.inner
            .pin_mut()
            .add_between_bias(from.0, to.0, &noise.inner)
            .during("BetweenFactor<ConstantBias>")
    }

    /// A scalar's random walk between consecutive keyframes (a slowly varying calibration such
    /// as a heading bias): zero expected change, `noise` 1-dimensional.
    pub fn add_scalar_random_walk(&mut self, from: Key, to: Key, noise: &NoiseModel) -> Result<()> {
        self.inner
            .pin_mut()
            .add_between_scalar(from.0, to.0, &noise.inner)
            .during("BetweenFactor<double>")
    }

    /// `BetweenFactor<Point3>`: `b - a` should equal `displacement`.
    pub fn add_between_points(
        &mut self,
        a: Key,
        b: Key,
        displacement: &Vector3<f64>,
        noise: &NoiseModel,
    ) -> Result<()> {
        self.inner
            .pin_mut()
            .add_between_point3(a.0, b.0, &vec3_to_ffi(displacement), &noise.inner)
            .during("BetweenFactor<Point3>")
    }

    /// The paper's zero-displacement factor D_n between two landmarks of one DBSCAN cluster.
    pub fn add_zero_displacement(&mut self, a: Key, b: Key, noise: &NoiseModel) -> Result<()> {
        self.add_between_points(a, b, &Vector3::zeros(), noise)
    }

    /// `GPSFactor`: the pose's origin at an ENU position (metres) with a 3×3 noise model.
    pub fn add_gps(&mut self, key: Key, enu: &Vector3<f64>, noise: &NoiseModel) -> Result<()> {
        self.inner
            .pin_mut()
            .add_gps(key.0, &vec3_to_ffi(enu), &noise.inner)
            .during("GPSFactor")
    }

    /// A GPS fix of an antenna mounted at `lever_arm` (metres, body frame `base_link`) rather
    /// than at the pose's origin: the factor (see `cpp/GpsLeverArmFactor.h`) puts `pose * lever_arm`
    /// on the ENU position `enu`, so the fix also involves the rotation. A zero lever arm is
    /// [`FactorGraph::add_gps`]. `noise` is 3-dimensional (metres).
    pub fn add_gps_with_lever_arm(
        &mut self,
        key: Key,
        enu: &Vector3<f64>,
        lever_arm: &Vector3<f64>,
        noise: &NoiseModel,
    ) -> Result<()> {
        self.inner
            .pin_mut()
            .add_gps_lever_arm(
                key.0,
                &vec3_to_ffi(enu),
                &vec3_to_ffi(lever_arm),
                &noise.inner,
            )
            .during("GpsLeverArmFactor")
    }

    /// A GPS fix at an instant after keyframe i, placed through `pim`, the IMU motion
    /// preintegrated from keyframe i to that instant (see `cpp/PreintegratedGpsFactor.h`): the
    /// antenna at `lever_arm` of the predicted pose on the ENU position `enu`. It involves
    /// keyframe i's (pose, velocity) and bias. The factor keeps a copy of `pim` as it is now.
    /// `noise` is 3-dimensional (metres); it should include the preintegration's own position
    /// uncertainty ([`Preintegration::covariance`]).
    pub fn add_gps_preintegrated(
        &mut self,
        i: (Key, Key),
        bias_i: Key,
        pim: &Preintegration,
        enu: &Vector3<f64>,
        lever_arm: &Vector3<f64>,
        noise: &NoiseModel,
    ) -> Result<()> {
        self.inner
            .pin_mut()
            .add_gps_preintegrated(
                i.0 .0,
                i.1 .0,
                bias_i.0,
                &pim.inner,
                &vec3_to_ffi(enu),
                &vec3_to_ffi(lever_arm),
                &noise.inner,
            )
            .during("PreintegratedGpsFactor")
    }

    /// A GPS fix through what of the GNSS set-up the graph estimates (see
    /// `cpp/GpsAntennaFactor.h`): placed through `pim`, the IMU motion preintegrated from
    /// keyframe i to the fix's stamp (an empty one for a fix at keyframe i), the antenna at
    /// `lever_arm` plus the variable `calibration.lever_arm` (when estimated) is taken back along
    /// its velocity by the variable `calibration.time_offset` (when estimated), the body turning
    /// at `angular_velocity` (rad/s, body frame). It involves keyframe i's (pose, velocity), its
    /// bias and those variables. `noise` is 3-dimensional (metres), as for
    /// [`FactorGraph::add_gps_preintegrated`].
    #[allow(clippy::too_many_arguments)]
    pub fn add_gps_antenna(
        &mut self,
        i: (Key, Key),
        bias_i: Key,
        calibration: GnssCalibration,
        pim: &Preintegration,
        enu: &Vector3<f64>,
        lever_arm: &Vector3<f64>,
        angular_velocity: &Vector3<f64>,
        noise: &NoiseModel,
    ) -> Result<()> {
        self.inner
            .pin_mut()
            .add_gps_antenna(
                i.0 .0,
                i.1 .0,
                bias_i.0,
                &calibration.to_ffi(),
                &pim.inner,
                &vec3_to_ffi(enu),
                &vec3_to_ffi(lever_arm),
                &vec3_to_ffi(angular_velocity),
                &noise.inner,
            )
            .during("GpsAntennaFactor")
    }

    /// `Pose3AttitudeFactor` on roll and pitch: the estimated orientation must map the
    /// body-frame gravity direction measured by the AHRS, `R_ahrsᵀ · [0, 0, -1]`, onto the ENU
    /// gravity direction `[0, 0, -1]`. Yaw is left free. `noise` is 2-dimensional (radians).
    pub fn add_attitude(
        &mut self,
        key: Key,
        measured: &UnitQuaternion<f64>,
        noise: &NoiseModel,
    ) -> Result<()> {
        let body_down = measured.inverse() * DOWN;
        self.inner
            .pin_mut()
            .add_attitude(
                key.0,
                &vec3_to_ffi(&DOWN),
                &vec3_to_ffi(&body_down),
                &noise.inner,
            )
            .during("Pose3AttitudeFactor")
    }

    /// The wrap-free heading factor (see `cpp/HeadingFactor.h`): ENU yaw in radians, 2-D noise.
    pub fn add_heading(&mut self, key: Key, yaw: f64, noise: &NoiseModel) -> Result<()> {
        self.inner
            .pin_mut()
            .add_heading(key.0, yaw, &noise.inner)
            .during("HeadingFactor")
    }

    /// The heading factor of an AHRS whose heading is off by the scalar variable `bias` (rad,
    /// counter-clockwise; see `cpp/BiasedHeadingFactor.h`): it measured yaw + bias.
    pub fn add_biased_heading(
        &mut self,
        pose: Key,
        bias: Key,
        yaw: f64,
        noise: &NoiseModel,
    ) -> Result<()> {
        self.inner
            .pin_mut()
            .add_biased_heading(pose.0, bias.0, yaw, &noise.inner)
            .during("BiasedHeadingFactor")
    }

    /// The non-holonomic factor on body lateral and vertical velocity (2-D noise; wrap it in
    /// [`crate::RobustKernel::Huber`] as the paper does).
    pub fn add_non_holonomic(
        &mut self,
        pose: Key,
        velocity: Key,
        noise: &NoiseModel,
    ) -> Result<()> {
        self.inner
            .pin_mut()
            .add_non_holonomic(pose.0, velocity.0, &noise.inner)
            .during("NonHolonomicFactor")
    }

    /// The non-holonomic factor of a rover whose direction of travel departs from base_link's
    /// x axis (see `cpp/NonHolonomicSlipFactor.h`): by the Vector3 variable `travel` = (angle to
    /// the left, angle up, side-slip per m/s² of `lateral_force`, the accelerometer's reading
    /// across the body at the keyframe).
    pub fn add_non_holonomic_slip(
        &mut self,
        (pose, velocity): (Key, Key),
        travel: Key,
        lateral_force: f64,
        noise: &NoiseModel,
    ) -> Result<()> {
        self.inner
            .pin_mut()
            .add_non_holonomic_slip(pose.0, velocity.0, travel.0, lateral_force, &noise.inner)
            .during("NonHolonomicSlipFactor")
    }

    /// The distance the wheels rolled from keyframe i to keyframe j (the length of their move),
    /// off by the scalar variable `scale`, against the length of base_link's move (see
    /// `cpp/WheelOdometryFactor.h`); `noise` is 1-dimensional.
    pub fn add_wheel_odometry(
        &mut self,
        (pose_i, pose_j): (Key, Key),
        scale: Key,
        distance: f64,
        noise: &NoiseModel,
    ) -> Result<()> {
        self.inner
            .pin_mut()
            .add_wheel_odometry(pose_i.0, pose_j.0, scale.0, distance, &noise.inner)
            .during("WheelOdometryFactor")
    }

    /// `BearingRangeFactor<Pose3, Point3>` with a 3×3 noise model in (bearing tangent, range).
    pub fn add_bearing_range(
        &mut self,
        pose: Key,
        landmark: Key,
        bearing: &Vector3<f64>,
        range: f64,
        noise: &NoiseModel,
    ) -> Result<()> {
        self.inner
            .pin_mut()
            .add_bearing_range(
                pose.0,
                landmark.0,
                &vec3_to_ffi(bearing),
                range,
                &noise.inner,
            )
            .during("BearingRangeFactor<Pose3, Point3>")
    }

    /// A bearing–range observation from the camera through the calibrations `calibration`
    /// estimates (see `cpp/CameraObservationFactor.h`): keyframe i's (pose, velocity; the
    /// velocity only with a time offset), the landmark and those calibrations' variables, in
    /// that order. With every calibration at its nominal value (τ 0, rotation 0, scale 1) it is
    /// the bearing–range factor of [`FactorGraph::add_bearing_range`], its bearing error taken
    /// in the measured bearing's tangent plane, where `BearingRangeMeasurement`'s covariance is
    /// expressed.
    pub fn add_camera_observation(
        &mut self,
        i: (Key, Key),
        landmark: Key,
        calibration: CameraCalibration,
        observation: &CameraObservation,
        noise: &NoiseModel,
    ) -> Result<()> {
        self.inner
            .pin_mut()
            .add_camera_observation(
                i.0 .0,
                landmark.0,
                &calibration.to_ffi(i.1),
                &observation.to_ffi(),
                &noise.inner,
            )
            .during("CameraObservationFactor")
    }

    /// `ImuFactor` between keyframes i and j with bias `bias_i` (needs a non-combined
    /// preintegration; add [`FactorGraph::add_bias_random_walk`] too).
    pub fn add_imu(
        &mut self,
        i: (Key, Key),
        j: (Key, Key),
        bias_i: Key,
        pim: &Preintegration,
    ) -> Result<()> {
        self.inner
            .pin_mut()
            .add_imu(i.0 .0, i.1 .0, j.0 .0, j.1 .0, bias_i.0, &pim.inner)
            .during("ImuFactor")
    }

    /// `CombinedImuFactor` between keyframes i and j: (pose, velocity) pairs and both biases.
    pub fn add_combined_imu(
        &mut self,
        i: (Key, Key),
        j: (Key, Key),
        biases: (Key, Key),
        pim: &Preintegration,
    ) -> Result<()> {
        self.inner
            .pin_mut()
            .add_combined_imu(
                i.0 .0,
                i.1 .0,
                j.0 .0,
                j.1 .0,
                biases.0 .0,
                biases.1 .0,
                &pim.inner,
            )
            .during("CombinedImuFactor")
    }
}
