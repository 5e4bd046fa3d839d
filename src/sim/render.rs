//! The RGB-D renderer: ray casts the dressed vineyard ([`Scene`]) from the camera, giving the
//! colour image, the depth aligned to it and the instance mask (landmark id per pixel) of every
//! visible pole and trunk. Deterministic (no randomness here; sensor noise is added by the
//! caller) and parallel over image rows with rayon.
//!
//! Light: in sun a direct term with hard shadows (a shadow ray per pixel towards the sun) over a
//! dim sky term; under clouds a flat sky light from above and no shadows.

use image::RgbImage;
use nalgebra::{Isometry3, Point3, Vector3};
use rayon::prelude::*;

use super::layout::Material;
use super::lens;
use super::scene::{hash3, value_noise, Hit, Look, Scene};

/// One rendered frame.
pub struct Frame {
    pub color: RgbImage,
    /// Distance along the optical axis, m; `f32::INFINITY` for sky.
    pub depth: Vec<f32>,
    /// Landmark id + 1 per pixel, 0 where no landmark is seen.
    pub instance: Vec<u32>,
    /// Pixels on structures thinner than the depth camera resolves (wires, spurs, shoots).
    pub thin: Vec<bool>,
}

/// How surfaces, sky and light look beyond the scene's geometry. [`Palette::default`] is the
/// campaign's own look; domain randomisation ([`super::randomise`]) draws others for detector
/// training. Colours are multipliers on the default ones unless said otherwise.
#[derive(Clone, Debug, PartialEq)]
pub struct Palette {
    pub bark: [f64; 3],
    pub metal: [f64; 3],
    pub wood: [f64; 3],
    pub concrete: [f64; 3],
    /// Leaves and green shoots.
    pub foliage: [f64; 3],
    pub grass: [f64; 3],
    /// The colour of bare soil (not a multiplier).
    pub soil: [f64; 3],
    /// How much of the ground is bare soil beyond the season's own patches: 0 none, 1 all
    /// (tilled); grass blades take the soil's colour in proportion.
    pub bare_ground: f64,
    /// Multipliers on the direct sunlight and on the sky's diffuse light.
    pub sunlight: f64,
    pub skylight: f64,
    /// The sky and what stands on the horizon; `None`: the season's sky over a treeline.
    pub backdrop: Option<Backdrop>,
}

impl Default for Palette {
    fn default() -> Self {
        Palette {
            bark: [1.0; 3],
            metal: [1.0; 3],
            wood: [1.0; 3],
            concrete: [1.0; 3],
            foliage: [1.0; 3],
            grass: [1.0; 3],
            soil: [0.42, 0.34, 0.26],
            bare_ground: 0.0,
            sunlight: 1.0,
            skylight: 1.0,
            backdrop: None,
        }
    }
}

/// A sky from `zenith` to `horizon` colour with `clouds` of contrast, over a skyline of
/// blocks — buildings (flat tops), hedges and trees (ragged tops) — up to `height` rad above
/// the horizon, in colours picked from `colours` by a hash of `seed`.
#[derive(Clone, Debug, PartialEq)]
pub struct Backdrop {
    pub zenith: [f64; 3],
    pub horizon: [f64; 3],
    pub clouds: f64,
    pub height: f64,
    pub colours: [[f64; 3]; 4],
    pub seed: i64,
}

