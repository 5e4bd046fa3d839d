//! Domain randomisation for detector training (`vinept simulate --export-yolo DIR --randomise
//! SHARE`): a share of the exported frames is rendered in a variant drawn afresh for that frame,
//! so that a detector learns what a trunk and a post are rather than how one renderer draws
//! them. A variant changes
//! - the scenery (the same layout re-dressed): sun or overcast and the sun's height and
//!   direction, grass height, canopy density, wires, how crooked the trunks grew, a drip line;
//! - the palette: bark, post, leaf, grass and soil colours, bare or grassed ground, the strength
//!   of sun and sky light, and a sky over a skyline of buildings, hedges and trees;
//! - the camera: where it is mounted (forward along the row as often as to the side, at
//!   several heights and pitches), its field of view and lens distortion;
//! - the image: exposure, gamma, white balance, saturation, grey frames, vignetting, defocus and
//!   motion blur, sensor noise and JPEG artefacts.
//!
//! The ground-truth masks are those of the variant's own render, so they stay exact. Every draw
//! comes from the campaign's `randomise` stream: same campaign, same dataset.

use image::{Rgb, RgbImage};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::campaign::{CameraSpec, Season};
use super::errors;
use super::render::{Backdrop, Palette};
use super::scene::{Dressing, Foliage};

/// Draws the variants of one campaign's exported frames.
pub struct Randomiser {
    rng: ChaCha8Rng,
    /// Share of exported frames rendered as a variant; the others keep the campaign's look.
    share: f64,
}

/// One frame's variant of the campaign.
pub struct Variant {
    pub dressing: Dressing,
    pub palette: Palette,
    /// The camera's mount on the rover, field of view and distortion.
    pub camera: CameraSpec,
    pub distortion: [f64; 5],
    pub effects: Effects,
}

impl Randomiser {
    pub fn new(seed: u64, share: f64) -> Randomiser {
        Randomiser {
            rng: errors::stream(seed, "randomise"),
            share,
        }
    }

    /// The variant of the next exported frame, or `None` when it keeps the campaign's look.
    pub fn draw(&mut self, season: Season, camera: &CameraSpec) -> Option<Variant> {
        if self.rng.gen::<f64>() >= self.share {
            return None;
        }
        let dressing = self.dressing(Dressing::of(season));
        let palette = self.palette();
        let camera = self.camera(camera);
        // Barrel to slight pincushion. Stronger, or with k2, the plumb-bob model folds back on
        // itself inside a 90° field of view and has no inverse there.
        let distortion = [self.rng.gen_range(-0.08..0.04), 0.0, 0.0, 0.0, 0.0];
        let effects = self.effects();
        Some(Variant {
            dressing,
            palette,
            camera,
            distortion,
            effects,
        })
    }

    fn dressing(&mut self, season: Dressing) -> Dressing {
        let r = &mut self.rng;
        let (elevation, azimuth) = (
            r.gen_range(12f64..70.0).to_radians(),
            r.gen_range(0.0..std::f64::consts::TAU),
        );
        let sun = nalgebra::Vector3::new(
            azimuth.sin() * elevation.cos(),
            azimuth.cos() * elevation.cos(),
            elevation.sin(),
        );
        // A cordon wire and up to three foliage wires above it, each 25–45 cm over the last.
        let mut wires = vec![-0.03];
        for _ in 0..r.gen_range(0..=3) {
            let last = wires[wires.len() - 1];
            wires.push(last + r.gen_range(0.25..0.45));
        }
        let foliage = season.foliage.map(|f| Foliage {
            density: (f.density * r.gen_range(0.4..1.25)).min(0.9),
            grapes: f.grapes * r.gen_range(0.0..1.3),
            ..f
        });
        Dressing {
            sunny: r.gen_bool(0.55),
            sun,
            grass_height: if r.gen_bool(0.3) {
                0.0
            } else {
                r.gen_range(0.02..0.3)
            },
            wires,
            vine_arms: r.gen_bool(0.9),
            foliage,
            trunk_wobble: r.gen_range(0.005..0.07),
            drip_line: r.gen_bool(0.5).then(|| r.gen_range(0.25..0.6)),
        }
    }

