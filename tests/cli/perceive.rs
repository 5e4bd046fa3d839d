//! `vinept perceive` end to end: a simulated campaign through the tiny constant-output model
//! (tests/fixtures/tiny_seg.onnx, scripts/make_model_fixture.py), which finds a pole (0.95) and a
//! trunk (0.90) at input box x 16–24, y 24–40 in every frame.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use crate::common;

use common::{fixture, text, tiny_campaign, vinept};

#[test]
fn perceive_writes_tracked_observations_and_a_report_that_adds_up() {
    let dir = tempfile::tempdir().unwrap();
    let campaign = tiny_campaign(dir.path(), "tiny", "august", 1.0);
    let mcap = dir.path().join("tiny.mcap").to_string_lossy().into_owned();
    let sim = vinept(&["simulate", &campaign, "--out", &mcap]);
    assert!(sim.status.success(), "{}", text(&sim));
    let stdout = String::from_utf8_lossy(&sim.stdout);
    let frames: u64 = stdout
        .split(" camera frames")
        .next()
        .and_then(|s| s.rsplit(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{stdout}"));

    let out = dir.path().join("perceived");
    let frames_dir = dir.path().join("frames");
    let run = vinept(&[
        "perceive",
        &mcap,
        "--model",
        &fixture("tiny_seg.onnx"),
        "--out",
        &out.to_string_lossy(),
        "--annotate",
        &frames_dir.to_string_lossy(),
        "--annotate-every",
        "10",
    ]);
    assert!(run.status.success(), "{}", text(&run));

    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("perception_report.json")).unwrap())
            .unwrap();
    let t = &report["tally"];
    let n = |key: &str| t[key].as_u64().unwrap_or_else(|| panic!("{key} in {t}"));
    assert_eq!(n("color_frames"), frames, "{t}");
    assert_eq!(
        n("frames_processed"),
        frames,
        "every simulated frame is paired: {t}"
    );
    assert_eq!(t["frames_skipped"], serde_json::json!({}), "{t}");
    // Two detections per frame; BoT-SORT activates the tracks of frame 1 at once, so both are
    // output from the first frame on.
    assert_eq!(n("detections"), 2 * frames);
    assert_eq!(n("tracked"), 2 * frames);
    assert_eq!(n("untracked"), 0);
    assert_eq!(
        n("tracked"),
        n("observations") + n("dropped_too_few_points"),
        "{t}"
    );
    for key in ["segmentation", "tracking", "motion", "projection"] {
        assert!(t["time_s"][key].as_f64().unwrap() >= 0.0, "{t}");
    }

    let csv = std::fs::read_to_string(out.join("observations.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("frame,stamp_ns,track_id,class,confidence,x0,y0,x1,y1,x,y,z,centroid_x,centroid_y,centroid_z,points"));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len() as u64, n("observations"));
    assert!(
        !rows.is_empty(),
        "the simulated scene has depth behind the model's box: {t}"
    );
    let config = vinept::config::Config::default();
    let (depth_min, depth_max) = (config.perception.depth_min, config.perception.depth_max);
    // The simulator's pinhole, as its camera_info says.
    let k = vinept::sim::campaign::CampaignSpec::from_file(Path::new(&campaign))
        .unwrap()
        .camera
        .intrinsics();
    // 160 × 120 letterboxed into 64 × 64: gain 0.4, 48 rows tall, 8 rows of padding on top, so
    // input x 16–24, y 24–40 is image x 40–60, y (24 − 8)/0.4 = 40 … (40 − 8)/0.4 = 80.
    let mut ids: BTreeMap<&str, BTreeSet<u64>> = BTreeMap::new();
    let mut per_frame: BTreeMap<u64, usize> = BTreeMap::new();
    for r in &rows {
        assert_eq!(r.len(), 16, "{r:?}");
        let f = |i: usize| r[i].parse::<f64>().unwrap_or_else(|_| panic!("{r:?}"));
        ids.entry(r[3]).or_default().insert(f(2) as u64);
        *per_frame.entry(f(0) as u64).or_default() += 1;
        assert_eq!((f(5), f(6), f(7), f(8)), (40.0, 40.0, 60.0, 80.0), "{r:?}");
        assert!(
            (f(4) - if r[3] == "pole" { 0.95 } else { 0.90 }).abs() < 1e-6,
            "{r:?}"
        );
        // The base (x, y, z) and the centroid both reproject into the box; the base is the mean of
        // the lowest quarter (largest camera y), so it is no higher than the centroid.
        for (x, y, z) in [(f(9), f(10), f(11)), (f(12), f(13), f(14))] {
            assert!(z > 0.0 && (depth_min..=depth_max).contains(&z), "{r:?}");
            let (u, v) = (k.fx * x / z + k.cx, k.fy * y / z + k.cy);
            assert!(
                (40.0..=60.0).contains(&u) && (40.0..=80.0).contains(&v),
                "reprojection ({u}, {v}) of {r:?}"
            );
        }
        assert!(f(10) >= f(13) - 1e-9, "{r:?}");
        assert!(
            f(15) as usize >= config.perception.min_points && f(15) <= 800.0,
            "{r:?}"
        );
    }
    // Two tracks, both output in every frame from the first on.
    assert_eq!(per_frame.len() as u64, frames, "{per_frame:?}");
    assert!(per_frame.values().all(|&k| k == 2), "{per_frame:?}");
    assert_eq!(
        ids.values().flatten().copied().collect::<BTreeSet<u64>>(),
        BTreeSet::from([1, 2]),
        "{ids:?}"
    );
    // BoT-SORT associates by box, not class (as ultralytics does). The two boxes coincide, so the
    // costs tie and the assignment decides: frame 0 starts pole → 1, trunk → 2 (best first); from
    // frame 1 on the solver gives track 1 the trunk and track 2 the pole, and keeps that. This is
    // what ultralytics 8.4's BOTSORT outputs for the same detections (checked by hand).
    for r in &rows {
        let expected = match (r[0] == "0", r[3]) {
            (true, "pole") | (false, "trunk") => "1",
            _ => "2",
        };
        assert_eq!(r[2], expected, "{r:?}");
    }

    // Annotated frames 0, 10, 20, 30: the trunk's box, drawn last, outlined in its track's
    // colour (ultralytics' palette: track 2 (255, 112, 31) in frame 0, track 1 (255, 157, 151)
    // after).
    let mut written: Vec<String> = std::fs::read_dir(&frames_dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    written.sort();
    assert_eq!(
        written,
        [
            "frame_000000.png",
            "frame_000010.png",
            "frame_000020.png",
            "frame_000030.png"
        ]
    );
    for (name, colour) in [
        ("frame_000000.png", [255, 112, 31]),
        ("frame_000010.png", [255, 157, 151]),
    ] {
        let image = image::open(frames_dir.join(name)).unwrap().to_rgb8();
        assert_eq!(image.dimensions(), (160, 120));
        assert_eq!(image.get_pixel(40, 60).0, colour, "{name}");
    }
}

#[test]
fn perceive_without_a_model_says_how_to_get_one() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("none.onnx");
    let run = vinept(&[
        "perceive",
        &fixture("campaign.mcap"),
        "--model",
        &missing.to_string_lossy(),
        "--out",
        &dir.path().join("o").to_string_lossy(),
    ]);
    assert!(!run.status.success());
    let e = String::from_utf8_lossy(&run.stderr);
    assert!(
        e.contains(&format!("no model at {}", missing.display()))
            && e.contains("--model")
            && e.contains("VINEPT_MODEL")
            && e.contains("scripts/train_detector"),
        "{e}"
    );
}

#[test]
fn without_model_or_variable_the_built_in_model_runs_from_the_cache() {
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("cache");
    let mut command = std::process::Command::new(env!("CARGO_BIN_EXE_vinept"));
    command
        .args([
            "perceive",
            &fixture("campaign.mcap"),
            "--out",
            &dir.path().join("o").to_string_lossy(),
        ])
        .env("VINEPT_CACHE", &cache)
        .env_remove("VINEPT_MODEL")
        .current_dir(dir.path());
    // The onnxruntime of the cache scripts/setup filled, which the empty cache lacks.
    let library = vinept::environment::onnxruntime_library();
    if let Some(library) = &library {
        command.env("ORT_DYLIB_PATH", library);
    }
    let run = command.output().unwrap();
    let e = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success() || library.is_none(), "{e}");
    use sha2::Digest;
    let shipped = std::fs::read(format!(
        "{}/models/vinept-yolov8n-seg.onnx",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap();
    let digest = format!("{:x}", sha2::Sha256::digest(&shipped));
    let written = cache
        .join("models")
        .join(format!("vinept-yolov8n-seg-{}.onnx", &digest[..12]));
    assert!(
        std::fs::read(&written).unwrap() == shipped,
        "{} holds the shipped model",
        written.display()
    );
}

#[test]
fn perceive_names_the_missing_role() {
    let dir = tempfile::tempdir().unwrap();
    let run = vinept(&[
        "perceive",
        &fixture("campaign.mcap"),
        "--model",
        &fixture("tiny_seg.onnx"),
        "--topic",
        "color=/no/such",
        "--out",
        &dir.path().join("o").to_string_lossy(),
    ]);
    assert!(!run.status.success());
    let e = String::from_utf8_lossy(&run.stderr);
    assert!(e.contains("campaign.mcap") && e.contains("/no/such"), "{e}");
}
