//! What no working sensor sends, caught before it reaches the estimator: numbers that are not
//! finite, rates and accelerations past any IMU's range, quaternions far from unit length,
//! fixes off the globe, intrinsics that project nowhere, header stamps far from the time the
//! message was recorded. A sample that cannot be used is refused with the reason; one that can
//! be repaired (a quaternion slightly off unit length) is, and the stream counts both with
//! their first example.
// Decoders of recorded bytes: a bad recording is an error, never a panic.
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)
)]

use nalgebra::{Quaternion, Vector3};

use super::sensors::{
    CameraIntrinsics, FrameTransform, GnssFix, ImuSample, MagneticSample, WheelSample,
};

/// Beyond every MEMS IMU's range (±16 g, ±2000 °/s are the widest common ones): a reading past
/// these is a driver's garbage, not motion.
const MAX_ACCELERATION: f64 = 50.0 * 9.81;
const MAX_ANGULAR_RATE: f64 = 100.0;
/// The Earth's field is 25–65 µT; a magnet held to the sensor reaches millitesla.
const MAX_MAGNETIC_FIELD: f64 = 0.01;
/// Float32 drivers and message round trips leave quaternions this far from unit length.
const UNIT_TOLERANCE: f64 = 1e-3;
/// Farther than this from unit length a quaternion is not a rotation someone meant.
const REPAIRABLE: f64 = 0.1;

/// What was repaired in a sample that is used.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Repair {
    /// A quaternion off unit length by more than float rounding, scaled to unit length.
    Normalised,
    /// The AHRS orientation was unusable and is ignored; the rates and accelerations are used.
    OrientationDropped,
}

impl Repair {
    pub fn key(self, role: &str) -> String {
        match self {
            Repair::Normalised => format!("{role}_quaternion_normalised"),
            Repair::OrientationDropped => format!("{role}_orientation_dropped"),
        }
    }
}

fn finite(v: &Vector3<f64>) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// A quaternion's length decides: unit, repairable, or no rotation at all.
fn unit_quaternion(q: &Quaternion<f64>) -> Result<Option<Repair>, String> {
    let norm = q.norm();
    if !norm.is_finite() {
        return Err("quaternion is not finite".into());
    }
    match (norm - 1.0).abs() {
        d if d <= UNIT_TOLERANCE => Ok(None),
        d if d <= REPAIRABLE => Ok(Some(Repair::Normalised)),
        _ => Err(format!("quaternion of length {norm:.3}, not a rotation")),
    }
}

/// A header stamp within `max_offset_ns` of the message's log (receive) time.
pub fn stamp(stamp: u64, log_time: u64, max_offset_ns: u64) -> Result<(), String> {
    if stamp.abs_diff(log_time) <= max_offset_ns {
        return Ok(());
    }
    Err(format!(
        "header stamp {:.3} s is {:.1} s from the log time (input.max_stamp_offset {:.1} s): a clock not synchronised, or a driver that does not stamp",
        stamp as f64 * 1e-9,
        (stamp as f64 - log_time as f64) * 1e-9,
        max_offset_ns as f64 * 1e-9
    ))
}

/// `raw`: the quaternion as sent, before [`ImuSample`] normalised it.
pub fn imu(sample: &mut ImuSample, raw: &Quaternion<f64>) -> Result<Option<Repair>, String> {
    if !finite(&sample.angular_velocity) || !finite(&sample.linear_acceleration) {
        return Err("angular velocity or linear acceleration is not finite".into());
    }
    let (a, w) = (
        sample.linear_acceleration.norm(),
        sample.angular_velocity.norm(),
    );
    if a > MAX_ACCELERATION || w > MAX_ANGULAR_RATE {
        return Err(format!(
            "|a| = {a:.3e} m/s², |ω| = {w:.3e} rad/s: past any IMU's range"
        ));
    }
    if sample.orientation.is_none() {
        return Ok(None);
    }
    match unit_quaternion(raw) {
        Ok(repair) => Ok(repair),
        Err(_) => {
            sample.orientation = None;
            sample.orientation_covariance = None;
            Ok(Some(Repair::OrientationDropped))
        }
    }
}

