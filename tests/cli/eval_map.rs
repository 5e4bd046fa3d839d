//! `vinept eval --gt GT MAP` end to end on the hand-made case of tests/fixtures/map_eval/ (its
//! README lays it out and works every number below by hand): per-class scores, map.csv and
//! map.geojson alike, the ENU CSV ground truth like the GeoJSON one, `--by-rows` in the order of a
//! trajectory that drives rows 2, 0, 1 and in row-number order, the tables, and clear errors.

use crate::common;

use common::{fixture, text, vinept};
use serde_json::Value;

/// Map coordinates are rounded to 1e-9° (as vinept's map.csv), so hand-worked errors hold to 0.1 mm.
const TOLERANCE: f64 = 2e-4;

fn eval_json(args: &[&str]) -> Value {
    let mut all = vec!["eval"];
    all.extend_from_slice(args);
    all.push("--json");
    let o = vinept(&all);
    assert!(o.status.success(), "{}", text(&o));
    serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("{e}: {}", text(&o)))
}

fn map_eval(name: &str) -> String {
    fixture(&format!("map_eval/{name}"))
}

fn class<'a>(classes: &'a Value, name: &str) -> &'a Value {
    classes
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["class"] == name)
        .unwrap_or_else(|| panic!("no {name} in {classes}"))
}

/// Asserts a class's counts (truth, mapped, matched, FP, duplicates, FN) and MAE and TP%.
fn assert_class(c: &Value, counts: [u64; 6], mae: f64, tp_percent: f64) {
    let n = |key: &str| c[key].as_u64().unwrap_or_else(|| panic!("{key} in {c}"));
    assert_eq!(
        [
            n("ground_truth"),
            n("estimated"),
            n("matched"),
            n("false_positives"),
            n("duplicates"),
            n("false_negatives")
        ],
        counts,
        "{c}"
    );
    assert_close(c, "mae", mae);
    assert!(
        (c["tp_percent"].as_f64().unwrap() - tp_percent).abs() < 1e-9,
        "TP% {} not {tp_percent}",
        c["tp_percent"]
    );
}

fn assert_close(c: &Value, key: &str, expected: f64) {
    let v = c[key].as_f64().unwrap_or_else(|| panic!("{key} in {c}"));
    assert!(
        (v - expected).abs() < TOLERANCE,
        "{key} = {v}, by hand {expected}"
    );
}

#[test]
fn scores_the_fixture_as_worked_by_hand_from_any_file_format() {
    let (gt, map) = (map_eval("gt.geojson"), map_eval("map.geojson"));
    let scores = eval_json(&["--gt", &gt, &map]);
    assert_eq!(
        (
            scores["gates"]["pole"].as_f64(),
            scores["gates"]["trunk"].as_f64()
        ),
        (Some(0.5), Some(0.5))
    );
    assert_eq!(
        (
            scores["datum"]["lat"].as_f64(),
            scores["datum"]["lon"].as_f64()
        ),
        (Some(44.5), Some(11.35)),
        "the datum is the first truth point"
    );
    let classes = &scores["classes"];
    let pole = class(classes, "pole");
    assert_class(pole, [9, 10, 8, 2, 1, 1], 1.65 / 8.0, 800.0 / 9.0);
    assert_close(pole, "rmse", (0.4225f64 / 8.0).sqrt());
    for (key, v) in [
        ("median", 0.2),
        ("p90", 0.3),
        ("max", 0.4),
        ("total_error", 1.65),
    ] {
        assert_close(pole, key, v);
    }
    let trunk = class(classes, "trunk");
    let near_tie = 0.3995f64.hypot(0.25);
    assert_class(
        trunk,
        [13, 14, 12, 2, 1, 1],
        (1.75 + near_tie) / 12.0,
        1200.0 / 13.0,
    );
    for (key, v) in [
        ("median", 0.15),
        ("p90", 0.4),
        ("max", near_tie),
        ("total_error", 1.75 + near_tie),
    ] {
        assert_close(trunk, key, v);
    }
    // The near tie goes the optimal way, 115→12 and 116→13 (0.871275 against 0.872123).
    let pairs: Vec<(u64, u64)> = trunk["matches"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| {
            (
                m["estimate"].as_u64().unwrap(),
                m["truth"].as_u64().unwrap(),
            )
        })
        .collect();
    assert!(
        pairs.contains(&(115, 12)) && pairs.contains(&(116, 13)),
        "{pairs:?}"
    );
    assert!(
        !pairs.iter().any(|p| [113, 123].contains(&p.0)),
        "the duplicate and the far-off estimate stay unmatched: {pairs:?}"
    );

    // map.csv holds the same lat/lon digits: the same result to the bit.
    assert_eq!(
        eval_json(&["--gt", &gt, &map_eval("map.csv")])["classes"],
        *classes
    );

    // The ENU CSV ground truth, in another frame: the same matches, numbers to a micrometre.
    let from_csv = eval_json(&["--gt", &map_eval("gt.csv"), &map]);
    for name in ["pole", "trunk"] {
        let (a, b) = (class(classes, name), class(&from_csv["classes"], name));
        assert_eq!(
            a["matches"].as_array().unwrap().len(),
            b["matches"].as_array().unwrap().len()
        );
        for (x, y) in a["matches"]
            .as_array()
            .unwrap()
            .iter()
            .zip(b["matches"].as_array().unwrap())
        {
            assert_eq!((&x["estimate"], &x["truth"]), (&y["estimate"], &y["truth"]));
            assert!(
                (x["error"].as_f64().unwrap() - y["error"].as_f64().unwrap()).abs() < 1e-5,
                "{x} vs {y}"
            );
        }
        for key in [
            "ground_truth",
            "estimated",
            "false_positives",
            "duplicates",
            "false_negatives",
        ] {
            assert_eq!(a[key], b[key], "{name} {key}");
        }
    }
}

