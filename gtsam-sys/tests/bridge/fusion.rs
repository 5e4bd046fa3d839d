//! IMU preintegration + RTK-GPS fusion with iSAM2 on a simulated figure-eight whose truth is
//! known in closed form: the fused trajectory must sit on the truth and recover the heading far
//! better than headings taken from successive GPS fixes alone.

use std::f64::consts::PI;

use gtsam_sys::{
    FactorGraph, ImuBias, ImuParams, Isam2, Isam2Params, Key, NavState, NoiseModel, Preintegration,
    Values,
};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::rngs::StdRng;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

const GRAVITY: f64 = 9.81;
const IMU_RATE: f64 = 100.0;
const KEYFRAME_PERIOD: f64 = 0.5;
const DURATION: f64 = 60.0;
const GPS_SIGMA: f64 = 0.03;
// 3DM-GX5-25 spec sheet: accelerometer 100 µg/√Hz, gyroscope 0.005 °/s/√Hz.
const ACC_DENSITY: f64 = 100e-6 * GRAVITY;
const GYRO_DENSITY: f64 = 0.005 * PI / 180.0;

/// Figure-eight x = A sin(wt), y = B sin(2wt) on flat ground, the rover facing its velocity.
struct FigureEight {
    a: f64,
    b: f64,
    w: f64,
}

impl FigureEight {
    fn position(&self, t: f64) -> Vector3<f64> {
        Vector3::new(
            self.a * (self.w * t).sin(),
            self.b * (2.0 * self.w * t).sin(),
            0.0,
        )
    }
    fn velocity(&self, t: f64) -> Vector3<f64> {
        let w = self.w;
        Vector3::new(
            self.a * w * (w * t).cos(),
            2.0 * self.b * w * (2.0 * w * t).cos(),
            0.0,
        )
    }
    fn acceleration(&self, t: f64) -> Vector3<f64> {
        let w = self.w;
        Vector3::new(
            -self.a * w * w * (w * t).sin(),
            -4.0 * self.b * w * w * (2.0 * w * t).sin(),
            0.0,
        )
    }
    fn yaw(&self, t: f64) -> f64 {
        let v = self.velocity(t);
        v.y.atan2(v.x)
    }
    fn yaw_rate(&self, t: f64) -> f64 {
        let (v, a) = (self.velocity(t), self.acceleration(t));
        (v.x * a.y - v.y * a.x) / (v.x * v.x + v.y * v.y)
    }
    fn pose(&self, t: f64) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::from(self.position(t)),
            UnitQuaternion::from_euler_angles(0.0, 0.0, self.yaw(t)),
        )
    }
}

fn wrap(a: f64) -> f64 {
    (a + PI).rem_euclid(2.0 * PI) - PI
}

fn yaw_of(pose: &Isometry3<f64>) -> f64 {
    pose.rotation.euler_angles().2
}

struct Run {
    position_rmse: f64,
    heading_rmse: f64,
    gps_heading_rmse: f64,
}

