//! `aadc replay`: a recorded autopilot stream (a `.tlog`) fed through the daemon's core
//! offline, in the recording's own time, to see what the daemon would have done with other
//! parameters: the typical use is to fly with `AADC_ENABLE = 0`, then replay with the swing on
//! and other gains.
//!
//! `input` decodes the tlog, `census` says who sent what in it, `clock` takes the recorder's
//! clock steps out of its arrival times, `drive` runs the core over it (pure: frames in, cycle
//! records out, no clock but the recording's), `output` writes the trace, figures and report.
//! Only `output` and [`input::read`] touch files.

pub mod census;
pub mod clock;
pub mod drive;
pub mod input;
pub mod output;
pub mod synth;

#[cfg(test)]
mod tests;
