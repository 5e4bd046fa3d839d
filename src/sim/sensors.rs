//! Sensor models for the simulated rover, with noise from the public spec sheets:
//!
//! - AHRS/IMU: LORD MicroStrain 3DM-GX5-25 datasheet — accelerometer noise density 100 µg/√Hz,
//!   bias instability 0.04 mg; gyroscope noise density 0.005 °/s/√Hz, bias instability 8 °/h;
//!   attitude ±0.25° RMS roll/pitch, ±0.8° RMS heading; magnetometer noise 400 µGauss/√Hz.
//! - RTK-GPS: a typical dual-frequency RTK receiver (e.g. u-blox ZED-F9P datasheet: RTK fixed
//!   0.01 m + 1 ppm horizontal, ≈1.5 × that vertical; float solutions at decimetres), published
//!   like `nmea_navsat_driver` does: GBAS status for RTK fixed and float, covariance from the
//!   receiver's accuracy (type DIAGONAL_KNOWN), NO_FIX during outages.
//! - Single-point GNSS (`receiver = "single"`: no base station, no corrections): the same
//!   receiver's standalone solution, 1.5 m CEP (ZED-F9P datasheet), so σ ≈ 1.3 m per horizontal
//!   axis. Its error (ionosphere, troposphere, multipath) is time-correlated: measured
//!   autocorrelations of stationary receivers bend at about a minute (D. L. Wilson, "GPS
//!   correlation of errors"), and an Ornstein–Uhlenbeck process fits them better than white
//!   noise (Sensors 2020, 20(21), 6050); here a first-order Gauss–Markov process of τ = 60 s,
//!   and a little white code noise. Published with status FIX, as nmea_navsat_driver does for
//!   GGA quality 1 (its default accuracy 4 m × HDOP).
//! - Wheel odometry: a skid-steer base controller (ROS 2 diff_drive_controller) at 50 Hz: the
//!   speed along base_link's x from the encoders, 1 cm/s of noise per message, and the yaw rate
//!   from the wheels' speed difference over the nominal track; published with the controller's
//!   fixed placeholder covariances.
//! - Earth's field at the default datum (northern Italy, WMM): 23 µT horizontal, 42 µT down,
//!   declination 3° east.
//!
//! The IMU reports, stamped at an interval's end, the mean rate and specific force over the
//! interval since its last sample (a MEMS unit's decimation filter, or a rate-integrating
//! unit's delta angle and velocity over dt): the sample lags the instant at its stamp by about
//! half an interval, as KITTI's real unit does, and as a preintegration that holds each sample
//! over the interval before its stamp assumes.
//!
//! The IMU sits at base_link, nominally with its axes aligned (the campaign's /tf_static says
//! so); its true mounting rotation, the field disturbances its AHRS heading follows and the GNSS
//! errors beyond white noise come from the campaign's `[errors]` (`super::errors`).

