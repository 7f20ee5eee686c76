//! A progress bar on the terminal for runs that take more than a second of wall time; nothing
//! when standard error is not a terminal (indicatif's stderr target hides itself then).

use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// Shown only once a run has taken this long, so quick runs print nothing.
const SHOW_AFTER: Duration = Duration::from_secs(1);

pub struct Progress {
    bar: ProgressBar,
    started: Instant,
    shown: bool,
}

impl Progress {
    /// A bar for `label` going to `total_s` simulated seconds; hidden until [`SHOW_AFTER`].
    pub fn new(label: &str, total_s: f64) -> Self {
        let bar =
            ProgressBar::with_draw_target(Some(millis(total_s)), ProgressDrawTarget::hidden());
        bar.set_style(
            ProgressStyle::with_template("{prefix:>9} [{bar:40}] {msg} simulated, {elapsed} wall")
                .expect("the template is valid")
                .progress_chars("=> "),
        );
        bar.set_prefix(label.to_string());
        Self {
            bar,
            started: Instant::now(),
            shown: false,
        }
    }

    /// Reports `done_s` simulated seconds of `total_s`.
    pub fn set(&mut self, done_s: f64, total_s: f64) {
        if !self.shown && self.started.elapsed() >= SHOW_AFTER {
            self.bar.set_draw_target(ProgressDrawTarget::stderr());
            self.shown = true;
        }
        if self.shown {
            self.bar.set_position(millis(done_s));
            self.bar.set_message(format!("{done_s:.1}/{total_s:.1} s"));
        }
    }

    pub fn finish(self) {
        self.bar.finish_and_clear();
    }
}

fn millis(s: f64) -> u64 {
    (s.max(0.0) * 1000.0).round() as u64
}
