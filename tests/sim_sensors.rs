//! The simulator's sensor noise, measured from the MCAP it writes — read back through vinept's
//! reader like any recording — against the simulator's ground truth and the spec-sheet values
//! the campaign states (campaigns/README.md): RTK-GPS error σ, depth error against range at 1,
//! 2 and 4 m, the gyroscope bias random walk.

use std::ops::ControlFlow;

use nalgebra::{Isometry3, Translation3, Vector3};
use vinept::geo::Datum;
use vinept::io::stream::{sensor_events, SensorEvent};
use vinept::io::{assign_roles, Campaign};
use vinept::sim::campaign::{CampaignSpec, Season};
use vinept::sim::render::render;
use vinept::sim::scene::{Dressing, Scene};
use vinept::sim::trajectory::Traverse;
use vinept::sim::{simulate, SimOptions};

/// Simulates `spec` into a temporary MCAP and returns every decoded sensor event.
fn record(spec: &CampaignSpec) -> (tempfile::TempDir, Vec<SensorEvent>) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("c.mcap");
    simulate(spec, SimOptions { recording: Some(path.clone()), ..Default::default() }).unwrap();
    let mut campaign = Campaign::open(&path).unwrap();
    let roles = assign_roles(&campaign.topics(), &Default::default()).unwrap();
    let mut events = Vec::new();
    sensor_events(&mut campaign, &roles, 20_000_000, |e| {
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
    let mut spec = CampaignSpec { name: "long".into(), seed: 5, season: Season::February, ..Default::default() };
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
    let traverse = Traverse::plan(&layout, &spec.traverse, spec.seed);
    let datum = Datum(spec.vineyard.datum);
    let t0 = events.iter().find_map(|e| if let SensorEvent::Imu(s) = e { Some(s.stamp) } else { None }).unwrap();
    let time = |stamp: u64| (stamp - t0) as f64 * 1e-9;

    // RTK-GPS: fixes reporting the fixed-solution σ (1 cm) against the true antenna position.
    let (mut east, mut north, mut up, mut floats, mut no_fix, mut total) = (vec![], vec![], vec![], 0, 0, 0);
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
        let measured = datum.to_enu(&vinept::geo::Geodetic { lat: fix.latitude, lon: fix.longitude, alt: fix.altitude });
        let error = measured - antenna;
        east.push(error.x);
        north.push(error.y);
        up.push(error.z);
    }
    let std = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
    let (se, sn, su) = (std(&east), std(&north), std(&up));
    println!("GPS: {total} fixes, {} RTK fixed, {floats} float, {no_fix} without fix; σ east {se:.4} m, north {sn:.4} m, up {su:.4} m", east.len());
    assert!(east.len() > 10_000, "{} fixed of {total}", east.len());
    assert!((se / spec.gnss.fixed_sigma_h - 1.0).abs() < 0.05 && (sn / spec.gnss.fixed_sigma_h - 1.0).abs() < 0.05, "σ_h {se} {sn}");
    assert!((su / spec.gnss.fixed_sigma_v - 1.0).abs() < 0.05, "σ_v {su}");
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
        let d: Vec<f64> = bias.windows(lag + 1).flat_map(|w| (0..3).map(move |k| (w[lag][k] - w[0][k]).powi(2))).collect();
        let mean = d.iter().sum::<f64>() / d.len() as f64;
        (sxx, sxy, sx, sy, n) = (sxx + tau * tau, sxy + tau * mean, sx + tau, sy + mean, n + 1.0);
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
    assert!((slope / spec_slope - 1.0).abs() < 0.4, "slope {slope:e} vs spec {spec_slope:e}");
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
        let mut spec = CampaignSpec { name: "depth".into(), seed: 3, season, duration: Some(2.0), ..Default::default() };
        spec.camera.fps = 5.0;
        let (_dir, events) = record(&spec);
        let layout = spec.vineyard.generate(spec.seed);
        let traverse = Traverse::plan(&layout, &spec.traverse, spec.seed);
        let scene = Scene::new(&layout, Dressing::of(season), spec.seed);
        let intrinsics = spec.camera.intrinsics();
        let t0 = events.iter().find_map(|e| if let SensorEvent::Imu(s) = e { Some(s.stamp) } else { None }).unwrap();
        // Errors of the measured depth against the noise-free render of the same pose, by range.
        let bins = [1.0, 2.0, 4.0];
        let mut errors = vec![Vec::new(); bins.len()];
        let (mut far, mut far_zero, mut frames) = (0, 0, 0);
        for e in &events {
            let SensorEvent::Frame(f) = e else { continue };
            frames += 1;
            let state = traverse.state((f.depth.stamp - t0) as f64 * 1e-9);
            let camera = Isometry3::from_parts(Translation3::from(state.position), state.orientation) * spec.camera.optical_mount();
            let truth = render(&scene, &camera, &intrinsics, 20.0);
            for (i, (&measured, &z)) in f.depth.meters.iter().zip(&truth.depth).enumerate() {
                let (u, v) = (i % 640, i / 640);
                if u == 0 || v == 0 || u == 639 || v == 479 {
                    continue;
                }
                // Away from depth edges (where flying pixels are meant to be).
                let flat = [i - 1, i + 1, i - 640, i + 640].iter().all(|&j| (truth.depth[j] - z).abs() < 0.05);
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
        assert!(far > 1000 && far_zero == far, "{season:?}: beyond 10 m {far_zero} of {far} have no return");
        for (b, centre) in bins.iter().enumerate() {
            let sigma = robust_sigma(errors[b].clone());
            println!("{season:?}: depth σ/z² at {centre} m = {sigma:.5} m⁻¹ (spec {k}), from {} pixels", errors[b].len());
            assert!(errors[b].len() > 2000, "{season:?} {centre} m: {} pixels", errors[b].len());
            assert!((sigma / k - 1.0).abs() < 0.08, "{season:?} at {centre} m: σ/z² {sigma} vs {k}");
        }
    }
}
