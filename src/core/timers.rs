//! The core's periodic timers in one table: when each is next due, how early it may run, and
//! the driver's wake-up time they give together.
//!
//! Wake-ups are most of the daemon's CPU time at 200 Hz, so the timers that only send (the
//! heartbeat, the telemetry) have a window of a cycle period on either side of their tick
//! ([`RIDE_WINDOW_PERIODS`]): they run on the wake-up of a cycle (or of any message) that falls
//! in it, and wake the driver themselves only at its end, which a running cycle never lets
//! come. Their ticks stay on their grid, so their rates are kept exactly on average.

use super::control::CycleTrigger;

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
pub struct Timers {
    timers: [Periodic; 3],
    /// When the last control cycle ran.
    last_cycle_s: Option<f64>,
}

/// A cycle may run within this fraction of a period of its tick, before or after, on any
/// poll: while no sample stream is there to follow, and at the window's end without its
/// sample.
pub const CYCLE_WINDOW: f64 = 0.5;

/// While the rate source streams, each cycle follows its sample: the first poll after a sample
/// has come runs it, from this fraction of a period before its tick ([`CycleTrigger`]), and
/// the next tick is a period after it. A driver that polls on every event (the shell does)
/// runs the cycle right on the sample's arrival, with the freshest data and without a timer
/// wake-up of its own (at 200 Hz, wake-ups are most of the daemon's CPU time), and other
/// messages do not run it without its sample. The tick only says when to stop waiting for a
/// sample: half a period after it, the cycle runs without one. A stream whose samples come
/// late, early or in bursts (a loaded autopilot, link or host) is followed as it comes; only a
/// sample less than a fifth of a period after the cycle before waits, at most that long, and
/// each cycle's step is the time since the last, so a burst moves the arm no faster.
///
/// Why a sample right after a cycle is held, rather than run or superseded: running its cycle
/// at once would not get its goals out sooner, because they wait on the half-duplex bus behind
/// the previous cycle's read (its replies and the guard after them, about 2 ms at 1 Mbaud),
/// and it would run a cycle per sample however close they come, more than the rate from a
/// bursting link; superseding it (no cycle until the next sample) would make it wait a whole
/// period. Held, it waits at most a fifth of a period (1 ms at 200 Hz), about the bus turn it
/// would wait anyway, and cycles stay at least that far apart. Samples that come that close
/// are the autopilot's or the link's bursts: an autopilot's stream on a steady clock does not
/// send them (aadc-sitl re-phases a late stream as PX4 does), so at the stream's rate every
/// sample runs its cycle on arrival.
pub const CYCLE_SAMPLE_EARLY: f64 = 0.8;

/// The longest step a cycle takes, in periods: after a gap the arm moves on no further than
/// this.
pub const CYCLE_MAX_STEP: f64 = 2.0;

/// The window of the heartbeat and telemetry timers, in cycle periods, on either side of
/// their tick: wide enough that a cycle (one a period while the samples come, or on its own
/// ticks without them) always falls in it. Never more than a quarter of the timer's own period
/// ([`ride_window_s`]), so that two runs of it are at least half its period apart.
pub const RIDE_WINDOW_PERIODS: f64 = 1.0;

/// The window of a timer of `period_s` that rides on the cycles of `cycle_hz`.
fn ride_window_s(period_s: f64, cycle_hz: f64) -> f64 {
    (RIDE_WINDOW_PERIODS / cycle_hz).min(0.25 * period_s)
}

impl Timers {
    /// All due at `now_s` (the first cycle, heartbeat and telemetry go out at once).
    pub fn new(now_s: f64, cycle_hz: f64, telemetry_hz: f64) -> Self {
        let at = |period_s: f64, window_s: f64| Periodic {
            next_s: now_s,
            period_s,
            window_s,
        };
        Self {
            timers: [
                at(1.0 / cycle_hz, CYCLE_WINDOW / cycle_hz),
                at(1.0, ride_window_s(1.0, cycle_hz)),
                at(
                    1.0 / telemetry_hz,
                    ride_window_s(1.0 / telemetry_hz, cycle_hz),
                ),
            ],
            last_cycle_s: None,
        }
    }

    /// Whether `timer` runs at `now_s`; if so its next tick is set.
    pub fn fire(&mut self, timer: Timer, now_s: f64) -> bool {
        let t = &mut self.timers[timer as usize];
        if now_s >= t.next_s - t.window_s {
            t.next_s = advance(t.next_s, t.period_s, now_s);
            true
        } else {
            false
        }
    }

