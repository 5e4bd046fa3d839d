//! The RGB-D renderer: ray casts the vineyard from the camera, giving the colour image, the
//! depth aligned to it and the instance mask (landmark id per pixel) of every visible pole and
//! trunk. Deterministic (no randomness here; sensor noise is added by the caller) and parallel
//! over image rows with rayon.
//!
//! Each landmark is a cylinder along its axis; it is only traced inside its projected bounding
//! box, so the cost grows with the pixels landmarks cover, not with their number.

use image::RgbImage;
use nalgebra::{Isometry3, Point3, Vector3};
use rayon::prelude::*;

use super::campaign::Season;
use super::layout::{Layout, Material, SimLandmark};
use crate::io::sensors::CameraIntrinsics;

/// One rendered frame.
pub struct Frame {
    pub color: RgbImage,
    /// Distance along the optical axis, m; `f32::INFINITY` for sky.
    pub depth: Vec<f32>,
    /// Landmark id + 1 per pixel, 0 where no landmark is seen.
    pub instance: Vec<u32>,
}

/// Things a ray can hit, nearest first.
#[derive(Clone, Copy, PartialEq)]
enum Surface {
    Sky,
    Ground,
    Landmark(usize),
}

/// The ray's parameter where it enters the finite cylinder of `l`, if it does (t along `dir`).
fn hit_cylinder(origin: &Point3<f64>, dir: &Vector3<f64>, l: &SimLandmark) -> Option<f64> {
    // Work relative to the base, splitting the ray into along-axis and perpendicular parts.
    let w = origin - Point3::from(l.base);
    let (da, wa) = (dir.dot(&l.axis), w.dot(&l.axis));
    let (dp, wp) = (dir - l.axis * da, w - l.axis * wa);
    let a = dp.norm_squared();
    if a < 1e-12 {
        return None;
    }
    let b = 2.0 * dp.dot(&wp);
    let c = wp.norm_squared() - l.radius * l.radius;
    let disc = b * b - 4.0 * a * c;
    if disc < 0.0 {
        return None;
    }
    let t = (-b - disc.sqrt()) / (2.0 * a);
    let along = wa + t * da;
    (t > 0.0 && (0.0..=l.height).contains(&along)).then_some(t)
}

