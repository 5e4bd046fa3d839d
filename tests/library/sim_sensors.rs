//! The simulator's sensor noise, measured from the MCAP it writes — read back through vinept's
//! reader like any recording — against the simulator's ground truth and the spec-sheet values
//! the campaign states (campaigns/README.md): RTK-GPS error σ, depth error against range at 1,
//! 2 and 4 m, the gyroscope bias random walk; and what a recording says against its truth
//! sidecar: the nominal calibration, factory intrinsics, late stamps and drivers' covariances
//! with the realistic errors, the exact truth with the ideal preset.

use std::ops::ControlFlow;

use nalgebra::{Isometry3, Translation3, Vector3};
use vinept::geo::Datum;
use vinept::io::stream::{sensor_events, SensorEvent, StreamOptions};
use vinept::io::{assign_roles, Campaign};
use vinept::sim::campaign::{CampaignSpec, Season};
use vinept::sim::errors::{ErrorSpec, Preset};
use vinept::sim::render::render;
use vinept::sim::trajectory::Traverse;
use vinept::sim::{simulate, SimOptions, World};

/// Simulates `spec` into a temporary MCAP and returns every decoded sensor event.
fn record(spec: &CampaignSpec) -> (tempfile::TempDir, Vec<SensorEvent>) {
    record_paired(spec, 20_000_000)
}

/// The same, pairing colour and depth within `tolerance` ns.
fn record_paired(spec: &CampaignSpec, tolerance: u64) -> (tempfile::TempDir, Vec<SensorEvent>) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("c.mcap");
    simulate(
        spec,
        SimOptions {
            recording: Some(path.clone()),
            ..Default::default()
        },
    )
    .unwrap();
    let mut campaign = Campaign::open(&path).unwrap();
    let roles = assign_roles(&campaign.topics(), &Default::default()).unwrap();
    let mut events = Vec::new();
    let options = StreamOptions {
        pair_tolerance_ns: tolerance,
        ..vinept::config::Config::default().input.stream()
    };
    sensor_events(&mut campaign, &roles, &options, |e| {
        events.push(e);
        ControlFlow::Continue(())
    })
    .unwrap();
    (dir, events)
}

/// σ of a sample, robustly: 1.4826 × the median absolute deviation from the median.
fn robust_sigma(mut x: Vec<f64>) -> f64 {
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let m = median(&mut x);
    let mut dev: Vec<f64> = x.iter().map(|v| (v - m).abs()).collect();
    1.4826 * median(&mut dev)
}

/// A long traverse (eleven inter-rows of 200 m, ≈ 50 min) with a token camera, for the IMU and GPS.
fn long_campaign() -> CampaignSpec {
    let mut spec = CampaignSpec {
        name: "long".into(),
        seed: 5,
        season: Season::February,
        errors: ErrorSpec::preset(Preset::Ideal),
        ..Default::default()
    };
    spec.vineyard.rows = 12;
    spec.vineyard.row_length = 200.0;
    spec.traverse.inter_rows = 11;
    spec.camera.width = 32;
    spec.camera.height = 24;
    spec.camera.fps = 0.01;
    spec
}

