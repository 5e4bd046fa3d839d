//! Helpers shared by the end-to-end tests of the `vinept` binary.

use std::path::Path;
use std::process::{Command, Output};

/// Runs the `vinept` binary under test.
pub fn vinept(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_vinept"))
        .args(args)
        .output()
        .expect("vinept runs")
}

/// What a command printed, standard output then standard error.
pub fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// A file of tests/fixtures/.
pub fn fixture(name: &str) -> String {
    format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"))
}

/// A campaign file of `seconds` at 160 × 120, small enough for test builds.
pub fn tiny_campaign(dir: &Path, name: &str, season: &str, seconds: f64) -> String {
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(
        &path,
        format!("name = \"{name}\"\nseed = 7\nseason = \"{season}\"\nduration = {seconds}\n[camera]\nwidth = 160\nheight = 120\nfps = 30.0\nhfov_deg = 69.0\ntranslation = [0.45, 0.0, 0.55]\nrpy = [0.0, 0.12, -0.6]\n"),
    )
    .unwrap();
    path.to_string_lossy().into_owned()
}
