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
    /// Simulate a campaign from a campaign file (see campaigns/): a ROS 2 MCAP beside its ground
    /// truth (`<name>_gt.geojson`, `<name>_trajectory.tum`). Images are not rendered yet: the
    /// recording has the IMU, magnetometer, GNSS, static transforms and camera intrinsics.
    Simulate {
        /// The campaign file (TOML).
        campaign: PathBuf,
        /// Where to write the MCAP (default: campaigns/generated/<name>.mcap).
        #[arg(long, value_name = "FILE")]
        out: Option<PathBuf>,
        /// Override the campaign's seed.
        #[arg(long)]
        seed: Option<u64>,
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
    let options = InspectOptions { overrides, gnss_fix_within: config.input.gnss_fix_within, min_imu_rate: config.input.min_imu_rate };
    let mut campaign = Campaign::open(path)?;
    let report = inspect(&mut campaign, &options)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{report}");
    }
    Ok(())
}

fn simulate_command(campaign: &PathBuf, out: Option<PathBuf>, seed: Option<u64>) -> Result<()> {
    let mut spec = vinept::sim::campaign::CampaignSpec::from_file(campaign)?;
    if let Some(seed) = seed {
        spec.seed = seed;
    }
    let out = out.unwrap_or_else(|| PathBuf::from("campaigns/generated").join(format!("{}.mcap", spec.name)));
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let started = std::time::Instant::now();
    let report = vinept::sim::simulate(&spec, &out)?;
    let size = std::fs::metadata(&report.mcap).map(|m| m.len()).unwrap_or(0);
    println!("wrote {} ({:.1} MB, {:.1} s of traverse, {} landmarks) in {:.1} s", report.mcap.display(), size as f64 / 1e6, report.duration_s, report.landmarks, started.elapsed().as_secs_f64());
    println!("ground truth {} and {}", report.ground_truth.display(), report.trajectory.display());
    for (topic, n) in &report.messages {
        println!("  {topic:<28} {n}");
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
        None => bail!("onnxruntime library not found: run scripts/setup, or set ORT_DYLIB_PATH to a libonnxruntime.so ≥ {}", environment::ONNXRUNTIME_VERSION),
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
        Command::Simulate { campaign, out, seed } => simulate_command(&campaign, out, seed),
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
