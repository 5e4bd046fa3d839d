//! The mapping back-end against the simulator's truth, without rendering: the simulator's own
//! IMU/AHRS/magnetometer and RTK models drive the localisation over the first minute of the
//! February traverse, and the camera's observations are the true landmark reference points seen
//! through the camera model with depth-like noise, broken tracks and outliers (mask bleeding onto
//! the background). The map must put each landmark where the layout has it.

use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use vinept::config::Config;
use vinept::io::sensors::ImuSample;
use vinept::landmarks::{LandmarkClass, MapPoint};
use vinept::mapping::association::CameraModel;
use vinept::mapping::localization::{SensorMounts, StartOrientation, StartPose};
use vinept::mapping::prior_map::{Change, ChangeHint, PriorMap};
use vinept::mapping::{
    localize_traverse, map_traverse, Backend, LocalizationRun, MapResult, MappingError,
    TranslationEstimate, TraverseInputs,
};
use vinept::sim::campaign::{CameraSpec, CampaignSpec};
use vinept::sim::synthetic::{synthetic_traverse, SyntheticOptions, SyntheticTraverse};

fn february() -> CampaignSpec {
    CampaignSpec::from_file(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/campaigns/february.toml"
    )))
    .unwrap()
}

/// The back-end over the first minute of the February traverse; `outliers`: the share of
/// observations pushed 0.5–1.5 m back along the line of sight.
fn run(config: &Config, outliers: f64) -> (Result<MapResult, MappingError>, SyntheticTraverse) {
    run_with(
        config,
        &SyntheticOptions {
            outliers,
            ..SyntheticOptions::default()
        },
        |_| {},
    )
}

/// The back-end with observations made as `options` says, over the inputs `alter` leaves.
fn run_with(
    config: &Config,
    options: &SyntheticOptions,
    alter: impl Fn(&mut SyntheticTraverse),
) -> (Result<MapResult, MappingError>, SyntheticTraverse) {
    run_on(&february(), config, options, alter)
}

/// The same on the traverse of campaign `spec`.
fn run_on(
    spec: &CampaignSpec,
    config: &Config,
    options: &SyntheticOptions,
    alter: impl Fn(&mut SyntheticTraverse),
) -> (Result<MapResult, MappingError>, SyntheticTraverse) {
    run_told(spec, &spec.camera, config, options, alter)
}

/// The same, the mapper told the camera `nominal` while the observations came from `spec`'s.
fn run_told(
    spec: &CampaignSpec,
    nominal: &CameraSpec,
    config: &Config,
    options: &SyntheticOptions,
    alter: impl Fn(&mut SyntheticTraverse),
) -> (Result<MapResult, MappingError>, SyntheticTraverse) {
    let mut truth = synthetic_traverse(spec, options);
    alter(&mut truth);
    let mounts = SensorMounts {
        imu: Isometry3::identity(),
        gnss_antenna: Vector3::from(spec.gnss.antenna),
    };
    let camera = CameraModel {
        mount: nominal.optical_mount(),
        intrinsics: nominal.intrinsics(),
    };
    let inputs = TraverseInputs {
        imu: &truth.imu,
        gnss: &truth.gnss,
        magnetic: &truth.magnetic,
        wheels: &[],
        observations: &truth.observations,
    };
    (
        map_traverse(config, mounts, camera, inputs, |_, _| {}),
        truth,
    )
}

/// The mounts and camera of `spec`, as the simulator sets them up (the mapper told the truth).
fn as_set_up(spec: &CampaignSpec) -> (SensorMounts, CameraModel) {
    (
        SensorMounts {
            imu: Isometry3::identity(),
            gnss_antenna: Vector3::from(spec.gnss.antenna),
        },
        CameraModel {
            mount: spec.camera.optical_mount(),
            intrinsics: spec.camera.intrinsics(),
        },
    )
}

/// The configuration for the synthetic traverse's fixes, stamped at the epoch they measured, of
/// an antenna where the mapper is told: neither the GNSS time offset nor the lever arm is
/// estimated. Tests of other mechanisms use it, so that these variables' own wander along a
/// straight minute, where each is one with a shift of the trajectory (and with a camera
/// further forward, or late), does not blur what they measure
/// (`the_gnss_time_offset_follows_how_late_the_stamps_are` and
/// `the_gnss_lever_arm_follows_where_the_antenna_sits` test them).
fn gnss_as_told() -> Config {
    let mut config = Config::default();
    config.calibration.gnss_time_offset = false;
    config.calibration.gnss_lever_arm = false;
    config
}

/// Landmark ids observed in at least 5 frames.
fn seen(truth: &SyntheticTraverse) -> Vec<u64> {
    truth
        .frames_seen
        .iter()
        .filter(|&(_, &n)| n >= 5)
        .map(|(&id, _)| id)
        .collect()
}

/// Per seen landmark the horizontal distance to the nearest map point of its class, and the
/// number of map points within 0.5 m of it.
fn landmark_errors(
    map: &MapResult,
    truth: &SyntheticTraverse,
) -> Vec<(u64, LandmarkClass, f64, usize)> {
    let datum_shift = truth.layout.datum.to_enu(&map.datum.0);
    seen(truth)
        .iter()
        .map(|id| {
            let l = truth.layout.landmarks.iter().find(|l| l.id == *id).unwrap();
            let distances: Vec<f64> = map
                .landmarks
                .iter()
                .filter(|m| m.class == l.class)
                .map(|m| ((m.enu + datum_shift).xy() - l.base.xy()).norm())
                .collect();
            let nearest = distances.iter().copied().fold(f64::INFINITY, f64::min);
            (
                *id,
                l.class,
                nearest,
                distances.iter().filter(|&&d| d < 0.5).count(),
            )
        })
        .collect()
}

/// The mean of [`landmark_errors`]' distances.
fn mean_landmark_error(map: &MapResult, truth: &SyntheticTraverse) -> f64 {
    let e = landmark_errors(map, truth);
    e.iter().map(|e| e.2).sum::<f64>() / e.len() as f64
}

