//! The command line: one module per command, each with its arguments and its run; the shared
//! argument groups in [`args`]. Every command reads the configuration first, so a bad file or
//! flag fails before any work starts.

mod args;
mod detect;
mod diff;
mod doctor;
mod eval;
mod inspect;
mod inventory;
mod localize;
mod map;
mod merge;
mod perceive;
mod preview;
mod progress;
mod regression;
mod run_set;
mod simulate;

use std::path::PathBuf;

use anyhow::Result;
use clap::{Parser, Subcommand};
use vinept::config::Config;

#[derive(Parser)]
#[command(
    name = "vinept",
    version,
    about = "Georeferenced maps of vine trunks and support poles from vineyard robot campaigns"
)]
pub struct Cli {
    /// Configuration file laid over the built-in defaults (see cli.toml in the repository).
    #[arg(long, global = true, value_name = "FILE")]
    config: Option<PathBuf>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    Inspect(inspect::Args),
    Simulate(simulate::Args),
    Preview(preview::Args),
    Perceive(perceive::Args),
    Detect(detect::Args),
    Map(map::Args),
    Localize(localize::Args),
    Inventory(inventory::Args),
    Diff(diff::Args),
    Merge(merge::Args),
    Eval(eval::Args),
    Regression(regression::Args),
    Doctor(doctor::Args),
}

impl Command {
    /// The model arguments of a command that runs the segmenter.
    fn model(&self) -> Option<&args::ModelArgs> {
        match self {
            Command::Perceive(a) => Some(&a.recording.model),
            Command::Map(a) => Some(&a.recording.model),
            Command::Localize(a) => Some(a.model()),
            Command::Detect(a) => Some(&a.model),
            Command::Regression(a) => Some(&a.model),
            Command::Eval(a) => a.model(),
            _ => None,
        }
    }
}

pub fn run(cli: Cli) -> Result<()> {
    let mut config = match &cli.config {
        Some(path) => Config::from_file(path)?,
        None => Config::default(),
    };
    // Flags that stand for configuration keys go into the one configuration before any work.
    if let Some(provider) = cli.command.model().and_then(|m| m.execution_provider) {
        config.perception.execution_provider = provider;
    }
    match cli.command {
        Command::Inspect(args) => inspect::run(&config, args),
        Command::Simulate(args) => simulate::run(&config, args),
        Command::Preview(args) => preview::run(&config, args),
        Command::Perceive(args) => perceive::run(&config, args),
        Command::Detect(args) => detect::run(&config, args),
        Command::Map(args) => map::run(config, args),
        Command::Localize(args) => localize::run(&config, args),
        Command::Inventory(args) => inventory::run(&config, args),
        Command::Diff(args) => diff::run(&config, args),
        Command::Merge(args) => merge::run(&config, args),
        Command::Eval(args) => eval::run(&config, args),
        Command::Regression(args) => regression::run(&config, args),
        Command::Doctor(args) => doctor::run(&config, args),
    }
}