fn hash(x: i64, y: i64) -> f64 {
    // A small integer hash for deterministic texture noise in [0, 1).
    let mut h = (x as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (y as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    h ^= h >> 29;
    h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h ^= h >> 32;
    (h >> 11) as f64 / (1u64 << 53) as f64
}

fn material_colour(m: Material, along: f64, around: f64) -> [f64; 3] {
    let n = hash((along * 40.0) as i64, (around * 12.0) as i64);
    match m {
        Material::Concrete => [0.62 + 0.08 * n, 0.61 + 0.08 * n, 0.58 + 0.08 * n],
        Material::Wood => {
            let grain = 0.5 + 0.5 * (around * 9.0 + 3.0 * hash((along * 3.0) as i64, 7)).sin();
            [0.45 + 0.1 * grain, 0.32 + 0.08 * grain, 0.2 + 0.05 * grain]
        }
        Material::Metal => [0.7 + 0.05 * n, 0.72 + 0.05 * n, 0.74 + 0.05 * n],
        Material::Vine => [0.28 + 0.1 * n, 0.2 + 0.07 * n, 0.14 + 0.05 * n],
    }
}

/// Renders the view of `camera` (the optical frame's pose in ENU) at `season`'s light, through
/// the pinhole part of `k` (the simulated camera has no distortion).
pub fn render(layout: &Layout, season: Season, camera: &Isometry3<f64>, k: &CameraIntrinsics, max_range: f64) -> Frame {
    let origin = Point3::from(camera.translation.vector);
    let to_camera = camera.inverse();
    // Landmarks in range and in front, with their projected pixel boxes.
    let mut visible: Vec<(usize, [i64; 4])> = Vec::new();
    for (i, l) in layout.landmarks.iter().enumerate() {
        let (mut u0, mut v0, mut u1, mut v1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        let mut in_front = true;
        for end in [0.0, l.height] {
            for (dx, dy) in [(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)] {
                let p = to_camera * Point3::from(l.base + l.axis * end + Vector3::new(dx, dy, 0.0) * l.radius);
                if p.z < 0.05 {
                    in_front = false;
                    break;
                }
                let (u, v) = (k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy);
                (u0, v0, u1, v1) = (u0.min(u), v0.min(v), u1.max(u), v1.max(v));
            }
        }
        let near = (to_camera * Point3::from(l.base)).coords.norm();
        if !in_front || near > max_range || u1 < 0.0 || v1 < 0.0 || u0 >= k.width as f64 || v0 >= k.height as f64 {
            continue;
        }
        visible.push((i, [u0.floor() as i64 - 1, v0.floor() as i64 - 1, u1.ceil() as i64 + 1, v1.ceil() as i64 + 1]));
    }
    let sun = if season.sunny() { Vector3::new(0.4, -0.5, 0.77).normalize() } else { Vector3::z() };
    let (ambient, direct) = if season.sunny() { (0.35, 0.75) } else { (0.75, 0.25) };
    let grass = match season {
        Season::February => [0.42, 0.44, 0.25],
        Season::March => [0.3, 0.5, 0.2],
        Season::August => [0.36, 0.42, 0.2],
        Season::September => [0.3, 0.45, 0.22],
    };
    let (w, h) = (k.width as usize, k.height as usize);
    let mut color = vec![0u8; w * h * 3];
    let mut depth = vec![f32::INFINITY; w * h];
    let mut instance = vec![0u32; w * h];
    color
        .par_chunks_mut(w * 3)
        .zip(depth.par_chunks_mut(w))
        .zip(instance.par_chunks_mut(w))
        .enumerate()
        .for_each(|(v, ((crow, drow), irow))| {
            for u in 0..w {
                // Pixel centres at integer coordinates, as CameraInfo's cx, cy assume.
                let ray_cam = Vector3::new((u as f64 - k.cx) / k.fx, (v as f64 - k.cy) / k.fy, 1.0);
                let dir = (camera.rotation * ray_cam).normalize();
                let mut best = (f64::INFINITY, Surface::Sky);
                if dir.z < -1e-9 {
                    best = (-origin.z / dir.z, Surface::Ground);
                }
                for &(i, [u0, v0, u1, v1]) in &visible {
                    if (u as i64) < u0 || (u as i64) > u1 || (v as i64) < v0 || (v as i64) > v1 {
                        continue;
                    }
                    if let Some(t) = hit_cylinder(&origin, &dir, &layout.landmarks[i]) {
                        if t < best.0 {
                            best = (t, Surface::Landmark(i));
                        }
                    }
                }
                let (t, surface) = best;
                let rgb = match surface {
                    Surface::Sky => {
                        let up = dir.z.max(0.0);
                        if season.sunny() { [0.55 + 0.2 * (1.0 - up), 0.7 + 0.15 * (1.0 - up), 0.95] } else { [0.78, 0.8, 0.82] }
                    }
                    Surface::Ground => {
                        let p = origin + dir * t;
                        let n = hash((p.x * 20.0) as i64, (p.y * 20.0) as i64);
                        let light = ambient + direct * sun.z;
                        [grass[0] * (0.8 + 0.4 * n) * light, grass[1] * (0.8 + 0.4 * n) * light, grass[2] * (0.8 + 0.4 * n) * light]
                    }
                    Surface::Landmark(i) => {
                        let l = &layout.landmarks[i];
                        let p = origin + dir * t;
                        let rel = p - Point3::from(l.base);
                        let along = rel.dot(&l.axis);
                        let normal = (rel - l.axis * along).normalize();
                        let around = normal.y.atan2(normal.x);
                        let base = material_colour(l.material, along, around);
                        let light = ambient + direct * normal.dot(&sun).max(0.0);
                        irow[u] = l.id as u32 + 1;
                        [base[0] * light, base[1] * light, base[2] * light]
                    }
                };
                for c in 0..3 {
                    crow[3 * u + c] = (rgb[c].clamp(0.0, 1.0) * 255.0).round() as u8;
                }
                if surface != Surface::Sky {
                    drow[u] = (t * ray_cam.z / ray_cam.norm()) as f32;
                }
            }
        });
    Frame { color: RgbImage::from_raw(k.width, k.height, color).expect("w × h × 3"), depth, instance }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geo::{Datum, Geodetic};
    use crate::landmarks::LandmarkClass;
    use nalgebra::{Translation3, UnitQuaternion};

    fn pole(id: u64, x: f64, y: f64, radius: f64) -> SimLandmark {
        SimLandmark { id, class: LandmarkClass::Pole, row: 0, base: Vector3::new(x, y, 0.0), axis: Vector3::z(), height: 2.0, radius, material: Material::Concrete }
    }

    /// A camera 1 m above the ground at the origin looking along +x (optical z = world x,
    /// optical x = world −y, optical y = world −z).
    fn camera() -> (Isometry3<f64>, CameraIntrinsics) {
        let rotation = UnitQuaternion::from_matrix(&nalgebra::Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0));
        let k = CameraIntrinsics { width: 160, height: 120, fx: 100.0, fy: 100.0, cx: 79.5, cy: 59.5, distortion_model: "plumb_bob".into(), distortion: vec![0.0; 5] };
        (Isometry3::from_parts(Translation3::new(0.0, 0.0, 1.0), rotation), k)
    }

    #[test]
    fn a_pole_appears_where_projection_says_at_its_true_depth() {
        let layout = Layout { datum: Datum(Geodetic { lat: 0.0, lon: 0.0, alt: 0.0 }), rows: vec![], landmarks: vec![pole(7, 4.0, 0.5, 0.05)] };
        let (cam, k) = camera();
        let f = render(&layout, Season::August, &cam, &k, 20.0);
        // The axis at x = 4, y = 0.5 projects to u = cx + fx·(−0.5)/4 = 67.0.
        let row = 59; // the horizon row, 1 m up the pole
        let hits: Vec<usize> = (0..160).filter(|&u| f.instance[row * 160 + u] == 8).collect();
        let centre = hits.iter().sum::<usize>() as f64 / hits.len() as f64;
        assert!((centre - 67.0).abs() < 1.0, "pole centred at u = {centre}, hits {hits:?}");
        // Width: 2 r fx / z = 2.5 px.
        assert!((2..=4).contains(&hits.len()), "{} px wide", hits.len());
        // The nearest surface point is 4 − r·(4/‖(4, 0.5)‖) along the optical axis ≈ 3.95 m.
        let d = f.depth[row * 160 + hits[hits.len() / 2]];
        assert!((d - 3.95).abs() < 0.01, "depth {d}");
        // Below the horizon the ground: its depth at row v is 1 m · fy / (v − cy).
        let v = 100;
        let ground = f.depth[v * 160 + 5];
        assert!((ground as f64 - 100.0 / (v as f64 - 59.5)).abs() < 1e-3, "ground depth {ground}");
        assert!(f.depth[5].is_infinite() && f.instance[5] == 0, "sky above");
    }

    #[test]
    fn the_nearer_landmark_occludes_the_farther() {
        // Both on the optical axis: the near one 3.3 px wide, the far one 6.7 px.
        let layout = Layout { datum: Datum(Geodetic { lat: 0.0, lon: 0.0, alt: 0.0 }), rows: vec![], landmarks: vec![pole(1, 6.0, 0.0, 0.2), pole(2, 3.0, 0.0, 0.05)] };
        let (cam, k) = camera();
        let f = render(&layout, Season::February, &cam, &k, 20.0);
        let row = |id: u32| (0..160).filter(|&u| f.instance[59 * 160 + u] == id).collect::<Vec<_>>();
        let (near, far) = (row(3), row(2));
        assert_eq!(f.instance[59 * 160 + 80], 3, "the near pole covers the centre");
        assert!((3..=4).contains(&near.len()), "near {near:?}");
        assert!(far.len() >= 2 && far.iter().any(|&u| u < near[0]) && far.iter().any(|&u| u > near[near.len() - 1]), "far {far:?} should show on both sides of {near:?}");
        assert!(far.len() + near.len() <= 8);
        // Same input, same image.
        assert!(render(&layout, Season::February, &cam, &k, 20.0).color == f.color);
    }
}