    /// Whether the control cycle runs at `now_s`, given what it waits for; if so its next tick
    /// is set and the time since the last cycle (its step, s) returned.
    pub fn fire_cycle(&mut self, now_s: f64, trigger: CycleTrigger) -> Option<f64> {
        let t = &mut self.timers[Timer::Cycle as usize];
        let opens_s = match trigger {
            CycleTrigger::AnyPoll => t.next_s - t.window_s,
            CycleTrigger::SampleIn => t.next_s - CYCLE_SAMPLE_EARLY * t.period_s,
            CycleTrigger::AwaitSample => t.next_s + t.window_s,
        };
        if now_s < opens_s {
            return None;
        }
        t.next_s = match trigger {
            // The next tick follows the sample.
            CycleTrigger::SampleIn => now_s + t.period_s,
            CycleTrigger::AnyPoll | CycleTrigger::AwaitSample => {
                advance(t.next_s, t.period_s, now_s)
            }
        };
        let step_s = self.last_cycle_s.map_or(t.period_s, |last_s| {
            (now_s - last_s).clamp(0.0, CYCLE_MAX_STEP * t.period_s)
        });
        self.last_cycle_s = Some(now_s);
        Some(step_s)
    }

    /// When the driver must poll again at the latest: the end of each timer's window, or for
    /// a cycle whose sample has come, the start of its window.
    pub fn deadline_s(&self, trigger: CycleTrigger) -> f64 {
        let cycle = &self.timers[Timer::Cycle as usize];
        let cycle_s = match trigger {
            CycleTrigger::SampleIn => cycle.next_s - CYCLE_SAMPLE_EARLY * cycle.period_s,
            CycleTrigger::AnyPoll | CycleTrigger::AwaitSample => cycle.next_s + cycle.window_s,
        };
        self.timers
            .iter()
            .map(|t| t.next_s + t.window_s)
            .fold(cycle_s, f64::min)
    }
}

