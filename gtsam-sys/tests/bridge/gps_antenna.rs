//! The GPS fix through an estimated time offset and antenna lever arm: its Jacobians against
//! finite differences (the calibrations' included, each alone and both), its error against a
//! turning rover's antenna worked by hand, and with neither calibration against the factor
//! without them.

use std::f64::consts::PI;

use gtsam_sys::{
    FactorGraph, GnssCalibration, ImuBias, ImuParams, Key, NoiseModel, Preintegration, Values,
};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use crate::random_motion::{checked_jacobians, random_motion, RandomMotion};

const OFFSET: Key = Key::time_offset(0);
const LEVER: Key = Key::mount_translation(1);

fn keys() -> (Key, Key, Key) {
    (Key::pose(5), Key::velocity(5), Key::bias(5))
}

fn values_at(
    pose: &Isometry3<f64>,
    velocity: &Vector3<f64>,
    bias: &ImuBias,
    tau: f64,
    lever: &Vector3<f64>,
) -> Values {
    let (x, v, b) = keys();
    let mut values = Values::new();
    values.insert(x, pose).unwrap();
    values.insert(v, velocity).unwrap();
    values.insert(b, bias).unwrap();
    values.insert(OFFSET, &tau).unwrap();
    values.insert(LEVER, lever).unwrap();
    values
}

fn params() -> ImuParams {
    ImuParams::from_densities(2e-3, 2e-4, 1e-4, 1e-5, true)
}

fn unit_noise() -> NoiseModel {
    NoiseModel::isotropic(3, 1.0).unwrap()
}

fn both() -> GnssCalibration {
    GnssCalibration {
        time_offset: Some(OFFSET),
        lever_arm: Some(LEVER),
    }
}

/// A graph of the one factor: the fix `measured` of the antenna nominally at `arm`, placed
/// through `pim`, the body turning at `turning`.
fn antenna_factor(
    calibration: GnssCalibration,
    pim: &Preintegration,
    measured: &Vector3<f64>,
    arm: &Vector3<f64>,
    turning: &Vector3<f64>,
) -> FactorGraph {
    let (x, v, b) = keys();
    let mut graph = FactorGraph::new();
    graph
        .add_gps_antenna(
            (x, v),
            b,
            calibration,
            pim,
            measured,
            arm,
            turning,
            &unit_noise(),
        )
        .unwrap();
    graph
}

#[test]
fn its_jacobians_match_finite_differences_along_random_motion() {
    let mut rng = StdRng::seed_from_u64(23);
    let (x, v, b) = keys();
    let calibrations = [
        both(),
        GnssCalibration {
            time_offset: Some(OFFSET),
            lever_arm: None,
        },
        GnssCalibration {
            time_offset: None,
            lever_arm: Some(LEVER),
        },
    ];
    for trial in 0..90 {
        // None (a fix at the keyframe) up to half a second of motion.
        let RandomMotion {
            bias,
            pim,
            pose,
            velocity,
        } = random_motion(&mut rng, &params(), 0..50);
        let turning = Vector3::new(
            rng.gen_range(-0.2..0.2),
            rng.gen_range(-0.2..0.2),
            rng.gen_range(-0.8..0.8),
        );
        let tau = rng.gen_range(-0.1..0.15);
        let lever = Vector3::new(
            rng.gen_range(-0.05..0.05),
            rng.gen_range(-0.05..0.05),
            rng.gen_range(-0.05..0.05),
        );
        let arm = Vector3::new(-0.3, 0.1, 0.9);
        let measured = pose.translation.vector + Vector3::new(0.4, -0.2, 1.0);
        let calibration = calibrations[trial % calibrations.len()];
        let graph = antenna_factor(calibration, &pim, &measured, &arm, &turning);
        let values = values_at(&pose, &velocity, &bias, tau, &lever);
        let mut variables = vec![(x, 6), (v, 3), (b, 6)];
        variables.extend(calibration.time_offset.map(|k| (k, 1)));
        variables.extend(calibration.lever_arm.map(|k| (k, 3)));
        let lin = checked_jacobians(&graph, &values, &variables, &format!("trial {trial}"));
        assert_eq!(lin.jacobians.len(), variables.len(), "trial {trial}");
        // The offset moves the fix by the antenna's velocity: a second late is a velocity off.
        if calibration.time_offset.is_some() {
            assert!(
                lin.jacobians[3].norm() > 0.1,
                "trial {trial}: {}",
                lin.jacobians[3]
            );
        }
    }
}

