//! `vinept eval calibration`: a map run's online calibration against a simulated campaign's truth.

use std::path::PathBuf;

use anyhow::Result;
use vinept::eval::calibration::check_calibration;

/// What a map run estimated of the set-up (`run_report.json`'s `mapping.calibration`: each
/// estimate with its σ) beside the truth of the simulated campaign (`<campaign>_truth.json`),
/// with the error in σ.
#[derive(clap::Args)]
pub struct Args {
    /// The map run's report (run_report.json in `vinept map`'s output folder).
    report: PathBuf,
    /// The campaign's truth sidecar, `<campaign>_truth.json` of `vinept simulate`.
    #[arg(long, value_name = "JSON")]
    truth: PathBuf,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> Result<()> {
    let checks = check_calibration(&args.report, &args.truth)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&checks)?);
        return Ok(());
    }
    println!(
        "{:<18} {:>12} {:>10} {:>12} {:>12} {:>8}",
        "quantity", "estimate", "σ", "truth", "error", "error/σ"
    );
    for c in &checks {
        // Time offsets read best in milliseconds, clock drifts in ppm, offsets in centimetres,
        // rotations in degrees.
        let (scale, unit, decimals) = match c.unit {
            "s" => (1e3, " ms", 1),
            "s/s" => (1e6, " ppm", 1),
            "m" => (1e2, " cm", 2),
            "rad" => (1f64.to_degrees(), "°", 3),
            other => (1.0, other, 4),
        };
        let v = |x: f64| format!("{:.*}{unit}", decimals, x * scale);
        println!(
            "{:<18} {:>12} {:>10} {:>12} {:>12} {:>8.2}",
            c.quantity,
            v(c.estimate),
            v(c.sigma),
            v(c.truth),
            v(c.error),
            c.error_sigmas
        );
    }
    Ok(())
}
