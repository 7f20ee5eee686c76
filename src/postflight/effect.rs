//! Whether the swing made the propellers work less on this flight: the propellers' roll/pitch
//! torque and the body's tilt while the swing was active, against while it was off, over the
//! cycles in which the vehicle flew (the thrust holding it up by [`calibration::flying`], the
//! rule the hover calibration uses). Gathered a cycle at a time, in constant memory.
//!
//! The two sides flew whatever the flight brought them (the disturbance, the payload, the
//! wind), so the comparison is fair only when the operator switched `AADC_ENABLE` on and off
//! under the same conditions; the summary says so.

use std::fmt::Write as _;

use crate::core::SupervisorState;
use crate::core::calibration::{self, MIN_THRUST_FRACTION};
use crate::flightlog::read::LogRow;

/// A gap between two cycles longer than this is a hole in the log, not flight time, s.
const MAX_CYCLE_GAP_S: f64 = 0.5;

/// Each side needs this much flight for the ratio of the two to mean something, s: a few
/// periods of the slowest disturbance the swing follows, not the moments before the operator
/// switched it on.
pub const MIN_COMPARED_S: f64 = 5.0;

/// Sums over the flying cycles of one side.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Side {
    cycles: usize,
    seconds: f64,
    sum_torque_nm: f64,
    sum_sq_torque_nm2: f64,
    sum_sq_tilt_rad2: f64,
    max_tilt_rad: f64,
}

impl Side {
    fn push(&mut self, dt_s: f64, torque_nm: f64, tilt_rad: f64) {
        self.cycles += 1;
        self.seconds += dt_s;
        self.sum_torque_nm += torque_nm;
        self.sum_sq_torque_nm2 += torque_nm * torque_nm;
        self.sum_sq_tilt_rad2 += tilt_rad * tilt_rad;
        self.max_tilt_rad = self.max_tilt_rad.max(tilt_rad);
    }

    fn mean_torque_nm(&self) -> Option<f64> {
        (self.cycles > 0).then(|| self.sum_torque_nm / self.cycles as f64)
    }

    fn rms_torque_nm(&self) -> Option<f64> {
        (self.cycles > 0).then(|| (self.sum_sq_torque_nm2 / self.cycles as f64).sqrt())
    }

    fn rms_tilt_rad(&self) -> Option<f64> {
        (self.cycles > 0).then(|| (self.sum_sq_tilt_rad2 / self.cycles as f64).sqrt())
    }
}

/// The propellers' work with the swing on and off, gathered a cycle at a time.
#[derive(Debug, Clone, PartialEq)]
pub struct SwingEffect {
    /// The configured weight the thrust is judged against (vehicle, arm and payload), N.
    weight_n: f64,
    active: Side,
    off: Side,
    /// Cycles with the propellers' torque and thrust logged (a log written before they were
    /// has none).
    with_propellers: usize,
    last_t_s: Option<f64>,
}

impl SwingEffect {
    /// For a vehicle that weighs `weight_n` ([`crate::postflight::PoseTorque::weight_n`]).
    pub fn new(weight_n: f64) -> Self {
        Self {
            weight_n,
            active: Side::default(),
            off: Side::default(),
            with_propellers: 0,
            last_t_s: None,
        }
    }

    /// Counts one cycle (rows in log order).
    pub fn push(&mut self, r: &LogRow) {
        // The time since the last cycle, counted only for a cycle that follows in step.
        let dt_s = self
            .last_t_s
            .map(|t| r.t_s - t)
            .filter(|dt| (0.0..MAX_CYCLE_GAP_S).contains(dt))
            .unwrap_or(0.0);
        self.last_t_s = Some(r.t_s);
        let [tx, ty, _] = r.tau_prop_nm;
        let [_, x, y, _] = r.attitude;
        if !(tx.is_finite() && ty.is_finite() && r.thrust_n.is_finite()) {
            return;
        }
        self.with_propellers += 1;
        // The body's z axis in the world: its vertical component is the tilt's cosine.
        let cos_tilt = 1.0 - 2.0 * (x * x + y * y);
        if !cos_tilt.is_finite() || !calibration::flying(self.weight_n, r.thrust_n, cos_tilt) {
            return;
        }
        let side = if r.state == SupervisorState::Active {
            &mut self.active
        } else {
            &mut self.off
        };
        side.push(dt_s, tx.hypot(ty), cos_tilt.clamp(-1.0, 1.0).acos());
    }

