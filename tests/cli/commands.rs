//! End-to-end checks of the `vinept` binary as a user runs it.

use crate::common;

use common::{fixture, tiny_campaign, vinept};

#[test]
fn doctor_solves_with_the_linked_gtsam() {
    let out = vinept(&["doctor"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    // onnxruntime may legitimately be absent where only `cargo test` ran; GTSAM may not.
    assert!(
        stdout.starts_with("gtsam        4.1.") || stdout.starts_with("gtsam        4.2."),
        "{stdout}{stderr}"
    );
    assert!(stdout.contains("self-check solved"), "{stdout}");
    // scripts/setup installs the CPU build of onnxruntime (the PyPI `onnxruntime` wheel).
    if stdout.contains("onnxruntime  ") {
        assert!(
            stdout.contains("providers    cpu (not in this build: cuda, tensorrt)"),
            "{stdout}"
        );
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("cuda.toml");
        std::fs::write(&path, "[perception]\nexecution_provider = \"cuda\"\n").unwrap();
        let out = vinept(&["--config", path.to_str().unwrap(), "doctor"]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success()
                && stderr.contains("execution provider cuda is not in")
                && stderr.contains("libonnxruntime.so"),
            "{stderr}"
        );
    }
}

#[test]
fn doctor_print_config_writes_a_config_file_vinept_reads_back() {
    let dir = tempfile::tempdir().unwrap();
    let out = vinept(&["doctor", "--print-config"]);
    let toml = String::from_utf8(out.stdout).unwrap();
    // Only the configuration on standard output: the checks go to standard error.
    assert!(toml.starts_with('['), "{toml}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("self-check solved"));
    let path = dir.path().join("mine.toml");
    std::fs::write(
        &path,
        toml.replace("confidence_threshold = 0.8", "confidence_threshold = 0.6"),
    )
    .unwrap();
    let again = vinept(&[
        "--config",
        path.to_str().unwrap(),
        "doctor",
        "--print-config",
    ]);
    assert!(
        again.status.success(),
        "{}",
        String::from_utf8_lossy(&again.stderr)
    );
    let read_back = String::from_utf8(again.stdout).unwrap();
    assert!(
        read_back.contains("confidence_threshold = 0.6"),
        "{read_back}"
    );
    assert_eq!(
        read_back.replace("confidence_threshold = 0.6", "confidence_threshold = 0.8"),
        toml
    );
}

#[test]
fn a_bad_config_file_is_named_in_the_error() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("mine.toml");
    std::fs::write(&path, "[association]\nmad_lambda = -1.0\n").unwrap();
    let out = vinept(&["--config", path.to_str().unwrap(), "doctor"]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("mine.toml") && stderr.contains("association.mad_lambda"),
        "{stderr}"
    );

    let out = vinept(&["--config", "/nonexistent/vinept.toml", "doctor"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    // The cause is the operating system's own message, said once.
    assert!(
        stderr.contains("cannot read /nonexistent/vinept.toml")
            && stderr.matches("No such file or directory").count() == 1,
        "{stderr}"
    );
}

/// Each layer of an error says its own part, the CLI joins them: the campaign, then the OS.
#[test]
fn an_error_and_its_causes_are_each_said_once() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope.mcap");
    let out = vinept(&[
        "map",
        missing.to_str().unwrap(),
        "--trajectory-only",
        "--out",
        dir.path().join("out").to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    let line = stderr
        .lines()
        .find(|l| l.starts_with("vinept: error: "))
        .unwrap_or_default();
    assert_eq!(
        line,
        format!(
            "vinept: error: {}: No such file or directory (os error 2)",
            missing.display()
        ),
        "{stderr}"
    );
}

#[test]
fn inspect_reports_topics_roles_and_rates_as_json() {
    for name in [
        "campaign.mcap",
        "campaign.bag",
        "rosbag2_sqlite",
        "rosbag2_split",
        "rosbag2_mcap",
    ] {
        let out = vinept(&["inspect", "--json", &fixture(name)]);
        assert!(
            out.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(report["messages"], 21, "{name}");
        let topic = |t: &str| {
            report["topics"]
                .as_array()
                .unwrap()
                .iter()
                .find(|x| x["topic"] == t)
                .unwrap()
                .clone()
        };
        assert_eq!(topic("/imu/data")["role"], "imu", "{name}");
        assert_eq!(topic("/imu/data")["count"], 5);
        // Five IMU messages 10 ms apart: 100 Hz, largest gap 10 ms.
        assert!(
            (topic("/imu/data")["rate_hz"].as_f64().unwrap() - 100.0).abs() < 1e-6,
            "{name}"
        );
        assert!((topic("/imu/data")["max_gap_s"].as_f64().unwrap() - 0.01).abs() < 1e-9);
        assert_eq!(
            topic("/camera/aligned_depth_to_color/image_raw")["role"],
            "depth"
        );
        assert_eq!(
            topic("/camera/color/image_raw")["image_size"],
            serde_json::json!([4, 3])
        );
        assert_eq!(
            topic("/camera/depth/float")["role"],
            serde_json::Value::Null
        );
        assert!(
            (report["duration_s"].as_f64().unwrap() - 0.6000006).abs() < 1e-9,
            "{name}"
        );
        assert_eq!(report["warnings"], serde_json::json!([]), "{name}");
    }
}

#[test]
fn inspect_prints_a_table_and_checks_topic_overrides() {
    let out = vinept(&["inspect", &fixture("campaign.bag")]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("format:    ROS1 bag") && stdout.contains("duration:  0.600 s"),
        "{stdout}"
    );
    assert!(
        stdout.contains("/imu/data") && stdout.contains("IMU / AHRS"),
        "{stdout}"
    );

    let out = vinept(&[
        "inspect",
        "--topic",
        "imu=/imu/mag",
        &fixture("campaign.mcap"),
    ]);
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
        assert!(
            run.status.success(),
            "{}",
            String::from_utf8_lossy(&run.stderr)
        );
    }
    let read = |name: &str| std::fs::read(dir.path().join(name)).unwrap();
    assert_eq!(
        read("a.mcap"),
        read("b.mcap"),
        "same campaign and seed, different bytes"
    );
    assert_eq!(read("a_gt.geojson"), read("b_gt.geojson"));
    let inspect = vinept(&["inspect", "--json", &out("a.mcap")]);
    let report: serde_json::Value = serde_json::from_slice(&inspect.stdout).unwrap();
    let rate = |t: &str| {
        report["topics"]
            .as_array()
            .unwrap()
            .iter()
            .find(|x| x["topic"] == t)
            .unwrap()["rate_hz"]
            .as_f64()
            .unwrap()
    };
    // The campaign's rates: IMU 100 Hz, RTK-GPS 5 Hz, camera 30 Hz.
    assert!(
        (rate("/imu/data") - 100.0).abs() < 0.1,
        "{}",
        rate("/imu/data")
    );
    assert!((rate("/fix") - 5.0).abs() < 0.05, "{}", rate("/fix"));
    assert!((rate("/camera/color/camera_info") - 30.0).abs() < 0.1);
    // The recording spans the traverse and the sensors' latencies (≤ 0.15 s with the realistic errors).
    assert!(
        (report["duration_s"].as_f64().unwrap() - 3.0).abs() < 0.2,
        "{}",
        report["duration_s"]
    );
    assert!(
        (rate("/camera/color/image_raw") - 30.0).abs() < 0.1
            && (rate("/camera/aligned_depth_to_color/image_raw") - 30.0).abs() < 0.1
    );
    assert_eq!(
        report["warnings"],
        serde_json::json!([]),
        "every role found, sizes aligned"
    );
    let other = vinept(&[
        "simulate",
        &campaign,
        "--out",
        &out("c.mcap"),
        "--seed",
        "99",
    ]);
    assert!(other.status.success());
    assert_ne!(read("a.mcap"), read("c.mcap"));
    let bad = vinept(&["simulate", "/no/such/campaign.toml"]);
    assert!(String::from_utf8_lossy(&bad.stderr).contains("/no/such/campaign.toml"));
}

#[test]
fn export_yolo_writes_a_dataset_and_tracking_ground_truth_that_agree_with_the_map() {
    let dir = tempfile::tempdir().unwrap();
    let (feb, aug) = (
        tiny_campaign(dir.path(), "feb", "february", 2.0),
        tiny_campaign(dir.path(), "aug", "august", 2.0),
    );
    let data = dir.path().join("data");
    // At 160 × 120 a landmark covers a sixteenth of its area at 640 × 480: a lower threshold than
    // the default 100 px keeps frame 30 labelled.
    let run = vinept(&[
        "simulate",
        &feb,
        &aug,
        "--export-yolo",
        &data.to_string_lossy(),
        "--every",
        "3",
        "--no-recording",
        "--label-min-area",
        "25",
    ]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(stdout.contains("61 camera frames"), "{stdout}");
    assert!(
        !dir.path().join("feb.mcap").exists()
            && !std::path::Path::new("campaigns/generated/feb.mcap").exists()
    );
    let yaml = std::fs::read_to_string(data.join("data.yaml")).unwrap();
    assert!(
        yaml.contains("train: images/train")
            && yaml.contains("0: trunk")
            && yaml.contains("1: pole"),
        "{yaml}"
    );
    // 61 frames, one in three: frames 0, 3, …, 60 → 21 images per campaign over the three splits.
    let images: usize = ["train", "val", "test"]
        .iter()
        .map(|s| {
            std::fs::read_dir(data.join("images").join(s))
                .unwrap()
                .count()
        })
        .sum();
    let labels: usize = ["train", "val", "test"]
        .iter()
        .map(|s| {
            std::fs::read_dir(data.join("labels").join(s))
                .unwrap()
                .count()
        })
        .sum();
    assert_eq!((images, labels), (42, 42));
    // 2 s are under two one-second blocks: at most two splits per campaign, but the names shift it.
    let label_path = ["train", "val", "test"]
        .iter()
        .map(|s| data.join("labels").join(s).join("aug_000030.txt"))
        .find(|p| p.exists())
        .expect("frame 30 labelled");
    let label = std::fs::read_to_string(label_path).unwrap();
    // The GT map says which ids are trunks and poles; MOT says which ids frame 31 (1-based) shows.
    let gt: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(data.join("ground_truth/aug_gt.geojson")).unwrap(),
    )
    .unwrap();
    let class_of: std::collections::HashMap<u64, String> = gt["features"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            (
                f["properties"]["id"].as_u64().unwrap(),
                f["properties"]["class"].as_str().unwrap().to_string(),
            )
        })
        .collect();
    let mut boxes = Vec::new();
    for class in ["trunk", "pole"] {
        let mot = std::fs::read_to_string(data.join(format!("mot/aug_{class}/gt/gt.txt"))).unwrap();
        for line in mot.lines() {
            let f: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
            assert_eq!(f.len(), 9, "{line}");
            assert_eq!(
                class_of[&(f[1] as u64 - 1)],
                class,
                "MOT id {} is a {class} in the map",
                f[1]
            );
            assert!((0.0..=1.0).contains(&f[8]), "visibility {line}");
            if f[0] == 31.0 && f[6] == 1.0 {
                boxes.push((
                    if class == "trunk" { 0 } else { 1 },
                    f[2] - 1.0,
                    f[3] - 1.0,
                    f[4],
                    f[5],
                ));
            }
        }
        let info =
            std::fs::read_to_string(data.join(format!("mot/aug_{class}/seqinfo.ini"))).unwrap();
        assert!(
            info.contains("seqLength=61") && info.contains("imWidth=160"),
            "{info}"
        );
    }
    // Each label polygon spans its MOT box (pixel centres: half a pixel inside each edge).
    let mut polygons: Vec<(u32, f64, f64, f64, f64)> = label
        .lines()
        .map(|l| {
            let v: Vec<f64> = l.split(' ').map(|x| x.parse().unwrap()).collect();
            let (xs, ys): (Vec<f64>, Vec<f64>) = (
                v[1..].iter().step_by(2).map(|x| x * 160.0).collect(),
                v[2..].iter().step_by(2).map(|y| y * 120.0).collect(),
            );
            assert!(
                xs.len() >= 3 && v[1..].iter().all(|c| (0.0..=1.0).contains(c)),
                "{l}"
            );
            let (x0, x1) = (
                xs.iter().cloned().fold(f64::MAX, f64::min),
                xs.iter().cloned().fold(f64::MIN, f64::max),
            );
            let (y0, y1) = (
                ys.iter().cloned().fold(f64::MAX, f64::min),
                ys.iter().cloned().fold(f64::MIN, f64::max),
            );
            (
                v[0] as u32,
                x0 - 0.5,
                y0 - 0.5,
                x1 - x0 + 1.0,
                y1 - y0 + 1.0,
            )
        })
        .collect();
    assert!(
        !polygons.is_empty() && polygons.len() == boxes.len(),
        "{} labels, {} MOT boxes",
        polygons.len(),
        boxes.len()
    );
    let key = |b: &(u32, f64, f64, f64, f64)| (b.0, (b.1 * 1e3) as i64, (b.2 * 1e3) as i64);
    polygons.sort_by_key(key);
    boxes.sort_by_key(key);
    for (p, b) in polygons.iter().zip(&boxes) {
        assert_eq!(p.0, b.0);
        for (x, y) in [(p.1, b.1), (p.2, b.2), (p.3, b.3), (p.4, b.4)] {
            assert!((x - y).abs() < 1e-3, "label {p:?} vs MOT {b:?}");
        }
    }
    let seqmap = std::fs::read_to_string(data.join("mot/seqmap.txt")).unwrap();
    assert_eq!(seqmap, "name\naug_pole\naug_trunk\nfeb_pole\nfeb_trunk\n");
}

/// Every file under `dir`, by its path relative to `dir`.
fn files_under(dir: &std::path::Path) -> std::collections::BTreeMap<String, Vec<u8>> {
    let mut files = std::collections::BTreeMap::new();
    let mut pending = vec![dir.to_path_buf()];
    while let Some(d) = pending.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                pending.push(path);
            } else {
                files.insert(
                    path.strip_prefix(dir)
                        .unwrap()
                        .to_string_lossy()
                        .into_owned(),
                    std::fs::read(&path).unwrap(),
                );
            }
        }
    }
    files
}

#[test]
fn randomised_exports_change_every_image_repeat_exactly_and_leave_the_plain_look_alone() {
    let dir = tempfile::tempdir().unwrap();
    let aug = tiny_campaign(dir.path(), "aug", "august", 1.0);
    let export = |name: &str, extra: &[&str]| {
        let data = dir.path().join(name).to_string_lossy().into_owned();
        let mut args = vec![
            "simulate",
            aug.as_str(),
            "--export-yolo",
            data.as_str(),
            "--every",
            "3",
            "--no-recording",
            "--label-min-area",
            "25",
        ];
        args.extend_from_slice(extra);
        let run = vinept(&args);
        assert!(
            run.status.success(),
            "{}",
            String::from_utf8_lossy(&run.stderr)
        );
        (
            files_under(&std::path::Path::new(&data).join("images")),
            files_under(&std::path::Path::new(&data).join("labels")),
        )
    };
    let plain = export("plain", &[]);
    assert_eq!(plain.0.len(), 11, "frames 0, 3, …, 30");
    assert!(
        export("zero", &["--randomise", "0"]) == plain,
        "--randomise 0 is the campaign's own look"
    );
    let varied = export("varied", &["--randomise", "1"]);
    assert!(
        export("again", &["--randomise", "1"]) == varied,
        "the same campaign draws the same variants"
    );
    assert_eq!(
        varied.0.keys().collect::<Vec<_>>(),
        plain.0.keys().collect::<Vec<_>>(),
        "the same frames, named alike"
    );
    for (name, bytes) in &varied.0 {
        assert!(bytes != &plain.0[name], "{name} is not a variant");
    }
    // The camera moves with each variant, so the labels move too.
    assert!(
        varied
            .1
            .iter()
            .filter(|(name, text)| *text != &plain.1[*name])
            .count()
            >= 8,
        "labels of the variants"
    );
    for bad in [
        vec![
            "simulate",
            aug.as_str(),
            "--export-yolo",
            "x",
            "--randomise",
            "1.5",
        ],
        vec!["simulate", aug.as_str(), "--randomise", "0.5"],
    ] {
        assert!(!vinept(&bad).status.success(), "{bad:?} accepted");
    }
}

#[test]
fn simulate_takes_a_surveyed_layout_on_the_command_line() {
    let dir = tempfile::tempdir().unwrap();
    let campaign = tiny_campaign(dir.path(), "survey", "march", 0.5);
    let out = |name: &str| dir.path().join(name).to_string_lossy().into_owned();
    assert!(
        vinept(&["simulate", &campaign, "--out", &out("generated.mcap")])
            .status
            .success()
    );
    // The generated vineyard's ground truth, as a surveyor's file with other property names.
    let gt = std::fs::read_to_string(dir.path().join("generated_gt.geojson"))
        .unwrap()
        .replace("\"class\"", "\"kind\"")
        .replace("\"row\"", "\"filare\"");
    std::fs::write(dir.path().join("survey.geojson"), gt).unwrap();
    std::fs::write(
        dir.path().join("names.toml"),
        "[ground_truth]\nclass = \"kind\"\nrow = \"filare\"\n",
    )
    .unwrap();
    let run = vinept(&[
        "--config",
        &out("names.toml"),
        "simulate",
        &campaign,
        "--layout",
        &out("survey.geojson"),
        "--season",
        "september",
        "--out",
        &out("surveyed.mcap"),
    ]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let points = |name: &str| -> Vec<(u64, String, f64, f64)> {
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.path().join(name)).unwrap()).unwrap();
        let mut p: Vec<_> = v["features"]
            .as_array()
            .unwrap()
            .iter()
            .map(|f| {
                (
                    f["properties"]["id"].as_u64().unwrap(),
                    f["properties"]["class"].as_str().unwrap().to_string(),
                    f["geometry"]["coordinates"][0].as_f64().unwrap(),
                    f["geometry"]["coordinates"][1].as_f64().unwrap(),
                )
            })
            .collect();
        p.sort_by_key(|x| x.0);
        p
    };
    // The exact positions of the surveyed run are exactly the survey (to 1e-9° ≈ 0.1 mm).
    let (a, b) = (
        points("generated_gt.geojson"),
        points("surveyed_gt_exact.geojson"),
    );
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert!(
            x.0 == y.0 && x.1 == y.1 && (x.2 - y.2).abs() < 1e-9 && (x.3 - y.3).abs() < 1e-9,
            "{x:?} vs {y:?}"
        );
    }
    let bad = vinept(&[
        "simulate",
        &campaign,
        "--layout",
        &out("survey.geojson"),
        "--out",
        &out("x.mcap"),
    ]);
    assert!(
        !bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("survey.geojson"),
        "{}",
        String::from_utf8_lossy(&bad.stderr)
    );
}

