//! The rover's traverse: along consecutive inter-rows with U-turns on the headlands, as the paper's
//! teleoperated runs (v ≤ 1 m/s, ω ≤ 2 rad/s), with the sideways drifts, heading wobble,
//! terrain (bumps on a cross-slope) and side-slip that make the mapping problem hard.
//!
//! The path is a C² cubic spline through waypoints (arc length as parameter), so the pose,
//! velocity, acceleration and angular rate the IMU and camera need come out analytically and
//! consistently; the speed profile respects the speed, yaw-rate and acceleration limits.

use nalgebra::{Matrix2, UnitQuaternion, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::errors::TerrainErrors;
use super::layout::Layout;
use super::terrain::{Slip, Terrain};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TraverseParams {
    /// How many consecutive inter-rows to drive (the paper: three).
    pub inter_rows: usize,
    /// Cruise speed, m/s.
    pub speed: f64,
    /// Yaw-rate limit, rad/s.
    pub max_yaw_rate: f64,
    /// Longitudinal acceleration limit, m/s².
    pub max_acceleration: f64,
    /// Lateral acceleration limit in turns, m/s².
    pub max_lateral_acceleration: f64,
    /// How far the rover drives past the row ends before turning, m.
    pub headland: f64,
    /// Sideways drifts: how many per inter-row, and their largest offset from the centre, m.
    pub drifts_per_row: f64,
    pub drift_offset: f64,
    /// Heading wobble of the teleoperated steering: amplitude (rad) and frequency (Hz).
    pub wobble_amplitude: f64,
    pub wobble_frequency: f64,
    /// Terrain roughness: height amplitude of the ground, m.
    pub bump_height: f64,
}

impl Default for TraverseParams {
    fn default() -> Self {
        TraverseParams {
            inter_rows: 3,
            speed: 0.8,
            max_yaw_rate: 2.0,
            max_acceleration: 0.5,
            max_lateral_acceleration: 0.6,
            headland: 3.0,
            drifts_per_row: 1.0,
            drift_offset: 0.35,
            wobble_amplitude: 0.03,
            wobble_frequency: 0.4,
            bump_height: 0.03,
        }
    }
}

/// The rover's state at one instant, base_link in ENU.
#[derive(Clone, Debug, PartialEq)]
pub struct RoverState {
    pub t: f64,
    pub position: Vector3<f64>,
    pub orientation: UnitQuaternion<f64>,
    /// World-frame velocity and acceleration.
    pub velocity: Vector3<f64>,
    pub acceleration: Vector3<f64>,
    /// Body-frame angular velocity.
    pub angular_velocity: Vector3<f64>,
}

/// Natural cubic spline of one coordinate over the knots `s`.
#[derive(Clone, Debug)]
struct Spline {
    s: Vec<f64>,
    y: Vec<f64>,
    m: Vec<f64>, // second derivatives at the knots
}

impl Spline {
    fn new(s: Vec<f64>, y: Vec<f64>) -> Spline {
        let n = s.len();
        let mut m = vec![0.0; n];
        if n > 2 {
            // Tridiagonal system for the interior second derivatives (Thomas algorithm).
            let (mut c, mut d) = (vec![0.0; n], vec![0.0; n]);
            for i in 1..n - 1 {
                let (h0, h1) = (s[i] - s[i - 1], s[i + 1] - s[i]);
                let (a, b, cc) = (h0, 2.0 * (h0 + h1), h1);
                let r = 6.0 * ((y[i + 1] - y[i]) / h1 - (y[i] - y[i - 1]) / h0);
                let denom = b - a * c[i - 1];
                c[i] = cc / denom;
                d[i] = (r - a * d[i - 1]) / denom;
            }
            for i in (1..n - 1).rev() {
                m[i] = d[i] - c[i] * m[i + 1];
            }
        }
        Spline { s, y, m }
    }

    /// Value and first two derivatives at `x`.
    fn eval(&self, x: f64) -> (f64, f64, f64) {
        let x = x.clamp(self.s[0], self.s[self.s.len() - 1]);
        let i = self
            .s
            .partition_point(|&k| k <= x)
            .clamp(1, self.s.len() - 1)
            - 1;
        let h = self.s[i + 1] - self.s[i];
        let (a, b) = ((self.s[i + 1] - x) / h, (x - self.s[i]) / h);
        let (mi, mj, yi, yj) = (self.m[i], self.m[i + 1], self.y[i], self.y[i + 1]);
        let y = a * yi + b * yj + ((a.powi(3) - a) * mi + (b.powi(3) - b) * mj) * h * h / 6.0;
        let dy = (yj - yi) / h + (-(3.0 * a * a - 1.0) * mi + (3.0 * b * b - 1.0) * mj) * h / 6.0;
        let ddy = a * mi + b * mj;
        (y, dy, ddy)
    }
}

/// A planned traverse: the path in the plane, its speed profile, the ground it drives on and how
/// it slips there.
#[derive(Clone, Debug)]
pub struct Traverse {
    x: Spline,
    y: Spline,
    /// Arc length and time at the profile's samples (monotone).
    profile_s: Vec<f64>,
    profile_t: Vec<f64>,
    profile_v: Vec<f64>,
    params: TraverseParams,
    terrain: Terrain,
    slip: Slip,
}

impl Traverse {
    /// Plans the traverse through the first `inter_rows` gaps between the layout's rows, on a
    /// ground sloping across them and with side-slip as `terrain` draws (its own stream).
    pub fn plan(
        layout: &Layout,
        params: &TraverseParams,
        terrain: &TerrainErrors,
        seed: u64,
    ) -> Traverse {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7261_7665);
        let gaps = params
            .inter_rows
            .min(layout.rows.len().saturating_sub(1))
            .max(1);
        let mut waypoints: Vec<Vector2<f64>> = Vec::new();
        for g in 0..gaps {
            let (a, b) = (&layout.rows[g].line, &layout.rows[g + 1].line);
            let k = a.len().min(b.len());
            let mut centre: Vec<Vector2<f64>> = (0..k).map(|i| (a[i] + b[i]) / 2.0).collect();
            let dir = (centre[k - 1] - centre[0]).normalize();
            let normal = Vector2::new(-dir.y, dir.x);
            // Sideways drifts: smooth bumps of the lateral offset along the inter-row.
            let drifts = (params.drifts_per_row + rng.gen_range(-0.5..0.5))
                .round()
                .max(0.0) as usize;
            for _ in 0..drifts {
                let at = rng.gen_range(0.15..0.85) * (k - 1) as f64;
                let width = rng.gen_range(4.0..10.0) / 2.0; // in knots of ≈2 m
                let offset = params.drift_offset * if rng.gen_bool(0.5) { 1.0 } else { -1.0 };
                for (i, c) in centre.iter_mut().enumerate() {
                    *c += normal * offset * (-((i as f64 - at) / width).powi(2)).exp();
                }
            }
            if g % 2 == 1 {
                centre.reverse();
            }
            let heading = (centre[centre.len() - 1] - centre[0]).normalize();
            let entry = centre[0] - heading * params.headland;
            let exit = centre[centre.len() - 1] + heading * params.headland;
            if g == 0 {
                waypoints.push(entry - heading * 1.0);
            }
            waypoints.push(entry);
            waypoints.extend(centre);
            waypoints.push(exit);
            if g + 1 < gaps {
                // U-turn on the headland: a half circle towards the next inter-row.
                let (na, nb) = (&layout.rows[g + 1].line, &layout.rows[g + 2].line);
                let next_exit_side = if g % 2 == 0 {
                    (na[na.len() - 1] + nb[nb.len() - 1]) / 2.0
                } else {
                    (na[0] + nb[0]) / 2.0
                };
                let next_entry = next_exit_side + heading * params.headland;
                let centre_of_turn = (exit + next_entry) / 2.0;
                let radius = (next_entry - exit).norm() / 2.0;
                let start = exit - centre_of_turn;
                let side = heading.perp(&(next_entry - exit)).signum();
                for j in 1..8 {
                    let angle = side * std::f64::consts::PI * j as f64 / 8.0;
                    let (c, s) = (angle.cos(), angle.sin());
                    let r = Vector2::new(c * start.x - s * start.y, s * start.x + c * start.y)
                        .normalize()
                        * radius;
                    waypoints.push(
                        centre_of_turn
                            + r
                            + heading
                                * radius
                                * 0.6
                                * (std::f64::consts::PI * j as f64 / 8.0).sin(),
                    );
                }
            } else {
                waypoints.push(exit + heading * 1.0);
            }
        }
        waypoints.dedup_by(|a, b| (*a - *b).norm() < 0.05);
        let mut s = vec![0.0];
        for w in waypoints.windows(2) {
            s.push(s[s.len() - 1] + (w[1] - w[0]).norm());
        }
        let x = Spline::new(s.clone(), waypoints.iter().map(|w| w.x).collect());
        let y = Spline::new(s.clone(), waypoints.iter().map(|w| w.y).collect());
        let mut drawn = super::errors::stream(seed, "terrain");
        let cross_slope = super::errors::normal(&mut drawn) * terrain.cross_slope_deg.to_radians();
        let along = layout
            .rows
            .first()
            .and_then(|r| (r.line[r.line.len() - 1] - r.line[0]).try_normalize(1e-9))
            .unwrap_or_else(Vector2::x);
        let ground = Terrain::new(
            params.bump_height,
            cross_slope,
            Vector2::new(-along.y, along.x),
            &mut rng,
        );
        let slip = Slip::draw(terrain, &mut drawn);
        let mut traverse = Traverse {
            x,
            y,
            profile_s: Vec::new(),
            profile_t: Vec::new(),
            profile_v: Vec::new(),
            params: params.clone(),
            terrain: ground,
            slip,
        };
        traverse.time_profile(s[s.len() - 1]);
        traverse
    }

    fn curvature(&self, s: f64) -> f64 {
        let ((_, dx, ddx), (_, dy, ddy)) = (self.x.eval(s), self.y.eval(s));
        (dx * ddy - dy * ddx) / (dx * dx + dy * dy).powf(1.5)
    }

    /// Speed limits along the path (speed, yaw rate, lateral acceleration), then forward and
    /// backward passes for the acceleration limit, from rest to rest.
    fn time_profile(&mut self, length: f64) {
        let p = &self.params;
        let ds = 0.05;
        let n = (length / ds).ceil() as usize + 1;
        let s: Vec<f64> = (0..n).map(|i| (i as f64 * ds).min(length)).collect();
        let mut v: Vec<f64> = s
            .iter()
            .map(|&si| {
                let k = self.curvature(si).abs().max(1e-9);
                p.speed
                    .min(0.9 * p.max_yaw_rate / k)
                    .min((p.max_lateral_acceleration / k).sqrt())
            })
            .collect();
        v[0] = 0.0;
        v[n - 1] = 0.0;
        for i in 1..n {
            v[i] =
                v[i].min((v[i - 1].powi(2) + 2.0 * p.max_acceleration * (s[i] - s[i - 1])).sqrt());
        }
        for i in (0..n - 1).rev() {
            v[i] =
                v[i].min((v[i + 1].powi(2) + 2.0 * p.max_acceleration * (s[i + 1] - s[i])).sqrt());
        }
        let mut t = vec![0.0; n];
        for i in 1..n {
            let mean = 0.5 * (v[i] + v[i - 1]);
            t[i] = t[i - 1]
                + if mean > 1e-9 {
                    (s[i] - s[i - 1]) / mean
                } else {
                    0.0
                };
        }
        self.profile_s = s;
        self.profile_t = t;
        self.profile_v = v;
    }

    pub fn duration(&self) -> f64 {
        self.profile_t[self.profile_t.len() - 1]
    }

    /// Arc length, speed and along-track acceleration at time `t`: a cubic Hermite through the
    /// profile's (t, s, v) samples, so speed is continuous (a piecewise-linear s(t) would step).
    fn arc(&self, t: f64) -> (f64, f64, f64) {
        let t = t.clamp(0.0, self.duration());
        let i = self
            .profile_t
            .partition_point(|&k| k <= t)
            .clamp(1, self.profile_t.len() - 1)
            - 1;
        let (t0, t1, s0, s1) = (
            self.profile_t[i],
            self.profile_t[i + 1],
            self.profile_s[i],
            self.profile_s[i + 1],
        );
        let h = (t1 - t0).max(1e-9);
        let (v0, v1) = (self.profile_v[i], self.profile_v[i + 1]);
        let u = (t - t0) / h;
        let (h00, h10, h01, h11) = (
            2.0 * u.powi(3) - 3.0 * u * u + 1.0,
            u.powi(3) - 2.0 * u * u + u,
            -2.0 * u.powi(3) + 3.0 * u * u,
            u.powi(3) - u * u,
        );
        let s = h00 * s0 + h10 * h * v0 + h01 * s1 + h11 * h * v1;
        let (d00, d10, d01, d11) = (
            6.0 * u * u - 6.0 * u,
            3.0 * u * u - 4.0 * u + 1.0,
            -6.0 * u * u + 6.0 * u,
            3.0 * u * u - 2.0 * u,
        );
        let v = (d00 * s0 + d01 * s1) / h + d10 * v0 + d11 * v1;
        let (e00, e10, e01, e11) = (
            12.0 * u - 6.0,
            6.0 * u - 4.0,
            -12.0 * u + 6.0,
            6.0 * u - 2.0,
        );
        let a = (e00 * s0 + e01 * s1) / (h * h) + (e10 * v0 + e11 * v1) / h;
        (s, v.max(0.0), a)
    }

    /// The ground the traverse drives on.
    pub fn terrain(&self) -> &Terrain {
        &self.terrain
    }

    /// Position on the path and ground, heading (with the wobble) and the ground's orientation
    /// of the rover at time `t`, with what the derivatives need.
    fn pose(&self, t: f64) -> Pose {
        let (s, v, a_t) = self.arc(t);
        let ((x, dx, _), (y, dy, _)) = (self.x.eval(s), self.y.eval(s));
        let tangent = Vector2::new(dx, dy) / (dx * dx + dy * dy).sqrt();
        let p = &self.params;
        let w = std::f64::consts::TAU * p.wobble_frequency;
        let (z, grad, hessian) = self.terrain.surface(Vector2::new(x, y));
        // The body's heading: the path's, the steering's wobble, and the side-slip (from the
        // slope to the left of the path and the path's lateral acceleration).
        let slope_left = grad.dot(&Vector2::new(-tangent.y, tangent.x));
        let slip = self.slip.angle(t, slope_left, self.curvature(s) * v * v);
        let yaw = tangent.y.atan2(tangent.x) + p.wobble_amplitude * (w * t).sin() + slip;
        // Pitch and roll from the ground's slope along and across the heading.
        let (c, sn) = (yaw.cos(), yaw.sin());
        let slope_along = grad.x * c + grad.y * sn;
        let slope_across = -grad.x * sn + grad.y * c;
        let orientation =
            UnitQuaternion::from_euler_angles(slope_across.atan(), -slope_along.atan(), yaw);
        Pose {
            s,
            v,
            a_t,
            position: Vector3::new(x, y, z),
            tangent,
            grad,
            hessian,
            orientation,
        }
    }

    /// The rover at time `t`: on the path, on the ground, facing along the path with the wobble.
    /// Its body angular velocity is the derivative of that orientation (terrain pitch and roll
    /// included, which a gyroscope sees), and its vertical acceleration follows the ground's
    /// curvature under the wheels.
    pub fn state(&self, t: f64) -> RoverState {
        let pose = self.pose(t);
        let kappa = self.curvature(pose.s);
        let (v, tangent) = (pose.v, pose.tangent);
        let normal_dir = Vector2::new(-tangent.y, tangent.x);
        let planar_velocity = tangent * v;
        let planar_acceleration = tangent * pose.a_t + normal_dir * kappa * v * v;
        let vz = pose.grad.dot(&planar_velocity);
        let az = planar_velocity.dot(&(pose.hessian * planar_velocity))
            + pose.grad.dot(&planar_acceleration);
        // Body rates from the orientation ±h: R(t-h)ᵀ R(t+h) = Exp(2h ω_body) to O(h²).
        let h = ORIENTATION_STEP;
        let (before, after) = (
            self.pose((t - h).max(0.0)).orientation,
            self.pose((t + h).min(self.duration())).orientation,
        );
        let span = (t + h).min(self.duration()) - (t - h).max(0.0);
        let angular_velocity = if span > 0.0 {
            (before.inverse() * after).scaled_axis() / span
        } else {
            Vector3::zeros()
        };
        RoverState {
            t,
            position: pose.position,
            orientation: pose.orientation,
            velocity: Vector3::new(planar_velocity.x, planar_velocity.y, vz),
            acceleration: Vector3::new(planar_acceleration.x, planar_acceleration.y, az),
            angular_velocity,
        }
    }
}

