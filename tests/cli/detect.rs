//! `vinept detect` end to end on PNGs written by another tool (tests/fixtures/segmenter/, written
//! by scripts/make_segmenter_golden.py with cv2), against what ultralytics itself predicts on them
//! with the same model (golden.json): the COCO results name every image by its file, hold the
//! same detections, and `vinept eval coco` scores them against those predictions taken as labels.

use std::path::Path;
use std::process::Command;

use serde_json::Value;

fn vinept(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_vinept"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap()
}

fn read(path: &Path) -> Value {
    serde_json::from_slice(
        &std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())),
    )
    .unwrap()
}

/// Row-major runs (0 first, as golden.json) to COCO's uncompressed RLE (column-major, 0 first).
fn column_major_runs(runs: &[u64], width: usize, height: usize) -> Vec<u64> {
    let mut mask = Vec::with_capacity(width * height);
    for (i, &n) in runs.iter().enumerate() {
        mask.extend(std::iter::repeat_n(i % 2 == 1, n as usize));
    }
    let (mut out, mut current, mut run) = (Vec::new(), false, 0u64);
    for x in 0..width {
        for y in 0..height {
            if mask[y * width + x] != current {
                out.push(run);
                (current, run) = (!current, 0);
            }
            run += 1;
        }
    }
    out.push(run);
    out
}

fn box_iou(a: [f64; 4], b: [f64; 4]) -> f64 {
    let w = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let h = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let area = |r: [f64; 4]| (r[2] - r[0]) * (r[3] - r[1]);
    w * h / (area(a) + area(b) - w * h)
}

#[test]
fn detect_finds_what_ultralytics_finds_and_eval_coco_scores_it() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let fixtures = root.join("tests/fixtures/segmenter");
    let golden = read(&fixtures.join("golden.json"));
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("detect");
    let confidence = golden["confidence"].as_f64().unwrap().to_string();
    let run = vinept(&[
        "detect",
        fixtures.to_str().unwrap(),
        "--confidence",
        &confidence,
        "--annotate",
        "--out",
        out.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{stderr}");

    let images = read(&out.join("images.json"));
    let ids: std::collections::BTreeMap<String, u64> = images["images"]
        .as_array()
        .unwrap()
        .iter()
        .map(|im| {
            (
                im["file_name"].as_str().unwrap().to_string(),
                im["id"].as_u64().unwrap(),
            )
        })
        .collect();
    let results = read(&out.join("detections.json"));
    let results = results.as_array().unwrap();
    let mut labels = Vec::new();
    let mut total = 0;
    for image in golden["images"].as_array().unwrap() {
        let file = image["file"].as_str().unwrap();
        let id = ids[file];
        let ours: Vec<&Value> = results.iter().filter(|r| r["image_id"] == id).collect();
        let theirs = image["detections"].as_array().unwrap();
        assert_eq!(ours.len(), theirs.len(), "{file}");
        for g in theirs {
            let b: Vec<f64> = g["bbox"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect();
            let category = g["class"].as_u64().unwrap() + 1;
            // The same detection: class, box (COCO's x, y, w, h) and score.
            let found = ours.iter().any(|r| {
                let c: Vec<f64> = r["bbox"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|v| v.as_f64().unwrap())
                    .collect();
                r["category_id"] == category
                    && box_iou(
                        [c[0], c[1], c[0] + c[2], c[1] + c[3]],
                        [b[0], b[1], b[2], b[3]],
                    ) > 0.9
                    && (r["score"].as_f64().unwrap() - g["confidence"].as_f64().unwrap()).abs()
                        < 1e-3
            });
            assert!(found, "{file}: ultralytics' {g} not among vinept's");
            let (w, h) = (
                image["width"].as_u64().unwrap() as usize,
                image["height"].as_u64().unwrap() as usize,
            );
            let runs: Vec<u64> = g["mask_runs"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_u64().unwrap())
                .collect();
            total += 1;
            // A prediction whose mask is empty (one in February) makes no label.
            if runs.iter().skip(1).step_by(2).sum::<u64>() == 0 {
                continue;
            }
            labels.push(serde_json::json!({
                "id": labels.len() + 1, "image_id": id, "category_id": category, "iscrowd": 0,
                "bbox": [b[0], b[1], b[2] - b[0], b[3] - b[1]], "area": (b[2] - b[0]) * (b[3] - b[1]),
                "segmentation": {"size": [h, w], "counts": column_major_runs(&runs, w, h)},
            }));
        }
        // The annotated copy: the image's size, with something drawn on it.
        let drawn = image::open(
            out.join("annotated")
                .join(Path::new(file).with_extension("png")),
        )
        .unwrap()
        .to_rgb8();
        let original = image::open(fixtures.join(file)).unwrap().to_rgb8();
        assert_eq!(drawn.dimensions(), original.dimensions());
        assert!(
            theirs.is_empty() || drawn != original,
            "{file}: nothing drawn"
        );
    }
    assert!(total > 20, "{total} detections compared");

    // ultralytics' predictions as labels: vinept's results score AP50 1 on them (the one without
    // a label is the lowest-scored pole, so it costs no precision).
    let mut gt = images.clone();
    gt["annotations"] = Value::Array(labels);
    let gt_path = dir.path().join("labels.json");
    std::fs::write(&gt_path, serde_json::to_vec(&gt).unwrap()).unwrap();
    let scored = vinept(&[
        "eval",
        "coco",
        out.join("detections.json").to_str().unwrap(),
        "--gt",
        gt_path.to_str().unwrap(),
        "--json",
    ]);
    assert!(
        scored.status.success(),
        "{}",
        String::from_utf8_lossy(&scored.stderr)
    );
    let summary: Value = serde_json::from_slice(&scored.stdout).unwrap();
    println!("{summary}");
    for class in ["trunk", "pole"] {
        for kind in ["bbox", "segm"] {
            let ap50 = summary[kind]["per_class"][class]["ap50"]
                .as_f64()
                .unwrap_or_else(|| panic!("{kind} {class} in {summary}"));
            assert!(ap50 > 0.99, "{kind} {class} AP50 {ap50}");
        }
    }

    // The same run numbered as the labels' images: their ids, so eval coco takes the results.
    let renumbered = dir.path().join("renumbered");
    let mut shuffled = gt.clone();
    for (i, im) in shuffled["images"]
        .as_array_mut()
        .unwrap()
        .iter_mut()
        .enumerate()
    {
        im["id"] = Value::from(100 + i as u64);
    }
    shuffled["annotations"] = Value::Array(Vec::new());
    let shuffled_path = dir.path().join("ids.json");
    std::fs::write(&shuffled_path, serde_json::to_vec(&shuffled).unwrap()).unwrap();
    let run = vinept(&[
        "detect",
        fixtures.to_str().unwrap(),
        "--confidence",
        &confidence,
        "--images",
        shuffled_path.to_str().unwrap(),
        "--out",
        renumbered.to_str().unwrap(),
    ]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let results = read(&renumbered.join("detections.json"));
    assert!(results
        .as_array()
        .unwrap()
        .iter()
        .all(|r| r["image_id"].as_u64().unwrap() >= 100));
    assert!(
        !renumbered.join("images.json").exists(),
        "the labels' file lists the images already"
    );

    // A folder without images, and a missing file, are errors naming them.
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let run = vinept(&[
        "detect",
        empty.to_str().unwrap(),
        "--out",
        dir.path().join("x").to_str().unwrap(),
    ]);
    assert!(
        !run.status.success()
            && String::from_utf8_lossy(&run.stderr).contains("no JPEG or PNG file in this folder")
    );
}
