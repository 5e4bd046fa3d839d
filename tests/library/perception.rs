//! The segmenter against a model written by another tool: tests/fixtures/tiny_seg.onnx
//! (scripts/make_model_fixture.py, the `onnx` package) has constant outputs whose decoding is
//! worked out by hand in that script's docstring.

use std::path::{Path, PathBuf};

use image::RgbImage;
use vinept::landmarks::LandmarkClass;
use vinept::perception::segmenter::{Segmenter, SegmenterOptions};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

fn library() -> PathBuf {
    vinept::environment::onnxruntime_library()
        .expect("libonnxruntime.so (scripts/setup installs it)")
}

#[test]
fn the_tiny_model_decodes_to_the_hand_worked_detections() {
    let options = SegmenterOptions {
        confidence: 0.8,
        iou: 0.7,
        ..Default::default()
    };
    let mut segmenter = Segmenter::load(&fixture("tiny_seg.onnx"), &library(), options).unwrap();
    assert_eq!(segmenter.names, vec!["trunk", "pole"]);
    assert_eq!(segmenter.input_size(), (64, 64));
    // A 128 × 64 image letterboxes into 64 × 64 at gain 0.5, 16 rows of padding on top.
    let detections = segmenter.segment(&RgbImage::new(128, 64)).unwrap();
    let summary: Vec<(LandmarkClass, f32, [f32; 4], usize)> = detections
        .iter()
        .map(|d| (d.class, d.confidence, d.bbox, d.mask.pixels().count()))
        .collect();
    // Pole 0.95 and trunk 0.90 over input box x 16–24, y 24–40 = image x 32–48, y 16–48, masks
    // of 16 × 32 px; the trunk at 0.85 is suppressed (IoU 0.78), the pole at 0.88 has no mask.
    assert_eq!(
        summary,
        vec![
            (LandmarkClass::Pole, 0.95, [32.0, 16.0, 48.0, 48.0], 512),
            (LandmarkClass::Trunk, 0.9, [32.0, 16.0, 48.0, 48.0], 512)
        ]
    );
    let (us, vs): (Vec<u32>, Vec<u32>) = detections[1].mask.pixels().unzip();
    assert_eq!(
        (
            us.iter().min(),
            us.iter().max(),
            vs.iter().min(),
            vs.iter().max()
        ),
        (Some(&32), Some(&47), Some(&16), Some(&47))
    );
    // θ_conf above 0.9 keeps only the pole; allowing trunks only, only the trunk.
    let strict = SegmenterOptions {
        confidence: 0.92,
        ..Default::default()
    };
    assert_eq!(
        Segmenter::load(&fixture("tiny_seg.onnx"), &library(), strict)
            .unwrap()
            .segment(&RgbImage::new(128, 64))
            .unwrap()
            .len(),
        1
    );
    let trunks = SegmenterOptions {
        allowed_classes: vec!["Trunk".into()],
        ..Default::default()
    };
    let only = Segmenter::load(&fixture("tiny_seg.onnx"), &library(), trunks)
        .unwrap()
        .segment(&RgbImage::new(128, 64))
        .unwrap();
    assert_eq!(
        only.iter().map(|d| d.class).collect::<Vec<_>>(),
        vec![LandmarkClass::Trunk]
    );
}

#[test]
fn bad_models_and_classes_are_named_in_the_error() {
    let dir = tempfile::tempdir().unwrap();
    let broken = dir.path().join("broken.onnx");
    std::fs::write(&broken, b"this is not a protobuf").unwrap();
    let load = |path: &Path, options: SegmenterOptions| {
        Segmenter::load(path, &library(), options)
            .err()
            .expect("an error")
            .to_string()
    };
    let e = load(&broken, SegmenterOptions::default());
    assert!(
        e.contains("broken.onnx") && e.contains("not a model ONNX Runtime can load"),
        "{e}"
    );
    let e = load(
        &dir.path().join("missing.onnx"),
        SegmenterOptions::default(),
    );
    assert!(
        e.contains("missing.onnx") && e.contains("no such file"),
        "{e}"
    );
    let e = load(
        &fixture("tiny_seg.onnx"),
        SegmenterOptions {
            allowed_classes: vec!["grape".into()],
            ..Default::default()
        },
    );
    assert!(
        e.contains("allowed class \"grape\" is not one of the model's classes"),
        "{e}"
    );
}
