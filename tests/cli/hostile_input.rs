//! Hostile input end to end (issue 21): the campaigns of tests/fixtures/hostile/, written by
//! scripts/make_hostile_fixtures.py with the Python `mcap` packages, each with one thing a
//! careless recorder or a broken driver gets wrong. A run that cannot produce its map fails
//! with the reason, naming file, topic and log time; one that can warns with a count and the
//! first example. And the output folder is written as a set: killed or out of space, it holds
//! the old set or the new one, never a mix, and nothing temporary beside it.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

use crate::common;

use common::{fixture, vinept};

fn hostile(name: &str) -> String {
    fixture(&format!("hostile/{name}.mcap"))
}

fn map(name: &str, out: &Path) -> Output {
    vinept(&[
        "map",
        &hostile(name),
        "--model",
        &fixture("tiny_seg.onnx"),
        "--out",
        &out.to_string_lossy(),
    ])
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn a_campaign_without_usable_frames_fixes_or_poses_fails_with_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    // (campaign, what the error must say): the file, the topic, the log time of the first case.
    let cases = [
        ("image_bomb_header", "/camera/color/image_raw at log time 1700000000035000000: image 100000×100000 is larger than input.max_image_pixels"),
        ("image_zero_size", "image 0×0 with step 0: an image has no pixels"),
        ("color_yuv422", "unsupported image encoding \"yuv422\""),
        ("depth_other_size", "15 skipped (depth_size_differs_from_color), the first: colour (32, 24), depth (16, 12)"),
        ("camera_info_other_size", "15 skipped (color_size_differs_from_camera_info), the first: colour frame (32, 24) at log time 1700000000035000000 against the camera info's (640, 480)"),
        ("camera_info_zeros", "/camera/color/camera_info: no usable camera info message (15 skipped (invalid_camera_info)"),
        ("stamps_zero", "/imu/data: no usable IMU / AHRS message (300 skipped (invalid_imu), the first: /imu/data at log time 1700000000002000000: header stamp 0.000 s"),
        ("gnss_latitude_91", "/fix: no usable GNSS fix message (15 skipped (invalid_gnss), the first: /fix at log time 1700000000060000000: latitude 91"),
    ];
    for (name, says) in cases {
        let out = dir.path().join(name);
        let run = map(name, &out);
        let err = stderr(&run);
        assert_eq!(run.status.code(), Some(1), "{name}: {err}");
        assert!(
            err.contains(&format!("{}: ", hostile(name))) && err.contains(says),
            "{name}: {err}"
        );
        assert!(!err.contains("panicked"), "{name}: {err}");
        assert!(!out.exists(), "{name}: a failed run writes no set");
    }
}

#[test]
fn partial_problems_are_warnings_with_a_count_and_the_first_example() {
    let dir = tempfile::tempdir().unwrap();
    let base = map("base", &dir.path().join("base"));
    assert!(base.status.success(), "{}", stderr(&base));
    // Nothing wrong with its input; a campaign this short only leaves the camera's time offset
    // unobserved, which the run says.
    let input_warnings: Vec<String> = stderr(&base)
        .lines()
        .filter(|l| l.contains("warning") && !l.contains("was hardly observed"))
        .map(str::to_string)
        .collect();
    assert!(
        input_warnings.is_empty(),
        "nothing wrong with the base campaign: {}",
        stderr(&base)
    );
    let cases = [
        ("png_bomb", "1 skipped (undecodable_color), the first: /camera/color/image_raw/compressed at log time 1700000001435000000: compressed image (png): image 8000×8000 is larger than input.max_image_pixels (50000000 pixels)"),
        ("imu_acceleration_huge", "30 skipped (invalid_imu), the first: /imu/data at log time 1700000000052000000"),
        ("imu_quaternion_not_unit", "300 repaired (imu_orientation_dropped), the first: /imu/data at log time 1700000000002000000"),
        ("magnetometer_nan", "30 skipped (invalid_magnetometer), the first: /imu/mag at log time 1700000000002000000"),
        ("tf_static_missing", "no static transform base_link → \"camera_color_optical_frame\" in the recording (no /tf_static topic): the camera mount is taken from input.camera_translation"),
        ("tf_static_nan", "1 skipped (invalid_static_tf), the first: /tf_static at log time 1700000000000000000: base_link → camera_color_optical_frame: translation is not finite"),
        ("gnss_no_covariance", "15 of 15 fixes without a covariance: σ from localization.gps_sigma_by_status by their status"),
        ("imu_no_covariance", "the IMU messages carry no covariances: noise densities from [imu] of the configuration"),
    ];
    for (name, says) in cases {
        let out = dir.path().join(name);
        let run = map(name, &out);
        let err = stderr(&run);
        assert!(run.status.success(), "{name}: {err}");
        assert!(
            err.contains(&format!("vinept: warning: {says}")),
            "{name}: {err}"
        );
        // The run report holds the same line.
        let report: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("run_report.json")).unwrap()).unwrap();
        let warnings = report["run"]["warnings"].as_array().unwrap();
        assert!(
            warnings.iter().any(|w| w.as_str().unwrap().contains(says)),
            "{name}: {warnings:?}"
        );
    }
    // The non-unit quaternion is not used: the start falls back on gravity and the magnetometer.
    let err = stderr(&map("imu_quaternion_not_unit", &dir.path().join("q")));
    assert!(err.contains("no AHRS orientation at the start: roll and pitch from gravity, heading from the magnetometer"), "{err}");
}

