//! What the simulated camera sees (`vinept preview`): for each campaign, at the same moment of
//! its traverse, the colour image, the depth as the sensor measures it and the ground-truth
//! masks, side by side — one row per campaign, one contact sheet.

use image::{Rgb, RgbImage};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::campaign::CampaignSpec;
use super::render::render;
use super::{errors, SimError, World};
use crate::landmarks::{LandmarkClass, PropertyNames};

/// Depth (mm, 0 = no return) as colour: near red to far blue over 0.3–8 m, black for no return.
fn depth_colour(mm: u16) -> Rgb<u8> {
    if mm == 0 {
        return Rgb([0, 0, 0]);
    }
    let f = ((mm as f64 / 1000.0 - 0.3) / 7.7).clamp(0.0, 1.0);
    // A blue–green–red ramp, brightest in the middle.
    let r = (255.0 * (1.0 - 2.0 * f).clamp(0.0, 1.0) + 80.0 * (1.0 - f)) as u8;
    let g = (255.0 * (1.0 - (2.0 * f - 1.0).abs())) as u8;
    let b = (255.0 * (2.0 * f - 1.0).clamp(0.0, 1.0) + 60.0 * f) as u8;
    Rgb([r, g, b])
}

/// Masks: trunks in warm, poles in cool colours, each instance its own shade.
fn mask_colour(id: u64, class: Option<LandmarkClass>) -> Rgb<u8> {
    let shade = |k: u64| 140 + (id.wrapping_mul(k) % 116) as u8;
    match class {
        None => Rgb([0, 0, 0]),
        Some(LandmarkClass::Trunk) => Rgb([shade(97), shade(37) / 2, 20]),
        Some(LandmarkClass::Pole) => Rgb([20, shade(53) / 2 + 60, shade(71)]),
    }
}

/// One row per campaign at traverse time `at` (s): colour | measured depth | ground-truth masks.
pub fn contact_sheet(
    specs: &[CampaignSpec],
    at: f64,
    survey: &PropertyNames,
) -> Result<RgbImage, SimError> {
    let (w, h) = specs
        .first()
        .map_or((0, 0), |s| (s.camera.width, s.camera.height));
    let mut sheet = RgbImage::from_pixel(
        3 * w + 8,
        specs.len() as u32 * (h + 4),
        Rgb([255, 255, 255]),
    );
    for (row, spec) in specs.iter().enumerate() {
        let world = World::new(spec, survey)?;
        let k = &world.drawn.intrinsics;
        let frame = render(
            &world.scene,
            &world.camera(at),
            &super::lens::Lens::new(k),
            20.0,
        );
        let depth = world.depth_camera(spec).measure(
            &frame.depth,
            &frame.thin,
            k.width as usize,
            &mut ChaCha8Rng::seed_from_u64(spec.seed),
            &mut errors::stream(spec.seed, "depth_field"),
        );
        let class_of: std::collections::HashMap<u64, LandmarkClass> = world
            .layout
            .landmarks
            .iter()
            .map(|l| (l.id, l.class))
            .collect();
        let top = row as u32 * (h + 4);
        for v in 0..h.min(k.height) {
            for u in 0..w.min(k.width) {
                let i = (v * k.width + u) as usize;
                sheet.put_pixel(u, top + v, *frame.color.get_pixel(u, v));
                sheet.put_pixel(
                    w + 4 + u,
                    top + v,
                    depth_colour(u16::from_le_bytes([depth[2 * i], depth[2 * i + 1]])),
                );
                let id = frame.instance[i];
                let class = (id > 0)
                    .then(|| class_of.get(&u64::from(id - 1)).copied())
                    .flatten();
                sheet.put_pixel(2 * w + 8 + u, top + v, mask_colour(u64::from(id), class));
            }
        }
    }
    Ok(sheet)
}
