//! Σ_BR = J Σxyz Jᵀ against a Monte-Carlo estimate: sample noisy points, map each to GTSAM's own
//! bearing–range coordinates (Unit3::localCoordinates at the true bearing, range difference) and
//! compare the sample covariance with the propagated one.

use gtsam_sys::{bearing_local_coordinates, BearingRangeMeasurement};
use nalgebra::{Matrix3, Vector3};
use rand::rngs::StdRng;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

fn monte_carlo(
    point: Vector3<f64>,
    sigma_xyz: Matrix3<f64>,
    samples: usize,
) -> (Matrix3<f64>, Matrix3<f64>) {
    let propagated = BearingRangeMeasurement::from_point(&point, &sigma_xyz, 1e-12).unwrap();
    let chol = sigma_xyz.cholesky().unwrap().l();
    let mut rng = StdRng::seed_from_u64(99);
    let unit = Normal::new(0.0, 1.0).unwrap();
    let range = point.norm();
    let mut sum = Matrix3::zeros();
    for _ in 0..samples {
        let p = point
            + chol
                * Vector3::new(
                    unit.sample(&mut rng),
                    unit.sample(&mut rng),
                    unit.sample(&mut rng),
                );
        let b = bearing_local_coordinates(&point, &p).unwrap();
        let z = Vector3::new(b.x, b.y, p.norm() - range);
        sum += z * z.transpose();
    }
    (propagated.covariance, sum / samples as f64)
}

#[test]
fn propagated_covariance_matches_monte_carlo() {
    // A trunk 3 m ahead and a bit to the side; depth noise dominating along the viewing ray.
    let point = Vector3::new(3.0, 0.8, -0.4);
    let ray = point.normalize();
    let sigma_xyz = Matrix3::new(4e-4, 1e-4, 0.0, 1e-4, 3e-4, 0.0, 0.0, 0.0, 2e-4)
        + ray * ray.transpose() * 0.03f64.powi(2);
    let (propagated, sampled) = monte_carlo(point, sigma_xyz, 200_000);
    let relative = (propagated - sampled).norm() / sampled.norm();
    eprintln!("Σ_BR propagated {propagated}\nΣ_BR Monte-Carlo {sampled}\nrelative difference {relative:.4}");
    // 200 000 samples give ≈ 0.3 % sampling error on each entry.
    assert!(relative < 0.02, "relative difference {relative}");
    assert!(
        (propagated - propagated.transpose()).norm() == 0.0,
        "not symmetric"
    );
}

#[test]
fn degenerate_covariance_is_regularised_to_positive_definite() {
    // A rank-1 Σxyz (noise along one axis only) would make the bearing block singular.
    let point = Vector3::new(2.0, 0.0, 0.0);
    let sigma_xyz = Matrix3::new(1e-4, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    let m = BearingRangeMeasurement::from_point(&point, &sigma_xyz, 1e-8).unwrap();
    let eigen = m.covariance.symmetric_eigenvalues();
    assert!(eigen.min() >= 1e-8 * (1.0 - 1e-9), "eigenvalues {eigen}");
    assert!((m.range - 2.0).abs() < 1e-15 && (m.bearing - Vector3::x()).norm() < 1e-15);
    // Range variance is the x variance untouched.
    assert!((m.covariance[(2, 2)] - 1e-4).abs() < 1e-12);
    m.noise()
        .expect("a regularised covariance makes a valid noise model");
}
