//! Progress bars on standard error.

use indicatif::{ProgressBar, ProgressStyle};

/// One bar for a run of phases (sensors, perception, mapping, …), each with its own count.
pub struct PhaseBar {
    pub bar: ProgressBar,
    /// The width of the phase's name.
    width: usize,
}

/// What a phase counts, by the last word of its name.
fn unit(phase: &str) -> &'static str {
    match phase.rsplit(' ').next().unwrap_or(phase) {
        "perception" | "simulate" => "frames",
        "mapping" => "sensor samples",
        "detect" => "images",
        _ => "",
    }
}

impl PhaseBar {
    pub fn new(width: usize) -> PhaseBar {
        let phases = PhaseBar {
            bar: ProgressBar::new(0),
            width,
        };
        phases.bar.set_style(phases.style(None));
        phases
    }

    /// A spinner for a phase of unknown length, else a bar counting `unit`.
    fn style(&self, unit: Option<&str>) -> ProgressStyle {
        let width = self.width;
        let template = match unit {
            None => format!("{{prefix:>{width}}} {{spinner}} {{elapsed}}"),
            Some(unit) => {
                format!("{{prefix:>{width}}} [{{bar:30}}] {{pos}}/{{len}} {unit}  ETA {{eta}}")
            }
        };
        ProgressStyle::with_template(&template)
            .expect("a valid template")
            .progress_chars("=> ")
    }

    /// Progress of `phase`; a new phase restarts the bar (and its ETA). A phase of unknown length
    /// (`total` 0) shows a spinner and the time it has taken, not a full bar.
    pub fn show(&self, phase: &str, done: u64, total: u64) {
        let new_phase = self.bar.prefix() != phase;
        let restyle = new_phase || (self.bar.length() == Some(0)) != (total == 0);
        if new_phase {
            self.bar.reset();
        }
        // The count before the name and the style, so that no drawing mixes two phases.
        self.bar.set_length(total);
        self.bar.set_position(done);
        if new_phase {
            self.bar.set_prefix(phase.to_string());
        }
        if restyle {
            self.bar
                .set_style(self.style((total > 0).then(|| unit(phase))));
        }
        if total == 0 {
            self.bar.tick();
        }
    }
}

/// A bar counting camera frames.
pub fn frame_bar(prefix: &str, total: u64) -> ProgressBar {
    let bar = ProgressBar::new(total).with_style(
        ProgressStyle::with_template("{prefix:>12} [{bar:30}] {pos}/{len} frames  ETA {eta}")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    bar.set_prefix(prefix.to_string());
    bar
}
