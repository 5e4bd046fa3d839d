//! The analytic Jacobians of vinept's own factors against central finite differences taken on
//! GTSAM's manifold (`Values::retract`), at random poses and at headings on both sides of ±π.

use std::f64::consts::PI;

use gtsam_sys::{FactorGraph, Key, NoiseModel, Values};
use nalgebra::{DMatrix, Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

const STEP: f64 = 1e-6;
const TOLERANCE: f64 = 1e-6;

fn pose(roll: f64, pitch: f64, yaw: f64, t: Vector3<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(t),
        UnitQuaternion::from_euler_angles(roll, pitch, yaw),
    )
}

fn random_pose(rng: &mut StdRng, yaw: f64) -> Isometry3<f64> {
    let t = Vector3::new(
        rng.gen_range(-50.0..50.0),
        rng.gen_range(-50.0..50.0),
        rng.gen_range(-2.0..2.0),
    );
    pose(rng.gen_range(-0.4..0.4), rng.gen_range(-0.4..0.4), yaw, t)
}

/// Central differences of factor 0's unwhitened error with respect to each of its keys.
fn numerical_jacobians(
    graph: &FactorGraph,
    values: &Values,
    keys: &[(Key, usize)],
) -> Vec<DMatrix<f64>> {
    keys.iter()
        .map(|&(key, dim)| {
            let rows = graph.linearize_factor(0, values).unwrap().error.len();
            let mut j = DMatrix::zeros(rows, dim);
            for c in 0..dim {
                let mut delta = vec![0.0; dim];
                let mut plus = values.clone();
                delta[c] = STEP;
                plus.retract(key, &delta).unwrap();
                let mut minus = values.clone();
                delta[c] = -STEP;
                minus.retract(key, &delta).unwrap();
                let e_plus = graph.linearize_factor(0, &plus).unwrap().error;
                let e_minus = graph.linearize_factor(0, &minus).unwrap().error;
                j.set_column(c, &((e_plus - e_minus) / (2.0 * STEP)));
            }
            j
        })
        .collect()
}

fn assert_jacobians_match(graph: &FactorGraph, values: &Values, keys: &[(Key, usize)], what: &str) {
    let analytic = graph.linearize_factor(0, values).unwrap().jacobians;
    let numeric = numerical_jacobians(graph, values, keys);
    for (k, (a, n)) in analytic.iter().zip(&numeric).enumerate() {
        let diff = (a - n).abs().max();
        assert!(
            diff < TOLERANCE,
            "{what}: Jacobian {k} differs by {diff:e}\nanalytic {a}\nnumeric {n}"
        );
    }
}

#[test]
fn heading_factor_jacobian_matches_numerical_at_random_poses() {
    let mut rng = StdRng::seed_from_u64(7);
    let noise = NoiseModel::isotropic(2, 0.05).unwrap();
    for i in 0..200 {
        let yaw = rng.gen_range(-PI..PI);
        let measured = yaw + rng.gen_range(-0.5..0.5);
        let x = Key::pose(i);
        let mut graph = FactorGraph::new();
        graph.add_heading(x, measured, &noise).unwrap();
        let mut values = Values::new();
        values.insert(x, &random_pose(&mut rng, yaw)).unwrap();
        assert_jacobians_match(
            &graph,
            &values,
            &[(x, 6)],
            &format!("heading at yaw {yaw:.3}"),
        );
    }
}