    fn palette(&mut self) -> Palette {
        let r = &mut self.rng;
        // Bark from the renderer's dark brown to the grey-brown of old vines.
        let grey = r.gen_range(0.0..0.6);
        let b = r.gen_range(1.0..2.6);
        let mut scale = |lo: f64, hi: f64, hue: f64| {
            let b = r.gen_range(lo..hi);
            [
                b * (1.0 + r.gen_range(-hue..hue)),
                b,
                b * (1.0 + r.gen_range(-hue..hue)),
            ]
        };
        let bark = [
            b * (1.0 - 0.1 * grey),
            b * (1.0 + 0.05 * grey),
            b * (1.0 + 0.35 * grey),
        ];
        let (metal, wood, concrete, foliage, grass) = (
            scale(0.5, 1.3, 0.08),
            scale(0.6, 1.6, 0.15),
            scale(0.7, 1.25, 0.05),
            scale(0.6, 1.4, 0.15),
            scale(0.6, 1.35, 0.2),
        );
        let r = &mut self.rng;
        let soil_r = r.gen_range(0.25..0.62);
        let soil = [
            soil_r,
            soil_r * r.gen_range(0.7..0.95),
            soil_r * r.gen_range(0.45..0.8),
        ];
        let backdrop = r.gen_bool(0.75).then(|| {
            let blue = r.gen_bool(0.6);
            let zenith = if blue {
                [
                    r.gen_range(0.15..0.45),
                    r.gen_range(0.35..0.65),
                    r.gen_range(0.75..1.0),
                ]
            } else {
                [r.gen_range(0.55..0.9); 3]
            };
            let haze = r.gen_range(0.1..0.5);
            let horizon = zenith.map(|c| c * (1.0 - haze) + 0.9 * haze);
            let mut colour = || {
                let v = r.gen_range(0.1..0.75);
                [
                    v * r.gen_range(0.7..1.3),
                    v * r.gen_range(0.8..1.25),
                    v * r.gen_range(0.6..1.2),
                ]
            };
            let colours = [colour(), colour(), colour(), [0.12, 0.2, 0.1]];
            Backdrop {
                zenith,
                horizon,
                clouds: r.gen_range(0.0..0.2),
                height: r.gen_range(0.01..0.18),
                colours,
                seed: r.gen_range(0..1_000_000),
            }
        });
        Palette {
            bark,
            metal,
            wood,
            concrete,
            foliage,
            grass,
            soil,
            bare_ground: r.gen_range(0.0f64..1.0).powi(2),
            sunlight: r.gen_range(0.6..1.4),
            skylight: r.gen_range(0.6..1.3),
            backdrop,
        }
    }

    /// A mount as rovers have them: looking forward along the row (with a little yaw) or to
    /// either side, 0.35–1.4 m up, pitched from level to well down.
    fn camera(&mut self, nominal: &CameraSpec) -> CameraSpec {
        let r = &mut self.rng;
        let yaw = if r.gen_bool(0.45) {
            r.gen_range(-12f64..12.0)
        } else {
            let side = if r.gen_bool(0.5) { 1.0 } else { -1.0 };
            side * r.gen_range(30f64..95.0)
        };
        let rpy = [
            r.gen_range(-3f64..3.0).to_radians(),
            r.gen_range(-0.05..0.35),
            yaw.to_radians(),
        ];
        let translation = [
            r.gen_range(0.0..0.6),
            r.gen_range(-0.3..0.3),
            r.gen_range(0.35..1.4),
        ];
        CameraSpec {
            hfov_deg: r.gen_range(55.0..90.0),
            translation,
            rpy,
            ..nominal.clone()
        }
    }

    fn effects(&mut self) -> Effects {
        let r = &mut self.rng;
        Effects {
            exposure: r.gen_range(0.7..1.5),
            gamma: r.gen_range(0.8..1.25),
            white_balance: [r.gen_range(0.85..1.15), 1.0, r.gen_range(0.85..1.15)],
            saturation: r.gen_range(0.5..1.3),
            grey: r.gen_bool(0.08),
            vignetting: r.gen_range(0.0..0.5),
            blur: if r.gen_bool(0.5) {
                0.0
            } else {
                r.gen_range(0.3..1.5)
            },
            motion: if r.gen_bool(0.3) {
                r.gen_range(1..8)
            } else {
                0
            },
            noise: r.gen_range(0.0..6.0),
            jpeg_quality: r.gen_range(35..95),
            noise_seed: r.gen(),
        }
    }
}

