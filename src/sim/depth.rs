//! The depth camera (RealSense D435-like, depth aligned to colour): what it measures of the
//! rendered scene.
//!
//! Per pixel (the `ideal` preset keeps only this): σ grows with the square of range (≈1 % at
//! 2 m, half as much again in sun), no return beyond the range limit or under the minimum
//! distance, mostly none on structures thinner than the stereo matcher resolves (wires, spurs,
//! shoots; grass, a textured mass, is measured), and at depth discontinuities either no return
//! or a flying pixel between the two surfaces; a few random dropouts. Millimetres, 0 = none.
//!
//! What a stereo camera adds that a mask's median cannot remove ([`DepthErrors`]): a scale error
//! for the campaign, part of the noise correlated over tens of pixels, foreground depth bleeding
//! into the background beside an edge (the matching window), a band without depth on the left
//! of each foreground edge (background the left imager sees and the right one does not), and
//! depth captured a little apart from colour ([`capture_offset`]).

use nalgebra::{Isometry3, Point3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;

use super::errors::DepthErrors;
use super::lens;

/// A jump in depth larger than this (m) is an edge between two surfaces.
const EDGE_JUMP: f32 = 0.25;

/// One campaign's depth camera.
pub struct DepthCamera {
    /// σ/z² of the per-pixel noise.
    k: f64,
    /// The campaign's true scale (1 + its error).
    scale: f64,
    errors: DepthErrors,
    /// The lens's focal length (px), for the stereo band's width.
    fx: f64,
}

impl DepthCamera {
    pub fn new(sunny: bool, errors: &DepthErrors, scale_error: f64, fx: f64) -> DepthCamera {
        DepthCamera {
            k: if sunny { 0.0075 } else { 0.005 },
            scale: 1.0 + scale_error,
            errors: errors.clone(),
            fx,
        }
    }

    /// The 16UC1 payload (little-endian mm) measured of the true depth `depth` (distance along
    /// the optical axis, m, ∞ for sky) with `thin` marking thin structures. `rng` draws the
    /// per-pixel effects (the same draws as the ideal model's), `correlated` the correlated noise.
    pub fn measure(
        &self,
        depth: &[f32],
        thin: &[bool],
        width: usize,
        rng: &mut ChaCha8Rng,
        correlated: &mut ChaCha8Rng,
    ) -> Vec<u8> {
        let height = depth.len() / width.max(1);
        let stereo = self.stereo_artefacts(depth, width);
        let field = (self.errors.correlated_share > 0.0)
            .then(|| smooth_field(width, height, self.errors.correlation_px, correlated));
        let share = self.errors.correlated_share;
        let white = (1.0 - share * share).sqrt();
        let mut out = Vec::with_capacity(depth.len() * 2);
        for i in 0..depth.len() {
            let (u, v) = (i % width, i / width);
            let z0 = stereo.as_ref().map_or(depth[i], |s| s[i]);
            let neighbour = |j: usize| {
                stereo
                    .as_ref()
                    .map_or(depth.get(j).copied(), |s| s.get(j).copied())
                    .unwrap_or(z0)
            };
            let neighbours = [
                if u > 0 { neighbour(i - 1) } else { z0 },
                if u + 1 < width { neighbour(i + 1) } else { z0 },
                if v > 0 { neighbour(i - width) } else { z0 },
                neighbour(i + width),
            ];
            // The farthest neighbour across a jump, if any (sky counts as far).
            let across = neighbours
                .iter()
                .copied()
                .filter(|&n| (n - z0).abs() > EDGE_JUMP)
                .fold(None, |far: Option<f32>, n| {
                    Some(far.map_or(n, |f| f.max(n)))
                });
            let mut z = z0 as f64;
            let dropped = !z.is_finite()
                || (thin[i] && rng.gen_bool(0.8))
                || match across {
                    Some(far) => {
                        let roll: f64 = rng.gen();
                        if roll < 0.4 {
                            true
                        } else {
                            if roll < 0.65 {
                                // A flying pixel: stereo matching mixes the two surfaces.
                                let far = if far.is_finite() { far as f64 } else { z + 3.0 };
                                z += (far - z) * rng.gen_range(0.15..0.85);
                            }
                            false
                        }
                    }
                    None => false,
                }
                || rng.gen_bool(0.01);
            let mm = if dropped || z > 10.0 || z < 0.28 {
                0
            } else {
                let sigma = self.k * z * z;
                let correlated = field.as_ref().map_or(0.0, |f| share * f[i]);
                let noisy = z * self.scale
                    + sigma * (white * rng.sample::<f64, _>(StandardNormal) + correlated);
                (noisy * 1000.0).round().clamp(1.0, 65535.0) as u16
            };
            out.extend(mm.to_le_bytes());
        }
        out
    }

    /// The true depth with the stereo matcher's edge effects: beside a nearer surface the
    /// background takes its depth within the fattening width, and left of a foreground edge a
    /// band of background has none (∞ here, no return). `None` when neither is configured.
    fn stereo_artefacts(&self, depth: &[f32], width: usize) -> Option<Vec<f32>> {
        let (fatten, baseline) = (
            self.errors.edge_fattening_px as usize,
            self.errors.stereo_baseline_m,
        );
        if fatten == 0 && baseline == 0.0 {
            return None;
        }
        let height = depth.len() / width;
        let mut out = depth.to_vec();
        if fatten > 0 {
            out.par_chunks_mut(width).enumerate().for_each(|(v, row)| {
                for (u, z) in row.iter_mut().enumerate() {
                    let mut nearest = *z;
                    for d in 1..=fatten {
                        for (du, dv) in [
                            (d as isize, 0isize),
                            (-(d as isize), 0),
                            (0, d as isize),
                            (0, -(d as isize)),
                        ] {
                            let (nu, nv) = (u as isize + du, v as isize + dv);
                            if nu >= 0 && nv >= 0 && (nu as usize) < width && (nv as usize) < height
                            {
                                nearest = nearest.min(depth[nv as usize * width + nu as usize]);
                            }
                        }
                    }
                    if nearest < *z - EDGE_JUMP {
                        *z = nearest;
                    }
                }
            });
        }
        if baseline > 0.0 {
            for v in 0..height {
                let row = v * width;
                for u in 1..width {
                    let (fg, bg) = (depth[row + u], depth[row + u - 1]);
                    if fg < bg - EDGE_JUMP {
                        // Disparity difference between the two surfaces, px.
                        let band = (self.fx * baseline * (1.0 / fg as f64 - 1.0 / bg as f64))
                            .round() as usize;
                        for b in u.saturating_sub(band)..u {
                            if out[row + b] > fg + EDGE_JUMP {
                                out[row + b] = f32::INFINITY;
                            }
                        }
                    }
                }
            }
        }
        Some(out)
    }
}

/// A smooth zero-mean field of unit variance: independent normals on a grid `spacing` px apart,
/// interpolated bilinearly and divided by the interpolation's own σ at each pixel.
fn smooth_field(width: usize, height: usize, spacing: f64, rng: &mut ChaCha8Rng) -> Vec<f64> {
    let (gw, gh) = (
        (width as f64 / spacing).ceil() as usize + 2,
        (height as f64 / spacing).ceil() as usize + 2,
    );
    let grid: Vec<f64> = (0..gw * gh).map(|_| rng.sample(StandardNormal)).collect();
    let mut out = vec![0.0; width * height];
    out.par_chunks_mut(width).enumerate().for_each(|(v, row)| {
        let gy = v as f64 / spacing;
        let (y0, fy) = (gy.floor() as usize, gy.fract());
        for (u, value) in row.iter_mut().enumerate() {
            let gx = u as f64 / spacing;
            let (x0, fx) = (gx.floor() as usize, gx.fract());
            let w = [
                (1.0 - fx) * (1.0 - fy),
                fx * (1.0 - fy),
                (1.0 - fx) * fy,
                fx * fy,
            ];
            let g = [
                grid[y0 * gw + x0],
                grid[y0 * gw + x0 + 1],
                grid[(y0 + 1) * gw + x0],
                grid[(y0 + 1) * gw + x0 + 1],
            ];
            let norm = w.iter().map(|w| w * w).sum::<f64>().sqrt();
            *value = w.iter().zip(g).map(|(w, g)| w * g).sum::<f64>() / norm;
        }
    });
    out
}

/// The true depth and thin-structure flags of a frame rendered from `from` (the optical frame
/// in ENU), as the depth camera saw them from `to` a moment apart: each measured point moved
/// into the other view through the lens `k`, the nearest kept per pixel. Pixels nothing lands
/// on (what the first view did not see) have no depth, as in an aligned depth image; a lone
/// one-pixel crack between two samples of the same surface is closed.
pub fn capture_offset(
    depth: &[f32],
    thin: &[bool],
    lens: &lens::Lens,
    from: &Isometry3<f64>,
    to: &Isometry3<f64>,
) -> (Vec<f32>, Vec<bool>) {
    let (w, h) = (
        lens.intrinsics.width as usize,
        lens.intrinsics.height as usize,
    );
    let relative = to.inverse() * from;
    let mut out = vec![f32::INFINITY; w * h];
    let mut out_thin = vec![false; w * h];
    let mut landed = vec![false; w * h];
    // Where each measured point lands (in parallel), then the nearest per pixel (in order).
    let targets: Vec<Option<(usize, f32)>> = (0..w * h)
        .into_par_iter()
        .map(|i| {
            let z = depth[i];
            if !z.is_finite() {
                return None;
            }
            let (ray, _) = lens.ray(i % w, i / w);
            let p = relative * Point3::from(ray * z as f64);
            let [pu, pv] = lens.project(&p)?;
            let (nu, nv) = (pu.round(), pv.round());
            (nu >= 0.0 && nv >= 0.0 && nu < w as f64 && nv < h as f64)
                .then(|| (nv as usize * w + nu as usize, p.z as f32))
        })
        .collect();
    for (i, target) in targets.into_iter().enumerate() {
        let Some((j, z)) = target else { continue };
        if z < out[j] {
            out[j] = z;
            out_thin[j] = thin[i];
        }
        landed[j] = true;
    }
    // Sky stays sky: a pixel nothing landed on whose own view was sky.
    for i in 0..w * h {
        if !landed[i] {
            let u = i % w;
            let (l, r) = (
                if u > 0 { out[i - 1] } else { f32::INFINITY },
                if u + 1 < w { out[i + 1] } else { f32::INFINITY },
            );
            if l.is_finite()
                && r.is_finite()
                && (l - r).abs() < 0.05 * l.min(r)
                && landed[i - 1]
                && landed[i + 1]
            {
                out[i] = 0.5 * (l + r);
                out_thin[i] = out_thin[i - 1] && out_thin[i + 1];
            } else if !depth[i].is_finite() {
                out[i] = f32::INFINITY;
            } else {
                // Uncovered ground or object: no return.
                out[i] = f32::NAN;
            }
        }
    }
    (out, out_thin)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::errors::{ErrorSpec, Preset};
    use rand::SeedableRng;

    #[test]
    fn the_scale_error_scales_every_depth_and_correlated_noise_survives_the_median() {
        let (w, h) = (200, 100);
        let depth = vec![2.0f32; w * h];
        let thin = vec![false; w * h];
        let mut errors = ErrorSpec::preset(Preset::Ideal).depth;
        errors.correlated_share = 0.9;
        errors.correlation_px = 400.0;
        let camera = DepthCamera::new(false, &errors, 0.02, 600.0);
        let mut medians = Vec::new();
        for seed in 0..20 {
            let (mut rng, mut correlated) = (
                ChaCha8Rng::seed_from_u64(seed),
                ChaCha8Rng::seed_from_u64(1000 + seed),
            );
            let mm = camera.measure(&depth, &thin, w, &mut rng, &mut correlated);
            // The median of a 20 × 20 patch, as a mask's median would take it.
            let mut patch: Vec<u16> = (40..60)
                .flat_map(|v| (90..110).map(move |u| (v, u)))
                .map(|(v, u)| u16::from_le_bytes([mm[2 * (v * w + u)], mm[2 * (v * w + u) + 1]]))
                .filter(|&d| d > 0)
                .collect();
            patch.sort();
            medians.push(patch[patch.len() / 2] as f64 / 1000.0);
        }
        let mean = medians.iter().sum::<f64>() / 20.0;
        let sd = (medians.iter().map(|m| (m - mean).powi(2)).sum::<f64>() / 19.0).sqrt();
        // σ at 2 m is 0.005 · 4 = 2 cm; 0.9 of it correlated over the patch, so the medians
        // scatter by ≈ 1.8 cm around 2 m × 1.02 = 2.04 m (a per-pixel-only model: ≈ 1 mm).
        assert!((mean - 2.04).abs() < 0.012, "mean median {mean}");
        assert!((0.010..0.030).contains(&sd), "σ of the medians {sd}");
    }

    #[test]
    fn a_pole_in_front_of_a_wall_fattens_and_leaves_a_band_on_its_left() {
        // A row: wall at 5 m, pole at 1.5 m over u = 50..60.
        let w = 100;
        let depth: Vec<f32> = (0..w * 3)
            .map(|i| {
                if (50..60).contains(&(i % w)) {
                    1.5
                } else {
                    5.0
                }
            })
            .collect();
        let mut errors = ErrorSpec::preset(Preset::Ideal).depth;
        errors.edge_fattening_px = 2;
        errors.stereo_baseline_m = 0.05;
        let camera = DepthCamera::new(false, &errors, 0.0, 600.0);
        let s = camera.stereo_artefacts(&depth, w).unwrap();
        let row = &s[w..2 * w];
        // Band: 600 · 0.05 · (1/1.5 − 1/5) = 14 px left of the edge, after 2 px of fattening.
        assert_eq!(&row[60..62], &[1.5, 1.5], "fattened right of the pole");
        assert_eq!(row[62], 5.0);
        assert!(
            row[36..48].iter().all(|z| z.is_infinite()),
            "band {:?}",
            &row[30..50]
        );
        assert_eq!(row[35], 5.0);
        assert_eq!(&row[48..50], &[1.5, 1.5], "fattened left of the pole");
    }

    #[test]
    fn depth_taken_from_a_pose_moved_sideways_shifts_by_f_b_over_z() {
        let k = crate::io::sensors::CameraIntrinsics {
            width: 64,
            height: 8,
            fx: 50.0,
            fy: 50.0,
            cx: 31.5,
            cy: 3.5,
            distortion_model: "plumb_bob".into(),
            distortion: vec![0.0; 5],
            frame_id: String::new(),
        };
        // A plane at 2 m; a 10 px-wide box at 1 m in the middle.
        let depth: Vec<f32> = (0..64 * 8)
            .map(|i| {
                if (27..37).contains(&(i % 64)) {
                    1.0
                } else {
                    2.0
                }
            })
            .collect();
        let thin = vec![false; depth.len()];
        let from = Isometry3::identity();
        // The camera moved 4 cm to its right: a point at 1 m appears 50 · 0.04 / 1 = 2 px left.
        let to = Isometry3::translation(0.04, 0.0, 0.0);
        let (moved, _) = capture_offset(&depth, &thin, &lens::Lens::new(&k), &from, &to);
        let row: Vec<f32> = moved[3 * 64..4 * 64].to_vec();
        assert_eq!(&row[25..35], &[1.0; 10], "{row:?}");
        assert_eq!(row[24], 2.0);
        // Background right of the box, newly uncovered: no return (NaN).
        assert!(row[35].is_nan(), "{row:?}");
    }
}