#[test]
fn heading_factor_is_smooth_across_plus_minus_pi() {
    let mut rng = StdRng::seed_from_u64(11);
    let noise = NoiseModel::isotropic(2, 0.05).unwrap();
    let x = Key::pose(0);
    // Estimate just below +π, measurement just above -π (and the other way round): 2 mrad apart.
    for (yaw, measured) in [
        (PI - 1e-3, -PI + 1e-3),
        (-PI + 1e-3, PI - 1e-3),
        (PI, -PI),
        (PI - 0.2, -PI + 0.1),
    ] {
        let mut graph = FactorGraph::new();
        graph.add_heading(x, measured, &noise).unwrap();
        let mut values = Values::new();
        values.insert(x, &random_pose(&mut rng, yaw)).unwrap();
        let lin = graph.linearize_factor(0, &values).unwrap();
        let mut gap = (yaw - measured).abs();
        gap = gap.min(2.0 * PI - gap);
        // |e| = 2 sin(gap / 2): the true angular gap, not the 2π - gap an angle difference gives.
        assert!(
            (lin.error.norm() - 2.0 * (gap / 2.0).sin()).abs() < 1e-9,
            "yaw {yaw} vs {measured}: |e| = {}",
            lin.error.norm()
        );
        assert_jacobians_match(
            &graph,
            &values,
            &[(x, 6)],
            &format!("heading at {yaw} vs {measured}"),
        );
    }
}

#[test]
fn heading_factor_ignores_pitch_and_roll() {
    let noise = NoiseModel::isotropic(2, 0.05).unwrap();
    let x = Key::pose(0);
    let mut graph = FactorGraph::new();
    graph.add_heading(x, 0.7, &noise).unwrap();
    for (roll, pitch) in [(0.0, 0.0), (0.3, 0.0), (0.0, 0.4), (-0.2, -0.35)] {
        let mut values = Values::new();
        values
            .insert(x, &pose(roll, pitch, 0.7, Vector3::zeros()))
            .unwrap();
        assert!(
            graph.linearize_factor(0, &values).unwrap().error.norm() < 1e-12,
            "roll {roll} pitch {pitch}"
        );
    }
}

#[test]
fn biased_heading_factor_jacobians_match_numerical_at_random_poses_and_biases() {
    let mut rng = StdRng::seed_from_u64(13);
    let noise = NoiseModel::isotropic(2, 0.05).unwrap();
    let (x, h) = (Key::pose(4), Key::heading_bias(4));
    for _ in 0..200 {
        let yaw = rng.gen_range(-PI..PI);
        let bias = rng.gen_range(-0.2..0.2);
        let measured = yaw + bias + rng.gen_range(-0.3..0.3);
        let mut graph = FactorGraph::new();
        graph.add_biased_heading(x, h, measured, &noise).unwrap();
        let mut values = Values::new();
        values.insert(x, &random_pose(&mut rng, yaw)).unwrap();
        values.insert(h, &bias).unwrap();
        assert_jacobians_match(
            &graph,
            &values,
            &[(x, 6), (h, 1)],
            &format!("biased heading at yaw {yaw:.3}, bias {bias:.3}"),
        );
    }
}

#[test]
fn a_biased_heading_is_the_body_heading_plus_the_bias() {
    // An AHRS that reads 3° left of the body's heading of 170°: 173°, which it gives as -187°
    // (the same direction, across ±π). The factor vanishes at the true bias; at zero bias it is
    // the plain heading factor, 3° off (|e| = 2 sin 1.5°).
    let noise = NoiseModel::isotropic(2, 0.05).unwrap();
    let (x, h) = (Key::pose(0), Key::heading_bias(0));
    let (yaw, bias) = (170f64.to_radians(), 3f64.to_radians());
    let measured = -187f64.to_radians();
    let mut biased = FactorGraph::new();
    biased.add_biased_heading(x, h, measured, &noise).unwrap();
    let mut plain = FactorGraph::new();
    plain.add_heading(x, measured, &noise).unwrap();
    let mut values = Values::new();
    values
        .insert(x, &pose(0.1, -0.05, yaw, Vector3::new(3.0, 4.0, 0.0)))
        .unwrap();
    values.insert(h, &bias).unwrap();
    let at_truth = biased.linearize_factor(0, &values).unwrap();
    assert!(at_truth.error.norm() < 1e-12, "{}", at_truth.error);
    values.update(h, &0.0).unwrap();
    let unbiased = biased.linearize_factor(0, &values).unwrap();
    let reference = plain.linearize_factor(0, &values).unwrap();
    assert!((unbiased.error.norm() - 2.0 * 1.5f64.to_radians().sin()).abs() < 1e-12);
    assert!((&unbiased.error - &reference.error).norm() < 1e-12);
    assert!((&unbiased.jacobians[0] - &reference.jacobians[0]).norm() < 1e-12);
}