/// Map points farther than 0.5 m from every landmark of their class: false positives.
fn spurious(map: &MapResult, truth: &SyntheticTraverse) -> usize {
    let datum_shift = truth.layout.datum.to_enu(&map.datum.0);
    map.landmarks
        .iter()
        .filter(|m| {
            !truth.layout.landmarks.iter().any(|l| {
                l.class == m.class && ((m.enu + datum_shift).xy() - l.base.xy()).norm() < 0.5
            })
        })
        .count()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Keyframe positions (horizontal RMS, m) and headings (RMS, °) against the traverse.
fn trajectory_rms(map: &MapResult, truth: &SyntheticTraverse) -> (f64, f64) {
    let datum_shift = truth.layout.datum.to_enu(&map.datum.0);
    let (mut position2, mut heading2) = (0.0, 0.0);
    for k in &map.trajectory {
        let state = truth.traverse.state((k.stamp - truth.t0) as f64 * 1e-9);
        let e = (k.pose.translation.vector + datum_shift).xy() - state.position.xy();
        position2 += e.norm_squared();
        let yaw = |q: &UnitQuaternion<f64>| vinept::mapping::localization::yaw_of(q);
        let d = yaw(&k.pose.rotation) - yaw(&state.orientation);
        heading2 += ((d + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
            - std::f64::consts::PI)
            .powi(2);
    }
    let n = map.trajectory.len() as f64;
    ((position2 / n).sqrt(), (heading2 / n).sqrt().to_degrees())
}

/// The trajectory alone (no camera, no wheel odometry) over the first 40 s, from the IMU
/// samples and magnetometer readings `strip` leaves.
fn trajectory_only(strip: impl Fn(&mut SyntheticTraverse)) -> (MapResult, SyntheticTraverse) {
    trajectory_only_with(Config::default(), strip)
}

fn trajectory_only_with(
    config: Config,
    strip: impl Fn(&mut SyntheticTraverse),
) -> (MapResult, SyntheticTraverse) {
    trajectory_over(40.0, config, |truth| {
        truth.wheels.clear();
        strip(truth)
    })
}

/// A mount translation's estimate, each axis with its σ, in cm.
fn in_cm(t: &TranslationEstimate) -> String {
    format!(
        "x {:.2} ± {:.2} cm, y {:.2} ± {:.2} cm, z {:.2} ± {:.2} cm",
        t.x.estimate * 1e2,
        t.x.sigma * 1e2,
        t.y.estimate * 1e2,
        t.y.sigma * 1e2,
        t.z.estimate * 1e2,
        t.z.sigma * 1e2
    )
}

/// The same over the first `duration` seconds, with the wheel odometry `strip` leaves.
fn trajectory_over(
    duration: f64,
    config: Config,
    strip: impl Fn(&mut SyntheticTraverse),
) -> (MapResult, SyntheticTraverse) {
    trajectory_told(duration, config, Vector3::zeros(), strip)
}

/// The same, the mapper told an antenna `antenna_off` from where it truly sits.
fn trajectory_told(
    duration: f64,
    mut config: Config,
    antenna_off: Vector3<f64>,
    strip: impl Fn(&mut SyntheticTraverse),
) -> (MapResult, SyntheticTraverse) {
    let spec = february();
    let mut truth = synthetic_traverse(
        &spec,
        &SyntheticOptions {
            duration,
            ..SyntheticOptions::default()
        },
    );
    strip(&mut truth);
    config.factors.landmarks = false;
    let mounts = SensorMounts {
        imu: Isometry3::identity(),
        gnss_antenna: Vector3::from(spec.gnss.antenna) + antenna_off,
    };
    let camera = CameraModel {
        mount: spec.camera.optical_mount(),
        intrinsics: spec.camera.intrinsics(),
    };
    let inputs = TraverseInputs {
        imu: &truth.imu,
        gnss: &truth.gnss,
        magnetic: &truth.magnetic,
        wheels: &truth.wheels,
        observations: &[],
    };
    (
        map_traverse(&config, mounts, camera, inputs, |_, _| {}).unwrap(),
        truth,
    )
}

#[test]
fn fixes_between_keyframes_reach_the_graph_through_the_preintegrated_motion() {
    // The receiver gives 5 Hz and keyframes come at a fix at least 0.5 s after the last: about
    // half the valid fixes fall between them.
    let (with, truth) = trajectory_only(|_| {});
    let mut config = Config::default();
    config.factors.gnss_between_keyframes = false;
    let (without, _) = trajectory_only_with(config, |_| {});
    let l = &with.report.localization;
    let valid = truth.gnss.len() as u64 - l.gnss_no_fix;
    eprintln!("{valid} valid fixes: {} at keyframes, {} between, {} placed through the preintegration; without: {}", l.gnss_used, l.gnss_between_keyframes, l.gnss_preintegrated, without.report.localization.gnss_preintegrated);
    assert!(l.gnss_between_keyframes * 5 > valid * 2, "{l:?}");
    assert_eq!(
        l.gnss_preintegrated, l.gnss_between_keyframes,
        "none of the clean fixes is gated out"
    );
    assert_eq!(without.report.localization.gnss_preintegrated, 0);
    assert_eq!(
        without.report.localization.gnss_between_keyframes,
        l.gnss_between_keyframes
    );
    let (rms_with, _) = trajectory_rms(&with, &truth);
    let (rms_without, _) = trajectory_rms(&without, &truth);
    eprintln!("horizontal RMS: {rms_with:.4} m with the fixes between keyframes, {rms_without:.4} m without");
    // Twice the fixes would average white fix noise down by up to √2; the IMU, the attitude and
    // the heading hold much of the trajectory already (7.9 against 8.5 mm measured).
    assert!(rms_with < rms_without * 0.97, "{rms_with} vs {rms_without}");
}

#[test]
fn a_drivers_covariance_can_be_overridden_by_the_configuration() {
    // A driver that writes σ 3 m into every RTK fix (a wrong covariance, not a bad fix).
    let pessimistic = |truth: &mut SyntheticTraverse| {
        for f in &mut truth.gnss {
            f.covariance = Some(nalgebra::Matrix3::identity() * 9.0);
        }
    };
    let (as_written, truth) = trajectory_only(pessimistic);
    let mut config = Config::default();
    config.localization.gps_covariance_source = vinept::config::NoiseSource::Config;
    let (by_status, _) = trajectory_only_with(config, pessimistic);
    let (a, b) = (
        &as_written.report.localization,
        &by_status.report.localization,
    );
    let valid = truth.gnss.len() as u64 - b.gnss_no_fix - b.gnss_invalid;
    assert_eq!(
        (a.gnss_sigma_by_status, a.gnss_without_covariance),
        (0, 0),
        "{a:?}"
    );
    assert_eq!(
        (b.gnss_sigma_by_status, b.gnss_without_covariance),
        (valid, 0),
        "{b:?}"
    );
    let (rms_as_written, _) = trajectory_rms(&as_written, &truth);
    let (rms_by_status, _) = trajectory_rms(&by_status, &truth);
    eprintln!("horizontal RMS: {rms_as_written:.4} m with the driver's 3 m, {rms_by_status:.4} m with σ by status");
    assert!(
        rms_by_status < rms_as_written / 2.0,
        "{rms_by_status} vs {rms_as_written}"
    );
}

fn without_orientation(truth: &mut SyntheticTraverse) {
    for s in &mut truth.imu {
        (s.orientation, s.orientation_covariance) = (None, None);
    }
}

#[test]
fn a_raw_imu_starts_from_gravity_and_the_course_of_the_fixes() {
    // No AHRS orientation and no magnetometer: roll and pitch from gravity, the heading from the
    // fixes once the rover (starting at rest) has driven a metre, no attitude or heading factor.
    let (map, truth) = trajectory_only_with(gnss_as_told(), |t| {
        without_orientation(t);
        t.magnetic.clear();
    });
    let l = &map.report.localization;
    let (position_rms, heading_rms) = trajectory_rms(&map, &truth);
    let started = (map.trajectory[0].stamp - truth.t0) as f64 * 1e-9;
    eprintln!("started at {started:.1} s after {} fixes; {} keyframes: position RMS {position_rms:.4} m, heading RMS {heading_rms:.2}°", l.gnss_before_start, l.keyframes);
    assert_eq!(l.start, Some(StartOrientation::GravityCourse));
    let moved =
        truth.traverse.state(started).position.xy() - truth.traverse.state(0.0).position.xy();
    assert!(
        moved.norm() >= 1.0 && started < 5.0,
        "started at {started} s, {} m from the start",
        moved.norm()
    );
    assert_eq!(
        (l.attitude_skipped, l.heading_skipped),
        (l.keyframes, l.keyframes)
    );
    assert!(
        position_rms < 0.03 && heading_rms < 2.0,
        "{position_rms} m, {heading_rms}°"
    );
}

#[test]
fn an_orientation_serves_only_its_own_instant() {
    // The AHRS orientation of the first sample only (a driver that sent one): it starts the graph
    // and is never reused as an attitude or heading factor.
    let (map, truth) = trajectory_only(|t| {
        let first = t.imu[0].orientation;
        without_orientation(t);
        t.imu[0].orientation = first;
    });
    let l = &map.report.localization;
    let (position_rms, heading_rms) = trajectory_rms(&map, &truth);
    eprintln!("{} keyframes, attitude skipped at {}, heading at {}: position RMS {position_rms:.4} m, heading RMS {heading_rms:.2}°", l.keyframes, l.attitude_skipped, l.heading_skipped);
    assert_eq!(l.start, Some(StartOrientation::Ahrs));
    assert_eq!(
        (l.attitude_skipped, l.heading_skipped),
        (l.keyframes - 1, l.keyframes - 1)
    );
    assert!(
        position_rms < 0.03 && heading_rms < 2.0,
        "{position_rms} m, {heading_rms}°"
    );
}

#[test]
fn a_raw_imu_with_a_magnetometer_takes_its_heading_at_the_start() {
    let (map, truth) = trajectory_only(without_orientation);
    let l = &map.report.localization;
    let (position_rms, heading_rms) = trajectory_rms(&map, &truth);
    eprintln!(
        "started after {} fixes: position RMS {position_rms:.4} m, heading RMS {heading_rms:.2}°",
        l.gnss_before_start
    );
    assert_eq!(l.start, Some(StartOrientation::GravityMagnetometer));
    assert!(
        l.gnss_before_start <= 1,
        "no wait for a course: {}",
        l.gnss_before_start
    );
    assert!(
        position_rms < 0.03 && heading_rms < 2.0,
        "{position_rms} m, {heading_rms}°"
    );
}

#[test]
fn the_map_and_trajectory_match_the_simulators_truth() {
    let (map, truth) = run(&Config::default(), 0.1);
    let map = map.unwrap();
    let (position_rms, heading_rms) = trajectory_rms(&map, &truth);
    let errors = landmark_errors(&map, &truth);
    let med = median(errors.iter().map(|e| e.2).collect());
    let worst = errors.iter().map(|e| e.2).fold(0.0, f64::max);
    let duplicated = errors.iter().filter(|e| e.3 > 1).count();
    let missed = errors.iter().filter(|e| e.2 > 0.5).count();
    let r = &map.report;
    eprintln!(
        "{} keyframes: position RMS {position_rms:.4} m, heading RMS {heading_rms:.3}°; {} seen landmarks, {} map points: median error {med:.3} m, worst {worst:.3} m, {duplicated} duplicated, {missed} missed; {} rejected by MAD of {}, {} merges, {} clusters",
        map.trajectory.len(),
        errors.len(),
        map.landmarks.len(),
        r.association.observations_rejected_mad,
        r.association.observations,
        r.association.commits_merged,
        r.refinement.clusters
    );
    // RTK fixed is 1 cm per fix; the AHRS heading 0.8° RMS. The heading measured 0.122° with
    // calibration.travel_direction off and 0.203° on (2026-12-22): this campaign's IMU sits
    // exactly on the wheels' axis, and the misalignment's freedom costs what the turns of 75 s
    // cannot pin down.
    assert!(position_rms < 0.015, "trajectory RMS {position_rms} m");
    assert!(heading_rms < 0.25, "heading RMS {heading_rms}°");
    assert!(errors.len() > 20, "only {} landmarks seen", errors.len());
    assert!(med < 0.03, "median landmark error {med} m");
    assert!(worst < 0.2, "worst landmark error {worst} m");
    assert_eq!(missed, 0);
    assert_eq!(duplicated, 0, "{errors:?}");
    assert_eq!(spurious(&map, &truth), 0);
    // Broken tracks came back: the merge joined them.
    assert!(r.association.commits_merged > 0);
    assert!(r.association.observations_rejected_mad > 0);
}

#[test]
fn isam2s_running_estimate_is_at_the_optimum_levenberg_marquardt_finds() {
    // The trajectory alone, so that the graph the refinement re-optimises is iSAM2's own.
    let error_ratio = |config: &Config| {
        let (map, _) = run(config, 0.0);
        let r = map.unwrap().report.refinement;
        (r.error_before, r.error_after)
    };
    let mut config = gnss_as_told();
    config.factors.landmarks = false;
    let (isam2, lm) = error_ratio(&config);
    // A bias never relinearised (0.1 m/s² is five times its prior σ) leaves iSAM2 far off.
    config.isam2.bias_threshold = [0.1; 6];
    let (stale, stale_lm) = error_ratio(&config);
    eprintln!("graph error at iSAM2's estimate {isam2:.1}, after LM {lm:.1}; bias threshold 0.1: {stale:.1} and {stale_lm:.1}");
    assert!(isam2 < 1.05 * lm, "iSAM2 {isam2} against LM {lm}");
    // 11 305 against 177 measured (177.0 against 176.8 with the default thresholds).
    assert!(
        stale > 2.0 * stale_lm,
        "the old thresholds were not far off: {stale} against {stale_lm}"
    );
}

#[test]
fn without_deferred_commitment_outliers_move_the_landmarks() {
    let mut config = Config::default();
    let (full, truth) = run(&config, 0.2);
    config.association.deferred_commitment = false;
    let (immediate, _) = run(&config, 0.2);
    let (full, immediate) = (full.unwrap(), immediate.unwrap());
    let full_median = median(landmark_errors(&full, &truth).iter().map(|e| e.2).collect());
    let immediate_median = median(
        landmark_errors(&immediate, &truth)
            .iter()
            .map(|e| e.2)
            .collect(),
    );
    let (full_spurious, immediate_spurious) =
        (spurious(&full, &truth), spurious(&immediate, &truth));
    eprintln!(
        "with 20 % outliers: deferred + MAD median error {full_median:.3} m, {full_spurious} spurious of {} map points; every observation at once {immediate_median:.3} m, {immediate_spurious} spurious of {}",
        full.landmarks.len(),
        immediate.landmarks.len()
    );
    assert!(
        immediate_median > full_median,
        "MAD rejection did not help: {immediate_median} vs {full_median}"
    );
    assert!(
        immediate_spurious > full_spurious + 5,
        "outliers made no false landmarks without MAD: {immediate_spurious}"
    );
}

#[test]
fn a_campaign_without_a_gnss_fix_is_a_clear_error() {
    let spec = february();
    let truth = synthetic_traverse(
        &spec,
        &SyntheticOptions {
            duration: 2.0,
            ..SyntheticOptions::default()
        },
    );
    let mounts = SensorMounts {
        imu: Isometry3::identity(),
        gnss_antenna: Vector3::zeros(),
    };
    let mut backend = Backend::new(
        &Config::default(),
        mounts,
        CameraModel {
            mount: spec.camera.optical_mount(),
            intrinsics: spec.camera.intrinsics(),
        },
        None,
    );
    for sample in &truth.imu {
        backend.imu(sample).unwrap();
    }
    let e = backend.finish().unwrap_err().to_string();
    assert!(e.contains("no valid GNSS fix"), "{e}");
}

#[test]
fn gnss_outages_imu_gaps_and_time_jumps_are_bridged_and_reported() {
    let spec = february();
    let mut truth = synthetic_traverse(
        &spec,
        &SyntheticOptions {
            duration: 40.0,
            ..SyntheticOptions::default()
        },
    );
    let at = |s: f64| truth.t0 + (s * 1e9) as u64;
    // No fix from 15 s to 25 s; no IMU sample from 30.0 s to 30.3 s; one sample repeated and one
    // from the past (a clock step) at 32 s.
    let (outage, gap) = ((at(15.0), at(25.0)), (at(30.0), at(30.3)));
    truth
        .gnss
        .retain(|f| f.stamp < outage.0 || f.stamp >= outage.1);
    truth.imu.retain(|s| s.stamp < gap.0 || s.stamp >= gap.1);
    let i = truth.imu.iter().position(|s| s.stamp >= at(32.0)).unwrap();
    let (repeat, past) = (
        truth.imu[i].clone(),
        ImuSample {
            stamp: at(31.0),
            ..truth.imu[i + 1].clone()
        },
    );
    truth.imu.insert(i + 1, repeat);
    truth.imu.insert(i + 3, past);
    let (mounts, camera) = as_set_up(&spec);
    // The inputs are merged by stamp, so the sample from the past is fed where its stamp puts it:
    // feed the IMU by hand, in file order, to see the jump.
    let config = Config::default();
    let mut backend = Backend::new(&config, mounts, camera, None);
    let (mut f, mut o) = (0, 0);
    for s in &truth.imu {
        while f < truth.gnss.len() && truth.gnss[f].stamp <= s.stamp {
            backend.gnss(&truth.gnss[f]).unwrap();
            f += 1;
        }
        while o < truth.observations.len() && truth.observations[o].stamp <= s.stamp {
            let stamp = truth.observations[o].stamp;
            let n = truth.observations[o..]
                .iter()
                .take_while(|x| x.stamp == stamp)
                .count();
            backend.frame(stamp, &truth.observations[o..o + n]).unwrap();
            o += n;
        }
        backend.imu(s).unwrap();
    }
    let map = backend.finish().unwrap();
    let l = &map.report.localization;
    eprintln!(
        "IMU: {} out of order, {} gaps (longest {:.2} s); {} keyframes, {} without GNSS, longest GNSS gap {:.1} s",
        l.imu_out_of_order, l.imu_gaps, l.longest_imu_gap_s, l.keyframes, l.keyframes_without_gnss, l.longest_gnss_gap_s
    );
    assert_eq!(l.imu_out_of_order, 2, "the repeated and the earlier sample");
    assert_eq!(l.imu_gaps, 1);
    assert!(
        (l.longest_imu_gap_s - 0.31).abs() < 0.011,
        "{}",
        l.longest_imu_gap_s
    );
    assert!(
        l.keyframes_without_gnss >= 10,
        "the 10 s outage is bridged by IMU keyframes: {}",
        l.keyframes_without_gnss
    );
    assert!(
        (l.longest_gnss_gap_s - 10.0).abs() < 0.5,
        "{}",
        l.longest_gnss_gap_s
    );
    // Through the outage the IMU (with the heading and non-holonomic factors) keeps the error
    // to decimetres.
    let datum_shift = truth.layout.datum.to_enu(&map.datum.0);
    let worst = map
        .trajectory
        .iter()
        .map(|k| {
            ((k.pose.translation.vector + datum_shift).xy()
                - truth
                    .traverse
                    .state((k.stamp - truth.t0) as f64 * 1e-9)
                    .position
                    .xy())
            .norm()
        })
        .fold(0.0, f64::max);
    eprintln!("worst keyframe error {worst:.3} m");
    assert!(worst < 0.2, "worst keyframe error {worst} m");
}

/// The worst horizontal keyframe error between `from` and `to` s of the traverse.
fn worst_error_between(map: &MapResult, truth: &SyntheticTraverse, from: f64, to: f64) -> f64 {
    let datum_shift = truth.layout.datum.to_enu(&map.datum.0);
    map.trajectory
        .iter()
        .filter(|k| (from..to).contains(&((k.stamp - truth.t0) as f64 * 1e-9)))
        .map(|k| {
            ((k.pose.translation.vector + datum_shift).xy()
                - truth
                    .traverse
                    .state((k.stamp - truth.t0) as f64 * 1e-9)
                    .position
                    .xy())
            .norm()
        })
        .fold(0.0, f64::max)
}

#[test]
fn an_rtk_float_episode_is_down_weighted_as_one_correlated_error() {
    let spec = february();
    let mut truth = synthetic_traverse(
        &spec,
        &SyntheticOptions {
            duration: 40.0,
            ..SyntheticOptions::default()
        },
    );
    // From 15 s to 30 s the receiver is in RTK float: every fix is off by the same 0.54 m
    // (0.45 east, −0.30 north) and says σ 0.25 m, as the simulator's and real receivers' floats do.
    let (from, to) = (truth.t0 + 15_000_000_000, truth.t0 + 30_000_000_000);
    let datum = truth.layout.datum;
    let mut floated = 0;
    for f in truth
        .gnss
        .iter_mut()
        .filter(|f| (from..to).contains(&f.stamp) && f.covariance.is_some())
    {
        floated += 1;
        let enu = datum.to_enu(&vinept::geo::Geodetic {
            lat: f.latitude,
            lon: f.longitude,
            alt: f.altitude,
        }) + Vector3::new(0.45, -0.30, 0.0);
        let g = datum.to_geodetic(&enu);
        (f.latitude, f.longitude) = (g.lat, g.lon);
        f.covariance = Some(nalgebra::Matrix3::from_diagonal(&Vector3::new(
            0.0625, 0.0625, 0.14,
        )));
    }
    let (mounts, camera) = as_set_up(&spec);
    let map_with = |config: &Config| {
        let inputs = TraverseInputs {
            imu: &truth.imu,
            gnss: &truth.gnss,
            magnetic: &truth.magnetic,
            wheels: &[],
            observations: &truth.observations,
        };
        map_traverse(config, mounts.clone(), camera.clone(), inputs, |_, _| {}).unwrap()
    };
    let down_weighted = map_with(&gnss_as_told());
    // A correlation time shorter than the fixes' interval: each float fix counts as independent.
    let mut config = gnss_as_told();
    config.localization.gps_correlation_time = 1e-3;
    let independent = map_with(&config);
    let (a, b) = (
        worst_error_between(&down_weighted, &truth, 15.0, 30.0),
        worst_error_between(&independent, &truth, 15.0, 30.0),
    );
    eprintln!("worst keyframe error in the float episode: {a:.3} m down-weighted, {b:.3} m counted as independent fixes; {} fixes down-weighted", down_weighted.report.localization.gnss_correlated);
    // Counted as independent, the episode's fixes outweigh the landmarks and the IMU and pull the path
    // toward the offset (12.1 cm measured); down-weighted, the path stays at RTK-fixed quality
    // (3.3 cm measured; 2.8 and 8.0 cm with the fixes between keyframes left out).
    assert!(
        b > 0.06,
        "independent float fixes pull the trajectory toward the 0.54 m offset: {b}"
    );
    assert!(
        a < 0.035 && a < b / 2.0,
        "down-weighted, the IMU and landmarks hold it: {a} (independent: {b})"
    );
    assert_eq!(
        down_weighted.report.localization.gnss_correlated, floated,
        "every fix of the episode"
    );
    // The same σ from a receiver without corrections (a plain fix) is the driver's own σ of
    // that fix, used as it is up to localization.gps_code_sigma (0.5 m); above, it is a code
    // solution, whose error persists like a float's, and is down-weighted too.
    let plain: Vec<_> = truth
        .gnss
        .iter()
        .map(|f| vinept::io::sensors::GnssFix {
            status: vinept::io::sensors::FixStatus::Fix,
            ..f.clone()
        })
        .collect();
    let inputs = TraverseInputs {
        imu: &truth.imu,
        gnss: &plain,
        magnetic: &truth.magnetic,
        wheels: &[],
        observations: &truth.observations,
    };
    let face_value = map_traverse(
        &Config::default(),
        mounts.clone(),
        camera.clone(),
        inputs,
        |_, _| {},
    )
    .unwrap();
    // The episode's fixes say 0.25 m and are used as they are; those that come without a
    // covariance take gps_sigma_by_status's 2 m of a plain fix, and are code solutions.
    let code = plain
        .iter()
        .filter(|f| {
            f.covariance
                .is_none_or(|c| c[(0, 0)].max(c[(1, 1)]) > 0.5 * 0.5)
        })
        .count() as u64;
    assert!(code > 0, "{code}");
    assert_eq!(face_value.report.localization.gnss_correlated, code);
}

/// Rows of one of GTSAM's KITTI example files (a header line, then numbers).
fn kitti_rows(name: &str) -> Vec<Vec<f64>> {
    let data = vinept::environment::cache_dir()
        .expect("a cache folder")
        .join("build/gtsam-4.1.1/gtsam/examples/Data");
    let text = std::fs::read_to_string(data.join(name)).unwrap_or_else(|e| {
        panic!(
            "{}: {e} (scripts/setup unpacks GTSAM's source with KITTI's data)",
            data.join(name).display()
        )
    });
    text.lines()
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            l.split(|c: char| c == ',' || c.is_whitespace())
                .filter(|v| !v.is_empty())
                .map(|v| v.parse().unwrap())
                .collect()
        })
        .collect()
}