/// Half the interval of the central difference giving the body angular velocity, s.
const ORIENTATION_STEP: f64 = 1e-4;

/// What `Traverse::pose` gives `Traverse::state`.
struct Pose {
    s: f64,
    v: f64,
    a_t: f64,
    position: Vector3<f64>,
    tangent: Vector2<f64>,
    grad: Vector2<f64>,
    hessian: Matrix2<f64>,
    orientation: UnitQuaternion<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::layout::LayoutParams;

    fn traverse() -> (Layout, Traverse) {
        let layout = LayoutParams::default().generate(5);
        let t = Traverse::plan(
            &layout,
            &TraverseParams::default(),
            &crate::sim::errors::ErrorSpec::default().terrain,
            5,
        );
        (layout, t)
    }

    #[test]
    fn the_traverse_respects_speed_and_yaw_rate_limits() {
        let (_, tr) = traverse();
        let p = TraverseParams::default();
        // Three 100 m inter-rows plus headlands and two U-turns, at ≤ 0.8 m/s.
        assert!(
            tr.duration() > 3.0 * 100.0 / p.speed && tr.duration() < 700.0,
            "{} s",
            tr.duration()
        );
        let mut t = 0.0;
        while t < tr.duration() {
            let s = tr.state(t);
            let speed = s.velocity.xy().norm();
            assert!(speed <= p.speed * 1.02, "t {t}: {speed} m/s");
            assert!(
                s.angular_velocity.z.abs() <= p.max_yaw_rate,
                "t {t}: {} rad/s",
                s.angular_velocity.z
            );
            t += 0.05;
        }
        assert!(
            tr.state(0.0).velocity.norm() < 1e-6 && tr.state(tr.duration()).velocity.norm() < 1e-6,
            "starts and ends at rest"
        );
    }

