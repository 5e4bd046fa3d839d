//! vinept's perception metrics against pycocotools 2.0.11 and TrackEval 1.3.0 on the golden case
//! of `scripts/check_perception_metrics.py` (tests/fixtures/metrics: its inputs and the reference
//! tools' numbers). The case is also written back through vinept's writers, with vinept's numbers
//! as metrics.json, to `target/tmp/perception_metrics/`, where
//! `scripts/check_perception_metrics.py --check` can run the reference tools on it.

use std::path::Path;

use crate::common;

use serde_json::{json, Value};
use vinept::eval::perception::detection::{AveragePrecision, DetectionSummary, IouType};
use vinept::eval::perception::formats::{
    coco_summary, mot_hota, read_coco_ground_truth, read_coco_results, read_mot,
    write_coco_ground_truth, write_coco_results, write_mot,
};
use vinept::eval::perception::tracking::{combine_sequences, Hota};

fn detection_json(summary: &DetectionSummary) -> Value {
    let ap = |a: &AveragePrecision| json!({"ap50": a.ap50, "ap": a.ap});
    let mut per: serde_json::Map<String, Value> = summary
        .per_class
        .iter()
        .map(|(c, a)| (c.name().to_string(), ap(a)))
        .collect();
    per.insert("all".into(), ap(&summary.all));
    Value::Object(per)
}

/// vinept's numbers for a case folder, in the layout of reference.json.
fn metrics(folder: &Path) -> Value {
    let images = read_coco_ground_truth(&folder.join("coco/ground_truth.json")).unwrap();
    let results = read_coco_results(&folder.join("coco/results.json"), &images).unwrap();
    let detection = json!({
        "segm": detection_json(&coco_summary(&images, &results, IouType::Segm)),
        "bbox": detection_json(&coco_summary(&images, &results, IouType::Bbox)),
    });
    let mut names: Vec<String> = std::fs::read_dir(folder.join("mot"))
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    names.sort();
    let mut sequences = serde_json::Map::new();
    let mut by_class: std::collections::BTreeMap<String, Vec<Hota>> = Default::default();
    for name in &names {
        let dir = folder.join("mot").join(name);
        let hota = mot_hota(
            &read_mot(&dir.join("gt.txt")).unwrap(),
            &read_mot(&dir.join("tracker.txt")).unwrap(),
        )
        .unwrap();
        sequences.insert(name.clone(), serde_json::to_value(hota.scores()).unwrap());
        by_class
            .entry(name.rsplit_once('_').unwrap().1.to_string())
            .or_default()
            .push(hota);
    }
    let overall: serde_json::Map<String, Value> = by_class
        .iter()
        .map(|(c, h)| {
            (
                c.clone(),
                serde_json::to_value(combine_sequences(h).scores()).unwrap(),
            )
        })
        .collect();
    json!({"detection": detection, "tracking": {"sequences": sequences, "overall": overall}})
}

/// The largest absolute difference between two metric trees of the same shape, and where.
fn largest_difference(a: &Value, b: &Value, at: &str) -> (f64, String) {
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            assert_eq!(
                x.keys().collect::<Vec<_>>(),
                y.keys().collect::<Vec<_>>(),
                "keys at {at}"
            );
            x.iter()
                .map(|(k, v)| largest_difference(v, &y[k], &format!("{at}.{k}")))
                .fold((0.0, String::new()), |m, d| if d.0 > m.0 { d } else { m })
        }
        (Value::Null, Value::Null) => (0.0, at.into()),
        (Value::Number(x), Value::Number(y)) => {
            ((x.as_f64().unwrap() - y.as_f64().unwrap()).abs(), at.into())
        }
        _ => (f64::INFINITY, at.into()),
    }
}

