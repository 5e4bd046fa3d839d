//! A map run's online calibration (`mapping.calibration` of its `run_report.json`) against the
//! truth of a simulated campaign (`<campaign>_truth.json`): per quantity estimated, the estimate
//! and its σ beside the truth, and the error in σ.

use std::path::Path;

use nalgebra::UnitQuaternion;
use serde::{Deserialize, Serialize};

use super::{field, read, EvalError};
use crate::mapping::{CalibrationEstimate, CalibrationReport, TranslationEstimate};

/// A translation's x, y and z estimates, each none when it was not estimated.
fn axes(
    t: Option<TranslationEstimate>,
) -> (
    Option<CalibrationEstimate>,
    Option<CalibrationEstimate>,
    Option<CalibrationEstimate>,
) {
    match t {
        Some(t) => (Some(t.x), Some(t.y), Some(t.z)),
        None => (None, None, None),
    }
}

#[derive(Deserialize)]
struct Timing {
    gnss_latency_s: f64,
    camera_latency_s: f64,
    /// Older sidecars lack it.
    camera_clock_drift_ppm: Option<f64>,
}

/// A mount as the sidecar writes it: the position (m) and roll, pitch, yaw (rad) of base_link →
/// the sensor's link.
#[derive(Deserialize)]
struct Mount {
    translation: [f64; 3],
    rpy: [f64; 3],
}

impl Mount {
    fn rotation(&self) -> UnitQuaternion<f64> {
        let [r, p, y] = self.rpy;
        UnitQuaternion::from_euler_angles(r, p, y)
    }
}

#[derive(Deserialize)]
struct Truth {
    timing: Timing,
    camera_mount_nominal: Option<Mount>,
    camera_mount_true: Option<Mount>,
    depth_scale: Option<f64>,
    /// The IMU's mount in base_link (roll, pitch, yaw), beyond the nominal one.
    imu_rotation_true: Option<[f64; 3]>,
    /// The GNSS antenna in base_link, as /tf_static published it and as it truly was.
    antenna_nominal: Option<[f64; 3]>,
    antenna_true: Option<[f64; 3]>,
    wheel_scale: Option<f64>,
}

/// One calibration quantity, estimated and true.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CalibrationCheck {
    pub quantity: &'static str,
    /// "s", "s/s", "m", "rad" or "" (a ratio).
    pub unit: &'static str,
    pub estimate: f64,
    pub sigma: f64,
    pub truth: f64,
    /// estimate - truth, and that in σ of the estimate.
    pub error: f64,
    pub error_sigmas: f64,
}