impl Backdrop {
    fn colour(&self, dir: &Vector3<f64>) -> [f64; 3] {
        let up = dir.z.max(0.0);
        let azimuth = dir.y.atan2(dir.x);
        // Blocks of about 5° of azimuth, each its own height, kind and colour.
        let block = (azimuth * 12.0).floor() as i64;
        let (h, kind, pick) = (
            hash3(block, 1, self.seed),
            hash3(block, 2, self.seed),
            hash3(block, 3, self.seed),
        );
        let ragged = kind > 0.4;
        let top = self.height
            * h
            * if ragged {
                0.6 + 0.4 * value_noise(azimuth * 150.0, 0.0, self.seed + 4)
            } else {
                1.0
            };
        if up < top {
            let c = self.colours[((pick * 4.0) as usize).min(3)];
            let texture = if ragged {
                0.75 + 0.35 * hash3((azimuth * 900.0) as i64, (up * 900.0) as i64, self.seed)
            } else {
                0.9 + 0.1 * hash3((azimuth * 60.0) as i64, (up * 60.0) as i64, self.seed)
            };
            return c.map(|v| v * texture);
        }
        let f = up.sqrt().min(1.0);
        let cloud = self.clouds
            * (value_noise(azimuth * 6.0, up * 10.0, self.seed + 8) - 0.5
                + 0.5 * value_noise(azimuth * 25.0, up * 40.0, self.seed + 9));
        std::array::from_fn(|c| self.horizon[c] * (1.0 - f) + self.zenith[c] * f + cloud)
    }
}

fn tint(c: [f64; 3], by: [f64; 3]) -> [f64; 3] {
    [c[0] * by[0], c[1] * by[1], c[2] * by[2]]
}

fn material_colour(m: Material, along: f64, around: f64) -> [f64; 3] {
    let n = hash3((along * 40.0) as i64, (around * 12.0) as i64, 0);
    match m {
        Material::Concrete => {
            // Soil splashed on the lowest 30 cm.
            let dirt = if along < 0.3 {
                0.8 + 0.2 * along / 0.3
            } else {
                1.0
            };
            [
                (0.62 + 0.08 * n) * dirt,
                (0.61 + 0.08 * n) * dirt,
                (0.58 + 0.08 * n) * dirt * 0.97,
            ]
        }
        Material::Wood => {
            let grain = 0.5 + 0.5 * (around * 9.0 + 3.0 * hash3((along * 3.0) as i64, 7, 0)).sin();
            [0.45 + 0.1 * grain, 0.32 + 0.08 * grain, 0.2 + 0.05 * grain]
        }
        Material::Metal => [0.7 + 0.05 * n, 0.72 + 0.05 * n, 0.74 + 0.05 * n],
        Material::Vine => bark(along, around),
    }
}

/// Dark, fissured vine bark whose furrows twist around the trunk.
fn bark(along: f64, around: f64) -> [f64; 3] {
    let furrow =
        ((around * 5.0 + along * 4.0 + 2.0 * hash3((along * 8.0) as i64, 3, 1)).sin() * 0.5 + 0.5)
            .powi(3);
    let n = hash3((along * 60.0) as i64, (around * 10.0) as i64, 2);
    let v = 0.85 - 0.45 * furrow + 0.15 * n;
    [0.31 * v, 0.25 * v, 0.2 * v]
}

struct Light<'p> {
    palette: &'p Palette,
    sunny: bool,
    sun: Vector3<f64>,
    grass: [f64; 3],
    soil: [f64; 3],
    yellowing: f64,
    berry: [f64; 3],
    ripe: f64,
}