use nalgebra::{Matrix3, UnitQuaternion, Vector2, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use super::errors::{self, CovarianceReport, GnssErrors, HeadingErrors};
use super::trajectory::RoverState;
use crate::geo::Datum;
use crate::io::sensors::{
    CovarianceType, FixStatus, GnssFix, ImuSample, MagneticSample, WheelSample,
};

const G: f64 = 9.80665;
/// The frames the sensors publish in (`/tf_static` places them on base_link).
pub const IMU_FRAME: &str = "imu_link";
pub const GNSS_FRAME: &str = "gps_link";
/// The base controller's odometry frame and the frame its twist is in.
pub const ODOMETRY_FRAME: &str = "odom";
pub const BASE_FRAME: &str = "base_link";
const MICRO_G: f64 = 1e-6 * G;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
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

/// The GNSS receiver the rover carries.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Receiver {
    /// Dual-frequency RTK against a base station: centimetres, float episodes and outages.
    #[default]
    Rtk,
    /// Single-point positioning, no corrections: an error of a metre or so that wanders over
    /// minutes.
    Single,
    /// None: the recording has no fixes.
    Off,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GnssSpec {
    pub receiver: Receiver,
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
    /// Single-point solutions: σ of the correlated error per horizontal axis (m; 1.5 ×
    /// vertically), its correlation time (s), and σ of the white code noise on top (m).
    pub single_sigma_h: f64,
    pub single_correlation_s: f64,
    pub single_noise_h: f64,
    /// Antenna position in base_link, m.
    pub antenna: [f64; 3],
}

impl Default for GnssSpec {
    fn default() -> Self {
        GnssSpec {
            receiver: Receiver::Rtk,
            rate_hz: 5.0,
            fixed_sigma_h: 0.01,
            fixed_sigma_v: 0.015,
            float_sigma_h: 0.25,
            float_per_hour: 6.0,
            float_duration: [5.0, 20.0],
            outages_per_hour: 4.0,
            outage_duration: [2.0, 8.0],
            single_sigma_h: 1.3,
            single_correlation_s: 60.0,
            single_noise_h: 0.1,
            antenna: [-0.25, 0.0, 0.75],
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WheelSpec {
    /// Messages per second; 0: the rover has no wheel odometry.
    pub rate_hz: f64,
    /// σ of each message's speed (encoder ticks over a controller period), m/s, and of its yaw
    /// rate, rad/s.
    pub speed_noise: f64,
    pub yaw_rate_noise: f64,
}

impl Default for WheelSpec {
    fn default() -> Self {
        WheelSpec {
            rate_hz: 50.0,
            speed_noise: 0.01,
            yaw_rate_noise: 0.01,
        }
    }
}

/// The wheel odometry of one campaign: its true scale and track factor (`errors::Drawn`), the
/// slip wandering over time, and the pose it integrates.
pub struct Wheels {
    spec: WheelSpec,
    scale: f64,
    track_factor: f64,
    slip_sigma: f64,
    slip_time: f64,
    slip: f64,
    pose: [f64; 3],
    last: Option<f64>,
}

impl Wheels {
    pub fn new(
        spec: &WheelSpec,
        errors: &errors::WheelErrors,
        scale: f64,
        track_factor: f64,
    ) -> Wheels {
        Wheels {
            spec: spec.clone(),
            scale,
            track_factor,
            slip_sigma: errors.slip,
            slip_time: errors.slip_correlation_s,
            slip: 0.0,
            pose: [0.0; 3],
            last: None,
        }
    }

    /// The controller's message for the rover state `s` (time `s.t`), stamped `stamp` ns. The
    /// wheels read the speed along base_link's x, a true metre as 1 / scale of them, more
    /// where they slip; the yaw rate over-reads turns by the track factor.
    pub fn sample(&mut self, s: &RoverState, stamp: u64, rng: &mut ChaCha8Rng) -> WheelSample {
        let dt = self.last.map_or(0.0, |t| s.t - t);
        self.last = Some(s.t);
        self.slip = gauss_markov(
            self.slip,
            self.slip_sigma,
            self.slip_time,
            dt.max(1e-9),
            rng,
        );
        let along = (s.orientation.inverse() * s.velocity).x;
        let forward = along / self.scale * (1.0 + self.slip)
            + self.spec.speed_noise * rng.sample::<f64, _>(StandardNormal);
        let yaw_rate = s.angular_velocity.z * self.track_factor
            + self.spec.yaw_rate_noise * rng.sample::<f64, _>(StandardNormal);
        // The controller integrates its own twist over its period.
        let [x, y, yaw] = self.pose;
        let heading = yaw + 0.5 * yaw_rate * dt;
        self.pose = [
            x + forward * heading.cos() * dt,
            y + forward * heading.sin() * dt,
            yaw + yaw_rate * dt,
        ];
        WheelSample {
            stamp,
            forward,
            lateral: 0.0,
            yaw_rate,
            position: [self.pose[0], self.pose[1]],
            yaw: self.pose[2],
            frame_id: ODOMETRY_FRAME.into(),
            child_frame_id: BASE_FRAME.into(),
        }
    }
}

fn normal3(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    Vector3::new(
        rng.sample(StandardNormal),
        rng.sample(StandardNormal),
        rng.sample(StandardNormal),
    )
}

/// First-order Gauss–Markov step keeping a stationary σ.
fn gauss_markov(x: f64, sigma: f64, tau: f64, dt: f64, rng: &mut ChaCha8Rng) -> f64 {
    crate::stats::gauss_markov(x, sigma, tau, dt, rng.sample(StandardNormal))
}

/// What bends the field the magnetometer and the AHRS heading see, drawn for one campaign.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FieldDisturbance {
    /// Hard iron left after calibration, T, in the IMU frame.
    pub hard_iron: [f64; 3],
    /// Soft iron: the field is multiplied by this in the IMU frame (rows).
    pub soft_iron: [[f64; 3]; 3],
    /// The motor current's field (T) at 1 m/s, or per 0.5 m/s², in the IMU frame.
    pub motor: [f64; 3],
    /// A post's field at 0.5 m, T.
    pub post: f64,
    pub ahrs_time_constant: f64,
}

impl FieldDisturbance {
    pub fn draw(spec: &HeadingErrors, seed: u64) -> FieldDisturbance {
        let mut rng = errors::stream(seed, "heading");
        let hard_iron = errors::normal3(&mut rng) * spec.hard_iron_ut * 1e-6;
        let soft_iron = Matrix3::identity()
            + Matrix3::from_fn(|_, _| errors::normal(&mut rng) * spec.soft_iron);
        let direction = errors::normal3(&mut rng);
        let motor =
            direction.try_normalize(1e-12).unwrap_or_else(Vector3::x) * spec.motor_ut * 1e-6;
        FieldDisturbance {
            hard_iron: hard_iron.into(),
            soft_iron: std::array::from_fn(|r| std::array::from_fn(|c| soft_iron[(r, c)])),
            motor: motor.into(),
            post: spec.post_ut * 1e-6,
            ahrs_time_constant: spec.ahrs_time_constant_s,
        }
    }

    fn is_none(&self) -> bool {
        *self
            == FieldDisturbance {
                hard_iron: [0.0; 3],
                soft_iron: Matrix3::identity().into(),
                motor: [0.0; 3],
                post: 0.0,
                ahrs_time_constant: self.ahrs_time_constant,
            }
    }
}

/// The rover over one IMU sample interval: its state at the interval's start, middle and end
/// (the sample's stamp).
pub struct SampleInterval {
    pub start: RoverState,
    pub middle: RoverState,
    pub end: RoverState,
}

impl SampleInterval {
    /// The interval of length `dt` that ends at `t`, through the rover's states; it starts no
    /// earlier than the recording.
    pub fn ending_at(t: f64, dt: f64, state: impl Fn(f64) -> RoverState) -> SampleInterval {
        let start = (t - dt).max(0.0);
        SampleInterval {
            start: state(start),
            middle: state(0.5 * (start + t)),
            end: state(t),
        }
    }

    /// The mean body rate over the interval, from the rotation between its ends (the
    /// instant's rate at an interval of no length).
    fn mean_angular_velocity(&self) -> Vector3<f64> {
        let span = self.end.t - self.start.t;
        if span > 0.0 {
            (self.start.orientation.inverse() * self.end.orientation).scaled_axis() / span
        } else {
            self.end.angular_velocity
        }
    }

    /// The mean of `f` over the interval, by Simpson's rule.
    fn mean<F: Fn(&RoverState) -> Vector3<f64>>(&self, f: F) -> Vector3<f64> {
        (f(&self.start) + 4.0 * f(&self.middle) + f(&self.end)) / 6.0
    }
}

/// The IMU/AHRS/magnetometer, stepped at its rate.
pub struct Imu {
    spec: ImuSpec,
    accel_bias: Vector3<f64>,
    gyro_bias: Vector3<f64>,
    attitude_error: Vector3<f64>,
    field: Vector3<f64>,
    /// base_link → IMU frame, the true mounting.
    mount: UnitQuaternion<f64>,
    disturbance: FieldDisturbance,
    /// Posts whose steel bends the field, ENU xy.
    posts: Vec<Vector2<f64>>,
    /// The AHRS heading's error from the disturbed field, as its filter follows it, rad.
    heading_lag: f64,
}

impl Imu {
    /// An ideal AHRS on base_link, axes aligned, in an undisturbed field.
    pub fn new(spec: &ImuSpec, rng: &mut ChaCha8Rng) -> Imu {
        let none =
            FieldDisturbance::draw(&errors::ErrorSpec::preset(errors::Preset::Ideal).heading, 0);
        Imu::mounted(spec, UnitQuaternion::identity(), none, Vec::new(), rng)
    }

    pub fn mounted(
        spec: &ImuSpec,
        mount: UnitQuaternion<f64>,
        disturbance: FieldDisturbance,
        posts: Vec<Vector2<f64>>,
        rng: &mut ChaCha8Rng,
    ) -> Imu {
        let declination = 3f64.to_radians();
        Imu {
            mount,
            disturbance,
            posts,
            heading_lag: 0.0,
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

    /// One IMU sample over `interval` and one magnetometer sample at its end, stamped `stamp`
    /// ns.
    pub fn sample(
        &mut self,
        interval: &SampleInterval,
        stamp: u64,
        rng: &mut ChaCha8Rng,
    ) -> (ImuSample, MagneticSample) {
        let s = &interval.end;
        let spec = &self.spec;
        let dt = 1.0 / spec.rate_hz;
        let walk = |instability: f64| instability * (dt / spec.bias_time).sqrt();
        self.accel_bias += normal3(rng) * walk(spec.accel_bias_instability);
        self.gyro_bias += normal3(rng) * walk(spec.gyro_bias_instability);
        let (rp, hd, tau) = (
            spec.roll_pitch_sigma,
            spec.heading_sigma,
            spec.attitude_correlation_time,
        );
        self.attitude_error = Vector3::new(
            gauss_markov(self.attitude_error.x, rp, tau, dt, rng),
            gauss_markov(self.attitude_error.y, rp, tau, dt, rng),
            gauss_markov(self.attitude_error.z, hd, tau, dt, rng),
        );
        // The IMU frame in ENU: the body's orientation times the true mounting.
        let mount = self.mount;
        let r = s.orientation * mount;
        let specific_force = interval.mean(|s| {
            (s.orientation * mount).inverse() * (s.acceleration + Vector3::new(0.0, 0.0, G))
        });
        let sample_sigma = |density: f64| density * spec.rate_hz.sqrt();
        let accel = specific_force
            + self.accel_bias
            + normal3(rng) * sample_sigma(spec.accel_noise_density);
        let gyro = mount.inverse() * interval.mean_angular_velocity()
            + self.gyro_bias
            + normal3(rng) * sample_sigma(spec.gyro_noise_density);
        // The field as the IMU's magnetometer feels it, disturbances included.
        let field = self.disturbed_field(s, &r);
        if !self.disturbance.is_none() {
            // The AHRS levels the disturbed field with its tilt and follows its heading error
            // with its filter's time constant: a biased, slowly varying error.
            let (seen, truth) = ((r * field).xy(), self.field.xy());
            let wrong = -(seen.y.atan2(seen.x) - truth.y.atan2(truth.x));
            let wrap = |a: f64| {
                (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
            };
            self.heading_lag += wrap(wrong - self.heading_lag)
                * (1.0 - (-dt / self.disturbance.ahrs_time_constant).exp());
        }
        // The AHRS reports its orientation with the error applied in the world frame (heading
        // error about up, tilt errors about east/north).
        let e = self.attitude_error;
        let error = UnitQuaternion::from_euler_angles(e.x, e.y, e.z + self.heading_lag);
        let diag = |a: f64, b: f64, c: f64| Some(Matrix3::from_diagonal(&Vector3::new(a, b, c)));
        let imu = ImuSample {
            stamp,
            orientation: Some(error * r),
            orientation_covariance: diag(rp * rp, rp * rp, hd * hd),
            angular_velocity: gyro,
            angular_velocity_covariance: diag(
                sample_sigma(spec.gyro_noise_density).powi(2),
                sample_sigma(spec.gyro_noise_density).powi(2),
                sample_sigma(spec.gyro_noise_density).powi(2),
            ),
            linear_acceleration: accel,
            linear_acceleration_covariance: diag(
                sample_sigma(spec.accel_noise_density).powi(2),
                sample_sigma(spec.accel_noise_density).powi(2),
                sample_sigma(spec.accel_noise_density).powi(2),
            ),
            frame_id: IMU_FRAME.into(),
        };
        let mag_sigma = sample_sigma(spec.mag_noise_density);
        let field = field + Vector3::from(spec.mag_bias) + normal3(rng) * mag_sigma;
        let mag = MagneticSample {
            stamp,
            field,
            covariance: diag(
                mag_sigma * mag_sigma,
                mag_sigma * mag_sigma,
                mag_sigma * mag_sigma,
            ),
        };
        (imu, mag)
    }
}

impl Imu {
    /// Earth's field in the IMU frame `r` (its orientation in ENU) with the campaign's
    /// disturbances: soft and hard iron, the motor current, nearby posts.
    fn disturbed_field(&self, s: &RoverState, r: &UnitQuaternion<f64>) -> Vector3<f64> {
        let d = &self.disturbance;
        let mut world = self.field;
        if d.post > 0.0 {
            for post in &self.posts {
                let away = s.position.xy() - post;
                let r = away.norm().max(0.3);
                if r < 4.0 {
                    let b = away / r * d.post * (0.5 / r).powi(3);
                    world += Vector3::new(b.x, b.y, 0.0);
                }
            }
        }
        let along = s.orientation.inverse() * s.acceleration;
        let load = s.velocity.xy().norm() + along.x.abs() / 0.5;
        Matrix3::from_row_slice(d.soft_iron.as_flattened()) * (r.inverse() * world)
            + Vector3::from(d.hard_iron)
            + Vector3::from(d.motor) * load
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Solution {
    Fixed,
    Float { until: f64, offset: Vector3<f64> },
    Outage { until: f64 },
}

/// nmea_navsat_driver's default accuracy per GGA quality (m): RTK fixed (4) and float (5); its
/// vertical σ is 2 × HDOP × twice that.
const NMEA_EPE_RTK_FIXED: f64 = 0.02;
const NMEA_EPE_RTK_FLOAT: f64 = 4.0;
/// …and for a GPS fix (quality 1), a single-point solution.
const NMEA_EPE_GPS: f64 = 4.0;

/// A wrong fix reported as fixed: when, and how far off (ENU, m).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct WrongFix {
    pub start_s: f64,
    pub end_s: f64,
    pub offset: [f64; 3],
}

/// The receiver's errors beyond white noise, for one campaign, each process on its own stream.
struct GnssProcess {
    errors: GnssErrors,
    /// The correlated error's σ here (canopy included).
    correlated_sigma: f64,
    correlated: Vector3<f64>,
    hdop: f64,
    wrong: Option<(f64, Vector3<f64>)>,
    wrong_fixes: Vec<WrongFix>,
    last_t: Option<f64>,
    rng: ChaCha8Rng,
}

/// The RTK receiver, stepped at its rate.
pub struct Gnss {
    spec: GnssSpec,
    datum: Datum,
    solution: Solution,
    /// The true antenna position in base_link.
    antenna: Vector3<f64>,
    /// The base station's datum minus the survey's, ENU m.
    datum_offset: Vector3<f64>,
    float_rate_factor: f64,
    process: GnssProcess,
}

impl Gnss {
    /// An ideal receiver: white noise, the true σ reported, the antenna where the spec puts it.
    pub fn new(spec: &GnssSpec, datum: Datum) -> Gnss {
        Gnss::with_errors(
            spec,
            datum,
            Vector3::from(spec.antenna),
            &errors::ErrorSpec::preset(errors::Preset::Ideal).gnss,
            false,
            0,
        )
    }

    /// A receiver with the campaign's `[errors.gnss]`, its antenna truly at `antenna`;
    /// `canopy` when the season is in leaf.
    pub fn with_errors(
        spec: &GnssSpec,
        datum: Datum,
        antenna: Vector3<f64>,
        errors: &GnssErrors,
        canopy: bool,
        seed: u64,
    ) -> Gnss {
        let mut rng = errors::stream(seed, "gnss");
        let mut datum_offset = Vector3::new(
            errors::normal(&mut rng) * errors.datum_offset_m,
            errors::normal(&mut rng) * errors.datum_offset_m,
            errors::normal(&mut rng) * errors.datum_offset_up_m,
        );
        let factor = if canopy { errors.canopy_factor } else { 1.0 };
        let mut errors = errors.clone();
        let mut correlated_sigma = errors.correlated_m * factor;
        if spec.receiver == Receiver::Single {
            // No base station: no datum of its own, no ambiguities to fix wrongly; the
            // correlated error is the standalone solution's own, worse under canopy too.
            datum_offset = Vector3::zeros();
            errors.wrong_fixes_per_hour = 0.0;
            errors.correlation_s = spec.single_correlation_s;
            correlated_sigma = spec.single_sigma_h * factor;
        }
        let process = GnssProcess {
            errors,
            correlated_sigma,
            correlated: Vector3::zeros(),
            hdop: 0.8,
            wrong: None,
            wrong_fixes: Vec::new(),
            last_t: None,
            rng,
        };
        Gnss {
            spec: spec.clone(),
            datum,
            solution: Solution::Fixed,
            antenna,
            datum_offset,
            float_rate_factor: factor,
            process,
        }
    }

    pub fn datum_offset(&self) -> Vector3<f64> {
        self.datum_offset
    }

    /// The wrong fixes made so far.
    pub fn wrong_fixes(&self) -> &[WrongFix] {
        &self.process.wrong_fixes
    }

    /// One fix for the rover state `s` at time `s.t`.
    pub fn sample(&mut self, s: &RoverState, stamp: u64, rng: &mut ChaCha8Rng) -> GnssFix {
        let spec = &self.spec;
        let dt = 1.0 / spec.rate_hz;
        let t = s.t;
        self.solution = match self.solution {
            Solution::Float { until, .. } | Solution::Outage { until } if t >= until => {
                Solution::Fixed
            }
            Solution::Fixed if rng.gen_bool((spec.outages_per_hour * dt / 3600.0).min(1.0)) => {
                Solution::Outage {
                    until: t + rng.gen_range(spec.outage_duration[0]..spec.outage_duration[1]),
                }
            }
            Solution::Fixed
                if spec.receiver == Receiver::Rtk
                    && rng.gen_bool(
                        (spec.float_per_hour * self.float_rate_factor * dt / 3600.0).min(1.0),
                    ) =>
            {
                let jump = Vector3::new(
                    rng.sample::<f64, _>(StandardNormal),
                    rng.sample::<f64, _>(StandardNormal),
                    0.0,
                ) * spec.float_sigma_h;
                Solution::Float {
                    until: t + rng.gen_range(spec.float_duration[0]..spec.float_duration[1]),
                    offset: jump,
                }
            }
            other => other,
        };
        let (correlated, wrong, hdop) = self
            .process
            .step(t, matches!(self.solution, Solution::Fixed));
        let antenna = s.position + s.orientation * self.antenna + self.datum_offset;
        let (status, sigma_h, sigma_v, offset, epe) = match self.solution {
            Solution::Fixed if spec.receiver == Receiver::Single => (
                FixStatus::Fix,
                spec.single_noise_h,
                1.5 * spec.single_noise_h,
                correlated,
                NMEA_EPE_GPS,
            ),
            Solution::Fixed => (
                FixStatus::Gbas,
                spec.fixed_sigma_h,
                spec.fixed_sigma_v,
                correlated + wrong.unwrap_or_default(),
                NMEA_EPE_RTK_FIXED,
            ),
            Solution::Float { offset, .. } => (
                FixStatus::Gbas,
                spec.float_sigma_h,
                1.5 * spec.float_sigma_h,
                offset,
                NMEA_EPE_RTK_FLOAT,
            ),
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
        let noise = Vector3::new(
            rng.sample::<f64, _>(StandardNormal) * sigma_h,
            rng.sample::<f64, _>(StandardNormal) * sigma_h,
            rng.sample::<f64, _>(StandardNormal) * sigma_v,
        );
        let p = self.datum.to_geodetic(&(antenna + offset + noise));
        // A single-point fix's true σ is mostly its correlated error's.
        let (true_h, true_v) = match spec.receiver {
            Receiver::Single => {
                let c = self.process.correlated_sigma;
                (sigma_h.hypot(c), sigma_v.hypot(1.5 * c))
            }
            Receiver::Rtk | Receiver::Off => (sigma_h, sigma_v),
        };
        let (covariance, covariance_type) = match self.process.errors.covariance {
            CovarianceReport::True => (
                Vector3::new(true_h * true_h, true_h * true_h, true_v * true_v),
                CovarianceType::DiagonalKnown,
            ),
            CovarianceReport::Hdop => {
                let (h, v) = (hdop * epe, 2.0 * hdop * 2.0 * epe);
                (
                    Vector3::new(h * h, h * h, v * v),
                    CovarianceType::Approximated,
                )
            }
        };
        GnssFix {
            stamp,
            status,
            latitude: p.lat,
            longitude: p.lon,
            altitude: p.alt,
            covariance: Some(Matrix3::from_diagonal(&covariance)),
            covariance_type,
            frame_id: GNSS_FRAME.into(),
        }
    }
}

impl GnssProcess {
    /// Steps to time `t`: the correlated error, a wrong fix if one is on (only while the
    /// receiver reports fixed), and the HDOP.
    fn step(&mut self, t: f64, fixed: bool) -> (Vector3<f64>, Option<Vector3<f64>>, f64) {
        let e = &self.errors;
        let dt = self.last_t.map_or(0.0, |last| t - last);
        self.last_t = Some(t);
        let rng = &mut self.rng;
        let sigma = Vector3::new(
            self.correlated_sigma,
            self.correlated_sigma,
            1.5 * self.correlated_sigma,
        );
        if sigma.x > 0.0 {
            self.correlated = if dt == 0.0 {
                errors::normal3(rng).component_mul(&sigma)
            } else {
                Vector3::from_fn(|i, _| {
                    gauss_markov(self.correlated[i], sigma[i], e.correlation_s, dt, rng)
                })
            };
        }
        // HDOP wanders about 0.8 over minutes.
        self.hdop = 0.8 + gauss_markov(self.hdop - 0.8, 0.12, 300.0, dt.max(1e-3), rng);
        self.hdop = self.hdop.max(0.5);
        if let Some((until, _)) = self.wrong {
            if t >= until || !fixed {
                if let Some(w) = self.wrong_fixes.last_mut() {
                    w.end_s = w.end_s.min(t);
                }
                self.wrong = None;
            }
        } else if fixed
            && e.wrong_fixes_per_hour > 0.0
            && rng.gen_bool((e.wrong_fixes_per_hour * dt / 3600.0).clamp(0.0, 1.0))
        {
            let offset =
                Vector3::new(errors::normal(rng), errors::normal(rng), 0.0) * e.wrong_fix_m;
            let until = t + errors::uniform(rng, e.wrong_fix_s);
            self.wrong = Some((until, offset));
            self.wrong_fixes.push(WrongFix {
                start_s: t,
                end_s: until,
                offset: offset.into(),
            });
        }
        (self.correlated, self.wrong.map(|(_, o)| o), self.hdop)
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

    /// An interval of no length at `s`: the sample of the instant.
    fn held(s: &RoverState) -> SampleInterval {
        SampleInterval {
            start: s.clone(),
            middle: s.clone(),
            end: s.clone(),
        }
    }

    #[test]
    fn an_imu_sample_is_the_mean_over_the_interval_before_its_stamp() {
        // Turning up to speed at a constant 0.5 rad/s² while speeding up forward with a jerk
        // of 2 m/s³: ψ = α t²/2, ω = α t, a = j t. Over [t − dt, t] the means are α (t − dt/2)
        // and j (t − dt/2), half an interval behind the instant at the stamp.
        let (alpha, jerk) = (0.5, 2.0);
        let state = |t: f64| RoverState {
            t,
            position: Vector3::zeros(),
            orientation: UnitQuaternion::from_euler_angles(0.0, 0.0, 0.5 * alpha * t * t),
            velocity: Vector3::zeros(),
            acceleration: UnitQuaternion::from_euler_angles(0.0, 0.0, 0.5 * alpha * t * t)
                * Vector3::new(jerk * t, 0.0, 0.0),
            angular_velocity: Vector3::new(0.0, 0.0, alpha * t),
        };
        let spec = ImuSpec {
            accel_noise_density: 0.0,
            gyro_noise_density: 0.0,
            accel_bias_instability: 0.0,
            gyro_bias_instability: 0.0,
            ..ImuSpec::default()
        };
        let mut imu = Imu::new(&spec, &mut ChaCha8Rng::seed_from_u64(3));
        let (t, dt) = (2.0, 0.01);
        let (sample, _) = imu.sample(
            &SampleInterval::ending_at(t, dt, state),
            0,
            &mut ChaCha8Rng::seed_from_u64(4),
        );
        let (w, a) = (sample.angular_velocity, sample.linear_acceleration);
        assert!((w.z - alpha * (t - dt / 2.0)).abs() < 1e-9, "ω {w}");
        assert!(w.xy().norm() < 1e-12, "ω {w}");
        assert!((a.x - jerk * (t - dt / 2.0)).abs() < 1e-6, "a {a}");
        assert!((a.z - G).abs() < 1e-12 && a.y.abs() < 1e-6, "a {a}");
        // The first sample has no interval before the recording: the instant's.
        let (first, _) = imu.sample(
            &SampleInterval::ending_at(0.0, dt, state),
            0,
            &mut ChaCha8Rng::seed_from_u64(4),
        );
        assert_eq!(first.angular_velocity, Vector3::zeros());
    }

    fn test_datum() -> Datum {
        Datum(Geodetic {
            lat: 44.5,
            lon: 11.35,
            alt: 40.0,
        })
    }

    /// Where a fix puts the antenna, in the ENU frame of `datum`.
    fn enu_of(fix: &GnssFix, datum: &Datum) -> Vector3<f64> {
        datum.to_enu(&Geodetic {
            lat: fix.latitude,
            lon: fix.longitude,
            alt: fix.altitude,
        })
    }

    fn std(xs: &[f64]) -> f64 {
        let m = xs.iter().sum::<f64>() / xs.len() as f64;
        (xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (xs.len() - 1) as f64).sqrt()
    }

    #[test]
    fn the_wheels_report_distance_off_by_their_scale_and_turns_by_their_track() {
        // 200 s north-east at 1 m/s, turning at 0.1 rad/s, on wheels 3 % large whose odometry
        // over-reads turns 1.5-fold, slipping by 2 %: the distance they report is the true
        // 200 m over 1.03, within the slip's wander; the yaw they integrate 1.5 × the true 20 rad.
        let errors = errors::WheelErrors {
            scale: 0.0,
            slip: 0.02,
            slip_correlation_s: 3.0,
            track_factor: [1.5, 1.5],
        };
        let mut wheels = Wheels::new(&WheelSpec::default(), &errors, 1.03, 1.5);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (mut distance, mut last) = (0.0, None);
        let mut sample = None;
        for i in 0..=10_000 {
            let t = i as f64 * 0.02;
            let mut s = still(t, std::f64::consts::FRAC_PI_4 + 0.1 * t);
            s.velocity = s.orientation * Vector3::x();
            s.angular_velocity = Vector3::new(0.0, 0.0, 0.1);
            let w = wheels.sample(&s, i as u64 * 20_000_000, &mut rng);
            if let Some(l) = last {
                distance += w.forward * (t - l);
            }
            last = Some(t);
            sample = Some(w);
        }
        let w = sample.unwrap();
        // The slip's mean over 200 s of a 3 s correlation: σ ≈ 0.02 √(2 · 3 / 200) ≈ 0.35 %.
        assert!(
            (distance * 1.03 / 200.0 - 1.0).abs() < 0.012,
            "{distance} m"
        );
        assert!((w.yaw - 30.0).abs() < 0.1, "yaw {}", w.yaw);
        assert_eq!((w.lateral, w.child_frame_id.as_str()), (0.0, BASE_FRAME));
    }

    #[test]
    fn imu_noise_matches_the_spec_sheet() {
        let spec = ImuSpec::default();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut imu = Imu::new(&spec, &mut rng);
        let n = 20_000; // 200 s at 100 Hz
        let (mut ax, mut gz, mut heading_err, mut roll_err) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut prev_ax = None;
        let mut diffs = Vec::new();
        for k in 0..n {
            let s = still(k as f64 / spec.rate_hz, 0.7);
            let (sample, _) = imu.sample(&held(&s), k as u64, &mut rng);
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
        assert!(
            (got / want - 1.0).abs() < 0.03,
            "accelerometer white noise {got:e} vs spec {want:e}"
        );
        let want = spec.gyro_noise_density * spec.rate_hz.sqrt();
        let got = std(&gz.windows(2).map(|w| w[1] - w[0]).collect::<Vec<_>>()) / 2f64.sqrt();
        eprintln!("gyroscope σ {got:.3e} rad/s (spec {want:.3e})");
        assert!(
            (got / want - 1.0).abs() < 0.03,
            "gyroscope white noise {got:e} vs spec {want:e}"
        );
        // The AHRS errors over 200 s (20 correlation times): RMS near the spec.
        let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
        eprintln!(
            "AHRS heading RMS {:.3}°, roll RMS {:.3}°",
            rms(&heading_err).to_degrees(),
            rms(&roll_err).to_degrees()
        );
        assert!(
            (rms(&heading_err) / spec.heading_sigma - 1.0).abs() < 0.4,
            "heading RMS {}°",
            rms(&heading_err).to_degrees()
        );
        assert!(
            (rms(&roll_err) / spec.roll_pitch_sigma - 1.0).abs() < 0.4,
            "roll RMS {}°",
            rms(&roll_err).to_degrees()
        );
        // Standing still, the accelerometer reads +g up and the mean gyro is its bias.
        assert!((ax.iter().sum::<f64>() / n as f64).abs() < 1e-3);
    }

    #[test]
    fn magnetometer_heading_is_the_true_heading_plus_declination() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let spec = ImuSpec {
            mag_bias: [0.0; 3],
            ..ImuSpec::default()
        };
        let mut imu = Imu::new(&spec, &mut rng);
        for yaw in [-3.0, -1.2, 0.0, 0.8, 2.9] {
            // 100 samples: one has 0.4 µT of noise on 23 µT horizontal, ≈1° of heading.
            let field = (0..100)
                .map(|_| imu.sample(&held(&still(0.0, yaw)), 0, &mut rng).1.field)
                .sum::<Vector3<f64>>()
                / 100.0;
            // Level: the field's horizontal part points to magnetic north, at (90° − D) in ENU.
            let north_in_body = field.y.atan2(field.x);
            let expected = (90f64 - 3.0).to_radians() - yaw;
            let diff = (north_in_body - expected + std::f64::consts::PI)
                .rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
            assert!(diff.abs() < 0.01, "yaw {yaw}: off by {diff}");
        }
    }

    #[test]
    fn rtk_fixes_have_centimetre_noise_float_jumps_and_outages() {
        let datum = test_datum();
        let spec = GnssSpec {
            float_per_hour: 60.0,
            outages_per_hour: 60.0,
            ..GnssSpec::default()
        };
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
                    let e = enu_of(&fix, &datum) - antenna;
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
        eprintln!(
            "RTK fixed σ_east {got:.4} m; {} s outage, {} s float in the hour",
            outages as f64 / spec.rate_hz,
            floats as f64 / spec.rate_hz
        );
        assert!(
            (got / spec.fixed_sigma_h - 1.0).abs() < 0.05,
            "RTK fixed σ {got} m"
        );
        // About 60 outages of 2–8 s and 60 float episodes of 5–20 s in the hour.
        let outage_s = outages as f64 / spec.rate_hz;
        let float_s = floats as f64 / spec.rate_hz;
        assert!((150.0..450.0).contains(&outage_s), "{outage_s} s of outage");
        assert!((400.0..1100.0).contains(&float_s), "{float_s} s of float");
    }

    #[test]
    fn single_point_fixes_wander_by_a_metre_over_minutes_and_say_so() {
        let datum = test_datum();
        let spec = GnssSpec {
            receiver: Receiver::Single,
            outages_per_hour: 0.0,
            ..GnssSpec::default()
        };
        let errors = errors::ErrorSpec::preset(errors::Preset::Realistic).gnss;
        let antenna = Vector3::from(spec.antenna);
        let mut gnss = Gnss::with_errors(&spec, datum, antenna, &errors, false, 7);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let truth = still(0.0, 0.0).position + antenna;
        // Ten hours at 5 Hz: six hundred correlation times, for the statistics.
        let (mut east, mut reported) = (Vec::new(), Vec::new());
        for k in 0..180_000 {
            let fix = gnss.sample(&still(k as f64 / spec.rate_hz, 0.0), k, &mut rng);
            assert_eq!(
                fix.status,
                FixStatus::Fix,
                "a single-point fix is no RTK one"
            );
            let e = enu_of(&fix, &datum) - truth;
            east.push(e.x);
            reported.push(fix.covariance.unwrap()[(0, 0)].sqrt());
        }
        assert_eq!(gnss.datum_offset(), Vector3::zeros(), "no base station");
        let sigma = std(&east);
        let expected = spec.single_sigma_h.hypot(spec.single_noise_h);
        assert!((sigma / expected - 1.0).abs() < 0.1, "σ_east {sigma} m");
        // Correlated: fixes a second apart differ by far less than σ (first-order
        // Gauss–Markov: √(2(1 − e^(−1/60))) σ ≈ 0.18 σ, and the white noise), fixes ten
        // minutes apart by about √2 σ.
        let lag = |n: usize| std(&east.windows(n + 1).map(|w| w[n] - w[0]).collect::<Vec<_>>());
        let per_second = lag(5);
        let gm = spec.single_sigma_h * (2.0 * (1.0 - (-1.0f64 / 60.0).exp())).sqrt();
        let expected = gm.hypot(spec.single_noise_h * 2f64.sqrt());
        assert!(
            (per_second / expected - 1.0).abs() < 0.1,
            "1 s apart: {per_second} m"
        );
        let ten_minutes = lag(3000);
        assert!(
            (ten_minutes / (sigma * 2f64.sqrt()) - 1.0).abs() < 0.15,
            "{ten_minutes} m"
        );
        // Reported as nmea_navsat_driver does for GGA quality 1: 4 m × HDOP (≈ 0.8).
        let mean = reported.iter().sum::<f64>() / reported.len() as f64;
        assert!((2.5..4.5).contains(&mean), "reported σ {mean} m");
    }
}