/// The quantities `report` estimated, each against `truth`; an error when it estimated none, or
/// one the truth does not hold.
pub fn check_calibration(report: &Path, truth: &Path) -> Result<Vec<CalibrationCheck>, EvalError> {
    let c = CalibrationReport::from_run_report(&read(report)?)
        .map_err(|e| field(report, "mapping.calibration", e))?;
    let t: Truth = serde_json::from_str(&read(truth)?).map_err(|e| field(truth, "timing", e))?;
    // The graph's base_link is the IMU turned by its nominal mount: a true IMU mount M beyond
    // it turns everything the graph estimates in base_link by Mᵀ (an IMU pitched a degree sees
    // the camera pitched a degree the other way).
    let imu = t
        .imu_rotation_true
        .map_or(UnitQuaternion::identity(), |[r, p, y]| {
            UnitQuaternion::from_euler_angles(r, p, y)
        });
    // The true mount's rotation from the nominal one, as the graph estimates it: the rotation
    // vector of Mᵀ R_true R_nominalᵀ.
    let mount = match (&t.camera_mount_nominal, &t.camera_mount_true) {
        (Some(nominal), Some(truth)) => {
            Some((imu.inverse() * truth.rotation() * nominal.rotation().inverse()).scaled_axis())
        }
        _ => None,
    };
    let axis = |i: usize| mount.map(|m| m[i]);
    // The true offsets from the nominal ones, Mᵀ l_true - l_nominal: an IMU turned by a degree
    // moves a mast's antenna by a centimetre in its frame.
    let in_imu_frame = |nominal: [f64; 3], truth: [f64; 3]| {
        imu.inverse() * nalgebra::Vector3::from(truth) - nalgebra::Vector3::from(nominal)
    };
    let camera_offset = t
        .camera_mount_nominal
        .as_ref()
        .zip(t.camera_mount_true.as_ref())
        .map(|(nominal, truth)| in_imu_frame(nominal.translation, truth.translation));
    let offset = |i: usize| camera_offset.map(|o| o[i]);
    let (x, y, z) = axes(c.camera_translation);
    let antenna = t
        .antenna_nominal
        .zip(t.antenna_true)
        .map(|(nominal, truth)| in_imu_frame(nominal, truth));
    let antenna_axis = |i: usize| antenna.map(|a| a[i]);
    let (ax, ay, az) = axes(c.gnss_lever_arm);
    // The wheels' axis in the IMU's frame (the graph's base_link), Mᵀ x: the direction of
    // travel's angles to the left of the IMU's x and above it.
    let travel = t.imu_rotation_true.map(|_| {
        let x = imu.inverse() * nalgebra::Vector3::x();
        (x.y.atan2(x.x), x.z.atan2(x.xy().norm()))
    });
    let (left, up) = match c.travel_direction {
        Some(t) => (Some(t.left), Some(t.up)),
        None => (None, None),
    };
    let (roll, pitch, yaw) = match c.camera_rotation {
        Some(r) => (Some(r.roll), Some(r.pitch), Some(r.yaw)),
        None => (None, None, None),
    };
    // The camera's latency without its clock's drift (tens of ppm: a millisecond a minute): the
    // offset at the start, where the drift's reference is when it is estimated.
    let quantities = [
        (
            "GNSS time offset",
            "s",
            c.gnss_time_offset,
            Some(t.timing.gnss_latency_s),
            "timing.gnss_latency_s",
        ),
        (
            "camera time offset",
            "s",
            c.camera_time_offset,
            Some(t.timing.camera_latency_s),
            "timing.camera_latency_s",
        ),
        (
            "camera clock drift",
            "s/s",
            c.camera_clock_drift,
            t.timing.camera_clock_drift_ppm.map(|d| d * 1e-6),
            "timing.camera_clock_drift_ppm",
        ),
        ("GNSS antenna x", "m", ax, antenna_axis(0), "antenna_true"),
        ("GNSS antenna y", "m", ay, antenna_axis(1), "antenna_true"),
        ("GNSS antenna z", "m", az, antenna_axis(2), "antenna_true"),
        ("camera x", "m", x, offset(0), "camera_mount_true"),
        ("camera y", "m", y, offset(1), "camera_mount_true"),
        ("camera z", "m", z, offset(2), "camera_mount_true"),
        ("camera roll", "rad", roll, axis(0), "camera_mount_true"),
        ("camera pitch", "rad", pitch, axis(1), "camera_mount_true"),
        ("camera yaw", "rad", yaw, axis(2), "camera_mount_true"),
        (
            "depth scale",
            "",
            c.depth_scale,
            t.depth_scale,
            "depth_scale",
        ),
        (
            "travel left",
            "rad",
            left,
            travel.map(|t| t.0),
            "imu_rotation_true",
        ),
        (
            "travel up",
            "rad",
            up,
            travel.map(|t| t.1),
            "imu_rotation_true",
        ),
        (
            "wheel scale",
            "",
            c.wheel_scale,
            t.wheel_scale,
            "wheel_scale",
        ),
    ];
    let mut checks = Vec::new();
    for (quantity, unit, estimate, truth_value, key) in quantities {
        let Some(e) = estimate else { continue };
        let truth_value = truth_value.ok_or_else(|| {
            field(
                truth,
                key,
                format!("the run estimated the {quantity}, the truth does not hold it"),
            )
        })?;
        checks.push(CalibrationCheck {
            quantity,
            unit,
            estimate: e.estimate,
            sigma: e.sigma,
            truth: truth_value,
            error: e.estimate - truth_value,
            error_sigmas: (e.estimate - truth_value) / e.sigma,
        });
    }
    if checks.is_empty() {
        return Err(field(
            report,
            "mapping.calibration",
            "no calibration was estimated in this run (every [calibration] switch off)",
        ));
    }
    Ok(checks)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A folder for a test's run report and truth sidecar, and their paths.
    fn files() -> (tempfile::TempDir, std::path::PathBuf, std::path::PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let (report, truth) = (
            dir.path().join("run_report.json"),
            dir.path().join("t.json"),
        );
        (dir, report, truth)
    }

    #[test]
    fn an_estimate_is_set_beside_the_truth() {
        let (_dir, report, truth) = files();
        std::fs::write(&report, r#"{"mapping": {"calibration": {"gnss_time_offset": {"estimate": 0.092, "sigma": 0.02, "prior": {"nominal": 0.0, "sigma": 0.1}}}}}"#).unwrap();
        std::fs::write(
            &truth,
            r#"{"timing": {"gnss_latency_s": 0.08, "camera_latency_s": 0.04}}"#,
        )
        .unwrap();
        let checks = check_calibration(&report, &truth).unwrap();
        assert_eq!(checks.len(), 1);
        let c = &checks[0];
        assert_eq!((c.quantity, c.truth), ("GNSS time offset", 0.08));
        // 92 ms against 80 ms: 12 ms off, 0.6 of the estimate's 20 ms.
        assert!((c.error - 0.012).abs() < 1e-12 && (c.error_sigmas - 0.6).abs() < 1e-9);
        // With the camera's too: 25 ms against 40 ms, 15 ms early, -1.5 of its 10 ms.
        std::fs::write(&report, r#"{"mapping": {"calibration": {"gnss_time_offset": {"estimate": 0.092, "sigma": 0.02, "prior": {"nominal": 0.0, "sigma": 0.1}}, "camera_time_offset": {"estimate": 0.025, "sigma": 0.01, "prior": {"nominal": 0.0, "sigma": 0.05}}}}}"#).unwrap();
        let checks = check_calibration(&report, &truth).unwrap();
        assert_eq!(checks.len(), 2);
        let c = &checks[1];
        assert_eq!((c.quantity, c.truth), ("camera time offset", 0.04));
        assert!((c.error + 0.015).abs() < 1e-12 && (c.error_sigmas + 1.5).abs() < 1e-9);
        // A clock drift of 32 ± 10 ppm against the sidecar's 30 ppm: 2 ppm off, 0.2 σ; a sidecar
        // without the drift cannot score it.
        let drift = r#"{"mapping": {"calibration": {"camera_clock_drift": {"estimate": 3.2e-5, "sigma": 1e-5, "prior": {"nominal": 0.0, "sigma": 5e-5}}}}}"#;
        std::fs::write(&report, drift).unwrap();
        let without = check_calibration(&report, &truth).unwrap_err().to_string();
        assert!(
            without.contains("timing.camera_clock_drift_ppm"),
            "{without}"
        );
        std::fs::write(
            &truth,
            r#"{"timing": {"gnss_latency_s": 0.08, "camera_latency_s": 0.04, "camera_clock_drift_ppm": 30.0}}"#,
        )
        .unwrap();
        let c = &check_calibration(&report, &truth).unwrap()[0];
        assert_eq!((c.quantity, c.unit), ("camera clock drift", "s/s"));
        assert!((c.error - 2e-6).abs() < 1e-15 && (c.error_sigmas - 0.2).abs() < 1e-9);
        std::fs::write(
            &report,
            r#"{"mapping": {"calibration": {"gnss_time_offset": null}}}"#,
        )
        .unwrap();
        let none = check_calibration(&report, &truth).unwrap_err().to_string();
        assert!(none.contains("mapping.calibration"), "{none}");
    }

    #[test]
    fn the_mount_is_the_true_mount_against_the_nominal_in_the_imus_frame() {
        let (_dir, report, truth) = files();
        // The camera looks right (yaw -0.6) and down (pitch 0.12); truly it is turned 0.01 rad
        // further right about base_link's z: yaw -0.61 with the same pitch, which is a rotation
        // of -0.01 about z applied after the nominal one (Rz(a) Rz(b) = Rz(a + b)); and it sits
        // 2 cm further forward and 1 cm further right.
        std::fs::write(
            &truth,
            r#"{"timing": {"gnss_latency_s": 0.08, "camera_latency_s": 0.04},
                "camera_mount_nominal": {"translation": [0.45, 0, 0.55], "rpy": [0.0, 0.12, -0.6]},
                "camera_mount_true": {"translation": [0.47, -0.01, 0.55], "rpy": [0.0, 0.12, -0.61]},
                "depth_scale": 1.02}"#,
        )
        .unwrap();
        let e = |v: f64| {
            format!(
                r#"{{"estimate": {v}, "sigma": 0.002, "prior": {{"nominal": 0.0, "sigma": 0.02}}}}"#
            )
        };
        std::fs::write(
            &report,
            format!(
                r#"{{"mapping": {{"calibration": {{"gnss_time_offset": null,
                    "camera_translation": {{"x": {}, "y": {}, "z": {}}},
                    "camera_rotation": {{"roll": {}, "pitch": {}, "yaw": {}}},
                    "depth_scale": {}}}}}}}"#,
                e(0.021),
                e(-0.01),
                e(0.0),
                e(0.001),
                e(0.0),
                e(-0.012),
                e(1.016)
            ),
        )
        .unwrap();
        let checks = check_calibration(&report, &truth).unwrap();
        let names: Vec<_> = checks.iter().map(|c| c.quantity).collect();
        assert_eq!(
            names,
            [
                "camera x",
                "camera y",
                "camera z",
                "camera roll",
                "camera pitch",
                "camera yaw",
                "depth scale"
            ]
        );
        for (c, want) in checks.iter().zip([0.02, -0.01, 0.0, 0.0, 0.0, -0.01, 1.02]) {
            assert!((c.truth - want).abs() < 1e-12, "{c:?}");
        }
        // x: 0.021 against 0.02, half a σ forward; yaw: -0.012 against -0.01, 1 σ early; the
        // scale 0.004 under, -2 σ.
        for (i, want) in [(0, 0.5), (5, -1.0), (6, -2.0)] {
            assert!(
                (checks[i].error_sigmas - want).abs() < 1e-6,
                "{:?}",
                checks[i]
            );
        }
        // A sidecar without the mount cannot score a rotation estimate.
        std::fs::write(
            &truth,
            r#"{"timing": {"gnss_latency_s": 0.08, "camera_latency_s": 0.04}}"#,
        )
        .unwrap();
        let missing = check_calibration(&report, &truth).unwrap_err().to_string();
        assert!(missing.contains("camera_mount_true"), "{missing}");
        // A camera exactly on its nominal mount, and the IMU pitched 0.01 rad nose down: in the
        // IMU's frame the camera is pitched 0.01 rad up, about y: Ry(-0.01), and it sits at
        // Ry(-0.01) (0.45, 0, 0.55): x = 0.45 cos 0.01 - 0.55 sin 0.01 = 0.45 - 0.0055224,
        // z = 0.45 sin 0.01 + 0.55 cos 0.01 = 0.55 + 0.0044724.
        std::fs::write(
            &truth,
            r#"{"timing": {"gnss_latency_s": 0.08, "camera_latency_s": 0.04},
                "imu_rotation_true": [0, 0.01, 0],
                "camera_mount_nominal": {"translation": [0.45, 0, 0.55], "rpy": [0.0, 0.12, -0.6]},
                "camera_mount_true": {"translation": [0.45, 0, 0.55], "rpy": [0.0, 0.12, -0.6]},
                "depth_scale": 1.02}"#,
        )
        .unwrap();
        let checks = check_calibration(&report, &truth).unwrap();
        for (c, want) in checks
            .iter()
            .zip([-0.0055224, 0.0, 0.0044724, 0.0, -0.01, 0.0])
        {
            assert!((c.truth - want).abs() < 1e-7, "{c:?}");
        }
    }

    #[test]
    fn the_antennas_offset_is_taken_in_the_imus_frame() {
        let (_dir, report, truth) = files();
        // A mast antenna published 0.25 m behind and 0.75 m above base_link, truly 1 cm further
        // left; the IMU pitched 0.01 rad nose down. In the IMU's frame the true antenna lies at
        // Ry(-0.01) (-0.25, 0.01, 0.75): x = -0.25 cos 0.01 - 0.75 sin 0.01 = -0.2574874,
        // z = -0.25 sin 0.01 + 0.75 cos 0.01 = 0.7474625.
        std::fs::write(
            &truth,
            r#"{"timing": {"gnss_latency_s": 0.08, "camera_latency_s": 0.04},
                "imu_rotation_true": [0, 0.01, 0],
                "antenna_nominal": [-0.25, 0, 0.75], "antenna_true": [-0.25, 0.01, 0.75]}"#,
        )
        .unwrap();
        std::fs::write(&report, r#"{"mapping": {"calibration": {"gnss_time_offset": null, "gnss_lever_arm": {"x": {"estimate": -0.005, "sigma": 0.005, "prior": {"nominal": 0.0, "sigma": 0.05}}, "y": {"estimate": 0.011, "sigma": 0.004, "prior": {"nominal": 0.0, "sigma": 0.05}}, "z": {"estimate": 0.0, "sigma": 0.02, "prior": {"nominal": 0.0, "sigma": 0.05}}}}}}"#).unwrap();
        let checks = check_calibration(&report, &truth).unwrap();
        let names: Vec<_> = checks.iter().map(|c| c.quantity).collect();
        assert_eq!(
            names,
            ["GNSS antenna x", "GNSS antenna y", "GNSS antenna z"]
        );
        for (c, want) in checks.iter().zip([-0.0074874, 0.01, -0.0025375]) {
            assert!((c.truth - want).abs() < 1e-6, "{c:?}");
        }
        // y: 0.011 against 0.01, a quarter of its σ.
        assert!(
            (checks[1].error_sigmas - 0.25).abs() < 1e-9,
            "{:?}",
            checks[1]
        );
    }

    #[test]
    fn the_direction_of_travel_is_the_wheels_axis_in_the_imus_frame() {
        let (_dir, report, truth) = files();
        std::fs::write(&report, r#"{"mapping": {"calibration": {"gnss_time_offset": null, "travel_direction": {"left": {"estimate": 0.012, "sigma": 0.004, "prior": {"nominal": 0.0, "sigma": 0.05}}, "up": {"estimate": 0.0, "sigma": 0.001, "prior": {"nominal": 0.0, "sigma": 0.05}}}}}}"#).unwrap();
        let timing = r#""timing": {"gnss_latency_s": 0.08, "camera_latency_s": 0.04}"#;
        // An IMU turned 0.01 rad clockwise on its bracket: in its frame the wheels' axis lies
        // (cos 0.01, sin 0.01, 0), 0.01 rad to the left. One pitched 0.005 rad nose down (about
        // y): (cos 0.005, 0, sin 0.005), 0.005 rad above.
        for (rpy, left, up) in [("[0, 0, -0.01]", 0.01, 0.0), ("[0, 0.005, 0]", 0.0, 0.005)] {
            std::fs::write(
                &truth,
                format!(r#"{{{timing}, "imu_rotation_true": {rpy}}}"#),
            )
            .unwrap();
            let checks = check_calibration(&report, &truth).unwrap();
            assert_eq!(checks.len(), 2);
            assert_eq!(
                (checks[0].quantity, checks[1].quantity),
                ("travel left", "travel up")
            );
            assert!((checks[0].truth - left).abs() < 1e-12, "{checks:?}");
            assert!((checks[1].truth - up).abs() < 1e-12, "{checks:?}");
        }
        // 0.012 against 0.01: half the estimate's σ.
        std::fs::write(
            &truth,
            format!(r#"{{{timing}, "imu_rotation_true": [0, 0, -0.01]}}"#),
        )
        .unwrap();
        let checks = check_calibration(&report, &truth).unwrap();
        assert!((checks[0].error_sigmas - 0.5).abs() < 1e-6, "{checks:?}");
        std::fs::write(&truth, format!("{{{timing}}}")).unwrap();
        let missing = check_calibration(&report, &truth).unwrap_err().to_string();
        assert!(missing.contains("imu_rotation_true"), "{missing}");
    }
}
