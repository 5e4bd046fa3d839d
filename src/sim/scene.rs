//! The vineyard as the renderer sees it: the layout's poles and trunks dressed for a season with
//! cordon arms, spurs or canes, trellis wires, a canopy of leaves with grape clusters, and grass
//! — geometry a ray can be traced through, for camera rays and for shadow rays alike.
//!
//! Everything is deterministic: positions come from the layout and a seeded generator, leaves and
//! grass blades from an integer hash of their cell, so a frame depends only on the camera pose.
//!
//! Acceleration: primitives are grouped in clusters (one per landmark with its arms, one per
//! canopy block, one per wire span) with an axis-aligned box each, and clusters are binned in a
//! uniform grid over the ground plane that a ray walks cell by cell (2-D DDA).

use nalgebra::{Isometry3, Point3, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::campaign::Season;
use super::layout::{Layout, Material};
use super::terrain::Terrain;
use crate::io::sensors::CameraIntrinsics;
use crate::landmarks::LandmarkClass;

/// What the season puts around the poles and trunks.
#[derive(Clone, Debug, PartialEq)]
pub struct Dressing {
    /// Direct sunlight (hard shadows, contrast) or an overcast sky (flat light).
    pub sunny: bool,
    /// Unit vector towards the sun, ENU.
    pub sun: Vector3<f64>,
    /// Grass height, m (0 = none).
    pub grass_height: f64,
    /// Trellis wires, m above the cordon (the cordon wire is at −0.03).
    pub wires: Vec<f64>,
    /// Cordon arms along the cordon wire, with spurs (winter) or canes (summer).
    pub vine_arms: bool,
    pub foliage: Option<Foliage>,
    /// Largest sideways bend of a trunk between its base and the cordon, m: how crooked the
    /// vines grew.
    pub trunk_wobble: f64,
    /// A black irrigation pipe along each row at this height (m over the ground), hung beside
    /// the trunks; `None`: no drip line.
    pub drip_line: Option<f64>,
}

/// A vertically shoot-positioned canopy.
#[derive(Clone, Debug, PartialEq)]
pub struct Foliage {
    /// Probability that a canopy cell (10 cm) holds leaves, in the canopy's core.
    pub density: f64,
    /// Probability that a cell of the fruit zone, just under the cordon, holds a grape cluster.
    pub grapes: f64,
    /// Share of yellowing leaves.
    pub yellowing: f64,
    /// Colour of the ripe berries.
    pub berry: [f64; 3],
    /// Share of clusters that have turned to that colour; the others are still green.
    pub ripe: f64,
}

impl Dressing {
    /// The paper's campaign table as scenery.
    pub fn of(season: Season) -> Dressing {
        let foliage = |density, grapes, yellowing, berry, ripe| {
            Some(Foliage {
                density,
                grapes,
                yellowing,
                berry,
                ripe,
            })
        };
        let wires = vec![-0.03, 0.35, 0.75, 1.05];
        // The sun at 10:00 UTC on each campaign date at 44.5° N, 11.35° E (elevation, azimuth
        // clockwise from north, degrees).
        let sun = |elevation: f64, azimuth: f64| {
            let (e, a) = (elevation.to_radians(), azimuth.to_radians());
            Vector3::new(a.sin() * e.cos(), a.cos() * e.cos(), e.sin())
        };
        match season {
            Season::February => Dressing {
                sunny: false,
                sun: sun(27.8, 155.5),
                grass_height: 0.05,
                wires,
                vine_arms: true,
                foliage: None,
                trunk_wobble: 0.015,
                drip_line: None,
            },
            Season::March => Dressing {
                sunny: true,
                sun: sun(41.0, 152.1),
                grass_height: 0.20,
                wires,
                vine_arms: true,
                foliage: None,
                trunk_wobble: 0.015,
                drip_line: None,
            },
            // Mid-August: dense canopy, berries through veraison (green to purple).
            Season::August => Dressing {
                sunny: true,
                sun: sun(55.4, 144.9),
                grass_height: 0.05,
                wires,
                vine_arms: true,
                foliage: foliage(0.7, 0.35, 0.03, [0.30, 0.2, 0.32], 0.5),
                trunk_wobble: 0.015,
                drip_line: None,
            },
            // September, just before harvest: ripe dark berries, thinning, yellowing leaves.
            Season::September => Dressing {
                sunny: false,
                sun: sun(46.6, 154.0),
                grass_height: 0.20,
                wires,
                vine_arms: true,
                foliage: foliage(0.6, 0.45, 0.2, [0.14, 0.1, 0.22], 0.95),
                trunk_wobble: 0.015,
                drip_line: None,
            },
        }
    }

    /// Only the poles and trunks on bare ground (for tests that work out images by hand).
    pub fn bare(sunny: bool) -> Dressing {
        Dressing {
            sunny,
            sun: Vector3::new(0.4, -0.5, 0.77).normalize(),
            grass_height: 0.0,
            wires: vec![],
            vine_arms: false,
            foliage: None,
            trunk_wobble: 0.015,
            drip_line: None,
        }
    }
}

/// How a surface looks; the renderer shades by it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Look {
    Pole(Material),
    Bark,
    /// A green summer shoot.
    Shoot,
    Wire,
    /// One leaf; the value in [0, 1) picks its tone.
    Leaf(f64),
    /// A grape cluster; the value is how far it has turned from green to dark.
    Grape(f64),
    Grass(f64),
    Ground,
    /// A drip line's black polyethylene pipe.
    Pipe,
}

/// The nearest surface along a ray.
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    pub t: f64,
    /// Unit normal facing the ray's origin.
    pub normal: Vector3<f64>,
    pub look: Look,
    /// Id of the layout landmark this surface belongs to.
    pub landmark: Option<u64>,
    /// Position along and around the surface, for textures; for grass, its height above the
    /// ground and 0.
    pub uv: [f64; 2],
    /// Thinner than a depth camera resolves (wires, spurs, canes): its depth is seldom measured.
    pub thin: bool,
    /// For leaves and grapes: the canopy block (primitive index) and cell they hang in.
    canopy_cell: Option<(u32, usize)>,
}

