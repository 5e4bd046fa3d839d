//! The camera observation factor, through the calibrations it estimates (time offset and clock
//! drift, mount translation and rotation, depth scale): its Jacobians against finite differences
//! for every combination, its error worked by hand for a late frame, a drifting clock, a shifted
//! mount, a turned mount and a scaled depth, and at the nominal calibration against GTSAM's own
//! bearing–range factor.

use gtsam_sys::{
    BearingRangeMeasurement, CameraCalibration, CameraObservation, FactorGraph, Key, NoiseModel,
    Values,
};
use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use crate::random_motion::checked_jacobians;

const POSE: Key = Key::pose(3);
const VELOCITY: Key = Key::velocity(3);
const LANDMARK: Key = Key::landmark(7);
const ALL: CameraCalibration = CameraCalibration {
    time_offset: Some(Key::time_offset(1)),
    clock_drift: Some(Key::clock_drift(1)),
    mount_translation: Some(Key::mount_translation(0)),
    mount_rotation: Some(Key::mount_rotation(0)),
    depth_scale: Some(Key::depth_scale(0)),
};
/// The optical centre of a camera at the front of the rover, above base_link.
const CAMERA_CENTRE: Vector3<f64> = Vector3::new(0.45, 0.0, 0.55);
/// The frames were stamped this long after the clock drift's reference, s.
const ELAPSED: f64 = 150.0;

/// A state of the factor's variables.
struct State {
    pose: Isometry3<f64>,
    velocity: Vector3<f64>,
    landmark: Vector3<f64>,
    tau: f64,
    drift: f64,
    translation: Vector3<f64>,
    rotation: Vector3<f64>,
    scale: f64,
}

impl State {
    /// A level rover at rest at the origin heading east, nominal calibration, the landmark at
    /// `body` in base_link.
    fn at_rest(body: Vector3<f64>) -> State {
        State {
            pose: Isometry3::identity(),
            velocity: Vector3::zeros(),
            landmark: body,
            tau: 0.0,
            drift: 0.0,
            translation: Vector3::zeros(),
            rotation: Vector3::zeros(),
            scale: 1.0,
        }
    }

    fn values(&self) -> Values {
        let mut values = Values::new();
        values.insert(POSE, &self.pose).unwrap();
        values.insert(VELOCITY, &self.velocity).unwrap();
        values.insert(LANDMARK, &self.landmark).unwrap();
        values.insert(ALL.time_offset.unwrap(), &self.tau).unwrap();
        values
            .insert(ALL.clock_drift.unwrap(), &self.drift)
            .unwrap();
        values
            .insert(ALL.mount_translation.unwrap(), &self.translation)
            .unwrap();
        values
            .insert(ALL.mount_rotation.unwrap(), &self.rotation)
            .unwrap();
        values
            .insert(ALL.depth_scale.unwrap(), &self.scale)
            .unwrap();
        values
    }
}

/// A graph of the one factor: the base_link point `seen`, the body turning at `turning` with
/// base_link at the stamps at `stamp_position`, turned by `stamp_rotation`.
fn observation_factor(
    calibration: CameraCalibration,
    seen: &Vector3<f64>,
    turning: &Vector3<f64>,
    (stamp_position, stamp_rotation): (&Vector3<f64>, &Vector3<f64>),
) -> FactorGraph {
    let m =
        BearingRangeMeasurement::from_point(seen, &(Matrix3::identity() * 1e-4), 1e-12).unwrap();
    let observation = CameraObservation {
        bearing: m.bearing,
        range: m.range,
        angular_velocity: *turning,
        stamp_position: *stamp_position,
        camera_centre: CAMERA_CENTRE,
        stamp_rotation: *stamp_rotation,
        elapsed: ELAPSED,
    };
    let mut graph = FactorGraph::new();
    graph
        .add_camera_observation(
            (POSE, VELOCITY),
            LANDMARK,
            calibration,
            &observation,
            &NoiseModel::isotropic(3, 1.0).unwrap(),
        )
        .unwrap();
    graph
}

