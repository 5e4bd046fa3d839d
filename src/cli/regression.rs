//! `vinept regression`: the campaigns of a regression file mapped, scored and held to limits.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use vinept::config::Config;
use vinept::regression::{run_campaign, table, RegressionOptions, RegressionSpec};

use super::args::ModelArgs;
use super::progress::PhaseBar;

/// The regression over a set of campaigns (campaigns/regression.toml: the four seasons):
/// each is simulated (or reused from --cache) or read as recorded, mapped with the model,
/// scored against its ground truth and held against the file's limits; fails with a table
/// naming every figure beyond its limit.
#[derive(clap::Args)]
pub struct Args {
    /// The regression file.
    #[arg(default_value = "campaigns/regression.toml")]
    spec: PathBuf,
    /// Run the file's full-size campaigns (`[[full]]`) instead of the short ones.
    #[arg(long)]
    full: bool,
    #[command(flatten)]
    pub(crate) model: ModelArgs,
    /// Where simulated recordings are kept and reused.
    #[arg(long, value_name = "DIR", default_value = "campaigns/generated")]
    cache: PathBuf,
    /// Each campaign's map outputs (observations.csv among them, for `vinept map --observations`)
    /// go to OUT/<name>/, the summary to OUT/regression.json.
    #[arg(long, value_name = "DIR", default_value = "out/regression")]
    out: PathBuf,
}

pub fn run(config: &Config, args: Args) -> Result<()> {
    let perception = args.model.resolve()?;
    let (spec_path, full) = (args.spec.as_path(), args.full);
    let options = RegressionOptions {
        model: perception.model,
        library: perception.library,
        cache: args.cache,
        out: args.out,
    };
    let spec = RegressionSpec::from_file(spec_path)?;
    let campaigns = if full { &spec.full } else { &spec.campaigns };
    if campaigns.is_empty() {
        bail!(
            "{}: no {} campaigns",
            spec_path.display(),
            if full { "[[full]]" } else { "[[campaign]]" }
        );
    }
    let phases = PhaseBar::new(28);
    let progress = |name: &str, phase: &'static str, done: u64, total: u64| {
        phases.show(&format!("{name} {phase}"), done, total)
    };
    let mut outcomes = Vec::new();
    for campaign in campaigns {
        let outcome = run_campaign(config, campaign, &options, &progress)
            .with_context(|| format!("regression campaign {:?}", campaign.name))?;
        phases.bar.suspend(|| {
            println!(
                "{}: {} {}, mapped and scored in {:.0} s",
                outcome.name,
                outcome.source,
                outcome.recording.display(),
                outcome.wall_s
            )
        });
        outcomes.push(outcome);
    }
    phases.bar.finish_and_clear();
    let checks: Vec<_> = outcomes.iter().flat_map(|o| o.checks.clone()).collect();
    let summary = options.out.join("regression.json");
    vinept::files::write_atomic(
        &summary,
        serde_json::to_string_pretty(
            &serde_json::json!({"spec": spec_path, "full": full, "campaigns": outcomes}),
        )?
        .as_bytes(),
    )
    .with_context(|| format!("writing {}", summary.display()))?;
    print!("{}", table(&checks));
    println!("  wrote {}", summary.display());
    let failed = checks.iter().filter(|c| !c.passed).count();
    if failed > 0 {
        bail!(
            "{failed} of {} figures beyond their limits in {}",
            checks.len(),
            spec_path.display()
        );
    }
    Ok(())
}
