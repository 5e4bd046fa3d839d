//! Preintegration's covariance against the white-noise densities it was given, worked by hand:
//! GTSAM 4.1 and 4.2 add their `biasAccOmegaInt` to every sample's noise, which the bridge sets to
//! zero, so nothing but the densities (and the bias walk) may reach it; and a gyroscope noise
//! that grows with the rate.

use gtsam_sys::{ImuBias, ImuParams, Preintegration};
use nalgebra::Vector3;

#[test]
fn preintegration_covariance_is_the_white_noise_over_the_time_integrated() {
    // No rotation and no specific force: the rotation and velocity errors are the gyroscope's and
    // the accelerometer's white noise summed, density² × T, with nothing added for the bias
    // (the graph holds the bias as a variable of its own). The bias walks are made negligible:
    // in the combined factor they add σ_walk² T³ / 3.
    let (acc_density, gyro_density) = (2e-3, 1e-4);
    let (rate, seconds) = (100.0, 2.0);
    for combined in [false, true] {
        let params = ImuParams::from_densities(acc_density, gyro_density, 1e-9, 1e-9, combined);
        let mut pim = Preintegration::new(&params, &ImuBias::default()).unwrap();
        for _ in 0..(rate * seconds) as usize {
            pim.integrate(&Vector3::zeros(), &Vector3::zeros(), 1.0 / rate)
                .unwrap();
        }
        let c = pim.covariance();
        // GTSAM orders the preintegrated errors as rotation, position, velocity (then the biases).
        for axis in 0..3 {
            let (rotation, velocity) = (c[(axis, axis)], c[(6 + axis, 6 + axis)]);
            let (want_rotation, want_velocity) = (
                gyro_density.powi(2) * seconds,
                acc_density.powi(2) * seconds,
            );
            assert!(
                (rotation / want_rotation - 1.0).abs() < 1e-9,
                "combined {combined}: rotation variance {rotation:e}, want {want_rotation:e}"
            );
            assert!(
                (velocity / want_velocity - 1.0).abs() < 1e-9,
                "combined {combined}: velocity variance {velocity:e}, want {want_velocity:e}"
            );
        }
    }
}

#[test]
fn a_gyroscope_noise_in_proportion_to_the_rate_grows_with_the_turn() {
    // Turning at 0.5 rad/s about z for 2 s, no specific force: with a rate covariance c the
    // rotation error's variance about the turn's axis is (n² + c |ω|²) T, here (1e-8 + 0.02 ×
    // 0.25) × 2 = 0.01000002 rad². About x and y GTSAM holds the error in the tangent space of
    // the 1 rad turned, which scales both parts alike: against the same turn without c the
    // variance grows by (n² + c |ω|²) / n². At rest c adds nothing, and the velocity error, with
    // no force to turn into it, is the same either way.
    let (acc_density, gyro_density, c): (f64, f64, f64) = (2e-3, 1e-4, 0.02);
    let (rate, seconds) = (100.0, 2.0);
    let turning = Vector3::new(0.0, 0.0, 0.5);
    let n2 = gyro_density.powi(2);
    for combined in [false, true] {
        let run = |c: f64, omega: &Vector3<f64>| {
            let mut params =
                ImuParams::from_densities(acc_density, gyro_density, 1e-9, 1e-9, combined);
            params.gyroscope_rate_covariance = c;
            let mut pim = Preintegration::new(&params, &ImuBias::default()).unwrap();
            for _ in 0..(rate * seconds) as usize {
                pim.integrate(&Vector3::zeros(), omega, 1.0 / rate).unwrap();
            }
            pim.covariance()
        };
        let (turn, plain_turn) = (run(c, &turning), run(0.0, &turning));
        let (rest, plain_rest) = (run(c, &Vector3::zeros()), run(0.0, &Vector3::zeros()));
        let about_z = turn[(2, 2)];
        let want = (n2 + c * 0.25) * seconds;
        assert!(
            (about_z / want - 1.0).abs() < 1e-6,
            "combined {combined}: rotation variance about z {about_z:e}, want {want:e}"
        );
        for axis in 0..3 {
            let grown = turn[(axis, axis)] / plain_turn[(axis, axis)];
            assert!(
                (grown / ((n2 + c * 0.25) / n2) - 1.0).abs() < 1e-6,
                "combined {combined}, axis {axis}: grew {grown}"
            );
            assert!((rest[(axis, axis)] / plain_rest[(axis, axis)] - 1.0).abs() < 1e-12);
            let (v_turn, v_plain) = (turn[(6 + axis, 6 + axis)], plain_turn[(6 + axis, 6 + axis)]);
            assert!(
                (v_turn / v_plain - 1.0).abs() < 1e-9,
                "{v_turn:e} vs {v_plain:e}"
            );
        }
    }
    // A negative rate covariance is refused.
    let mut params = ImuParams::from_densities(acc_density, gyro_density, 1e-9, 1e-9, true);
    params.gyroscope_rate_covariance = -1.0;
    assert!(Preintegration::new(&params, &ImuBias::default()).is_err());
}
