//! `vinept doctor`: the installation checked.

use anyhow::{bail, Context, Result};
use vinept::config::Config;
use vinept::environment;

/// Check the installation: the linked GTSAM solves a graph, onnxruntime is found, the
/// configuration is valid.
#[derive(clap::Args)]
pub struct Args {
    /// Print the effective configuration as TOML on standard output (the checks then go to
    /// standard error, so `vinept doctor --print-config > my.toml` is a valid --config file).
    #[arg(long)]
    print_config: bool,
}

pub fn run(config: &Config, args: Args) -> Result<()> {
    let say = |line: String| if args.print_config { eprintln!("{line}") } else { println!("{line}") };
    let worst = environment::gtsam_self_check().context("GTSAM self-check failed")?;
    say(format!("gtsam        {} (self-check solved, largest error {:.1e} m)", gtsam_sys::gtsam_version(), worst));
    match environment::onnxruntime_library() {
        Some(path) => say(format!("onnxruntime  {}", path.display())),
        None => bail!("onnxruntime library not found: run scripts/setup, or set ORT_DYLIB_PATH to a libonnxruntime.so ≥ {}", environment::ONNXRUNTIME_VERSION),
    }
    say("config       valid".to_string());
    if args.print_config {
        print!("{}", config.to_toml());
    }
    Ok(())
}