/// KITTI's stamps (s) as vinept's (ns), after an epoch of 2011.
fn kitti_ns(t: f64) -> u64 {
    ((t + 1_317_000_000.0) * 1e9).round() as u64
}

/// KITTI's real IMU (≈100 Hz, raw: no orientation) and GPS (1 Hz, local ENU) as GTSAM's
/// IMUKittiExampleGPS reads them; the messages carry the metadata's noise as each sample's
/// variance (density² × rate) and each fix σ² = 0.07 m², as scripts/kitti_to_mcap.py writes.
/// The first `seconds` of the drive, mapped with `config` (trajectory only); with the
/// metadata's line and the GPS rows, and the ENU datum of the GPS file.
fn map_kitti(
    config: &Config,
    seconds: f64,
) -> (MapResult, Vec<f64>, Vec<Vec<f64>>, vinept::geo::Datum) {
    let meta = &kitti_rows("KittiEquivBiasedImu_metadata.txt")[0];
    let imu_rows = kitti_rows("KittiEquivBiasedImu.txt");
    let gps_rows = kitti_rows("KittiGps_converted.txt");
    let rate = (imu_rows.len() - 1) as f64 / imu_rows[1..].iter().map(|r| r[1]).sum::<f64>();
    let (accel_var, gyro_var) = (meta[6] * meta[6] * rate, meta[7] * meta[7] * rate);
    let imu: Vec<ImuSample> = imu_rows
        .iter()
        .filter(|r| r[0] - imu_rows[0][0] < seconds)
        .map(|r| ImuSample {
            stamp: kitti_ns(r[0]),
            orientation: None,
            orientation_covariance: None,
            angular_velocity: Vector3::new(r[5], r[6], r[7]),
            angular_velocity_covariance: Some(nalgebra::Matrix3::identity() * gyro_var),
            linear_acceleration: Vector3::new(r[2], r[3], r[4]),
            linear_acceleration_covariance: Some(nalgebra::Matrix3::identity() * accel_var),
            frame_id: "imu_link".into(),
        })
        .collect();
    let kitti = vinept::geo::Datum(vinept::geo::Geodetic {
        lat: 49.011,
        lon: 8.4237,
        alt: 115.0,
    });
    let gnss: Vec<_> = gps_rows
        .iter()
        .filter(|r| r[0] - imu_rows[0][0] < seconds)
        .map(|r| {
            let g = kitti.to_geodetic(&Vector3::new(r[1], r[2], r[3]));
            vinept::io::sensors::GnssFix {
                stamp: kitti_ns(r[0]),
                status: vinept::io::sensors::FixStatus::Fix,
                latitude: g.lat,
                longitude: g.lon,
                altitude: g.alt,
                covariance: Some(nalgebra::Matrix3::identity() * 0.07),
                covariance_type: vinept::io::sensors::CovarianceType::DiagonalKnown,
                frame_id: "gps_link".into(),
            }
        })
        .collect();
    let spec = february();
    let camera = CameraModel {
        mount: spec.camera.optical_mount(),
        intrinsics: spec.camera.intrinsics(),
    };
    let mounts = SensorMounts {
        imu: Isometry3::identity(),
        gnss_antenna: Vector3::zeros(),
    };
    let inputs = TraverseInputs {
        imu: &imu,
        gnss: &gnss,
        magnetic: &[],
        wheels: &[],
        observations: &[],
    };
    let map = map_traverse(config, mounts, camera, inputs, |_, _| {}).unwrap();
    (map, meta.clone(), gps_rows, kitti)
}

