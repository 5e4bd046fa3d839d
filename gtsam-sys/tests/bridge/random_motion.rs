//! What the tests of the factors that place a fix through preintegrated motion share: a random
//! keyframe state with up to half a second of a turning, accelerating rover integrated after it,
//! and central differences of a factor's error on GTSAM's manifold, against which every new
//! factor's analytic Jacobians are checked.

use std::f64::consts::PI;
use std::ops::Range;

use gtsam_sys::{FactorGraph, ImuBias, ImuParams, Key, Linearization, Preintegration, Values};
use nalgebra::{DMatrix, Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::rngs::StdRng;
use rand::Rng;

const STEP: f64 = 1e-6;

/// Central differences of factor 0's 3-vector error, one column per tangent component of `key`.
pub fn numerical(graph: &FactorGraph, values: &Values, key: Key, dim: usize) -> DMatrix<f64> {
    let mut j = DMatrix::zeros(3, dim);
    for c in 0..dim {
        let mut delta = vec![0.0; dim];
        delta[c] = STEP;
        let mut plus = values.clone();
        plus.retract(key, &delta).unwrap();
        delta[c] = -STEP;
        let mut minus = values.clone();
        minus.retract(key, &delta).unwrap();
        let e_plus = graph.linearize_factor(0, &plus).unwrap().error;
        let e_minus = graph.linearize_factor(0, &minus).unwrap().error;
        j.set_column(c, &((e_plus - e_minus) / (2.0 * STEP)));
    }
    j
}

/// Factor 0's linearisation at `values`, after asserting that its analytic Jacobian of each
/// variable in `variables` (key, tangent dimension; in the factor's key order) is within 1e-6 of
/// central differences, relative to the larger of 1 and its largest entry (a clock drift's
/// Jacobian is its offset's times minutes, and the differences' truncation error grows with it).
/// `case` names the trial in the message.
pub fn checked_jacobians(
    graph: &FactorGraph,
    values: &Values,
    variables: &[(Key, usize)],
    case: &str,
) -> Linearization {
    let lin = graph.linearize_factor(0, values).unwrap();
    for (k, &(key, dim)) in variables.iter().enumerate() {
        let n = numerical(graph, values, key, dim);
        let diff = (&lin.jacobians[k] - &n).abs().max();
        assert!(
            diff < 1e-6 * n.abs().max().max(1.0),
            "{case}, Jacobian {k} differs by {diff:e}\nanalytic {}\nnumeric {n}",
            lin.jacobians[k]
        );
    }
    lin
}

/// A keyframe's state and the motion preintegrated since it.
pub struct RandomMotion {
    pub bias: ImuBias,
    pub pim: Preintegration,
    pub pose: Isometry3<f64>,
    pub velocity: Vector3<f64>,
}

/// A random bias and keyframe state, and `steps` IMU samples at 100 Hz of a turning,
/// accelerating rover.
pub fn random_motion(rng: &mut StdRng, params: &ImuParams, steps: Range<usize>) -> RandomMotion {
    let bias = ImuBias {
        accelerometer: Vector3::from_fn(|_, _| rng.gen_range(-0.1..0.1)),
        gyroscope: Vector3::from_fn(|_, _| rng.gen_range(-0.01..0.01)),
    };
    let mut pim = Preintegration::new(params, &ImuBias::default()).unwrap();
    for _ in 0..rng.gen_range(steps) {
        let a = Vector3::new(
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-0.5..0.5),
            9.81 + rng.gen_range(-0.3..0.3),
        );
        let w = Vector3::new(
            rng.gen_range(-0.2..0.2),
            rng.gen_range(-0.2..0.2),
            rng.gen_range(-0.8..0.8),
        );
        pim.integrate(&a, &w, 0.01).unwrap();
    }
    let pose = Isometry3::from_parts(
        Translation3::new(rng.gen_range(-50.0..50.0), rng.gen_range(-50.0..50.0), 0.3),
        UnitQuaternion::from_euler_angles(
            rng.gen_range(-0.3..0.3),
            rng.gen_range(-0.3..0.3),
            rng.gen_range(-PI..PI),
        ),
    );
    let velocity = Vector3::new(rng.gen_range(-2.0..2.0), rng.gen_range(-2.0..2.0), 0.1);
    RandomMotion {
        bias,
        pim,
        pose,
        velocity,
    }
}
