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
    let mut checks = Vec::new();
    if let Some(e) = r.mapping.calibration.gnss_time_offset {
        let true_value = t.timing.gnss_latency_s;
        checks.push(CalibrationCheck {
            quantity: "GNSS time offset",
            unit: "s",
            estimate: e.estimate,
            sigma: e.sigma,
            truth: true_value,
            error: e.estimate - true_value,
            error_sigmas: (e.estimate - true_value) / e.sigma,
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
        std::fs::write(
            &report,
            r#"{"mapping": {"calibration": {"gnss_time_offset": null}}}"#,
        )
        .unwrap();
        let none = check_calibration(&report, &truth).unwrap_err().to_string();
        assert!(none.contains("mapping.calibration"), "{none}");
    }
}
