//! The `vinept` command line: parses arguments into a validated configuration, then hands over
//! to the library. Subcommands arrive with the pipeline stages.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use vinept::config::Config;
use vinept::environment;

#[derive(Parser)]
#[command(name = "vinept", version, about = "Georeferenced maps of vine trunks and support poles from vineyard robot campaigns")]
struct Cli {
    /// Configuration file laid over the built-in defaults (see cli.toml in the repository).
    #[arg(long, global = true, value_name = "FILE")]
    config: Option<PathBuf>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Check the installation: the linked GTSAM solves a graph, onnxruntime is found, the
    /// configuration is valid.
    Doctor {
        /// Also print the effective configuration as TOML.
        #[arg(long)]
        print_config: bool,
    },
}

fn load_config(path: Option<&PathBuf>) -> Result<Config> {
    Ok(match path {
        Some(p) => Config::from_file(p)?,
        None => Config::default(),
    })
}

fn doctor(config: &Config, print_config: bool) -> Result<()> {
    let worst = environment::gtsam_self_check().context("GTSAM self-check failed")?;
    println!("gtsam        {} (self-check solved, largest error {:.1e} m)", gtsam_sys::gtsam_version(), worst);
    match environment::onnxruntime_library() {
        Some(path) => println!("onnxruntime  {}", path.display()),
        None => bail!(
            "onnxruntime library not found: run scripts/setup, or set ORT_DYLIB_PATH to a libonnxruntime.so ≥ {}",
            environment::ONNXRUNTIME_VERSION
        ),
    }
    println!("config       valid");
    if print_config {
        print!("\n{}", config.to_toml());
    }
    Ok(())
}

fn run(cli: Cli) -> Result<()> {
    let config = load_config(cli.config.as_ref())?;
    match cli.command {
        Command::Doctor { print_config } => doctor(&config, print_config),
    }
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("vinept: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
