//! Back-end speed on a whole traverse: `cargo bench --bench mapping`.
//!
//! The inputs are the simulator's sensors along the February traverse with synthetic
//! observations of every landmark in view at 10 Hz (`sim::synthetic`), so the back-end is timed
//! alone, at full campaign size, without rendering or a model. Prints the iSAM2 update times per
//! keyframe (median, p99, max), the refinement and marginal times, the back-end's real-time
//! factor and the process's peak RSS. `VINEPT_BENCH_SECONDS` shortens the traverse;
//! `VINEPT_BENCH_CONFIG` lays a configuration file over the defaults.

use std::time::Instant;

use nalgebra::{Isometry3, Vector3};
use vinept::config::Config;
use vinept::mapping::association::CameraModel;
use vinept::mapping::localization::SensorMounts;
use vinept::mapping::{map_traverse, TraverseInputs};
use vinept::sim::campaign::CampaignSpec;
use vinept::sim::synthetic::{synthetic_traverse, SyntheticOptions};

fn peak_rss_mb() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

fn main() {
    let spec = CampaignSpec::from_file(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/campaigns/february.toml"
    )))
    .expect("campaigns/february.toml");
    let duration = std::env::var("VINEPT_BENCH_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(f64::INFINITY);
    let started = Instant::now();
    let inputs = synthetic_traverse(
        &spec,
        &SyntheticOptions {
            duration,
            ..SyntheticOptions::default()
        },
    );
    let traverse_s = (inputs.imu.last().unwrap().stamp - inputs.imu[0].stamp) as f64 * 1e-9;
    println!(
        "inputs: {traverse_s:.1} s of traverse, {} IMU samples, {} fixes, {} observations of {} landmarks (made in {:.1} s)",
        inputs.imu.len(),
        inputs.gnss.len(),
        inputs.observations.len(),
        inputs.frames_seen.len(),
        started.elapsed().as_secs_f64()
    );
    let config = match std::env::var_os("VINEPT_BENCH_CONFIG") {
        Some(path) => Config::from_file(std::path::Path::new(&path)).expect("VINEPT_BENCH_CONFIG"),
        None => Config::default(),
    };
    let mounts = SensorMounts {
        imu: Isometry3::identity(),
        gnss_antenna: Vector3::from(spec.gnss.antenna),
    };
    let camera = CameraModel {
        mount: spec.camera.optical_mount(),
        intrinsics: spec.camera.intrinsics(),
    };
    let started = Instant::now();
    let result = map_traverse(
        &config,
        mounts,
        camera,
        TraverseInputs {
            imu: &inputs.imu,
            gnss: &inputs.gnss,
            magnetic: &inputs.magnetic,
            wheels: &[],
            observations: &inputs.observations,
        },
        |_, _| {},
    )
    .expect("the back-end runs");
    let wall = started.elapsed().as_secs_f64();
    let r = &result.report;
    let t = &r.timings;
    println!(
        "keyframes {}, landmark variables {}, map points {}",
        r.localization.keyframes, r.association.landmarks_created, r.map_points
    );
    println!(
        "iSAM2 update per keyframe: median {:.2} ms, p99 {:.2} ms, max {:.2} ms over {} updates ({:.2} s in all)",
        t.isam2_update_median * 1e3,
        t.isam2_update_p99 * 1e3,
        t.isam2_update_max * 1e3,
        t.isam2_updates,
        t.isam2_total
    );
    println!(
        "refinement (DBSCAN + Levenberg–Marquardt) {:.2} s, marginals {:.2} s",
        t.refinement, t.marginals
    );
    println!("back-end {wall:.2} s for {traverse_s:.1} s of traverse: {:.1}× real time; peak RSS {:.0} MB", traverse_s / wall, peak_rss_mb());
}