#[test]
fn evaluation_campaigns_are_never_exported_and_training_campaigns_never_scored() {
    let dir = tempfile::tempdir().unwrap();
    let campaigns = format!("{}/campaigns", env!("CARGO_MANIFEST_DIR"));
    let export = vinept(&[
        "simulate",
        &format!("{campaigns}/february_eval.toml"),
        "--export-yolo",
        &dir.path().join("data").to_string_lossy(),
        "--no-recording",
    ]);
    let said = String::from_utf8_lossy(&export.stderr);
    assert!(
        !export.status.success() && said.contains("february_eval: an evaluation campaign"),
        "{said}"
    );
    assert!(!dir.path().join("data").exists(), "nothing exported");
    let spec = dir.path().join("regression.toml");
    std::fs::write(&spec, format!("[[campaign]]\nname = \"february_train\"\nsimulate = \"{campaigns}/training/february_train.toml\"\n[campaign.limits]\ntrajectory_rmse = 1.0\n")).unwrap();
    let scored = vinept(&[
        "regression",
        &spec.to_string_lossy(),
        "--cache",
        &dir.path().join("cache").to_string_lossy(),
        "--out",
        &dir.path().join("out").to_string_lossy(),
    ]);
    let said = format!(
        "{}{}",
        String::from_utf8_lossy(&scored.stdout),
        String::from_utf8_lossy(&scored.stderr)
    );
    assert!(
        !scored.status.success()
            && said.contains("a training campaign (purpose = \"training\") is never scored"),
        "{said}"
    );
    assert!(
        !dir.path().join("cache/february_train.mcap").exists(),
        "nothing simulated"
    );
}