#[test]
fn a_closed_pipe_ends_the_command_quietly() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_vinept"))
        .args(["inspect", &hostile("base")])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    assert!(out.stderr.is_empty(), "{}", stderr(&out));
}

/// `vinept map` of the base campaign into `out`, returned once its write phase began (the
/// observations are in the staging folder), with that instant.
fn start_writing(out: &Path, staging: &Path) -> (std::process::Child, std::time::Instant) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_vinept"))
        .args([
            "map",
            &hostile("base"),
            "--model",
            &fixture("tiny_seg.onnx"),
            "--out",
            &out.to_string_lossy(),
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    while !staging.join("observations.csv").exists() && child.try_wait().unwrap().is_none() {
        std::thread::sleep(std::time::Duration::from_micros(100));
    }
    (child, std::time::Instant::now())
}

fn send(child: &std::process::Child, signal: i32) {
    // SAFETY: a signal to our own child, which has not been waited for yet.
    assert_eq!(unsafe { libc::kill(child.id() as i32, signal) }, 0);
}

/// The files of a set, by name, without the run report (its timings differ run to run).
fn set(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.file_name().unwrap() != "run_report.json")
        .map(|p| {
            (
                p.file_name().unwrap().to_string_lossy().into_owned(),
                std::fs::read(&p).unwrap(),
            )
        })
        .collect();
    files.sort();
    files
}