#[test]
fn kittis_real_car_imu_and_gps_are_fused_with_the_default_configuration() {
    let (map, meta, gps_rows, kitti) = map_kitti(&Config::default(), f64::INFINITY);
    let ns = kitti_ns;
    let report = &map.report.localization;
    assert_eq!(report.start, Some(StartOrientation::GravityCourse));
    let noise = report.imu_noise.as_ref().unwrap();
    assert!(
        (noise.accelerometer_noise_density / meta[6] - 1.0).abs() < 0.01
            && (noise.gyroscope_noise_density / meta[7] - 1.0).abs() < 0.01,
        "{noise:?} from the messages, metadata {} and {}",
        meta[6],
        meta[7]
    );
    assert_eq!(
        (report.gnss_correlated, report.gnss_rejected),
        (0, 0),
        "plain fixes at face value, none inconsistent"
    );
    // Against the GPS at the keyframes that fall on a fix, as GTSAM's example is scored (it
    // reaches 0.17 m and 2.4° with every fix; issue 20's targets are 0.20 m and 2.5°).
    let shift = kitti.to_enu(&map.datum.0);
    let (mut squared, mut heading_squared, mut n, mut n_heading) = (0.0, 0.0, 0, 0);
    for (i, r) in gps_rows.iter().enumerate() {
        let Some(k) = map
            .trajectory
            .iter()
            .find(|k| k.stamp.abs_diff(ns(r[0])) < 1_000_000)
        else {
            continue;
        };
        squared += ((k.pose.translation.vector + shift).xy() - Vector3::new(r[1], r[2], r[3]).xy())
            .norm_squared();
        n += 1;
        // The GPS course from the neighbouring fixes, where the car drives above 2 m/s.
        if let (Some(a), Some(b)) = (i.checked_sub(1).map(|j| &gps_rows[j]), gps_rows.get(i + 1)) {
            let (dt, dx, dy) = (b[0] - a[0], b[1] - a[1], b[2] - a[2]);
            if dt < 2.5 && dx.hypot(dy) / dt > 2.0 {
                let (_, _, yaw) = k.pose.rotation.euler_angles();
                let e = (yaw - dy.atan2(dx) + std::f64::consts::PI)
                    .rem_euclid(std::f64::consts::TAU)
                    - std::f64::consts::PI;
                heading_squared += e * e;
                n_heading += 1;
            }
        }
    }
    let (rmse, heading) = (
        (squared / n as f64).sqrt(),
        (heading_squared / n_heading as f64).sqrt().to_degrees(),
    );
    let offset = map
        .report
        .calibration
        .gnss_time_offset
        .expect("estimated by default");
    eprintln!("KITTI: {n} keyframes at fixes, horizontal RMSE {rmse:.3} m; heading RMSE {heading:.2}° over {n_heading}; GNSS time offset {:.1} ± {:.1} ms", offset.estimate * 1e3, offset.sigma * 1e3);
    assert!(
        n > 450 && n_heading > 400,
        "{n} keyframes on fixes, {n_heading} with a course"
    );
    // Measured 0.205 m and 1.59° (2026-12-17), 0.223 m and 1.59° with the GNSS time offset
    // estimated (2026-12-21): within 10 % of the first, and the heading target.
    assert!(rmse < 0.225, "horizontal RMSE {rmse} m");
    assert!(heading < 2.5, "heading RMSE {heading}°");
}