#[test]
fn a_scalar_random_walk_costs_its_change() {
    // BetweenFactor<double> with zero expected change: a bias that moved 0.02 rad against a σ of
    // 0.01 rad costs (2²) / 2 = 2.
    let (a, b) = (Key::heading_bias(0), Key::heading_bias(1));
    let mut graph = FactorGraph::new();
    graph
        .add_scalar_random_walk(a, b, &NoiseModel::isotropic(1, 0.01).unwrap())
        .unwrap();
    let mut values = Values::new();
    values.insert(a, &0.01).unwrap();
    values.insert(b, &0.03).unwrap();
    assert!((graph.error(&values).unwrap() - 2.0).abs() < 1e-9);
}

/// A pose at any heading and a ground rover's velocity (up to 1.5 m/s, with some climb) under
/// the keys `x` and `v`.
fn insert_random_motion(values: &mut Values, (x, v): (Key, Key), rng: &mut StdRng) {
    let yaw = rng.gen_range(-PI..PI);
    values.insert(x, &random_pose(rng, yaw)).unwrap();
    let velocity = Vector3::new(
        rng.gen_range(-1.5..1.5),
        rng.gen_range(-1.5..1.5),
        rng.gen_range(-0.3..0.3),
    );
    values.insert(v, &velocity).unwrap();
}

#[test]
fn non_holonomic_factor_jacobians_match_numerical() {
    let mut rng = StdRng::seed_from_u64(3);
    let noise = NoiseModel::isotropic(2, 0.1).unwrap();
    for i in 0..200 {
        let (x, v) = (Key::pose(i), Key::velocity(i));
        let mut graph = FactorGraph::new();
        graph.add_non_holonomic(x, v, &noise).unwrap();
        let mut values = Values::new();
        insert_random_motion(&mut values, (x, v), &mut rng);
        assert_jacobians_match(&graph, &values, &[(x, 6), (v, 3)], "non-holonomic");
    }
}

#[test]
fn non_holonomic_factor_measures_body_lateral_and_vertical_velocity() {
    let noise = NoiseModel::isotropic(2, 0.1).unwrap();
    let (x, v) = (Key::pose(0), Key::velocity(0));
    let mut graph = FactorGraph::new();
    graph.add_non_holonomic(x, v, &noise).unwrap();
    let mut values = Values::new();
    // Facing north (yaw 90°): moving north is forward (no error), moving west is to the left.
    values
        .insert(x, &pose(0.0, 0.0, PI / 2.0, Vector3::zeros()))
        .unwrap();
    values.insert(v, &Vector3::new(-0.3, 1.0, 0.2)).unwrap();
    let e = graph.linearize_factor(0, &values).unwrap().error;
    assert!(
        (e[0] - 0.3).abs() < 1e-12 && (e[1] - 0.2).abs() < 1e-12,
        "{e}"
    );
}

#[test]
fn non_holonomic_slip_factor_jacobians_match_numerical() {
    let mut rng = StdRng::seed_from_u64(17);
    let noise = NoiseModel::isotropic(2, 0.1).unwrap();
    for i in 0..200 {
        let (x, v, n) = (Key::pose(i), Key::velocity(i), Key::travel_direction(0));
        let force = rng.gen_range(-3.0..3.0);
        let mut graph = FactorGraph::new();
        graph
            .add_non_holonomic_slip((x, v), n, force, &noise)
            .unwrap();
        let mut values = Values::new();
        insert_random_motion(&mut values, (x, v), &mut rng);
        let travel = Vector3::new(
            rng.gen_range(-0.05..0.05),
            rng.gen_range(-0.05..0.05),
            rng.gen_range(-0.1..0.1),
        );
        values.insert(n, &travel).unwrap();
        assert_jacobians_match(
            &graph,
            &values,
            &[(x, 6), (v, 3), (n, 3)],
            &format!("non-holonomic slip, lateral force {force:.2}"),
        );
    }
}