/// The next tick of a periodic timer, skipping ticks missed while the driver was late (on
/// the same grid: a late wake-up does not move the cycle's phase away from its samples).
fn advance(due: f64, period: f64, now_s: f64) -> f64 {
    let next = due + period;
    if next > now_s {
        next
    } else {
        due + ((now_s - due) / period).floor() * period + period
    }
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
        assert!(t.fire(Timer::Heartbeat, 4.0), "on the same grid");
    }

    #[test]
    fn the_cycle_runs_within_half_a_period_of_its_tick() {
        let mut t = Timers::new(0.0, 100.0, 10.0);
        let any = CycleTrigger::AnyPoll;
        assert_eq!(
            t.fire_cycle(0.0, any),
            Some(0.01),
            "the first step is a period"
        );
        assert_eq!(t.fire_cycle(0.0049, any), None);
        let step = t.fire_cycle(0.0051, any).expect("early, inside the window");
        assert!(
            (step - 0.0051).abs() < 1e-12,
            "the step is the time since the last"
        );
        assert!(t.fire(Timer::Telemetry, 0.0));
        assert!(t.fire(Timer::Heartbeat, 0.0));
        // Next: cycle at 0.02 (+0.005 window), telemetry at 0.1, heartbeat at 1.0.
        assert!((t.deadline_s(any) - 0.025).abs() < 1e-12);
        // With its sample in, the cycle is due from 0.8 of a period before its tick.
        assert!((t.deadline_s(CycleTrigger::SampleIn) - 0.012).abs() < 1e-12);
    }

    /// What [`drive`] saw.
    struct Driven {
        /// When each cycle ran, whether by a sample, its step.
        cycles: Vec<(f64, bool, f64)>,
        /// When the telemetry and the heartbeat ran.
        telemetry_s: Vec<f64>,
        heartbeat_s: Vec<f64>,
        /// Polls at a deadline (a wake-up of the timers' own), not at a sample.
        timer_polls_s: Vec<f64>,
    }

    /// Drives the timers the way the core does: a poll at each of `polls_s` (with a sample)
    /// and at every deadline.
    fn drive(cycle_hz: f64, telemetry_hz: f64, polls_s: &[f64]) -> Driven {
        let mut t = Timers::new(0.0, cycle_hz, telemetry_hz);
        let mut out = Driven {
            cycles: Vec::new(),
            telemetry_s: Vec::new(),
            heartbeat_s: Vec::new(),
            timer_polls_s: Vec::new(),
        };
        let mut sample_in = false;
        let mut next = polls_s.iter().copied().peekable();
        while let Some(&at_s) = next.peek() {
            let trigger = |sample_in| match sample_in {
                true => CycleTrigger::SampleIn,
                false => CycleTrigger::AwaitSample,
            };
            let deadline_s = t.deadline_s(trigger(sample_in));
            let now_s = if deadline_s < at_s {
                out.timer_polls_s.push(deadline_s);
                deadline_s
            } else {
                next.next();
                sample_in = true;
                at_s
            };
            if t.fire(Timer::Heartbeat, now_s) {
                out.heartbeat_s.push(now_s);
            }
            if t.fire(Timer::Telemetry, now_s) {
                out.telemetry_s.push(now_s);
            }
            if let Some(step_s) = t.fire_cycle(now_s, trigger(sample_in)) {
                out.cycles.push((now_s, sample_in, step_s));
                sample_in = false;
            }
        }
        out
    }

    /// Drives the cycle timer the way the core does (see [`drive`]). Returns (when each cycle
    /// ran, whether by a sample, step).
    fn run_cycles(cycle_hz: f64, polls_s: &[f64]) -> Vec<(f64, bool, f64)> {
        drive(cycle_hz, 1.0, polls_s).cycles
    }

    /// While the samples stream, the heartbeat and the telemetry run on the cycles' wake-ups
    /// and wake the driver never themselves, at their rates on average, each run within a
    /// cycle period of its tick; once the samples stop, they run on the cycles' own ticks.
    #[test]
    fn heartbeat_and_telemetry_ride_on_the_cycles() {
        for (cycle_hz, telemetry_hz, rate_hz, offset_s) in [
            (200.0, 20.0, 200.0, 0.0031),
            (200.0, 20.0, 196.0, 0.0007),
            (100.0, 20.0, 102.0, 0.0042),
            (200.0, 50.0, 200.0, 0.0049),
        ] {
            let jitter = |k: usize| ((k * 7919) % 21) as f64 * 1e-4 - 1e-3;
            let samples: Vec<f64> = (0..(10.0 * rate_hz) as usize)
                .map(|k| offset_s + k as f64 / rate_hz + jitter(k))
                .chain([12.0])
                .collect();
            let d = drive(cycle_hz, telemetry_hz, &samples);
            // The first cycle's tick (at the start, before the first sample) aside.
            let streaming: Vec<f64> = (d.timer_polls_s.iter().copied())
                .filter(|t| *t > 1.0 / cycle_hz && *t < 9.9)
                .collect();
            assert!(
                streaming.is_empty(),
                "{cycle_hz} Hz: wake-ups of the timers' own while the samples came: {streaming:?}"
            );
            let period_s = 1.0 / telemetry_hz;
            let in_10_s = d.telemetry_s.iter().filter(|t| **t < 10.0).count() as f64;
            assert!(
                (in_10_s - 10.0 * telemetry_hz).abs() <= 1.0,
                "{in_10_s} telemetry runs in 10 s at {telemetry_hz} Hz"
            );
            for (k, at_s) in d.telemetry_s.iter().enumerate() {
                let off_s = at_s - k as f64 * period_s;
                assert!(
                    off_s.abs() <= 1.0 / cycle_hz + 1e-9,
                    "telemetry run {k} at {at_s} s, {off_s} s off its tick"
                );
            }
            assert_eq!(d.heartbeat_s.len(), 13, "{:?}", d.heartbeat_s);
            // Without samples (10 s to 12 s) each timer's wake-up is a cycle's.
            let cycles_s: Vec<f64> = d.cycles.iter().map(|c| c.0).collect();
            let quiet = d
                .telemetry_s
                .iter()
                .chain(&d.heartbeat_s)
                .filter(|t| **t > 10.1);
            for at_s in quiet {
                assert!(
                    cycles_s.contains(at_s),
                    "{at_s} s: no cycle on that wake-up"
                );
            }
        }
    }

    /// Per sample, how long after its poll the cycle that took it ran.
    fn waits_s(polls_s: &[f64], ran: &[(f64, bool, f64)]) -> Vec<f64> {
        polls_s
            .iter()
            .filter_map(|p| {
                let at = ran.iter().map(|r| r.0).find(|at| *at >= p - 1e-12)?;
                Some(at - p)
            })
            .collect()
    }

    /// An autopilot clock 2 % fast or slow, starting anywhere in the period, samples jittered
    /// by ±1 ms: every cycle runs on its sample's arrival, none without it.
    #[test]
    fn each_cycle_runs_on_its_samples_arrival() {
        for (rate_hz, offset_s) in [(204.0, 0.0049), (196.0, 0.0026), (200.0, 0.0024)] {
            let jitter = |k: usize| ((k * 7919) % 21) as f64 * 1e-4 - 1e-3;
            let samples: Vec<f64> = (0..2000)
                .map(|k| offset_s + k as f64 / rate_hz + jitter(k))
                .collect();
            let ran = run_cycles(200.0, &samples);
            let without: Vec<_> = ran[2..].iter().filter(|r| !r.1).collect();
            assert!(
                without.is_empty(),
                "{rate_hz} Hz: cycles without a sample {without:?}"
            );
            let worst_s = waits_s(&samples, &ran).into_iter().fold(0.0, f64::max);
            assert!(worst_s < 1e-12, "{rate_hz} Hz: a sample waited {worst_s} s");
        }
    }

    /// A loaded machine and a bursty link: the driver wakes up to 3 ms late for one sample in
    /// three, and every tenth sample comes right behind the one before. A sample waits only if
    /// it comes less than a fifth of a period after the cycle before, at most that long; the
    /// steps add up to the time flown, none above two periods.
    #[test]
    fn late_and_bunched_samples_wait_at_most_a_fifth_of_a_period() {
        let period_s = 0.005;
        let polls: Vec<f64> = (0..4000)
            .map(|k| {
                let late_s = if k % 3 == 0 {
                    ((k * 37) % 31) as f64 * 1e-4
                } else {
                    0.0
                };
                let bunched_s = if k % 10 == 9 { -0.0045 } else { 0.0 };
                0.0031 + k as f64 * period_s + late_s + bunched_s
            })
            .collect();
        let mut polls = polls;
        polls.sort_by(f64::total_cmp);
        let ran = run_cycles(200.0, &polls);
        let worst_s = waits_s(&polls, &ran).into_iter().fold(0.0, f64::max);
        assert!(
            worst_s <= 0.2 * period_s + 1e-9,
            "a sample waited {worst_s} s"
        );
        let steps_s: f64 = ran[1..].iter().map(|r| r.2).sum();
        let flown_s = ran.last().unwrap().0 - ran[0].0;
        assert!(
            (steps_s - flown_s).abs() < 1e-9,
            "{steps_s} against {flown_s}"
        );
        assert!(ran.iter().all(|r| r.2 <= 2.0 * period_s + 1e-12));
    }

    /// When the samples stop, the cycle runs on its ticks without them, half a period late.
    #[test]
    fn without_samples_the_cycle_runs_on_its_ticks() {
        let samples: Vec<f64> = (0..10)
            .map(|k| 0.001 + k as f64 * 0.005)
            .chain([1.0])
            .collect();
        let ran = run_cycles(200.0, &samples);
        let fallback: Vec<f64> = ran.iter().filter(|r| !r.1).map(|r| r.0).collect();
        assert!(
            fallback.len() >= 180,
            "{} cycles without samples",
            fallback.len()
        );
        for pair in fallback[1..].windows(2) {
            assert!((pair[1] - pair[0] - 0.005).abs() < 1e-9, "{pair:?}");
        }
        assert!(
            (fallback[0] - (0.046 + 0.0075)).abs() < 1e-9,
            "{}",
            fallback[0]
        );
    }

    #[test]
    fn a_cycle_awaiting_its_sample_runs_at_the_end_of_the_window_without_it() {
        let mut t = Timers::new(0.0, 100.0, 10.0);
        let wait = CycleTrigger::AwaitSample;
        assert!(t.fire(Timer::Heartbeat, 0.0) && t.fire(Timer::Telemetry, 0.0));
        assert_eq!(t.fire_cycle(0.0, wait), None);
        assert_eq!(t.fire_cycle(0.0049, wait), None);
        assert!(t.fire_cycle(0.005, wait).is_some());
        assert!((t.deadline_s(wait) - 0.015).abs() < 1e-12);
    }
}