#[test]
fn kittis_imu_taken_at_its_data_sheet_noise_leaves_out_good_fixes_and_says_why() {
    // The messages' densities alone, nothing for what the real IMU does beyond them: its
    // prediction is too sure, so the gate leaves out fixes the default keeps (all of them, above),
    // and runs of them end by taking the fix, which the warning lays on the IMU's noise.
    let mut config = Config::default();
    config.imu.accelerometer_unmodelled_density = 0.0;
    config.imu.gyroscope_unmodelled_density = 0.0;
    let (map, ..) = map_kitti(&config, 300.0);
    let report = &map.report.localization;
    assert!(
        report.gnss_rejected > 0 && report.gnss_gate_resets > 0,
        "{} fixes left out, {} runs ended by taking the fix",
        report.gnss_rejected,
        report.gnss_gate_resets
    );
    let warnings = report.warnings(&config);
    assert!(
        warnings
            .iter()
            .any(|w| w.contains("the IMU is noisier than its model, [imu] *_unmodelled_density")),
        "{warnings:#?}"
    );
}

#[test]
fn the_gnss_time_offset_follows_how_late_the_stamps_are() {
    // The first row of February and the headland turn into the next, its fixes stamped on time
    // and by a driver that stamps on receipt, 70 ms after the epoch measured. What the
    // trajectory alone does not tell apart from an along-track shift (this realisation's own
    // error) is in both estimates; their difference is the lateness.
    const DURATION: f64 = 180.0;
    let run = |late_ns: u64, estimate: bool| {
        let mut config = Config::default();
        config.calibration.gnss_time_offset = estimate;
        trajectory_over(DURATION, config, |truth| {
            for f in &mut truth.gnss {
                f.stamp += late_ns;
            }
        })
    };
    let (on_time, _) = run(0, true);
    let (late, truth) = run(70_000_000, true);
    let (late_unestimated, _) = run(70_000_000, false);
    let (a, b) = (
        on_time
            .report
            .calibration
            .gnss_time_offset
            .expect("estimated"),
        late.report.calibration.gnss_time_offset.expect("estimated"),
    );
    eprintln!(
        "GNSS time offset: {:.1} ± {:.1} ms on time, {:.1} ± {:.1} ms 70 ms late",
        a.estimate * 1e3,
        a.sigma * 1e3,
        b.estimate * 1e3,
        b.sigma * 1e3
    );
    assert!(a.observed() && b.observed(), "{a:?} {b:?}");
    assert!(
        ((b.estimate - a.estimate) - 0.070).abs() < 0.005,
        "{a:?} {b:?}"
    );
    assert!(late_unestimated
        .report
        .calibration
        .gnss_time_offset
        .is_none());
    let (rms_estimated, _) = trajectory_rms(&late, &truth);
    let (rms_unestimated, _) = trajectory_rms(&late_unestimated, &truth);
    eprintln!(
        "70 ms late, horizontal RMS: {rms_estimated:.4} m with the offset estimated, {rms_unestimated:.4} m without"
    );
    // 70 ms at 0.8 m/s is 56 mm along the track.
    assert!(
        rms_estimated < rms_unestimated * 0.75,
        "{rms_estimated} vs {rms_unestimated}"
    );
}

#[test]
fn the_gnss_lever_arm_follows_where_the_antenna_sits() {
    // The first row of February and the headland turn into the next, the mapper told an antenna
    // 4 cm ahead of and 4 cm left of where it truly sits on its mast (twice the prior's σ).
    // Along the row the offset is one with a shift of the trajectory; the turn swings it round.
    const DURATION: f64 = 180.0;
    let told = Vector3::new(0.04, 0.04, 0.0);
    let run = |estimate: bool| {
        let mut config = gnss_as_told();
        config.calibration.gnss_lever_arm = estimate;
        trajectory_told(DURATION, config, told, |_| {})
    };
    let (estimated, truth) = run(true);
    let (unestimated, _) = run(false);
    let t = estimated
        .report
        .calibration
        .gnss_lever_arm
        .expect("estimated");
    eprintln!("GNSS antenna off {} (told +4, +4, 0)", in_cm(&t));
    assert!(unestimated.report.calibration.gnss_lever_arm.is_none());
    let (rms_estimated, _) = trajectory_rms(&estimated, &truth);
    let (rms_unestimated, _) = trajectory_rms(&unestimated, &truth);
    eprintln!(
        "told the antenna 5.7 cm off, horizontal RMS: {rms_estimated:.4} m with the lever arm estimated, {rms_unestimated:.4} m without"
    );
    // One turn in three minutes, with fixes of 1-2 cm wandering over minutes: the data's σ is
    // about the prior's, so the estimate goes more than half way to the truth.
    for (axis, e) in [("x", &t.x), ("y", &t.y)] {
        assert!(e.sigma < 0.75 * e.prior.sigma, "{axis}: {e:?}");
        assert!((e.estimate + 0.04).abs() < 0.02, "{axis}: {e:?}");
    }
    assert!(
        rms_estimated < rms_unestimated * 0.75,
        "{rms_estimated} vs {rms_unestimated}"
    );
}

#[test]
fn the_direction_of_travel_follows_how_the_imu_is_mounted() {
    // February's first rows and headland turns, with no side-slip: once with the IMU as
    // /tf_static has it, once turned 1° clockwise (yaw) and 0.5° nose down (pitch, about y)
    // on its bracket. The graph's base_link is the IMU's frame, in which the wheels' axis
    // then points Mᵀ x ≈ (1, -δz, δy): the rover travels 1° to the left of it and 0.5° above.
    // What the realisation's own errors make of the first run is in both; the difference is
    // the bracket's.
    const DURATION: f64 = 400.0;
    let turned = UnitQuaternion::from_scaled_axis(Vector3::new(
        0.0,
        0.5f64.to_radians(),
        -1f64.to_radians(),
    ));
    let run = |mount: UnitQuaternion<f64>, estimate: bool| {
        let mut config = Config::default();
        config.calibration.travel_direction = estimate;
        trajectory_over(DURATION, config, |truth| {
            // The IMU alone, as on KITTI's car (with the wheels the difference measured 0.69°
            // against 0.78° without: their distance shifts what the turns show of the heading).
            truth.wheels.clear();
            // The IMU's frame in the world is base_link's times the mount.
            for s in &mut truth.imu {
                s.linear_acceleration = mount.inverse() * s.linear_acceleration;
                s.angular_velocity = mount.inverse() * s.angular_velocity;
                s.orientation = s.orientation.map(|q| q * mount);
            }
        })
    };
    let (as_mounted, _) = run(UnitQuaternion::identity(), true);
    let (misaligned, truth) = run(turned, true);
    let (misaligned_unestimated, _) = run(turned, false);
    let (a, b) = (
        as_mounted
            .report
            .calibration
            .travel_direction
            .expect("estimated"),
        misaligned
            .report
            .calibration
            .travel_direction
            .expect("estimated"),
    );
    let deg = |e: &vinept::mapping::CalibrationEstimate| {
        format!(
            "{:.3} ± {:.3}°",
            e.estimate.to_degrees(),
            e.sigma.to_degrees()
        )
    };
    eprintln!(
        "travel as mounted: left {}, up {}; turned: left {}, up {}",
        deg(&a.left),
        deg(&a.up),
        deg(&b.left),
        deg(&b.up)
    );
    assert!(b.left.observed() && b.up.observed(), "{b:?}");
    assert!(b.side_slip.is_none(), "side-slip is off by default");
    let left = (b.left.estimate - a.left.estimate).to_degrees();
    let up = (b.up.estimate - a.up.estimate).to_degrees();
    // Measured 0.78° and 0.49°: the pitch is seen in every fix's height, the yaw only where the
    // rover's accelerations show its heading apart from its course (the turns).
    assert!((left - 1.0).abs() < 0.3, "left {left}°");
    assert!((up - 0.5).abs() < 0.1, "up {up}°");
    let (rms_estimated, _) = trajectory_rms(&misaligned, &truth);
    let (rms_unestimated, _) = trajectory_rms(&misaligned_unestimated, &truth);
    eprintln!(
        "IMU turned, horizontal RMS: {rms_estimated:.4} m estimated, {rms_unestimated:.4} m not"
    );
}

