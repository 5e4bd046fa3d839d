//! Robust kernels change the cost exactly as their formulas say (worked by hand), so a wheel
//! slip on the non-holonomic factor costs linearly instead of quadratically.
//!
//! GTSAM 4.1's `NoiseModelFactor::error` feeds the loss the *reweighted* whitened distance
//! √w(x)·x instead of x (4.2 fixed `Robust::squaredMahalanobisDistance`); the optimiser's
//! iteratively reweighted steps use w(x) in both. The expected costs follow the linked version.

use gtsam_sys::{FactorGraph, Key, NoiseModel, RobustKernel, Values};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

fn slip_cost(kernel: Option<RobustKernel>, lateral: f64) -> f64 {
    let gaussian = NoiseModel::isotropic(2, 0.1).unwrap();
    let noise = match kernel {
        Some(k) => gaussian.robust(k).unwrap(),
        None => gaussian,
    };
    let (x, v) = (Key::pose(0), Key::velocity(0));
    let mut graph = FactorGraph::new();
    graph.add_non_holonomic(x, v, &noise).unwrap();
    let mut values = Values::new();
    // Facing east and sliding north (to the rover's left) at `lateral` m/s.
    values
        .insert(
            x,
            &Isometry3::from_parts(
                Translation3::new(0.0, 0.0, 0.0),
                UnitQuaternion::from_euler_angles(0.0, 0.0, 0.0),
            ),
        )
        .unwrap();
    values.insert(v, &Vector3::new(0.8, lateral, 0.0)).unwrap();
    graph.error(&values).unwrap()
}

#[test]
fn huber_and_cauchy_costs_match_their_formulas() {
    let k = 1.345;
    // Whitened residual r = 1.0 m/s / 0.1 = 10.
    let r: f64 = 10.0;
    assert!((slip_cost(None, 1.0) - 0.5 * r * r).abs() < 1e-9);
    let gtsam_41 = gtsam_sys::gtsam_version().starts_with("4.1.");
    let huber_loss = |x: f64| {
        if x.abs() <= k {
            0.5 * x * x
        } else {
            k * (x.abs() - 0.5 * k)
        }
    };
    let cauchy_loss = |x: f64| 0.5 * k * k * (1.0 + (x / k).powi(2)).ln();
    let (huber_weight, cauchy_weight) = (k / r, k * k / (k * k + r * r));
    let distance = |weight: f64| if gtsam_41 { weight.sqrt() * r } else { r };
    let huber = slip_cost(Some(RobustKernel::Huber(k)), 1.0);
    assert!(
        (huber - huber_loss(distance(huber_weight))).abs() < 1e-9,
        "Huber cost {huber}"
    );
    let cauchy = slip_cost(Some(RobustKernel::Cauchy(k)), 1.0);
    assert!(
        (cauchy - cauchy_loss(distance(cauchy_weight))).abs() < 1e-9,
        "Cauchy cost {cauchy}"
    );
    // Either way the slip costs far less than under the Gaussian model.
    assert!(huber < 0.5 * r * r / 4.0 && cauchy < huber);
    // Inside the Huber threshold (r = 0.5) the cost is the Gaussian one.
    assert!((slip_cost(Some(RobustKernel::Huber(k)), 0.05) - 0.5 * 0.25).abs() < 1e-9);
}
