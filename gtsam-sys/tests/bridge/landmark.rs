//! A landmark seen by bearing–range from several poses converges to its true position, and its
//! marginal covariance shrinks as observations accumulate.

use gtsam_sys::{
    BearingRangeMeasurement, FactorGraph, Isam2, Isam2Params, Key, NoiseModel, Values,
};
use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};
use rand::rngs::StdRng;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

#[test]
fn landmark_converges_and_its_covariance_shrinks() {
    let pole = Vector3::new(6.0, 1.2, 0.1);
    // Camera-like point noise in the body frame: 2 cm laterally, depth σ growing with range².
    let point_covariance = |p: &Vector3<f64>| {
        let depth_sigma = 0.005 * p.norm_squared();
        let along = p.normalize();
        Matrix3::identity() * 0.02f64.powi(2) + along * along.transpose() * depth_sigma.powi(2)
    };
    let mut rng = StdRng::seed_from_u64(5);
    let unit = Normal::new(0.0, 1.0).unwrap();

    let mut isam = Isam2::new(&Isam2Params::default());
    let pose_noise = NoiseModel::isotropic(6, 1e-3).unwrap();
    let landmark = Key::landmark(0);
    let mut sizes = Vec::new();
    let mut last = Vector3::zeros();
    for k in 0..10u64 {
        // The rover drives east along y = 0, past the pole.
        let x = Key::pose(k);
        let pose = Isometry3::from_parts(
            Translation3::new(0.4 * k as f64, 0.0, 0.0),
            UnitQuaternion::from_euler_angles(0.0, 0.0, 0.02 * k as f64),
        );
        let body = pose.inverse_transform_point(&pole.into()).coords;
        let cov = point_covariance(&body);
        let chol = cov.cholesky().unwrap().l();
        let measured = body
            + chol
                * Vector3::new(
                    unit.sample(&mut rng),
                    unit.sample(&mut rng),
                    unit.sample(&mut rng),
                );
        let m = BearingRangeMeasurement::from_point(&measured, &cov, 1e-12).unwrap();
        let mut graph = FactorGraph::new();
        let mut values = Values::new();
        graph.add_prior_pose(x, &pose, &pose_noise).unwrap();
        values.insert(x, &pose).unwrap();
        graph
            .add_bearing_range(x, landmark, &m.bearing, m.range, &m.noise().unwrap())
            .unwrap();
        if k == 0 {
            values
                .insert(landmark, &(pose * nalgebra::Point3::from(measured)).coords)
                .unwrap();
        }
        isam.update(&graph, &values).unwrap();
        let cov = isam.marginal_covariance(landmark).unwrap();
        sizes.push(cov.determinant().sqrt());
        last = isam.estimate().unwrap().get(landmark).unwrap();
        let error = (last - pole).norm();
        let sigma = cov.trace().sqrt();
        assert!(
            error < 4.0 * sigma,
            "after {} observations: error {error:.3} m, σ {sigma:.3} m",
            k + 1
        );
    }
    eprintln!(
        "landmark error {:.4} m; sqrt(det Σ) by observation count: {:?}",
        (last - pole).norm(),
        sizes
    );
    assert!(
        (last - pole).norm() < 0.05,
        "final landmark error {:.3} m",
        (last - pole).norm()
    );
    for w in sizes.windows(2) {
        assert!(w[1] < w[0], "marginal covariance grew: {sizes:?}");
    }
    assert!(
        sizes[9] < sizes[0] / 10.0,
        "ten observations barely helped: {sizes:?}"
    );
}
