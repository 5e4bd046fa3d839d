//! An output folder written as a set: every file goes into a staging folder beside it
//! (`.<name>.partial`), which replaces the folder in one step at the end. A reader sees the old
//! set or the new one, never a mix; a run that fails leaves the old set as it was. A run killed
//! by SIGINT or SIGTERM removes its staging folder ([`crate::files::temporary`]); one killed by
//! SIGKILL leaves it, and the next run into the same folder removes it.

use std::path::{Path, PathBuf};

use crate::files::temporary::Temporary;

#[derive(Debug, thiserror::Error)]
pub enum SetError {
    #[error("{}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: holds files that are not a vinept output set (no {marker}): choose a new or empty folder for --out", dir.display())]
    NotASet { dir: PathBuf, marker: &'static str },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> SetError + '_ {
    move |source| SetError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// The report every map run writes; it marks a folder as a set this module wrote (and may replace).
pub const RUN_REPORT: &str = "run_report.json";
const MARKER: &str = RUN_REPORT;

pub struct OutputSet {
    out: PathBuf,
    staging: PathBuf,
    /// Removes the staging folder on SIGINT or SIGTERM until the set is committed or kept.
    temporary: Option<Temporary>,
}

fn beside(out: &Path, suffix: &str) -> PathBuf {
    let name = out
        .file_name()
        .map_or_else(|| "out".into(), |n| n.to_string_lossy().into_owned());
    out.with_file_name(format!(".{name}.{suffix}"))
}

impl OutputSet {
    /// Checks before any work that `out` can be replaced: it is absent, empty, or an earlier set
    /// (it holds `run_report.json`), and its parent takes a new folder.
    pub fn begin(out: &Path) -> Result<OutputSet, SetError> {
        if out.exists() {
            let mut entries = std::fs::read_dir(out).map_err(io(out))?;
            let earlier_set = out.join(MARKER).is_file();
            if !earlier_set && entries.next().is_some() {
                return Err(SetError::NotASet {
                    dir: out.to_path_buf(),
                    marker: MARKER,
                });
            }
            // Replacing the folder removes the old files: that needs write access to it.
            let probe = tempfile::NamedTempFile::new_in(out).map_err(io(out))?;
            drop(probe);
        }
        let parent = out
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        std::fs::create_dir_all(parent).map_err(io(parent))?;
        let staging = beside(out, "partial");
        if staging.exists() {
            // Left by a run that was killed outright.
            std::fs::remove_dir_all(&staging).map_err(io(&staging))?;
        }
        std::fs::create_dir(&staging).map_err(io(&staging))?;
        let temporary = Some(Temporary::new(&staging));
        Ok(OutputSet {
            out: out.to_path_buf(),
            staging,
            temporary,
        })
    }

    /// Where the set's files are written until [`OutputSet::commit`].
    pub fn dir(&self) -> &Path {
        &self.staging
    }

    /// The path a staged file will have once the set is committed.
    pub fn final_path(&self, staged_file: &Path) -> PathBuf {
        staged_file
            .strip_prefix(&self.staging)
            .map_or_else(|_| staged_file.to_path_buf(), |rel| self.out.join(rel))
    }

    /// Puts the staged set in place of `out` in one step, then removes the old set.
    pub fn commit(mut self) -> Result<(), SetError> {
        // Held through the swap: a signal waits for it, and then finds the set whole.
        let temporary = self.temporary.take().expect("a set is committed once");
        let _held = temporary.hold();
        sync_dir(&self.staging).map_err(io(&self.staging))?;
        if !self.out.exists() {
            std::fs::rename(&self.staging, &self.out).map_err(io(&self.out))?;
        } else if exchange(&self.staging, &self.out).is_err() {
            // A file system without RENAME_EXCHANGE: two renames, with a moment between them
            // when `out` is absent (never a mix).
            let old = beside(&self.out, "old");
            if old.exists() {
                std::fs::remove_dir_all(&old).map_err(io(&old))?;
            }
            std::fs::rename(&self.out, &old).map_err(io(&self.out))?;
            std::fs::rename(&self.staging, &self.out).map_err(io(&self.out))?;
            std::fs::remove_dir_all(&old).map_err(io(&old))?;
        } else {
            // The staging name now holds the old set.
            std::fs::remove_dir_all(&self.staging).map_err(io(&self.staging))?;
        }
        Ok(())
    }

    /// A run that failed after costly work: its staged files are kept as `.<name>.incomplete`
    /// beside `out` (the old set stays as it was), and that folder is returned.
    pub fn keep_incomplete(mut self) -> Result<PathBuf, SetError> {
        let kept = beside(&self.out, "incomplete");
        let temporary = self.temporary.take().expect("a set is kept once");
        let _held = temporary.hold();
        if kept.exists() {
            std::fs::remove_dir_all(&kept).map_err(io(&kept))?;
        }
        std::fs::rename(&self.staging, &kept).map_err(io(&kept))?;
        Ok(kept)
    }
}

impl Drop for OutputSet {
    fn drop(&mut self) {
        if self.temporary.is_some() {
            let _ = std::fs::remove_dir_all(&self.staging);
        }
    }
}

fn sync_dir(dir: &Path) -> std::io::Result<()> {
    std::fs::File::open(dir)?.sync_all()
}

/// Swaps two paths atomically (Linux `renameat2(RENAME_EXCHANGE)`).
fn exchange(a: &Path, b: &Path) -> std::io::Result<()> {
    use std::os::unix::ffi::OsStrExt;
    let c =
        |p: &Path| std::ffi::CString::new(p.as_os_str().as_bytes()).map_err(std::io::Error::other);
    let (a, b) = (c(a)?, c(b)?);
    // SAFETY: both are NUL-terminated paths that outlive the call.
    let rc = unsafe {
        libc::renameat2(
            libc::AT_FDCWD,
            a.as_ptr(),
            libc::AT_FDCWD,
            b.as_ptr(),
            libc::RENAME_EXCHANGE,
        )
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(set: &OutputSet, name: &str, text: &str) {
        std::fs::write(set.dir().join(name), text).unwrap();
    }

    #[test]
    fn a_set_replaces_the_old_one_whole_and_leaves_nothing_beside_it() {
        let parent = tempfile::tempdir().unwrap();
        let out = parent.path().join("map");
        let set = OutputSet::begin(&out).unwrap();
        write(&set, MARKER, "1");
        write(&set, "a.csv", "first");
        assert!(!out.exists(), "nothing in place before the commit");
        set.commit().unwrap();
        let set = OutputSet::begin(&out).unwrap();
        write(&set, MARKER, "2");
        assert_eq!(
            std::fs::read_to_string(out.join("a.csv")).unwrap(),
            "first",
            "the old set stays until the commit"
        );
        set.commit().unwrap();
        assert!(
            !out.join("a.csv").exists(),
            "a file the new set lacks is gone with the old set"
        );
        assert_eq!(std::fs::read_to_string(out.join(MARKER)).unwrap(), "2");
        let names: Vec<_> = std::fs::read_dir(parent.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("map")]);
    }

    #[test]
    fn a_failed_run_keeps_the_old_set_and_its_costly_files_apart() {
        let parent = tempfile::tempdir().unwrap();
        let out = parent.path().join("map");
        std::fs::create_dir(&out).unwrap();
        std::fs::write(out.join(MARKER), "old").unwrap();
        let set = OutputSet::begin(&out).unwrap();
        write(&set, "observations.csv", "costly");
        let kept = set.keep_incomplete().unwrap();
        assert_eq!(
            std::fs::read_to_string(kept.join("observations.csv")).unwrap(),
            "costly"
        );
        assert_eq!(std::fs::read_to_string(out.join(MARKER)).unwrap(), "old");
        // Dropped without a commit: the staging folder goes.
        drop(OutputSet::begin(&out).unwrap());
        assert!(!beside(&out, "partial").exists());
    }

    #[test]
    fn a_folder_of_other_files_is_never_replaced() {
        let parent = tempfile::tempdir().unwrap();
        std::fs::write(parent.path().join("thesis.tex"), "years of work").unwrap();
        let err = OutputSet::begin(parent.path()).err().unwrap().to_string();
        assert!(
            err.contains("holds files that are not a vinept output set"),
            "{err}"
        );
    }
}
