//! `perception::motion::SparseOpticalFlow` against the truth and OpenCV on the frames of
//! tests/fixtures/motion (scripts/make_motion_golden.py): one simulator frame re-rendered under a
//! known chain of similarity warps, with ultralytics' own GMC(sparseOptFlow) estimates.

use std::path::PathBuf;
use std::time::Instant;

use vinept::perception::motion::{
    downscale, good_features_to_track, lucas_kanade, to_gray, FeatureParams, SparseOpticalFlow,
};

fn dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/motion")
}

fn golden() -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir().join("golden.json")).unwrap()).unwrap()
}

fn load(name: &str) -> image::RgbImage {
    image::open(dir().join(name)).unwrap().to_rgb8()
}

fn mat(v: &serde_json::Value) -> [[f64; 3]; 2] {
    let mut m = [[0.0; 3]; 2];
    for r in 0..2 {
        for c in 0..3 {
            m[r][c] = v[r][c].as_f64().unwrap();
        }
    }
    m
}

/// (translation distance px, rotation difference °, largest |Δ| of the 2×2 part).
fn diff(a: &[[f64; 3]; 2], b: &[[f64; 3]; 2]) -> (f64, f64, f64) {
    let dt = ((a[0][2] - b[0][2]).powi(2) + (a[1][2] - b[1][2]).powi(2)).sqrt();
    let rot = |m: &[[f64; 3]; 2]| m[1][0].atan2(m[0][0]).to_degrees();
    let da = (0..2)
        .flat_map(|r| (0..2).map(move |c| (a[r][c] - b[r][c]).abs()))
        .fold(0.0, f64::max);
    (dt, rot(a) - rot(b), da)
}

#[test]
fn warps_match_truth_and_opencv() {
    let g = golden();
    let pairs = g["pairs"].as_array().unwrap();
    let mut gmc = SparseOpticalFlow::new(2);
    let first = load(pairs[0]["prev"].as_str().unwrap());
    assert_eq!(gmc.apply(&first), [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]);
    for p in pairs {
        let ours = gmc.apply(&load(p["cur"].as_str().unwrap()));
        let (truth, cv) = (mat(&p["true"]), mat(&p["opencv"]));
        let (t_ours, r_ours, a_ours) = diff(&ours, &truth);
        let (t_cv, r_cv, a_cv) = diff(&ours, &cv);
        let (t_cvt, r_cvt, _) = diff(&cv, &truth);
        println!(
            "{}: ours−true |Δt| {t_ours:.4} px Δrot {r_ours:+.4}° |ΔA| {a_ours:.2e}; ours−opencv |Δt| {t_cv:.4} px Δrot {r_cv:+.4}° |ΔA| {a_cv:.2e}; opencv−true |Δt| {t_cvt:.4} px Δrot {r_cvt:+.4}°",
            p["cur"]
        );
        println!("  ours {ours:?}\n  cv   {cv:?}\n  true {truth:?}");
        // Measured (fixtures as committed): ours−truth |Δt| ≤ 0.06 px, |Δrot| ≤ 0.008°, |ΔA| ≤ 2.5e-4,
        // the same gap OpenCV has to the truth; ours−OpenCV |Δt| ≤ 4e-5 px, |ΔA| ≤ 4e-7.
        assert!(
            t_ours < 0.1 && r_ours.abs() < 0.02 && a_ours < 5e-4,
            "ours vs truth"
        );
        assert!(
            t_cv < 1e-3 && r_cv.abs() < 1e-3 && a_cv < 1e-5,
            "ours vs OpenCV"
        );
    }
}

#[test]
fn corners_and_tracks_match_opencv() {
    let g = golden();
    let to_pts = |v: &serde_json::Value| {
        v.as_array()
            .unwrap()
            .iter()
            .map(|p| [p[0].as_f64().unwrap() as f32, p[1].as_f64().unwrap() as f32])
            .collect::<Vec<_>>()
    };
    let cv_corners = to_pts(&g["first_pair_corners"]);
    let cv_tracked = to_pts(&g["first_pair_tracked"]);
    let cv_status: Vec<bool> = g["first_pair_status"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_i64().unwrap() == 1)
        .collect();
    let f0 = downscale(&to_gray(&load("frame0.png")), 2);
    let f1 = downscale(&to_gray(&load("frame1.png")), 2);
    let ours = good_features_to_track(&f0, &FeatureParams::default());
    assert_eq!(ours.len(), cv_corners.len());
    let shared = ours.iter().filter(|p| cv_corners.contains(p)).count();
    let same_order = ours
        .iter()
        .zip(&cv_corners)
        .take_while(|(a, b)| a == b)
        .count();
    println!(
        "corners: {} ours, {} OpenCV, {shared} shared, first {same_order} in identical order",
        ours.len(),
        cv_corners.len()
    );
    // Measured: all 224 identical, in the same order.
    assert!(shared as f64 >= 0.97 * cv_corners.len() as f64);

    // LK from OpenCV's own corners, so that only the tracker is compared.
    let (tracked, status) = lucas_kanade(&f0, &f1, &cv_corners, 3);
    let agree = status
        .iter()
        .zip(&cv_status)
        .filter(|(a, b)| a == b)
        .count();
    let mut d: Vec<f64> = (0..tracked.len())
        .filter(|&k| status[k] && cv_status[k])
        .map(|k| {
            (((tracked[k][0] - cv_tracked[k][0]).powi(2)
                + (tracked[k][1] - cv_tracked[k][1]).powi(2)) as f64)
                .sqrt()
        })
        .collect();
    d.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let (median, p95, max) = (d[d.len() / 2], d[d.len() * 95 / 100], d[d.len() - 1]);
    println!("LK: status agrees on {agree}/{}; |ours − OpenCV| median {median:.2e} p95 {p95:.2e} max {max:.2e} px (downscaled)", status.len());
    // Measured: status identical; median 2e-6, p95 1.4e-4, max 5e-3 px.
    assert!(agree as f64 >= 0.98 * status.len() as f64);
    assert!(median < 1e-3 && p95 < 0.01, "LK differs from OpenCV");
}

#[test]
fn apply_speed_on_640x480() {
    let big = image::imageops::resize(
        &load("frame0.png"),
        640,
        480,
        image::imageops::FilterType::Triangle,
    );
    let mut gmc = SparseOpticalFlow::new(2);
    gmc.apply(&big);
    let n = 3;
    let t = Instant::now();
    for _ in 0..n {
        gmc.apply(&big);
    }
    println!(
        "apply on 640x480: {:.1} ms per call ({} build)",
        t.elapsed().as_secs_f64() * 1e3 / n as f64,
        if cfg!(debug_assertions) {
            "debug"
        } else {
            "release"
        }
    );
}
