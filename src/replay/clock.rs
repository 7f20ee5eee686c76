//! The replay's clock: each record's arrival time, less the steps of the recorder's clock.
//! A tlog's times are the recording machine's wall clock, and that clock jumps: a ground
//! station's user changes it, NTP sets a companion's clock (a Raspberry Pi without a real-time
//! clock boots at its last shutdown's time and jumps by days when it syncs). Replayed as
//! recorded, a jump back would feed the rest of the flight at one instant, and a jump forward
//! would run the daemon through hours of silence.
//!
//! The autopilot's own time since boot (`time_boot_ms`, `time_usec`) does not jump, so it tells
//! a clock step from a real silence (a lost link) and measures the step: across a jump, a
//! sender whose boot time advanced much less (or more) than its arrival time says by how much
//! the recorder's clock stepped. A jump back is a step whatever the senders say (time does not
//! run backwards): where none tells, the replay goes on from the time before it.
//!
//! Pure: frames in, times out.

use mavlink::dialects::ardupilotmega::MavMessage;

use super::input::Frame;

/// An arrival gap longer than this is judged against the senders' boot times, s.
pub const GAP_S: f64 = 2.0;
/// How far the arrival and boot clocks may disagree across a gap before it is a clock step, s
/// (a ground station's arrival times carry its link's and its own scheduling delays).
const STEP_TOLERANCE_S: f64 = 1.0;
/// A step back shorter than this is records written out of order, not a clock change, s.
const REORDER_S: f64 = 0.5;

/// The autopilot's time since boot a message carries, s (only the fields that count from
/// boot on PX4 and ArduPilot alike, and do not wrap within a flight).
pub fn boot_time_s(message: &MavMessage) -> Option<f64> {
    let ms = |v: u32| f64::from(v) * 1e-3;
    match message {
        MavMessage::ATTITUDE(m) => Some(ms(m.time_boot_ms)),
        MavMessage::ATTITUDE_QUATERNION(m) => Some(ms(m.time_boot_ms)),
        MavMessage::SYSTEM_TIME(m) => Some(ms(m.time_boot_ms)),
        MavMessage::GLOBAL_POSITION_INT(m) => Some(ms(m.time_boot_ms)),
        MavMessage::LOCAL_POSITION_NED(m) => Some(ms(m.time_boot_ms)),
        MavMessage::HIGHRES_IMU(m) => Some(m.time_usec as f64 * 1e-6),
        _ => None,
    }
}

/// A step of the recorder's clock the replay took out.
#[derive(Debug, Clone, PartialEq)]
pub struct ClockStep {
    /// The first record after the step: its byte offset.
    pub offset: usize,
    /// Replay time at the step, s.
    pub at_s: f64,
    /// How far the recorder's clock stepped, s (negative: back).
    pub by_s: f64,
}

/// A silence in the recording, replayed as it was (the daemon sees its streams stop).
#[derive(Debug, Clone, PartialEq)]
pub struct Gap {
    pub offset: usize,
    pub at_s: f64,
    pub len_s: f64,
}

/// The replay times of `frames` and what was made of their arrival times.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Clock {
    /// Each frame's replay time, s from the first frame's arrival; never decreasing.
    pub times_s: Vec<f64>,
    pub steps: Vec<ClockStep>,
    pub gaps: Vec<Gap>,
    /// Records that came a little earlier than the one before (written out of order); they
    /// are replayed at the time before.
    pub reordered: usize,
}

/// Per sender, its last boot time and the replay time it came at.
type BootSeen = Vec<((u32, u8), f64, f64)>;

/// How far the arrival clock ran ahead of the boot clock between the last boot time each
/// sender sent before frame `i` (in `seen`) and the first it sends from `i` on; `t_of` maps a
/// frame's arrival to the replay clock before this gap's correction. `None`: no sender tells.
fn lead_over_boot(
    frames: &[Frame],
    i: usize,
    seen: &BootSeen,
    t_of: impl Fn(&Frame) -> f64,
) -> Option<f64> {
    frames[i..].iter().find_map(|f| {
        let b = boot_time_s(&f.message)?;
        let sender = (f.header.system_id, f.header.component_id);
        let &(_, b0, t0) = seen.iter().find(|s| s.0 == sender)?;
        // A reboot restarts the boot clock, and one that stands still (a ground station's
        // SYSTEM_TIME without a boot time) is none: neither tells.
        (b > b0).then(|| (t_of(f) - t0) - (b - b0))
    })
}

/// The replay clock for `frames` in file order.
pub fn of(frames: &[Frame]) -> Clock {
    let mut clock = Clock::default();
    let Some(first) = frames.first() else {
        return clock;
    };
    let t0 = first.unix_us;
    let arrival = |f: &Frame| (f.unix_us as f64 - t0 as f64) * 1e-6;
    let mut shift_s = 0.0;
    let mut now_s = 0.0;
    let mut seen: BootSeen = Vec::new();
    for (i, f) in frames.iter().enumerate() {
        let mut t = arrival(f) + shift_s;
        let back = now_s - t > REORDER_S;
        if back || i > 0 && t - now_s > GAP_S {
            let shift = shift_s;
            let lead = lead_over_boot(frames, i, &seen, |g| arrival(g) + shift)
                .filter(|lead| lead.abs() > STEP_TOLERANCE_S);
            // Without a boot time to tell, a step back goes on from the time before it.
            if let Some(by_s) = lead.or(back.then_some(t - now_s)) {
                clock.steps.push(ClockStep {
                    offset: f.offset,
                    at_s: now_s,
                    by_s,
                });
                shift_s -= by_s;
                t = (t - by_s).max(now_s);
            }
            if t - now_s > GAP_S {
                // What is left of a forward jump was silence.
                clock.gaps.push(Gap {
                    offset: f.offset,
                    at_s: now_s,
                    len_s: t - now_s,
                });
            }
        } else if t < now_s {
            clock.reordered += 1;
            t = now_s;
        }
        if let Some(b) = boot_time_s(&f.message).filter(|b| *b > 0.0) {
            let sender = (f.header.system_id, f.header.component_id);
            match seen.iter_mut().find(|s| s.0 == sender) {
                Some(s) => (s.1, s.2) = (b, t),
                None => seen.push((sender, b, t)),
            }
        }
        now_s = t;
        clock.times_s.push(t);
    }
    clock
}

#[cfg(test)]
mod tests;
