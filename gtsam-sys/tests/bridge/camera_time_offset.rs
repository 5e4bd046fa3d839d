//! The bearing–range observation from a camera frame stamped late by an estimated time offset:
//! its Jacobians against finite differences (the offset's included), its error against a moving,
//! turning rover worked by hand, and with a zero offset against GTSAM's own bearing–range factor.

use gtsam_sys::{BearingRangeMeasurement, FactorGraph, Key, NoiseModel, Values};
use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use crate::random_motion::checked_jacobians;

const OFFSET: Key = Key::time_offset(1);

fn keys() -> (Key, Key, Key) {
    (Key::pose(3), Key::velocity(3), Key::landmark(7))
}

fn values_at(
    pose: &Isometry3<f64>,
    velocity: &Vector3<f64>,
    landmark: &Vector3<f64>,
    tau: f64,
) -> Values {
    let (x, v, l) = keys();
    let mut values = Values::new();
    values.insert(x, pose).unwrap();
    values.insert(v, velocity).unwrap();
    values.insert(l, landmark).unwrap();
    values.insert(OFFSET, &tau).unwrap();
    values
}

/// A graph of the one factor: the body-frame point `seen`, the body turning at `turning`, base_link
/// at the stamps at `stamp_position`.
fn time_offset_factor(
    seen: &Vector3<f64>,
    turning: &Vector3<f64>,
    stamp_position: &Vector3<f64>,
) -> FactorGraph {
    let (x, v, l) = keys();
    let m =
        BearingRangeMeasurement::from_point(seen, &(Matrix3::identity() * 1e-4), 1e-12).unwrap();
    let mut graph = FactorGraph::new();
    graph
        .add_bearing_range_time_offset(
            (x, v),
            l,
            OFFSET,
            &m.bearing,
            m.range,
            turning,
            stamp_position,
            &NoiseModel::isotropic(3, 1.0).unwrap(),
        )
        .unwrap();
    graph
}

fn random_pose(rng: &mut StdRng) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(
            rng.gen_range(-50.0..50.0),
            rng.gen_range(-50.0..50.0),
            rng.gen_range(-1.0..1.0),
        ),
        UnitQuaternion::from_euler_angles(
            rng.gen_range(-0.1..0.1),
            rng.gen_range(-0.1..0.1),
            rng.gen_range(-3.1..3.1),
        ),
    )
}

/// A trunk 1–6 m to the left of base_link, within 3 m ahead or behind, in base_link.
fn beside(rng: &mut StdRng) -> Vector3<f64> {
    Vector3::new(
        rng.gen_range(-3.0..3.0),
        rng.gen_range(1.0..6.0),
        rng.gen_range(-0.6..0.2),
    )
}

#[test]
fn its_jacobians_match_finite_differences() {
    let mut rng = StdRng::seed_from_u64(31);
    let (x, v, l) = keys();
    for trial in 0..60 {
        let pose = random_pose(&mut rng);
        let velocity = Vector3::new(
            rng.gen_range(-1.5..1.5),
            rng.gen_range(-1.5..1.5),
            rng.gen_range(-0.1..0.1),
        );
        let turning = Vector3::new(
            rng.gen_range(-0.2..0.2),
            rng.gen_range(-0.2..0.2),
            rng.gen_range(-0.8..0.8),
        );
        let stamp_position =
            Vector3::new(rng.gen_range(-0.4..0.4), rng.gen_range(-0.05..0.05), 0.0);
        let body = beside(&mut rng);
        let landmark = (pose * nalgebra::Point3::from(body)).coords;
        // Seen somewhat off where the variables put it.
        let seen = body + Vector3::from_fn(|_, _| rng.gen_range(-0.1..0.1));
        let tau = rng.gen_range(-0.05..0.1);
        let graph = time_offset_factor(&seen, &turning, &stamp_position);
        let values = values_at(&pose, &velocity, &landmark, tau);
        let lin = checked_jacobians(
            &graph,
            &values,
            &[(x, 6), (v, 3), (l, 3), (OFFSET, 1)],
            &format!("trial {trial}"),
        );
        assert!(
            lin.jacobians[3].norm() > 1e-3,
            "trial {trial}: {}",
            lin.jacobians[3]
        );
    }
}