/// What the camera and its image pipeline do to a rendered image.
#[derive(Clone, Debug, PartialEq)]
pub struct Effects {
    /// Gain on linear intensity, then the tone curve's exponent.
    pub exposure: f64,
    pub gamma: f64,
    /// Gains on red, green and blue.
    pub white_balance: [f64; 3],
    /// 0 grey, 1 as rendered.
    pub saturation: f64,
    /// A grey (infrared or mono) frame.
    pub grey: bool,
    /// Darkening at the corners, as a share of the intensity.
    pub vignetting: f64,
    /// Defocus: σ of a Gaussian blur, px (0 none).
    pub blur: f64,
    /// Horizontal motion blur, px (0 none).
    pub motion: u32,
    /// σ of the sensor noise, 8-bit levels.
    pub noise: f64,
    /// Quality of a JPEG round trip.
    pub jpeg_quality: u8,
    pub noise_seed: u64,
}

impl Effects {
    /// The image as this camera would have delivered it.
    pub fn apply(&self, image: &RgbImage) -> Result<RgbImage, image::ImageError> {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let (w, h) = image.dimensions();
        let mut out = if self.blur > 0.0 {
            image::imageops::blur(image, self.blur as f32)
        } else {
            image.clone()
        };
        if self.motion > 0 {
            out = motion_blur(&out, self.motion);
        }
        let mut rng = ChaCha8Rng::seed_from_u64(self.noise_seed);
        let noise = Normal::new(0.0, self.noise.max(1e-9)).expect("σ is positive");
        let (cx, cy) = (f64::from(w) / 2.0, f64::from(h) / 2.0);
        let corner = (cx * cx + cy * cy).sqrt();
        for (x, y, px) in out.enumerate_pixels_mut() {
            let radius = ((f64::from(x) - cx).hypot(f64::from(y) - cy)) / corner;
            let gain = self.exposure * (1.0 - self.vignetting * radius.powi(2));
            let linear: [f64; 3] =
                std::array::from_fn(|c| (f64::from(px[c]) / 255.0) * gain * self.white_balance[c]);
            let luma = 0.299 * linear[0] + 0.587 * linear[1] + 0.114 * linear[2];
            let saturation = if self.grey { 0.0 } else { self.saturation };
            *px = Rgb(std::array::from_fn(|c| {
                let v = (luma + (linear[c] - luma) * saturation)
                    .clamp(0.0, 1.0)
                    .powf(self.gamma)
                    * 255.0
                    + noise.sample(&mut rng);
                v.round().clamp(0.0, 255.0) as u8
            }));
        }
        let mut jpeg = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, self.jpeg_quality)
            .encode_image(&out)?;
        Ok(image::load_from_memory_with_format(&jpeg, image::ImageFormat::Jpeg)?.to_rgb8())
    }
}

