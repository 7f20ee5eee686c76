//! `aadc sim`: the daemon's core flown on the built-in SITL faster than real time, with the
//! paper's figures of merit, its figures and a report.
//!
//! `trace` is what a run records, `metrics` what it scores, `figures` and `report` how it is
//! shown, `output` where it is written.

pub mod daemon;
pub mod describe;
pub mod diagnosis;
pub mod figures;
pub mod mav_wire;
pub mod metrics;
pub mod output;
pub mod progress;
pub mod recorder;
pub mod report;
pub mod runner;
pub mod servo_bus;
pub mod sweep;
pub mod targets;
pub mod trace;
pub mod vehicle;

/// How the daemon flies a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Mode {
    /// The control group: `AADC_ENABLE = 0`, the arm held at its pose.
    NoSwing,
    /// The experimental group: the swing enabled.
    Aadc,
}

impl Mode {
    /// The name used on the command line, in `metrics.json` and as a directory name.
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::NoSwing => "no-swing",
            Mode::Aadc => "aadc",
        }
    }
}