/// A small integer hash for deterministic texture and placement noise.
pub fn hash_bits(x: i64, y: i64, z: i64) -> u64 {
    let mut h = (x as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (y as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ (z as u64).wrapping_mul(0x1656_67B1_9E37_79F9);
    h ^= h >> 29;
    h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h ^= h >> 32;
    h
}

/// The hash as a number in [0, 1).
pub fn hash3(x: i64, y: i64, z: i64) -> f64 {
    (hash_bits(x, y, z) >> 11) as f64 / (1u64 << 53) as f64
}

/// Smooth noise in [0, 1): the hash on the integer lattice, interpolated with a smoothstep.
pub fn value_noise(x: f64, y: f64, seed: i64) -> f64 {
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let (sx, sy) = (fx * fx * (3.0 - 2.0 * fx), fy * fy * (3.0 - 2.0 * fy));
    let h = |dx: i64, dy: i64| hash3(x0 as i64 + dx, y0 as i64 + dy, seed);
    (h(0, 0) * (1.0 - sx) + h(1, 0) * sx) * (1.0 - sy) + (h(0, 1) * (1.0 - sx) + h(1, 1) * sx) * sy
}

/// Ten-bit fractions cut from one hash: six numbers in [0, 1) for the price of one.
struct Draws(u64);

impl Draws {
    fn next(&mut self) -> f64 {
        let v = (self.0 & 1023) as f64 / 1024.0;
        self.0 >>= 10;
        v
    }
}

/// Two unit vectors perpendicular to `n` and to each other.
fn basis(n: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let helper = if n.z.abs() < 0.9 {
        Vector3::z()
    } else {
        Vector3::x()
    };
    let a = n.cross(&helper).normalize();
    (a, n.cross(&a))
}

fn facing(n: Vector3<f64>, dir: &Vector3<f64>) -> Vector3<f64> {
    if n.dot(dir) > 0.0 {
        -n
    } else {
        n
    }
}

/// A finite open cylinder from `a` along the unit `axis`.
#[derive(Clone, Debug)]
struct Cylinder {
    a: Vector3<f64>,
    axis: Vector3<f64>,
    length: f64,
    radius: f64,
}

impl Cylinder {
    /// The ray's components along the axis and across it.
    fn split(&self, o: &Point3<f64>, d: &Vector3<f64>) -> (f64, f64, Vector3<f64>, Vector3<f64>) {
        let w = o.coords - self.a;
        let (da, wa) = (d.dot(&self.axis), w.dot(&self.axis));
        (da, wa, d - self.axis * da, w - self.axis * wa)
    }

    fn distance(&self, o: &Point3<f64>, d: &Vector3<f64>) -> Option<f64> {
        let (da, wa, dp, wp) = self.split(o, d);
        let a = dp.norm_squared();
        if a < 1e-14 {
            return None;
        }
        let b = dp.dot(&wp);
        let c = wp.norm_squared() - self.radius * self.radius;
        let disc = b * b - a * c;
        if disc < 0.0 {
            return None;
        }
        let t = (-b - disc.sqrt()) / a;
        let along = wa + t * da;
        if t <= 1e-9 || !(0.0..=self.length).contains(&along) {
            return None;
        }
        Some(t)
    }

    /// The outward normal and (along, around) at the hit `t` that [`Self::distance`] found.
    fn surface(&self, o: &Point3<f64>, d: &Vector3<f64>, t: f64) -> (Vector3<f64>, [f64; 2]) {
        let (da, wa, dp, wp) = self.split(o, d);
        let radial = (wp + dp * t) / self.radius;
        let (e1, e2) = basis(&self.axis);
        (
            radial,
            [wa + t * da, radial.dot(&e2).atan2(radial.dot(&e1))],
        )
    }
}

/// A square-section prism (concrete poles): centred on the axis, half-width `half`.
#[derive(Clone, Debug)]
struct Prism {
    a: Vector3<f64>,
    /// Unit axes: along, across 1, across 2.
    frame: [Vector3<f64>; 3],
    length: f64,
    half: f64,
}

impl Prism {
    /// The entry distance and the face (frame axis) entered through.
    fn entry(&self, o: &Point3<f64>, d: &Vector3<f64>) -> Option<(f64, usize)> {
        let w = o.coords - self.a;
        let lo = [0.0, -self.half, -self.half];
        let hi = [self.length, self.half, self.half];
        let (mut t0, mut t1, mut face) = (f64::MIN, f64::MAX, 0);
        for k in 0..3 {
            let (wo, dd) = (w.dot(&self.frame[k]), d.dot(&self.frame[k]));
            if dd.abs() < 1e-14 {
                if wo < lo[k] || wo > hi[k] {
                    return None;
                }
                continue;
            }
            let (mut a, mut b) = ((lo[k] - wo) / dd, (hi[k] - wo) / dd);
            if a > b {
                std::mem::swap(&mut a, &mut b);
            }
            if a > t0 {
                (t0, face) = (a, k);
            }
            t1 = t1.min(b);
        }
        if t0 > t1 || t0 <= 1e-9 {
            return None;
        }
        Some((t0, face))
    }

    fn surface(
        &self,
        o: &Point3<f64>,
        d: &Vector3<f64>,
        t: f64,
        face: usize,
    ) -> (Vector3<f64>, [f64; 2]) {
        let p = o.coords - self.a + d * t;
        let normal = facing(self.frame[face], d);
        let around = if face == 1 {
            p.dot(&self.frame[2])
        } else {
            p.dot(&self.frame[1])
        };
        (normal, [p.dot(&self.frame[0]), around * 20.0])
    }
}

/// A wire: drawn at least a third of a pixel thick so it shows as a line, as real wires do
/// through the lens' blur, instead of breaking into dots.
#[derive(Clone, Debug)]
struct Wire {
    a: Vector3<f64>,
    b: Vector3<f64>,
    radius: f64,
}

impl Wire {
    /// The closest approach of the ray and the segment: t along the ray, s along the wire
    /// (0–1), the gap between them.
    fn approach(&self, o: &Point3<f64>, d: &Vector3<f64>) -> Option<(f64, f64, Vector3<f64>)> {
        let u = self.b - self.a;
        let w = o.coords - self.a;
        let (uu, ud, dd, uw, dw) = (u.dot(&u), u.dot(d), d.dot(d), u.dot(&w), d.dot(&w));
        let den = uu * dd - ud * ud;
        if den < 1e-14 {
            return None;
        }
        let s = ((uw * dd - ud * dw) / den).clamp(0.0, 1.0);
        let t = (ud * s - dw) / dd;
        if t <= 1e-9 {
            return None;
        }
        Some((t, s, w + d * t - u * s))
    }

    fn distance(&self, o: &Point3<f64>, d: &Vector3<f64>, pixel_angle: f64) -> Option<f64> {
        let (t, _, gap) = self.approach(o, d)?;
        let reach = self.radius.max(0.35 * pixel_angle * t);
        (gap.norm() < reach).then_some(t)
    }

    fn surface(&self, o: &Point3<f64>, d: &Vector3<f64>) -> Option<(Vector3<f64>, [f64; 2])> {
        let (_, s, gap) = self.approach(o, d)?;
        Some((
            facing(
                gap.try_normalize(1e-12).unwrap_or_else(|| -d.normalize()),
                d,
            ),
            [s, 0.0],
        ))
    }
}

/// A block of canopy along the cordon between two vines: 10 cm cells, each holding up to two
/// five-lobed leaves or, in the fruit zone, a grape cluster.
#[derive(Clone, Debug)]
struct Canopy {
    /// The block's corner (start of the cordon span, lateral −half, lowest z).
    origin: Vector3<f64>,
    /// Horizontal unit vectors along and across the row.
    along: Vector3<f64>,
    across: Vector3<f64>,
    size: [f64; 3],
    /// Height of the cordon above the block's floor.
    cordon: f64,
    seed: i64,
    foliage: Foliage,
    /// Sunlight per cell, traced when first needed ([`Scene::canopy_light`]).
    light: std::sync::OnceLock<Box<[u8]>>,
}

const CELL: f64 = 0.1;

impl Canopy {
    fn local(&self, v: &Vector3<f64>) -> Vector3<f64> {
        Vector3::new(v.dot(&self.along), v.dot(&self.across), v.z)
    }

    /// How likely a cell at (s, l, z) in the block holds leaves: a core from a little under the
    /// cordon to the top, thinner at the sides, a few leaves hanging low, and gaps along the row.
    fn leaf_density(&self, c: &Vector3<f64>) -> f64 {
        let h = c.z - self.cordon;
        let vertical = if h < -0.35 {
            0.0
        } else if h < -0.2 {
            0.3
        } else if h < -0.08 {
            0.65
        } else if h > self.size[2] - self.cordon - 0.15 {
            0.5
        } else {
            1.0
        };
        let lateral = 1.0 - 0.6 * ((c.y - self.size[1] / 2.0).abs() / (self.size[1] / 2.0)).powi(2);
        let gaps = 0.6 + 0.8 * hash3(self.seed, (c.x / 0.3) as i64, 17);
        (self.foliage.density * vertical * lateral * gaps).min(0.95)
    }

    /// The cells across the block, along it and up.
    fn cells(&self) -> [i64; 3] {
        self.size.map(|s| (s / CELL).ceil() as i64)
    }

    /// Index of a cell of the block, clamped into it.
    fn cell_index(&self, cell: [i64; 3]) -> usize {
        let n = self.cells();
        let c: [i64; 3] = std::array::from_fn(|k| cell[k].clamp(0, n[k] - 1));
        ((c[2] * n[1] + c[1]) * n[0] + c[0]) as usize
    }

    fn hit(&self, o: &Point3<f64>, d: &Vector3<f64>) -> Option<(f64, Vector3<f64>, Look, usize)> {
        let (lo, ld) = (self.local(&(o.coords - self.origin)), self.local(d));
        let (mut t0, mut t1) = (0.0f64, f64::MAX);
        for k in 0..3 {
            if ld[k].abs() < 1e-14 {
                if lo[k] < 0.0 || lo[k] > self.size[k] {
                    return None;
                }
                continue;
            }
            let (a, b) = ((0.0 - lo[k]) / ld[k], (self.size[k] - lo[k]) / ld[k]);
            t0 = t0.max(a.min(b));
            t1 = t1.min(a.max(b));
        }
        if t0 >= t1 {
            return None;
        }
        // 3-D DDA (Amanatides & Woo) through the cells the ray crosses inside the block.
        let p = lo + ld * (t0 + 1e-9);
        let mut cell = [0i64; 3];
        let (mut next, mut delta, mut step) = ([f64::MAX; 3], [f64::MAX; 3], [0i64; 3]);
        for k in 0..3 {
            cell[k] = (p[k] / CELL).floor() as i64;
            if ld[k].abs() > 1e-14 {
                step[k] = if ld[k] > 0.0 { 1 } else { -1 };
                let boundary = (cell[k] + i64::from(ld[k] > 0.0)) as f64 * CELL;
                next[k] = t0 + (boundary - p[k]) / ld[k];
                delta[k] = CELL / ld[k].abs();
            }
        }
        let mut t_cell = t0;
        while t_cell < t1 {
            if let Some((t, n, look)) = self.cell_hit(&lo, &ld, cell) {
                return Some((t, n, look, self.cell_index(cell)));
            }
            let k = if next[0] < next[1] {
                if next[0] < next[2] {
                    0
                } else {
                    2
                }
            } else if next[1] < next[2] {
                1
            } else {
                2
            };
            t_cell = next[k];
            next[k] += delta[k];
            cell[k] += step[k];
        }
        None
    }

    /// The nearest leaf or grape of one cell along the ray (local coordinates).
    fn cell_hit(
        &self,
        lo: &Vector3<f64>,
        ld: &Vector3<f64>,
        cell: [i64; 3],
    ) -> Option<(f64, Vector3<f64>, Look)> {
        let key = |k: i64| {
            hash_bits(
                self.seed.wrapping_mul(7919) + cell[0],
                cell[1] * 131 + cell[2],
                k,
            )
        };
        let mut draw = Draws(key(0));
        let centre = Vector3::new(
            (cell[0] as f64 + 0.5) * CELL,
            (cell[1] as f64 + 0.5) * CELL,
            (cell[2] as f64 + 0.5) * CELL,
        );
        let h = centre.z - self.cordon;
        let to_world = |v: Vector3<f64>| self.along * v.x + self.across * v.y + Vector3::z() * v.z;
        let (fruit, occupied) = (draw.next(), draw.next());
        if (-0.3..-0.02).contains(&h)
            && (centre.y - self.size[1] / 2.0).abs() < 0.15
            && fruit < self.foliage.grapes
        {
            // A cluster: three berries' worth of spheres narrowing downwards, within the cell.
            let ripeness = draw.next();
            let offset = Vector3::new(draw.next() - 0.5, draw.next() - 0.5, 0.0) * 0.02;
            let mut best: Option<(f64, Vector3<f64>)> = None;
            for (dz, radius) in [(0.02, 0.03), (-0.008, 0.026), (-0.032, 0.018)] {
                let c = centre + offset + Vector3::new(0.0, 0.0, dz);
                let w = lo - c;
                let (a, b, cc) = (
                    ld.norm_squared(),
                    w.dot(ld),
                    w.norm_squared() - radius * radius,
                );
                let disc = b * b - cc * a;
                if disc >= 0.0 {
                    let t = (-b - disc.sqrt()) / a;
                    if t > 0.0 && best.is_none_or(|(bt, _)| t < bt) {
                        best = Some((t, (w + ld * t) / radius));
                    }
                }
            }
            return best.map(|(t, n)| (t, to_world(n), Look::Grape(ripeness)));
        }
        // Most cells are empty: rule them out before working out the density.
        if occupied >= self.foliage.density * 1.4 || occupied >= self.leaf_density(&centre) {
            return None;
        }
        let second = draw.next() < 0.85;
        let mut best: Option<(f64, Vector3<f64>, Look)> = None;
        for leaf in 0..1 + i64::from(second) {
            let mut q = Draws(key(1 + leaf));
            let radius = 0.04 + 0.01 * q.next();
            let margin = (CELL / 2.0 - radius).max(0.0);
            let c = centre
                + Vector3::new(q.next() - 0.5, q.next() - 0.5, q.next() - 0.5) * 2.0 * margin;
            // Leaves face mostly sideways and up, as shoot-positioned leaves do.
            let n =
                Vector3::new(q.next() - 0.5, (q.next() - 0.5) * 2.5, 0.3 + q.next()).normalize();
            let dn = ld.dot(&n);
            if dn.abs() < 1e-9 {
                continue;
            }
            let t = (c - lo).dot(&n) / dn;
            if t <= 0.0 || best.is_some_and(|b| b.0 <= t) {
                continue;
            }
            let p = lo + ld * t - c;
            let r = p.norm();
            if r >= radius {
                continue;
            }
            // Five lobes with sinuses between them: cos 5θ as the Chebyshev polynomial T5.
            let (e1, _) = basis(&n);
            let x = p.dot(&e1) / r.max(1e-12);
            let cos5 = x * (5.0 + x * x * (-20.0 + 16.0 * x * x));
            if r < radius * (0.78 + 0.22 * cos5) {
                best = Some((
                    t,
                    to_world(n),
                    Look::Leaf(hash3(self.seed, cell[0] * 31 + cell[1], cell[2] * 7 + leaf)),
                ));
            }
        }
        best.map(|(t, n, look)| (t, facing(n, &to_world(*ld)), look))
    }
}

#[derive(Clone, Debug)]
enum Shape {
    Cylinder(Cylinder),
    Prism(Prism),
    Wire(Wire),
    Canopy(Box<Canopy>),
}

#[derive(Clone, Debug)]
struct Primitive {
    shape: Shape,
    look: Look,
    landmark: Option<u64>,
    thin: bool,
}

/// Where a ray meets a primitive, before its surface is worked out: most meetings are behind a
/// nearer one, and a shadow ray needs none of them.
struct Meeting {
    t: f64,
    /// What finding `t` already told: a prism's face; a canopy hit's normal, look and cell.
    found: Found,
}

enum Found {
    Distance,
    Face(usize),
    Canopy(Vector3<f64>, Look, usize),
}

impl Primitive {
    fn meet(&self, o: &Point3<f64>, d: &Vector3<f64>, pixel_angle: f64) -> Option<Meeting> {
        let (t, found) = match &self.shape {
            Shape::Cylinder(c) => (c.distance(o, d)?, Found::Distance),
            Shape::Prism(p) => p.entry(o, d).map(|(t, face)| (t, Found::Face(face)))?,
            Shape::Wire(w) => (w.distance(o, d, pixel_angle)?, Found::Distance),
            Shape::Canopy(c) => c
                .hit(o, d)
                .map(|(t, n, look, cell)| (t, Found::Canopy(n, look, cell)))?,
        };
        Some(Meeting { t, found })
    }

    /// The hit of `meeting` on this primitive, which is `self.prims[index]` of the scene.
    fn hit(
        &self,
        index: usize,
        o: &Point3<f64>,
        d: &Vector3<f64>,
        meeting: Meeting,
    ) -> Option<Hit> {
        let t = meeting.t;
        let mut canopy_cell = None;
        let (normal, uv, look) = match (&self.shape, meeting.found) {
            (Shape::Cylinder(c), _) => {
                let (n, uv) = c.surface(o, d, t);
                (n, uv, self.look)
            }
            (Shape::Prism(p), Found::Face(face)) => {
                let (n, uv) = p.surface(o, d, t, face);
                (n, uv, self.look)
            }
            (Shape::Wire(w), _) => {
                let (n, uv) = w.surface(o, d)?;
                (n, uv, self.look)
            }
            (Shape::Canopy(_), Found::Canopy(n, look, cell)) => {
                canopy_cell = Some((index as u32, cell));
                (n, [0.0, 0.0], look)
            }
            // A meeting found on another primitive.
            (Shape::Prism(_) | Shape::Canopy(_), _) => return None,
        };
        Some(Hit {
            t,
            normal: facing(normal, d),
            look,
            landmark: self.landmark,
            uv,
            thin: self.thin,
            canopy_cell,
        })
    }
}

/// Primitives that sit together, behind one bounding box.
#[derive(Clone, Debug)]
struct Cluster {
    min: Vector3<f64>,
    max: Vector3<f64>,
    prims: std::ops::Range<usize>,
}

impl Cluster {
    /// Whether the ray meets the box before `t_max`.
    fn reached(&self, o: &Point3<f64>, inv: &Vector3<f64>, t_max: f64) -> bool {
        let (mut t0, mut t1) = (0.0f64, t_max);
        for k in 0..3 {
            let (a, b) = ((self.min[k] - o[k]) * inv[k], (self.max[k] - o[k]) * inv[k]);
            t0 = t0.max(a.min(b));
            t1 = t1.min(a.max(b));
        }
        t0 <= t1
    }
}

/// The dressed vineyard.
pub struct Scene {
    pub dressing: Dressing,
    prims: Vec<Primitive>,
    clusters: Vec<Cluster>,
    grid_origin: Vector2<f64>,
    grid_size: [usize; 2],
    cells: Vec<Vec<u32>>,
    shadows: ShadowMap,
    /// The ground everything stands on, and the height (ENU z) nothing reaches above.
    terrain: Terrain,
    top: f64,
    /// The cluster holding each landmark's own primitives.
    landmark_cluster: std::collections::HashMap<u64, u32>,
}

/// Sunlight on the ground, a texel per 2 cm, computed a 1 m tile at a time when first looked
/// up: the sun does not move during a campaign, so the ground's shadows are traced once, not
/// for every frame.
struct ShadowMap {
    origin: Vector2<f64>,
    tiles: [usize; 2],
    lit: Vec<std::sync::OnceLock<Box<[u8]>>>,
}

const SHADOW_TEXEL: f64 = 0.02;
const SHADOW_TILE: usize = 50;

const GRID: f64 = 0.5;
/// Above every pole and cane, m over the ground.
const SCENE_TOP: f64 = 2.6;
const GRASS_CELL: f64 = 0.03;
/// Beyond this range (m) grass is drawn as a surface, not blade by blade.
const GRASS_DETAIL: f64 = 4.0;

impl Scene {
    /// The vineyard of `layout` (its landmarks already standing on `terrain`), dressed.
    pub fn new(layout: &Layout, dressing: Dressing, terrain: Terrain, seed: u64) -> Scene {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5ce4e);
        let mut builder = Builder {
            prims: Vec::new(),
            clusters: Vec::new(),
        };
        // Each row's cordon height: its trunks' median, so arms run level along the wire.
        let rows: std::collections::BTreeSet<u32> =
            layout.landmarks.iter().map(|l| l.row).collect();
        for row in rows {
            let members: Vec<usize> = (0..layout.landmarks.len())
                .filter(|&i| layout.landmarks[i].row == row)
                .collect();
            let mut heights: Vec<f64> = members
                .iter()
                .map(|&i| &layout.landmarks[i])
                .filter(|l| l.class == LandmarkClass::Trunk)
                .map(|l| l.height)
                .collect();
            heights.sort_by(f64::total_cmp);
            let cordon = heights.get(heights.len() / 2).copied().unwrap_or(0.75);
            let trunks: Vec<usize> = members
                .iter()
                .copied()
                .filter(|&i| layout.landmarks[i].class == LandmarkClass::Trunk)
                .collect();
            let tops: Vec<Vector3<f64>> = trunks
                .iter()
                .map(|&i| trunk_top(&layout.landmarks[i], cordon))
                .collect();
            for (k, &i) in trunks.iter().enumerate() {
                let l = &layout.landmarks[i];
                // The cordon arms reach half way to each neighbouring vine (not across a gap).
                let neighbour = |j: Option<usize>| {
                    j.map(|j| tops[j])
                        .filter(|p: &Vector3<f64>| (p - tops[k]).norm() < 1.6)
                };
                let arms = [
                    neighbour(k.checked_sub(1)),
                    neighbour(Some(k + 1).filter(|&j| j < tops.len())),
                ];
                builder.vine(l, tops[k], arms, &dressing, &mut rng);
                if let (Some(foliage), Some(next)) = (&dressing.foliage, arms[1]) {
                    builder.canopy(tops[k], next, l.base.z, cordon, i as i64, foliage);
                }
            }
            if let Some(height) = dressing.drip_line {
                builder.drip_line(trunks.iter().map(|&i| &layout.landmarks[i]), height);
            }
            let poles: Vec<usize> = members
                .iter()
                .copied()
                .filter(|&i| layout.landmarks[i].class == LandmarkClass::Pole)
                .collect();
            for &i in &poles {
                builder.pole(&layout.landmarks[i]);
            }
            for pair in poles.windows(2) {
                builder.wires(
                    &layout.landmarks[pair[0]],
                    &layout.landmarks[pair[1]],
                    cordon,
                    &dressing.wires,
                );
            }
        }
        Builder::into_scene(builder, dressing, terrain)
    }

    /// The nearest surface along `o + t·d` (d a unit vector): the ground wherever it is, poles,
    /// vines, wires, canopy and grass within `t_max`. `pixel_angle` (rad) widens wires to stay
    /// visible; 0 for shadow rays. For camera rays, [`View::trace`] is the faster way.
    pub fn trace(
        &self,
        o: &Point3<f64>,
        d: &Vector3<f64>,
        t_max: f64,
        pixel_angle: f64,
    ) -> Option<Hit> {
        self.trace_with(o, d, t_max, |limit| {
            self.trace_objects(o, d, limit, pixel_angle)
        })
    }

    /// Ground, then the objects `objects` finds before a limit, then grass in front of both.
    fn trace_with(
        &self,
        o: &Point3<f64>,
        d: &Vector3<f64>,
        t_max: f64,
        objects: impl FnOnce(f64) -> Option<Hit>,
    ) -> Option<Hit> {
        let mut best: Option<Hit> = None;
        let mut limit = t_max;
        if d.z > 1e-12 {
            // Nothing stands higher than the scene's top.
            limit = limit.min(((self.top - o.z) / d.z).max(0.0));
        }
        if let Some((t, gradient)) = self
            .terrain
            .intersect(o, d, limit)
            .filter(|&(t, _)| t > 0.0)
        {
            let p = o + d * t;
            best = Some(Hit {
                t,
                normal: Terrain::normal(gradient),
                look: Look::Ground,
                landmark: None,
                uv: [p.x, p.y],
                thin: false,
                canopy_cell: None,
            });
            limit = t;
        }
        if let Some(h) = objects(limit) {
            limit = h.t;
            best = Some(h);
        }
        if let Some(h) = self.trace_grass(o, d, limit) {
            best = Some(h);
        }
        best
    }

    /// Tests the primitives of cluster `c`, keeping the nearest hit before `limit`.
    fn hit_cluster(
        &self,
        c: u32,
        o: &Point3<f64>,
        d: &Vector3<f64>,
        inv: &Vector3<f64>,
        pixel_angle: f64,
        best: &mut Option<Hit>,
        limit: &mut f64,
    ) {
        let cluster = &self.clusters[c as usize];
        if !cluster.reached(o, inv, *limit) {
            return;
        }
        for index in cluster.prims.clone() {
            let prim = &self.prims[index];
            let Some(meeting) = prim.meet(o, d, pixel_angle).filter(|m| m.t < *limit) else {
                continue;
            };
            if let Some(h) = prim.hit(index, o, d, meeting) {
                *limit = h.t;
                *best = Some(h);
            }
        }
    }

    /// How many pixels landmark `id` would cover with nothing in front of it: its own primitives
    /// traced alone over the pixels its box projects to.
    pub fn silhouette_area(
        &self,
        id: u64,
        camera: &Isometry3<f64>,
        lens: &super::lens::Lens,
    ) -> u32 {
        let k = &lens.intrinsics;
        let Some(&c) = self.landmark_cluster.get(&id) else {
            return 0;
        };
        let cluster = &self.clusters[c as usize];
        let Some([u0, v0, u1, v1]) = project_box(cluster, &camera.inverse(), k) else {
            return 0;
        };
        // The box is in pinhole pixels; the lens's pixels that look into it lie within its margin.
        let margin = lens.margin().ceil();
        if u1 < -margin
            || v1 < -margin
            || u0 > k.width as f64 - 1.0 + margin
            || v0 > k.height as f64 - 1.0 + margin
        {
            return 0;
        }
        let (u0, v0) = (
            (u0 - margin).max(0.0).floor() as u32,
            (v0 - margin).max(0.0).floor() as u32,
        );
        let (u1, v1) = (
            ((u1 + margin).ceil() as u32).min(k.width - 1),
            ((v1 + margin).ceil() as u32).min(k.height - 1),
        );
        let origin = Point3::from(camera.translation.vector);
        let own: Vec<usize> = cluster
            .prims
            .clone()
            .filter(|&i| self.prims[i].landmark == Some(id))
            .collect();
        let mut area = 0;
        for v in v0..=v1 {
            for u in u0..=u1 {
                let d = (camera.rotation * lens.ray(u as usize, v as usize).0).normalize();
                let t = own
                    .iter()
                    .filter_map(|&i| self.prims[i].meet(&origin, &d, 0.0))
                    .map(|m| m.t)
                    .fold(f64::INFINITY, f64::min);
                // Below the ground it would not be seen either.
                let ground = self
                    .terrain
                    .intersect(&origin, &d, f64::INFINITY)
                    .map_or(f64::INFINITY, |(t, _)| t);
                area += u32::from(t < ground);
            }
        }
        area
    }

    /// The clusters a camera sees, binned by the 16 × 16 pixel tiles their boxes project to and
    /// sorted by distance, for tracing every pixel of one frame.
    pub fn view(
        &self,
        camera: &Isometry3<f64>,
        lens: &super::lens::Lens,
        max_range: f64,
    ) -> View<'_> {
        let k = &lens.intrinsics;
        let origin = Point3::from(camera.translation.vector);
        let to_camera = camera.inverse();
        let (tiles_x, tiles_y) = (
            (k.width as usize).div_ceil(TILE),
            (k.height as usize).div_ceil(TILE),
        );
        let mut tiles: Vec<Vec<(f64, u32)>> = vec![Vec::new(); tiles_x * tiles_y];
        // A lens's rays reach pinhole positions beyond the image: boxes that far out count too,
        // in the edge tiles, where those rays look them up.
        let margin = 2.0 + lens.margin();
        for (i, c) in self.clusters.iter().enumerate() {
            let near = (origin.coords.sup(&c.min).inf(&c.max) - origin.coords).norm();
            if near > max_range {
                continue;
            }
            let Some([u0, v0, u1, v1]) = project_box(c, &to_camera, k) else {
                continue;
            };
            let clamp_x = |u: f64| (u.max(0.0) as usize / TILE).min(tiles_x - 1);
            let clamp_y = |v: f64| (v.max(0.0) as usize / TILE).min(tiles_y - 1);
            if u1 < -margin
                || v1 < -margin
                || u0 > k.width as f64 + margin
                || v0 > k.height as f64 + margin
            {
                continue;
            }
            for ty in clamp_y(v0 - margin)..=clamp_y(v1 + margin) {
                for tx in clamp_x(u0 - margin)..=clamp_x(u1 + margin) {
                    tiles[ty * tiles_x + tx].push((near, i as u32));
                }
            }
        }
        for tile in &mut tiles {
            tile.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        }
        View {
            scene: self,
            origin,
            tiles_x,
            tiles,
        }
    }

    /// How much direct sunlight reaches the surface `hit` at `p` (0–1). The ground and grass
    /// take it from the shadow map, leaves and grapes from their canopy cell's, the rest trace
    /// a shadow ray.
    pub fn sunlight(&self, p: &Point3<f64>, hit: &Hit) -> f64 {
        let sun = self.dressing.sun;
        if let Some((prim, cell)) = hit.canopy_cell {
            return self.canopy_light(prim, cell);
        }
        if !matches!(hit.look, Look::Ground | Look::Grass(_)) {
            let start = p + sun * 2e-3;
            let blocked = self.occluded(&start, &sun, (self.top - p.z).max(0.0) / sun.z.max(0.05))
                || self.trace_grass(&start, &sun, 1.0).is_some();
            return if blocked { 0.0 } else { 1.0 };
        }
        // Where the sun's ray through p meets the ground; blades lower in the grass get less.
        let above = if let Look::Grass(_) = hit.look {
            hit.uv[0]
        } else {
            0.0
        };
        let foot = Vector2::new(p.x, p.y) - Vector2::new(sun.x, sun.y) * (above / sun.z.max(0.05));
        let top = self.dressing.grass_height;
        let in_grass = if top > 0.0 {
            0.45 + 0.55 * (above / top).clamp(0.0, 1.0)
        } else {
            1.0
        };
        let g = (foot - self.shadows.origin) / SHADOW_TEXEL - Vector2::repeat(0.5);
        let (x0, y0) = (g.x.floor(), g.y.floor());
        let (fx, fy) = (g.x - x0, g.y - y0);
        let texel = |dx: i64, dy: i64| self.lit_texel(x0 as i64 + dx, y0 as i64 + dy);
        let lit = (texel(0, 0) * (1.0 - fx) + texel(1, 0) * fx) * (1.0 - fy)
            + (texel(0, 1) * (1.0 - fx) + texel(1, 1) * fx) * fy;
        lit * in_grass
    }

    /// Sunlight in one canopy cell, traced from the cell's centre once per block, when first
    /// needed: leaves are cell-sized, so a leaf is lit or shaded as its cell is.
    fn canopy_light(&self, prim: u32, cell: usize) -> f64 {
        let Shape::Canopy(block) = &self.prims[prim as usize].shape else {
            return 1.0;
        };
        let light = block.light.get_or_init(|| {
            let n = block.cells();
            let sun = self.dressing.sun;
            let mut light = Vec::with_capacity((n[0] * n[1] * n[2]) as usize);
            for z in 0..n[2] {
                for y in 0..n[1] {
                    for x in 0..n[0] {
                        let local = Vector3::new(
                            (x as f64 + 0.5) * CELL,
                            (y as f64 + 0.5) * CELL,
                            (z as f64 + 0.5) * CELL,
                        );
                        let centre = Point3::from(
                            block.origin
                                + block.along * local.x
                                + block.across * local.y
                                + Vector3::z() * local.z,
                        );
                        // Leave the cell's own leaves behind before looking for shade.
                        let start = centre + sun * CELL * 0.9;
                        let blocked = self.occluded(
                            &start,
                            &sun,
                            (self.top - start.z).max(0.0) / sun.z.max(0.05),
                        );
                        light.push(if blocked { 0 } else { 255 });
                    }
                }
            }
            light.into_boxed_slice()
        });
        f64::from(light[cell]) / 255.0
    }

    fn lit_texel(&self, x: i64, y: i64) -> f64 {
        let map = &self.shadows;
        let n = SHADOW_TILE as i64;
        let (tx, ty) = (x.div_euclid(n), y.div_euclid(n));
        if tx < 0 || ty < 0 || tx >= map.tiles[0] as i64 || ty >= map.tiles[1] as i64 {
            return 1.0;
        }
        let tile = map.lit[ty as usize * map.tiles[0] + tx as usize].get_or_init(|| {
            let mut texels = vec![0u8; SHADOW_TILE * SHADOW_TILE];
            let sun = self.dressing.sun;
            for (k, texel) in texels.iter_mut().enumerate() {
                let (ix, iy) = (
                    tx * n + (k % SHADOW_TILE) as i64,
                    ty * n + (k / SHADOW_TILE) as i64,
                );
                let foot = Vector2::new(
                    map.origin.x + (ix as f64 + 0.5) * SHADOW_TEXEL,
                    map.origin.y + (iy as f64 + 0.5) * SHADOW_TEXEL,
                );
                let p = Point3::new(foot.x, foot.y, self.terrain.height(foot) + 1e-3);
                let blocked = self.occluded(&p, &sun, (self.top - p.z).max(0.0) / sun.z.max(0.05));
                *texel = if blocked { 0 } else { 255 };
            }
            texels.into_boxed_slice()
        });
        f64::from(tile[(y.rem_euclid(n) * n + x.rem_euclid(n)) as usize]) / 255.0
    }

    fn trace_objects(
        &self,
        o: &Point3<f64>,
        d: &Vector3<f64>,
        t_max: f64,
        pixel_angle: f64,
    ) -> Option<Hit> {
        let inv = Vector3::new(1.0 / d.x, 1.0 / d.y, 1.0 / d.z);
        let mut best: Option<Hit> = None;
        let mut limit = t_max;
        let mut recent = Recent::default();
        self.walk_grid(o, d, t_max, |cell, t_exit| {
            for &c in cell.iter().filter(|&&c| recent.first_time(c)) {
                self.hit_cluster(c, o, d, &inv, pixel_angle, &mut best, &mut limit);
            }
            limit <= t_exit
        });
        best
    }

    /// Whether any object meets the ray before `t_max`: [`Self::trace_objects`]`.is_some()` for
    /// a shadow ray, which stops at the first object met instead of looking on for the nearest.
    fn occluded(&self, o: &Point3<f64>, d: &Vector3<f64>, t_max: f64) -> bool {
        let inv = Vector3::new(1.0 / d.x, 1.0 / d.y, 1.0 / d.z);
        let mut recent = Recent::default();
        let mut blocked = false;
        self.walk_grid(o, d, t_max, |cell, _| {
            blocked = cell.iter().filter(|&&c| recent.first_time(c)).any(|&c| {
                let cluster = &self.clusters[c as usize];
                cluster.reached(o, &inv, t_max)
                    && cluster
                        .prims
                        .clone()
                        .any(|i| self.prims[i].meet(o, d, 0.0).is_some_and(|m| m.t < t_max))
            });
            blocked
        });
        blocked
    }

    /// Walks the grid cells the ray's ground track crosses up to `t_max`, calling `visit` with
    /// each cell's clusters and the ray parameter where it leaves the cell; stops when `visit`
    /// says so.
    fn walk_grid(
        &self,
        o: &Point3<f64>,
        d: &Vector3<f64>,
        t_max: f64,
        mut visit: impl FnMut(&[u32], f64) -> bool,
    ) {
        let (nx, ny) = (self.grid_size[0] as i64, self.grid_size[1] as i64);
        let extent = Vector2::new(nx as f64, ny as f64) * GRID;
        // Clip the ray to the grid's rectangle.
        let (mut t0, mut t1) = (0.0f64, t_max);
        for k in 0..2 {
            let (lo, dk) = (o[k] - self.grid_origin[k], d[k]);
            if dk.abs() < 1e-14 {
                if lo < 0.0 || lo >= extent[k] {
                    return;
                }
                continue;
            }
            let (a, b) = (-lo / dk, (extent[k] - lo) / dk);
            t0 = t0.max(a.min(b));
            t1 = t1.min(a.max(b));
        }
        if t0 > t1 {
            return;
        }
        let start = Vector2::new(
            o.x + d.x * t0 - self.grid_origin.x,
            o.y + d.y * t0 - self.grid_origin.y,
        );
        let mut cell = [
            ((start.x / GRID).floor() as i64).clamp(0, nx - 1),
            ((start.y / GRID).floor() as i64).clamp(0, ny - 1),
        ];
        let (mut next, mut delta, mut step) = ([f64::MAX; 2], [f64::MAX; 2], [0i64; 2]);
        for k in 0..2 {
            if d[k].abs() > 1e-14 {
                step[k] = if d[k] > 0.0 { 1 } else { -1 };
                let boundary = (cell[k] + i64::from(d[k] > 0.0)) as f64 * GRID;
                next[k] = t0 + (boundary - start[k]) / d[k];
                delta[k] = GRID / d[k].abs();
            }
        }
        loop {
            let k = if next[0] < next[1] { 0 } else { 1 };
            let t_exit = next[k].min(t1);
            let index = (cell[1] * nx + cell[0]) as usize;
            if visit(&self.cells[index], t_exit) || t_exit >= t1 {
                return;
            }
            next[k] += delta[k];
            cell[k] += step[k];
            if cell[k] < 0 || cell[k] >= self.grid_size[k] as i64 {
                return;
            }
        }
    }

    /// Grass: up to three blades per 3 cm cell, vertical, of random height under the season's,
    /// each standing on the ground.
    fn trace_grass(&self, o: &Point3<f64>, d: &Vector3<f64>, t_max: f64) -> Option<Hit> {
        let top = self.dressing.grass_height;
        if top <= 0.0 {
            return None;
        }
        // The part of the ray inside the layer ground ≤ z ≤ ground + top: first over the tilted
        // plane where the ray is about to cross it, then over the ground in the middle of that
        // stretch; each blade stands on the ground there continued along its gradient (the
        // relief curves little over the few metres blades are traced).
        let at = |t: f64| {
            let t = if t.is_finite() { t } else { 0.0 };
            Vector2::new(o.x + d.x * t, o.y + d.y * t)
        };
        let layer = |ground: f64| {
            let (mut t0, mut t1) = (0.0f64, t_max);
            if d.z.abs() < 1e-14 {
                if o.z < ground || o.z > ground + top {
                    return None;
                }
            } else {
                let (a, b) = ((ground - o.z) / d.z, (ground + top - o.z) / d.z);
                t0 = t0.max(a.min(b));
                t1 = t1.min(a.max(b));
            }
            (t0 < t1).then_some((t0, t1))
        };
        let (t0, t1) = layer(self.terrain.plane_height(at(t_max.min(GRASS_DETAIL))))?;
        let middle = at(0.5 * (t0 + t1));
        let (ground, gradient, _) = self.terrain.surface(middle);
        let (t0, t1) = layer(ground)?;
        let flat = Vector2::new(d.x, d.y);
        if flat.norm() < 1e-9 {
            return None;
        }
        if t0 > GRASS_DETAIL {
            // Far away blades are under a pixel: the layer reads as a surface at 60 % height.
            let t = if d.z.abs() > 1e-14 {
                ((ground + 0.6 * top - o.z) / d.z).clamp(t0, t1)
            } else {
                t0
            };
            let tone = hash3(
                (o.x + d.x * t).mul_add(50.0, 0.0) as i64,
                (o.y + d.y * t).mul_add(50.0, 0.0) as i64,
                11,
            );
            return Some(Hit {
                t,
                normal: Vector3::z(),
                look: Look::Grass(tone),
                landmark: None,
                uv: [0.6 * top, 0.0],
                thin: false,
                canopy_cell: None,
            });
        }
        let t1 = t1.min(GRASS_DETAIL);
        let p0 = Vector2::new(o.x, o.y) + flat * t0;
        let mut cell = [
            (p0.x / GRASS_CELL).floor() as i64,
            (p0.y / GRASS_CELL).floor() as i64,
        ];
        let (mut next, mut delta, mut step) = ([f64::MAX; 2], [f64::MAX; 2], [0i64; 2]);
        for k in 0..2 {
            if flat[k].abs() > 1e-14 {
                step[k] = if flat[k] > 0.0 { 1 } else { -1 };
                next[k] = t0
                    + ((cell[k] + i64::from(flat[k] > 0.0)) as f64 * GRASS_CELL - p0[k]) / flat[k];
                delta[k] = GRASS_CELL / flat[k].abs();
            }
        }
        let mut t_cell = t0;
        while t_cell < t1 {
            let mut best: Option<(f64, Vector2<f64>, f64, f64)> = None;
            for blade in 0..3 {
                let mut r = Draws(hash_bits(cell[0], cell[1], blade));
                let height = top * (0.35 + 0.65 * r.next());
                let centre = Vector2::new(
                    (cell[0] as f64 + 0.15 + 0.7 * r.next()) * GRASS_CELL,
                    (cell[1] as f64 + 0.15 + 0.7 * r.next()) * GRASS_CELL,
                );
                let radius = 0.0015 + 0.0015 * r.next();
                // The ray's ground track against the blade's circle.
                let w = Vector2::new(o.x, o.y) - centre;
                let (a, b, c) = (
                    flat.norm_squared(),
                    w.dot(&flat),
                    w.norm_squared() - radius * radius,
                );
                let disc = b * b - a * c;
                if disc < 0.0 {
                    continue;
                }
                let t = (-b - disc.sqrt()) / a;
                let foot = ground + gradient.dot(&(centre - middle));
                let above = o.z + d.z * t - foot;
                if t < t0 || t > t1 || above > height || best.is_some_and(|h| h.0 <= t) {
                    continue;
                }
                best = Some((t, (w + flat * t) / radius, r.next(), above));
            }
            if let Some((t, n, tone, above)) = best {
                let normal = facing(Vector3::new(n.x, n.y, 0.0), d);
                return Some(Hit {
                    t,
                    normal,
                    look: Look::Grass(tone),
                    landmark: None,
                    uv: [above.max(0.0), 0.0],
                    thin: false,
                    canopy_cell: None,
                });
            }
            let k = if next[0] < next[1] { 0 } else { 1 };
            t_cell = next[k];
            next[k] += delta[k];
            cell[k] += step[k];
        }
        None
    }
}

