//! `vinept eval ablation`: the paper's Fig. 5.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use vinept::config::Config;
use vinept::eval::ablation::{ablate_campaign, table, write_summary};
use vinept::pipeline::Front;

use crate::cli::args::{campaign_name, ModelArgs};
use crate::cli::progress::frame_bar;

/// The paper's ablation (Fig. 5): per campaign one perception pass, then the back-end
/// without and with the base reference point (rd) and the deferred commitment with MAD
/// rejection (rc), each map scored against the ground truth. Writes per campaign
/// DIR/<campaign>/observations.csv (reused instead of perception when there) and per
/// configuration DIR/<campaign>/<configuration>/ (the map files, map.png), then
/// DIR/table.md, DIR/table.json and DIR/ablation.png (box plots of the per-pole errors).
#[derive(clap::Args)]
pub struct Args {
    /// Campaigns (.mcap, .bag, rosbag2 directories), e.g. February and August.
    #[arg(required = true)]
    campaigns: Vec<PathBuf>,
    /// Ground-truth landmarks, once per campaign in their order (default: <campaign>_gt.geojson
    /// beside each campaign).
    #[arg(long, value_name = "GEOJSON")]
    gt: Vec<PathBuf>,
    /// Output folder.
    #[arg(long, value_name = "DIR", default_value = "out/eval_ablation")]
    out: PathBuf,
    /// (Not needed for campaigns whose observations are reused.)
    #[command(flatten)]
    pub(crate) model: ModelArgs,
}

pub fn run(config: &Config, args: Args) -> Result<()> {
    let Args {
        campaigns,
        gt,
        out,
        model,
    } = args;
    if !gt.is_empty() && gt.len() != campaigns.len() {
        bail!("--gt given {} times for {} campaigns: give it once per campaign, in their order, or not at all", gt.len(), campaigns.len());
    }
    let names: Vec<String> = campaigns.iter().map(|p| campaign_name(p)).collect();
    if let Some(twice) = names
        .iter()
        .enumerate()
        .find_map(|(i, n)| names[..i].contains(n).then_some(n))
    {
        bail!("two campaigns share the name {twice:?}: their outputs would overwrite each other in {}", out.display());
    }
    let bar = frame_bar("perception", 0);
    let progress = |phase: &'static str, done: u64, total: u64| {
        if phase == "perception" {
            bar.set_length(total);
            bar.set_position(done);
        }
    };
    let mut results = Vec::new();
    for (k, (path, name)) in campaigns.iter().zip(&names).enumerate() {
        let dir = out.join(name);
        let earlier = dir.join(vinept::perception::observations::FILE);
        let front = if earlier.is_file() {
            bar.suspend(|| {
                println!(
                    "{name}: reusing {} of an earlier run instead of running perception",
                    earlier.display()
                )
            });
            Front::Observations(earlier)
        } else {
            let perception = model.resolve()?;
            Front::Model {
                model: perception.model,
                library: perception.library,
            }
        };
        let gt_path = gt
            .get(k)
            .cloned()
            .unwrap_or_else(|| path.with_file_name(format!("{name}_gt.geojson")));
        let result = ablate_campaign(config, path, &gt_path, &front, &dir, &progress)
            .with_context(|| format!("the ablation of {}", path.display()))?;
        bar.suspend(|| {
            println!(
                "{name}: four maps from {} in {}/",
                result.front_end,
                dir.display()
            )
        });
        results.push(result);
    }
    bar.finish_and_clear();
    let files = write_summary(&out, config, &results)?;
    print!("{}", table(&results));
    for f in &files {
        println!("  wrote {}", f.display());
    }
    Ok(())
}