#[test]
fn a_late_stamp_is_taken_back_to_where_a_turning_rover_had_its_antenna() {
    // A level rover at 1.2 m/s (constant in ENU) turning left at 0.5 rad/s, its antenna truly
    // 0.32 m behind and 0.08 m left of base_link, 0.9 m up (nominally 0.3 m behind and 0.1 m
    // left); the fix was measured 80 ms before its stamp. Then base_link was 1.2 × 0.08 m back
    // along the velocity and the heading 0.04 rad less, so the antenna stood at
    // p - v τ + Rz(ψ - ω τ) (l + δ).
    let (yaw, rate, tau) = (PI / 5.0, 0.5, 0.08);
    let velocity = Vector3::new(1.2 * yaw.cos(), 1.2 * yaw.sin(), 0.0);
    let pose = Isometry3::from_parts(
        Translation3::new(12.0, -3.0, 0.4),
        UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
    );
    let arm = Vector3::new(-0.3, 0.1, 0.9);
    let lever = Vector3::new(-0.02, -0.02, 0.0);
    let earlier = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw - rate * tau);
    let measured = pose.translation.vector - velocity * tau + earlier * (arm + lever);
    let at_keyframe = Preintegration::new(&params(), &ImuBias::default()).unwrap();
    let graph = antenna_factor(
        both(),
        &at_keyframe,
        &measured,
        &arm,
        &Vector3::new(0.0, 0.0, rate),
    );
    let error = |tau: f64, lever: Vector3<f64>| {
        let values = values_at(&pose, &velocity, &ImuBias::default(), tau, &lever);
        graph.linearize_factor(0, &values).unwrap().error.norm()
    };
    // The factor turns the arm to first order: |l_xy| (ω τ)² / 2 = 0.25 mm of the 0.1 m the late
    // stamp puts between the fix and the antenna at the stamp.
    assert!(
        error(tau, lever) < 5e-4,
        "with the truth: {} m",
        error(tau, lever)
    );
    assert!(
        error(0.0, lever) > 0.09,
        "taken at its stamp: {} m",
        error(0.0, lever)
    );
    // Without the lever arm's correction the fix misses by its 2.8 cm.
    let nominal = error(tau, Vector3::zeros());
    assert!(
        (nominal - 0.02 * 2f64.sqrt()).abs() < 1e-3,
        "at the nominal arm: {nominal} m"
    );
}

#[test]
fn with_neither_calibration_it_is_the_factor_without_them() {
    let pose = Isometry3::from_parts(
        Translation3::new(-4.0, 7.5, 0.2),
        UnitQuaternion::from_euler_angles(0.1, -0.2, 2.9),
    );
    let arm = Vector3::new(0.5, 0.3, 1.1);
    let measured = (pose * Point3::from(arm)).coords + Vector3::new(0.05, -0.08, 0.02);
    let mut pim = Preintegration::new(&params(), &ImuBias::default()).unwrap();
    for _ in 0..30 {
        pim.integrate(
            &Vector3::new(0.3, 0.1, 9.8),
            &Vector3::new(0.0, 0.02, 0.3),
            0.01,
        )
        .unwrap();
    }
    let (x, v, b) = keys();
    let turning = Vector3::new(0.0, 0.0, 0.3);
    let mut graph = antenna_factor(GnssCalibration::default(), &pim, &measured, &arm, &turning);
    graph
        .add_gps_preintegrated((x, v), b, &pim, &measured, &arm, &unit_noise())
        .unwrap();
    let values = values_at(
        &pose,
        &Vector3::new(1.0, 0.5, 0.0),
        &ImuBias::default(),
        0.0,
        &Vector3::zeros(),
    );
    let ours = graph.linearize_factor(0, &values).unwrap();
    let without = graph.linearize_factor(1, &values).unwrap();
    assert_eq!(ours.jacobians.len(), 3);
    assert!((&ours.error - &without.error).abs().max() < 1e-12);
    for k in 0..3 {
        assert!(
            (&ours.jacobians[k] - &without.jacobians[k]).abs().max() < 1e-12,
            "Jacobian {k}"
        );
    }
}