const TILE: usize = 16;

/// Clusters met in a grid cell are often met again in the next: the last few, to skip them.
struct Recent {
    clusters: [u32; 16],
    slot: usize,
}

impl Default for Recent {
    fn default() -> Self {
        Recent {
            clusters: [u32::MAX; 16],
            slot: 0,
        }
    }
}

impl Recent {
    /// Whether `c` is not among the recent clusters; it is from now on.
    fn first_time(&mut self, c: u32) -> bool {
        if self.clusters.contains(&c) {
            return false;
        }
        self.clusters[self.slot] = c;
        self.slot = (self.slot + 1) % self.clusters.len();
        true
    }
}

/// The pixel rectangle [u0, v0, u1, v1] a cluster's box projects to; the whole image when the
/// box straddles the camera plane, `None` when it is wholly behind.
fn project_box(c: &Cluster, to_camera: &Isometry3<f64>, k: &CameraIntrinsics) -> Option<[f64; 4]> {
    let (mut u0, mut v0, mut u1, mut v1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    let mut behind = 0;
    for corner in 0..8 {
        let pick = |bit: usize, axis: usize| {
            if corner >> bit & 1 == 1 {
                c.max[axis]
            } else {
                c.min[axis]
            }
        };
        let p = to_camera * Point3::new(pick(0, 0), pick(1, 1), pick(2, 2));
        if p.z < 0.02 {
            behind += 1;
            continue;
        }
        let (u, v) = (k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy);
        (u0, v0, u1, v1) = (u0.min(u), v0.min(v), u1.max(u), v1.max(v));
    }
    match behind {
        8 => None,
        0 => Some([u0, v0, u1, v1]),
        _ => Some([0.0, 0.0, k.width as f64, k.height as f64]),
    }
}

/// One camera's view of the scene (see [`Scene::view`]).
pub struct View<'a> {
    scene: &'a Scene,
    origin: Point3<f64>,
    tiles_x: usize,
    /// Per tile: (distance to the cluster's box, cluster), nearest first.
    tiles: Vec<Vec<(f64, u32)>>,
}