fn fuse(combined: bool) -> Run {
    let truth = FigureEight {
        a: 6.0,
        b: 3.0,
        w: 4.0 * PI / DURATION,
    };
    let true_bias = ImuBias {
        accelerometer: Vector3::new(0.02, -0.015, 0.01),
        gyroscope: Vector3::new(0.002, -0.001, 0.0015),
    };
    let mut rng = StdRng::seed_from_u64(42);
    let unit = Normal::new(0.0, 1.0).unwrap();
    let mut noise3 = |sigma: f64| {
        Vector3::new(
            unit.sample(&mut rng),
            unit.sample(&mut rng),
            unit.sample(&mut rng),
        ) * sigma
    };

    let (acc_walk, gyro_walk) = (1e-4, 1e-5);
    let params =
        ImuParams::from_densities(ACC_DENSITY, GYRO_DENSITY, acc_walk, gyro_walk, combined);
    let bias_prior = NoiseModel::diagonal(&[0.05, 0.05, 0.05, 0.005, 0.005, 0.005]).unwrap();
    // The same random walk as the combined factor's, over one keyframe interval.
    let (a, g) = (
        acc_walk * KEYFRAME_PERIOD.sqrt(),
        gyro_walk * KEYFRAME_PERIOD.sqrt(),
    );
    let bias_walk = NoiseModel::diagonal(&[a, a, a, g, g, g]).unwrap();
    let gps_noise = NoiseModel::isotropic(3, GPS_SIGMA).unwrap();
    let mut isam = Isam2::new(&Isam2Params {
        relinearize_threshold: 0.01,
        relinearize_skip: 1,
        ..Isam2Params::default()
    });

    // Start: a GPS-grade position, a heading off by 0.3 rad, zero bias: all for the graph to fix.
    let start = truth.pose(0.0);
    let mut state = NavState {
        pose: Isometry3::from_parts(
            start.translation,
            UnitQuaternion::from_euler_angles(0.0, 0.0, truth.yaw(0.0) + 0.3),
        ),
        velocity: truth.velocity(0.0),
    };
    let mut bias = ImuBias::default();
    let mut graph = FactorGraph::new();
    let mut values = Values::new();
    graph
        .add_prior_pose(
            Key::pose(0),
            &state.pose,
            &NoiseModel::diagonal(&[0.01, 0.01, 0.5, 0.05, 0.05, 0.05]).unwrap(),
        )
        .unwrap();
    graph
        .add_prior_vector3(
            Key::velocity(0),
            &state.velocity,
            &NoiseModel::isotropic(3, 0.1).unwrap(),
        )
        .unwrap();
    graph
        .add_prior_bias(Key::bias(0), &bias, &bias_prior)
        .unwrap();
    graph
        .add_gps(
            Key::pose(0),
            &(truth.position(0.0) + noise3(GPS_SIGMA)),
            &gps_noise,
        )
        .unwrap();
    values.insert(Key::pose(0), &state.pose).unwrap();
    values.insert(Key::velocity(0), &state.velocity).unwrap();
    values.insert(Key::bias(0), &bias).unwrap();
    isam.update(&graph, &values).unwrap();

    let mut pim = Preintegration::new(&params, &bias).unwrap();
    let dt = 1.0 / IMU_RATE;
    let per_keyframe = (KEYFRAME_PERIOD * IMU_RATE) as usize;
    let keyframes = (DURATION / KEYFRAME_PERIOD) as u64;
    let mut gps_fixes = vec![truth.position(0.0)];
    for k in 1..=keyframes {
        for s in 0..per_keyframe {
            let t = (k - 1) as f64 * KEYFRAME_PERIOD + s as f64 * dt;
            let r = truth.pose(t).rotation;
            let specific_force =
                r.inverse() * (truth.acceleration(t) + Vector3::new(0.0, 0.0, GRAVITY));
            let rate = Vector3::new(0.0, 0.0, truth.yaw_rate(t));
            let acc = specific_force + true_bias.accelerometer + noise3(ACC_DENSITY / dt.sqrt());
            let gyro = rate + true_bias.gyroscope + noise3(GYRO_DENSITY / dt.sqrt());
            pim.integrate(&acc, &gyro, dt).unwrap();
        }
        let t = k as f64 * KEYFRAME_PERIOD;
        let (xi, vi, bi) = (Key::pose(k - 1), Key::velocity(k - 1), Key::bias(k - 1));
        let (xj, vj, bj) = (Key::pose(k), Key::velocity(k), Key::bias(k));
        let mut graph = FactorGraph::new();
        if combined {
            graph
                .add_combined_imu((xi, vi), (xj, vj), (bi, bj), &pim)
                .unwrap();
        } else {
            graph.add_imu((xi, vi), (xj, vj), bi, &pim).unwrap();
            graph.add_bias_random_walk(bi, bj, &bias_walk).unwrap();
        }
        let fix = truth.position(t) + noise3(GPS_SIGMA);
        gps_fixes.push(fix);
        graph.add_gps(xj, &fix, &gps_noise).unwrap();
        let predicted = pim.predict(&state, &bias).unwrap();
        let mut values = Values::new();
        values.insert(xj, &predicted.pose).unwrap();
        values.insert(vj, &predicted.velocity).unwrap();
        values.insert(bj, &bias).unwrap();
        isam.update(&graph, &values).unwrap();
        let estimate = isam.estimate().unwrap();
        state = NavState {
            pose: estimate.get(xj).unwrap(),
            velocity: estimate.get(vj).unwrap(),
        };
        bias = estimate.get(bj).unwrap();
        pim.reset(&bias);
    }

    let estimate = isam.estimate().unwrap();
    let (mut pos2, mut yaw2, mut gps_yaw2, mut n) = (0.0, 0.0, 0.0, 0.0);
    // Skip the first 10 s, while the wrong initial heading is being corrected.
    for k in 20..=keyframes {
        let t = k as f64 * KEYFRAME_PERIOD;
        let pose: Isometry3<f64> = estimate.get(Key::pose(k)).unwrap();
        pos2 += (pose.translation.vector - truth.position(t)).norm_squared();
        yaw2 += wrap(yaw_of(&pose) - truth.yaw(t)).powi(2);
        // GPS alone: heading of the chord between the fixes around keyframe k.
        let chord = gps_fixes[k as usize] - gps_fixes[k as usize - 1];
        gps_yaw2 += wrap(chord.y.atan2(chord.x) - truth.yaw(t - KEYFRAME_PERIOD / 2.0)).powi(2);
        n += 1.0;
    }
    Run {
        position_rmse: (pos2 / n).sqrt(),
        heading_rmse: (yaw2 / n).sqrt(),
        gps_heading_rmse: (gps_yaw2 / n).sqrt(),
    }
}

fn check(run: &Run, label: &str) {
    eprintln!(
        "{label}: position RMSE {:.4} m, heading RMSE {:.3}° (GPS chords alone {:.3}°)",
        run.position_rmse,
        run.heading_rmse.to_degrees(),
        run.gps_heading_rmse.to_degrees()
    );
    assert!(
        run.position_rmse < GPS_SIGMA,
        "{label}: position RMSE {} m is not below the GPS σ",
        run.position_rmse
    );
    assert!(
        run.heading_rmse.to_degrees() < 1.0,
        "{label}: heading RMSE {}°",
        run.heading_rmse.to_degrees()
    );
    assert!(
        run.heading_rmse < run.gps_heading_rmse / 3.0,
        "{label}: fusion does not beat GPS-alone heading"
    );
}

#[test]
fn combined_imu_and_gps_track_a_figure_eight() {
    check(&fuse(true), "CombinedImuFactor");
}

#[test]
fn imu_factor_with_bias_random_walk_tracks_a_figure_eight() {
    check(&fuse(false), "ImuFactor + bias walk");
}
