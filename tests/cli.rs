//! End-to-end checks of the `vinept` binary as a user runs it.

use std::process::Command;

fn vinept(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_vinept")).args(args).output().expect("vinept runs")
}

#[test]
fn doctor_solves_with_the_linked_gtsam() {
    let out = vinept(&["doctor"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    // onnxruntime may legitimately be absent where only `cargo test` ran; GTSAM may not.
    assert!(stdout.starts_with("gtsam        4.1.") || stdout.starts_with("gtsam        4.2."), "{stdout}{stderr}");
    assert!(stdout.contains("self-check solved"), "{stdout}");
}

#[test]
fn a_bad_config_file_is_named_in_the_error() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("mine.toml");
    std::fs::write(&path, "[association]\nmad_lambda = -1.0\n").unwrap();
    let out = vinept(&["--config", path.to_str().unwrap(), "doctor"]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("mine.toml") && stderr.contains("association.mad_lambda"), "{stderr}");

    let out = vinept(&["--config", "/nonexistent/vinept.toml", "doctor"]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot read /nonexistent/vinept.toml"));
}

fn fixture(name: &str) -> String {
    format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn inspect_reports_topics_roles_and_rates_as_json() {
    for name in ["campaign.mcap", "campaign.bag", "rosbag2_sqlite", "rosbag2_split", "rosbag2_mcap"] {
        let out = vinept(&["inspect", "--json", &fixture(name)]);
        assert!(out.status.success(), "{name}: {}", String::from_utf8_lossy(&out.stderr));
        let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(report["messages"], 21, "{name}");
        let topic = |t: &str| report["topics"].as_array().unwrap().iter().find(|x| x["topic"] == t).unwrap().clone();
        assert_eq!(topic("/imu/data")["role"], "imu", "{name}");
        assert_eq!(topic("/imu/data")["count"], 5);
        // Five IMU messages 10 ms apart: 100 Hz, largest gap 10 ms.
        assert!((topic("/imu/data")["rate_hz"].as_f64().unwrap() - 100.0).abs() < 1e-6, "{name}");
        assert!((topic("/imu/data")["max_gap_s"].as_f64().unwrap() - 0.01).abs() < 1e-9);
        assert_eq!(topic("/camera/aligned_depth_to_color/image_raw")["role"], "depth");
        assert_eq!(topic("/camera/color/image_raw")["image_size"], serde_json::json!([4, 3]));
        assert_eq!(topic("/camera/depth/float")["role"], serde_json::Value::Null);
        assert!((report["duration_s"].as_f64().unwrap() - 0.6000006).abs() < 1e-9, "{name}");
        assert_eq!(report["warnings"], serde_json::json!([]), "{name}");
    }
}

#[test]
fn inspect_prints_a_table_and_checks_topic_overrides() {
    let out = vinept(&["inspect", &fixture("campaign.bag")]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("format:    ROS1 bag") && stdout.contains("duration:  0.600 s"), "{stdout}");
    assert!(stdout.contains("/imu/data") && stdout.contains("IMU / AHRS"), "{stdout}");

    let out = vinept(&["inspect", "--topic", "imu=/imu/mag", &fixture("campaign.mcap")]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("IMU / AHRS topic \"/imu/mag\" is a sensor_msgs/msg/MagneticField, not a sensor_msgs/Imu"), "{stdout}");
    assert!(!stdout.contains("no colour image topic found"), "{stdout}");

    let out = vinept(&["inspect", "--topic", "lidar=/x", &fixture("campaign.mcap")]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown role \"lidar\""));

    let out = vinept(&["inspect", "/no/such/campaign.mcap"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("/no/such/campaign.mcap"));
}

#[test]
fn simulate_writes_a_campaign_that_inspect_reads_and_is_byte_identical_twice() {
    let dir = tempfile::tempdir().unwrap();
    // August's short campaign at a quarter of the resolution, 3 s: small enough for a debug build.
    let campaign = dir.path().join("tiny.toml").to_string_lossy().into_owned();
    std::fs::write(
        &campaign,
        "name = \"tiny\"\nseed = 42\nseason = \"august\"\nduration = 3.0\n[camera]\nwidth = 160\nheight = 120\nfps = 30.0\nhfov_deg = 69.0\ntranslation = [0.45, 0.0, 0.55]\nrpy = [0.0, 0.12, -0.6]\n",
    )
    .unwrap();
    let out = |name: &str| dir.path().join(name).to_string_lossy().into_owned();
    for name in ["a.mcap", "b.mcap"] {
        let run = vinept(&["simulate", &campaign, "--out", &out(name)]);
        assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    }
    let read = |name: &str| std::fs::read(dir.path().join(name)).unwrap();
    assert_eq!(read("a.mcap"), read("b.mcap"), "same campaign and seed, different bytes");
    assert_eq!(read("a_gt.geojson"), read("b_gt.geojson"));
    let inspect = vinept(&["inspect", "--json", &out("a.mcap")]);
    let report: serde_json::Value = serde_json::from_slice(&inspect.stdout).unwrap();
    let rate = |t: &str| report["topics"].as_array().unwrap().iter().find(|x| x["topic"] == t).unwrap()["rate_hz"].as_f64().unwrap();
    // The campaign's rates: IMU 100 Hz, RTK-GPS 5 Hz, camera 30 Hz.
    assert!((rate("/imu/data") - 100.0).abs() < 0.1, "{}", rate("/imu/data"));
    assert!((rate("/fix") - 5.0).abs() < 0.05, "{}", rate("/fix"));
    assert!((rate("/camera/color/camera_info") - 30.0).abs() < 0.1);
    assert!((report["duration_s"].as_f64().unwrap() - 3.0).abs() < 0.1);
    assert!((rate("/camera/color/image_raw") - 30.0).abs() < 0.1 && (rate("/camera/aligned_depth_to_color/image_raw") - 30.0).abs() < 0.1);
    assert_eq!(report["warnings"], serde_json::json!([]), "every role found, sizes aligned");
    let other = vinept(&["simulate", &campaign, "--out", &out("c.mcap"), "--seed", "99"]);
    assert!(other.status.success());
    assert_ne!(read("a.mcap"), read("c.mcap"));
    let bad = vinept(&["simulate", "/no/such/campaign.toml"]);
    assert!(String::from_utf8_lossy(&bad.stderr).contains("/no/such/campaign.toml"));
}
