//! A map run's online calibration (`mapping.calibration` of its `run_report.json`) against the
//! truth of a simulated campaign (`<campaign>_truth.json`): per quantity estimated, the estimate
//! and its σ beside the truth, and the error in σ.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{field, read, EvalError};

#[derive(Deserialize)]
struct Estimate {
    estimate: f64,
    sigma: f64,
}

#[derive(Deserialize)]
struct Calibration {
    gnss_time_offset: Option<Estimate>,
    #[serde(default)]
    camera_time_offset: Option<Estimate>,
}

#[derive(Deserialize)]
struct Mapping {
    calibration: Calibration,
}

#[derive(Deserialize)]
struct Report {
    mapping: Mapping,
}

#[derive(Deserialize)]
struct Timing {
    gnss_latency_s: f64,
    camera_latency_s: f64,
}

#[derive(Deserialize)]
struct Truth {
    timing: Timing,
}

/// One calibration quantity, estimated and true.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CalibrationCheck {
    pub quantity: &'static str,
    pub unit: &'static str,
    pub estimate: f64,
    pub sigma: f64,
    pub truth: f64,
    /// estimate - truth, and that in σ of the estimate.
    pub error: f64,
    pub error_sigmas: f64,
}

/// The quantities `report` estimated, each against `truth`; an error when it estimated none.
pub fn check_calibration(report: &Path, truth: &Path) -> Result<Vec<CalibrationCheck>, EvalError> {
    let r: Report = serde_json::from_str(&read(report)?)
        .map_err(|e| field(report, "mapping.calibration", e))?;
    let t: Truth = serde_json::from_str(&read(truth)?).map_err(|e| field(truth, "timing", e))?;
    // The camera's latency without its clock's drift (tens of ppm: a millisecond a minute),
    // which a constant offset does not model.
    let c = r.mapping.calibration;
    let offsets = [
        (
            "GNSS time offset",
            c.gnss_time_offset,
            t.timing.gnss_latency_s,
        ),
        (
            "camera time offset",
            c.camera_time_offset,
            t.timing.camera_latency_s,
        ),
    ];
    let checks: Vec<CalibrationCheck> = offsets
        .into_iter()
        .filter_map(|(quantity, e, truth)| {
            e.map(|e| CalibrationCheck {
                quantity,
                unit: "s",
                estimate: e.estimate,
                sigma: e.sigma,
                truth,
                error: e.estimate - truth,
                error_sigmas: (e.estimate - truth) / e.sigma,
            })
        })
        .collect();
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

    #[test]
    fn an_estimate_is_set_beside_the_truth() {
        let dir = tempfile::tempdir().unwrap();
        let (report, truth) = (
            dir.path().join("run_report.json"),
            dir.path().join("t.json"),
        );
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
        std::fs::write(&report, r#"{"mapping": {"calibration": {"gnss_time_offset": {"estimate": 0.092, "sigma": 0.02}, "camera_time_offset": {"estimate": 0.025, "sigma": 0.01}}}}"#).unwrap();
        let checks = check_calibration(&report, &truth).unwrap();
        assert_eq!(checks.len(), 2);
        let c = &checks[1];
        assert_eq!((c.quantity, c.truth), ("camera time offset", 0.04));
        assert!((c.error + 0.015).abs() < 1e-12 && (c.error_sigmas + 1.5).abs() < 1e-9);
        std::fs::write(
            &report,
            r#"{"mapping": {"calibration": {"gnss_time_offset": null}}}"#,
        )
        .unwrap();
        let none = check_calibration(&report, &truth).unwrap_err().to_string();
        assert!(none.contains("mapping.calibration"), "{none}");
    }
}