/// A box blur `length` px long along the image rows: the smear of a camera panning sideways.
fn motion_blur(image: &RgbImage, length: u32) -> RgbImage {
    let (w, h) = image.dimensions();
    let half = i64::from(length / 2);
    RgbImage::from_fn(w, h, |x, y| {
        let mut sum = [0u32; 3];
        let mut n = 0;
        for dx in -half..=half {
            let u = (i64::from(x) + dx).clamp(0, i64::from(w) - 1) as u32;
            let p = image.get_pixel(u, y);
            for c in 0..3 {
                sum[c] += u32::from(p[c]);
            }
            n += 1;
        }
        Rgb(sum.map(|s| ((s + n / 2) / n) as u8))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera() -> CameraSpec {
        CameraSpec {
            width: 64,
            height: 48,
            fps: 30.0,
            hfov_deg: 69.0,
            translation: [0.45, 0.0, 0.55],
            rpy: [0.0, 0.12, -0.6],
        }
    }

    #[test]
    fn the_share_of_variants_is_the_share_asked_for_and_draws_repeat() {
        let mut r = Randomiser::new(7, 0.75);
        let drawn = (0..400)
            .filter(|_| r.draw(Season::March, &camera()).is_some())
            .count();
        assert!((270..330).contains(&drawn), "{drawn} of 400 drawn at 0.75");
        let (mut a, mut b) = (Randomiser::new(7, 1.0), Randomiser::new(7, 1.0));
        let (va, vb) = (
            a.draw(Season::August, &camera()).unwrap(),
            b.draw(Season::August, &camera()).unwrap(),
        );
        assert!(va.palette == vb.palette && va.dressing == vb.dressing && va.effects == vb.effects);
        assert!(Randomiser::new(7, 0.0)
            .draw(Season::August, &camera())
            .is_none());
    }

    #[test]
    fn every_variant_lens_casts_a_finite_ray_through_every_pixel() {
        let mut r = Randomiser::new(11, 1.0);
        let nominal = CameraSpec {
            width: 640,
            height: 480,
            ..camera()
        };
        for _ in 0..40 {
            let v = r.draw(Season::March, &nominal).unwrap();
            let k = crate::io::sensors::CameraIntrinsics {
                distortion: v.distortion.to_vec(),
                ..v.camera.intrinsics()
            };
            for (u, w) in [(0.0, 0.0), (639.0, 479.0), (0.0, 479.0), (320.0, 0.0)] {
                let (ray, _) = crate::sim::lens::pixel_ray(&k, u, w);
                assert!(
                    ray.iter().all(|c| c.is_finite()),
                    "{:?} at hfov {:.1}°: pixel ({u}, {w}) → {ray:?}",
                    v.distortion,
                    v.camera.hfov_deg
                );
                // Back through the lens to the same pixel: the model is inverted there.
                let [x, y] = crate::sim::lens::project(&k, &nalgebra::Point3::from(ray))
                    .expect("in front of the camera");
                assert!(
                    (x - u).abs() < 1e-3 && (y - w).abs() < 1e-3,
                    "{:?}: ({u}, {w}) → ({x}, {y})",
                    v.distortion
                );
            }
        }
    }

    #[test]
    fn mounts_look_forward_and_to_both_sides() {
        let mut r = Randomiser::new(3, 1.0);
        let yaws: Vec<f64> = (0..300)
            .map(|_| r.draw(Season::February, &camera()).unwrap().camera.rpy[2].to_degrees())
            .collect();
        let forward = yaws.iter().filter(|y| y.abs() <= 12.0).count();
        let (left, right) = (
            yaws.iter().filter(|&&y| y >= 30.0).count(),
            yaws.iter().filter(|&&y| y <= -30.0).count(),
        );
        assert_eq!(
            forward + left + right,
            300,
            "every yaw forward or to a side"
        );
        assert!(
            forward > 100 && left > 60 && right > 60,
            "forward {forward}, left {left}, right {right}"
        );
    }

    #[test]
    fn effects_change_exposure_colour_and_sharpness_as_said() {
        // A vertical edge, grey 100 | 200.
        let image = RgbImage::from_fn(40, 20, |x, _| {
            if x < 20 {
                Rgb([100, 100, 100])
            } else {
                Rgb([200, 120, 60])
            }
        });
        let plain = Effects {
            exposure: 1.0,
            gamma: 1.0,
            white_balance: [1.0; 3],
            saturation: 1.0,
            grey: false,
            vignetting: 0.0,
            blur: 0.0,
            motion: 0,
            noise: 0.0,
            jpeg_quality: 100,
            noise_seed: 0,
        };
        let same = plain.apply(&image).unwrap();
        let near = |a: u8, b: u8| (i32::from(a) - i32::from(b)).abs() <= 3;
        assert!(
            image
                .pixels()
                .zip(same.pixels())
                .all(|(a, b)| (0..3).all(|c| near(a[c], b[c]))),
            "no effect but JPEG at 100"
        );
        // Exposure 0.5 at gamma 1 halves every level.
        let dark = Effects {
            exposure: 0.5,
            ..plain.clone()
        }
        .apply(&image)
        .unwrap();
        assert!(
            near(dark.get_pixel(5, 5)[0], 50) && near(dark.get_pixel(30, 5)[0], 100),
            "{:?}",
            dark.get_pixel(30, 5)
        );
        // Grey: the three channels equal the luma 0.299·200 + 0.587·120 + 0.114·60 = 137.
        let grey = Effects {
            grey: true,
            ..plain.clone()
        }
        .apply(&image)
        .unwrap();
        let p = grey.get_pixel(30, 5);
        assert!((0..3).all(|c| near(p[c], 137)), "{p:?}");
        // A 7 px motion blur spreads the edge over 7 columns: column 18 mixes both sides.
        let smeared = Effects { motion: 7, ..plain }.apply(&image).unwrap();
        let v = smeared.get_pixel(18, 10)[0];
        // Column 18 averages columns 15–21: five at 100, two at 200.
        assert!(near(v, 129), "column 18: {v}, not (5·100 + 2·200)/7 = 129");
    }
}