#[test]
fn rtk_fixes_and_the_gyroscope_bias_match_their_spec_sheets() {
    let spec = long_campaign();
    let (_dir, events) = record(&spec);
    let layout = spec.vineyard.generate(spec.seed);
    let traverse = Traverse::plan(&layout, &spec.traverse, &spec.errors.terrain, spec.seed);
    let datum = Datum(spec.vineyard.datum);
    let t0 = events
        .iter()
        .find_map(|e| {
            if let SensorEvent::Imu(s) = e {
                Some(s.stamp)
            } else {
                None
            }
        })
        .unwrap();
    let time = |stamp: u64| (stamp - t0) as f64 * 1e-9;

    // RTK-GPS: fixes reporting the fixed-solution σ (1 cm) against the true antenna position.
    let (mut east, mut north, mut up, mut floats, mut no_fix, mut total) =
        (vec![], vec![], vec![], 0, 0, 0);
    for e in &events {
        let SensorEvent::Gnss(fix) = e else { continue };
        total += 1;
        let Some(cov) = fix.covariance else {
            no_fix += 1;
            continue;
        };
        if cov[(0, 0)].sqrt() > 0.02 {
            floats += 1;
            continue;
        }
        let s = traverse.state(time(fix.stamp));
        let antenna = s.position + s.orientation * Vector3::from(spec.gnss.antenna);
        let measured = datum.to_enu(&vinept::geo::Geodetic {
            lat: fix.latitude,
            lon: fix.longitude,
            alt: fix.altitude,
        });
        let error = measured - antenna;
        east.push(error.x);
        north.push(error.y);
        up.push(error.z);
    }
    let std = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
    let (se, sn, su) = (std(&east), std(&north), std(&up));
    println!("GPS: {total} fixes, {} RTK fixed, {floats} float, {no_fix} without fix; σ east {se:.4} m, north {sn:.4} m, up {su:.4} m", east.len());
    assert!(east.len() > 10_000, "{} fixed of {total}", east.len());
    assert!(
        (se / spec.gnss.fixed_sigma_h - 1.0).abs() < 0.05
            && (sn / spec.gnss.fixed_sigma_h - 1.0).abs() < 0.05,
        "σ_h {se} {sn}"
    );
    assert!(
        (su / spec.gnss.fixed_sigma_v - 1.0).abs() < 0.05,
        "σ_v {su}"
    );
    // Float episodes and outages both happen over 50 minutes (6 and 4 per hour).
    assert!(floats > 0 && no_fix > 0, "{floats} float, {no_fix} no fix");

    // Gyroscope: error = reading − true body rate. Its 20 s means are the bias (white noise
    // averages down to 2e-5 rad/s); the bias wanders as a random walk, E[(b(t+τ) − b(t))²] =
    // σ_b² τ / T_b + 2 σ_mean², so a line fitted over lags of 20–400 s has the slope σ_b² / T_b.
    let mut errors: Vec<(f64, Vector3<f64>)> = Vec::new();
    for e in &events {
        if let SensorEvent::Imu(s) = e {
            let t = time(s.stamp);
            errors.push((t, s.angular_velocity - traverse.state(t).angular_velocity));
        }
    }
    let window = 20.0;
    let n_windows = (errors.last().unwrap().0 / window) as usize;
    let mut means = vec![(Vector3::zeros(), 0usize); n_windows];
    for (t, e) in &errors {
        let w = (t / window) as usize;
        if w < n_windows {
            means[w].0 += e;
            means[w].1 += 1;
        }
    }
    let bias: Vec<Vector3<f64>> = means.iter().map(|(s, n)| s / *n as f64).collect();
    let (mut sxx, mut sxy, mut sx, mut sy, mut n) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for lag in 1..=20 {
        let tau = lag as f64 * window;
        let d: Vec<f64> = bias
            .windows(lag + 1)
            .flat_map(|w| (0..3).map(move |k| (w[lag][k] - w[0][k]).powi(2)))
            .collect();
        let mean = d.iter().sum::<f64>() / d.len() as f64;
        (sxx, sxy, sx, sy, n) = (
            sxx + tau * tau,
            sxy + tau * mean,
            sx + tau,
            sy + mean,
            n + 1.0,
        );
    }
    let slope = (n * sxy - sx * sy) / (n * sxx - sx * sx);
    let spec_slope = spec.imu.gyro_bias_instability.powi(2) / spec.imu.bias_time;
    let measured_instability = (slope * spec.imu.bias_time).sqrt();
    println!(
        "gyroscope: {} samples, bias random walk reaches {:.2} °/h in {} s (spec {:.2} °/h)",
        errors.len(),
        measured_instability.to_degrees() * 3600.0,
        spec.imu.bias_time,
        spec.imu.gyro_bias_instability.to_degrees() * 3600.0
    );
    // One 50-minute realisation of a random walk: its slope is known to about ±30 %.
    assert!(
        (slope / spec_slope - 1.0).abs() < 0.4,
        "slope {slope:e} vs spec {spec_slope:e}"
    );
    // The white noise: successive differences of the error, σ_diff = √2 σ_sample.
    let diffs: Vec<f64> = errors.windows(2).map(|w| w[1].1.x - w[0].1.x).collect();
    let white = std(&diffs) / 2f64.sqrt();
    let spec_white = spec.imu.gyro_noise_density * spec.imu.rate_hz.sqrt();
    println!("gyroscope white noise σ {white:.3e} rad/s (spec {spec_white:.3e})");
    assert!((white / spec_white - 1.0).abs() < 0.03);
}