impl View<'_> {
    /// The nearest surface along the unit ray `d`, which a pinhole camera would put at `pinhole`
    /// (px; the tiles were binned by pinhole projection).
    pub fn trace(
        &self,
        pinhole: [f64; 2],
        d: &Vector3<f64>,
        t_max: f64,
        pixel_angle: f64,
    ) -> Option<Hit> {
        let scene = self.scene;
        let tiles_y = self.tiles.len() / self.tiles_x;
        let tile = |p: f64, n: usize| (p.max(0.0) as usize / TILE).min(n - 1);
        let list =
            &self.tiles[tile(pinhole[1], tiles_y) * self.tiles_x + tile(pinhole[0], self.tiles_x)];
        scene.trace_with(&self.origin, d, t_max, |mut limit| {
            let inv = Vector3::new(1.0 / d.x, 1.0 / d.y, 1.0 / d.z);
            let mut best = None;
            for &(near, c) in list {
                if near >= limit {
                    break;
                }
                scene.hit_cluster(c, &self.origin, d, &inv, pixel_angle, &mut best, &mut limit);
            }
            best
        })
    }
}

/// Where a trunk reaches the cordon: its axis at cordon height, a little jitter.
fn trunk_top(l: &super::layout::SimLandmark, cordon: f64) -> Vector3<f64> {
    let jitter = 0.03 * (hash3(l.id as i64, 3, 5) - 0.5);
    l.base + l.axis * ((cordon + jitter) / l.axis.z)
}

