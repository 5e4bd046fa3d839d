//! Preintegration's covariance against the white-noise densities it was given, worked by hand:
//! GTSAM 4.1 and 4.2 add their `biasAccOmegaInt` to every sample's noise, which the bridge sets to
//! zero, so nothing but the densities (and the bias walk) may reach it.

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
