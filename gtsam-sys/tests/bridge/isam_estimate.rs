//! `Isam2::estimate_of` reads one variable as `calculateEstimate<T>(key)` does and agrees with
//! the full estimate.

use gtsam_sys::{FactorGraph, ImuBias, Isam2, Isam2Params, Key, NoiseModel, Values};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

#[test]
fn estimate_of_equals_the_full_estimate_for_every_type() {
    let mut isam = Isam2::new(&Isam2Params::default());
    let pose_noise = NoiseModel::diagonal(&[0.01, 0.01, 0.01, 0.1, 0.1, 0.1]).unwrap();
    let three = NoiseModel::isotropic(3, 0.1).unwrap();
    let bias_noise = NoiseModel::isotropic(6, 0.01).unwrap();
    let truth = |k: u64| {
        Isometry3::from_parts(
            Translation3::new(k as f64, 0.5 * k as f64, 0.0),
            UnitQuaternion::from_euler_angles(0.0, 0.0, 0.2 * k as f64),
        )
    };
    let bias = ImuBias {
        accelerometer: Vector3::new(0.02, -0.01, 0.005),
        gyroscope: Vector3::new(0.001, 0.002, -0.001),
    };

    for k in 0..4u64 {
        let (x, v, b, l) = (
            Key::pose(k),
            Key::velocity(k),
            Key::bias(k),
            Key::landmark(k),
        );
        let mut graph = FactorGraph::new();
        let mut values = Values::new();
        // Priors off the initial guesses, so each update actually moves the estimate.
        graph.add_prior_pose(x, &truth(k), &pose_noise).unwrap();
        graph
            .add_prior_vector3(v, &Vector3::new(1.0, 0.5, 0.0), &three)
            .unwrap();
        graph.add_prior_bias(b, &bias, &bias_noise).unwrap();
        graph
            .add_gps(
                x,
                &(truth(k).translation.vector + Vector3::new(0.05, -0.03, 0.02)),
                &three,
            )
            .unwrap();
        graph
            .add_prior_vector3(l, &Vector3::new(3.0, k as f64, 1.0), &three)
            .unwrap();
        if k > 0 {
            graph
                .add_bias_random_walk(Key::bias(k - 1), b, &bias_noise)
                .unwrap();
            graph
                .add_between_points(
                    Key::landmark(k - 1),
                    l,
                    &Vector3::new(0.0, 1.0, 0.0),
                    &three,
                )
                .unwrap();
        }
        values
            .insert(x, &(truth(k) * Isometry3::translation(0.3, -0.2, 0.1)))
            .unwrap();
        values.insert(v, &Vector3::new(0.8, 0.4, 0.1)).unwrap();
        values.insert(b, &ImuBias::default()).unwrap();
        values
            .insert(l, &Vector3::new(2.5, k as f64 + 0.4, 0.7))
            .unwrap();
        isam.update(&graph, &values).unwrap();
    }
    isam.iterate().unwrap();

    let all = isam.estimate().unwrap();
    for k in 0..4u64 {
        let pose: Isometry3<f64> = isam.estimate_of(Key::pose(k)).unwrap();
        assert_eq!(
            pose,
            all.get::<Isometry3<f64>>(Key::pose(k)).unwrap(),
            "x{k}"
        );
        let velocity: Vector3<f64> = isam.estimate_of(Key::velocity(k)).unwrap();
        assert_eq!(
            velocity,
            all.get::<Vector3<f64>>(Key::velocity(k)).unwrap(),
            "v{k}"
        );
        let point: Vector3<f64> = isam.estimate_of(Key::landmark(k)).unwrap();
        assert_eq!(
            point,
            all.get::<Vector3<f64>>(Key::landmark(k)).unwrap(),
            "l{k}"
        );
        let b: ImuBias = isam.estimate_of(Key::bias(k)).unwrap();
        assert_eq!(b, all.get::<ImuBias>(Key::bias(k)).unwrap(), "b{k}");
        if k == 3 {
            println!(
                "x3 {:?}, v3 {:?}, l3 {:?}, b3 {b:?}",
                pose.translation.vector.as_slice(),
                velocity.as_slice(),
                point.as_slice()
            );
        }
    }
    // The estimate moved off the initial guess (the comparison above is not of untouched values).
    let x3: Isometry3<f64> = isam.estimate_of(Key::pose(3)).unwrap();
    assert!((x3.translation.vector - truth(3).translation.vector).norm() < 0.2);

    let err = isam
        .estimate_of::<Isometry3<f64>>(Key::pose(9))
        .unwrap_err();
    assert_eq!(err.operation, "ISAM2::calculateEstimate");
    assert!(err.message.contains("x9"), "{err}");
    let err = isam.estimate_of::<ImuBias>(Key::pose(0)).unwrap_err();
    assert!(!err.message.is_empty(), "{err}");
    println!(
        "missing key: {}",
        isam.estimate_of::<Vector3<f64>>(Key::velocity(42))
            .unwrap_err()
    );
}

#[test]
fn estimate_of_before_any_update_is_an_error() {
    let isam = Isam2::new(&Isam2Params::default());
    assert!(isam.estimate_of::<Isometry3<f64>>(Key::pose(0)).is_err());
}
