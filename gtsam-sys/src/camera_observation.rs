//! What a camera observation factor (`cpp/CameraObservationFactor.h`) takes besides its pose
//! and landmark: the observation with the motion and optical centre of its frames, and which of
//! the camera's calibrations the graph estimates.

use nalgebra::Vector3;

use crate::ffi::bridge;
use crate::keys::Key;
use crate::values::vec3_to_ffi;

/// A bearing–range observation in keyframe i's base_link and, in the same frame, what the
/// calibrations need of the frames it came from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraObservation {
    /// The measured unit bearing and range.
    pub bearing: Vector3<f64>,
    pub range: f64,
    /// The body's rate (rad/s) and where base_link stood at the frames' stamps: for the time
    /// offset.
    pub angular_velocity: Vector3<f64>,
    pub stamp_position: Vector3<f64>,
    /// Where the camera's optical centre was, about which a mount rotation and a depth scale
    /// act.
    pub camera_centre: Vector3<f64>,
    /// How base_link was turned at the frames' stamps (a rotation vector): the frame a mount
    /// translation is in.
    pub stamp_rotation: Vector3<f64>,
    /// How long after the camera clock drift's reference the frames were stamped, s.
    pub elapsed: f64,
}

/// The variables of the camera's calibration that the graph estimates (none: a plain
/// bearing–range factor with its error in the measured bearing's tangent plane).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CameraCalibration {
    /// How late the frames' stamps are (a scalar, s).
    pub time_offset: Option<Key>,
    /// The camera clock's drift, the offset's growth per second (a scalar, s/s); estimated only
    /// with the time offset.
    pub clock_drift: Option<Key>,
    /// Where the true optical centre lies from the nominal one in base_link (a Vector3, m).
    pub mount_translation: Option<Key>,
    /// The rotation vector taking the nominal mount to the true one in base_link (a Vector3,
    /// rad).
    pub mount_rotation: Option<Key>,
    /// The reported depth over the true one (a scalar).
    pub depth_scale: Option<Key>,
}

impl CameraCalibration {
    pub fn is_empty(&self) -> bool {
        *self == CameraCalibration::default()
    }

    pub(crate) fn to_ffi(self, velocity: Key) -> bridge::CameraCalibrationKeys {
        let key = |k: Option<Key>| k.map_or(0, |k| k.0);
        bridge::CameraCalibrationKeys {
            velocity: velocity.0,
            time_offset: key(self.time_offset),
            clock_drift: key(self.clock_drift),
            mount_translation: key(self.mount_translation),
            mount_rotation: key(self.mount_rotation),
            depth_scale: key(self.depth_scale),
            with_time_offset: self.time_offset.is_some(),
            with_clock_drift: self.clock_drift.is_some(),
            with_mount_translation: self.mount_translation.is_some(),
            with_mount_rotation: self.mount_rotation.is_some(),
            with_depth_scale: self.depth_scale.is_some(),
        }
    }
}

impl CameraObservation {
    pub(crate) fn to_ffi(self) -> bridge::CameraObservation {
        bridge::CameraObservation {
            bearing: vec3_to_ffi(&self.bearing),
            range: self.range,
            angular_velocity: vec3_to_ffi(&self.angular_velocity),
            stamp_position: vec3_to_ffi(&self.stamp_position),
            camera_centre: vec3_to_ffi(&self.camera_centre),
            stamp_rotation: vec3_to_ffi(&self.stamp_rotation),
            elapsed: self.elapsed,
        }
    }
}