#[test]
fn a_slipping_rover_travels_off_its_axis_by_misalignment_less_slip() {
    // Facing north, the IMU's x axis 1° right of the wheels' (the travel 1° left of it) and
    // 0.5° above, on a slope that pushes 0.5 m/s² across the body, with tyres that slip by
    // 0.02 rad per m/s²: the rover travels tan θ = 0.01745 - 0.01 to the left and tan φ = 0.00873
    // up. Along that direction the factor vanishes; straight along x it measures the lateral
    // and vertical speed that direction asks for.
    let noise = NoiseModel::isotropic(2, 0.1).unwrap();
    let (x, v, n) = (Key::pose(0), Key::velocity(0), Key::travel_direction(0));
    let (left, up) = (1f64.to_radians() - 0.02 * 0.5, 0.5f64.to_radians());
    let mut graph = FactorGraph::new();
    graph
        .add_non_holonomic_slip((x, v), n, 0.5, &noise)
        .unwrap();
    let mut values = Values::new();
    values
        .insert(x, &pose(0.0, 0.0, PI / 2.0, Vector3::zeros()))
        .unwrap();
    // 1.2 m/s along body (1, left, up): north, a little west, a little up.
    values
        .insert(v, &Vector3::new(-1.2 * left, 1.2, 1.2 * up))
        .unwrap();
    values
        .insert(n, &Vector3::new(1f64.to_radians(), up, 0.02))
        .unwrap();
    let along = graph.linearize_factor(0, &values).unwrap().error;
    assert!(along.norm() < 1e-12, "{along}");
    values.update(v, &Vector3::new(0.0, 1.2, 0.0)).unwrap();
    let straight = graph.linearize_factor(0, &values).unwrap().error;
    assert!((straight[0] + 1.2 * left).abs() < 1e-12, "{straight}");
    assert!((straight[1] + 1.2 * up).abs() < 1e-12, "{straight}");
}

#[test]
fn without_travel_offsets_the_slip_factor_is_the_plain_non_holonomic_factor() {
    let mut rng = StdRng::seed_from_u64(19);
    let noise = NoiseModel::isotropic(2, 0.1).unwrap();
    let (x, v, n) = (Key::pose(0), Key::velocity(0), Key::travel_direction(0));
    let mut slip = FactorGraph::new();
    slip.add_non_holonomic_slip((x, v), n, 1.7, &noise).unwrap();
    let mut plain = FactorGraph::new();
    plain.add_non_holonomic(x, v, &noise).unwrap();
    let mut values = Values::new();
    values.insert(x, &random_pose(&mut rng, 0.7)).unwrap();
    values.insert(v, &Vector3::new(0.9, -0.2, 0.05)).unwrap();
    values.insert(n, &Vector3::zeros()).unwrap();
    let (with, without) = (
        slip.linearize_factor(0, &values).unwrap(),
        plain.linearize_factor(0, &values).unwrap(),
    );
    assert!((&with.error - &without.error).norm() < 1e-12);
    for j in 0..2 {
        assert!((&with.jacobians[j] - &without.jacobians[j]).norm() < 1e-12);
    }
}

#[test]
fn gps_lever_arm_factor_jacobian_matches_numerical() {
    let mut rng = StdRng::seed_from_u64(5);
    let noise = NoiseModel::isotropic(3, 0.02).unwrap();
    for i in 0..200 {
        let x = Key::pose(i);
        let yaw = rng.gen_range(-PI..PI);
        let pose = random_pose(&mut rng, yaw);
        // An antenna on a mast, off the axle and off centre: every component non-zero.
        let arm = Vector3::new(
            rng.gen_range(-1.2..1.2),
            rng.gen_range(-0.6..0.6),
            rng.gen_range(0.4..1.5),
        );
        let measured = pose * nalgebra::Point3::from(arm)
            + Vector3::new(
                rng.gen_range(-0.5..0.5),
                rng.gen_range(-0.5..0.5),
                rng.gen_range(-0.2..0.2),
            );
        let mut graph = FactorGraph::new();
        graph
            .add_gps_with_lever_arm(x, &measured.coords, &arm, &noise)
            .unwrap();
        let mut values = Values::new();
        values.insert(x, &pose).unwrap();
        let lin = graph.linearize_factor(0, &values).unwrap();
        assert!(
            lin.jacobians[0].columns(0, 3).abs().max() > 0.1,
            "the rotation block must not vanish with an arm"
        );
        assert_jacobians_match(
            &graph,
            &values,
            &[(x, 6)],
            &format!("GPS lever arm {arm:?}"),
        );
    }
}

