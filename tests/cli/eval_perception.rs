//! `vinept eval perception` end to end on two simulated one-second campaigns through the tiny
//! constant-output model (tests/fixtures/tiny_seg.onnx): the table has a row per class and
//! campaign plus the overall rows, every frame is evaluated against the simulator's instance
//! masks, and the numbers are those the COCO and MOTChallenge files it exports give through the
//! readers checked against pycocotools and TrackEval (tests/perception_metrics.rs).

use crate::common;

use common::{fixture, text, tiny_campaign, vinept};
use vinept::eval::perception::detection::IouType;
use vinept::eval::perception::formats::{
    coco_summary, mot_hota, read_coco_ground_truth, read_coco_results, read_mot,
};
use vinept::landmarks::LandmarkClass;

#[test]
fn the_table_is_what_the_exported_coco_and_mot_files_give() {
    let dir = tempfile::tempdir().unwrap();
    let mut mcaps = Vec::new();
    for (name, season) in [("feb", "february"), ("aug", "august")] {
        let campaign = tiny_campaign(dir.path(), name, season, 1.0);
        let mcap = dir
            .path()
            .join(format!("{name}.mcap"))
            .to_string_lossy()
            .into_owned();
        let sim = vinept(&["simulate", &campaign, "--out", &mcap]);
        assert!(sim.status.success(), "{}", text(&sim));
        mcaps.push(mcap);
    }
    let out = dir.path().join("eval");
    let (model, out_arg) = (fixture("tiny_seg.onnx"), out.to_string_lossy().into_owned());
    let mut args = vec!["eval", "perception", "--model", &model];
    args.extend([
        "--out",
        &out_arg,
        "--export",
        "--every",
        "1",
        "--min-area",
        "1",
    ]);
    args.extend(mcaps.iter().map(String::as_str));
    let run = vinept(&args);
    assert!(run.status.success(), "{}", text(&run));
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        stdout.starts_with(
            "| Class | Sequence | Frames | Box mAP50 | Mask mAP50 | HOTA | AssA | DetA |"
        ),
        "{stdout}"
    );

    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("table.json")).unwrap()).unwrap();
    for c in summary["campaigns"].as_array().unwrap() {
        assert_eq!(c["frames_evaluated"], 31, "{c}");
        assert_eq!(c["frames_without_ground_truth"], 0, "{c}");
    }
    let rows = summary["rows"].as_array().unwrap();
    let sequences: Vec<(String, String)> = rows
        .iter()
        .map(|r| {
            (
                r["class"].as_str().unwrap().to_string(),
                r["sequence"].as_str().unwrap().to_string(),
            )
        })
        .collect();
    let want: Vec<(String, String)> = ["trunk", "pole"]
        .iter()
        .flat_map(|c| ["feb", "aug", "Overall"].map(|s| (c.to_string(), s.to_string())))
        .collect();
    assert_eq!(sequences, want);

    // The exported files: 62 images with the simulator's masks, the model's two constant
    // detections in each.
    let export = out.join("export");
    let images = read_coco_ground_truth(&export.join("coco/ground_truth.json")).unwrap();
    let results = read_coco_results(&export.join("coco/results.json"), &images).unwrap();
    assert_eq!(images.len(), 62);
    assert!(images.iter().all(|i| (i.width, i.height) == (160, 120)));
    assert!(
        images.iter().map(|i| i.ground_truth.len()).sum::<usize>() > 62,
        "landmarks in view"
    );
    assert!(results.values().all(|d| d.len() == 2));
    let row = |class: &str, seq: &str| {
        rows.iter()
            .find(|r| r["class"] == class && r["sequence"] == seq)
            .unwrap()
    };
    for (class, name) in [
        (LandmarkClass::Trunk, "trunk"),
        (LandmarkClass::Pole, "pole"),
    ] {
        let (boxes, masks) = (
            coco_summary(&images, &results, IouType::Bbox),
            coco_summary(&images, &results, IouType::Segm),
        );
        let overall = row(name, "Overall");
        assert_eq!(
            overall["box_ap50"].as_f64(),
            boxes.per_class[&class].ap50,
            "{overall}"
        );
        assert_eq!(
            overall["mask_ap50"].as_f64(),
            masks.per_class[&class].ap50,
            "{overall}"
        );
        for seq in ["feb", "aug"] {
            let folder = export.join("mot").join(format!("{seq}_{name}"));
            let hota = mot_hota(
                &read_mot(&folder.join("gt.txt")).unwrap(),
                &read_mot(&folder.join("tracker.txt")).unwrap(),
            )
            .unwrap()
            .scores();
            let r = row(name, seq);
            assert!(
                (r["HOTA"].as_f64().unwrap() - hota.hota).abs() < 1e-12
                    && (r["AssA"].as_f64().unwrap() - hota.ass_a).abs() < 1e-12,
                "{r} vs {hota:?}"
            );
        }
    }

    // The tracker's input, for scripts/compare_trackers.py: every frame, in the order the MOT
    // files number them, and the detections it tracked are the MOT rows of their class.
    for seq in ["feb", "aug"] {
        let input: serde_json::Value = serde_json::from_slice(
            &std::fs::read(export.join(format!("tracker_input/{seq}.json"))).unwrap(),
        )
        .unwrap();
        assert_eq!(
            input["tracker"]["options"]["track_buffer"], 30,
            "{}",
            input["tracker"]
        );
        let frames = input["frames"].as_array().unwrap();
        assert_eq!(frames.len(), 31);
        for name in ["trunk", "pole"] {
            let mot = read_mot(
                &export
                    .join("mot")
                    .join(format!("{seq}_{name}"))
                    .join("tracker.txt"),
            )
            .unwrap();
            let mut tracked = Vec::new();
            for (k, f) in frames.iter().enumerate() {
                for d in f["detections"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .filter(|d| d["class"] == name && !d["track_id"].is_null())
                {
                    let b: Vec<f64> = d["bbox"]
                        .as_array()
                        .unwrap()
                        .iter()
                        .map(|v| v.as_f64().unwrap() as f32 as f64)
                        .collect();
                    tracked.push((
                        k as u32 + 1,
                        d["track_id"].as_u64().unwrap(),
                        [b[0], b[1], b[2], b[3]],
                    ));
                }
            }
            let rows: Vec<(u32, u64, [f64; 4])> = mot
                .iter()
                .map(|r| (r.frame, r.id, r.bbox.map(|v| v as f32 as f64)))
                .collect();
            assert_eq!(rows, tracked, "{seq} {name}");
        }
    }
    assert!(
        frames_tracked(&export.join("tracker_input/feb.json")) > 0,
        "the tiny model's detections are tracked"
    );

    // A missing ground-truth topic, and a campaign without its ground-truth map, are named.
    let run = vinept(&[
        "eval",
        "perception",
        "--model",
        &model,
        "--out",
        &out_arg,
        "--gt-topic",
        "/nope",
        &mcaps[0],
    ]);
    let e = text(&run);
    assert!(
        !run.status.success() && e.contains("feb.mcap: no ground-truth topic /nope"),
        "{e}"
    );
    std::fs::remove_file(dir.path().join("aug_gt.geojson")).unwrap();
    let run = vinept(&[
        "eval",
        "perception",
        "--model",
        &model,
        "--out",
        &out_arg,
        &mcaps[1],
    ]);
    let e = text(&run);
    assert!(
        !run.status.success() && e.contains("aug_gt.geojson") && e.contains("pass --gt"),
        "{e}"
    );
}

/// Frames in which the tracker took at least one detection.
fn frames_tracked(path: &std::path::Path) -> usize {
    let input: serde_json::Value = serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();
    input["frames"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|f| {
            f["detections"]
                .as_array()
                .unwrap()
                .iter()
                .any(|d| !d["track_id"].is_null())
        })
        .count()
}
