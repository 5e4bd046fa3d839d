//! `vinept`: arguments parsed (src/cli/), the command run, its error printed.

mod cli;

use std::process::ExitCode;

use clap::Parser;

/// The error and its causes on one line, each cause once: the library's errors already name
/// their source in their own message (for callers that print only that), so a cause whose text
/// the line holds already is not repeated.
fn error_line(e: &anyhow::Error) -> String {
    e.chain().skip(1).fold(e.to_string(), |mut line, cause| {
        let cause = cause.to_string();
        if !line.contains(&cause) {
            line = format!("{line}: {cause}");
        }
        line
    })
}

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
            eprintln!("vinept: error: {}", error_line(&e));
            ExitCode::FAILURE
        }
    }
}
