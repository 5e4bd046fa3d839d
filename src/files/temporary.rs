//! Temporary files and folders this process removes when SIGINT or SIGTERM ends it: an output
//! set's staging folder, a recording being written. (SIGKILL cannot be caught: its callers say
//! what they leave and who removes it.)

use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};

/// This process's temporary paths, for the signal thread.
static TEMPORARY: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

fn registry() -> MutexGuard<'static, Vec<PathBuf>> {
    // A poisoned lock still holds the list; the paths are all that matter.
    TEMPORARY.lock().unwrap_or_else(|e| e.into_inner())
}

/// A path removed on SIGINT or SIGTERM while this lives.
pub struct Temporary(PathBuf);

impl Temporary {
    pub fn new(path: &Path) -> Temporary {
        registry().push(path.to_path_buf());
        Temporary(path.to_path_buf())
    }

    /// Holds off the signal's clean-up while the guard lives (a swap in progress), then lets the
    /// path go unwatched.
    pub fn hold(self) -> impl Drop {
        struct Held(MutexGuard<'static, Vec<PathBuf>>, PathBuf);
        impl Drop for Held {
            fn drop(&mut self) {
                let path = std::mem::take(&mut self.1);
                self.0.retain(|p| p != &path);
            }
        }
        let path = std::mem::take(&mut std::mem::ManuallyDrop::new(self).0);
        Held(registry(), path)
    }
}

impl Drop for Temporary {
    fn drop(&mut self) {
        let path = &self.0;
        registry().retain(|p| p != path);
    }
}

fn remove(path: &Path) {
    // Renamed first: other threads, still writing, can no longer add files to a folder (their
    // paths name the old one), so the removal completes.
    let doomed = path.with_extension("removing");
    if std::fs::rename(path, &doomed).is_ok() {
        let _ = if doomed.is_dir() {
            std::fs::remove_dir_all(&doomed)
        } else {
            std::fs::remove_file(&doomed)
        };
    }
}

/// From now on SIGINT and SIGTERM remove this process's temporary paths before it ends (with
/// the shell's 128 + signal status). Call before any other thread starts, so that all of them
/// inherit the blocked signals and only the waiting thread receives them.
pub fn clean_up_on_termination() {
    // SAFETY: plain libc calls on a local, zero-initialised signal set.
    unsafe {
        let mut set: libc::sigset_t = std::mem::zeroed();
        libc::sigemptyset(&mut set);
        libc::sigaddset(&mut set, libc::SIGINT);
        libc::sigaddset(&mut set, libc::SIGTERM);
        if libc::pthread_sigmask(libc::SIG_BLOCK, &set, std::ptr::null_mut()) != 0 {
            return;
        }
        std::thread::spawn(move || {
            let mut signal = 0;
            if libc::sigwait(&set, &mut signal) == 0 {
                // Waits for a swap in progress: the set is then whole, old or new.
                for path in registry().iter() {
                    remove(path);
                }
                libc::_exit(128 + signal);
            }
        });
    }
}
