//! GTSAM's exceptions come back as `Err` with its message, never as an abort.

use gtsam_sys::{
    FactorGraph, ImuBias, ImuParams, Isam2, Isam2Params, Key, LmParams, Marginals, NoiseModel,
    Preintegration, Values,
};
use nalgebra::{DMatrix, Isometry3, Vector3};

#[test]
fn under_constrained_graph_is_an_error_naming_the_variable() {
    // A GPS fix constrains position only: the pose's rotation is free.
    let mut graph = FactorGraph::new();
    graph
        .add_gps(
            Key::pose(0),
            &Vector3::new(1.0, 2.0, 3.0),
            &NoiseModel::isotropic(3, 0.02).unwrap(),
        )
        .unwrap();
    let mut values = Values::new();
    values.insert(Key::pose(0), &Isometry3::identity()).unwrap();
    let mut isam = Isam2::new(&Isam2Params::default());
    let err = isam.update(&graph, &values).unwrap_err();
    assert_eq!(err.operation, "ISAM2::update");
    assert!(
        err.message.contains("IndeterminantLinearSystemException") && err.message.contains("x0"),
        "{err}"
    );

    // Levenberg–Marquardt damps the system and returns; the marginals then fail the same way.
    let solution = gtsam_sys::levenberg_marquardt(&graph, &values, &LmParams::default()).unwrap();
    let err = Marginals::new(&graph, &solution)
        .err()
        .expect("marginals of a singular system");
    assert!(err.to_string().contains("x0"), "{err}");
}

#[test]
fn values_report_missing_keys_and_wrong_types() {
    let mut values = Values::new();
    values
        .insert(Key::landmark(3), &Vector3::new(1.0, 2.0, 3.0))
        .unwrap();
    let err = values.get::<Isometry3<f64>>(Key::pose(9)).unwrap_err();
    assert!(err.message.contains("x9"), "{err}");
    let err = values.get::<Isometry3<f64>>(Key::landmark(3)).unwrap_err();
    assert!(!err.message.is_empty(), "{err}");
    let err = values
        .insert(Key::landmark(3), &Vector3::zeros())
        .unwrap_err();
    assert!(err.message.contains("l3"), "{err}");
    assert!(values.update(Key::landmark(4), &Vector3::zeros()).is_err());
    assert!(values
        .retract(Key::landmark(3), &[0.1, 0.2])
        .unwrap_err()
        .message
        .contains("3 dimensions"));
}

#[test]
fn bad_measurements_and_models_are_rejected() {
    let not_pd = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
    assert!(NoiseModel::covariance(&not_pd).is_err());
    assert!(NoiseModel::diagonal(&[0.1, -0.1]).is_err());
    assert!(NoiseModel::isotropic(3, 0.1)
        .unwrap()
        .robust(gtsam_sys::RobustKernel::Huber(0.0))
        .is_err());

    let mut graph = FactorGraph::new();
    let three = NoiseModel::isotropic(3, 0.1).unwrap();
    let err = graph
        .add_gps(Key::pose(0), &Vector3::new(f64::NAN, 0.0, 0.0), &three)
        .unwrap_err();
    assert!(err.message.contains("not finite"), "{err}");
    let err = graph.add_heading(Key::pose(0), 0.3, &three).unwrap_err();
    assert!(err.message.contains("dimension 2"), "{err}");

    let plain = Preintegration::new(
        &ImuParams::from_densities(1e-3, 1e-4, 1e-4, 1e-5, false),
        &ImuBias::default(),
    )
    .unwrap();
    let err = graph
        .add_combined_imu(
            (Key::pose(0), Key::velocity(0)),
            (Key::pose(1), Key::velocity(1)),
            (Key::bias(0), Key::bias(1)),
            &plain,
        )
        .unwrap_err();
    assert!(err.message.contains("combined"), "{err}");
    let mut pim = plain;
    assert!(pim
        .integrate(&Vector3::zeros(), &Vector3::zeros(), 0.0)
        .is_err());
    assert!(pim
        .integrate(
            &Vector3::new(0.0, f64::INFINITY, 0.0),
            &Vector3::zeros(),
            0.01
        )
        .is_err());
    assert!(graph.is_empty(), "no factor was added by a failed call");
}
