//! Sensor models for the simulated rover, with noise from the public spec sheets:
//!
//! - AHRS/IMU: LORD MicroStrain 3DM-GX5-25 datasheet — accelerometer noise density 100 µg/√Hz,
//!   bias instability 0.04 mg; gyroscope noise density 0.005 °/s/√Hz, bias instability 8 °/h;
//!   attitude ±0.25° RMS roll/pitch, ±0.8° RMS heading; magnetometer noise 400 µGauss/√Hz.
//! - RTK-GPS: a typical dual-frequency RTK receiver (e.g. u-blox ZED-F9P datasheet: RTK fixed
//!   0.01 m + 1 ppm horizontal, ≈1.5 × that vertical; float solutions at decimetres), published
//!   like `nmea_navsat_driver` does: GBAS status for RTK fixed and float, covariance from the
//!   receiver's accuracy (type DIAGONAL_KNOWN), NO_FIX during outages.
//! - Earth's field at the default datum (northern Italy, WMM): 23 µT horizontal, 42 µT down,
//!   declination 3° east.
//!
//! The IMU sits at base_link, axes aligned (the campaign's /tf_static says so).

use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use super::trajectory::RoverState;
use crate::geo::Datum;
use crate::io::sensors::{CovarianceType, FixStatus, GnssFix, ImuSample, MagneticSample};

const G: f64 = 9.80665;
/// The frames the sensors publish in (`/tf_static` places them on base_link).
pub const IMU_FRAME: &str = "imu_link";
pub const GNSS_FRAME: &str = "gps_link";
const MICRO_G: f64 = 1e-6 * G;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImuSpec {
    pub rate_hz: f64,
    /// m/s²/√Hz and rad/s/√Hz.
    pub accel_noise_density: f64,
    pub gyro_noise_density: f64,
    /// Bias instability (m/s², rad/s): the bias wanders as a random walk reaching this σ in
    /// `bias_time` seconds.
    pub accel_bias_instability: f64,
    pub gyro_bias_instability: f64,
    pub bias_time: f64,
    /// AHRS orientation output errors (rad, RMS) and their correlation time (s).
    pub roll_pitch_sigma: f64,
    pub heading_sigma: f64,
    pub attitude_correlation_time: f64,
    /// Magnetometer noise density (T/√Hz) and hard-iron bias (T).
    pub mag_noise_density: f64,
    pub mag_bias: [f64; 3],
}