impl Light<'_> {
    fn of<'p>(scene: &Scene, palette: &'p Palette) -> Light<'p> {
        let d = &scene.dressing;
        // Dormant winter grass, spring green, summer dry, early autumn green again.
        let grass = match (d.sunny, d.foliage.is_some(), d.grass_height > 0.1) {
            (false, false, _) => [0.45, 0.46, 0.28],
            (true, false, _) => [0.32, 0.52, 0.2],
            (true, true, _) => [0.5, 0.5, 0.26],
            (false, true, _) => [0.34, 0.47, 0.22],
        };
        let (yellowing, berry, ripe) = d
            .foliage
            .as_ref()
            .map_or((0.0, [0.0; 3], 0.0), |f| (f.yellowing, f.berry, f.ripe));
        Light {
            palette,
            sunny: d.sunny,
            sun: d.sun,
            grass: tint(grass, palette.grass),
            soil: palette.soil,
            yellowing,
            berry,
            ripe,
        }
    }

    fn base_colour(&self, hit: &Hit, p: &Point3<f64>) -> [f64; 3] {
        let palette = self.palette;
        match hit.look {
            Look::Pole(m) => {
                let by = match m {
                    Material::Concrete => palette.concrete,
                    Material::Wood => palette.wood,
                    Material::Metal => palette.metal,
                    Material::Vine => palette.bark,
                };
                tint(material_colour(m, hit.uv[0], hit.uv[1]), by)
            }
            Look::Bark => tint(bark(hit.uv[0], hit.uv[1]), palette.bark),
            Look::Shoot => tint([0.36, 0.4, 0.2], palette.foliage),
            Look::Wire => [0.5, 0.52, 0.55],
            Look::Pipe => [0.05, 0.05, 0.055],
            Look::Leaf(tone) => {
                let leaf = if tone < self.yellowing {
                    [0.55 + 0.1 * tone, 0.5, 0.16]
                } else {
                    [0.16 + 0.1 * tone, 0.34 + 0.14 * tone, 0.09 + 0.05 * tone]
                };
                tint(leaf, palette.foliage)
            }
            Look::Grape(ripeness) => {
                // Berries: bumps on the cluster; clusters still turning are greener.
                let n = hash3(
                    (hit.normal.x * 6.0) as i64,
                    (hit.normal.y * 6.0) as i64,
                    (hit.normal.z * 6.0) as i64,
                );
                let k = 0.75 + 0.5 * n;
                let green = [0.42, 0.48, 0.2];
                let turned = ((self.ripe - ripeness) * 4.0 + 0.5).clamp(0.0, 1.0);
                std::array::from_fn(|c| (green[c] * (1.0 - turned) + self.berry[c] * turned) * k)
            }
            Look::Grass(tone) => {
                let k = 0.7 + 0.5 * tone;
                let bare = 0.6 * palette.bare_ground;
                std::array::from_fn(|c| (self.grass[c] * (1.0 - bare) + self.soil[c] * bare) * k)
            }
            Look::Ground => {
                // Patches of soil among the grass.
                let patch = value_noise(p.x * 1.5, p.y * 1.5, 9) * 0.6
                    + 0.4 * hash3((p.x * 40.0) as i64, (p.y * 40.0) as i64, 4);
                let patch = patch + palette.bare_ground * (1.0 - patch);
                let mix = |a: f64, b: f64| a * (1.0 - patch) + b * patch;
                [
                    mix(self.grass[0], self.soil[0]),
                    mix(self.grass[1], self.soil[1]),
                    mix(self.grass[2], self.soil[2]),
                ]
            }
        }
    }

    /// The light reaching a surface point and scattered back towards the camera.
    fn shade(&self, scene: &Scene, hit: &Hit, p: &Point3<f64>, dir: &Vector3<f64>) -> [f64; 3] {
        let base = self.base_colour(hit, p);
        let n = hit.normal;
        let two_sided = matches!(hit.look, Look::Leaf(_) | Look::Grass(_));
        let intensity = if self.sunny {
            let cos = n.dot(&self.sun);
            let facing = if two_sided {
                cos.abs() * if cos < 0.0 { 0.45 } else { 1.0 }
            } else {
                cos.max(0.0)
            };
            let lit = if facing > 0.0 {
                scene.sunlight(&(p + n * 1e-3), hit)
            } else {
                0.0
            };
            let specular = if matches!(hit.look, Look::Pole(Material::Metal)) {
                let h = (self.sun - dir).normalize();
                0.6 * n.dot(&h).max(0.0).powi(40)
            } else {
                0.0
            };
            self.palette.skylight * (0.32 + 0.12 * n.z.max(0.0))
                + self.palette.sunlight * lit * (0.85 * facing + specular)
        } else {
            self.palette.skylight * (0.62 + 0.25 * (0.5 + 0.5 * n.z))
        };
        base.map(|c| c * intensity)
    }
}