#[test]
fn wheel_odometry_factor_jacobians_match_numerical() {
    let mut rng = StdRng::seed_from_u64(23);
    let noise = NoiseModel::isotropic(1, 0.01).unwrap();
    for i in 0..200 {
        let (xi, xj, w) = (Key::pose(2 * i), Key::pose(2 * i + 1), Key::wheel_scale(0));
        let yaw = rng.gen_range(-PI..PI);
        let from = random_pose(&mut rng, yaw);
        // Half a second on: a metre at most, turning, rolling and pitching a little.
        let step = pose(
            rng.gen_range(-0.05..0.05),
            rng.gen_range(-0.05..0.05),
            rng.gen_range(-0.3..0.3),
            Vector3::new(
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-0.1..0.1),
                rng.gen_range(-0.05..0.05),
            ),
        );
        let mut graph = FactorGraph::new();
        graph
            .add_wheel_odometry((xi, xj), w, rng.gen_range(-1.0..1.0), &noise)
            .unwrap();
        let mut values = Values::new();
        values.insert(xi, &from).unwrap();
        values.insert(xj, &(from * step)).unwrap();
        values.insert(w, &rng.gen_range(0.9..1.1)).unwrap();
        assert_jacobians_match(
            &graph,
            &values,
            &[(xi, 6), (xj, 6), (w, 1)],
            "wheel odometry",
        );
    }
}

#[test]
fn wheel_odometry_measures_the_length_of_the_move_whatever_its_direction() {
    // Facing north on a 5° uphill, the rover moves 0.4 m along its axis and 0.3 m to its left
    // (0.5 m in all) as it turns; its wheels, 2 % large, report 0.49 m. The scale 1/0.98
    // explains that exactly; at scale 1 the factor measures the 0.01 m the wheels fell short.
    // Turning either pose leaves the length, and so the error, as it is: the wheels do not say
    // which way the rover moved.
    let noise = NoiseModel::isotropic(1, 0.01).unwrap();
    let (xi, xj, w) = (Key::pose(0), Key::pose(1), Key::wheel_scale(0));
    let pitch = -5f64.to_radians();
    let from = pose(0.0, pitch, PI / 2.0, Vector3::new(3.0, 4.0, 0.2));
    let to = from * pose(0.0, 0.0, 0.2, Vector3::new(0.4, 0.3, 0.0));
    let mut graph = FactorGraph::new();
    graph.add_wheel_odometry((xi, xj), w, 0.49, &noise).unwrap();
    let mut values = Values::new();
    values.insert(xi, &from).unwrap();
    values.insert(xj, &to).unwrap();
    // The factor's lengths are softened by 1 mm: sqrt(l² + 1e-6).
    let soft = |l: f64| l.hypot(1e-3);
    values.insert(w, &(soft(0.5) / soft(0.49))).unwrap();
    let exact = graph.linearize_factor(0, &values).unwrap().error;
    assert!(exact[0].abs() < 1e-12, "{exact}");
    values.update(w, &1.0).unwrap();
    let short = graph.linearize_factor(0, &values).unwrap().error;
    assert!(
        (short[0] - (soft(0.5) - soft(0.49))).abs() < 1e-12,
        "{short}"
    );
    values
        .update(xj, &(to * pose(0.1, 0.0, 0.5, Vector3::zeros())))
        .unwrap();
    values
        .update(xi, &(from * pose(0.0, 0.2, -0.4, Vector3::zeros())))
        .unwrap();
    let turned = graph.linearize_factor(0, &values).unwrap().error;
    assert!((turned[0] - short[0]).abs() < 1e-12, "{turned}");
}