pub fn gnss(fix: &GnssFix) -> Result<(), String> {
    let (lat, lon, alt) = (fix.latitude, fix.longitude, fix.altitude);
    // Below the Dead Sea shore or above any vineyard's aircraft: a receiver's garbage.
    if !(lat.abs() <= 90.0 && lon.abs() <= 180.0 && (-1000.0..=10_000.0).contains(&alt)) {
        return Err(format!(
            "latitude {lat}, longitude {lon}, altitude {alt} m is not a place on Earth"
        ));
    }
    if let Some(c) = &fix.covariance {
        if !c.iter().all(|x| x.is_finite()) || (0..3).any(|i| c[(i, i)] < 0.0) {
            return Err(format!(
                "position covariance {:?} is not a covariance",
                c.as_slice()
            ));
        }
    }
    Ok(())
}

pub fn magnetic(sample: &MagneticSample) -> Result<(), String> {
    let b = sample.field.norm();
    if !finite(&sample.field) || b > MAX_MAGNETIC_FIELD {
        return Err(format!(
            "field of {b:.3e} T: not finite, or past any magnetometer's range"
        ));
    }
    Ok(())
}

/// Faster than any field rover or car drives, or turns: an encoder's overflow or a garbage
/// message.
const MAX_WHEEL_SPEED: f64 = 50.0;
const MAX_WHEEL_YAW_RATE: f64 = 10.0;

pub fn wheel(sample: &WheelSample) -> Result<(), String> {
    let (v, u, w) = (sample.forward, sample.lateral, sample.yaw_rate);
    if !(v.abs() <= MAX_WHEEL_SPEED && u.abs() <= MAX_WHEEL_SPEED && w.abs() <= MAX_WHEEL_YAW_RATE)
    {
        return Err(format!(
            "twist of {v} m/s forward, {u} m/s across, {w} rad/s: not finite, or faster than any rover"
        ));
    }
    Ok(())
}

pub fn intrinsics(k: &CameraIntrinsics) -> Result<(), String> {
    let positive = |v: f64| v.is_finite() && v > 0.0;
    if k.width == 0
        || k.height == 0
        || !positive(k.fx)
        || !positive(k.fy)
        || !k.cx.is_finite()
        || !k.cy.is_finite()
        || !k.distortion.iter().all(|d| d.is_finite())
    {
        return Err(format!(
            "{}×{} with fx {}, fy {}, cx {}, cy {}, distortion {:?}: not a camera (sizes and focal lengths must be positive, all finite)",
            k.width, k.height, k.fx, k.fy, k.cx, k.cy, k.distortion
        ));
    }
    Ok(())
}

/// `raw`: the rotation as sent, before [`FrameTransform`] normalised it.
pub fn transform(t: &FrameTransform, raw: &Quaternion<f64>) -> Result<Option<Repair>, String> {
    let what = |reason: String| format!("{} → {}: {reason}", t.parent, t.child);
    if !finite(&t.translation) {
        return Err(what("translation is not finite".into()));
    }
    unit_quaternion(raw).map_err(what)
}