fn sky(sunny: bool, dir: &Vector3<f64>) -> [f64; 3] {
    let up = dir.z.max(0.0);
    // A treeline along the horizon, a degree or three high, beyond the depth camera's range.
    let azimuth = dir.y.atan2(dir.x);
    let treeline = 0.02
        + 0.03 * (0.5 + 0.5 * (azimuth * 7.0).sin() * (azimuth * 3.0).cos())
        + 0.01 * hash3((azimuth * 200.0) as i64, 0, 5);
    if up < treeline {
        let shade = 0.7 + 0.3 * hash3((azimuth * 400.0) as i64, (up * 800.0) as i64, 6);
        return [0.16 * shade, 0.24 * shade, 0.13 * shade];
    }
    if sunny {
        [0.55 + 0.2 * (1.0 - up), 0.7 + 0.15 * (1.0 - up), 0.95]
    } else {
        let cloud = 0.06 * value_noise(azimuth * 8.0, up * 14.0, 8)
            + 0.03 * value_noise(azimuth * 30.0, up * 50.0, 12);
        [0.76 + cloud, 0.78 + cloud, 0.8 + cloud]
    }
}

/// Renders the view of `camera` (the optical frame's pose in ENU) through the lens `k` (its
/// plumb-bob distortion included); objects farther than `max_range` are not drawn.
pub fn render(scene: &Scene, camera: &Isometry3<f64>, lens: &lens::Lens, max_range: f64) -> Frame {
    render_with(scene, camera, lens, max_range, &Palette::default())
}