struct Builder {
    prims: Vec<Primitive>,
    clusters: Vec<Cluster>,
}

impl Builder {
    /// Adds the primitives pushed by `add` as one cluster.
    fn cluster(&mut self, add: impl FnOnce(&mut Vec<Primitive>)) {
        let start = self.prims.len();
        add(&mut self.prims);
        if self.prims.len() == start {
            return;
        }
        let (mut min, mut max) = (Vector3::repeat(f64::MAX), Vector3::repeat(f64::MIN));
        for p in &self.prims[start..] {
            let (lo, hi) = bounds(&p.shape);
            min = min.inf(&lo);
            max = max.sup(&hi);
        }
        self.clusters.push(Cluster {
            min,
            max,
            prims: start..self.prims.len(),
        });
    }

    /// A trunk (thicker at the base, twisting, in four stacked pieces that lean a little each
    /// way) with its cordon arms and spurs or canes.
    fn vine(
        &mut self,
        l: &super::layout::SimLandmark,
        top: Vector3<f64>,
        arms: [Option<Vector3<f64>>; 2],
        dressing: &Dressing,
        rng: &mut ChaCha8Rng,
    ) {
        let pieces = 4;
        let mut points = vec![l.base - l.axis * 0.05];
        for k in 1..=pieces {
            let f = k as f64 / pieces as f64;
            let w = dressing.trunk_wobble;
            let wobble = if k < pieces {
                Vector3::new(rng.gen_range(-w..w), rng.gen_range(-w..w), 0.0)
            } else {
                Vector3::zeros()
            };
            points.push(l.base + (top - l.base) * f + wobble);
        }
        self.cluster(|prims| {
            for (k, pair) in points.windows(2).enumerate() {
                let radius = l.radius * (1.25 - 0.5 * k as f64 / pieces as f64);
                prims.push(cylinder(
                    pair[0],
                    pair[1] + (pair[1] - pair[0]).normalize() * radius * 0.5,
                    radius,
                    Look::Bark,
                    Some(l.id),
                    false,
                ));
            }
        });
        if !dressing.vine_arms {
            return;
        }
        for end in arms.into_iter().flatten() {
            let mid = top + (end - top) * 0.5;
            let along = (mid - top).normalize();
            let length = (mid - top).norm();
            // Spurs (winter) or green shoots (summer) every 15–25 cm along the arm.
            let mut roots = Vec::new();
            let mut s = 0.08;
            while s < length {
                roots.push(top + along * s + Vector3::new(0.0, 0.0, 0.012));
                s += rng.gen_range(0.15..0.25);
            }
            let summer = dressing.foliage.is_some();
            // The arms are the cordon, not the trunk: not in the trunk's mask.
            self.cluster(|prims| {
                prims.push(cylinder(top, mid, 0.016, Look::Bark, None, false));
                for root in &roots {
                    let (tip, radius, look) = if summer {
                        (
                            root + Vector3::new(
                                rng.gen_range(-0.2..0.2),
                                rng.gen_range(-0.2..0.2),
                                rng.gen_range(0.7..1.0),
                            ),
                            0.005,
                            Look::Shoot,
                        )
                    } else {
                        (
                            root + Vector3::new(
                                rng.gen_range(-0.02..0.02),
                                rng.gen_range(-0.02..0.02),
                                rng.gen_range(0.04..0.09),
                            ),
                            0.007,
                            Look::Bark,
                        )
                    };
                    prims.push(cylinder(*root, tip, radius, look, None, true));
                }
            });
        }
    }