fn siblings(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

#[test]
fn killed_during_its_write_phase_the_folder_holds_the_old_set_or_the_new_one() {
    let dir = tempfile::tempdir().unwrap();
    let reference = |name: &str| {
        let out = dir.path().join(format!("reference_{name}"));
        assert!(map(name, &out).status.success());
        let files = set(&out);
        std::fs::remove_dir_all(&out).unwrap();
        files
    };
    // Two campaigns with different maps: the old set and the new one can be told apart.
    let (old, new) = (reference("imu_quaternion_not_unit"), reference("base"));
    assert_ne!(old, new);
    assert_eq!(
        new.len(),
        9,
        "observations, two map files, three trajectory files, the rows, map.mcap, the picture"
    );
    let out = dir.path().join("map");
    let staging = dir.path().join(".map.partial");
    // How long the write phase lasts on this machine and build.
    let (mut child, began) = start_writing(&out, &staging);
    child.wait().unwrap();
    let write_phase = began.elapsed();
    std::fs::remove_dir_all(&out).unwrap();
    let (mut saw_old, mut saw_new) = (0, 0);
    for k in 0..60u64 {
        // What a SIGKILL left, the next run removes (here the run that puts the old set back).
        if !out.exists() || set(&out) != old || staging.exists() {
            if out.exists() {
                std::fs::remove_dir_all(&out).unwrap();
            }
            assert!(map("imu_quaternion_not_unit", &out).status.success());
            assert!(
                !staging.exists(),
                "kill {k}: the staging folder a SIGKILL left is still there"
            );
        }
        let (mut child, _) = start_writing(&out, &staging);
        // Spread over the write phase and a little past it, by a fixed sequence.
        std::thread::sleep(write_phase.mul_f64(1.3 * ((k * 7919) % 1000) as f64 / 1000.0));
        // Every other kill is SIGTERM (the set cleans up), the others SIGKILL (it cannot).
        let signal = if k % 2 == 0 {
            libc::SIGTERM
        } else {
            libc::SIGKILL
        };
        send(&child, signal);
        child.wait().unwrap();
        let now = set(&out);
        assert!(
            now == old || now == new,
            "kill {k} ({signal}): a mix of sets: {:?}",
            now.iter().map(|f| &f.0).collect::<Vec<_>>()
        );
        if now == old {
            saw_old += 1;
        } else {
            saw_new += 1;
        }
        let left: Vec<String> = siblings(dir.path())
            .into_iter()
            .filter(|n| n != "map")
            .collect();
        if signal == libc::SIGTERM {
            assert!(left.is_empty(), "kill {k}: left beside the set: {left:?}");
        } else {
            assert!(
                left.iter().all(|n| n == ".map.partial"),
                "kill {k}: {left:?}"
            );
        }
        assert!(
            siblings(&out).iter().all(|n| !n.starts_with('.')),
            "kill {k}: temporary files inside the set: {:?}",
            siblings(&out)
        );
    }
    assert!(map("base", &out).status.success());
    assert_eq!(siblings(dir.path()), vec!["map".to_string()]);
    println!("60 kills in a write phase of {write_phase:?}: old set {saw_old} times, new set {saw_new} times");
    assert!(
        saw_old > 0 && saw_new > 0,
        "the kills all fell on one side: old {saw_old}, new {saw_new}"
    );
}

#[test]
fn out_of_space_at_the_picture_keeps_the_old_set_and_the_observations() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("map");
    assert!(map("imu_quaternion_not_unit", &out).status.success());
    let old = set(&out);
    // Files up to 64 kB: the observations (≈ 5 kB) fit, the picture (≈ 170 kB) does not: the
    // write fails as on a full disk (EFBIG instead of ENOSPC; SIGXFSZ ignored).
    let script = format!(
        "trap '' XFSZ; ulimit -f 128; exec '{}' map '{}' --model '{}' --out '{}'",
        env!("CARGO_BIN_EXE_vinept"),
        hostile("base"),
        fixture("tiny_seg.onnx"),
        out.display()
    );
    let run = Command::new("sh").args(["-c", &script]).output().unwrap();
    let err = stderr(&run);
    assert_eq!(run.status.code(), Some(1), "{err}");
    assert!(
        err.contains("map.png") && err.contains("is unchanged; the observations are kept in"),
        "{err}"
    );
    assert_eq!(set(&out), old, "the old set is whole");
    let kept: PathBuf = dir.path().join(".map.incomplete");
    let observations = std::fs::read_to_string(kept.join("observations.csv")).unwrap();
    assert!(observations.lines().count() > 10, "{observations}");
    assert_eq!(
        siblings(dir.path()),
        vec![".map.incomplete".to_string(), "map".to_string()]
    );
    // The kept observations map again without perception.
    let again = vinept(&[
        "map",
        &hostile("base"),
        "--observations",
        &kept.join("observations.csv").to_string_lossy(),
        "--out",
        &dir.path().join("again").to_string_lossy(),
    ]);
    assert!(again.status.success(), "{}", stderr(&again));
}

#[test]
fn an_out_folder_that_cannot_take_the_set_fails_before_the_work() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("notes.txt"), "mine").unwrap();
    let run = map("base", dir.path());
    assert_eq!(run.status.code(), Some(1));
    assert!(
        stderr(&run).contains("holds files that are not a vinept output set"),
        "{}",
        stderr(&run)
    );
    assert_eq!(
        std::fs::read_to_string(dir.path().join("notes.txt")).unwrap(),
        "mine"
    );
    let blocked = dir.path().join("notes.txt").join("out");
    let run = map("base", &blocked);
    assert_eq!(run.status.code(), Some(1));
    assert!(stderr(&run).contains("notes.txt"), "{}", stderr(&run));
}

#[test]
fn a_png_bomb_given_to_detect_is_refused_from_its_header() {
    // 12000 × 12000 in 140 kB: 432 MB once decoded to RGB.
    let dir = tempfile::tempdir().unwrap();
    let run = vinept(&[
        "detect",
        &fixture("hostile/bomb_12000.png"),
        "--model",
        &fixture("tiny_seg.onnx"),
        "--out",
        &dir.path().join("d").to_string_lossy(),
    ]);
    assert_eq!(run.status.code(), Some(1));
    assert!(stderr(&run).contains("bomb_12000.png: image 12000×12000 is larger than input.max_image_pixels (50000000 pixels)"), "{}", stderr(&run));
}