#[test]
fn an_enu_csv_without_its_datum_line_takes_gt_datum() {
    let dir = tempfile::tempdir().unwrap();
    let csv = std::fs::read_to_string(map_eval("gt.csv")).unwrap();
    let (datum_line, rest) = csv.split_once('\n').unwrap();
    let datum: Vec<&str> = datum_line
        .rsplit(':')
        .next()
        .unwrap()
        .split_whitespace()
        .collect();
    let bare = dir.path().join("gt.csv");
    std::fs::write(&bare, rest).unwrap();
    let bare = bare.to_string_lossy().into_owned();
    let map = map_eval("map.geojson");
    let with_line = eval_json(&["--gt", &map_eval("gt.csv"), &map]);
    assert_eq!(
        eval_json(&["--gt", &bare, &map, "--gt-datum", &datum.join(",")])["classes"],
        with_line["classes"]
    );

    let o = vinept(&["eval", "--gt", &bare, &map]);
    assert!(
        !o.status.success() && text(&o).contains("gt.csv:1: east/north columns but no datum"),
        "{}",
        text(&o)
    );
    let o = vinept(&[
        "eval",
        "--gt",
        &map_eval("gt.csv"),
        &map,
        "--gt-datum",
        "44.5,11.35,40",
    ]);
    assert!(
        !o.status.success() && text(&o).contains("gt.csv:1: the file names its datum"),
        "{}",
        text(&o)
    );
}

fn steps(scores: &Value) -> &Vec<Value> {
    scores["steps"].as_array().unwrap()
}

