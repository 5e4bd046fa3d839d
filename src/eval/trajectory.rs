//! Trajectory error against a reference (the simulator's `<campaign>_trajectory.tum`, or any TUM
//! file): the estimate's positions, moved into the reference's ENU frame through WGS84 when the
//! two datums differ, against the reference linearly interpolated at the estimate's times. No
//! alignment is applied: a georeferenced map must be right in the world frame, not up to a
//! rigid motion.

use serde::Serialize;

use super::EvalError;
use crate::geo::Datum;
use crate::io::tum::{pose_at, TumPose};
use crate::stats::quantile;

/// Absolute position errors, m, over the estimate's poses inside the reference's time span.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TrajectoryError {
    /// Poses compared (those outside the reference's time span are left out).
    pub poses: usize,
    pub outside_reference: usize,
    pub horizontal_rmse: f64,
    pub horizontal_mean: f64,
    pub horizontal_median: f64,
    pub horizontal_p90: f64,
    pub horizontal_max: f64,
    pub vertical_rmse: f64,
    /// Heading RMS error, degrees.
    pub heading_rmse_deg: f64,
}

/// Compares `estimate` (in `estimate_datum`'s ENU) with `reference` (in `reference_datum`'s).
/// Either datum may be None when both are in the same frame.
pub fn trajectory_error(
    estimate: &[TumPose],
    estimate_datum: Option<Datum>,
    reference: &[TumPose],
    reference_datum: Option<Datum>,
) -> Result<TrajectoryError, EvalError> {
    if reference.len() < 2 || reference.windows(2).any(|w| w[1].time <= w[0].time) {
        return Err(EvalError::Input(
            "the reference trajectory needs two or more poses in increasing time".into(),
        ));
    }
    let to_reference = |p: &nalgebra::Vector3<f64>| match (estimate_datum, reference_datum) {
        (Some(e), Some(r)) if e != r => r.to_enu(&e.to_geodetic(p)),
        _ => *p,
    };
    let yaw = |q: &nalgebra::UnitQuaternion<f64>| {
        let f = q * nalgebra::Vector3::x();
        f.y.atan2(f.x)
    };
    let (mut horizontal, mut vertical2, mut heading2, mut outside) = (Vec::new(), 0.0, 0.0, 0);
    for pose in estimate {
        let Some((truth, rotation)) = pose_at(reference, pose.time) else {
            outside += 1;
            continue;
        };
        let e = to_reference(&pose.position) - truth;
        horizontal.push(e.xy().norm());
        vertical2 += e.z * e.z;
        let d = yaw(&pose.rotation) - yaw(&rotation);
        heading2 += ((d + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
            - std::f64::consts::PI)
            .powi(2);
    }
    if horizontal.is_empty() {
        return Err(EvalError::Input(
            "no estimated pose falls inside the reference's time span".into(),
        ));
    }
    let n = horizontal.len() as f64;
    let rmse = (horizontal.iter().map(|e| e * e).sum::<f64>() / n).sqrt();
    let mean = horizontal.iter().sum::<f64>() / n;
    horizontal.sort_by(f64::total_cmp);
    Ok(TrajectoryError {
        poses: horizontal.len(),
        outside_reference: outside,
        horizontal_rmse: rmse,
        horizontal_mean: mean,
        horizontal_median: quantile(&horizontal, 0.5),
        horizontal_p90: quantile(&horizontal, 0.9),
        horizontal_max: quantile(&horizontal, 1.0),
        vertical_rmse: (vertical2 / n).sqrt(),
        heading_rmse_deg: (heading2 / n).sqrt().to_degrees(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geo::Geodetic;
    use nalgebra::{UnitQuaternion, Vector3};

    fn pose(time: f64, x: f64, y: f64, yaw: f64) -> TumPose {
        TumPose {
            time,
            position: Vector3::new(x, y, 0.0),
            rotation: UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
        }
    }

    #[test]
    fn errors_by_hand_with_interpolation_and_a_datum_shift() {
        // Reference along east at 1 m/s; estimate 3 cm north of it at t = 0.5 and 4 cm at 1.5,
        // and one pose after the reference ends.
        let reference = [
            pose(0.0, 0.0, 0.0, 0.0),
            pose(1.0, 1.0, 0.0, 0.0),
            pose(2.0, 2.0, 0.0, 0.0),
        ];
        let estimate = [
            pose(0.5, 0.5, 0.03, 0.01),
            pose(1.5, 1.5, 0.04, -0.01),
            pose(2.5, 2.5, 0.0, 0.0),
        ];
        let e = trajectory_error(&estimate, None, &reference, None).unwrap();
        assert_eq!((e.poses, e.outside_reference), (2, 1));
        assert!((e.horizontal_rmse - (0.5f64 * (0.03 * 0.03 + 0.04 * 0.04)).sqrt()).abs() < 1e-12);
        assert!(
            (e.horizontal_mean - 0.035).abs() < 1e-12 && (e.horizontal_max - 0.04).abs() < 1e-12
        );
        assert!((e.heading_rmse_deg - 0.01f64.to_degrees()).abs() < 1e-9);
        // The same estimate in a frame whose datum lies 10 m east, 5 m north of the reference's.
        let reference_datum = Datum(Geodetic {
            lat: 44.5,
            lon: 11.35,
            alt: 40.0,
        });
        let estimate_datum = Datum(reference_datum.to_geodetic(&Vector3::new(10.0, 5.0, 0.0)));
        let shifted: Vec<TumPose> = estimate
            .iter()
            .map(|p| TumPose {
                position: estimate_datum.to_enu(&reference_datum.to_geodetic(&p.position)),
                ..p.clone()
            })
            .collect();
        let e2 = trajectory_error(
            &shifted,
            Some(estimate_datum),
            &reference,
            Some(reference_datum),
        )
        .unwrap();
        assert!(
            (e2.horizontal_rmse - e.horizontal_rmse).abs() < 1e-6,
            "{} vs {}",
            e2.horizontal_rmse,
            e.horizontal_rmse
        );
    }
}
