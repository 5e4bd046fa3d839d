//! The ground: a smooth relief of a few centimetres (what the wheels ride over) on a plane tilted
//! across the rows (a hillside vineyard), and the side-slip of a skid-steered rover on it. The
//! rover drives on this ground and the scene is rendered on it, so the camera sees the ground
//! the wheels touch and the landmarks stand where it is.

use nalgebra::{Matrix2, Point3, Vector2, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::errors::TerrainErrors;

/// The relief's components (plane waves).
const RELIEF_WAVES: usize = 4;

#[derive(Clone, Debug, PartialEq)]
pub struct Terrain {
    /// (amplitude, kx, ky, phase) of each relief component: z += a·sin(kx·x + ky·y + φ).
    relief: Vec<[f64; 4]>,
    /// Gradient of the tilted plane (dz/dx, dz/dy), through the datum.
    slope: Vector2<f64>,
    /// The relief stays within ± this of the plane (the sum of its amplitudes), m.
    reach: f64,
}

impl Terrain {
    pub fn flat() -> Terrain {
        Terrain {
            relief: Vec::new(),
            slope: Vector2::zeros(),
            reach: 0.0,
        }
    }

    /// Four relief components of amplitude up to `relief_height` and wavelengths of 4–20 m, on a
    /// plane rising by `cross_slope` (rad) along `across` (a unit vector across the rows).
    pub fn new(
        relief_height: f64,
        cross_slope: f64,
        across: Vector2<f64>,
        rng: &mut ChaCha8Rng,
    ) -> Terrain {
        let relief: Vec<[f64; 4]> = (0..RELIEF_WAVES)
            .map(|_| {
                [
                    relief_height * rng.gen_range(0.3..1.0),
                    rng.gen_range(0.3..1.5),
                    rng.gen_range(0.3..1.5),
                    rng.gen_range(0.0..std::f64::consts::TAU),
                ]
            })
            .collect();
        let reach = relief.iter().map(|c| c[0]).sum();
        Terrain {
            relief,
            slope: across * cross_slope.tan(),
            reach,
        }
    }

    /// The tilted plane's gradient (dz/dx, dz/dy).
    pub fn slope(&self) -> Vector2<f64> {
        self.slope
    }

    pub fn height(&self, p: Vector2<f64>) -> f64 {
        self.slope.dot(&p)
            + self
                .relief
                .iter()
                .map(|&[a, kx, ky, phase]| a * (kx * p.x + ky * p.y + phase).sin())
                .sum::<f64>()
    }

    /// Height, gradient and Hessian at `p`.
    pub fn surface(&self, p: Vector2<f64>) -> (f64, Vector2<f64>, Matrix2<f64>) {
        let (z, g, h) = self.relief_at(p);
        (z + self.slope.dot(&p), g + self.slope, h)
    }

    /// The upward unit normal of ground with gradient `g`.
    pub fn normal(g: Vector2<f64>) -> Vector3<f64> {
        Vector3::new(-g.x, -g.y, 1.0).normalize()
    }

    /// The tilted plane's height at `p`, without the relief (within ± its reach of the ground).
    pub fn plane_height(&self, p: Vector2<f64>) -> f64 {
        self.slope.dot(&p)
    }

    /// The highest the ground reaches over the rectangle `min`–`max`.
    pub fn highest_over(&self, min: Vector2<f64>, max: Vector2<f64>) -> f64 {
        let corners = [
            min,
            max,
            Vector2::new(min.x, max.y),
            Vector2::new(max.x, min.y),
        ];
        corners
            .iter()
            .map(|c| self.slope.dot(c))
            .fold(f64::MIN, f64::max)
            + self.reach
    }

    fn relief_at(&self, p: Vector2<f64>) -> (f64, Vector2<f64>, Matrix2<f64>) {
        self.relief.iter().fold(
            (0.0, Vector2::zeros(), Matrix2::zeros()),
            |(z, g, h), &[a, kx, ky, phase]| {
                let (sin, cos) = (kx * p.x + ky * p.y + phase).sin_cos();
                let k = Vector2::new(kx, ky);
                (
                    z + a * sin,
                    g + k * a * cos,
                    h - k * k.transpose() * a * sin,
                )
            },
        )
    }

    /// Where the ray `o + t·d` meets the ground, 0 ≤ t ≤ `t_max`, and the ground's gradient
    /// there; a ray starting under it meets it at once. A root of the height above ground,
    /// bracketed between where the ray enters and leaves the relief's band around the plane and
    /// found by safeguarded Newton steps: the first one wherever the ray falls faster than the
    /// relief rises (a camera half a metre up over the default relief: within about 8 m); farther
    /// out a crest may hide a dip that this still finds.
    pub fn intersect(
        &self,
        o: &Point3<f64>,
        d: &Vector3<f64>,
        t_max: f64,
    ) -> Option<(f64, Vector2<f64>)> {
        let (flat_o, flat_d) = (Vector2::new(o.x, o.y), Vector2::new(d.x, d.y));
        // Height above the plane: b + a·t.
        let (a, b) = (d.z - self.slope.dot(&flat_d), o.z - self.slope.dot(&flat_o));
        // Along the ray each wave's phase is α + β·t: sin and cos of α once, of β·t from the
        // table at every Newton step.
        let waves: [[f64; 6]; RELIEF_WAVES] = std::array::from_fn(|i| {
            let Some(&[amplitude, kx, ky, phase]) = self.relief.get(i) else {
                return [0.0; 6];
            };
            let (sin, cos) = (kx * flat_o.x + ky * flat_o.y + phase).sin_cos();
            [amplitude, kx, ky, kx * flat_d.x + ky * flat_d.y, sin, cos]
        });
        let above = |t: f64| {
            let (mut h, mut g) = (0.0, Vector2::zeros());
            for &[amplitude, kx, ky, beta, sin_alpha, cos_alpha] in &waves {
                let (sin_bt, cos_bt) = sin_cos_table(beta * t);
                h += amplitude * (sin_alpha * cos_bt + cos_alpha * sin_bt);
                g += Vector2::new(kx, ky) * (amplitude * (cos_alpha * cos_bt - sin_alpha * sin_bt));
            }
            (b + a * t - h, g)
        };
        if a >= -1e-12 {
            // Rising over the plane: only a start under the ground meets it.
            let (f, g) = above(0.0);
            return (f <= 0.0).then_some((0.0, g + self.slope));
        }
        let (mut lo, mut hi) = (((b - self.reach) / -a).max(0.0), (b + self.reach) / -a);
        if lo > t_max {
            return None;
        }
        if lo == 0.0 {
            // Starting within the relief's band: perhaps under the ground already.
            let (start, g) = above(0.0);
            if start <= 0.0 {
                return Some((0.0, g + self.slope));
            }
        }
        let mut t = (b / -a).clamp(lo, hi);
        let (mut f, mut g) = above(t);
        for _ in 0..60 {
            // A hundredth of a millimetre: far below what a depth camera resolves.
            if f.abs() < 1e-5 || hi - lo < 1e-9 {
                break;
            }
            if f > 0.0 {
                lo = t;
            } else {
                hi = t;
            }
            let df = a - g.dot(&flat_d);
            let newton = t - f / df;
            t = if df < 0.0 && newton > lo && newton < hi {
                newton
            } else {
                0.5 * (lo + hi)
            };
            (f, g) = above(t);
        }
        (t <= t_max).then_some((t, g + self.slope))
    }
}

/// Where [`sin_cos_table`] interpolates: beyond it, `sin_cos` itself.
const TABLE_RANGE: f64 = 64.0;
const TABLE_STEP: f64 = 1.0 / 128.0;

/// sin and cos of `x` by cubic Hermite interpolation between samples 1/128 rad apart (each
/// sample's derivative is the other function), within about 1e-11 of `sin_cos`: finding the
/// ground costs a few Newton steps per pixel, and each step would otherwise cost a `sin_cos` per
/// relief wave.
fn sin_cos_table(x: f64) -> (f64, f64) {
    static SAMPLES: std::sync::LazyLock<Vec<(f64, f64)>> = std::sync::LazyLock::new(|| {
        (0..=(2.0 * TABLE_RANGE / TABLE_STEP) as usize + 1)
            .map(|i| (i as f64 * TABLE_STEP - TABLE_RANGE).sin_cos())
            .collect()
    });
    if x.abs() >= TABLE_RANGE || x.is_nan() {
        return x.sin_cos();
    }
    let u = (x + TABLE_RANGE) / TABLE_STEP;
    let i = u.floor();
    let f = u - i;
    let ((s0, c0), (s1, c1)) = (SAMPLES[i as usize], SAMPLES[i as usize + 1]);
    let (h00, h10, h01, h11) = (
        (1.0 + 2.0 * f) * (1.0 - f) * (1.0 - f),
        f * (1.0 - f) * (1.0 - f) * TABLE_STEP,
        f * f * (3.0 - 2.0 * f),
        f * f * (f - 1.0) * TABLE_STEP,
    );
    (
        h00 * s0 + h10 * c0 + h01 * s1 + h11 * c1,
        h00 * c0 - h10 * s0 + h01 * c1 - h11 * s1,
    )
}

/// How the rover's heading departs from its direction of travel (the side-slip angle β): a slow
/// wander (wet grass, ruts), crabbing with the nose uphill on a cross-slope, and skidding out
/// of turns. It is what breaks the non-holonomic assumption on a real vehicle.
#[derive(Clone, Debug, PartialEq)]
pub struct Slip {
    /// (amplitude rad, angular frequency rad/s, phase) of each wander component.
    wander: Vec<[f64; 3]>,
    /// β per radian of the ground's slope across the heading.
    per_slope: f64,
    /// β (rad) per m/s² of lateral acceleration.
    per_lateral_acceleration: f64,
}

impl Slip {
    pub fn none() -> Slip {
        Slip {
            wander: Vec::new(),
            per_slope: 0.0,
            per_lateral_acceleration: 0.0,
        }
    }

    pub fn draw(spec: &TerrainErrors, rng: &mut ChaCha8Rng) -> Slip {
        const COMPONENTS: usize = 3;
        // Each sinusoid carries an equal share of the wander's variance (a²/2 each).
        let amplitude = spec.slip_deg.to_radians() * (2.0 / COMPONENTS as f64).sqrt();
        let wander = (0..COMPONENTS)
            .map(|_| {
                let period = super::errors::uniform(rng, spec.slip_period_s);
                [
                    amplitude,
                    std::f64::consts::TAU / period,
                    rng.gen_range(0.0..std::f64::consts::TAU),
                ]
            })
            .collect();
        Slip {
            wander,
            per_slope: spec.slip_per_slope,
            per_lateral_acceleration: spec.turn_slip_deg_per_mps2.to_radians(),
        }
    }

    /// β (rad, anticlockwise from the direction of travel to the heading) at time `t`, where the
    /// ground rises by `slope_left` (dz per metre) to the rover's left and the path bends with
    /// lateral acceleration `lateral` (m/s², to the left positive).
    pub fn angle(&self, t: f64, slope_left: f64, lateral: f64) -> f64 {
        let wander: f64 = self
            .wander
            .iter()
            .map(|&[a, w, phase]| a * (w * t + phase).sin())
            .sum();
        wander + self.per_slope * slope_left.atan() + self.per_lateral_acceleration * lateral
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn hilly() -> Terrain {
        Terrain::new(
            0.03,
            4f64.to_radians(),
            Vector2::new(-0.3, 0.95).normalize(),
            &mut ChaCha8Rng::seed_from_u64(4),
        )
    }

    /// The first sign change of the height above ground along the ray, by 1 mm steps.
    fn marched(terrain: &Terrain, o: &Point3<f64>, d: &Vector3<f64>, t_max: f64) -> Option<f64> {
        let mut t = 0.0;
        while t <= t_max {
            let p = o + d * t;
            if p.z <= terrain.height(Vector2::new(p.x, p.y)) {
                return Some(t);
            }
            t += 1e-3;
        }
        None
    }

    #[test]
    fn camera_rays_meet_the_ground_where_a_fine_march_does() {
        let terrain = hilly();
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for _ in 0..200 {
            let foot = Vector2::new(rng.gen_range(-20.0..20.0), rng.gen_range(-20.0..20.0));
            let o = Point3::new(foot.x, foot.y, terrain.height(foot) + 0.55);
            // Downwards by 5–60°, any azimuth.
            let (azimuth, down) = (
                rng.gen_range(0.0..std::f64::consts::TAU),
                rng.gen_range(5f64..60.0).to_radians(),
            );
            let d = Vector3::new(
                down.cos() * azimuth.cos(),
                down.cos() * azimuth.sin(),
                -down.sin(),
            );
            let (found, expected) = (
                terrain.intersect(&o, &d, 8.0).map(|(t, _)| t),
                marched(&terrain, &o, &d, 8.0),
            );
            match (found, expected) {
                (Some(t), Some(e)) => {
                    assert!((t - e).abs() < 2e-3, "{o} {d}: {t} vs {e}");
                    let p = o + d * t;
                    let (_, g, _) = terrain.surface(Vector2::new(p.x, p.y));
                    assert!((terrain.intersect(&o, &d, 8.0).unwrap().1 - g).norm() < 1e-6);
                }
                (None, None) => {}
                other => panic!("{o} {d}: {other:?}"),
            }
        }
    }

    #[test]
    fn the_table_gives_sin_and_cos_to_1e_11() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let worst = (0..100_000)
            .map(|_| rng.gen_range(-70.0..70.0))
            .map(|x: f64| {
                let ((s, c), (es, ec)) = (sin_cos_table(x), x.sin_cos());
                (s - es).abs().max((c - ec).abs())
            })
            .fold(0.0, f64::max);
        assert!(worst < 1e-11, "{worst}");
    }

    #[test]
    fn the_ground_found_lies_on_the_height_and_has_its_gradient() {
        let terrain = hilly();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for _ in 0..500 {
            let foot = Vector2::new(rng.gen_range(-60.0..60.0), rng.gen_range(-60.0..60.0));
            let o = Point3::new(
                foot.x,
                foot.y,
                terrain.height(foot) + rng.gen_range(0.2..1.5),
            );
            let (azimuth, down) = (
                rng.gen_range(0.0..std::f64::consts::TAU),
                rng.gen_range(2f64..80.0).to_radians(),
            );
            let d = Vector3::new(
                down.cos() * azimuth.cos(),
                down.cos() * azimuth.sin(),
                -down.sin(),
            );
            let Some((t, g)) = terrain.intersect(&o, &d, 40.0) else {
                continue;
            };
            let p = o + d * t;
            let (z, exact, _) = terrain.surface(Vector2::new(p.x, p.y));
            // Newton stops within 1e-5 m of the ground, measured along the vertical.
            assert!(
                (p.z - z).abs() < 1e-5,
                "{o} {d}: {} m off the ground",
                p.z - z
            );
            assert!(
                (g - exact).norm() < 1e-9,
                "{o} {d}: gradient {g} vs {exact}"
            );
        }
    }

    #[test]
    fn flat_ground_is_the_plane_z_0_and_rays_going_up_miss_it() {
        let flat = Terrain::flat();
        let o = Point3::new(1.0, 2.0, 0.5);
        let d = Vector3::new(0.6, 0.0, -0.8);
        assert_eq!(
            flat.intersect(&o, &d, 10.0),
            Some((0.625, Vector2::zeros()))
        );
        assert_eq!(flat.intersect(&o, &-d, 10.0), None);
        assert_eq!(flat.intersect(&o, &d, 0.5), None, "beyond t_max");
        assert_eq!(
            flat.intersect(&Point3::new(0.0, 0.0, -0.1), &Vector3::z(), 1.0),
            Some((0.0, Vector2::zeros())),
            "starting under ground"
        );
    }

    #[test]
    fn the_plane_rises_across_the_rows_by_the_slope_and_the_gradient_is_the_heights_derivative() {
        let terrain = hilly();
        let across = Vector2::new(-0.3, 0.95).normalize();
        // The relief averages out over many wavelengths: the mean rise over 40 m is the slope's.
        let rise: f64 = (0..400)
            .map(|i| {
                terrain.height(across * (i as f64 * 0.1 + 40.0))
                    - terrain.height(across * (i as f64 * 0.1))
            })
            .sum::<f64>()
            / 400.0;
        assert!(
            (rise / 40.0 - 4f64.to_radians().tan()).abs() < 0.004,
            "{rise} m over 40 m"
        );
        let p = Vector2::new(3.0, -7.0);
        let (z, g, h) = terrain.surface(p);
        let e = 1e-5;
        for k in 0..2 {
            let step = if k == 0 {
                Vector2::new(e, 0.0)
            } else {
                Vector2::new(0.0, e)
            };
            let (zp, gp, _) = terrain.surface(p + step);
            let (zm, gm, _) = terrain.surface(p - step);
            assert!(((zp - zm) / (2.0 * e) - g[k]).abs() < 1e-8);
            assert!(((gp - gm) / (2.0 * e) - h.column(k)).norm() < 1e-6);
        }
        assert!((z - terrain.height(p)).abs() < 1e-15);
    }

    #[test]
    fn the_rover_crabs_nose_uphill_and_skids_out_of_turns() {
        let spec = TerrainErrors {
            cross_slope_deg: 0.0,
            slip_deg: 0.0,
            slip_period_s: [5.0, 20.0],
            slip_per_slope: 0.3,
            turn_slip_deg_per_mps2: 2.0,
        };
        let slip = Slip::draw(&spec, &mut ChaCha8Rng::seed_from_u64(1));
        // 5 % rising to the left: the nose turns left (anticlockwise) by 0.3 × atan(0.05).
        assert!((slip.angle(3.0, 0.05, 0.0) - 0.3 * 0.05f64.atan()).abs() < 1e-12);
        // A left turn at 0.5 m/s²: the heading leads the course into the turn by 1°.
        assert!((slip.angle(3.0, 0.0, 0.5) - 1f64.to_radians()).abs() < 1e-12);
        // The wander's standard deviation over a long time is its σ.
        let wander = Slip::draw(
            &TerrainErrors {
                slip_deg: 0.5,
                ..spec
            },
            &mut ChaCha8Rng::seed_from_u64(2),
        );
        let samples: Vec<f64> = (0..200_000)
            .map(|i| wander.angle(i as f64 * 0.05, 0.0, 0.0))
            .collect();
        let rms = (samples.iter().map(|b| b * b).sum::<f64>() / samples.len() as f64).sqrt();
        assert!(
            (rms.to_degrees() - 0.5).abs() < 0.05,
            "{}°",
            rms.to_degrees()
        );
    }
}