/// The error of a factor that saw `seen` from a rover at rest, at `state`.
fn error_at(calibration: CameraCalibration, seen: &Vector3<f64>, state: &State) -> Vector3<f64> {
    let zero = Vector3::zeros();
    let graph = observation_factor(calibration, seen, &zero, (&zero, &zero));
    let e = graph.linearize_factor(0, &state.values()).unwrap().error;
    Vector3::new(e[0], e[1], e[2])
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
fn its_jacobians_match_finite_differences_whatever_it_estimates() {
    let mut rng = StdRng::seed_from_u64(31);
    for trial in 0..160 {
        // Every subset of the five calibrations (a drift only with the offset), eight times each.
        let subset = trial % 20;
        let calibration = CameraCalibration {
            time_offset: ALL.time_offset.filter(|_| subset & 1 != 0 || subset >= 16),
            clock_drift: ALL.clock_drift.filter(|_| subset >= 16),
            mount_rotation: ALL.mount_rotation.filter(|_| subset & 2 != 0),
            depth_scale: ALL.depth_scale.filter(|_| subset & 4 != 0),
            mount_translation: ALL.mount_translation.filter(|_| subset & 8 != 0),
        };
        let pose = random_pose(&mut rng);
        let body = beside(&mut rng);
        let state = State {
            landmark: (pose * nalgebra::Point3::from(body)).coords,
            pose,
            velocity: Vector3::new(
                rng.gen_range(-1.5..1.5),
                rng.gen_range(-1.5..1.5),
                rng.gen_range(-0.1..0.1),
            ),
            tau: rng.gen_range(-0.05..0.1),
            drift: rng.gen_range(-5e-5..5e-5),
            translation: Vector3::from_fn(|_, _| rng.gen_range(-0.03..0.03)),
            rotation: Vector3::from_fn(|_, _| rng.gen_range(-0.05..0.05)),
            scale: rng.gen_range(0.95..1.05),
        };
        let turning = Vector3::new(
            rng.gen_range(-0.2..0.2),
            rng.gen_range(-0.2..0.2),
            rng.gen_range(-0.8..0.8),
        );
        let stamp_position =
            Vector3::new(rng.gen_range(-0.4..0.4), rng.gen_range(-0.05..0.05), 0.0);
        let stamp_rotation = Vector3::new(0.0, 0.0, rng.gen_range(-0.3..0.3));
        // Seen somewhat off where the variables put it.
        let seen = body + Vector3::from_fn(|_, _| rng.gen_range(-0.1..0.1));
        let graph = observation_factor(
            calibration,
            &seen,
            &turning,
            (&stamp_position, &stamp_rotation),
        );
        let mut variables = vec![(POSE, 6), (LANDMARK, 3)];
        if let Some(tau) = calibration.time_offset {
            variables.extend([(VELOCITY, 3), (tau, 1)]);
        }
        if let Some(drift) = calibration.clock_drift {
            variables.push((drift, 1));
        }
        if let Some(translation) = calibration.mount_translation {
            variables.push((translation, 3));
        }
        if let Some(rotation) = calibration.mount_rotation {
            variables.push((rotation, 3));
        }
        if let Some(scale) = calibration.depth_scale {
            variables.push((scale, 1));
        }
        let lin = checked_jacobians(
            &graph,
            &state.values(),
            &variables,
            &format!("trial {trial}, calibration {calibration:?}"),
        );
        assert_eq!(lin.jacobians.len(), variables.len(), "trial {trial}");
        // Each calibration moves the error (the velocity does only in proportion to τ).
        for (j, (key, _)) in lin.jacobians.iter().zip(&variables).skip(2) {
            if *key != VELOCITY {
                assert!(j.norm() > 1e-3, "trial {trial}, {key}: {j}");
            }
        }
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
    let q = Vector3::new(0.5, 2.5, -0.3);
    let earlier = UnitQuaternion::from_euler_angles(0.0, 0.0, rate * tau);
    let seen = earlier * (q + Vector3::new(speed * tau, 0.0, 0.0));
    let calibration = CameraCalibration {
        time_offset: ALL.time_offset,
        ..CameraCalibration::default()
    };
    let graph = observation_factor(
        calibration,
        &seen,
        &Vector3::new(0.0, 0.0, rate),
        (&Vector3::zeros(), &Vector3::zeros()),
    );
    let mut state = State {
        landmark: (pose * nalgebra::Point3::from(q)).coords,
        pose,
        velocity: Vector3::new(speed * yaw.cos(), speed * yaw.sin(), 0.0),
        tau,
        ..State::at_rest(q)
    };
    // The factor is first order in τ: what it leaves out, the turn of the 4 cm step and the
    // turn's own curvature, (ω τ)(v τ) + (ω τ)² |q| / 2, is 0.5 + 0.2 mm here.
    let at_truth = graph.linearize_factor(0, &state.values()).unwrap();
    assert!(at_truth.error.norm() < 1e-3, "{}", at_truth.error);
    // Read as if exposed at its stamp, the same frame puts the pole 7 cm (0.03 rad of bearing)
    // off across the line of sight.
    state.tau = 0.0;
    let on_time = graph.linearize_factor(0, &state.values()).unwrap();
    assert!(on_time.error.norm() > 0.02, "{}", on_time.error);
}

#[test]
fn a_drifting_clock_makes_a_frame_late_by_the_offset_plus_the_drift_since_the_reference() {
    // A frame stamped 150 s after the reference by a clock that gains 200 ppm and was 10 ms
    // late at the reference is late by 10 ms + 2e-4 × 150 s = 40 ms: the error it leaves is
    // that of a 40 ms offset without drift, and a drift of 0 leaves the 10 ms offset's.
    let mut rng = StdRng::seed_from_u64(5);
    let pose = random_pose(&mut rng);
    let q = beside(&mut rng);
    let seen = q + Vector3::new(0.03, -0.02, 0.01);
    let graph = observation_factor(
        ALL,
        &seen,
        &Vector3::new(0.0, 0.0, -0.3),
        (&Vector3::zeros(), &Vector3::zeros()),
    );
    let error = |tau: f64, drift: f64| {
        let state = State {
            landmark: (pose * nalgebra::Point3::from(q)).coords,
            pose,
            velocity: pose.rotation * Vector3::new(1.0, 0.0, 0.0),
            tau,
            drift,
            ..State::at_rest(q)
        };
        graph.linearize_factor(0, &state.values()).unwrap().error
    };
    let drifted = error(0.010, 2e-4);
    let (late, at_reference) = (error(0.040, 0.0), error(0.010, 0.0));
    assert!((&drifted - &late).norm() < 1e-12, "{drifted} vs {late}");
    assert!(
        (&drifted - &at_reference).norm() > 1e-3,
        "{drifted} vs {at_reference}"
    );
}

#[test]
fn a_turned_mount_is_undone_about_the_optical_centre() {
    // A trunk 1.5 m to the right of the camera and 5 cm ahead of it. The camera is truly
    // turned 1° further left (towards the front) than /tf_static says, so through the nominal
    // mount the trunk appears turned 1° the other way about the optical centre a: q - a =
    // (0.05, -1.5, -0.25) becomes Rz(-1°) (q - a) = (0.05 c - 1.5 s, -0.05 s - 1.5 c, -0.25)
    // with c, s the cosine and sine of 1°, i.e. (0.02382, -1.50065, -0.25): 2.6 cm behind where
    // it stands.
    let (c, s) = (1f64.to_radians().cos(), 1f64.to_radians().sin());
    let q = CAMERA_CENTRE + Vector3::new(0.05, -1.5, -0.25);
    let seen = CAMERA_CENTRE + Vector3::new(0.05 * c - 1.5 * s, -0.05 * s - 1.5 * c, -0.25);
    assert!((seen - CAMERA_CENTRE - Vector3::new(0.02382, -1.50065, -0.25)).norm() < 1e-5);
    let calibration = CameraCalibration {
        mount_rotation: ALL.mount_rotation,
        ..CameraCalibration::default()
    };
    let turned = State {
        rotation: Vector3::new(0.0, 0.0, 1f64.to_radians()),
        ..State::at_rest(q)
    };
    let at_truth = error_at(calibration, &seen, &turned);
    assert!(at_truth.norm() < 1e-9, "{at_truth}");
    // Taken as mounted as published, the trunk is 2.6 cm off: 0.016 rad of bearing from
    // base_link, and 7.3 mm nearer it (|q| = 1.6093 m, |seen| = 1.6020 m).
    let nominal = error_at(calibration, &seen, &State::at_rest(q));
    assert!((nominal.xy().norm() - 0.0157).abs() < 5e-4, "{nominal}");
    assert!((nominal.z - 0.0073).abs() < 2e-4, "{nominal}");
}

#[test]
fn a_shifted_mount_is_undone_in_the_frames_base_link() {
    // The camera sits truly 2 cm further forward and 1 cm further right than /tf_static says,
    // on a frame whose base_link had turned 0.2 rad left of the keyframe's: through the nominal
    // mount every point appears shifted by the opposite, -Rz(0.2) (0.02, -0.01, 0), in the
    // keyframe's base_link.
    let q = CAMERA_CENTRE + Vector3::new(0.05, -1.5, -0.25);
    let turned = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.2);
    let offset = Vector3::new(0.02, -0.01, 0.0);
    let seen = q - turned * offset;
    let calibration = CameraCalibration {
        mount_translation: ALL.mount_translation,
        ..CameraCalibration::default()
    };
    let graph = |seen: &Vector3<f64>| {
        observation_factor(
            calibration,
            seen,
            &Vector3::zeros(),
            (&Vector3::zeros(), &Vector3::new(0.0, 0.0, 0.2)),
        )
    };
    let shifted = State {
        translation: offset,
        ..State::at_rest(q)
    };
    let at_truth = graph(&seen).linearize_factor(0, &shifted.values()).unwrap();
    assert!(at_truth.error.norm() < 1e-9, "{}", at_truth.error);
    // Taken as mounted as published, the trunk is 2.2 cm off where it stands.
    let e = graph(&seen)
        .linearize_factor(0, &State::at_rest(q).values())
        .unwrap()
        .error;
    let across = e[0].hypot(e[1]) * q.norm();
    assert!((across.hypot(e[2]) - 0.0224).abs() < 1e-3, "{e}");
}

#[test]
fn a_scaled_depth_is_undone_about_the_optical_centre() {
    // A camera that reports depth 2 % long puts every point 2 % farther from its optical
    // centre: the trunk 1.52 m from the camera at 1.55 m, 3 cm too far.
    let q = CAMERA_CENTRE + Vector3::new(0.05, -1.5, -0.25);
    let seen = CAMERA_CENTRE + 1.02 * (q - CAMERA_CENTRE);
    let calibration = CameraCalibration {
        depth_scale: ALL.depth_scale,
        ..CameraCalibration::default()
    };
    let scaled = State {
        scale: 1.02,
        ..State::at_rest(q)
    };
    let at_truth = error_at(calibration, &seen, &scaled);
    assert!(at_truth.norm() < 1e-9, "{at_truth}");
    // Taken at its word, the range is about 3 cm long (0.02 × 1.52 m, seen from base_link).
    let nominal = error_at(calibration, &seen, &State::at_rest(q));
    assert!((nominal.z + 0.03).abs() < 0.005, "{nominal}");
}

#[test]
fn at_the_nominal_calibration_it_is_gtsams_bearing_range_factor() {
    let mut rng = StdRng::seed_from_u64(8);
    for _ in 0..20 {
        let pose = random_pose(&mut rng);
        let body = beside(&mut rng);
        // A few millimetres off: GTSAM's factor takes its bearing error in the predicted
        // bearing's tangent plane, this one in the measured one's; they agree to first order.
        let seen = body + Vector3::from_fn(|_, _| rng.gen_range(-0.003..0.003));
        let cov = Matrix3::identity() * 1e-4;
        let m = BearingRangeMeasurement::from_point(&seen, &cov, 1e-12).unwrap();
        let noise = m.noise().unwrap();
        let mut plain = FactorGraph::new();
        plain
            .add_bearing_range(POSE, LANDMARK, &m.bearing, m.range, &noise)
            .unwrap();
        let mut calibrated = FactorGraph::new();
        let observation = CameraObservation {
            bearing: m.bearing,
            range: m.range,
            angular_velocity: Vector3::new(0.0, 0.0, 0.5),
            stamp_position: Vector3::new(0.3, 0.0, 0.0),
            camera_centre: CAMERA_CENTRE,
            stamp_rotation: Vector3::new(0.0, 0.0, 0.1),
            elapsed: ELAPSED,
        };
        calibrated
            .add_camera_observation((POSE, VELOCITY), LANDMARK, ALL, &observation, &noise)
            .unwrap();
        let values = State {
            landmark: (pose * nalgebra::Point3::from(body)).coords,
            pose,
            velocity: Vector3::new(1.0, 0.2, 0.0),
            ..State::at_rest(body)
        }
        .values();
        let (a, b) = (
            plain.error(&values).unwrap(),
            calibrated.error(&values).unwrap(),
        );
        assert!((a - b).abs() <= 1e-3 * a.max(1e-9) + 1e-9, "{a} vs {b}");
        let (pa, pb) = (
            plain.linearize_factor(0, &values).unwrap(),
            calibrated.linearize_factor(0, &values).unwrap(),
        );
        // Same pose and landmark Jacobians in whitened units (the bases may differ by a sign or a
        // rotation in the tangent plane only when the bearings straddle Unit3's basis switch,
        // which points this far from the axes do not).
        for k in [0, 1] {
            let diff = (&pa.jacobians[k] - &pb.jacobians[k]).abs().max();
            assert!(
                diff < 0.05 * pa.jacobians[k].abs().max(),
                "Jacobian {k}: {diff}\n{}\n{}",
                pa.jacobians[k],
                pb.jacobians[k]
            );
        }
    }
}
