//! `vinept map` end to end on a simulated campaign with the tiny constant-output model
//! (tests/fixtures/tiny_seg.onnx): every output written, the run report adds up, the same input
//! gives the same bytes, the back-end re-runs alone from the observations, and missing inputs
//! are clear errors.

use std::path::Path;

use crate::common;

use common::{fixture, text, tiny_campaign, vinept};

const OUTPUTS: [&str; 10] = [
    "map.geojson",
    "map.csv",
    "trajectory.csv",
    "trajectory.tum",
    "trajectory.geojson",
    "rows.geojson",
    "map.mcap",
    "map.png",
    "observations.csv",
    "run_report.json",
];

fn simulated(dir: &Path) -> String {
    let campaign = tiny_campaign(dir, "tiny", "february", 4.0);
    let mcap = dir.join("tiny.mcap").to_string_lossy().into_owned();
    let sim = vinept(&["simulate", &campaign, "--out", &mcap]);
    assert!(sim.status.success(), "{}", text(&sim));
    mcap
}

#[test]
fn map_writes_every_output_and_the_back_end_reruns_alone() {
    let dir = tempfile::tempdir().unwrap();
    let mcap = simulated(dir.path());
    // Frames by motion (the default perceives every frame).
    let motion = dir.path().join("motion.toml");
    std::fs::write(&motion, "[frames]\nselection = \"motion\"\n").unwrap();
    let motion = motion.to_string_lossy().into_owned();
    let out = dir.path().join("map");
    let run = vinept(&[
        "map",
        &mcap,
        "--config",
        &motion,
        "--model",
        &fixture("tiny_seg.onnx"),
        "--out",
        &out.to_string_lossy(),
    ]);
    assert!(run.status.success(), "{}", text(&run));
    let mut names: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    let mut expected: Vec<String> = OUTPUTS.iter().map(|s| s.to_string()).collect();
    expected.sort();
    assert_eq!(names, expected, "no temporary file is left behind");

    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("run_report.json")).unwrap())
            .unwrap();
    let (loc, assoc, perception) = (
        &report["mapping"]["localization"],
        &report["mapping"]["association"],
        &report["run"]["perception"],
    );
    let n = |v: &serde_json::Value, key: &str| {
        v[key].as_u64().unwrap_or_else(|| panic!("{key} in {v}"))
    };
    // 4 s at 30 Hz (121 frames), all paired; perceived each time the camera moved 0.1 m (or
    // after 0.2 s), the others left undecoded. The true path (the simulator's trajectory) says
    // how many 0.1 m steps there were: a frame comes at the first one past each step, so a step
    // is 0.1 m plus at most a frame's travel, with the fixes' noise on either side.
    assert_eq!(n(perception, "color_frames"), 121, "{perception}");
    let selection = &perception["frame_selection"];
    assert_eq!(n(selection, "considered"), 121, "{selection}");
    assert_eq!(n(selection, "perceived"), n(perception, "frames_processed"));
    assert_eq!(
        n(perception, "frames_processed") + n(perception, "frames_not_selected"),
        121
    );
    let truth = std::fs::read_to_string(mcap.replace(".mcap", "_trajectory.tum")).unwrap();
    let xy: Vec<(f64, f64)> = truth
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().map(|x| x.parse().unwrap()).collect();
            (v[1], v[2])
        })
        .collect();
    let path: f64 = xy
        .windows(2)
        .map(|w| (w[1].0 - w[0].0).hypot(w[1].1 - w[0].1))
        .sum();
    let moved = n(&selection["by_trigger"], "moved") as f64;
    assert!(
        moved <= path / 0.1 && moved >= path / 0.15,
        "{moved} frames by distance on a {path:.2} m path"
    );
    assert!(n(perception, "frames_processed") < 60, "{perception}");
    assert_eq!(n(assoc, "observations"), n(perception, "observations"));
    assert_eq!(
        n(assoc, "observations"),
        n(assoc, "observations_committed")
            + n(assoc, "observations_rejected_mad")
            + n(assoc, "observations_in_short_tracks")
            + n(assoc, "observations_without_pose"),
        "{assoc}"
    );
    assert!(n(assoc, "observations_committed") > 0, "{assoc}");
    // 401 IMU samples, 21 fixes at 5 Hz: keyframes at fixes, none without GNSS.
    assert_eq!(n(loc, "imu_samples"), 401, "{loc}");
    assert_eq!(n(loc, "gnss_fixes"), 21, "{loc}");
    assert_eq!(
        n(loc, "gnss_fixes"),
        n(loc, "gnss_used")
            + n(loc, "gnss_no_fix")
            + n(loc, "gnss_between_keyframes")
            + n(loc, "gnss_before_start")
            + n(loc, "gnss_invalid"),
        "{loc}"
    );
    assert_eq!(n(loc, "keyframes_without_gnss"), 0);
    // Every fix between keyframes reaches the graph through the preintegrated motion.
    assert!(n(loc, "gnss_between_keyframes") > 0, "{loc}");
    assert_eq!(
        n(loc, "gnss_preintegrated"),
        n(loc, "gnss_between_keyframes"),
        "{loc}"
    );
    let keyframes = n(loc, "keyframes");
    let tum = std::fs::read_to_string(out.join("trajectory.tum")).unwrap();
    assert_eq!(
        tum.lines().filter(|l| !l.starts_with('#')).count() as u64,
        keyframes
    );
    // The simulator's truth is in the frame of the map's trajectory (the recording's first fix),
    // so that evo_ape compares the two TUM files without alignment; the lines are worked out
    // independently, from the recording and from the truth.
    assert_eq!(
        tum.lines().next(),
        truth.lines().next(),
        "one ENU frame for the estimate and the truth"
    );
    let layout_datum = serde_json::from_str::<serde_json::Value>(
        &std::fs::read_to_string(mcap.replace(".mcap", "_truth.json")).unwrap(),
    )
    .unwrap()["datum"]
        .clone();
    assert!(
        !truth
            .lines()
            .next()
            .unwrap()
            .contains(&format!("{:.9}", layout_datum["lat"].as_f64().unwrap())),
        "the first fix is off the layout's origin: {layout_datum}"
    );
    // The time offsets the graph estimated, beside the simulator's truth.
    let sidecar = mcap.replace(".mcap", "_truth.json");
    let timing =
        serde_json::from_str::<serde_json::Value>(&std::fs::read_to_string(&sidecar).unwrap())
            .unwrap()["timing"]
            .clone();
    let report_path = out.join("run_report.json").to_string_lossy().into_owned();
    let checked = vinept(&["eval", "calibration", &report_path, "--truth", &sidecar]);
    assert!(checked.status.success(), "{}", text(&checked));
    let rows = text(&checked);
    for (sensor, quantity) in [
        ("gnss", "GNSS time offset"),
        ("camera", "camera time offset"),
    ] {
        let latency = timing[format!("{sensor}_latency_s")].as_f64().unwrap();
        let offset = &report["mapping"]["calibration"][format!("{sensor}_time_offset")];
        assert!(offset["sigma"].as_f64().unwrap() > 0.0, "{offset}");
        let expected = offset["estimate"].as_f64().unwrap() - latency;
        let row = rows
            .lines()
            .find(|l| l.contains(quantity))
            .unwrap_or_default();
        assert!(
            row.contains(&format!("{:.1} ms", latency * 1e3))
                && row.contains(&format!("{:.1} ms", expected * 1e3)),
            "{quantity}: truth {latency} s, error {expected} s in:\n{rows}"
        );
    }
    // The antenna's lever arm beside the sidecar's (its x and y hardly observed on a straight
    // drive, so not its value).
    let lever = &report["mapping"]["calibration"]["gnss_lever_arm"];
    for axis in ["x", "y", "z"] {
        let estimate = lever[axis]["estimate"].as_f64().unwrap();
        assert!(
            rows.lines()
                .any(|l| l.starts_with(&format!("GNSS antenna {axis}"))
                    && l.contains(&format!("{:.2} cm", estimate * 1e2))),
            "GNSS antenna {axis} at {estimate} m in:\n{rows}"
        );
    }
    // Every message of every topic accounted for: 121 frames, the camera info said once and
    // repeated 120 times, the ground-truth masks read by no role.
    for (topic, a) in report["run"]["messages"].as_object().unwrap() {
        let total: u64 = a["accounted"]
            .as_object()
            .unwrap()
            .values()
            .map(|v| v.as_u64().unwrap())
            .sum();
        assert_eq!(
            (total, a["unaccounted"].as_u64()),
            (a["messages"].as_u64().unwrap(), Some(0)),
            "{topic}: {a}"
        );
    }
    let messages = &report["run"]["messages"];
    assert_eq!(
        messages["/camera/color/camera_info"]["accounted"],
        serde_json::json!({"used": 1, "repeated": 120})
    );
    let used = n(perception, "frames_processed");
    assert_eq!(
        messages["/camera/color/image_raw"]["accounted"],
        serde_json::json!({"used": used, "not perceived: the camera moved too little (frames.selection)": 121 - used})
    );
    assert_eq!(
        messages["/vinept/gt/instances"]["accounted"],
        serde_json::json!({"not read: no role": 121})
    );
    // The base controller's odometry: every message used, a wheel factor between each two
    // keyframes, its scale set beside the sidecar's.
    let odometry = &messages["/diff_drive_controller/odom"];
    assert_eq!(odometry["role"], "wheel_odometry");
    assert_eq!(
        odometry["accounted"],
        serde_json::json!({"used": odometry["messages"]})
    );
    // Every keyframe but the first (no interval before it) and, when the recording ends within
    // a message of it, the last (no message covers its stamp).
    let l = &report["mapping"]["localization"];
    let without = n(l, "keyframes") - n(l, "wheel_factors");
    assert!((1..=2).contains(&without), "{l}");
    assert_eq!((n(l, "wheel_gaps"), n(l, "wheel_rejected")), (0, 0), "{l}");
    assert!(rows.lines().any(|l| l.contains("wheel scale")), "{rows}");
    // The audit: what made the run.
    assert_eq!(report["run"]["vinept_version"], env!("CARGO_PKG_VERSION"));
    use sha2::Digest;
    let model_sha = format!(
        "{:x}",
        sha2::Sha256::digest(std::fs::read(fixture("tiny_seg.onnx")).unwrap())
    );
    assert_eq!(report["run"]["model_sha256"], model_sha.as_str());
    assert_eq!(report["config"]["perception"]["confidence_threshold"], 0.8);

    // The same campaign again: the same bytes.
    let again = dir.path().join("again");
    let run = vinept(&[
        "map",
        &mcap,
        "--config",
        &motion,
        "--model",
        &fixture("tiny_seg.onnx"),
        "--out",
        &again.to_string_lossy(),
    ]);
    assert!(run.status.success(), "{}", text(&run));
    for name in OUTPUTS.iter().filter(|n| **n != "run_report.json") {
        assert!(
            std::fs::read(out.join(name)).unwrap() == std::fs::read(again.join(name)).unwrap(),
            "{name} differs between two runs"
        );
    }

    // The back-end alone from the observations gives the same map.
    let rerun = dir.path().join("rerun");
    let observations = out.join("observations.csv").to_string_lossy().into_owned();
    let run = vinept(&[
        "map",
        &mcap,
        "--config",
        &motion,
        "--observations",
        &observations,
        "--out",
        &rerun.to_string_lossy(),
    ]);
    assert!(run.status.success(), "{}", text(&run));
    for name in ["map.csv", "trajectory.tum"] {
        assert!(
            std::fs::read(out.join(name)).unwrap() == std::fs::read(rerun.join(name)).unwrap(),
            "{name} differs when re-run from observations.csv"
        );
    }

    // ¬rd is the back-end's choice of the observations' centroid: from the campaign and from the
    // observations (which carry both points) it gives the same map, another than the base's.
    let (centroid, centroid_rerun) = (
        dir.path().join("centroid"),
        dir.path().join("centroid_rerun"),
    );
    let run = vinept(&[
        "map",
        &mcap,
        "--config",
        &motion,
        "--model",
        &fixture("tiny_seg.onnx"),
        "--no-rd",
        "--out",
        &centroid.to_string_lossy(),
    ]);
    assert!(run.status.success(), "{}", text(&run));
    let run = vinept(&[
        "map",
        &mcap,
        "--config",
        &motion,
        "--observations",
        &observations,
        "--no-rd",
        "--out",
        &centroid_rerun.to_string_lossy(),
    ]);
    assert!(run.status.success(), "{}", text(&run));
    assert!(
        std::fs::read(centroid.join("observations.csv")).unwrap()
            == std::fs::read(out.join("observations.csv")).unwrap(),
        "perception does not depend on rd"
    );
    let map = |dir: &Path| std::fs::read_to_string(dir.join("map.csv")).unwrap();
    assert_eq!(map(&centroid), map(&centroid_rerun));
    assert_ne!(
        map(&centroid),
        map(&out),
        "the centroid moves the map points"
    );

    // Every frame, as the paper (and the default): each one perceived, over the configuration's motion.
    let every = dir.path().join("every");
    let run = vinept(&[
        "map",
        &mcap,
        "--config",
        &motion,
        "--model",
        &fixture("tiny_seg.onnx"),
        "--every-frame",
        "--out",
        &every.to_string_lossy(),
    ]);
    assert!(run.status.success(), "{}", text(&run));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(every.join("run_report.json")).unwrap())
            .unwrap();
    assert_eq!(n(&report["run"]["perception"], "frames_processed"), 121);
    assert!(report["run"]["perception"]["frame_selection"].is_null());
    assert_eq!(
        report["run"]["messages"]["/camera/color/image_raw"]["accounted"],
        serde_json::json!({"used": 121})
    );
    let default = dir.path().join("default");
    let run = vinept(&[
        "map",
        &mcap,
        "--model",
        &fixture("tiny_seg.onnx"),
        "--out",
        &default.to_string_lossy(),
    ]);
    assert!(run.status.success(), "{}", text(&run));
    assert!(
        std::fs::read(default.join("map.csv")).unwrap()
            == std::fs::read(every.join("map.csv")).unwrap(),
        "every frame by default"
    );

    // Trajectory only: no landmarks, the same keyframes.
    let trajectory = dir.path().join("trajectory");
    let run = vinept(&[
        "map",
        &mcap,
        "--config",
        &motion,
        "--trajectory-only",
        "--out",
        &trajectory.to_string_lossy(),
    ]);
    assert!(run.status.success(), "{}", text(&run));
    let csv = std::fs::read_to_string(trajectory.join("map.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1, "only the header: {csv}");
    assert_eq!(
        std::fs::read_to_string(trajectory.join("trajectory.tum"))
            .unwrap()
            .lines()
            .count(),
        tum.lines().count()
    );
}

#[test]
fn an_execution_provider_this_onnxruntime_lacks_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let mcap = simulated(dir.path());
    let out = dir.path().join("map");
    // scripts/setup installs the CPU build of onnxruntime (the PyPI `onnxruntime` wheel): no GPU
    // provider in it. The run stops before any output, naming the provider and the library.
    for (flag, name) in [
        ("cuda", "CUDAExecutionProvider"),
        ("tensorrt", "TensorrtExecutionProvider"),
    ] {
        let run = vinept(&[
            "map",
            &mcap,
            "--model",
            &fixture("tiny_seg.onnx"),
            "--execution-provider",
            flag,
            "--out",
            &out.to_string_lossy(),
        ]);
        assert!(!run.status.success(), "{}", text(&run));
        let message = text(&run);
        assert!(
            message.contains(name)
                && message.contains("not in this onnxruntime build")
                && message.contains("libonnxruntime.so"),
            "{message}"
        );
        assert!(!out.exists(), "no output after a failed run");
    }
    // The same through the configuration; and the CPU, which every build has, maps.
    let config = dir.path().join("cuda.toml");
    std::fs::write(&config, "[perception]\nexecution_provider = \"cuda\"\n").unwrap();
    let run = vinept(&[
        "map",
        &mcap,
        "--config",
        &config.to_string_lossy(),
        "--model",
        &fixture("tiny_seg.onnx"),
        "--out",
        &out.to_string_lossy(),
    ]);
    assert!(
        text(&run).contains("CUDAExecutionProvider"),
        "{}",
        text(&run)
    );
    let run = vinept(&[
        "map",
        &mcap,
        "--config",
        &config.to_string_lossy(),
        "--model",
        &fixture("tiny_seg.onnx"),
        "--execution-provider",
        "cpu",
        "--out",
        &out.to_string_lossy(),
    ]);
    assert!(run.status.success(), "{}", text(&run));
    assert!(out.join("map.geojson").is_file());
}