/// [`render`] in the colours and light of `palette`.
pub fn render_with(
    scene: &Scene,
    camera: &Isometry3<f64>,
    lens: &lens::Lens,
    max_range: f64,
    palette: &Palette,
) -> Frame {
    let k = &lens.intrinsics;
    let origin = Point3::from(camera.translation.vector);
    let view = scene.view(camera, lens, max_range);
    let light = Light::of(scene, palette);
    let pixel_angle = 1.0 / k.fx;
    let (w, h) = (k.width as usize, k.height as usize);
    let mut color = vec![0u8; w * h * 3];
    let mut depth = vec![f32::INFINITY; w * h];
    let mut instance = vec![0u32; w * h];
    let mut thin = vec![false; w * h];
    color
        .par_chunks_mut(w * 3)
        .zip(depth.par_chunks_mut(w))
        .zip(instance.par_chunks_mut(w))
        .zip(thin.par_chunks_mut(w))
        .enumerate()
        .for_each(|(v, (((crow, drow), irow), trow))| {
            for u in 0..w {
                // Pixel centres at integer coordinates, as CameraInfo's cx, cy assume.
                let &(ray_cam, pinhole) = lens.ray(u, v);
                let dir = (camera.rotation * ray_cam).normalize();
                let rgb = match view.trace(pinhole, &dir, max_range, pixel_angle) {
                    None => palette
                        .backdrop
                        .as_ref()
                        .map_or_else(|| sky(light.sunny, &dir), |b| b.colour(&dir)),
                    Some(hit) => {
                        let p = origin + dir * hit.t;
                        irow[u] = hit.landmark.map_or(0, |id| id as u32 + 1);
                        trow[u] = hit.thin;
                        drow[u] = (hit.t * ray_cam.z / ray_cam.norm()) as f32;
                        light.shade(scene, &hit, &p, &dir)
                    }
                };
                for c in 0..3 {
                    crow[3 * u + c] = (rgb[c].clamp(0.0, 1.0) * 255.0).round() as u8;
                }
            }
        });
    Frame {
        color: RgbImage::from_raw(k.width, k.height, color).expect("w × h × 3"),
        depth,
        instance,
        thin,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geo::Geodetic;
    use crate::sim::layout::{Layout, SimLandmark};
    use crate::sim::scene::Dressing;
    use crate::sim::terrain::Terrain;
    use nalgebra::{Translation3, UnitQuaternion};

    const EQUATOR: Geodetic = Geodetic {
        lat: 0.0,
        lon: 0.0,
        alt: 0.0,
    };

    /// A camera 1 m above the ground at the origin looking along +x (optical z = world x,
    /// optical x = world −y, optical y = world −z).
    fn camera() -> (Isometry3<f64>, crate::io::sensors::CameraIntrinsics) {
        let rotation = UnitQuaternion::from_matrix(&nalgebra::Matrix3::new(
            0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0,
        ));
        let k = crate::io::sensors::CameraIntrinsics {
            width: 160,
            height: 120,
            fx: 100.0,
            fy: 100.0,
            cx: 79.5,
            cy: 59.5,
            distortion_model: "plumb_bob".into(),
            distortion: vec![0.0; 5],
            frame_id: String::new(),
        };
        (
            Isometry3::from_parts(Translation3::new(0.0, 0.0, 1.0), rotation),
            k,
        )
    }

    #[test]
    fn a_pole_appears_where_projection_says_at_its_true_depth() {
        let layout =
            Layout::of_landmarks(EQUATOR, vec![SimLandmark::wooden_post(7, 4.0, 0.5, 0.05)]);
        let (cam, k) = camera();
        let f = render(
            &Scene::new(&layout, Dressing::bare(true), Terrain::flat(), 0),
            &cam,
            &lens::Lens::new(&k),
            20.0,
        );
        // The axis at x = 4, y = 0.5 projects to u = cx + fx·(−0.5)/4 = 67.0.
        let row = 59; // the horizon row, 1 m up the pole
        let hits: Vec<usize> = (0..160)
            .filter(|&u| f.instance[row * 160 + u] == 8)
            .collect();
        let centre = hits.iter().sum::<usize>() as f64 / hits.len() as f64;
        assert!(
            (centre - 67.0).abs() < 1.0,
            "pole centred at u = {centre}, hits {hits:?}"
        );
        // Width: 2 r fx / z = 2.5 px.
        assert!((2..=4).contains(&hits.len()), "{} px wide", hits.len());
        // The nearest surface point is 4 − r·(4/‖(4, 0.5)‖) along the optical axis ≈ 3.95 m.
        let d = f.depth[row * 160 + hits[hits.len() / 2]];
        assert!((d - 3.95).abs() < 0.01, "depth {d}");
        // Below the horizon the ground: its depth at row v is 1 m · fy / (v − cy).
        let v = 100;
        let ground = f.depth[v * 160 + 5];
        assert!(
            (ground as f64 - 100.0 / (v as f64 - 59.5)).abs() < 1e-3,
            "ground depth {ground}"
        );
        assert!(f.depth[5].is_infinite() && f.instance[5] == 0, "sky above");
    }

    #[test]
    fn the_nearer_landmark_occludes_the_farther() {
        // Both on the optical axis: the near one 3.3 px wide, the far one 6.7 px.
        let layout = Layout::of_landmarks(
            EQUATOR,
            vec![
                SimLandmark::wooden_post(1, 6.0, 0.0, 0.2),
                SimLandmark::wooden_post(2, 3.0, 0.0, 0.05),
            ],
        );
        let (cam, k) = camera();
        let scene = Scene::new(&layout, Dressing::bare(false), Terrain::flat(), 0);
        let lens = lens::Lens::new(&k);
        let f = render(&scene, &cam, &lens, 20.0);
        let row = |id: u32| {
            (0..160)
                .filter(|&u| f.instance[59 * 160 + u] == id)
                .collect::<Vec<_>>()
        };
        let (near, far) = (row(3), row(2));
        assert_eq!(
            f.instance[59 * 160 + 80],
            3,
            "the near pole covers the centre"
        );
        assert!((3..=4).contains(&near.len()), "near {near:?}");
        assert!(
            far.len() >= 2
                && far.iter().any(|&u| u < near[0])
                && far.iter().any(|&u| u > near[near.len() - 1]),
            "far {far:?} should show on both sides of {near:?}"
        );
        assert!(far.len() + near.len() <= 8);
        // Same input, same image.
        assert!(render(&scene, &cam, &lens, 20.0).color == f.color);
    }
}