#[test]
fn depth_error_grows_with_the_square_of_range_and_more_in_sun() {
    for (season, k) in [(Season::February, 0.005), (Season::August, 0.0075)] {
        let mut spec = CampaignSpec {
            name: "depth".into(),
            seed: 3,
            season,
            duration: Some(2.0),
            errors: ErrorSpec::preset(Preset::Ideal),
            ..Default::default()
        };
        spec.camera.fps = 5.0;
        let (_dir, events) = record(&spec);
        let World {
            traverse, scene, ..
        } = World::new(&spec, &Default::default()).unwrap();
        let intrinsics = spec.camera.intrinsics();
        let t0 = events
            .iter()
            .find_map(|e| {
                if let SensorEvent::Imu(s) = e {
                    Some(s.stamp)
                } else {
                    None
                }
            })
            .unwrap();
        // Errors of the measured depth against the noise-free render of the same pose, by range.
        let bins = [1.0, 2.0, 4.0];
        let mut errors = vec![Vec::new(); bins.len()];
        let (mut far, mut far_zero, mut frames) = (0, 0, 0);
        for e in &events {
            let SensorEvent::Frame(f) = e else { continue };
            frames += 1;
            let state = traverse.state((f.depth.stamp - t0) as f64 * 1e-9);
            let camera =
                Isometry3::from_parts(Translation3::from(state.position), state.orientation)
                    * spec.camera.optical_mount();
            let truth = render(
                &scene,
                &camera,
                &vinept::sim::lens::Lens::new(&intrinsics),
                20.0,
            );
            for (i, (&measured, &z)) in f.depth.meters.iter().zip(&truth.depth).enumerate() {
                let (u, v) = (i % 640, i / 640);
                if u == 0 || v == 0 || u == 639 || v == 479 {
                    continue;
                }
                // Away from depth edges (where flying pixels are meant to be).
                let flat = [i - 1, i + 1, i - 640, i + 640]
                    .iter()
                    .all(|&j| (truth.depth[j] - z).abs() < 0.05);
                if z > 10.5 && z.is_finite() && flat {
                    far += 1;
                    far_zero += usize::from(measured.is_nan());
                }
                if !measured.is_finite() {
                    continue;
                }
                for (b, centre) in bins.iter().enumerate() {
                    if flat && (z as f64 - centre).abs() < 0.05 * centre {
                        errors[b].push((measured - z) as f64 / (z as f64).powi(2));
                    }
                }
            }
        }
        assert_eq!(frames, 11, "{season:?}: 2 s at 5 Hz");
        // The D435's 55° colour view sees the sky line only in a few hundred pixels here.
        assert!(
            far > 50 && far_zero == far,
            "{season:?}: beyond 10 m {far_zero} of {far} have no return"
        );
        for (b, centre) in bins.iter().enumerate() {
            let sigma = robust_sigma(errors[b].clone());
            println!(
                "{season:?}: depth σ/z² at {centre} m = {sigma:.5} m⁻¹ (spec {k}), from {} pixels",
                errors[b].len()
            );
            assert!(
                errors[b].len() > 2000,
                "{season:?} {centre} m: {} pixels",
                errors[b].len()
            );
            assert!(
                (sigma / k - 1.0).abs() < 0.08,
                "{season:?} at {centre} m: σ/z² {sigma} vs {k}"
            );
        }
    }
}

/// What a recording of `errors` says, and its sidecars.
struct Recorded {
    dir: tempfile::TempDir,
    events: Vec<SensorEvent>,
    /// The ground-truth instance images, in frame order.
    instances: Vec<vinept::io::sensors::InstanceImage>,
    truth: serde_json::Value,
    /// The truth trajectory: (seconds, base_link in the layout's ENU) at every camera frame.
    trajectory: Vec<(f64, Isometry3<f64>)>,
}

/// 12 s of February at 5 Hz through a 320 × 240 camera.
fn errors_campaign(errors: ErrorSpec) -> CampaignSpec {
    let mut spec = CampaignSpec {
        name: "errors".into(),
        seed: 11,
        season: Season::February,
        duration: Some(12.0),
        errors,
        ..Default::default()
    };
    spec.camera.width = 320;
    spec.camera.height = 240;
    spec.camera.fps = 5.0;
    spec
}