#[test]
fn a_ground_truth_off_the_globe_is_an_error_and_one_with_lat_lon_swapped_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("base");
    assert!(map("base", &out).status.success());
    let map_file = out.join("map.geojson");
    let text = std::fs::read_to_string(&map_file).unwrap();
    let geojson: serde_json::Value = serde_json::from_str(&text).unwrap();
    let write = |name: &str, change: &dyn Fn(&mut serde_json::Value)| {
        let mut g = geojson.clone();
        for f in g["features"].as_array_mut().unwrap() {
            change(&mut f["geometry"]["coordinates"]);
        }
        let path = dir.path().join(name);
        std::fs::write(&path, g.to_string()).unwrap();
        path.to_string_lossy().into_owned()
    };
    let huge = write("huge.geojson", &|c| c[0] = 1e308.into());
    let run = vinept(&["eval", "--gt", &huge, &map_file.to_string_lossy()]);
    assert_eq!(run.status.code(), Some(1));
    assert!(
        stderr(&run).contains("huge.geojson: feature 0: latitude 44.5")
            && stderr(&run).contains(
                "is not a place on Earth (GeoJSON coordinates are [longitude, latitude, height])"
            ),
        "{}",
        stderr(&run)
    );
    let swapped = write("swapped.geojson", &|c| {
        let (lon, lat) = (c[0].clone(), c[1].clone());
        (c[0], c[1]) = (lat, lon);
    });
    let run = vinept(&["eval", "--gt", &swapped, &map_file.to_string_lossy()]);
    assert!(run.status.success(), "{}", stderr(&run));
    assert!(
        stderr(&run)
            .contains("swapped.geojson: no estimate lies within 1000 m of the ground truth")
            && stderr(&run).contains("its latitude and longitude look swapped"),
        "{}",
        stderr(&run)
    );
    let run = vinept(&[
        "eval",
        "--gt",
        &map_file.to_string_lossy(),
        &map_file.to_string_lossy(),
    ]);
    assert!(stderr(&run).is_empty(), "{}", stderr(&run));
}

#[test]
fn simulate_refuses_a_campaign_file_it_cannot_simulate_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        (
            "[camera]\nwidth = 0\nheight = 0\n",
            "camera.width = 0 must be above 15 and at most 8192 px",
        ),
        (
            "[camera]\nwidth = 100000\nheight = 100000\n",
            "camera.width = 100000 must be above 15 and at most 8192 px",
        ),
        (
            "[camera]\nhfov_deg = nan\n",
            "camera.hfov_deg = NaN must be finite",
        ),
        (
            "[camera]\nhfov_deg = 0.0\n",
            "camera.hfov_deg = 0 must be above 0",
        ),
        ("duration = inf\n", "duration = inf must be finite"),
        (
            "[vineyard]\nmissing_pole = 1.5\n",
            "vineyard.missing_pole = 1.5 is a probability",
        ),
        (
            "[traverse]\ninter_rows = 9\n[vineyard]\nrows = 4\n",
            "traverse.inter_rows = 9 must be at least 1 and fewer than vineyard.rows (4)",
        ),
    ];
    for (k, (body, says)) in cases.iter().enumerate() {
        let path = dir.path().join(format!("c{k}.toml"));
        std::fs::write(&path, format!("name = \"c{k}\"\n{body}")).unwrap();
        let out = dir.path().join(format!("c{k}.mcap"));
        let run = vinept(&[
            "simulate",
            &path.to_string_lossy(),
            "--out",
            &out.to_string_lossy(),
        ]);
        assert_eq!(run.status.code(), Some(1), "{body}: {}", stderr(&run));
        assert!(
            stderr(&run).contains(&format!("c{k}.toml: {says}")),
            "{body}: {}",
            stderr(&run)
        );
        assert!(
            !out.exists()
                && std::fs::read_dir(dir.path()).unwrap().all(|e| e
                    .unwrap()
                    .path()
                    .extension()
                    .is_some_and(|x| x == "toml")),
            "{body}: files written"
        );
    }
    // A partial table keeps the defaults of the keys it leaves out.
    let partial = dir.path().join("partial.toml");
    std::fs::write(
        &partial,
        "name = \"partial\"\nduration = 0.5\n[camera]\nwidth = 160\nheight = 120\n",
    )
    .unwrap();
    let run = vinept(&[
        "simulate",
        &partial.to_string_lossy(),
        "--out",
        &dir.path().join("partial.mcap").to_string_lossy(),
    ]);
    assert!(run.status.success(), "{}", stderr(&run));
}

