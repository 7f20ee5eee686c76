//! The core's periodic timers in one table: when each is next due, how early it may run, and
//! the driver's wake-up time they give together.

/// The core's timers, by index into [`Timers`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Timer {
    /// The control cycle.
    Cycle = 0,
    /// Our HEARTBEAT, once a second.
    Heartbeat = 1,
    /// DEBUG_VECT and NAMED_VALUE_FLOAT telemetry.
    Telemetry = 2,
}

/// One periodic timer.
#[derive(Debug, Clone, Copy)]
struct Periodic {
    next_s: f64,
    period_s: f64,
    /// It runs when polled within this long of its tick, before or after; the driver is woken
    /// this long after the tick at the latest.
    window_s: f64,
}

/// Every timer of the core.
#[derive(Debug, Clone)]
pub struct Timers([Periodic; 3]);

/// A cycle runs when the driver polls within this fraction of a period of its tick, before
/// or after: a driver that polls on every event (the shell does) then runs the cycle right
/// after a sample arrives, with the freshest data and without a timer wake-up of its own
/// (at 200 Hz, wake-ups are most of the daemon's CPU time). The cadence is kept on average;
/// without samples the cycle runs half a period late.
pub const CYCLE_WINDOW: f64 = 0.5;

impl Timers {
    /// All due at `now_s` (the first cycle, heartbeat and telemetry go out at once).
    pub fn new(now_s: f64, cycle_hz: f64, telemetry_hz: f64) -> Self {
        let at = |period_s: f64, window_s: f64| Periodic {
            next_s: now_s,
            period_s,
            window_s,
        };
        Self([
            at(1.0 / cycle_hz, CYCLE_WINDOW / cycle_hz),
            at(1.0, 0.0),
            at(1.0 / telemetry_hz, 0.0),
        ])
    }

    /// Whether `timer` runs at `now_s`; if so its next tick is set.
    pub fn fire(&mut self, timer: Timer, now_s: f64) -> bool {
        let t = &mut self.0[timer as usize];
        if now_s >= t.next_s - t.window_s {
            t.next_s = advance(t.next_s, t.period_s, now_s);
            true
        } else {
            false
        }
    }

    /// The period of `timer`, s.
    pub fn period_s(&self, timer: Timer) -> f64 {
        self.0[timer as usize].period_s
    }

    /// When the driver must poll again at the latest.
    pub fn deadline_s(&self) -> f64 {
        self.0
            .iter()
            .map(|t| t.next_s + t.window_s)
            .fold(f64::INFINITY, f64::min)
    }
}

/// The next tick of a periodic timer, skipping ticks missed while the driver was late.
fn advance(due: f64, period: f64, now_s: f64) -> f64 {
    let next = due + period;
    if next > now_s { next } else { now_s + period }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_timer_fires_once_per_tick_and_skips_missed_ticks() {
        let mut t = Timers::new(0.0, 100.0, 10.0);
        assert!(t.fire(Timer::Heartbeat, 0.0));
        assert!(!t.fire(Timer::Heartbeat, 0.5));
        assert!(t.fire(Timer::Heartbeat, 3.2), "late by two ticks");
        assert!(
            !t.fire(Timer::Heartbeat, 3.9),
            "the missed ticks are not made up"
        );
        assert!(t.fire(Timer::Heartbeat, 4.2));
    }

    #[test]
    fn the_cycle_runs_within_half_a_period_of_its_tick() {
        let mut t = Timers::new(0.0, 100.0, 10.0);
        assert!(t.fire(Timer::Cycle, 0.0));
        assert!(!t.fire(Timer::Cycle, 0.0049));
        assert!(t.fire(Timer::Cycle, 0.0051), "early, inside the window");
        assert!(t.fire(Timer::Telemetry, 0.0));
        assert!(t.fire(Timer::Heartbeat, 0.0));
        // Next: cycle at 0.02 (+0.005 window), telemetry at 0.1, heartbeat at 1.0.
        assert!((t.deadline_s() - 0.025).abs() < 1e-12, "{}", t.deadline_s());
    }
}