#[test]
fn the_camera_time_offset_follows_how_late_the_frames_are() {
    // February's three inter-rows, shortened to 30 m: the camera looks to the right and the
    // rover turns left, then right, so the vine line between the second and third inter-rows is
    // seen from both sides, driven in opposite directions, where a late camera shifts its
    // landmarks one way and then the other. The GNSS stamps are on time and their offset is not
    // estimated, to isolate the camera's.
    let mut spec = february();
    spec.vineyard.row_length = 30.0;
    let options = SyntheticOptions {
        duration: f64::INFINITY,
        ..SyntheticOptions::default()
    };
    let run = |late_ns: u64, estimate: bool| {
        let mut config = gnss_as_told();
        config.calibration.camera_time_offset = estimate;
        let (map, truth) = run_on(&spec, &config, &options, |truth| {
            for o in &mut truth.observations {
                o.stamp += late_ns;
            }
        });
        (map.unwrap(), truth)
    };
    let (on_time, _) = run(0, true);
    let (late, truth) = run(40_000_000, true);
    let (late_unestimated, _) = run(40_000_000, false);
    let offset = |m: &MapResult| m.report.calibration.camera_time_offset.expect("estimated");
    let (a, b) = (offset(&on_time), offset(&late));
    eprintln!(
        "camera time offset: {:.1} ± {:.1} ms on time, {:.1} ± {:.1} ms 40 ms late",
        a.estimate * 1e3,
        a.sigma * 1e3,
        b.estimate * 1e3,
        b.sigma * 1e3
    );
    assert!(a.observed() && b.observed(), "{a:?} {b:?}");
    assert!(a.estimate.abs() < 0.005, "{a:?}");
    assert!((b.estimate - 0.040).abs() < 0.005, "{b:?}");
    assert!(late_unestimated
        .report
        .calibration
        .camera_time_offset
        .is_none());
    let (estimated, unestimated, reference) = (
        mean_landmark_error(&late, &truth),
        mean_landmark_error(&late_unestimated, &truth),
        mean_landmark_error(&on_time, &truth),
    );
    eprintln!(
        "mean landmark error: {reference:.4} m on time, 40 ms late {estimated:.4} m with the offset estimated, {unestimated:.4} m without"
    );
    // 40 ms at 0.8 m/s is 32 mm along the track.
    assert!(
        estimated < unestimated - 0.005,
        "{estimated} vs {unestimated}"
    );
    assert!(estimated < reference + 0.003, "{estimated} vs {reference}");
}

#[test]
fn a_drifting_camera_clock_is_estimated_with_the_offset_at_the_first_frame() {
    // The time offset's three inter-rows, the camera's stamps 10 ms late at its first frame
    // with observations and a clock that gains 200 ppm (a badly synchronised camera): over the
    // traverse the lateness grows by 2e-4 × its length (162 s: 32 ms). With the drift
    // estimated, the offset is the one at the first frame; without it, the best constant lies
    // in between.
    let mut spec = february();
    spec.vineyard.row_length = 30.0;
    let options = SyntheticOptions {
        duration: f64::INFINITY,
        ..SyntheticOptions::default()
    };
    let (late, drift) = (0.010, 2e-4);
    let run = |estimate_drift: bool| {
        let mut config = gnss_as_told();
        config.calibration.camera_clock_drift = estimate_drift;
        // Three short inter-rows and two turns tell the drift to ±50 ppm, no better than the
        // default prior: a prior of a clock that could be far off lets the data speak.
        config.calibration.camera_clock_drift_sigma = 1000.0;
        let (map, truth) = run_on(&spec, &config, &options, |truth| {
            let first = truth.observations.iter().map(|o| o.stamp).min().unwrap();
            for o in &mut truth.observations {
                let elapsed = (o.stamp - first) as f64 * 1e-9;
                o.stamp += ((late + drift * elapsed) * 1e9).round() as u64;
            }
        });
        (map.unwrap(), truth)
    };
    let (with_drift, truth) = run(true);
    let (without, _) = run(false);
    let c = &with_drift.report.calibration;
    let (offset, estimated) = (
        c.camera_time_offset.expect("estimated"),
        c.camera_clock_drift.expect("estimated"),
    );
    let constant = without.report.calibration.camera_time_offset.unwrap();
    eprintln!(
        "camera time offset {:.1} ± {:.1} ms, drift {:.0} ± {:.0} ppm; without the drift {:.1} ± {:.1} ms",
        offset.estimate * 1e3,
        offset.sigma * 1e3,
        estimated.estimate * 1e6,
        estimated.sigma * 1e6,
        constant.estimate * 1e3,
        constant.sigma * 1e3
    );
    assert!(without.report.calibration.camera_clock_drift.is_none());
    assert!(estimated.observed(), "{estimated:?}");
    assert!((estimated.estimate - drift).abs() < 5e-5, "{estimated:?}");
    assert!((offset.estimate - late).abs() < 0.005, "{offset:?}");
    assert!(constant.estimate > late + 0.005, "{constant:?}");
    let (e_with, e_without) = (
        mean_landmark_error(&with_drift, &truth),
        mean_landmark_error(&without, &truth),
    );
    eprintln!("mean landmark error {e_with:.4} m with the drift, {e_without:.4} m without");
    assert!(e_with < e_without, "{e_with} vs {e_without}");
}

#[test]
fn the_camera_mount_and_depth_scale_follow_how_the_camera_is_set_up() {
    // The three inter-rows of the camera time offset's test, cut to 20 m, the camera truly turned
    // 1° to the left and 0.5° down from what the mapper is told, and its depth 2 % long; its stamps on
    // time. A turned camera shifts the landmarks along the row by the yaw times their range, the
    // opposite way from the row's other side; a long depth pushes them away from each camera
    // track. The estimates must find both, and the map must lose what they did to it.
    let mut spec = february();
    spec.vineyard.row_length = 20.0;
    let nominal = spec.camera.clone();
    let (yaw, pitch, scale) = (1f64.to_radians(), 0.5f64.to_radians(), 1.02);
    let mut turned = spec.clone();
    // camera_link's roll, pitch, yaw (base_link's x, y, z); this camera looks ahead and to the
    // right, so its own pitch is not base_link's: turn it about base_link's axes.
    let truth_rotation = UnitQuaternion::from_euler_angles(0.0, pitch, yaw);
    let [r, p, y] = nominal.rpy;
    let (r, p, y) = (truth_rotation * UnitQuaternion::from_euler_angles(r, p, y)).euler_angles();
    turned.camera.rpy = [r, p, y];
    let options = SyntheticOptions {
        duration: f64::INFINITY,
        ..SyntheticOptions::default()
    };
    let run = |spec: &CampaignSpec, depth: f64, estimate: bool| {
        let mut config = gnss_as_told();
        config.calibration.camera_rotation = estimate;
        config.calibration.depth_scale = estimate;
        let (map, truth) = run_told(spec, &nominal, &config, &options, |truth| {
            for o in &mut truth.observations {
                o.reference.base *= depth;
                o.reference.centroid *= depth;
            }
        });
        (map.unwrap(), truth)
    };
    let (exact, _) = run(&spec, 1.0, true);
    let (set_up, truth) = run(&turned, scale, true);
    let (unestimated, _) = run(&turned, scale, false);
    let calibration = |m: &MapResult| {
        let c = &m.report.calibration;
        (
            c.camera_rotation.expect("estimated"),
            c.depth_scale.expect("estimated"),
        )
    };
    let cases = [
        ("exact", &exact, (0.0, 0.0, 1.0)),
        ("turned", &set_up, (pitch, yaw, scale)),
    ];
    for (name, m, _) in cases {
        let (rotation, depth) = calibration(m);
        eprintln!(
            "{name} camera: roll {:.3} ± {:.3}°, pitch {:.3} ± {:.3}°, yaw {:.3} ± {:.3}°, depth scale {:.4} ± {:.4}",
            rotation.roll.estimate.to_degrees(),
            rotation.roll.sigma.to_degrees(),
            rotation.pitch.estimate.to_degrees(),
            rotation.pitch.sigma.to_degrees(),
            rotation.yaw.estimate.to_degrees(),
            rotation.yaw.sigma.to_degrees(),
            depth.estimate,
            depth.sigma
        );
    }
    for (name, m, want) in cases {
        let (rotation, depth) = calibration(m);
        assert!(rotation.yaw.observed() && depth.observed(), "{name}");
        // Measured: yaw within 0.04° (σ 0.17°) of the truth in both cases, pitch within 0.03°,
        // the scale within 0.001.
        assert!(
            (rotation.yaw.estimate - want.1).abs() < 0.3f64.to_radians(),
            "{name}: {rotation:?}"
        );
        assert!(
            (rotation.pitch.estimate - want.0).abs() < 0.2f64.to_radians(),
            "{name}: {rotation:?}"
        );
        assert!((depth.estimate - want.2).abs() < 0.003, "{name}: {depth:?}");
    }
    assert!(unestimated.report.calibration.camera_rotation.is_none());
    let (estimated, without, reference) = (
        mean_landmark_error(&set_up, &truth),
        mean_landmark_error(&unestimated, &truth),
        mean_landmark_error(&exact, &truth),
    );
    eprintln!(
        "mean landmark error: {reference:.4} m with the camera as told, turned and scaled {estimated:.4} m with its calibration estimated, {without:.4} m without"
    );
    // 1° at 2 m is 35 mm along the row, 2 % of 2 m is 40 mm across it.
    assert!(estimated < without - 0.01, "{estimated} vs {without}");
    assert!(estimated < reference + 0.005, "{estimated} vs {reference}");
}