#[test]
fn missing_inputs_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let mcap = simulated(dir.path());
    let out = dir.path().join("map").to_string_lossy().into_owned();
    let run = vinept(&[
        "map",
        &mcap,
        "--trajectory-only",
        "--topic",
        "gnss=/no/such/fix",
        "--out",
        &out,
    ]);
    assert!(!run.status.success());
    let message = text(&run);
    assert!(
        message.contains("tiny.mcap") && message.contains("/no/such/fix"),
        "{message}"
    );
    let run = vinept(&[
        "map",
        &mcap,
        "--model",
        "/no/such/model.onnx",
        "--out",
        &out,
    ]);
    assert!(!run.status.success());
    assert!(text(&run).contains("/no/such/model.onnx"), "{}", text(&run));
    let bad = dir.path().join("observations.csv");
    std::fs::write(&bad, "frame,stamp_ns\n1,2\n").unwrap();
    let run = vinept(&[
        "map",
        &mcap,
        "--observations",
        &bad.to_string_lossy(),
        "--out",
        &out,
    ]);
    assert!(!run.status.success());
    assert!(
        text(&run).contains("observations.csv: the header is not vinept's observations header"),
        "{}",
        text(&run)
    );
    assert!(
        !Path::new(&out).join("map.geojson").exists(),
        "no output after a failed run"
    );
}