fn record_errors(spec: &CampaignSpec) -> Recorded {
    // At 5 Hz depth may lie 80 ms from its colour frame (0.4 of a period).
    let (dir, events) = record_paired(spec, 100_000_000);
    let path = dir.path().join("c.mcap");
    let mut campaign = Campaign::open(&path).unwrap();
    let topic = std::collections::BTreeSet::from(["/vinept/gt/instances".to_string()]);
    let mut instances = Vec::new();
    campaign
        .read(Some(&topic), |m| {
            let vinept::io::ros::Message::Image(image) = vinept::io::ros::MessageKind::Image
                .decode(m.data, vinept::io::ros::Dialect::Cdr)
                .unwrap()
            else {
                panic!("an image")
            };
            instances.push(
                vinept::io::sensors::instances_from_image(
                    &image,
                    &vinept::config::Config::default().input.stream().limits,
                )
                .unwrap(),
            );
            ControlFlow::Continue(())
        })
        .unwrap();
    instances.sort_by_key(|i| i.stamp);
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("c_truth.json")).unwrap())
            .unwrap();
    // The truth file has every IMU step, in the ENU frame of the first fix; the landmarks are in
    // the layout's. The camera frames fall on every (IMU rate / camera rate)-th step.
    let (datum, poses) = vinept::io::tum::read_tum(&dir.path().join("c_trajectory.tum")).unwrap();
    let (datum, layout) = (
        datum.unwrap(),
        Datum(serde_json::from_value(truth["datum"].clone()).unwrap()),
    );
    let to_layout = |p: &Vector3<f64>| layout.to_enu(&datum.to_geodetic(p));
    let origin = to_layout(&Vector3::zeros());
    let turn = nalgebra::UnitQuaternion::from_matrix(&nalgebra::Matrix3::from_columns(
        &[0, 1, 2].map(|i| (to_layout(&(100.0 * Vector3::ith(i, 1.0))) - origin) / 100.0),
    ));
    let per_frame = spec.imu.rate_hz / spec.camera.fps;
    assert_eq!(per_frame.fract(), 0.0, "camera frames on IMU steps");
    let trajectory = poses
        .iter()
        .step_by(per_frame as usize)
        .map(|p| {
            (
                p.time,
                Isometry3::from_parts(
                    Translation3::from(to_layout(&p.position)),
                    turn * p.rotation,
                ),
            )
        })
        .collect();
    Recorded {
        dir,
        events,
        instances,
        truth,
        trajectory,
    }
}

fn vec3(v: &serde_json::Value) -> Vector3<f64> {
    Vector3::new(
        v[0].as_f64().unwrap(),
        v[1].as_f64().unwrap(),
        v[2].as_f64().unwrap(),
    )
}

fn mount(v: &serde_json::Value) -> Isometry3<f64> {
    let r = vec3(&v["rpy"]);
    Isometry3::from_parts(
        Translation3::from(vec3(&v["translation"])),
        nalgebra::UnitQuaternion::from_euler_angles(r.x, r.y, r.z),
    )
}

fn lens(v: &serde_json::Value, width: u32, height: u32) -> vinept::io::sensors::CameraIntrinsics {
    let f = |k: &str| v[k].as_f64().unwrap();
    let distortion = v["distortion"]
        .as_array()
        .unwrap()
        .iter()
        .map(|d| d.as_f64().unwrap())
        .collect();
    vinept::io::sensors::CameraIntrinsics {
        width,
        height,
        fx: f("fx"),
        fy: f("fy"),
        cx: f("cx"),
        cy: f("cy"),
        distortion_model: "plumb_bob".into(),
        distortion,
        frame_id: String::new(),
    }
}

/// Where a point of the optical frame lands through a plumb-bob lens (worked from the model's
/// formula here, not the simulator's code): radial k1 only, as the sidecar's lenses have.
fn project(k: &vinept::io::sensors::CameraIntrinsics, p: &Vector3<f64>) -> (f64, f64) {
    let (x, y) = (p.x / p.z, p.y / p.z);
    let radial = 1.0 + k.distortion[0] * (x * x + y * y);
    (k.fx * x * radial + k.cx, k.fy * y * radial + k.cy)
}

/// Per frame the share of points on the visible poles' axes (0.4–1.4 m up) that land on that
/// pole's pixels of the ground-truth masks, projected with `mount` (base_link → the optical
/// frame) and `k`.
fn share_on_the_masks(
    r: &Recorded,
    mount: &Isometry3<f64>,
    k: &vinept::io::sensors::CameraIntrinsics,
) -> f64 {
    let (mut on, mut all) = (0, 0);
    for (inst, (_, base_link)) in r.instances.iter().zip(&r.trajectory) {
        let to_camera = (base_link * mount).inverse();
        for l in r.truth["landmarks"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|l| l["class"] == "pole")
        {
            let id = l["id"].as_u64().unwrap() as u16 + 1;
            if !inst.ids.contains(&id) {
                continue;
            }
            let (base, top) = (vec3(&l["base_enu"]), vec3(&l["top_enu"]));
            for step in 0..=10 {
                let h = 0.4 + 0.1 * step as f64;
                let p = to_camera
                    * nalgebra::Point3::from(base + (top - base) * (h / (top.z - base.z)));
                if p.z < 0.5 {
                    continue;
                }
                let (u, v) = project(k, &p.coords);
                let (u, v) = (u.round(), v.round());
                if u < 0.0 || v < 0.0 || u >= inst.width as f64 || v >= inst.height as f64 {
                    continue;
                }
                all += 1;
                on += usize::from(inst.ids[v as usize * inst.width as usize + u as usize] == id);
            }
        }
    }
    assert!(all > 200, "{all} pole points in view");
    on as f64 / all as f64
}

