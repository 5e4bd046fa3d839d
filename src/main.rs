//! The `vinept` command line: parses arguments into a validated configuration, then hands over
//! to the library. Subcommands arrive with the pipeline stages.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use vinept::config::Config;
use vinept::environment;
use vinept::io::inspect::{inspect, InspectOptions};
use vinept::io::{Campaign, Role};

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
    /// Show what a campaign holds: format, duration, per topic the type, count, rate, largest
    /// gap and the role vinept gives it, and warnings for the pipeline.
    Inspect {
        /// An .mcap file, a ROS1 .bag, or a rosbag2 directory (or one of its .db3 files).
        campaign: PathBuf,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
        /// Choose a topic for a role, e.g. `--topic gnss=/gps/fix` (roles: color, depth,
        /// camera_info, imu, gnss, magnetometer, static_tf). Overrides [topics] of the config.
        #[arg(long = "topic", value_name = "ROLE=NAME", value_parser = parse_topic)]
        topics: Vec<(Role, String)>,
    },
    /// Check the installation: the linked GTSAM solves a graph, onnxruntime is found, the
    /// configuration is valid.
    Doctor {
        /// Also print the effective configuration as TOML.
        #[arg(long)]
        print_config: bool,
    },
}

fn parse_topic(arg: &str) -> Result<(Role, String), String> {
    let (role, name) = arg.split_once('=').ok_or("expected ROLE=NAME")?;
    let role = Role::from_key(role).ok_or_else(|| {
        let keys: Vec<&str> = Role::ALL.iter().map(|r| r.key()).collect();
        format!("unknown role {role:?} (roles: {})", keys.join(", "))
    })?;
    Ok((role, name.to_string()))
}

fn inspect_command(config: &Config, path: &PathBuf, json: bool, topics: Vec<(Role, String)>) -> Result<()> {
    let mut overrides = config.topics.overrides();
    overrides.extend(topics);
    let options = InspectOptions {
        overrides,
        gnss_fix_within: config.input.gnss_fix_within,
        min_imu_rate: config.input.min_imu_rate,
    };
    let mut campaign = Campaign::open(path)?;
    let report = inspect(&mut campaign, &options)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{report}");
    }
    Ok(())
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
        Command::Inspect { campaign, json, topics } => inspect_command(&config, &campaign, json, topics),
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
