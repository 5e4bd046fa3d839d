//! Progress bars on standard error.

use indicatif::{ProgressBar, ProgressStyle};

/// A bar for a run of phases, its prefix `width` wide: [`show_phase`] moves it.
pub fn phase_bar(width: usize) -> ProgressBar {
    let template = format!("{{prefix:>{width}}} [{{bar:30}}] {{pos}}/{{len}}  {{per_sec}}  ETA {{eta}}");
    ProgressBar::new(0).with_style(ProgressStyle::with_template(&template).expect("a valid template").progress_chars("=> "))
}

/// Progress of `phase`; a new phase restarts the bar (and its rate and ETA).
pub fn show_phase(bar: &ProgressBar, phase: &str, done: u64, total: u64) {
    if bar.prefix() != phase {
        bar.set_prefix(phase.to_string());
        bar.reset();
    }
    bar.set_length(total);
    bar.set_position(done);
}

/// A bar counting camera frames.
pub fn frame_bar(prefix: &str, total: u64) -> ProgressBar {
    let bar = ProgressBar::new(total).with_style(ProgressStyle::with_template("{prefix:>12} [{bar:30}] {pos}/{len} frames  {per_sec}  ETA {eta}").expect("a valid template").progress_chars("=> "));
    bar.set_prefix(prefix.to_string());
    bar
}