#[test]
fn the_camera_translation_follows_where_the_camera_sits() {
    // The three inter-rows of the camera mount's test, cut to 20 m, the camera truly 3 cm further
    // forward and 2 cm further right than the mapper is told. Forward, it shifts the landmarks
    // along the row, the opposite way from the row's other side; to the right, towards the row
    // it looks at, and away from the other side's.
    let mut spec = february();
    spec.vineyard.row_length = 20.0;
    let nominal = spec.camera.clone();
    let offset = Vector3::new(0.03, -0.02, 0.0);
    let mut shifted = spec.clone();
    for (t, d) in shifted.camera.translation.iter_mut().zip(offset.iter()) {
        *t += d;
    }
    let options = SyntheticOptions {
        duration: f64::INFINITY,
        ..SyntheticOptions::default()
    };
    let run = |spec: &CampaignSpec, estimate: bool| {
        let mut config = gnss_as_told();
        config.calibration.camera_translation = estimate;
        let (map, truth) = run_told(spec, &nominal, &config, &options, |_| {});
        (map.unwrap(), truth)
    };
    let (exact, _) = run(&spec, true);
    let (set_up, truth) = run(&shifted, true);
    let (unestimated, _) = run(&shifted, false);
    let translation = |m: &MapResult| m.report.calibration.camera_translation.expect("estimated");
    let (a, b) = (translation(&exact), translation(&set_up));
    for (name, t) in [("as told", &a), ("shifted", &b)] {
        eprintln!("camera {name}: {}", in_cm(t));
    }
    // Measured: x 0.41 and 3.08 cm (σ 0.3), y 0.02 and -1.82 cm (σ 0.5); z, which only the
    // landmarks' heights see, stays at its prior.
    for (name, t, want) in [("as told", &a, Vector3::zeros()), ("shifted", &b, offset)] {
        assert!(t.x.observed() && t.y.observed(), "{name}: {t:?}");
        assert!((t.x.estimate - want.x).abs() < 0.006, "{name}: {t:?}");
        assert!((t.y.estimate - want.y).abs() < 0.006, "{name}: {t:?}");
    }
    assert!(unestimated.report.calibration.camera_translation.is_none());
    let (estimated, without, reference) = (
        mean_landmark_error(&set_up, &truth),
        mean_landmark_error(&unestimated, &truth),
        mean_landmark_error(&exact, &truth),
    );
    eprintln!(
        "mean landmark error: {reference:.4} m as told, shifted {estimated:.4} m with the translation estimated, {without:.4} m without"
    );
    // Measured 0.0131, 0.0123 and 0.0192 m.
    assert!(estimated < without - 0.004, "{estimated} vs {without}");
    assert!(estimated < reference + 0.003, "{estimated} vs {reference}");
}

#[test]
fn wheel_odometry_carries_the_trajectory_through_a_gnss_gap() {
    // February's first rows with 30 s of GNSS removed, once with the base controller's wheel
    // odometry (the campaign's realistic wheel errors: a scale drawn off by a few per cent, a
    // slip wandering by 2 %) and once without. Through the gap the IMU alone drifts with its
    // velocity error; the wheels hold the distance, at the scale the fixes before the gap
    // calibrated.
    const DURATION: f64 = 200.0;
    const GAP: (f64, f64) = (120.0, 150.0);
    let gap = |truth: &mut SyntheticTraverse| {
        let t0 = truth.t0;
        let at = |t: f64| t0 + (t * 1e9) as u64;
        truth
            .gnss
            .retain(|f| f.stamp < at(GAP.0) || f.stamp >= at(GAP.1));
    };
    let (with, truth) = trajectory_over(DURATION, Config::default(), gap);
    let (without, _) = trajectory_over(DURATION, Config::default(), |truth| {
        gap(truth);
        truth.wheels.clear();
    });
    let l = &with.report.localization;
    let scale = with.report.calibration.wheel_scale.expect("estimated");
    let (worst_with, worst_without) = (
        worst_error_between(&with, &truth, GAP.0, GAP.1),
        worst_error_between(&without, &truth, GAP.0, GAP.1),
    );
    eprintln!(
        "wheel scale {:.4} ± {:.4} (true {:.4}); {} wheel factors of {} keyframes; worst error in the gap {worst_with:.3} m with wheels, {worst_without:.3} m without",
        scale.estimate, scale.sigma, truth.wheel_scale, l.wheel_factors, l.keyframes
    );
    assert!(without.report.calibration.wheel_scale.is_none());
    assert_eq!(
        (l.wheel_factors + 1, l.wheel_rejected),
        (l.keyframes, 0),
        "one between each two keyframes"
    );
    assert!(
        (scale.estimate - truth.wheel_scale).abs() < 3.0 * scale.sigma.max(0.002),
        "scale {scale:?}, true {}",
        truth.wheel_scale
    );
    assert!(
        worst_with < 0.5 * worst_without,
        "{worst_with} m vs {worst_without} m"
    );
}

#[test]
fn wheels_that_disagree_with_the_motion_are_left_out_and_counted() {
    // February's first two minutes, the encoders stuck for 20 s (the twist reads 0 while the
    // rover drives on: a wheel spinning in mud reads too much, a stuck one nothing): those
    // intervals are left out by the gate, and the trajectory stays as good as without wheels.
    const STUCK: (f64, f64) = (60.0, 80.0);
    let (clean, truth) = trajectory_over(120.0, Config::default(), |truth| truth.wheels.clear());
    let (stuck, _) = trajectory_over(120.0, Config::default(), |truth| {
        let t0 = truth.t0;
        for w in &mut truth.wheels {
            let t = (w.stamp - t0) as f64 * 1e-9;
            if (STUCK.0..STUCK.1).contains(&t) {
                w.forward = 0.0;
            }
        }
    });
    let l = &stuck.report.localization;
    let (rms_clean, _) = trajectory_rms(&clean, &truth);
    let (rms_stuck, _) = trajectory_rms(&stuck, &truth);
    eprintln!(
        "{} wheel intervals left out ({}), {} in the graph; horizontal RMS {rms_stuck:.4} m (without wheels {rms_clean:.4} m)",
        l.wheel_rejected,
        l.first_wheel_rejected.as_deref().unwrap_or("-"),
        l.wheel_factors
    );
    // Every interval that ends in the 20 s, less any where the rover stood.
    let within = stuck
        .trajectory
        .iter()
        .filter(|k| (STUCK.0..STUCK.1).contains(&((k.stamp - truth.t0) as f64 * 1e-9)))
        .count() as u64;
    assert!(
        (within - 2..=within).contains(&l.wheel_rejected),
        "{} of {within}",
        l.wheel_rejected
    );
    assert!(l
        .first_wheel_rejected
        .as_deref()
        .is_some_and(|f| f.contains("rolled 0.00 m")));
    assert!(
        rms_stuck < 1.2 * rms_clean,
        "{rms_stuck} m vs {rms_clean} m"
    );
}

#[test]
fn wheel_odometry_that_stops_is_counted_as_a_gap() {
    // The odometry falls silent 40 s into a minute: the keyframes after it get no wheel factor,
    // and the report says how many, as it does for a gap the odometry recovers from.
    let (map, truth) = trajectory_over(60.0, Config::default(), |truth| {
        let until = truth.t0 + 40_000_000_000;
        truth.wheels.retain(|w| w.stamp < until);
    });
    let l = &map.report.localization;
    let after = map
        .trajectory
        .iter()
        .filter(|k| k.stamp > truth.wheels.last().unwrap().stamp + 200_000_000)
        .count() as u64;
    assert_eq!(
        (l.wheel_gaps, l.keyframes_in_wheel_gaps),
        (1, after),
        "{l:?}"
    );
    assert_eq!(l.wheel_factors + after + 1, l.keyframes);
    let warnings = l.warnings(&Config::default());
    assert!(
        warnings.iter().any(|w| w.contains(&format!(
            "({after} keyframes in them without a wheel factor)"
        ))),
        "{warnings:?}"
    );
}

/// A surveyed map of `truth`'s layout (each landmark's base moved by a survey error of σ 2 cm
/// east and north, seeded), less the ids in `removed` and with those in `moved` 0.5 m east.
fn surveyed_map(truth: &SyntheticTraverse, removed: &[u64], moved: &[u64]) -> PriorMap {
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(24);
    let survey = Normal::new(0.0, 0.02).unwrap();
    let datum = truth.layout.datum;
    let points: Vec<MapPoint> = truth
        .layout
        .landmarks
        .iter()
        .map(|l| {
            let error = Vector3::new(survey.sample(&mut rng), survey.sample(&mut rng), 0.0);
            let shift = if moved.contains(&l.id) { 0.5 } else { 0.0 };
            MapPoint {
                id: l.id,
                class: l.class,
                row: Some(l.row),
                position: datum.to_geodetic(&(l.base + error + Vector3::new(shift, 0.0, 0.0))),
            }
        })
        .filter(|p| !removed.contains(&p.id))
        .collect();
    let mut config = Config::default();
    config.localize.map_sigma = 0.02;
    PriorMap::new(&config, datum, &points, &[])
}