#[test]
fn by_rows_in_the_order_the_trajectory_reaches_them() {
    let (gt, map, trajectory) = (
        map_eval("gt.geojson"),
        map_eval("map.geojson"),
        map_eval("trajectory.tum"),
    );
    let scores = eval_json(&["--gt", &gt, &map, "--by-rows", "--trajectory", &trajectory]);
    assert_eq!(scores["order"]["basis"], "trajectory");
    let reached: Vec<(u64, f64)> = scores["order"]["rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| (r["row"].as_u64().unwrap(), r["reached_s"].as_f64().unwrap()))
        .collect();
    assert_eq!(reached, vec![(2, 8.0), (0, 43.0), (1, 74.0)]);
    let steps = steps(&scores);
    assert_eq!(
        steps.iter().map(|s| s["rows"].clone()).collect::<Vec<_>>(),
        vec![
            serde_json::json!([2]),
            serde_json::json!([2, 0]),
            serde_json::json!([2, 0, 1])
        ]
    );
    // N = 1, row 2: pole 23 missed, 108 beyond the gate; the far-off trunk 123 belongs to row 2.
    assert_class(
        class(&steps[0]["classes"], "pole"),
        [3, 3, 2, 1, 0, 1],
        0.15,
        200.0 / 3.0,
    );
    assert_class(
        class(&steps[0]["classes"], "trunk"),
        [4, 5, 4, 1, 0, 0],
        0.1375,
        100.0,
    );
    assert_class(
        class(&steps[1]["classes"], "pole"),
        [6, 7, 5, 2, 1, 1],
        0.18,
        500.0 / 6.0,
    );
    assert_class(
        class(&steps[1]["classes"], "trunk"),
        [8, 9, 7, 2, 1, 1],
        1.0 / 7.0,
        87.5,
    );
    let all = eval_json(&["--gt", &gt, &map]);
    assert_eq!(
        steps[2]["classes"], all["classes"],
        "the three rows are the whole map"
    );

    // --rows caps N; Markdown like the paper's Table III.
    assert_eq!(
        self::steps(&eval_json(&[
            "--gt",
            &gt,
            &map,
            "--by-rows",
            "--rows",
            "2",
            "--trajectory",
            &trajectory
        ]))
        .len(),
        2
    );
    let o = vinept(&[
        "eval",
        "--gt",
        &gt,
        &map,
        "--by-rows",
        "--trajectory",
        &trajectory,
        "--markdown",
    ]);
    let out = text(&o);
    assert!(o.status.success(), "{out}");
    assert!(
        out.contains(
            "Rows in the order the trajectory reaches them: 2 (8.0 s), 0 (43.0 s), 1 (74.0 s)"
        ),
        "{out}"
    );
    assert!(
        out.contains("Gating radius: pole 0.50 m, trunk 0.50 m"),
        "{out}"
    );
    assert!(out.contains("| N | rows | pole MAE [m] | pole TP (%) | trunk MAE [m] | trunk TP (%) |\n|---|---:|---:|---:|---:|---:|\n"), "{out}");
    assert!(
        out.contains("| 2 | 2, 0 | 0.180 | 83.3 | 0.143 | 87.5 |"),
        "{out}"
    );
}

#[test]
fn by_rows_without_a_trajectory_goes_by_row_number() {
    let (gt, map) = (map_eval("gt.geojson"), map_eval("map.geojson"));
    let scores = eval_json(&["--gt", &gt, &map, "--by-rows"]);
    assert_eq!(scores["order"]["basis"], "row_number");
    let steps = steps(&scores);
    assert_eq!(
        steps.iter().map(|s| s["rows"].clone()).collect::<Vec<_>>(),
        vec![
            serde_json::json!([0]),
            serde_json::json!([0, 1]),
            serde_json::json!([0, 1, 2])
        ]
    );
    assert_class(
        class(&steps[0]["classes"], "pole"),
        [3, 4, 3, 1, 1, 0],
        0.2,
        100.0,
    );
    assert_class(
        class(&steps[0]["classes"], "trunk"),
        [4, 4, 3, 1, 1, 1],
        0.15,
        75.0,
    );
    assert_class(
        class(&steps[1]["classes"], "pole"),
        [6, 7, 6, 1, 1, 0],
        0.225,
        100.0,
    );
    assert_class(
        class(&steps[1]["classes"], "trunk"),
        [9, 9, 8, 1, 1, 1],
        (1.2 + 0.3995f64.hypot(0.25)) / 8.0,
        800.0 / 9.0,
    );
    let o = vinept(&["eval", "--gt", &gt, &map, "--by-rows"]);
    assert!(
        o.status.success()
            && text(&o).contains("Rows in ascending row number (no trajectory given): 0, 1, 2"),
        "{}",
        text(&o)
    );
}

#[test]
fn the_plain_table_states_the_gate_in_text_and_markdown() {
    let (gt, map) = (map_eval("gt.geojson"), map_eval("map.geojson"));
    let o = vinept(&["eval", "--gt", &gt, &map, "--markdown"]);
    let out = text(&o);
    assert!(o.status.success(), "{out}");
    assert!(
        out.contains("| class | gate m | truth | mapped | matched | MAE m |"),
        "{out}"
    );
    assert!(
        out.contains("| pole | 0.50 | 9 | 10 | 8 | 0.206 |"),
        "{out}"
    );
    let o = vinept(&["eval", "--gt", &gt, &map]);
    let out = text(&o);
    let pole = out
        .lines()
        .find(|l| l.starts_with("pole"))
        .unwrap_or_else(|| panic!("{out}"));
    assert_eq!(
        pole.split_whitespace().take(6).collect::<Vec<_>>(),
        ["pole", "0.50", "9", "10", "8", "0.206"],
        "{out}"
    );
}

fn fails_with(args: &[&str], message: &str) {
    let o = vinept(args);
    assert!(!o.status.success(), "{}", text(&o));
    assert!(
        text(&o).contains(message),
        "expected {message:?} in: {}",
        text(&o)
    );
}

#[test]
fn malformed_inputs_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let map = map_eval("map.geojson");
    let write = |name: &str, content: &str| -> String {
        let path = dir.path().join(name);
        std::fs::write(&path, content).unwrap();
        path.to_string_lossy().into_owned()
    };
    // The fourth line of the file: a north that is no number.
    let csv = std::fs::read_to_string(map_eval("gt.csv")).unwrap();
    let mut lines: Vec<String> = csv.lines().map(String::from).collect();
    lines[3] = "1,trunk,0,12.0,x,0".into();
    let bad = write("bad.csv", &(lines.join("\n") + "\n"));
    fails_with(
        &["eval", "--gt", &bad, &map],
        &format!("{bad}:4: north = \"x\" is not a number"),
    );

    // Ground truth without rows: fine for the whole map, an error for --by-rows.
    let mut gt: Value =
        serde_json::from_str(&std::fs::read_to_string(map_eval("gt.geojson")).unwrap()).unwrap();
    for f in gt["features"].as_array_mut().unwrap() {
        f["properties"].as_object_mut().unwrap().remove("row");
    }
    let rowless = write("rowless.geojson", &gt.to_string());
    assert_eq!(
        eval_json(&["--gt", &rowless, &map])["classes"][0]["matched"],
        8
    );
    fails_with(
        &["eval", "--gt", &rowless, &map, "--by-rows"],
        "rowless.geojson (its row property: \"row\"): ground-truth landmark 0 (pole) has no row",
    );

    // A trajectory without its datum cannot be placed; a file of no known kind is named.
    let tum = std::fs::read_to_string(map_eval("trajectory.tum")).unwrap();
    let no_datum = write("no_datum.tum", tum.split_once('\n').unwrap().1);
    fails_with(
        &[
            "eval",
            "--gt",
            &map_eval("gt.geojson"),
            &map,
            "--by-rows",
            "--trajectory",
            &no_datum,
        ],
        "no_datum.tum: no datum line",
    );
    let txt = write("gt.txt", "");
    fails_with(
        &["eval", "--gt", &txt, &map],
        "gt.txt: expected a .geojson, .json or .csv file",
    );
}

