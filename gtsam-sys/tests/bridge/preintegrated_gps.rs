//! The GPS fix placed through preintegrated IMU motion: its Jacobians against finite differences,
//! its error against motion worked by hand, and with nothing integrated against the lever-arm
//! factor on the keyframe itself.

use std::f64::consts::PI;

use gtsam_sys::{FactorGraph, ImuBias, ImuParams, Key, NoiseModel, Preintegration, Values};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::rngs::StdRng;
use rand::SeedableRng;

use crate::random_motion::{checked_jacobians, random_motion, RandomMotion};

fn keys() -> (Key, Key, Key) {
    (Key::pose(3), Key::velocity(3), Key::bias(3))
}

fn values_at(pose: &Isometry3<f64>, velocity: &Vector3<f64>, bias: &ImuBias) -> Values {
    let (x, v, b) = keys();
    let mut values = Values::new();
    values.insert(x, pose).unwrap();
    values.insert(v, velocity).unwrap();
    values.insert(b, bias).unwrap();
    values
}

fn params(combined: bool) -> ImuParams {
    ImuParams::from_densities(2e-3, 2e-4, 1e-4, 1e-5, combined)
}

#[test]
fn its_jacobians_match_finite_differences_along_random_motion() {
    let mut rng = StdRng::seed_from_u64(17);
    let noise = NoiseModel::isotropic(3, 0.02).unwrap();
    let (x, v, b) = keys();
    for trial in 0..60 {
        let combined = trial % 2 == 0;
        let RandomMotion {
            bias,
            pim,
            pose,
            velocity,
        } = random_motion(&mut rng, &params(combined), 5..50);
        let arm = Vector3::new(-0.3, 0.1, 0.9);
        let measured = pose.translation.vector + Vector3::new(0.4, -0.2, 1.0);
        let mut graph = FactorGraph::new();
        graph
            .add_gps_preintegrated((x, v), b, &pim, &measured, &arm, &noise)
            .unwrap();
        let values = values_at(&pose, &velocity, &bias);
        let lin = checked_jacobians(
            &graph,
            &values,
            &[(x, 6), (v, 3), (b, 6)],
            &format!("trial {trial} (combined {combined})"),
        );
        // Over a preintegrated interval the fix says something about the bias and the velocity.
        assert!(lin.jacobians[1].abs().max() > 1e-2 && lin.jacobians[2].abs().max() > 1e-5);
    }
}

#[test]
fn a_fix_after_constant_acceleration_is_where_the_kinematics_put_the_antenna() {
    // A level rover heading 30° north of east at 1.2 m/s forward, accelerating 0.5 m/s² along
    // its forward axis for 0.3 s with no rotation: the body moves v T + a T² / 2 along its
    // heading, and the antenna keeps its arm rotated by the same yaw.
    let yaw = PI / 6.0;
    let heading = Vector3::new(yaw.cos(), yaw.sin(), 0.0);
    let (speed, acceleration, duration) = (1.2, 0.5, 0.3);
    let start = Isometry3::from_parts(
        Translation3::new(10.0, 20.0, 0.5),
        UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
    );
    let arm = Vector3::new(0.2, -0.1, 1.0);
    let mut pim = Preintegration::new(&params(true), &ImuBias::default()).unwrap();
    for _ in 0..30 {
        pim.integrate(
            &Vector3::new(acceleration, 0.0, 9.81),
            &Vector3::zeros(),
            duration / 30.0,
        )
        .unwrap();
    }
    let travelled = speed * duration + acceleration * duration * duration / 2.0;
    let antenna = start.translation.vector
        + heading * travelled
        + Vector3::new(
            arm.x * yaw.cos() - arm.y * yaw.sin(),
            arm.x * yaw.sin() + arm.y * yaw.cos(),
            arm.z,
        );
    let measured = Vector3::new(10.5, 20.6, 1.4);
    let (x, v, b) = keys();
    let mut graph = FactorGraph::new();
    graph
        .add_gps_preintegrated(
            (x, v),
            b,
            &pim,
            &measured,
            &arm,
            &NoiseModel::isotropic(3, 0.02).unwrap(),
        )
        .unwrap();
    let values = values_at(&start, &(heading * speed), &ImuBias::default());
    let error = graph.linearize_factor(0, &values).unwrap().error;
    let expected = antenna - measured;
    assert!(
        (error.fixed_rows::<3>(0) - expected).norm() < 1e-9,
        "error {error}, by hand {expected}"
    );
}

#[test]
fn with_nothing_integrated_it_is_the_lever_arm_factor_on_the_keyframe() {
    let pose = Isometry3::from_parts(
        Translation3::new(-4.0, 7.5, 0.2),
        UnitQuaternion::from_euler_angles(0.1, -0.2, 2.9),
    );
    let arm = Vector3::new(0.5, 0.3, 1.1);
    let measured = (pose * Point3::from(arm)).coords + Vector3::new(0.05, -0.08, 0.02);
    let noise = NoiseModel::isotropic(3, 0.02).unwrap();
    let pim = Preintegration::new(&params(false), &ImuBias::default()).unwrap();
    let (x, v, b) = keys();
    let mut graph = FactorGraph::new();
    graph
        .add_gps_preintegrated((x, v), b, &pim, &measured, &arm, &noise)
        .unwrap();
    graph
        .add_gps_with_lever_arm(x, &measured, &arm, &noise)
        .unwrap();
    let values = values_at(&pose, &Vector3::new(1.0, 0.5, 0.0), &ImuBias::default());
    let ours = graph.linearize_factor(0, &values).unwrap();
    let keyframe = graph.linearize_factor(1, &values).unwrap();
    assert!((&ours.error - &keyframe.error).abs().max() < 1e-12);
    assert!((&ours.jacobians[0] - &keyframe.jacobians[0]).abs().max() < 1e-12);
    // Nothing integrated: the velocity has had no time to move the antenna.
    assert!(ours.jacobians[1].abs().max() < 1e-12);
}