/// The first minute of February localised against `map` without GNSS, from the true start
/// moved 0.2 m and turned 2°.
fn localized_without_gnss(
    map: impl FnOnce(&SyntheticTraverse) -> PriorMap,
) -> (LocalizationRun, SyntheticTraverse) {
    let spec = february();
    let truth = synthetic_traverse(&spec, &SyntheticOptions::default());
    let map = map(&truth);
    let config = Config::default();
    let first = truth
        .imu
        .first()
        .expect("the traverse has IMU samples")
        .stamp;
    let state = truth.traverse.state((first - truth.t0) as f64 * 1e-9);
    let datum_shift = map.datum.to_enu(&truth.layout.datum.0);
    let start = StartPose {
        position: state.position + datum_shift + Vector3::new(0.14, -0.14, 0.0),
        yaw: vinept::mapping::localization::yaw_of(&state.orientation) + 2f64.to_radians(),
        sigma_horizontal: config.localize.start_sigma,
        sigma_up: config.localize.start_up_sigma,
        sigma_yaw: config.localize.start_yaw_sigma.to_radians(),
    };
    let (mounts, camera) = as_set_up(&spec);
    let inputs = TraverseInputs {
        imu: &truth.imu,
        gnss: &[],
        magnetic: &truth.magnetic,
        wheels: &truth.wheels,
        observations: &truth.observations,
    };
    let run = localize_traverse(&config, mounts, camera, map, Some(start), inputs, |_, _| {})
        .expect("the localisation runs");
    (run, truth)
}

/// Each observation of a localisation is in exactly one of the association's counts.
fn every_observation_accounted_for(run: &LocalizationRun) {
    let a = &run.result.report.association;
    assert_eq!(
        a.observations,
        a.observations_committed
            + a.observations_rejected_mad
            + a.observations_in_short_tracks
            + a.observations_without_pose
            + a.observations_unmatched
            + a.observations_ambiguous,
        "{a:?}"
    );
}

#[test]
fn without_gnss_a_surveyed_map_holds_the_trajectory() {
    let (run, truth) = localized_without_gnss(|truth| surveyed_map(truth, &[], &[]));
    let (rms, heading) = trajectory_rms(&run.result, &truth);
    let m = &run.matching;
    eprintln!(
        "no GNSS, surveyed map: horizontal RMS {rms:.4} m, heading {heading:.3}°; tracks matched {}, ambiguous {}, unmatched {}; landmarks matched {}",
        m.tracks_matched, m.tracks_ambiguous, m.tracks_unmatched, m.landmarks_matched
    );
    assert_eq!(
        run.result.report.localization.start,
        Some(StartOrientation::Given)
    );
    assert_eq!(run.result.report.localization.gnss_used, 0);
    // The target; SLPF's particle filter reports 1.07 m.
    assert!(rms < 0.10, "{rms}");
    assert!(heading < 1.0, "{heading}");
    // Every landmark seen for half a second is matched, and no track is matched wrongly: each
    // matched landmark is one the camera saw.
    let seen = seen(&truth);
    assert!(
        m.landmarks_matched as usize >= seen.len() * 9 / 10,
        "{m:?} of {}",
        seen.len()
    );
    for l in &run.result.landmarks {
        assert!(
            truth.frames_seen.contains_key(&l.id),
            "landmark {} matched unseen",
            l.id
        );
    }
    assert!(m.tracks_unmatched <= m.tracks_matched / 20, "{m:?}");
    every_observation_accounted_for(&run);
}

#[test]
fn a_changed_vineyard_shows_in_the_change_hints() {
    // Of the landmarks seen for a second or more, every fifth is gone from the map (as if
    // planted since) and every seventh else stands 0.5 m east of where the map has it. Not the
    // first and last three along the row: at the start the pose is known to the start's 0.3 m,
    // a moved landmark's 0.5 m within its gate, and the last ones are seen as the traverse ends.
    let (_, truth) = localized_without_gnss(|truth| surveyed_map(truth, &[], &[]));
    let seen: Vec<u64> = truth
        .frames_seen
        .iter()
        .filter(|&(_, &n)| n >= 10)
        .map(|(&id, _)| id)
        .collect();
    let seen = &seen[3..seen.len() - 3];
    let removed: Vec<u64> = seen.iter().copied().step_by(5).collect();
    let moved: Vec<u64> = seen
        .iter()
        .copied()
        .filter(|id| !removed.contains(id))
        .step_by(7)
        .collect();
    let (run, truth) = localized_without_gnss(|truth| surveyed_map(truth, &removed, &moved));
    let (rms, heading) = trajectory_rms(&run.result, &truth);
    let hints = |change: Change| -> Vec<&ChangeHint> {
        run.changes.iter().filter(|h| h.change == change).collect()
    };
    let (unseen, unmapped) = (hints(Change::Unseen), hints(Change::Unmapped));
    eprintln!(
        "{} removed, {} moved: horizontal RMS {rms:.4} m, heading {heading:.3}°; {} unseen hints, {} unmapped",
        removed.len(),
        moved.len(),
        unseen.len(),
        unmapped.len()
    );
    assert!(rms < 0.10, "{rms}");
    // Each landmark missing from the map is seen where it stands, and each moved one too. Most
    // moved ones' map positions are passed and never matched; a track seen from afar (its
    // depth σ decimetres) has a gate that reaches 0.5 m, and may match one.
    let datum_shift = run.result.datum.to_enu(&truth.layout.datum.0);
    let found = |id: &u64| {
        let l = truth.layout.landmarks.iter().find(|l| l.id == *id).unwrap();
        unmapped
            .iter()
            .any(|h| h.class == l.class && ((h.enu - datum_shift).xy() - l.base.xy()).norm() < 0.3)
    };
    let (removed_found, moved_found) = (
        removed.iter().filter(|id| found(id)).count(),
        moved.iter().filter(|id| found(id)).count(),
    );
    assert!(
        removed_found * 10 >= removed.len() * 9,
        "{removed_found} of {}",
        removed.len()
    );
    assert!(
        moved_found * 10 >= moved.len() * 9,
        "{moved_found} of {}",
        moved.len()
    );
    let unseen_moved = moved
        .iter()
        .filter(|id| unseen.iter().any(|h| h.map_id == Some(**id)))
        .count();
    assert!(
        unseen_moved * 2 >= moved.len(),
        "{unseen_moved} of {}",
        moved.len()
    );
    // Nothing else is flagged: every unseen hint is a moved landmark's.
    for h in &unseen {
        assert!(moved.contains(&h.map_id.unwrap()), "{h:?}");
    }
}

#[test]
fn from_a_single_point_fix_the_localisation_locks_on_to_the_map() {
    // The fixes of the February minute degraded to a cheap receiver's (σ 2 m, wandering over a
    // minute) and no start given: the graph starts at the first of them, metres off, where
    // every trunk's gate holds its neighbours too. The ambiguous tracks lock on together.
    let spec = february();
    let truth = synthetic_traverse(&spec, &SyntheticOptions::default());
    let map = surveyed_map(&truth, &[], &[]);
    let config = Config::default();
    let fixes = vinept::localize::fixes_to_use(
        &truth.gnss,
        vinept::localize::GnssUse::Degraded { sigma: 2.0 },
        config.localize.degraded_correlation_time,
        3,
    );
    let (mounts, camera) = as_set_up(&spec);
    let inputs = TraverseInputs {
        imu: &truth.imu,
        gnss: &fixes,
        magnetic: &truth.magnetic,
        wheels: &truth.wheels,
        observations: &truth.observations,
    };
    let run = |config: &Config| {
        localize_traverse(
            config,
            mounts.clone(),
            camera.clone(),
            map.clone(),
            None,
            inputs,
            |_, _| {},
        )
        .expect("the localisation runs")
    };
    let locked = run(&config);
    let mut never = config.clone();
    never.localize.lock_min_tracks = 1000;
    let unlocked = run(&never);
    let (rms, heading) = trajectory_rms(&locked.result, &truth);
    let (rms_unlocked, _) = trajectory_rms(&unlocked.result, &truth);
    let m = &locked.matching;
    let first = m
        .lock_on_moves
        .first()
        .map(|l| (l.stamp_ns - truth.t0) as f64 * 1e-9);
    eprintln!(
        "single-point start: RMS {rms:.4} m (heading {heading:.3}°) with lock-on, {rms_unlocked:.4} m without; {} lock-ons ({} tracks), the first at {first:?} s; {} matched one by one",
        m.lock_ons, m.tracks_locked_on, m.tracks_matched
    );
    assert_eq!(
        locked.result.report.localization.start,
        Some(StartOrientation::Ahrs)
    );
    assert!(m.lock_ons >= 1 && first.is_some_and(|t| t < 20.0), "{m:?}");
    assert!(rms < 0.10, "{rms}");
    assert!(rms_unlocked > 2.0 * rms, "{rms_unlocked} vs {rms}");
    every_observation_accounted_for(&locked);
}
