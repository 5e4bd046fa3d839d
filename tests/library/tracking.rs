//! BoT-SORT against ultralytics' own: tests/fixtures/botsort_golden.json holds synthetic detection
//! sequences and, per frame, the rows ultralytics' BOTSORT (botsort.yaml, ReID off) output for
//! them (scripts/make_tracking_golden.py). Our tracker, fed the same detections (and, for the
//! moving camera, the same frame-to-frame warps), must output the same detections with the same
//! boxes (1e-3 px), scores and classes, in the same order, under track ids that correspond one to
//! one over the whole sequence.

use std::collections::HashMap;
use std::path::Path;

use serde_json::Value;
use vinept::perception::tracker::{BotSort, TrackedObject, TrackerDetection, TrackerOptions};

const BOX_TOLERANCE: f64 = 1e-3;

fn golden() -> Value {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/botsort_golden.json");
    serde_json::from_str(&std::fs::read_to_string(&path).expect("the golden file"))
        .expect("valid JSON")
}

fn f(v: &Value) -> f64 {
    v.as_f64().expect("a number")
}

fn sequence<'a>(golden: &'a Value, name: &str) -> &'a [Value] {
    golden["sequences"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"] == name)
        .expect("the sequence")["frames"]
        .as_array()
        .unwrap()
}

fn detections(frame: &Value) -> Vec<TrackerDetection> {
    let rows = frame["detections"].as_array().unwrap();
    rows.iter()
        .map(|r| {
            let r = r.as_array().unwrap();
            // The fixture holds float32 values exactly.
            TrackerDetection {
                bbox: [0, 1, 2, 3].map(|k| f(&r[k]) as f32),
                score: f(&r[4]) as f32,
                class: r[5].as_u64().unwrap() as usize,
            }
        })
        .collect()
}

fn motion(frame: &Value) -> Option<[[f64; 3]; 2]> {
    frame["motion"]
        .as_array()
        .map(|rows| [0, 1].map(|i| [0, 1, 2].map(|j| f(&rows[i][j]))))
}

/// Ultralytics' row: x0, y0, x1, y1, track id, score, class, detection index.
struct Reference {
    bbox: [f64; 4],
    track_id: u64,
    score: f64,
    class: usize,
    detection: usize,
}

fn reference(frame: &Value) -> Vec<Reference> {
    frame["tracks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            let r = r.as_array().unwrap();
            Reference {
                bbox: [0, 1, 2, 3].map(|k| f(&r[k])),
                track_id: r[4].as_u64().unwrap(),
                score: f(&r[5]),
                class: r[6].as_u64().unwrap() as usize,
                detection: r[7].as_u64().unwrap() as usize,
            }
        })
        .collect()
}

struct Agreement {
    frames: usize,
    rows: usize,
    tracks: usize,
    identical_ids: bool,
    max_box_error: f64,
    /// Rows whose box is the same float32 as ultralytics' (the fixture's shortest decimals read back).
    bit_identical_boxes: usize,
    disagreements: Vec<String>,
}