    fn pole(&mut self, l: &super::layout::SimLandmark) {
        let a = l.base - l.axis * 0.05;
        let shape = match l.material {
            Material::Concrete => {
                let across = Vector3::z()
                    .cross(&l.axis)
                    .try_normalize(1e-9)
                    .unwrap_or_else(Vector3::x);
                let spin = hash3(l.id as i64, 1, 1) * std::f64::consts::FRAC_PI_2;
                let e1 = nalgebra::UnitQuaternion::from_axis_angle(
                    &nalgebra::Unit::new_normalize(l.axis),
                    spin,
                ) * across;
                Shape::Prism(Prism {
                    a,
                    frame: [l.axis, e1, l.axis.cross(&e1)],
                    length: l.height + 0.05,
                    half: l.radius * 0.85,
                })
            }
            _ => Shape::Cylinder(Cylinder {
                a,
                axis: l.axis,
                length: l.height + 0.05,
                radius: l.radius,
            }),
        };
        self.cluster(|prims| {
            prims.push(Primitive {
                shape,
                look: Look::Pole(l.material),
                landmark: Some(l.id),
                thin: false,
            })
        });
    }

    /// A drip line along one row's trunks (in row order), `height` over each trunk's foot,
    /// hung a few centimetres to one side: not part of any landmark.
    fn drip_line<'l>(
        &mut self,
        trunks: impl Iterator<Item = &'l super::layout::SimLandmark>,
        height: f64,
    ) {
        let feet: Vec<Vector3<f64>> = trunks.map(|l| l.base + Vector3::z() * height).collect();
        for pair in feet.windows(2) {
            let across = Vector3::z()
                .cross(&(pair[1] - pair[0]))
                .try_normalize(1e-9)
                .unwrap_or_else(Vector3::y)
                * 0.04;
            self.cluster(|prims| {
                prims.push(cylinder(
                    pair[0] + across,
                    pair[1] + across,
                    0.008,
                    Look::Pipe,
                    None,
                    true,
                ))
            });
        }
    }

    /// The trellis wires between two neighbouring poles, each at its height on the poles' axes.
    fn wires(
        &mut self,
        a: &super::layout::SimLandmark,
        b: &super::layout::SimLandmark,
        cordon: f64,
        heights: &[f64],
    ) {
        let ends: Vec<(Vector3<f64>, Vector3<f64>)> = heights
            .iter()
            .map(|h| cordon + h)
            .filter(|&z| z <= a.height.min(b.height) * a.axis.z.min(b.axis.z))
            .map(|z| {
                (
                    a.base + a.axis * (z / a.axis.z),
                    b.base + b.axis * (z / b.axis.z),
                )
            })
            .collect();
        // In pieces of about a metre, so that each piece's box stays small on screen.
        let pieces = ((b.base - a.base).norm().ceil() as usize).max(1);
        for k in 0..pieces {
            let (f0, f1) = (k as f64 / pieces as f64, (k + 1) as f64 / pieces as f64);
            self.cluster(|prims| {
                for (pa, pb) in &ends {
                    let wire = Wire {
                        a: pa + (pb - pa) * f0,
                        b: pa + (pb - pa) * f1,
                        radius: 0.0012,
                    };
                    prims.push(Primitive {
                        shape: Shape::Wire(wire),
                        look: Look::Wire,
                        landmark: None,
                        thin: true,
                    });
                }
            });
        }
    }

    /// The canopy over the cordon (`cordon` m above the ground at `ground` m) from one vine's top
    /// to the next.
    fn canopy(
        &mut self,
        from: Vector3<f64>,
        to: Vector3<f64>,
        ground: f64,
        cordon: f64,
        seed: i64,
        foliage: &Foliage,
    ) {
        let flat = Vector3::new(to.x - from.x, to.y - from.y, 0.0);
        let length = flat.norm();
        if length < 0.1 {
            return;
        }
        let along = flat / length;
        let across = Vector3::z().cross(&along);
        let (half, floor, top) = (0.32, (cordon - 0.4).max(0.1), cordon + 1.05);
        let origin = Vector3::new(from.x, from.y, ground + floor) - across * half;
        let block = Canopy {
            origin,
            along,
            across,
            size: [length, 2.0 * half, top - floor],
            cordon: cordon - floor,
            seed,
            foliage: foliage.clone(),
            light: std::sync::OnceLock::new(),
        };
        self.cluster(|prims| {
            prims.push(Primitive {
                shape: Shape::Canopy(Box::new(block)),
                look: Look::Leaf(0.0),
                landmark: None,
                thin: false,
            })
        });
    }

    fn into_scene(self, dressing: Dressing, terrain: Terrain) -> Scene {
        let (mut min, mut max) = (Vector2::repeat(f64::MAX), Vector2::repeat(f64::MIN));
        for c in &self.clusters {
            min = min.inf(&c.min.xy());
            max = max.sup(&c.max.xy());
        }
        if self.clusters.is_empty() {
            (min, max) = (Vector2::zeros(), Vector2::repeat(GRID));
        }
        let origin = min - Vector2::repeat(GRID);
        let size = [
            ((max.x - origin.x) / GRID).ceil() as usize + 1,
            ((max.y - origin.y) / GRID).ceil() as usize + 1,
        ];
        let mut cells = vec![Vec::new(); size[0] * size[1]];
        for (i, c) in self.clusters.iter().enumerate() {
            let lo = ((c.min.xy() - origin) / GRID).map(|v| v.floor() as usize);
            let hi = ((c.max.xy() - origin) / GRID).map(|v| v.floor() as usize);
            for y in lo.y..=hi.y.min(size[1] - 1) {
                for x in lo.x..=hi.x.min(size[0] - 1) {
                    cells[y * size[0] + x].push(i as u32);
                }
            }
        }
        // Shadows fall up to (tallest object) / tan(sun elevation) beyond the objects.
        let reach = SCENE_TOP / dressing.sun.z.max(0.2)
            * Vector2::new(dressing.sun.x, dressing.sun.y).norm();
        let shadow_origin = origin - Vector2::repeat(reach);
        let span = (max - shadow_origin) + Vector2::repeat(reach + GRID);
        let tiles = [
            (span.x / (SHADOW_TEXEL * SHADOW_TILE as f64)).ceil() as usize,
            (span.y / (SHADOW_TEXEL * SHADOW_TILE as f64)).ceil() as usize,
        ];
        let lit = (0..tiles[0] * tiles[1])
            .map(|_| std::sync::OnceLock::new())
            .collect();
        let shadows = ShadowMap {
            origin: shadow_origin,
            tiles,
            lit,
        };
        let mut landmark_cluster = std::collections::HashMap::new();
        for (i, c) in self.clusters.iter().enumerate() {
            if let Some(id) = self.prims[c.prims.clone()].iter().find_map(|p| p.landmark) {
                landmark_cluster.insert(id, i as u32);
            }
        }
        let top = terrain.highest_over(shadow_origin, shadow_origin + span) + SCENE_TOP;
        Scene {
            dressing,
            prims: self.prims,
            clusters: self.clusters,
            grid_origin: origin,
            grid_size: size,
            cells,
            shadows,
            terrain,
            top,
            landmark_cluster,
        }
    }
}

