//! End-to-end checks of the `vinept` binary as a user runs it.

use std::process::Command;

fn vinept(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_vinept")).args(args).output().expect("vinept runs")
}

#[test]
fn doctor_solves_with_the_linked_gtsam() {
    let out = vinept(&["doctor"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    // onnxruntime may legitimately be absent where only `cargo test` ran; GTSAM may not.
    assert!(stdout.starts_with("gtsam        4.1.") || stdout.starts_with("gtsam        4.2."), "{stdout}{stderr}");
    assert!(stdout.contains("self-check solved"), "{stdout}");
}

#[test]
fn a_bad_config_file_is_named_in_the_error() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("mine.toml");
    std::fs::write(&path, "[association]\nmad_lambda = -1.0\n").unwrap();
    let out = vinept(&["--config", path.to_str().unwrap(), "doctor"]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("mine.toml") && stderr.contains("association.mad_lambda"), "{stderr}");

    let out = vinept(&["--config", "/nonexistent/vinept.toml", "doctor"]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot read /nonexistent/vinept.toml"));
}
