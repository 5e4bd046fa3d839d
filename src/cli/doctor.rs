//! `vinept doctor`: the installation checked.

use anyhow::{bail, Context, Result};
use clap::ValueEnum;
use vinept::config::{Config, ExecutionProvider};
use vinept::environment;
use vinept::perception::segmenter::execution_providers;

/// Check the installation: the linked GTSAM solves a graph, onnxruntime is found and has the
/// configuration's execution provider, the configuration is valid.
#[derive(clap::Args)]
pub struct Args {
    /// Print the effective configuration as TOML on standard output (the checks then go to
    /// standard error, so `vinept doctor --print-config > my.toml` is a valid --config file).
    #[arg(long)]
    print_config: bool,
}

pub fn run(config: &Config, args: Args) -> Result<()> {
    let say = |line: String| {
        if args.print_config {
            eprintln!("{line}")
        } else {
            println!("{line}")
        }
    };
    let worst = environment::gtsam_self_check().context("GTSAM self-check failed")?;
    say(format!(
        "gtsam        {} (self-check solved, largest error {:.1e} m)",
        gtsam_sys::gtsam_version(),
        worst
    ));
    let Some(library) = environment::onnxruntime_library() else {
        bail!("onnxruntime library not found: run scripts/setup, or set ORT_DYLIB_PATH to a libonnxruntime.so ≥ {}", environment::ONNXRUNTIME_VERSION)
    };
    say(format!("onnxruntime  {}", library.display()));
    let providers = execution_providers(&library)?;
    let name = |p: ExecutionProvider| {
        p.to_possible_value()
            .map(|v| v.get_name().to_string())
            .unwrap_or_default()
    };
    let list = |has: bool| {
        providers
            .iter()
            .filter(|(_, h)| *h == has)
            .map(|(p, _)| name(*p))
            .collect::<Vec<_>>()
            .join(", ")
    };
    say(format!(
        "providers    {} (not in this build: {})",
        list(true),
        list(false)
    ));
    let wanted = config.perception.execution_provider;
    if !providers.iter().any(|&(p, has)| p == wanted && has) {
        bail!("the configuration's execution provider {} is not in {} ([perception] execution_provider, or --execution-provider cpu)", name(wanted), library.display());
    }
    say("config       valid".to_string());
    if args.print_config {
        print!("{}", config.to_toml());
    }
    Ok(())
}