#[test]
fn a_late_frame_is_seen_from_where_the_rover_stood_before_its_stamp() {
    // A level rover heading north-east at 1.0 m/s, turning right at 0.3 rad/s; a pole 2.5 m to
    // its left and 0.5 m ahead. The frame was exposed 40 ms before its stamp, when base_link was
    // 0.04 m back along the track and its heading 0.012 rad further left, so the pole then lay
    // at Rz(-0.012) (q + (0.04, 0, 0)) in base_link (the frame's stamp at the keyframe:
    // stamp_position 0).
    let yaw = std::f64::consts::FRAC_PI_4;
    let (speed, rate, tau) = (1.0, -0.3, 0.04);
    let pose = Isometry3::from_parts(
        Translation3::new(3.0, 4.0, 0.0),
        UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
    );
    let velocity = Vector3::new(speed * yaw.cos(), speed * yaw.sin(), 0.0);
    let q = Vector3::new(0.5, 2.5, -0.3);
    let landmark = (pose * nalgebra::Point3::from(q)).coords;
    let earlier = UnitQuaternion::from_euler_angles(0.0, 0.0, rate * tau);
    let seen = earlier * (q + Vector3::new(speed * tau, 0.0, 0.0));
    let turning = Vector3::new(0.0, 0.0, rate);
    let graph = time_offset_factor(&seen, &turning, &Vector3::zeros());
    // The factor is first order in τ: what it leaves out, the turn of the 4 cm step and the
    // turn's own curvature, (ω τ)(v τ) + (ω τ)² |q| / 2, is 0.5 + 0.2 mm here.
    let at_truth = graph
        .linearize_factor(0, &values_at(&pose, &velocity, &landmark, tau))
        .unwrap();
    assert!(at_truth.error.norm() < 1e-3, "{}", at_truth.error);
    // Read as if exposed at its stamp, the same frame puts the pole 7 cm (0.03 rad of bearing)
    // off across the line of sight.
    let on_time = graph
        .linearize_factor(0, &values_at(&pose, &velocity, &landmark, 0.0))
        .unwrap();
    assert!(on_time.error.norm() > 0.02, "{}", on_time.error);
}

#[test]
fn with_no_offset_it_is_gtsams_bearing_range_factor() {
    let mut rng = StdRng::seed_from_u64(8);
    let (x, v, l) = keys();
    for _ in 0..20 {
        let pose = random_pose(&mut rng);
        let body = beside(&mut rng);
        let landmark = (pose * nalgebra::Point3::from(body)).coords;
        // A few millimetres off: GTSAM's factor takes its bearing error in the predicted
        // bearing's tangent plane, this one in the measured one's; they agree to first order.
        let seen = body + Vector3::from_fn(|_, _| rng.gen_range(-0.003..0.003));
        let cov = Matrix3::identity() * 1e-4;
        let m = BearingRangeMeasurement::from_point(&seen, &cov, 1e-12).unwrap();
        let noise = m.noise().unwrap();
        let mut plain = FactorGraph::new();
        plain
            .add_bearing_range(x, l, &m.bearing, m.range, &noise)
            .unwrap();
        let mut offset = FactorGraph::new();
        let moving = Vector3::new(1.0, 0.2, 0.0);
        offset
            .add_bearing_range_time_offset(
                (x, v),
                l,
                OFFSET,
                &m.bearing,
                m.range,
                &Vector3::new(0.0, 0.0, 0.5),
                &Vector3::new(0.3, 0.0, 0.0),
                &noise,
            )
            .unwrap();
        let values = values_at(&pose, &moving, &landmark, 0.0);
        let (a, b) = (
            plain.error(&values).unwrap(),
            offset.error(&values).unwrap(),
        );
        assert!((a - b).abs() <= 1e-3 * a.max(1e-9) + 1e-9, "{a} vs {b}");
        let (pa, pb) = (
            plain.linearize_factor(0, &values).unwrap(),
            offset.linearize_factor(0, &values).unwrap(),
        );
        // Same pose and landmark Jacobians in whitened units (the bases may differ by a sign or a
        // rotation in the tangent plane only when the bearings straddle Unit3's basis switch,
        // which points this far from the axes do not).
        for k in [0, 1] {
            let j = if k == 0 {
                &pb.jacobians[0]
            } else {
                &pb.jacobians[2]
            };
            let diff = (&pa.jacobians[k] - j).abs().max();
            assert!(
                diff < 0.05 * pa.jacobians[k].abs().max(),
                "Jacobian {k}: {diff}\n{}\n{j}",
                pa.jacobians[k]
            );
        }
    }
}
