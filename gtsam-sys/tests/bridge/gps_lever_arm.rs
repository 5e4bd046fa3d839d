//! The lever-arm GPS factor against GTSAM's own `GPSFactor`, and in a solve whose answer is
//! worked out by hand.

use gtsam_sys::{FactorGraph, Key, LmParams, NoiseModel, Values};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

fn tilted_pose() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(12.5, -7.25, 0.8),
        UnitQuaternion::from_euler_angles(0.15, -0.3, 2.4),
    )
}

#[test]
fn zero_lever_arm_is_gtsams_gps_factor() {
    let x = Key::pose(0);
    let noise = NoiseModel::isotropic(3, 0.02).unwrap();
    let measured = Vector3::new(12.0, -7.0, 1.1);
    let mut graph = FactorGraph::new();
    graph.add_gps(x, &measured, &noise).unwrap();
    graph
        .add_gps_with_lever_arm(x, &measured, &Vector3::zeros(), &noise)
        .unwrap();
    let mut values = Values::new();
    values.insert(x, &tilted_pose()).unwrap();
    let gtsam = graph.linearize_factor(0, &values).unwrap();
    let ours = graph.linearize_factor(1, &values).unwrap();
    println!(
        "GPSFactor error {:?}, ours {:?}",
        gtsam.error.as_slice(),
        ours.error.as_slice()
    );
    assert!(
        (&gtsam.error - &ours.error).abs().max() < 1e-12,
        "errors differ: {} vs {}",
        gtsam.error,
        ours.error
    );
    assert_eq!(ours.jacobians.len(), 1);
    let diff = (&gtsam.jacobians[0] - &ours.jacobians[0]).abs().max();
    assert!(
        diff < 1e-12,
        "Jacobians differ by {diff:e}\nGPSFactor {}\nours {}",
        gtsam.jacobians[0],
        ours.jacobians[0]
    );
    // Both are t - measured, a non-zero error.
    assert!(
        (ours.error.fixed_rows::<3>(0) - (tilted_pose().translation.vector - measured)).norm()
            < 1e-12,
        "{}",
        ours.error
    );
}

#[test]
fn lever_arm_shifts_the_error_by_the_rotated_arm() {
    // With an arm l the error is GPSFactor's plus R l, and only the rotation block changes.
    let x = Key::pose(0);
    let noise = NoiseModel::isotropic(3, 0.02).unwrap();
    let (measured, arm) = (Vector3::new(12.0, -7.0, 1.1), Vector3::new(-0.4, 0.25, 1.3));
    let pose = tilted_pose();
    let mut graph = FactorGraph::new();
    graph.add_gps(x, &measured, &noise).unwrap();
    graph
        .add_gps_with_lever_arm(x, &measured, &arm, &noise)
        .unwrap();
    let mut values = Values::new();
    values.insert(x, &pose).unwrap();
    let gtsam = graph.linearize_factor(0, &values).unwrap();
    let ours = graph.linearize_factor(1, &values).unwrap();
    let shift = pose.rotation * arm;
    assert!(
        (&ours.error - &gtsam.error - shift).abs().max() < 1e-12,
        "{} - {} != {shift}",
        ours.error,
        gtsam.error
    );
    let translation_diff = (gtsam.jacobians[0].columns(3, 3) - ours.jacobians[0].columns(3, 3))
        .abs()
        .max();
    assert!(
        translation_diff < 1e-12,
        "translation blocks differ by {translation_diff:e}"
    );
    // d(R Exp(w) l)/dw = -R [l]x.
    let expected_rotation_block =
        -(pose.rotation.to_rotation_matrix().matrix() * arm.cross_matrix());
    let rotation_diff = (ours.jacobians[0].columns(0, 3) - expected_rotation_block)
        .abs()
        .max();
    assert!(
        rotation_diff < 1e-12,
        "rotation block differs from -R [l]x by {rotation_diff:e}"
    );
}

#[test]
fn levenberg_marquardt_puts_the_antenna_on_the_fix() {
    let x = Key::pose(0);
    let truth_rotation = UnitQuaternion::from_euler_angles(0.05, -0.08, 1.1);
    let arm = Vector3::new(-0.35, 0.1, 1.25);
    let measured = Vector3::new(103.2, -41.7, 2.3);
    // Worked out by hand: R arm + t = measured, so t = measured - R arm.
    let expected_translation = measured - truth_rotation * arm;

    // The rotation is held by rotation-only factors (attitude for roll and pitch, heading for
    // yaw), so nothing but the GPS fix acts on the translation.
    let mut graph = FactorGraph::new();
    graph
        .add_attitude(x, &truth_rotation, &NoiseModel::isotropic(2, 1e-3).unwrap())
        .unwrap();
    graph
        .add_heading(x, 1.1, &NoiseModel::isotropic(2, 1e-3).unwrap())
        .unwrap();
    graph
        .add_gps_with_lever_arm(x, &measured, &arm, &NoiseModel::isotropic(3, 0.02).unwrap())
        .unwrap();
    let mut initial = Values::new();
    initial
        .insert(
            x,
            &Isometry3::from_parts(
                Translation3::new(100.0, -40.0, 0.0),
                UnitQuaternion::from_euler_angles(0.0, 0.0, 0.8),
            ),
        )
        .unwrap();

    let params = LmParams {
        max_iterations: 100,
        relative_error_tol: 1e-12,
        absolute_error_tol: 1e-15,
    };
    let solution = gtsam_sys::levenberg_marquardt(&graph, &initial, &params).unwrap();
    let pose: Isometry3<f64> = solution.get(x).unwrap();
    let antenna = pose * Point3::from(arm);
    println!(
        "translation {:?} (by hand {:?}), antenna {:?}",
        pose.translation.vector.as_slice(),
        expected_translation.as_slice(),
        antenna.coords.as_slice()
    );
    assert!(
        (antenna.coords - measured).norm() < 1e-6,
        "antenna at {antenna}, fix at {measured}"
    );
    assert!(
        (pose.translation.vector - expected_translation).norm() < 1e-6,
        "t = {}, by hand {expected_translation}",
        pose.translation.vector
    );
    assert!(
        pose.rotation.angle_to(&truth_rotation) < 1e-6,
        "rotation off by {} rad",
        pose.rotation.angle_to(&truth_rotation)
    );
    // The arm mattered: the body origin is not at the fix.
    assert!((pose.translation.vector - measured).norm() > 1.0);
    assert!(graph.error(&solution).unwrap() < 1e-12);
}

#[test]
fn non_finite_arms_and_wrong_noise_are_rejected() {
    let mut graph = FactorGraph::new();
    let three = NoiseModel::isotropic(3, 0.02).unwrap();
    let err = graph
        .add_gps_with_lever_arm(
            Key::pose(0),
            &Vector3::zeros(),
            &Vector3::new(0.0, f64::NAN, 0.0),
            &three,
        )
        .unwrap_err();
    assert_eq!(err.operation, "GpsLeverArmFactor");
    assert!(err.message.contains("lever arm is not finite"), "{err}");
    let err = graph
        .add_gps_with_lever_arm(
            Key::pose(0),
            &Vector3::zeros(),
            &Vector3::zeros(),
            &NoiseModel::isotropic(2, 0.02).unwrap(),
        )
        .unwrap_err();
    assert!(err.message.contains("dimension 3"), "{err}");
    assert!(graph.is_empty());
}