    /// The summary's section.
    pub fn render(&self, out: &mut String) {
        let _ = writeln!(out, "\n## The swing's effect\n");
        if self.with_propellers == 0 {
            let _ = writeln!(
                out,
                "The log has no propellers' torque and thrust (columns `tau_prop_*_nm`, \
                 `thrust_n`: a daemon older than them wrote it)."
            );
            return;
        }
        let (on, off) = (&self.active, &self.off);
        if on.cycles + off.cycles == 0 {
            let _ = writeln!(
                out,
                "The vehicle never flew in this log: the thrust stayed below {:.0} % of the \
                 configured weight ({:.1} N; `--config` gives the vehicle, arm and payload).",
                100.0 * MIN_THRUST_FRACTION,
                self.weight_n
            );
            return;
        }
        let _ = writeln!(
            out,
            "Over the cycles in which the vehicle flew (tilt-corrected thrust at least {:.0} % of \
             the configured weight, {:.1} N), the swing active against off (idle, failsafe, \
             fault):\n",
            100.0 * MIN_THRUST_FRACTION,
            self.weight_n
        );
        let cell = |v: Option<f64>, scale: f64, digits: usize| {
            v.map_or("–".to_string(), |v| format!("{:.digits$}", v * scale))
        };
        let _ = writeln!(out, "| | swing active | swing off |\n|---|---|---|");
        let _ = writeln!(
            out,
            "| time flying | {:.1} s ({} cycles) | {:.1} s ({} cycles) |",
            on.seconds, on.cycles, off.seconds, off.cycles
        );
        let _ = writeln!(
            out,
            "| propellers' roll/pitch torque, mean / RMS (N·m) | {} / {} | {} / {} |",
            cell(on.mean_torque_nm(), 1.0, 3),
            cell(on.rms_torque_nm(), 1.0, 3),
            cell(off.mean_torque_nm(), 1.0, 3),
            cell(off.rms_torque_nm(), 1.0, 3)
        );
        let deg = 180.0 / std::f64::consts::PI;
        let max = |s: &Side| (s.cycles > 0).then_some(s.max_tilt_rad);
        let _ = writeln!(
            out,
            "| tilt, RMS / max (°) | {} / {} | {} / {} |",
            cell(on.rms_tilt_rad(), deg, 2),
            cell(max(on), deg, 2),
            cell(off.rms_tilt_rad(), deg, 2),
            cell(max(off), deg, 2)
        );
        let short = [("on", on), ("off", off)]
            .into_iter()
            .filter(|(_, s)| s.seconds < MIN_COMPARED_S)
            .map(|(name, s)| format!("{:.1} s with it {name}", s.seconds))
            .collect::<Vec<_>>();
        if !short.is_empty() {
            let _ = writeln!(
                out,
                "\nToo little flight to compare the two ({}; at least {MIN_COMPARED_S:.0} s each): \
                 fly a stretch with `AADC_ENABLE` 0 and one with it 1 under the same conditions.",
                short.join(", ")
            );
        } else if let (Some(a), Some(b)) = (on.mean_torque_nm(), off.mean_torque_nm())
            && b > 0.0
        {
            let _ = writeln!(
                out,
                "\nWith the swing active the propellers made {:.2} of the roll/pitch torque they \
                 made with it off (mean). The two sides flew different conditions (the \
                 disturbance, the payload, the wind): the comparison is fair when `AADC_ENABLE` \
                 was switched on and off under the same ones.",
                a / b
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    /// The default vehicle's weight, its arm and payload included.
    fn weight_n() -> f64 {
        crate::postflight::PoseTorque::new(&Config::default()).weight_n
    }

    /// A cycle `t_s` in `state`, level or tilted by `tilt_rad` about x, the propellers making
    /// `(tx, ty)` N·m at `thrust_n`.
    fn row(
        t_s: f64,
        state: SupervisorState,
        tilt_rad: f64,
        tau: [f64; 2],
        thrust_n: f64,
    ) -> LogRow {
        let h = 0.5 * tilt_rad;
        LogRow {
            attitude: [h.cos(), h.sin(), 0.0, 0.0],
            tau_prop_nm: [tau[0], tau[1], 0.0],
            thrust_n,
            ..LogRow::quiet(t_s, state)
        }
    }

    #[test]
    fn flying_cycles_are_split_by_the_swing_and_the_ground_left_out() {
        let mut e = SwingEffect::new(weight_n());
        let hover = e.weight_n;
        let mut t = 0.0;
        let mut push = |e: &mut SwingEffect, n: usize, r: &dyn Fn(f64) -> LogRow| {
            for _ in 0..n {
                e.push(&r(t));
                t += 0.01;
            }
        };
        use SupervisorState::*;
        // On the ground (idle thrust): none of it counts.
        push(&mut e, 100, &|t| row(t, Idle, 0.0, [0.5, 0.0], 0.1 * hover));
        // Flying, swing off: 0.3 N·m of roll, 3 deg of tilt; then active: (0.03, 0.04) N·m.
        push(&mut e, 600, &|t| {
            row(t, Idle, 3f64.to_radians(), [0.3, 0.0], hover)
        });
        push(&mut e, 550, &|t| {
            row(t, Active, 1f64.to_radians(), [0.03, 0.04], hover)
        });
        assert_eq!((e.off.cycles, e.active.cycles), (600, 550));
        assert!((e.off.seconds - 6.0).abs() < 0.02, "{}", e.off.seconds);
        assert!((e.active.mean_torque_nm().unwrap() - 0.05).abs() < 1e-12);
        assert!((e.off.rms_torque_nm().unwrap() - 0.3).abs() < 1e-12);
        assert!((e.off.max_tilt_rad.to_degrees() - 3.0).abs() < 1e-9);
        let mut md = String::new();
        e.render(&mut md);
        assert!(md.contains("| 0.050 / 0.050 | 0.300 / 0.300 |"), "{md}");
        assert!(md.contains("made 0.17 of the roll/pitch torque"), "{md}");
        assert!(
            md.contains("| time flying | 5.5 s (550 cycles) | 6.0 s (600 cycles) |"),
            "{md}"
        );
        assert!(md.contains("| 1.00 / 1.00 | 3.00 / 3.00 |"), "{md}");
        // A moment with the swing off before it was switched on is no comparison.
        let mut brief = SwingEffect::new(hover);
        let mut t = 0.0;
        for (n, state) in [(40, Idle), (600, Active)] {
            for _ in 0..n {
                brief.push(&row(t, state, 0.0, [0.1, 0.0], hover));
                t += 0.01;
            }
        }
        let mut md = String::new();
        brief.render(&mut md);
        assert!(
            md.contains("Too little flight to compare the two (0.4 s with it off"),
            "{md}"
        );
        assert!(!md.contains(" made "), "{md}");
    }

    #[test]
    fn a_log_without_the_propellers_or_a_flight_says_so() {
        let mut e = SwingEffect::new(weight_n());
        e.push(&row(
            0.0,
            SupervisorState::Active,
            0.0,
            [f64::NAN, f64::NAN],
            f64::NAN,
        ));
        let mut md = String::new();
        e.render(&mut md);
        assert!(md.contains("no propellers' torque and thrust"), "{md}");
        e.push(&row(0.01, SupervisorState::Active, 0.0, [0.1, 0.0], 1.0));
        let mut md = String::new();
        e.render(&mut md);
        assert!(md.contains("never flew"), "{md}");
    }

    /// Steeply tilted, the same thrust holds less of the weight up: at 80° it is no flight.
    #[test]
    fn the_thrust_is_judged_tilt_corrected() {
        let mut e = SwingEffect::new(weight_n());
        let hover = e.weight_n;
        e.push(&row(
            0.0,
            SupervisorState::Idle,
            80f64.to_radians(),
            [0.1, 0.0],
            hover,
        ));
        assert_eq!(e.off.cycles, 0);
        e.push(&row(
            0.01,
            SupervisorState::Idle,
            20f64.to_radians(),
            [0.1, 0.0],
            hover,
        ));
        assert_eq!(e.off.cycles, 1);
    }
}