#[test]
fn min_frames_visible_scores_only_what_the_camera_saw() {
    use vinept::geo::{Datum, Geodetic};
    use vinept::landmarks::{to_geojson, LandmarkClass, MapPoint};
    // Trunks 1 m apart east of the datum, the second seen in 3 frames only; estimates 0.1 m and
    // 0.05 m off them and one 3 m away: at N = 15 one match (0.1 m), the second estimate
    // ignored with its trunk, the far one a false positive; at N = 1 both match.
    let dir = tempfile::tempdir().unwrap();
    let datum = Datum(Geodetic {
        lat: 44.5,
        lon: 11.35,
        alt: 40.0,
    });
    let point = |id, x: f64| MapPoint {
        id,
        class: LandmarkClass::Trunk,
        row: Some(1),
        position: datum.to_geodetic(&nalgebra::Vector3::new(x, 0.0, 0.0)),
    };
    let frames = |p: &MapPoint| {
        serde_json::Map::from_iter([(
            "frames_visible".to_string(),
            Value::from(if p.id == 0 { 40 } else { 3 }),
        )])
    };
    let (gt, map) = (
        dir.path().join("gt.geojson"),
        dir.path().join("map.geojson"),
    );
    std::fs::write(
        &gt,
        to_geojson(&[point(0, 0.0), point(1, 1.0)], frames, Default::default()),
    )
    .unwrap();
    std::fs::write(
        &map,
        to_geojson(
            &[point(10, 0.1), point(11, 1.05), point(12, 3.0)],
            |_| Default::default(),
            Default::default(),
        ),
    )
    .unwrap();
    let (gt, map) = (
        gt.to_string_lossy().into_owned(),
        map.to_string_lossy().into_owned(),
    );
    let seen = eval_json(&["--gt", &gt, &map, "--min-frames-visible", "15"]);
    assert_class(
        class(&seen["classes"], "trunk"),
        [1, 2, 1, 1, 0, 0],
        0.1,
        100.0,
    );
    assert_eq!(seen["min_frames_visible"], 15);
    let all = eval_json(&["--gt", &gt, &map, "--min-frames-visible", "1"]);
    assert_class(
        class(&all["classes"], "trunk"),
        [2, 3, 2, 1, 0, 0],
        0.075,
        100.0,
    );
    // A survey without the property is refused with the reason.
    let run = vinept(&[
        "eval",
        "--gt",
        &map_eval("gt.geojson"),
        &map,
        "--min-frames-visible",
        "15",
    ]);
    assert!(
        !run.status.success() && text(&run).contains("frames_visible"),
        "{}",
        text(&run)
    );
}
