//! Progress bars on the terminal for runs that take more than a second of wall time; nothing
//! when standard error is not a terminal (indicatif's stderr target hides itself then).
//! One board holds a bar per run, so runs on parallel threads draw cleanly.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};

/// Shown only once the command has taken this long, so quick runs print nothing.
const SHOW_AFTER: Duration = Duration::from_secs(1);

/// The bars of one command.
#[derive(Clone)]
pub struct ProgressBoard {
    multi: MultiProgress,
    started: Instant,
    shown: Arc<AtomicBool>,
}

impl Default for ProgressBoard {
    fn default() -> Self {
        Self::new()
    }
}

impl ProgressBoard {
    pub fn new() -> Self {
        Self {
            multi: MultiProgress::with_draw_target(ProgressDrawTarget::hidden()),
            started: Instant::now(),
            shown: Arc::new(AtomicBool::new(false)),
        }
    }

    /// A bar for `label` going to `total_s` simulated seconds.
    pub fn bar(&self, label: &str, total_s: f64) -> RunProgress {
        let bar = self.multi.add(ProgressBar::new(millis(total_s)));
        bar.set_style(
            ProgressStyle::with_template("{prefix:>9} [{bar:40}] {msg} simulated, {elapsed} wall")
                .expect("the template is valid")
                .progress_chars("=> "),
        );
        bar.set_prefix(label.to_string());
        RunProgress {
            board: self.clone(),
            bar,
            total_s,
        }
    }

    /// A bar counting `total` cases of a campaign, with their rate.
    pub fn cases(&self, total: usize) -> CaseProgress {
        let bar = self.multi.add(ProgressBar::new(total as u64));
        bar.set_style(
            ProgressStyle::with_template(
                "{prefix:>9} [{bar:40}] {pos}/{len} cases, {per_sec}, {elapsed} wall, ETA {eta}",
            )
            .expect("the template is valid")
            .progress_chars("=> "),
        );
        bar.set_prefix("sweep");
        CaseProgress {
            board: self.clone(),
            bar,
        }
    }

    fn show_if_slow(&self) {
        if !self.shown.load(Ordering::Relaxed) && self.started.elapsed() >= SHOW_AFTER {
            self.shown.store(true, Ordering::Relaxed);
            self.multi.set_draw_target(ProgressDrawTarget::stderr());
        }
    }
}

/// One run's bar.
pub struct RunProgress {
    board: ProgressBoard,
    bar: ProgressBar,
    total_s: f64,
}

impl RunProgress {
    /// Reports `done_s` simulated seconds (of the pre-roll and the measured part together).
    pub fn set(&self, done_s: f64) {
        self.board.show_if_slow();
        self.bar.set_position(millis(done_s));
        self.bar
            .set_message(format!("{done_s:.1}/{:.1} s", self.total_s));
    }

    pub fn finish(self) {
        self.bar.finish_and_clear();
    }
}

/// A campaign's bar.
pub struct CaseProgress {
    board: ProgressBoard,
    bar: ProgressBar,
}

impl CaseProgress {
    /// One more case done.
    pub fn done(&self) {
        self.board.show_if_slow();
        self.bar.inc(1);
    }

    pub fn finish(self) {
        self.bar.finish_and_clear();
    }
}

fn millis(s: f64) -> u64 {
    (s.max(0.0) * 1000.0).round() as u64
}
