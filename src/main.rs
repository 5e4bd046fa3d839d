//! `vinept`: arguments parsed (src/cli/), the command run, its error printed.

mod cli;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    // A reader that closes the pipe (`vinept inspect X | head -1`) ends the command quietly, as
    // it ends `cat`, instead of a panic in the next print.
    #[cfg(unix)]
    // SAFETY: restoring the default disposition of one signal before any thread is started.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    // Before any thread starts, so that every thread inherits the blocked signals.
    vinept::files::temporary::clean_up_on_termination();
    match cli::run(cli::Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // `{:#}` is the error and then each cause: every message states only its own part.
            eprintln!("vinept: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
