//! Per-variable-type relinearisation thresholds reach GTSAM: a pose found through lever-arm GPS
//! fixes (nonlinear in its rotation) from a guess 0.5 rad off converges to the true pose when
//! poses are relinearised, and stays at the first Gauss–Newton step when their threshold is
//! never exceeded. A map without an entry for a variable's type is refused (GTSAM 4.1.1 would
//! look it up past the end).

use gtsam_sys::{FactorGraph, Isam2, Isam2Params, Key, NoiseModel, Values};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

fn truth() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(2.0, -1.0, 0.5),
        UnitQuaternion::from_euler_angles(0.1, -0.05, 0.5),
    )
}

/// The pose after one update and `iterations` further passes.
fn solve(params: &Isam2Params, iterations: usize) -> Isometry3<f64> {
    let x = Key::pose(0);
    let mut graph = FactorGraph::new();
    let noise = NoiseModel::isotropic(3, 0.01).unwrap();
    for arm in [
        Vector3::new(1.0, 0.0, 0.0),
        Vector3::new(0.0, 1.0, 0.0),
        Vector3::new(0.0, 0.0, 1.0),
        Vector3::zeros(),
    ] {
        graph
            .add_gps_with_lever_arm(
                x,
                &(truth() * nalgebra::Point3::from(arm)).coords,
                &arm,
                &noise,
            )
            .unwrap();
    }
    let mut values = Values::new();
    values.insert(x, &Isometry3::identity()).unwrap();
    let mut isam = Isam2::new(params);
    isam.update(&graph, &values).unwrap();
    for _ in 0..iterations {
        isam.iterate().unwrap();
    }
    isam.estimate_of(x).unwrap()
}

fn distance(a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
    (a.translation.vector - b.translation.vector).norm() + a.rotation.angle_to(&b.rotation)
}

#[test]
fn per_type_thresholds_decide_which_variables_are_relinearised() {
    let relinearised = Isam2Params {
        type_thresholds: vec![(b'x', vec![1e-6; 6]), (b'l', vec![0.1; 3])],
        relinearize_skip: 1,
        ..Isam2Params::default()
    };
    let converged = solve(&relinearised, 6);
    assert!(
        distance(&converged, &truth()) < 1e-6,
        "relinearised: {converged:?}"
    );

    let never = Isam2Params {
        type_thresholds: vec![(b'x', vec![1e9; 6])],
        relinearize_skip: 1,
        ..Isam2Params::default()
    };
    let first_step = solve(&never, 0);
    let stuck = solve(&never, 6);
    println!(
        "one Gauss–Newton step from 0.5 rad off: {:.4} from the truth",
        distance(&first_step, &truth())
    );
    assert!(
        distance(&first_step, &truth()) > 1e-2,
        "the first step alone does not reach the truth"
    );
    assert!(
        distance(&stuck, &first_step) < 1e-9,
        "never relinearised, further passes change nothing: {stuck:?}"
    );
}

#[test]
fn a_variable_type_without_a_threshold_is_refused() {
    let mut values = Values::new();
    values.insert(Key::pose(0), &Isometry3::identity()).unwrap();
    let mut graph = FactorGraph::new();
    graph
        .add_prior_pose(
            Key::pose(0),
            &Isometry3::identity(),
            &NoiseModel::isotropic(6, 0.1).unwrap(),
        )
        .unwrap();
    for thresholds in [vec![(b'l', vec![0.1; 3])], vec![(b'x', vec![0.1; 3])]] {
        let mut isam = Isam2::new(&Isam2Params {
            type_thresholds: thresholds.clone(),
            ..Isam2Params::default()
        });
        let err = isam.update(&graph, &values).unwrap_err();
        assert_eq!(err.operation, "ISAM2::update");
        assert!(
            err.message
                .contains("no relinearisation threshold of dimension 6 for variables 'x' (x0)"),
            "{thresholds:?}: {err}"
        );
    }
}