#[test]
fn simulate_errors_takes_a_preset_or_a_file_and_names_what_is_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let campaign = tiny_campaign(dir.path(), "errs", "february", 0.2);
    let file = dir.path().join("errors.toml");
    std::fs::write(&file, "preset = \"ideal\"\n[gnss]\nwrong_fix_m = -1.0\n").unwrap();
    let run = vinept(&[
        "simulate",
        &campaign,
        "--errors",
        &file.to_string_lossy(),
        "--out",
        &dir.path().join("x.mcap").to_string_lossy(),
    ]);
    let said = String::from_utf8_lossy(&run.stderr);
    assert!(
        !run.status.success()
            && said.contains("errors.toml: gnss.wrong_fix_m = -1: must be finite and ≥ 0"),
        "{said}"
    );
    let run = vinept(&[
        "simulate",
        &campaign,
        "--errors",
        "ideal",
        "--out",
        &dir.path().join("ideal.mcap").to_string_lossy(),
    ]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let truth: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("ideal_truth.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(truth["errors"]["survey"]["model"], "exact");
    assert_eq!(
        truth["camera_mount_true"]["translation"],
        serde_json::json!([0.45, 0.0, 0.55])
    );
}

#[test]
fn simulate_gnss_records_no_fix_when_off_and_single_point_fixes_when_single() {
    let dir = tempfile::tempdir().unwrap();
    let campaign = tiny_campaign(dir.path(), "receiver", "march", 1.0);
    let out = |name: &str| dir.path().join(name).to_string_lossy().into_owned();
    for receiver in ["off", "single"] {
        let mcap = out(&format!("{receiver}.mcap"));
        let run = vinept(&["simulate", &campaign, "--gnss", receiver, "--out", &mcap]);
        assert!(
            run.status.success(),
            "{}",
            String::from_utf8_lossy(&run.stderr)
        );
        let truth: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(out(&format!("{receiver}_truth.json"))).unwrap(),
        )
        .unwrap();
        assert_eq!(truth["gnss_receiver"], receiver);
        let inspect = vinept(&["inspect", "--json", &mcap]);
        let report: serde_json::Value = serde_json::from_slice(&inspect.stdout).unwrap();
        let fixes = report["topics"]
            .as_array()
            .unwrap()
            .iter()
            .find(|t| t["topic"] == "/fix")
            .map(|t| t["count"].as_u64().unwrap());
        match receiver {
            "off" => {
                assert_eq!(
                    fixes, None,
                    "a rover without a receiver records no fix topic"
                );
                // Mapping needs GNSS, and says where to go instead.
                let map = vinept(&["map", &mcap, "--out", &out("map_off")]);
                let said = String::from_utf8_lossy(&map.stderr);
                assert!(
                    !map.status.success()
                        && said.contains("off.mcap: no GNSS fix topic")
                        && said.contains("vinept localize"),
                    "{said}"
                );
                assert!(!dir.path().join("map_off").exists(), "no output set");
            }
            // 5 Hz over 1 s.
            _ => assert!(matches!(fixes, Some(5..=6)), "{fixes:?}"),
        }
    }
}

