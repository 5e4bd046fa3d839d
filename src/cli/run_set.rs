//! The output set of a perceiving command (`map`, `localize`): the observations written first,
//! so that a back-end that fails after minutes of perception does not lose them.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use vinept::config::Config;
use vinept::output::set::OutputSet;
use vinept::perception::observations::{self, Observation};
use vinept::pipeline::{perceive_campaign, Front, GnssNeed, Perceived, Progress};

use super::progress::PhaseBar;

/// What a perceiving command reads and where its set goes.
pub struct RunInput<'a> {
    pub config: &'a Config,
    pub campaign: &'a Path,
    pub topics: &'a vinept::io::Roles,
    pub front: &'a Front,
    pub gnss: GnssNeed,
    pub out: &'a Path,
    /// How the error of a failed back-end says to redo it from the kept observations.
    pub redo: &'a str,
}

/// A perceiving command from the campaign to the committed set: `begin`s the set (a folder
/// that cannot take it fails before the work), perceives with a progress bar, writes the
/// observations, runs `back_end` on them and `write`s its files into the set's folder; then
/// [`commit_or_keep`]. Returns the run and the files at their final paths.
pub fn perceive_into_set<R>(
    input: RunInput,
    back_end: impl FnOnce(Perceived, Progress) -> Result<R>,
    write: impl FnOnce(&Path, &R) -> Result<Vec<PathBuf>>,
) -> Result<(R, Vec<PathBuf>)> {
    let set = OutputSet::begin(input.out)?;
    let phases = PhaseBar::new(12);
    let progress = |phase: &'static str, done: u64, total: u64| phases.show(phase, done, total);
    let perceived = perceive_campaign(
        input.config,
        input.campaign,
        input.topics,
        input.front,
        input.gnss,
        &progress,
    )?;
    let mut files = write_observations(&set, input.front, &perceived.observations)?;
    let outcome = back_end(perceived, &progress).and_then(|run| {
        phases.bar.finish_and_clear();
        files.extend(write(set.dir(), &run)?);
        Ok((run, files))
    });
    phases.bar.finish_and_clear();
    commit_or_keep(set, input.out, input.front, outcome, input.redo)
}

/// Writes `observations.csv` into the set when the front-end perceived them (a run from an
/// earlier `observations.csv` writes none); returns what it wrote.
fn write_observations(
    set: &OutputSet,
    front: &Front,
    perceived: &[Observation],
) -> Result<Vec<PathBuf>> {
    if !matches!(front, Front::Model { .. }) {
        return Ok(Vec::new());
    }
    let path = set.dir().join(observations::FILE);
    vinept::files::write_atomic(&path, observations::to_csv(perceived).as_bytes())
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(vec![path])
}

/// Commits the set when `outcome` is Ok, with `files` at their final paths. When it failed
/// after the perception ran, the set's observations are kept in `.<name>.incomplete` and the
/// error says how to `redo` the back-end (e.g. "map them again") from them; `out` is unchanged.
fn commit_or_keep<R>(
    set: OutputSet,
    out: &Path,
    front: &Front,
    outcome: Result<(R, Vec<PathBuf>)>,
    redo: &str,
) -> Result<(R, Vec<PathBuf>)> {
    match outcome {
        Ok((run, files)) => {
            let files = files.iter().map(|f| set.final_path(f)).collect();
            set.commit()?;
            Ok((run, files))
        }
        Err(e) if matches!(front, Front::Model { .. }) => {
            let kept = set.keep_incomplete()?;
            let csv = kept.join(observations::FILE);
            Err(e.context(format!(
                "{} is unchanged; the observations are kept in {}: {redo} with --observations {}",
                out.display(),
                csv.display(),
                csv.display()
            )))
        }
        Err(e) => Err(e),
    }
}
