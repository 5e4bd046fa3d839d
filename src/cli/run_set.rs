//! The output set of a perceiving command (`map`, `localize`): the observations written first,
//! so that a back-end that fails after minutes of perception does not lose them.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use vinept::output::set::OutputSet;
use vinept::perception::observations::{self, Observation};
use vinept::pipeline::Front;

/// Writes `observations.csv` into the set when the front-end perceived them (a run from an
/// earlier `observations.csv` writes none); returns what it wrote.
pub fn write_observations(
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
pub fn commit_or_keep<R>(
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