/// The quaternion a ROS message carries, as nalgebra holds it.
pub fn raw_quaternion(q: &super::ros::msgs::Quaternion) -> Quaternion<f64> {
    Quaternion::new(q.w, q.x, q.y, q.z)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    fn sample(q: Quaternion<f64>) -> ImuSample {
        ImuSample {
            stamp: 0,
            orientation: Some(UnitQuaternion::from_quaternion(q)),
            orientation_covariance: None,
            angular_velocity: Vector3::new(0.0, 0.0, 0.1),
            linear_acceleration: Vector3::new(0.0, 0.0, 9.81),
            angular_velocity_covariance: None,
            linear_acceleration_covariance: None,
            frame_id: "imu".into(),
        }
    }

    #[test]
    fn quaternions_off_unit_length_are_repaired_or_dropped() {
        let q = Quaternion::new(0.9, 0.1, 0.0, 0.0).normalize();
        assert_eq!(imu(&mut sample(q), &q), Ok(None));
        assert_eq!(
            imu(&mut sample(q * 1.05), &(q * 1.05)),
            Ok(Some(Repair::Normalised))
        );
        // The non-unit quaternion (length 2): the orientation goes, the sample stays.
        let mut s = sample(q * 2.0);
        assert_eq!(
            imu(&mut s, &(q * 2.0)),
            Ok(Some(Repair::OrientationDropped))
        );
        assert_eq!(s.orientation, None);
        let mut s = sample(q);
        s.linear_acceleration.x = 1e300;
        assert!(imu(&mut s, &q)
            .unwrap_err()
            .contains("past any IMU's range"));
        s.linear_acceleration.x = f64::NAN;
        assert!(imu(&mut s, &q).unwrap_err().contains("not finite"));
    }

    #[test]
    fn stamps_far_from_the_log_time_are_refused() {
        let s = 1_700_000_000_000_000_000u64;
        assert_eq!(stamp(s - 80_000_000, s, 5_000_000_000), Ok(()));
        let err = stamp(0, s, 5_000_000_000).unwrap_err();
        assert!(
            err.contains("is -1700000000.0 s from the log time"),
            "{err}"
        );
    }

    #[test]
    fn fixes_off_the_globe_are_refused() {
        let fix = GnssFix {
            stamp: 0,
            status: super::super::sensors::FixStatus::Gbas,
            latitude: 91.0,
            longitude: 11.0,
            altitude: 50.0,
            covariance: None,
            covariance_type: super::super::sensors::CovarianceType::Unknown,
            frame_id: String::new(),
        };
        assert!(gnss(&fix).is_err());
        assert!(gnss(&GnssFix {
            latitude: 44.0,
            ..fix.clone()
        })
        .is_ok());
        assert!(gnss(&GnssFix {
            latitude: f64::NAN,
            ..fix
        })
        .is_err());
    }

    fn any_number() -> impl proptest::strategy::Strategy<Value = f64> {
        use proptest::prelude::*;
        prop_oneof![
            -20.0..20.0f64,
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(-1e300),
            Just(1e308),
            proptest::num::f64::ANY
        ]
    }

    proptest::proptest! {
        /// Whatever numbers a driver sends, a sample is refused or comes out finite, in range and
        /// with a unit orientation (or none); nothing panics.
        #[test]
        fn what_passes_is_finite_and_in_range(a in proptest::array::uniform3(any_number()), w in proptest::array::uniform3(any_number()),
                                              q in proptest::array::uniform4(any_number()), lat in any_number(), lon in any_number()) {
            let raw = Quaternion::new(q[0], q[1], q[2], q[3]);
            let mut s = sample(raw);
            s.linear_acceleration = Vector3::from(a);
            s.angular_velocity = Vector3::from(w);
            if imu(&mut s, &raw).is_ok() {
                proptest::prop_assert!(s.linear_acceleration.norm() <= MAX_ACCELERATION && s.angular_velocity.norm() <= MAX_ANGULAR_RATE);
                if let Some(o) = s.orientation {
                    proptest::prop_assert!((o.quaternion().norm() - 1.0).abs() < 1e-9);
                }
            }
            let fix = GnssFix { stamp: 0, status: super::super::sensors::FixStatus::Fix, latitude: lat, longitude: lon, altitude: a[0], covariance: None, covariance_type: super::super::sensors::CovarianceType::Unknown, frame_id: String::new() };
            if gnss(&fix).is_ok() {
                proptest::prop_assert!(lat.abs() <= 90.0 && lon.abs() <= 180.0 && a[0].is_finite());
            }
        }
    }
}