fn compare(name: &str) -> Agreement {
    let golden = golden();
    let mut tracker = BotSort::new(TrackerOptions::default());
    let (mut ours_to_theirs, mut theirs_to_ours) = (HashMap::new(), HashMap::new());
    let mut agreement = Agreement {
        frames: 0,
        rows: 0,
        tracks: 0,
        identical_ids: true,
        max_box_error: 0.0,
        bit_identical_boxes: 0,
        disagreements: Vec::new(),
    };
    for (t, frame) in sequence(&golden, name).iter().enumerate() {
        let frame_no = t + 1;
        let ours: Vec<TrackedObject> = tracker.update(&detections(frame), motion(frame));
        let theirs = reference(frame);
        agreement.frames += 1;
        let ours_idx: Vec<usize> = ours.iter().map(|o| o.detection).collect();
        let theirs_idx: Vec<usize> = theirs.iter().map(|r| r.detection).collect();
        if ours_idx != theirs_idx {
            agreement.disagreements.push(format!(
                "frame {frame_no}: detections output {ours_idx:?}, ultralytics {theirs_idx:?}"
            ));
        }
        let by_detection: HashMap<usize, &TrackedObject> =
            ours.iter().map(|o| (o.detection, o)).collect();
        for r in &theirs {
            let Some(o) = by_detection.get(&r.detection) else {
                continue;
            };
            agreement.rows += 1;
            let error = (0..4)
                .map(|k| (f64::from(o.bbox[k]) - r.bbox[k]).abs())
                .fold(0.0, f64::max);
            agreement.max_box_error = agreement.max_box_error.max(error);
            agreement.bit_identical_boxes +=
                usize::from((0..4).all(|k| o.bbox[k] == r.bbox[k] as f32));
            if error > BOX_TOLERANCE {
                agreement.disagreements.push(format!(
                    "frame {frame_no}, detection {}: box {:?}, ultralytics {:?}",
                    r.detection, o.bbox, r.bbox
                ));
            }
            if f64::from(o.score) != r.score || o.class != r.class {
                agreement.disagreements.push(format!(
                    "frame {frame_no}, detection {}: score/class {}/{}, ultralytics {}/{}",
                    r.detection, o.score, o.class, r.score, r.class
                ));
            }
            agreement.identical_ids &= o.track_id == r.track_id;
            let theirs_for_ours = *ours_to_theirs.entry(o.track_id).or_insert(r.track_id);
            let ours_for_theirs = *theirs_to_ours.entry(r.track_id).or_insert(o.track_id);
            if theirs_for_ours != r.track_id || ours_for_theirs != o.track_id {
                agreement.disagreements.push(format!(
                    "frame {frame_no}, detection {}: our track {} is ultralytics' {} here but {theirs_for_ours} before (theirs {} was our {ours_for_theirs})",
                    r.detection, o.track_id, r.track_id, r.track_id
                ));
            }
        }
    }
    agreement.tracks = ours_to_theirs.len();
    println!(
        "{name}: {} frames, {} rows and {} tracks compared; ids identical: {}; largest box difference {:.2e} px, boxes bit-identical in f32: {}/{}; {} disagreements",
        agreement.frames,
        agreement.rows,
        agreement.tracks,
        agreement.identical_ids,
        agreement.max_box_error,
        agreement.bit_identical_boxes,
        agreement.rows,
        agreement.disagreements.len()
    );
    agreement
}

fn assert_agrees(name: &str, min_rows: usize) {
    let agreement = compare(name);
    assert!(
        agreement.disagreements.is_empty(),
        "{name}: {} disagreements with ultralytics:\n{}",
        agreement.disagreements.len(),
        agreement.disagreements.join("\n")
    );
    assert!(
        agreement.frames >= 50 && agreement.rows >= min_rows && agreement.tracks >= 8,
        "{name}: too little compared"
    );
}

#[test]
fn the_fixture_was_made_with_the_default_options() {
    let golden = golden();
    let o = &golden["options"];
    let d = TrackerOptions::default();
    assert_eq!(
        (
            f(&o["track_high_thresh"]),
            f(&o["track_low_thresh"]),
            f(&o["new_track_thresh"]),
            f(&o["match_thresh"])
        ),
        (0.25, 0.1, 0.25, 0.8),
        "botsort.yaml changed: update TrackerOptions::default"
    );
    assert_eq!(
        (
            d.track_high_thresh,
            d.track_low_thresh,
            d.new_track_thresh,
            d.match_thresh
        ),
        (0.25, 0.1, 0.25, 0.8)
    );
    assert_eq!(
        (o["track_buffer"].as_u64(), o["fuse_score"].as_bool()),
        (Some(u64::from(d.track_buffer)), Some(d.fuse_score))
    );
    assert_eq!(d.frame_rate, 30.0);
}

#[test]
fn a_static_camera_tracks_as_ultralytics() {
    assert_agrees("static", 300);
}

#[test]
fn a_moving_camera_tracks_as_ultralytics() {
    assert_agrees("moving", 300);
}
