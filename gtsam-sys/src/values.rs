use std::pin::Pin;

use cxx::UniquePtr;
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::error::{Context, Result};
use crate::ffi::bridge;
use crate::imu::ImuBias;
use crate::keys::Key;

/// An assignment of values to variables (`gtsam::Values`).
pub struct Values {
    pub(crate) inner: UniquePtr<bridge::Values>,
}

/// The variable types vinept stores: poses (`Isometry3`), points and velocities (`Vector3`), IMU
/// biases and scalars (`f64`: a calibration such as a sensor's time offset).
pub trait Value: Sized + private::Sealed {
    #[doc(hidden)]
    fn put(
        &self,
        values: Pin<&mut bridge::Values>,
        key: u64,
        replace: bool,
    ) -> std::result::Result<(), cxx::Exception>;
    #[doc(hidden)]
    fn read(values: &bridge::Values, key: u64) -> std::result::Result<Self, cxx::Exception>;
    #[doc(hidden)]
    fn estimate(isam: &bridge::Isam, key: u64) -> std::result::Result<Self, cxx::Exception>;
}

mod private {
    pub trait Sealed {}
    impl Sealed for nalgebra::Isometry3<f64> {}
    impl Sealed for nalgebra::Vector3<f64> {}
    impl Sealed for crate::imu::ImuBias {}
    impl Sealed for f64 {}
}

pub(crate) fn pose_to_ffi(pose: &Isometry3<f64>) -> bridge::Pose3 {
    let r = pose.rotation.to_rotation_matrix();
    let m = r.matrix();
    let t = pose.translation.vector;
    bridge::Pose3 {
        rotation: [
            m[(0, 0)],
            m[(0, 1)],
            m[(0, 2)],
            m[(1, 0)],
            m[(1, 1)],
            m[(1, 2)],
            m[(2, 0)],
            m[(2, 1)],
            m[(2, 2)],
        ],
        translation: [t.x, t.y, t.z],
    }
}

pub(crate) fn pose_from_ffi(pose: &bridge::Pose3) -> Isometry3<f64> {
    let m = Matrix3::from_row_slice(&pose.rotation);
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m));
    let [x, y, z] = pose.translation;
    Isometry3::from_parts(Translation3::new(x, y, z), rotation)
}

pub(crate) fn vec3_to_ffi(v: &Vector3<f64>) -> bridge::Vec3 {
    bridge::Vec3 {
        x: v.x,
        y: v.y,
        z: v.z,
    }
}

pub(crate) fn vec3_from_ffi(v: &bridge::Vec3) -> Vector3<f64> {
    Vector3::new(v.x, v.y, v.z)
}

impl Value for Isometry3<f64> {
    fn put(
        &self,
        values: Pin<&mut bridge::Values>,
        key: u64,
        replace: bool,
    ) -> std::result::Result<(), cxx::Exception> {
        values.put_pose(key, &pose_to_ffi(self), replace)
    }
    fn read(values: &bridge::Values, key: u64) -> std::result::Result<Self, cxx::Exception> {
        values.pose(key).map(|p| pose_from_ffi(&p))
    }
    fn estimate(isam: &bridge::Isam, key: u64) -> std::result::Result<Self, cxx::Exception> {
        isam.estimate_pose(key).map(|p| pose_from_ffi(&p))
    }
}

impl Value for Vector3<f64> {
    fn put(
        &self,
        values: Pin<&mut bridge::Values>,
        key: u64,
        replace: bool,
    ) -> std::result::Result<(), cxx::Exception> {
        values.put_vector3(key, &vec3_to_ffi(self), replace)
    }
    fn read(values: &bridge::Values, key: u64) -> std::result::Result<Self, cxx::Exception> {
        values.vector3(key).map(|v| vec3_from_ffi(&v))
    }
    fn estimate(isam: &bridge::Isam, key: u64) -> std::result::Result<Self, cxx::Exception> {
        isam.estimate_vector3(key).map(|v| vec3_from_ffi(&v))
    }
}

impl Value for ImuBias {
    fn put(
        &self,
        values: Pin<&mut bridge::Values>,
        key: u64,
        replace: bool,
    ) -> std::result::Result<(), cxx::Exception> {
        values.put_bias(key, &self.to_ffi(), replace)
    }
    fn read(values: &bridge::Values, key: u64) -> std::result::Result<Self, cxx::Exception> {
        values.bias(key).map(|b| ImuBias::from_ffi(&b))
    }
    fn estimate(isam: &bridge::Isam, key: u64) -> std::result::Result<Self, cxx::Exception> {
        isam.estimate_bias(key).map(|b| ImuBias::from_ffi(&b))
    }
}

impl Value for f64 {
    fn put(
        &self,
        values: Pin<&mut bridge::Values>,
        key: u64,
        replace: bool,
    ) -> std::result::Result<(), cxx::Exception> {
        values.put_scalar(key, *self, replace)
    }
    fn read(values: &bridge::Values, key: u64) -> std::result::Result<Self, cxx::Exception> {
        values.scalar(key)
    }
    fn estimate(isam: &bridge::Isam, key: u64) -> std::result::Result<Self, cxx::Exception> {
        isam.estimate_scalar(key)
    }
}

impl Default for Values {
    fn default() -> Self {
        Values {
            inner: bridge::new_values(),
        }
    }
}

impl Clone for Values {
    fn clone(&self) -> Self {
        Values {
            inner: bridge::clone_values(&self.inner),
        }
    }
}

impl Values {
    pub fn new() -> Values {
        Values::default()
    }

    /// Adds a variable; fails if the key is already there.
    pub fn insert<T: Value>(&mut self, key: Key, value: &T) -> Result<()> {
        value
            .put(self.inner.pin_mut(), key.0, false)
            .during("Values::insert")
    }

    /// Replaces a variable's value; fails if the key is not there.
    pub fn update<T: Value>(&mut self, key: Key, value: &T) -> Result<()> {
        value
            .put(self.inner.pin_mut(), key.0, true)
            .during("Values::update")
    }

    /// Reads a variable; fails if it is missing or of another type.
    pub fn get<T: Value>(&self, key: Key) -> Result<T> {
        T::read(&self.inner, key.0).during("Values::at")
    }

    /// Adds every variable of `other`; fails on a key present in both.
    pub fn extend(&mut self, other: &Values) -> Result<()> {
        self.inner
            .pin_mut()
            .insert_all(&other.inner)
            .during("Values::insert")
    }

    pub fn remove(&mut self, key: Key) -> Result<()> {
        self.inner.pin_mut().erase(key.0).during("Values::erase")
    }

    pub fn contains(&self, key: Key) -> bool {
        self.inner.exists(key.0)
    }

    pub fn len(&self) -> usize {
        self.inner.size()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The keys in GTSAM's (ascending) order.
    pub fn keys(&self) -> Vec<Key> {
        self.inner.keys().into_iter().map(Key).collect()
    }

    /// Moves one variable along its manifold by `delta` in GTSAM's tangent coordinates.
    pub fn retract(&mut self, key: Key, delta: &[f64]) -> Result<()> {
        self.inner
            .pin_mut()
            .retract(key.0, delta)
            .during("Values::retract")
    }
}