fn static_transform(events: &[SensorEvent], child: &str) -> Isometry3<f64> {
    events
        .iter()
        .find_map(|e| match e {
            SensorEvent::StaticTransforms(ts) => ts
                .iter()
                .find(|t| t.child == child)
                .map(|t| Isometry3::from_parts(Translation3::from(t.translation), t.rotation)),
            _ => None,
        })
        .unwrap()
}

#[test]
fn a_realistic_recording_says_the_nominal_calibration_and_its_sidecar_the_true_one() {
    let spec = {
        let mut errors = ErrorSpec::preset(Preset::Realistic);
        errors.timing.depth_offset_frames = 0.4;
        errors_campaign(errors)
    };
    let r = record_errors(&spec);
    let (c, e) = (&spec.camera, &spec.errors);
    // camera_link → the optical frame.
    let optical = static_transform(&r.events, vinept::sim::campaign::OPTICAL_FRAME);

    // /tf_static: the campaign file's mount, which the sidecar calls nominal; the true one is off
    // by a rotation and a shift of the configured size (σ per axis: within 4 σ √3).
    let published = static_transform(&r.events, "camera_link");
    assert!((published.translation.vector - Vector3::from(c.translation)).norm() < 1e-9);
    assert!(
        (mount(&r.truth["camera_mount_nominal"]).inverse() * published)
            .rotation
            .angle()
            < 1e-9
    );
    let truly = mount(&r.truth["camera_mount_true"]);
    let (angle, shift) = (
        (published.inverse() * truly).rotation.angle().to_degrees(),
        (truly.translation.vector - published.translation.vector).norm(),
    );
    println!(
        "camera mount: true one {angle:.2}° and {:.1} cm from /tf_static",
        shift * 100.0
    );
    assert!(
        angle > 0.05 && angle < 4.0 * 3f64.sqrt() * e.calibration.camera_rotation_deg,
        "{angle}°"
    );
    assert!(
        shift > 1e-4 && shift < 4.0 * 3f64.sqrt() * e.calibration.camera_translation_m,
        "{shift} m"
    );
    let antenna = (vec3(&r.truth["antenna_true"])
        - static_transform(&r.events, "gps_link").translation.vector)
        .norm();
    assert!(
        antenna > 1e-4 && antenna < 4.0 * 3f64.sqrt() * e.calibration.antenna_m,
        "lever arm off by {antenna} m"
    );
    let imu = vec3(&r.truth["imu_rotation_true"]).norm().to_degrees();
    assert!(
        static_transform(&r.events, "imu_link").rotation.angle() == 0.0
            && imu > 0.01
            && imu < 4.0 * 3f64.sqrt() * e.calibration.imu_rotation_deg,
        "IMU {imu}°"
    );

    // camera_info: the factory pinhole; the lens that rendered is another.
    let published_k = r
        .events
        .iter()
        .find_map(|e| {
            if let SensorEvent::Intrinsics(k) = e {
                Some(k.clone())
            } else {
                None
            }
        })
        .unwrap();
    let nominal = c.intrinsics();
    assert_eq!(
        (
            published_k.fx,
            published_k.fy,
            published_k.cx,
            published_k.cy
        ),
        (nominal.fx, nominal.fy, nominal.cx, nominal.cy)
    );
    assert!(published_k.distortion.iter().all(|&d| d == 0.0));
    let true_k = lens(&r.truth["intrinsics_true"], c.width, c.height);
    let focal = true_k.fx / nominal.fx - 1.0;
    println!(
        "lens: fx {:+.2} %, cx {:+.1} px, k1 {:+.3}",
        focal * 100.0,
        true_k.cx - nominal.cx,
        true_k.distortion[0]
    );
    assert!(
        focal != 0.0
            && focal.abs() < 4.0 * e.intrinsics.focal_share
            && (true_k.cx - nominal.cx).abs() < 4.0 * e.intrinsics.principal_point_px
    );
    assert!(true_k.distortion[0] != 0.0 && true_k.distortion[0].abs() < 4.0 * e.intrinsics.k1);
    // What rendered the masks is the truth: the poles' axes land on their pixels through the true
    // mount and lens, less often through the published ones.
    let (on_true, on_published) = (
        share_on_the_masks(&r, &(truly * optical), &true_k),
        share_on_the_masks(&r, &(published * optical), &published_k),
    );
    println!("pole axis points on their masks: {:.1} % through the true calibration, {:.1} % through the published", on_true * 100.0, on_published * 100.0);
    assert!(
        on_true > 0.9 && on_published < on_true - 0.05,
        "true {on_true}, published {on_published}"
    );

    // Stamps: colour late by the camera's latency and drift, depth taken apart from it, GNSS late
    // by the driver's latency; each within 5 σ of its jitter.
    let timing = &r.truth["timing"];
    let (latency, jitter, drift) = (
        timing["camera_latency_s"].as_f64().unwrap(),
        timing["camera_jitter_s"].as_f64().unwrap(),
        timing["camera_clock_drift_ppm"].as_f64().unwrap() * 1e-6,
    );
    let depth_offset = timing["depth_offset_s"].as_f64().unwrap();
    let t0 = r
        .events
        .iter()
        .find_map(|e| {
            if let SensorEvent::Imu(s) = e {
                Some(s.stamp)
            } else {
                None
            }
        })
        .unwrap();
    let frames: Vec<_> = r
        .events
        .iter()
        .filter_map(|e| {
            if let SensorEvent::Frame(f) = e {
                Some(f)
            } else {
                None
            }
        })
        .collect();
    assert_eq!(frames.len(), r.trajectory.len());
    let since = |stamp: u64| (stamp as i64 - t0 as i64) as f64 * 1e-9;
    let mut late = Vec::new();
    for (f, (t, _)) in frames.iter().zip(&r.trajectory) {
        let t = t - t0 as f64 * 1e-9;
        late.push(since(f.color.stamp) - t * (1.0 + drift) - latency);
        late.push(since(f.depth.stamp) - (t + depth_offset) * (1.0 + drift) - latency);
    }
    let worst = late.iter().fold(0.0f64, |m, d| m.max(d.abs()));
    println!(
        "camera stamps: latency {:.1} ms, jitter {:.1} ms, drift {:+.1} ppm, depth {:+.1} ms from colour; worst residual {:.1} ms",
        latency * 1e3,
        jitter * 1e3,
        drift * 1e6,
        depth_offset * 1e3,
        worst * 1e3
    );
    assert!(
        latency >= 0.015 && worst < 5.0 * jitter && depth_offset != 0.0,
        "worst {worst} s"
    );
    let gnss_latency = r.truth["timing"]["gnss_latency_s"].as_f64().unwrap();
    let gnss_jitter = r.truth["timing"]["gnss_jitter_s"].as_f64().unwrap();
    let fixes: Vec<_> = r
        .events
        .iter()
        .filter_map(|e| {
            if let SensorEvent::Gnss(f) = e {
                Some(f)
            } else {
                None
            }
        })
        .collect();
    for f in &fixes {
        // Epochs fall on the 5 Hz grid; the stamp is later by the latency.
        let after_epoch = since(f.stamp) % 0.2;
        assert!(
            (after_epoch - gnss_latency).abs() < 5.0 * gnss_jitter,
            "fix {} s late, latency {gnss_latency}",
            after_epoch
        );
    }

    // Covariances as nmea_navsat_driver reports them: (HDOP × 2 cm)², APPROXIMATED — not the
    // σ of the error, which holds the base station's datum offset and a slow wander too.
    let datum = Datum(spec.vineyard.datum);
    let offset = vec3(&r.truth["gnss_datum_offset_enu"]);
    let antenna_true = vec3(&r.truth["antenna_true"]);
    let wrong: Vec<(f64, f64)> = r.truth["gnss_wrong_fixes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| (w["start_s"].as_f64().unwrap(), w["end_s"].as_f64().unwrap()))
        .collect();
    let mut errors = Vec::new();
    for f in &fixes {
        let cov = f.covariance.unwrap();
        assert_eq!(
            f.covariance_type,
            vinept::io::sensors::CovarianceType::Approximated
        );
        let hdop = cov[(0, 0)].sqrt() / 0.02;
        if hdop > 10.0 {
            continue; // RTK float: HDOP × 4 m
        }
        assert!((0.5..1.3).contains(&hdop), "HDOP {hdop}");
        let epoch = since(f.stamp) - since(f.stamp) % 0.2;
        if wrong
            .iter()
            .any(|&(a, b)| epoch >= a - 1e-6 && epoch < b + 1e-6)
        {
            continue;
        }
        let (_, base_link) = r
            .trajectory
            .iter()
            .min_by(|a, b| {
                (a.0 - t0 as f64 * 1e-9 - epoch)
                    .abs()
                    .total_cmp(&(b.0 - t0 as f64 * 1e-9 - epoch).abs())
            })
            .unwrap();
        let measured = datum.to_enu(&vinept::geo::Geodetic {
            lat: f.latitude,
            lon: f.longitude,
            alt: f.altitude,
        });
        errors.push(measured - (base_link * nalgebra::Point3::from(antenna_true)).coords);
    }
    let mean = errors.iter().sum::<Vector3<f64>>() / errors.len() as f64;
    println!(
        "GNSS: {} fixed fixes, mean error {:.3?} m, datum offset {:.3?} m",
        errors.len(),
        mean.as_slice(),
        offset.as_slice()
    );
    assert!(
        errors.len() > 30 && offset.xy().norm() > 1e-3 && (mean - offset).xy().norm() < 0.08,
        "mean {mean}, offset {offset}"
    );

    // The survey is not the truth.
    let read = |name: &str| std::fs::read_to_string(r.dir.path().join(name)).unwrap();
    assert_ne!(read("c_gt.geojson"), read("c_gt_exact.geojson"));
}

#[test]
fn an_ideal_recording_says_the_exact_truth() {
    let spec = errors_campaign(ErrorSpec::preset(Preset::Ideal));
    let r = record_errors(&spec);
    let published = static_transform(&r.events, "camera_link");
    let truly = mount(&r.truth["camera_mount_true"]);
    assert!(
        (published.translation.vector - truly.translation.vector).norm() < 1e-12
            && (published.inverse() * truly).rotation.angle() < 1e-9
    );
    assert_eq!(
        vec3(&r.truth["antenna_true"]),
        static_transform(&r.events, "gps_link").translation.vector
    );
    let published_k = r
        .events
        .iter()
        .find_map(|e| {
            if let SensorEvent::Intrinsics(k) = e {
                Some(k.clone())
            } else {
                None
            }
        })
        .unwrap();
    let true_k = lens(
        &r.truth["intrinsics_true"],
        spec.camera.width,
        spec.camera.height,
    );
    assert_eq!(
        (
            published_k.fx,
            published_k.fy,
            published_k.cx,
            published_k.cy,
            &published_k.distortion
        ),
        (
            true_k.fx,
            true_k.fy,
            true_k.cx,
            true_k.cy,
            &true_k.distortion
        )
    );
    let optical = static_transform(&r.events, vinept::sim::campaign::OPTICAL_FRAME);
    let on = share_on_the_masks(&r, &(published * optical), &published_k);
    assert!(on > 0.9, "{on}");
    // Stamps are the capture times (the trajectory's, to its microsecond).
    let frames: Vec<_> = r
        .events
        .iter()
        .filter_map(|e| {
            if let SensorEvent::Frame(f) = e {
                Some(f)
            } else {
                None
            }
        })
        .collect();
    for (f, (t, _)) in frames.iter().zip(&r.trajectory) {
        assert!((f.color.stamp as f64 * 1e-9 - t).abs() < 1e-6 && f.depth.stamp == f.color.stamp);
    }
    // Fixes report the σ their noise has, DIAGONAL_KNOWN, about the true antenna.
    let datum = Datum(spec.vineyard.datum);
    let t0 = r.trajectory[0].0;
    let mut errors = Vec::new();
    for e in &r.events {
        let SensorEvent::Gnss(f) = e else { continue };
        let cov = f.covariance.unwrap();
        assert_eq!(
            f.covariance_type,
            vinept::io::sensors::CovarianceType::DiagonalKnown
        );
        if cov[(0, 0)].sqrt() != spec.gnss.fixed_sigma_h {
            continue;
        }
        let (_, base_link) = r
            .trajectory
            .iter()
            .min_by(|a, b| {
                (a.0 - f.stamp as f64 * 1e-9)
                    .abs()
                    .total_cmp(&(b.0 - f.stamp as f64 * 1e-9).abs())
            })
            .unwrap();
        assert!(
            r.trajectory
                .iter()
                .any(|(t, _)| (t - f.stamp as f64 * 1e-9).abs() < 1e-6),
            "a fix at {} s, on no frame",
            f.stamp as f64 * 1e-9 - t0
        );
        let measured = datum.to_enu(&vinept::geo::Geodetic {
            lat: f.latitude,
            lon: f.longitude,
            alt: f.altitude,
        });
        errors.push(
            (measured
                - (base_link * nalgebra::Point3::from(Vector3::from(spec.gnss.antenna))).coords)
                .xy(),
        );
    }
    let rms =
        (errors.iter().map(|e| e.norm_squared()).sum::<f64>() / (2 * errors.len()) as f64).sqrt();
    assert!(
        errors.len() > 50 && (rms / spec.gnss.fixed_sigma_h - 1.0).abs() < 0.25,
        "{} fixes, σ {rms}",
        errors.len()
    );
    let read = |name: &str| std::fs::read_to_string(r.dir.path().join(name)).unwrap();
    assert_eq!(read("c_gt.geojson"), read("c_gt_exact.geojson"));
}

#[test]
fn the_camera_sees_the_ground_the_rover_rides_on_a_hillside() {
    // An 8° (σ) cross-slope without relief, nothing else wrong: the accelerometer reads the roll
    // the slope gives, and the ground in the depth images lies level under the rover (a flat
    // rendered ground would tilt by that roll), sloping in ENU as the sidecar says.
    let mut errors = ErrorSpec::preset(Preset::Ideal);
    errors.terrain.cross_slope_deg = 8.0;
    let mut spec = errors_campaign(errors);
    spec.traverse.bump_height = 0.0;
    let r = record_errors(&spec);
    let s = &r.truth["ground_slope"];
    let slope = nalgebra::Vector2::new(s[0].as_f64().unwrap(), s[1].as_f64().unwrap());
    assert!(
        slope.norm() > 3f64.to_radians().tan(),
        "seed 11 draws a hillside: {slope}"
    );

    // Roll from gravity in the IMU's frame (aligned with base_link in the ideal preset).
    let t_at = |stamp: u64| stamp as f64 * 1e-9;
    let nearest = |t: f64| {
        r.trajectory
            .iter()
            .min_by(|a, b| (a.0 - t).abs().total_cmp(&(b.0 - t).abs()))
            .unwrap()
    };
    let mut roll_errors = Vec::new();
    for e in &r.events {
        let SensorEvent::Imu(sample) = e else {
            continue;
        };
        let (t, pose) = nearest(t_at(sample.stamp));
        if (t - t_at(sample.stamp)).abs() > 0.01 {
            continue;
        }
        let left = pose.rotation * Vector3::y();
        let expected = slope.dot(&left.xy().normalize()).atan();
        let a = sample.linear_acceleration;
        roll_errors.push(a.y.atan2(a.z) - expected);
    }
    let mean = roll_errors.iter().sum::<f64>() / roll_errors.len() as f64;
    assert!(
        roll_errors.len() > 50 && mean.abs() < 0.4f64.to_radians(),
        "{} samples, roll off by {}°",
        roll_errors.len(),
        mean.to_degrees()
    );

    // Ground pixels (no landmark, within 4 m, low) back-projected with the published calibration.
    let k = r
        .events
        .iter()
        .find_map(|e| {
            if let SensorEvent::Intrinsics(k) = e {
                Some(k.clone())
            } else {
                None
            }
        })
        .unwrap();
    let optical = static_transform(&r.events, "camera_link")
        * static_transform(&r.events, vinept::sim::campaign::OPTICAL_FRAME);
    let frames: Vec<_> = r
        .events
        .iter()
        .filter_map(|e| {
            if let SensorEvent::Frame(f) = e {
                Some(f)
            } else {
                None
            }
        })
        .collect();
    let (mut body_tilts, mut enu_errors) = (Vec::new(), Vec::new());
    for ((f, inst), (_, base_link)) in frames.iter().zip(&r.instances).zip(&r.trajectory) {
        let (mut in_body, mut in_enu) = (Vec::new(), Vec::new());
        for (i, &z) in f.depth.meters.iter().enumerate() {
            let (u, v) = ((i % k.width as usize) as f64, (i / k.width as usize) as f64);
            if !(z.is_finite() && z > 0.3 && z < 4.0) || inst.ids[i] != 0 {
                continue;
            }
            let z = z as f64;
            let p =
                optical * nalgebra::Point3::new((u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z);
            // base_link stands on the ground: grass reaches 5 cm, cordons and wires are far above.
            if p.z < 0.15 {
                in_body.push(p.coords);
                in_enu.push((base_link * p).coords);
            }
        }
        if in_body.len() < 500 {
            continue;
        }
        // Least-squares plane z = c + gx·x + gy·y.
        let gradient = |points: &[Vector3<f64>]| {
            let a = nalgebra::DMatrix::from_fn(points.len(), 3, |i, j| {
                [1.0, points[i].x, points[i].y][j]
            });
            let b = nalgebra::DVector::from_iterator(points.len(), points.iter().map(|p| p.z));
            let x = a.clone().svd(true, true).solve(&b, 1e-12).unwrap();
            nalgebra::Vector2::new(x[1], x[2])
        };
        body_tilts.push(gradient(&in_body).norm().atan());
        enu_errors.push((gradient(&in_enu) - slope).norm().atan());
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    assert!(
        body_tilts.len() > 30,
        "{} frames with ground in view",
        body_tilts.len()
    );
    let (tilt, off) = (
        median(body_tilts).to_degrees(),
        median(enu_errors).to_degrees(),
    );
    println!("ground slope {:.2}°: seen from the rover tilted {tilt:.2}°, in ENU {off:.2}° from the sidecar's", slope.norm().atan().to_degrees());
    assert!(tilt < 1.0 && off < 1.0, "tilt {tilt}°, ENU error {off}°");
}