#[test]
fn simulate_changes_the_vineyard_as_the_truth_sidecar_says() {
    let dir = tempfile::tempdir().unwrap();
    let out = |name: &str| dir.path().join(name).to_string_lossy().into_owned();
    let plain = tiny_campaign(dir.path(), "before", "march", 0.5);
    let text = std::fs::read_to_string(&plain)
        .unwrap()
        .replace("before", "after");
    let changed = out("after.toml");
    std::fs::write(
        &changed,
        format!("{text}[changes]\nvines_removed = 2\nposts_moved = 1\npost_move_m = 0.5\nposts_added = 1\nwithin_m = 12.0\n"),
    )
    .unwrap();
    for (campaign, name) in [(&plain, "before"), (&changed, "after")] {
        let run = vinept(&["simulate", campaign, "--out", &out(&format!("{name}.mcap"))]);
        assert!(
            run.status.success(),
            "{}",
            String::from_utf8_lossy(&run.stderr)
        );
    }
    let json = |name: &str| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(out(name)).unwrap()).unwrap()
    };
    let truth = json("after_truth.json");
    let ids = |key: &str| -> Vec<u64> {
        truth["changes"][key]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c["id"].as_u64().unwrap())
            .collect()
    };
    let (removed, moved, added) = (ids("removed"), ids("moved"), ids("added"));
    assert_eq!(
        (removed.len(), moved.len(), added.len()),
        (2, 1, 1),
        "{truth}"
    );
    assert!(json("before_truth.json")["changes"]["removed"]
        .as_array()
        .unwrap()
        .is_empty());
    // The exact ground truth before and after, in metres east and north of a point near them
    // (equirectangular: exact to well under a millimetre over a few metres).
    let points = |name: &str| -> std::collections::BTreeMap<u64, (f64, f64)> {
        let (lon0, lat0) = (11.35f64, 44.5f64);
        let m = 6_378_137f64.to_radians();
        json(name)["features"]
            .as_array()
            .unwrap()
            .iter()
            .map(|f| {
                let c = &f["geometry"]["coordinates"];
                let (lon, lat) = (c[0].as_f64().unwrap(), c[1].as_f64().unwrap());
                (
                    f["properties"]["id"].as_u64().unwrap(),
                    ((lon - lon0) * m * lat0.to_radians().cos(), (lat - lat0) * m),
                )
            })
            .collect()
    };
    let (was, is) = (
        points("before_gt_exact.geojson"),
        points("after_gt_exact.geojson"),
    );
    for id in &removed {
        assert!(was.contains_key(id) && !is.contains_key(id), "vine {id}");
    }
    for id in &added {
        assert!(!was.contains_key(id) && is.contains_key(id), "post {id}");
    }
    let (a, b) = (was[&moved[0]], is[&moved[0]]);
    let d = (a.0 - b.0).hypot(a.1 - b.1);
    assert!((d - 0.5).abs() < 0.01, "moved {d} m");
    for (id, p) in &was {
        if !removed.contains(id) && !moved.contains(id) {
            assert!(
                (p.0 - is[id].0).hypot(p.1 - is[id].1) < 1e-3,
                "landmark {id} moved"
            );
        }
    }
    // Asked for more than the camera's view holds: made what there is, and said so.
    let greedy = out("greedy.toml");
    std::fs::write(
        &greedy,
        format!(
            "{}[changes]\nvines_removed = 100000\n",
            text.replace("after", "greedy")
        ),
    )
    .unwrap();
    let run = vinept(&["simulate", &greedy, "--out", &out("greedy.mcap")]);
    let said = String::from_utf8_lossy(&run.stderr);
    assert!(
        run.status.success()
            && said.contains("warning: greedy: [changes] asked for 100000 vines removed"),
        "{said}"
    );
}