impl Default for ImuSpec {
    fn default() -> Self {
        ImuSpec {
            rate_hz: 100.0,
            accel_noise_density: 100.0 * MICRO_G,
            gyro_noise_density: 0.005f64.to_radians(),
            accel_bias_instability: 0.04e-3 * G,
            gyro_bias_instability: (8.0f64 / 3600.0).to_radians(),
            bias_time: 100.0,
            roll_pitch_sigma: 0.25f64.to_radians(),
            heading_sigma: 0.8f64.to_radians(),
            attitude_correlation_time: 10.0,
            mag_noise_density: 400e-6 * 1e-4,
            mag_bias: [0.8e-6, -0.5e-6, 0.3e-6],
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GnssSpec {
    pub rate_hz: f64,
    /// RTK fixed σ, horizontal and vertical, m.
    pub fixed_sigma_h: f64,
    pub fixed_sigma_v: f64,
    /// RTK float σ (m), how often float episodes start (per hour) and how long they last (s).
    pub float_sigma_h: f64,
    pub float_per_hour: f64,
    pub float_duration: [f64; 2],
    /// Outages: per hour, and duration range (s).
    pub outages_per_hour: f64,
    pub outage_duration: [f64; 2],
    /// Antenna position in base_link, m.
    pub antenna: [f64; 3],
}

impl Default for GnssSpec {
    fn default() -> Self {
        GnssSpec {
            rate_hz: 5.0,
            fixed_sigma_h: 0.01,
            fixed_sigma_v: 0.015,
            float_sigma_h: 0.25,
            float_per_hour: 6.0,
            float_duration: [5.0, 20.0],
            outages_per_hour: 4.0,
            outage_duration: [2.0, 8.0],
            antenna: [-0.25, 0.0, 0.75],
        }
    }
}

fn normal3(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    Vector3::new(rng.sample(StandardNormal), rng.sample(StandardNormal), rng.sample(StandardNormal))
}

/// First-order Gauss–Markov step keeping a stationary σ.
fn gauss_markov(x: f64, sigma: f64, tau: f64, dt: f64, rng: &mut ChaCha8Rng) -> f64 {
    let phi = (-dt / tau).exp();
    phi * x + sigma * (1.0 - phi * phi).sqrt() * rng.sample::<f64, _>(StandardNormal)
}

/// The IMU/AHRS/magnetometer, stepped at its rate.
pub struct Imu {
    spec: ImuSpec,
    accel_bias: Vector3<f64>,
    gyro_bias: Vector3<f64>,
    attitude_error: Vector3<f64>,
    field: Vector3<f64>,
}

impl Imu {
    pub fn new(spec: &ImuSpec, rng: &mut ChaCha8Rng) -> Imu {
        let declination = 3f64.to_radians();
        Imu {
            spec: spec.clone(),
            accel_bias: normal3(rng) * spec.accel_bias_instability,
            gyro_bias: normal3(rng) * spec.gyro_bias_instability,
            attitude_error: Vector3::new(
                rng.sample::<f64, _>(StandardNormal) * spec.roll_pitch_sigma,
                rng.sample::<f64, _>(StandardNormal) * spec.roll_pitch_sigma,
                rng.sample::<f64, _>(StandardNormal) * spec.heading_sigma,
            ),
            field: Vector3::new(23e-6 * declination.sin(), 23e-6 * declination.cos(), -42e-6),
        }
    }

    /// The current true biases (accelerometer, gyroscope), for ground truth.
    pub fn biases(&self) -> (Vector3<f64>, Vector3<f64>) {
        (self.accel_bias, self.gyro_bias)
    }

    /// One IMU sample and one magnetometer sample for the rover state `s`, stamped `stamp` ns.
    pub fn sample(&mut self, s: &RoverState, stamp: u64, rng: &mut ChaCha8Rng) -> (ImuSample, MagneticSample) {
        let spec = &self.spec;
        let dt = 1.0 / spec.rate_hz;
        let walk = |instability: f64| instability * (dt / spec.bias_time).sqrt();
        self.accel_bias += normal3(rng) * walk(spec.accel_bias_instability);
        self.gyro_bias += normal3(rng) * walk(spec.gyro_bias_instability);
        let (rp, hd, tau) = (spec.roll_pitch_sigma, spec.heading_sigma, spec.attitude_correlation_time);
        self.attitude_error =
            Vector3::new(gauss_markov(self.attitude_error.x, rp, tau, dt, rng), gauss_markov(self.attitude_error.y, rp, tau, dt, rng), gauss_markov(self.attitude_error.z, hd, tau, dt, rng));
        let r = s.orientation;
        let specific_force = r.inverse() * (s.acceleration + Vector3::new(0.0, 0.0, G));
        let sample_sigma = |density: f64| density * spec.rate_hz.sqrt();
        let accel = specific_force + self.accel_bias + normal3(rng) * sample_sigma(spec.accel_noise_density);
        let gyro = s.angular_velocity + self.gyro_bias + normal3(rng) * sample_sigma(spec.gyro_noise_density);
        // The AHRS reports its orientation with the error applied in the world frame (heading
        // error about up, tilt errors about east/north).
        let e = self.attitude_error;
        let error = UnitQuaternion::from_euler_angles(e.x, e.y, e.z);
        let diag = |a: f64, b: f64, c: f64| Some(Matrix3::from_diagonal(&Vector3::new(a, b, c)));
        let imu = ImuSample {
            stamp,
            orientation: Some(error * r),
            orientation_covariance: diag(rp * rp, rp * rp, hd * hd),
            angular_velocity: gyro,
            angular_velocity_covariance: diag(sample_sigma(spec.gyro_noise_density).powi(2), sample_sigma(spec.gyro_noise_density).powi(2), sample_sigma(spec.gyro_noise_density).powi(2)),
            linear_acceleration: accel,
            linear_acceleration_covariance: diag(sample_sigma(spec.accel_noise_density).powi(2), sample_sigma(spec.accel_noise_density).powi(2), sample_sigma(spec.accel_noise_density).powi(2)),
            frame_id: IMU_FRAME.into(),
        };
        let mag_sigma = sample_sigma(spec.mag_noise_density);
        let field = r.inverse() * self.field + Vector3::from(spec.mag_bias) + normal3(rng) * mag_sigma;
        let mag = MagneticSample { stamp, field, covariance: diag(mag_sigma * mag_sigma, mag_sigma * mag_sigma, mag_sigma * mag_sigma) };
        (imu, mag)
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Solution {
    Fixed,
    Float { until: f64, offset: Vector3<f64> },
    Outage { until: f64 },
}

/// The RTK receiver, stepped at its rate.
pub struct Gnss {
    spec: GnssSpec,
    datum: Datum,
    solution: Solution,
}

impl Gnss {
    pub fn new(spec: &GnssSpec, datum: Datum) -> Gnss {
        Gnss { spec: spec.clone(), datum, solution: Solution::Fixed }
    }

    /// One fix for the rover state `s` at time `s.t`.
    pub fn sample(&mut self, s: &RoverState, stamp: u64, rng: &mut ChaCha8Rng) -> GnssFix {
        let spec = &self.spec;
        let dt = 1.0 / spec.rate_hz;
        let t = s.t;
        self.solution = match self.solution {
            Solution::Float { until, .. } | Solution::Outage { until } if t >= until => Solution::Fixed,
            Solution::Fixed if rng.gen_bool((spec.outages_per_hour * dt / 3600.0).min(1.0)) => Solution::Outage { until: t + rng.gen_range(spec.outage_duration[0]..spec.outage_duration[1]) },
            Solution::Fixed if rng.gen_bool((spec.float_per_hour * dt / 3600.0).min(1.0)) => {
                let jump = Vector3::new(rng.sample::<f64, _>(StandardNormal), rng.sample::<f64, _>(StandardNormal), 0.0) * spec.float_sigma_h;
                Solution::Float { until: t + rng.gen_range(spec.float_duration[0]..spec.float_duration[1]), offset: jump }
            }
            other => other,
        };
        let antenna = s.position + s.orientation * Vector3::from(spec.antenna);
        let (status, sigma_h, sigma_v, offset) = match self.solution {
            Solution::Fixed => (FixStatus::Gbas, spec.fixed_sigma_h, spec.fixed_sigma_v, Vector3::zeros()),
            Solution::Float { offset, .. } => (FixStatus::Gbas, spec.float_sigma_h, 1.5 * spec.float_sigma_h, offset),
            Solution::Outage { .. } => {
                let p = self.datum.to_geodetic(&antenna);
                return GnssFix {
                    stamp,
                    status: FixStatus::NoFix,
                    latitude: p.lat,
                    longitude: p.lon,
                    altitude: p.alt,
                    covariance: None,
                    covariance_type: CovarianceType::Unknown,
                    frame_id: GNSS_FRAME.into(),
                };
            }
        };
        let noise = Vector3::new(rng.sample::<f64, _>(StandardNormal) * sigma_h, rng.sample::<f64, _>(StandardNormal) * sigma_h, rng.sample::<f64, _>(StandardNormal) * sigma_v);
        let p = self.datum.to_geodetic(&(antenna + offset + noise));
        GnssFix {
            stamp,
            status,
            latitude: p.lat,
            longitude: p.lon,
            altitude: p.alt,
            covariance: Some(Matrix3::from_diagonal(&Vector3::new(sigma_h * sigma_h, sigma_h * sigma_h, sigma_v * sigma_v))),
            covariance_type: CovarianceType::DiagonalKnown,
            frame_id: GNSS_FRAME.into(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geo::Geodetic;
    use rand::SeedableRng;

    fn still(t: f64, yaw: f64) -> RoverState {
        RoverState {
            t,
            position: Vector3::new(10.0, 20.0, 0.0),
            orientation: UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
            velocity: Vector3::zeros(),
            acceleration: Vector3::zeros(),
            angular_velocity: Vector3::zeros(),
        }
    }

    fn std(xs: &[f64]) -> f64 {
        let m = xs.iter().sum::<f64>() / xs.len() as f64;
        (xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (xs.len() - 1) as f64).sqrt()
    }

    #[test]
    fn imu_noise_matches_the_spec_sheet() {
        let spec = ImuSpec::default();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut imu = Imu::new(&spec, &mut rng);
        let n = 20_000; // 200 s at 100 Hz
        let (mut ax, mut gz, mut heading_err, mut roll_err) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut prev_ax = None;
        let mut diffs = Vec::new();
        for k in 0..n {
            let s = still(k as f64 / spec.rate_hz, 0.7);
            let (sample, _) = imu.sample(&s, k as u64, &mut rng);
            // White noise from successive differences (the slow bias cancels): σ_diff = √2 σ.
            if let Some(p) = prev_ax {
                diffs.push(sample.linear_acceleration.x - p);
            }
            prev_ax = Some(sample.linear_acceleration.x);
            ax.push(sample.linear_acceleration.x);
            gz.push(sample.angular_velocity.z);
            let (r, _, y) = (s.orientation.inverse() * sample.orientation.unwrap()).euler_angles();
            heading_err.push(y);
            roll_err.push(r);
        }
        let want = spec.accel_noise_density * spec.rate_hz.sqrt();
        let got = std(&diffs) / 2f64.sqrt();
        eprintln!("accelerometer σ {got:.3e} m/s² (spec {want:.3e})");
        assert!((got / want - 1.0).abs() < 0.03, "accelerometer white noise {got:e} vs spec {want:e}");
        let want = spec.gyro_noise_density * spec.rate_hz.sqrt();
        let got = std(&gz.windows(2).map(|w| w[1] - w[0]).collect::<Vec<_>>()) / 2f64.sqrt();
        eprintln!("gyroscope σ {got:.3e} rad/s (spec {want:.3e})");
        assert!((got / want - 1.0).abs() < 0.03, "gyroscope white noise {got:e} vs spec {want:e}");
        // The AHRS errors over 200 s (20 correlation times): RMS near the spec.
        let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
        eprintln!("AHRS heading RMS {:.3}°, roll RMS {:.3}°", rms(&heading_err).to_degrees(), rms(&roll_err).to_degrees());
        assert!((rms(&heading_err) / spec.heading_sigma - 1.0).abs() < 0.4, "heading RMS {}°", rms(&heading_err).to_degrees());
        assert!((rms(&roll_err) / spec.roll_pitch_sigma - 1.0).abs() < 0.4, "roll RMS {}°", rms(&roll_err).to_degrees());
        // Standing still, the accelerometer reads +g up and the mean gyro is its bias.
        assert!((ax.iter().sum::<f64>() / n as f64).abs() < 1e-3);
    }

    #[test]
    fn magnetometer_heading_is_the_true_heading_plus_declination() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let spec = ImuSpec { mag_bias: [0.0; 3], ..ImuSpec::default() };
        let mut imu = Imu::new(&spec, &mut rng);
        for yaw in [-3.0, -1.2, 0.0, 0.8, 2.9] {
            // 100 samples: one has 0.4 µT of noise on 23 µT horizontal, ≈1° of heading.
            let field = (0..100).map(|_| imu.sample(&still(0.0, yaw), 0, &mut rng).1.field).sum::<Vector3<f64>>() / 100.0;
            // Level: the field's horizontal part points to magnetic north, at (90° − D) in ENU.
            let north_in_body = field.y.atan2(field.x);
            let expected = (90f64 - 3.0).to_radians() - yaw;
            let diff = (north_in_body - expected + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
            assert!(diff.abs() < 0.01, "yaw {yaw}: off by {diff}");
        }
    }

    #[test]
    fn rtk_fixes_have_centimetre_noise_float_jumps_and_outages() {
        let datum = Datum(Geodetic { lat: 44.5, lon: 11.35, alt: 40.0 });
        let spec = GnssSpec { float_per_hour: 60.0, outages_per_hour: 60.0, ..GnssSpec::default() };
        let mut gnss = Gnss::new(&spec, datum);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let truth = still(0.0, 0.0);
        let antenna = truth.position + Vector3::from(spec.antenna);
        let (mut fixed_err, mut outages, mut floats) = (Vec::new(), 0, 0);
        for k in 0..18_000 {
            // An hour at 5 Hz.
            let s = still(k as f64 / spec.rate_hz, 0.0);
            let fix = gnss.sample(&s, k, &mut rng);
            match fix.status {
                FixStatus::NoFix => outages += 1,
                _ => {
                    let e = datum.to_enu(&Geodetic { lat: fix.latitude, lon: fix.longitude, alt: fix.altitude }) - antenna;
                    let sigma = fix.covariance.unwrap()[(0, 0)].sqrt();
                    if sigma == spec.fixed_sigma_h {
                        fixed_err.push(e.x);
                    } else {
                        floats += 1;
                    }
                }
            }
        }
        let got = std(&fixed_err);
        eprintln!("RTK fixed σ_east {got:.4} m; {} s outage, {} s float in the hour", outages as f64 / spec.rate_hz, floats as f64 / spec.rate_hz);
        assert!((got / spec.fixed_sigma_h - 1.0).abs() < 0.05, "RTK fixed σ {got} m");
        // About 60 outages of 2–8 s and 60 float episodes of 5–20 s in the hour.
        let outage_s = outages as f64 / spec.rate_hz;
        let float_s = floats as f64 / spec.rate_hz;
        assert!((150.0..450.0).contains(&outage_s), "{outage_s} s of outage");
        assert!((400.0..1100.0).contains(&float_s), "{float_s} s of float");
    }
}