#[test]
fn simulate_stopped_by_sigterm_leaves_no_temporary_recording() {
    let dir = tempfile::tempdir().unwrap();
    let campaign = common::tiny_campaign(dir.path(), "long", "august", 600.0);
    let out = dir.path().join("long.mcap");
    let mut child = Command::new(env!("CARGO_BIN_EXE_vinept"))
        .args(["simulate", &campaign, "--out", &out.to_string_lossy()])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Until the recording has begun: a temporary file beside it.
    let temporary = || {
        std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .find(|n| n.starts_with(".tmp"))
    };
    while temporary().is_none() {
        assert!(child.try_wait().unwrap().is_none(), "simulate ended early");
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    std::thread::sleep(std::time::Duration::from_millis(300));
    send(&child, libc::SIGTERM);
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(128 + 15));
    assert_eq!(siblings(dir.path()), vec!["long.toml".to_string()]);
}

#[test]
fn inspect_reports_what_map_would_skip() {
    for (name, says) in [
        ("color_yuv422", "15 skipped (undecodable_color), the first: /camera/color/image_raw at log time 1700000000035000000: unsupported image encoding \"yuv422\""),
        ("magnetometer_nan", "30 skipped (invalid_magnetometer), the first: /imu/mag at log time 1700000000002000000"),
        ("image_bomb_header", "image 100000×100000 is larger than input.max_image_pixels"),
    ] {
        let run = vinept(&["inspect", "--json", &hostile(name)]);
        assert!(run.status.success(), "{name}: {}", stderr(&run));
        let report: serde_json::Value = serde_json::from_slice(&run.stdout).unwrap();
        let warnings = report["warnings"].as_array().unwrap();
        assert!(warnings.iter().any(|w| w.as_str().unwrap().contains(says)), "{name}: {warnings:?}");
    }
    let base: serde_json::Value =
        serde_json::from_slice(&vinept(&["inspect", "--json", &hostile("base")]).stdout).unwrap();
    assert_eq!(base["warnings"], serde_json::json!([]));
}

/// A TUM trajectory's (stamp, east, north) rows.
fn trajectory(dir: &Path) -> Vec<[f64; 3]> {
    let text = std::fs::read_to_string(dir.join("trajectory.tum")).unwrap();
    text.lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| {
            l.split(' ')
                .take(3)
                .map(|v| v.parse().unwrap())
                .collect::<Vec<f64>>()
                .try_into()
                .unwrap()
        })
        .collect()
}

#[test]
fn fixes_that_claim_rtk_but_jump_or_spike_are_left_out_and_named() {
    let dir = tempfile::tempdir().unwrap();
    assert!(map("base", &dir.path().join("base")).status.success());
    let base = trajectory(&dir.path().join("base"));
    let points = |d: &Path| {
        std::fs::read_to_string(d.join("map.csv"))
            .unwrap()
            .lines()
            .filter(|l| !l.starts_with('#'))
            .count()
    };
    for (name, left_out, says) in [
        ("gnss_spike", 1, "lies 1002.08 m from the IMU's prediction"),
        ("gnss_jumps", 3, "lies 5.00 m from the IMU's prediction"),
    ] {
        let out = dir.path().join(name);
        let run = map(name, &out);
        assert!(run.status.success(), "{name}: {}", stderr(&run));
        assert!(stderr(&run).contains(&format!("vinept: warning: {left_out} of 15 fixes left out, inconsistent with the IMU's prediction")) && stderr(&run).contains(says), "{name}: {}", stderr(&run));
        let t = trajectory(&out);
        assert_eq!(t.len(), base.len(), "{name}");
        let worst = t
            .iter()
            .zip(&base)
            .map(|(a, b)| (a[1] - b[1]).hypot(a[2] - b[2]))
            .fold(0.0, f64::max);
        // The wrong fixes moved the trajectory by millimetres (without the test: 276 m and 1.6 m).
        assert!(worst < 0.02, "{name}: the trajectory moved {worst} m");
        assert_eq!(
            points(&out),
            points(&dir.path().join("base")),
            "{name}: landmarks made or lost"
        );
    }
}