    #[test]
    fn velocity_and_acceleration_are_the_derivatives_of_position() {
        let (_, tr) = traverse();
        let dt = 1e-3;
        for t in [5.0, 60.0, 130.0, 200.0, 290.0] {
            let (a, b, c) = (tr.state(t - dt), tr.state(t), tr.state(t + dt));
            let v_fd = (c.position - a.position) / (2.0 * dt);
            assert!(
                (v_fd.xy() - b.velocity.xy()).norm() < 2e-3,
                "t {t}: {v_fd} vs {}",
                b.velocity
            );
            assert!(
                (v_fd.z - b.velocity.z).abs() < 2e-4,
                "t {t}: vertical {} vs {}",
                v_fd.z,
                b.velocity.z
            );
            let a_fd = (c.velocity - a.velocity) / (2.0 * dt);
            assert!(
                (a_fd - b.acceleration).norm() < 2e-2,
                "t {t}: {a_fd} vs {}",
                b.acceleration
            );
            // What a gyroscope measures: the body-frame rate of the orientation, tilt included.
            let w_fd = (a.orientation.inverse() * c.orientation).scaled_axis() / (2.0 * dt);
            assert!(
                (w_fd - b.angular_velocity).norm() < 1e-4,
                "t {t}: body rate {w_fd} vs {}",
                b.angular_velocity
            );
        }
    }

    #[test]
    fn the_rover_drives_between_the_rows() {
        let (layout, tr) = traverse();
        // During the first inter-row the rover stays between rows 0 and 1 (drifts included).
        let heading = 20f64.to_radians();
        let across = Vector2::new(-heading.sin(), heading.cos());
        let along = Vector2::new(heading.cos(), heading.sin());
        let row0 = layout.rows[0].line[0];
        let mut inside = 0;
        let mut t = 0.0;
        while t < tr.duration() {
            let p = tr.state(t).position.xy() - row0;
            let (s, d) = (p.dot(&along), p.dot(&across));
            if (5.0..95.0).contains(&s) && d < 2.5 {
                assert!(
                    d > 0.4 && d < 2.1,
                    "t {t}: {d} m across, too close to a row"
                );
                inside += 1;
            }
            t += 0.5;
        }
        assert!(inside > 150, "{inside} samples in the first inter-row");
    }
}
