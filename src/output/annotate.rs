//! Annotated camera frames for `vinept perceive --annotate`: each tracked mask tinted in its
//! track's colour with its box and a label (class letter, track id, confidence), untracked
//! detections outlined in grey.
//!
//! The labels use a small built-in 3 × 5 pixel font (digits, T, P, '.'), drawn at twice its
//! size: imageproc's text drawing needs a TrueType font, and none can be shipped or fetched.

use image::{Rgb, RgbImage};
use imageproc::drawing::{draw_filled_rect_mut, draw_hollow_rect_mut};
use imageproc::rect::Rect;

use crate::landmarks::LandmarkClass;
use crate::perception::Mask;

/// One detection to draw.
#[derive(Clone, Copy, Debug)]
pub struct Annotation<'a> {
    pub mask: &'a Mask,
    /// x0, y0, x1, y1 in image pixels.
    pub bbox: [f32; 4],
    pub class: LandmarkClass,
    pub confidence: f32,
    /// None: a detection no track took this frame.
    pub track_id: Option<u64>,
}

/// ultralytics' 20-colour palette, so a track looks as it would in its videos.
const PALETTE: [[u8; 3]; 20] = [
    [255, 56, 56],
    [255, 157, 151],
    [255, 112, 31],
    [255, 178, 29],
    [207, 210, 49],
    [72, 249, 10],
    [146, 204, 23],
    [61, 219, 134],
    [26, 147, 52],
    [0, 212, 187],
    [44, 153, 168],
    [0, 194, 255],
    [52, 69, 147],
    [100, 115, 255],
    [0, 24, 236],
    [132, 56, 255],
    [82, 0, 133],
    [203, 56, 255],
    [255, 149, 200],
    [255, 55, 199],
];
const UNTRACKED: [u8; 3] = [160, 160, 160];
/// Glyph pixel size on the image.
const SCALE: u32 = 2;

/// 3 × 5 glyphs, one row per 3-bit value, most significant bit on the left.
fn glyph(c: char) -> Option<[u8; 5]> {
    Some(match c {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 3, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 2, 2, 2],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        'T' => [7, 2, 2, 2, 2],
        'P' => [7, 5, 7, 4, 4],
        '.' => [0, 0, 0, 0, 2],
        ' ' => [0; 5],
        _ => return None,
    })
}

fn label_of(a: &Annotation<'_>) -> String {
    let letter = match a.class {
        LandmarkClass::Trunk => 'T',
        LandmarkClass::Pole => 'P',
    };
    match a.track_id {
        Some(id) => format!("{letter}{id} {:.2}", a.confidence),
        None => format!("{letter} {:.2}", a.confidence),
    }
}

/// Draws `text` with its top-left corner at (x, y), clipped to the image.
fn draw_text(image: &mut RgbImage, x: i64, y: i64, text: &str, colour: Rgb<u8>) {
    let (w, h) = (image.width() as i64, image.height() as i64);
    for (k, c) in text.chars().enumerate() {
        let Some(rows) = glyph(c) else { continue };
        for (r, bits) in rows.iter().enumerate() {
            for col in 0..3 {
                if bits & (4 >> col) == 0 {
                    continue;
                }
                for (dy, dx) in (0..SCALE).flat_map(|dy| (0..SCALE).map(move |dx| (dy, dx))) {
                    let px = x + ((k as u32 * 4 + col) * SCALE + dx) as i64;
                    let py = y + (r as u32 * SCALE + dy) as i64;
                    if (0..w).contains(&px) && (0..h).contains(&py) {
                        image.put_pixel(px as u32, py as u32, colour);
                    }
                }
            }
        }
    }
}

/// The frame with its detections drawn on it.
pub fn annotate(image: &RgbImage, detections: &[Annotation<'_>]) -> RgbImage {
    let mut out = image.clone();
    // Untracked first, so tracked ones are drawn over them.
    let mut order: Vec<&Annotation<'_>> = detections.iter().collect();
    order.sort_by_key(|a| a.track_id.is_some());
    for a in order {
        let colour = a
            .track_id
            .map_or(UNTRACKED, |id| PALETTE[id as usize % PALETTE.len()]);
        if a.track_id.is_some() {
            let (w, h) = out.dimensions();
            for (u, v) in a.mask.pixels().filter(|&(u, v)| u < w && v < h) {
                let p = out.get_pixel_mut(u, v);
                for c in 0..3 {
                    p.0[c] = ((u16::from(p.0[c]) + u16::from(colour[c])) / 2) as u8;
                }
            }
        }
        let [x0, y0, x1, y1] = a.bbox.map(|v| v.round() as i32);
        if x1 > x0 && y1 > y0 {
            draw_hollow_rect_mut(
                &mut out,
                Rect::at(x0, y0).of_size((x1 - x0) as u32, (y1 - y0) as u32),
                Rgb(colour),
            );
        }
        let label = label_of(a);
        let (lw, lh) = (label.chars().count() as u32 * 4 * SCALE + SCALE, 7 * SCALE);
        let top = (y0 - lh as i32).max(0);
        draw_filled_rect_mut(&mut out, Rect::at(x0, top).of_size(lw, lh), Rgb(colour));
        draw_text(
            &mut out,
            i64::from(x0) + i64::from(SCALE),
            i64::from(top) + i64::from(SCALE),
            &label,
            Rgb([255, 255, 255]),
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tracked_mask_is_tinted_boxed_and_labelled() {
        let image = RgbImage::from_pixel(40, 40, Rgb([0, 0, 0]));
        let mask = Mask {
            x0: 10,
            y0: 20,
            width: 4,
            height: 10,
            data: vec![true; 40],
        };
        let a = Annotation {
            mask: &mask,
            bbox: [10.0, 20.0, 14.0, 30.0],
            class: LandmarkClass::Pole,
            confidence: 0.91,
            track_id: Some(3),
        };
        assert_eq!(label_of(&a), "P3 0.91");
        let out = annotate(&image, &[a]);
        // Track 3's colour is palette entry 3, half-blended into black inside the mask.
        assert_eq!(out.get_pixel(12, 25).0, [127, 89, 14]);
        // The box outline in full colour; outside everything, black.
        assert_eq!(out.get_pixel(10, 29).0, PALETTE[3]);
        assert_eq!(out.get_pixel(30, 35).0, [0, 0, 0]);
        // The label sits on a filled band above the box: rows 6–19, its first glyph 'P' white
        // from (12, 8), the band's colour where the glyph has no pixel ((14, 10): P's second row
        // is 1 0 1, its middle column off).
        assert_eq!(out.get_pixel(12, 8).0, [255, 255, 255]);
        assert_eq!(out.get_pixel(14, 10).0, PALETTE[3]);
    }

    #[test]
    fn untracked_detections_are_grey_outlines_without_a_tint() {
        let image = RgbImage::from_pixel(20, 24, Rgb([10, 10, 10]));
        let mask = Mask {
            x0: 2,
            y0: 16,
            width: 4,
            height: 4,
            data: vec![true; 16],
        };
        let out = annotate(
            &image,
            &[Annotation {
                mask: &mask,
                bbox: [2.0, 16.0, 6.0, 20.0],
                class: LandmarkClass::Trunk,
                confidence: 0.5,
                track_id: None,
            }],
        );
        assert_eq!(out.get_pixel(3, 18).0, [10, 10, 10]);
        assert_eq!(out.get_pixel(2, 18).0, UNTRACKED);
    }
}