fn cylinder(
    a: Vector3<f64>,
    b: Vector3<f64>,
    radius: f64,
    look: Look,
    landmark: Option<u64>,
    thin: bool,
) -> Primitive {
    let length = (b - a).norm();
    Primitive {
        shape: Shape::Cylinder(Cylinder {
            a,
            axis: (b - a) / length,
            length,
            radius,
        }),
        look,
        landmark,
        thin,
    }
}

/// An axis-aligned box around a shape.
fn bounds(shape: &Shape) -> (Vector3<f64>, Vector3<f64>) {
    let around = |a: Vector3<f64>, b: Vector3<f64>, r: f64| {
        (
            a.inf(&b) - Vector3::repeat(r),
            a.sup(&b) + Vector3::repeat(r),
        )
    };
    match shape {
        Shape::Cylinder(c) => around(c.a, c.a + c.axis * c.length, c.radius),
        Shape::Prism(p) => around(
            p.a,
            p.a + p.frame[0] * p.length,
            p.half * std::f64::consts::SQRT_2,
        ),
        // Wires are widened on screen: give the box room for that (a pixel at 12 m).
        Shape::Wire(w) => around(w.a, w.b, 0.02),
        Shape::Canopy(c) => {
            let corners = (0..8).map(|k| {
                c.origin
                    + c.along * c.size[0] * f64::from(k & 1)
                    + c.across * c.size[1] * f64::from((k >> 1) & 1)
                    + Vector3::z() * c.size[2] * f64::from(k >> 2)
            });
            corners.fold(
                (Vector3::repeat(f64::MAX), Vector3::repeat(f64::MIN)),
                |(lo, hi), p| (lo.inf(&p), hi.sup(&p)),
            )
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geo::Geodetic;
    use crate::sim::layout::SimLandmark;

    fn landmark(id: u64, class: LandmarkClass, x: f64, y: f64, height: f64) -> SimLandmark {
        let (radius, material) = if class == LandmarkClass::Pole {
            (0.05, Material::Wood)
        } else {
            (0.04, Material::Vine)
        };
        SimLandmark {
            id,
            class,
            row: 0,
            base: Vector3::new(x, y, 0.0),
            axis: Vector3::z(),
            height,
            radius,
            material,
        }
    }

    fn layout(landmarks: Vec<SimLandmark>) -> Layout {
        let datum = Geodetic {
            lat: 44.5,
            lon: 11.35,
            alt: 0.0,
        };
        Layout::of_landmarks(datum, landmarks)
    }

    /// Share of horizontal rays from 3 m in front of landmark `id` (at x = `x`) that end on it.
    fn seen_at(scene: &Scene, id: u64, x: f64, z: f64) -> f64 {
        let n = 200;
        let hits = (0..n)
            .filter(|k| {
                let dx = (*k as f64 / n as f64 - 0.5) * 0.06;
                let d = Vector3::new(dx, 3.0, 0.0).normalize();
                scene
                    .trace(&Point3::new(x, -3.0, z), &d, 10.0, 0.0)
                    .and_then(|h| h.landmark)
                    == Some(id)
            })
            .count();
        hits as f64 / n as f64
    }

    fn seen(scene: &Scene, id: u64, z: f64) -> f64 {
        seen_at(scene, id, 0.0, z)
    }

    #[test]
    fn tall_grass_hides_the_base_of_a_pole_and_nothing_above_it() {
        let poles = layout(vec![landmark(0, LandmarkClass::Pole, 0.0, 0.0, 2.0)]);
        let mut dressing = Dressing::bare(false);
        dressing.grass_height = 0.2;
        let scene = Scene::new(&poles, dressing, Terrain::flat(), 1);
        // Blades are 35–100 % of 20 cm: 3 m of them hide most of the pole's first 5 cm...
        assert!(seen(&scene, 0, 0.05) < 0.2, "{}", seen(&scene, 0, 0.05));
        // ...and nothing above the tallest blade.
        assert_eq!(seen(&scene, 0, 0.25), 1.0);
        let bare = Scene::new(&poles, Dressing::bare(false), Terrain::flat(), 1);
        assert_eq!(seen(&bare, 0, 0.05), 1.0);
    }

    #[test]
    fn the_canopy_hides_the_top_of_a_trunk_more_than_its_foot() {
        // A row of vines along x, 1 m apart.
        let vines = layout(
            (0..41)
                .map(|k| landmark(k, LandmarkClass::Trunk, k as f64, 0.0, 0.75))
                .collect(),
        );
        // Averaged over 39 vines and four heights in each band.
        let mean = |scene: &Scene, heights: [f64; 4]| {
            let samples: Vec<f64> = (1..40)
                .flat_map(|k| heights.map(|z| seen_at(scene, k, k as f64, z)))
                .collect();
            samples.iter().sum::<f64>() / samples.len() as f64
        };
        let (feet, tops) = ([0.12, 0.16, 0.2, 0.24], [0.62, 0.66, 0.7, 0.74]);
        let summer = Scene::new(&vines, Dressing::of(Season::August), Terrain::flat(), 1);
        let (foot, top) = (mean(&summer, feet), mean(&summer, tops));
        // Measured: the feet 100 % seen, the tops 76 % (the fruit zone is open, as growers
        // strip its leaves, but grapes and hanging leaves take a quarter).
        assert!(foot > 0.95, "foot {foot}");
        assert!(top < 0.85, "top {top}");
        let winter = Scene::new(&vines, Dressing::of(Season::February), Terrain::flat(), 1);
        assert!(
            mean(&winter, tops) > 0.9,
            "bare in winter: {}",
            mean(&winter, tops)
        );
    }

    #[test]
    fn a_pole_casts_its_shadow_away_from_the_sun() {
        let pole = layout(vec![landmark(0, LandmarkClass::Pole, 0.0, 0.0, 2.0)]);
        let scene = Scene::new(
            &pole,
            Dressing {
                grass_height: 0.0,
                ..Dressing::of(Season::August)
            },
            Terrain::flat(),
            1,
        );
        let sun = scene.dressing.sun;
        let away = -Vector2::new(sun.x, sun.y).normalize();
        let ground = scene
            .trace(&Point3::new(0.0, 0.0, 1.0), &-Vector3::z(), 5.0, 0.0)
            .expect("the ground below");
        // A 2 m pole at 55.4° elevation: a shadow 2 / tan(55.4°) = 1.38 m long.
        for (distance, lit) in [(0.5, 0.0), (1.2, 0.0), (1.6, 1.0)] {
            let p = away * distance;
            assert_eq!(
                scene.sunlight(&Point3::new(p.x, p.y, 0.0), &ground),
                lit,
                "{distance} m along the shadow"
            );
        }
        let side = Vector2::new(-away.y, away.x) * 0.3 + away * 0.5;
        assert_eq!(
            scene.sunlight(&Point3::new(side.x, side.y, 0.0), &ground),
            1.0
        );
    }

    #[test]
    fn a_wire_shows_as_an_unbroken_thin_line() {
        let mut posts = layout(vec![
            landmark(0, LandmarkClass::Pole, -3.0, 0.0, 2.0),
            landmark(1, LandmarkClass::Pole, 3.0, 0.0, 2.0),
        ]);
        posts
            .landmarks
            .push(landmark(2, LandmarkClass::Trunk, 0.0, 5.0, 0.75));
        let mut dressing = Dressing::bare(false);
        dressing.wires = vec![0.35];
        let scene = Scene::new(&posts, dressing, Terrain::flat(), 1);
        // The wire runs along x at z = cordon + 0.35 = 1.1 m; rays 5 m away, a pixel of 2 mrad.
        let pixel = 0.002;
        let origin = Point3::new(0.0, -5.0, 1.1);
        for k in -100..100 {
            let d = Vector3::new(k as f64 * pixel, 1.0, 0.0).normalize();
            let hit = scene.trace(&origin, &d, 20.0, pixel).expect("the wire");
            assert!(
                hit.look == Look::Wire && hit.thin && hit.landmark.is_none(),
                "column {k}: {hit:?}"
            );
        }
    }
}