#[test]
fn agrees_with_pycocotools_and_trackeval() {
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/metrics");
    let reference: Value =
        serde_json::from_slice(&std::fs::read(fixture.join("reference.json")).unwrap()).unwrap();
    let ours = metrics(&fixture);
    let (difference, at) = largest_difference(&reference, &ours, "");
    println!("largest difference to the reference tools: {difference:e} at {at}");
    assert!(difference <= 1e-6, "{difference} at {at}\nours {ours:#}");

    // The same case through vinept's writers: same numbers again, and a folder for --check.
    let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join("perception_metrics");
    let _ = std::fs::remove_dir_all(&out);
    std::fs::create_dir_all(out.join("coco")).unwrap();
    let images = read_coco_ground_truth(&fixture.join("coco/ground_truth.json")).unwrap();
    let results = read_coco_results(&fixture.join("coco/results.json"), &images).unwrap();
    write_coco_ground_truth(&out.join("coco/ground_truth.json"), &images).unwrap();
    write_coco_results(&out.join("coco/results.json"), &images, &results).unwrap();
    for entry in std::fs::read_dir(fixture.join("mot")).unwrap() {
        let name = entry.unwrap().file_name();
        std::fs::create_dir_all(out.join("mot").join(&name)).unwrap();
        for file in ["gt.txt", "tracker.txt"] {
            write_mot(
                &out.join("mot").join(&name).join(file),
                &read_mot(&fixture.join("mot").join(&name).join(file)).unwrap(),
            )
            .unwrap();
        }
    }
    let rewritten = metrics(&out);
    assert_eq!(largest_difference(&ours, &rewritten, "").0, 0.0);
    std::fs::write(
        out.join("metrics.json"),
        serde_json::to_vec_pretty(&rewritten).unwrap(),
    )
    .unwrap();
}

#[test]
fn the_eval_coco_and_eval_mot_commands_print_the_reference_tools_numbers() {
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/metrics");
    let reference: Value =
        serde_json::from_slice(&std::fs::read(fixture.join("reference.json")).unwrap()).unwrap();
    let path = |p: &str| fixture.join(p).to_string_lossy().into_owned();
    let run = common::vinept(&[
        "eval",
        "coco",
        &path("coco/results.json"),
        "--gt",
        &path("coco/ground_truth.json"),
        "--json",
    ]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let printed: Value = serde_json::from_slice(&run.stdout).unwrap();
    for iou_type in ["bbox", "segm"] {
        for class in ["trunk", "pole"] {
            for key in ["ap50", "ap"] {
                let (ours, theirs) = (
                    &printed[iou_type]["per_class"][class][key],
                    &reference["detection"][iou_type][class][key],
                );
                assert!(
                    (ours.as_f64().unwrap() - theirs.as_f64().unwrap()).abs() <= 1e-6,
                    "{iou_type} {class} {key}: {ours} vs pycocotools {theirs}"
                );
            }
        }
    }
    let table = common::vinept(&[
        "eval",
        "coco",
        &path("coco/results.json"),
        "--gt",
        &path("coco/ground_truth.json"),
    ]);
    let text = String::from_utf8_lossy(&table.stdout);
    assert!(
        text.contains("| trunk | 0.502 | 0.208 | 0.385 | 0.105 |"),
        "{text}"
    );

    let run = common::vinept(&[
        "eval",
        "mot",
        &path("mot/north_trunk/tracker.txt"),
        "--gt",
        &path("mot/north_trunk/gt.txt"),
        "--json",
    ]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let printed: Value = serde_json::from_slice(&run.stdout).unwrap();
    for key in ["HOTA", "DetA", "AssA", "LocA"] {
        let (ours, theirs) = (
            &printed[key],
            &reference["tracking"]["sequences"]["north_trunk"][key],
        );
        assert!(
            (ours.as_f64().unwrap() - theirs.as_f64().unwrap()).abs() <= 1e-6,
            "{key}: {ours} vs TrackEval {theirs}"
        );
    }
    let missing = common::vinept(&[
        "eval",
        "coco",
        "/no/such/results.json",
        "--gt",
        &path("coco/ground_truth.json"),
    ]);
    assert!(
        !missing.status.success()
            && String::from_utf8_lossy(&missing.stderr).contains("/no/such/results.json")
    );
}
