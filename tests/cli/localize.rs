//! `vinept localize` end to end on a simulated campaign against its survey file, with the tiny
//! constant-output model (tests/fixtures/tiny_seg.onnx): every output written, the GNSS used as
//! asked, the start where it was given, and the arguments checked before any work.

use crate::common;

use common::{fixture, text, tiny_campaign, vinept};
use vinept::geo::{Datum, Geodetic};

const OUTPUTS: [&str; 8] = [
    "change_hints.geojson",
    "localization.mcap",
    "localization.png",
    "observations.csv",
    "run_report.json",
    "trajectory.csv",
    "trajectory.geojson",
    "trajectory.tum",
];

/// The datum of a TUM file's first line and its first pose's (east, north, yaw °).
fn first_pose(tum: &str) -> (Datum, f64, f64, f64) {
    let mut lines = tum.lines();
    let datum: Vec<f64> = lines
        .next()
        .unwrap()
        .split(':')
        .nth(1)
        .unwrap()
        .split_whitespace()
        .map(|v| v.parse().unwrap())
        .collect();
    let v: Vec<f64> = lines
        .next()
        .unwrap()
        .split_whitespace()
        .map(|x| x.parse().unwrap())
        .collect();
    let (qx, qy, qz, qw) = (v[4], v[5], v[6], v[7]);
    let yaw = (2.0 * (qw * qz + qx * qy)).atan2(1.0 - 2.0 * (qy * qy + qz * qz));
    let datum = Datum(Geodetic {
        lat: datum[0],
        lon: datum[1],
        alt: datum[2],
    });
    (datum, v[1], v[2], yaw.to_degrees())
}

#[test]
fn localize_follows_the_gnss_it_is_told_and_starts_where_it_is_given() {
    let dir = tempfile::tempdir().unwrap();
    let campaign = tiny_campaign(dir.path(), "tiny", "february", 4.0);
    let mcap = dir.path().join("tiny.mcap").to_string_lossy().into_owned();
    let sim = vinept(&["simulate", &campaign, "--out", &mcap]);
    assert!(sim.status.success(), "{}", text(&sim));
    let survey = mcap.replace(".mcap", "_gt.geojson");
    let truth = mcap.replace(".mcap", "_trajectory.tum");

    // The survey file names no datum: the map's ENU frame is its first landmark's.
    let first = vinept::landmarks::read_geojson(
        std::path::Path::new(&survey),
        &vinept::landmarks::PropertyNames::default(),
    )
    .unwrap()[0]
        .position;
    let (datum, east, north, yaw) = first_pose(&std::fs::read_to_string(&truth).unwrap());
    let at = Datum(first).to_enu(&datum.to_geodetic(&nalgebra::Vector3::new(east, north, 0.0)));
    let start = format!("{:.3},{:.3},{yaw:.2}", at.x, at.y);

    // The tiny model's constant boxes are no trunks: without landmark factors the trajectory
    // is the start's, the IMU's, the heading's and the wheels'.
    let config = dir.path().join("no_landmarks.toml");
    std::fs::write(&config, "[factors]\nlandmarks = false\n").unwrap();
    let config = config.to_string_lossy().into_owned();
    let run = |gnss: &str, out: &str| {
        let out = dir.path().join(out);
        let o = vinept(&[
            "localize",
            &mcap,
            "--map",
            &survey,
            "--gnss",
            gnss,
            &format!("--start={start}"),
            "--model",
            &fixture("tiny_seg.onnx"),
            "--config",
            &config,
            "--out",
            &out.to_string_lossy(),
        ]);
        assert!(o.status.success(), "{}", text(&o));
        let report: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("run_report.json")).unwrap())
                .unwrap();
        (out, report)
    };
    let (out, report) = run("off", "off");
    let mut names: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names, OUTPUTS, "no temporary file is left behind");
    let localization = &report["mapping"]["localization"];
    assert_eq!(report["gnss_fixes_used"], 0, "{report}");
    assert!(report["gnss_fixes_recorded"].as_u64().unwrap() > 0);
    assert_eq!(localization["start"], "given");
    assert_eq!(localization["gnss_used"], 0);
    assert!(report["prior_map"]["per_keyframe"].is_array());
    // The first keyframe sits at the given start (its prior's σ is 0.3 m; 4 s of IMU, heading
    // and wheels keep it within that).
    let tum = std::fs::read_to_string(out.join("trajectory.tum")).unwrap();
    let (got_datum, e, n, _) = first_pose(&tum);
    let truth_in_map =
        Datum(first).to_enu(&datum.to_geodetic(&nalgebra::Vector3::new(east, north, 0.0)));
    let got = Datum(first).to_enu(&got_datum.to_geodetic(&nalgebra::Vector3::new(e, n, 0.0)));
    assert!(
        (got - truth_in_map).xy().norm() < 0.3,
        "{got} vs {truth_in_map}"
    );
    let gnss_column = |tum_dir: &std::path::Path| -> Vec<String> {
        std::fs::read_to_string(tum_dir.join("trajectory.csv"))
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| l.rsplit(',').next().unwrap().to_string())
            .collect()
    };
    assert!(gnss_column(&out).iter().all(|g| g == "false"));

    // As recorded: the fixes reach the graph.
    let (out, report) = run("as-recorded", "rtk");
    assert_eq!(report["gnss_fixes_used"], report["gnss_fixes_recorded"]);
    assert!(gnss_column(&out).iter().filter(|g| *g == "true").count() > 1);

    // Degraded: as many fixes, none of them where it was recorded.
    let (_, report) = run("degrade=1.0", "single");
    assert_eq!(report["gnss_fixes_used"], report["gnss_fixes_recorded"]);
}

#[test]
fn localize_arguments_are_checked_before_any_work() {
    let missing = vinept(&[
        "localize",
        "nowhere.mcap",
        "--map",
        "nowhere.geojson",
        "--gnss",
        "off",
    ]);
    assert!(!missing.status.success());
    assert!(
        text(&missing).contains("--gnss off needs --start"),
        "{}",
        text(&missing)
    );
    let bad = vinept(&[
        "localize",
        "nowhere.mcap",
        "--map",
        "m.geojson",
        "--gnss",
        "degrade=-1",
    ]);
    assert!(!bad.status.success());
    assert!(text(&bad).contains("positive σ"), "{}", text(&bad));
    let no_map = vinept(&["localize", "nowhere.mcap", "--map", "nowhere.geojson"]);
    assert!(
        text(&no_map).contains("the prior map (--map nowhere.geojson)"),
        "{}",
        text(&no_map)
    );
}
