//! `vinept preview`: what the simulated camera sees at one moment.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use vinept::config::Config;
use vinept::sim::campaign::CampaignSpec;

/// Render what the camera of each campaign sees at one moment of its traverse — colour,
/// measured depth and ground-truth masks, a row per campaign — into one PNG contact sheet.
#[derive(clap::Args)]
pub struct Args {
    /// Campaign files; none: the built-in default campaign.
    campaigns: Vec<PathBuf>,
    /// Seconds into the traverse.
    #[arg(long, default_value_t = 30.0)]
    at: f64,
    /// The PNG to write.
    #[arg(long, value_name = "FILE", default_value = "preview.png")]
    out: PathBuf,
}

pub fn run(config: &Config, args: Args) -> Result<()> {
    let Args { campaigns, at, out } = args;
    let specs = if campaigns.is_empty() {
        vec![CampaignSpec::default()]
    } else {
        campaigns
            .iter()
            .map(|p| CampaignSpec::from_file(p))
            .collect::<Result<_, _>>()?
    };
    if specs.iter().any(|s| {
        (s.camera.width, s.camera.height) != (specs[0].camera.width, specs[0].camera.height)
    }) {
        bail!("the campaigns' cameras differ in size; preview them one at a time");
    }
    let sheet = vinept::sim::preview::contact_sheet(&specs, at, &config.ground_truth)?;
    let mut png = Vec::new();
    sheet
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .context("encoding the PNG")?;
    vinept::files::write_atomic(&out, &png)
        .with_context(|| format!("writing {}", out.display()))?;
    let names: Vec<&str> = specs.iter().map(|s| s.name.as_str()).collect();
    println!(
        "wrote {} (rows: {}; columns: colour, measured depth, ground-truth masks)",
        out.display(),
        names.join(", ")
    );
    Ok(())
}
