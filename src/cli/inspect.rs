//! `vinept inspect`: what a campaign holds.

use std::path::PathBuf;

use anyhow::Result;
use vinept::config::Config;
use vinept::io::inspect::{inspect, InspectOptions};
use vinept::io::Campaign;

use super::args::TopicArgs;

/// Show what a campaign holds: format, duration, per topic the type, count, rate, largest gap
/// and the role vinept gives it, and warnings for the pipeline.
#[derive(clap::Args)]
pub struct Args {
    /// An .mcap file, a ROS1 .bag, or a rosbag2 directory (or one of its .db3 files).
    campaign: PathBuf,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    topics: TopicArgs,
}

pub fn run(config: &Config, args: Args) -> Result<()> {
    let options = InspectOptions {
        overrides: args.topics.overrides(config),
        gnss_fix_within: config.input.gnss_fix_within,
        min_imu_rate: config.input.min_imu_rate,
        stream: config.input.stream(),
    };
    let mut campaign = Campaign::open_with(&args.campaign, &config.input.read_limits())?;
    let report = inspect(&mut campaign, &options)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{report}");
    }
    Ok(())
}
