//! vinept's YOLOv8-seg decoding against ultralytics' own predictions with the same ONNX model
//! and onnxruntime (tests/fixtures/segmenter/golden.json, scripts/make_segmenter_golden.py):
//! the same detections in the same order, classes, confidences, boxes and masks.
//!
//! VINEPT_SEGMENTER_GOLDEN=<dir>/golden.json runs it on another golden set (e.g. every test
//! image at full size) and VINEPT_SEGMENTER_MODEL on another model file; the figures are printed
//! (`-- --nocapture`).

use std::path::{Path, PathBuf};

use serde::Deserialize;
use sha2::{Digest, Sha256};
use vinept::eval::perception::detection::box_iou;
use vinept::perception::segmenter::{Segmenter, SegmenterOptions};
use vinept::perception::Detection;

#[derive(Deserialize)]
struct Golden {
    model_sha256: String,
    model: String,
    confidence: f32,
    iou: f32,
    images: Vec<GoldenImage>,
}

#[derive(Deserialize)]
struct GoldenImage {
    file: String,
    width: u32,
    height: u32,
    detections: Vec<GoldenDetection>,
}

#[derive(Deserialize)]
struct GoldenDetection {
    class: usize,
    confidence: f32,
    bbox: [f32; 4],
    /// Row-major runs over the image, alternating 0 and 1, starting with 0.
    mask_runs: Vec<usize>,
}

fn decode_runs(runs: &[usize], len: usize) -> Vec<bool> {
    let mut mask = Vec::with_capacity(len);
    for (i, &n) in runs.iter().enumerate() {
        mask.extend(std::iter::repeat_n(i % 2 == 1, n));
    }
    assert_eq!(mask.len(), len, "runs cover the image");
    mask
}

fn full_mask(d: &Detection, width: u32, height: u32) -> Vec<bool> {
    let mut mask = vec![false; (width * height) as usize];
    for (u, v) in d.mask.pixels() {
        mask[(v * width + u) as usize] = true;
    }
    mask
}

#[test]
fn decoding_agrees_with_ultralytics_on_the_same_model() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let golden_path = std::env::var_os("VINEPT_SEGMENTER_GOLDEN")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join("tests/fixtures/segmenter/golden.json"));
    let golden: Golden = serde_json::from_slice(&std::fs::read(&golden_path).unwrap()).unwrap();
    let model = std::env::var_os("VINEPT_SEGMENTER_MODEL")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join("models").join(&golden.model));
    let sha = format!("{:x}", Sha256::digest(std::fs::read(&model).unwrap()));
    assert_eq!(
        sha,
        golden.model_sha256,
        "{} is not the model {} was made with: rerun scripts/make_segmenter_golden.py",
        model.display(),
        golden_path.display()
    );

    let library = vinept::environment::onnxruntime_library()
        .expect("libonnxruntime.so (scripts/setup installs it)");
    let options = SegmenterOptions {
        confidence: golden.confidence,
        iou: golden.iou,
        ..Default::default()
    };
    let mut segmenter = Segmenter::load(&model, &library, options).unwrap();
    let (
        mut compared,
        mut max_conf,
        mut max_box,
        mut min_iou,
        mut iou_sum,
        mut differing_pixels,
        mut mask_pixels,
        mut ties,
    ) = (0, 0f32, 0f32, 1f64, 0f64, 0usize, 0usize, 0usize);
    for image in &golden.images {
        let rgb = image::open(golden_path.with_file_name(&image.file))
            .unwrap()
            .to_rgb8();
        assert_eq!(rgb.dimensions(), (image.width, image.height));
        let ours = segmenter.segment(&rgb).unwrap();
        let listed = |v: Vec<(usize, f32, [f32; 4])>| {
            v.iter()
                .map(|(c, s, b)| {
                    format!(
                        "{c} {s:.4} [{:.1} {:.1} {:.1} {:.1}]",
                        b[0], b[1], b[2], b[3]
                    )
                })
                .collect::<Vec<_>>()
                .join("\n  ")
        };
        assert_eq!(
            ours.len(),
            image.detections.len(),
            "{}: vinept\n  {}\nultralytics\n  {}",
            image.file,
            listed(
                ours.iter()
                    .map(|d| (d.class_index, d.confidence, d.bbox))
                    .collect()
            ),
            listed(
                image
                    .detections
                    .iter()
                    .map(|d| (d.class, d.confidence, d.bbox))
                    .collect()
            )
        );
        for (k, (d, g)) in ours.iter().zip(&image.detections).enumerate() {
            assert_eq!(d.class_index, g.class, "{} detection {k}", image.file);
            max_conf = max_conf.max((d.confidence - g.confidence).abs());
            let box_difference = d
                .bbox
                .iter()
                .zip(&g.bbox)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f32::max);
            // Two anchors on one object can score within the input's rounding (≈ 1e-5) of each
            // other; NMS then keeps either, and the kept box is the neighbouring anchor's. Such a
            // tie is counted, not failed, while the two boxes overlap at IoU > 0.9.
            if box_difference > 1e-2 && box_iou(d.bbox.map(f64::from), g.bbox.map(f64::from)) > 0.9
            {
                eprintln!(
                    "{} detection {k}: a tie at confidence {:.6}: box {:?}, ultralytics {:?}",
                    image.file, d.confidence, d.bbox, g.bbox
                );
                ties += 1;
            } else {
                max_box = max_box.max(box_difference);
            }
            let (a, b) = (
                full_mask(d, image.width, image.height),
                decode_runs(&g.mask_runs, (image.width * image.height) as usize),
            );
            let inter = a.iter().zip(&b).filter(|(x, y)| **x && **y).count();
            let union = a.iter().zip(&b).filter(|(x, y)| **x || **y).count();
            let iou = if union == 0 {
                1.0
            } else {
                inter as f64 / union as f64
            };
            min_iou = min_iou.min(iou);
            iou_sum += iou;
            differing_pixels += union - inter;
            mask_pixels += b.iter().filter(|x| **x).count();
            compared += 1;
        }
    }
    println!(
        "{} images, {compared} detections identical in order and class; largest confidence difference {max_conf:.2e}, box {max_box:.2e} px (ties of two anchors, the other box kept: {ties}); mask IoU min {min_iou:.4} mean {:.5}, {differing_pixels} of {mask_pixels} mask pixels differ",
        golden.images.len(),
        iou_sum / compared.max(1) as f64
    );
    assert!(compared > 0, "the golden set has detections");
    assert!(
        max_conf < 1e-4 && max_box < 1e-2,
        "confidence {max_conf}, box {max_box} px"
    );
    assert!(
        ties * 50 <= compared,
        "{ties} of {compared} detections took another anchor's box: more than ties explain"
    );
    assert!(min_iou > 0.98, "mask IoU {min_iou}");
}
