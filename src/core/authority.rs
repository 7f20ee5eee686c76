//! When the swing stands down in a spin, how, and how fast its torque may come back.
//!
//! PX4's and ArduPilot's rate loops integrate: whatever static torque the arm makes, their
//! rate integrators (`MC_PITCHRATE_I`, `ATC_RAT_PIT_I`) have learnt to hold. A fast change of
//! the arm's torque is a step those integrators re-learn over seconds while the vehicle leans
//! and drifts. So the swing stands down without a torque step ([`SpinGuard`]: the arm holds its
//! pose; only in a spin so fast that the arm's centrifugal load outweighs its gravity torque
//! does it go home, at the return speed), and when it resumes, its target
//! torque goes from the one the arm makes to the one the swing wants at a bounded rate
//! ([`TorqueSlew`]), until it has caught up; from then on the target is the swing's own again.

use nalgebra::Vector3;

use super::safety::tilt_torque_change_nm;

/// The resume has caught up once the target is this close to the swing's (roll/pitch), N·m:
/// the last step is no larger than this.
pub const CAUGHT_UP_NM: f64 = 0.02;

/// A spin guard that engaged releases below this fraction of its yaw-rate limit.
const SPIN_RELEASE_FRACTION: f64 = 0.5;

/// What the arm does for the vehicle's yaw rate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stance {
    /// The swing follows its target.
    Swing,
    /// The swing stands down and the arm holds its pose: its torque stays what the
    /// autopilot's integrators hold.
    Hold,
    /// The swing stands down and the arm goes home at the return speed.
    Home,
}

/// The yaw rates the spin guard works with, rad/s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpinLimits {
    /// Above this the swing stands down (`daemon.max_swing_yaw_rate_rad_s`).
    pub stand_down_rad_s: f64,
    /// Above this, standing down, the arm goes home (`daemon.spin_home_yaw_rate_rad_s`).
    pub home_rad_s: f64,
}

/// Whether the swing stands down for the vehicle's yaw rate, and how. Spinning, the arm's
/// hover torque model no longer holds: a turning arm's centrifugal and gyroscopic loads are
/// not in it, and whatever the observer makes of the turn is no disturbance the arm can
/// cancel. The guard engages above `stand_down_rad_s` and releases once the turn has slowed
/// below half of it (a margin, so that a rate near the limit does not start and stop the arm
/// every cycle). Standing down, the arm holds its pose, so its torque stays what an
/// integrating rate loop has learnt to hold; only a turn faster than `home_rad_s` sends it
/// home, because the centrifugal load of an arm whose centre of mass is off the yaw axis grows
/// with the square of the rate, and home is where that load is what it is without a swing.
/// That load then outweighs the gravity torque the integrators hold (at 10 rad/s, 5 cm off
/// the axis, half of g), so the arm goes home at the return speed, not at the torque rate
/// that eases a gravity torque: an arm held out for the 5 s that takes flipped a spinning
/// vehicle the same flight without the swing kept level (README, "Spins"). Once going home it
/// goes on until the spin is over.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SpinGuard {
    stance: Option<Stance>,
}

impl SpinGuard {
    /// The arm's stance for the yaw rate `r_rad_s`.
    pub fn update(&mut self, r_rad_s: f64, limits: &SpinLimits) -> Stance {
        let r = r_rad_s.abs();
        let standing_down = match self.stance {
            None | Some(Stance::Swing) => r > limits.stand_down_rad_s,
            Some(_) => r > SPIN_RELEASE_FRACTION * limits.stand_down_rad_s,
        };
        let stance = if !standing_down {
            Stance::Swing
        } else if r > limits.home_rad_s || self.stance == Some(Stance::Home) {
            Stance::Home
        } else {
            Stance::Hold
        };
        self.stance = Some(stance);
        stance
    }
}

/// The target torque's way back after a stand-down.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TorqueSlew {
    /// The last target while catching up; `None` once caught up.
    resume_from: Option<Vector3<f64>>,
}

impl TorqueSlew {
    /// The swing stands down with the arm making `tau_arm_nm`: the next resume starts there.
    pub fn stand_down(&mut self, tau_arm_nm: Vector3<f64>) {
        self.resume_from = Some(tau_arm_nm);
    }

    /// Whether the target is still on its way back to the swing's.
    pub fn catching_up(&self) -> bool {
        self.resume_from.is_some()
    }

    /// This cycle's target torque for the swing wanting `wanted_nm`: that itself once caught
    /// up; while catching up, the last target moved towards it by at most
    /// `rate_nm_s · dt_s` in roll and pitch (the yaw part, which the arm does not make, passes).
    pub fn target(&mut self, wanted_nm: Vector3<f64>, rate_nm_s: f64, dt_s: f64) -> Vector3<f64> {
        let Some(last) = self.resume_from else {
            return wanted_nm;
        };
        let step_nm = rate_nm_s * dt_s.max(0.0);
        let gap_nm = tilt_torque_change_nm(&wanted_nm, &last);
        if gap_nm <= step_nm.max(CAUGHT_UP_NM) {
            self.resume_from = None;
            return wanted_nm;
        }
        let k = step_nm / gap_nm;
        let next = Vector3::new(
            last.x + (wanted_nm.x - last.x) * k,
            last.y + (wanted_nm.y - last.y) * k,
            wanted_nm.z,
        );
        self.resume_from = Some(next);
        next
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIMITS: SpinLimits = SpinLimits {
        stand_down_rad_s: 2.0,
        home_rad_s: 10.0,
    };

    fn stances(rates: &[f64]) -> Vec<Stance> {
        let mut guard = SpinGuard::default();
        rates.iter().map(|&r| guard.update(r, &LIMITS)).collect()
    }

    #[test]
    fn the_guard_holds_in_a_spin_until_the_turn_slows_below_half_its_limit() {
        use Stance::*;
        let rates = [1.9, -2.1, 1.5, 1.01, 0.99, 1.99, 2.01, -0.5];
        let expected = [Swing, Hold, Hold, Hold, Swing, Swing, Hold, Swing];
        assert_eq!(stances(&rates), expected);
    }

    #[test]
    fn a_fast_spin_sends_the_arm_home_until_the_spin_is_over() {
        use Stance::*;
        let rates = [3.0, -10.5, 4.0, 1.5, 0.2, 3.0, 9.0];
        let expected = [Hold, Home, Home, Home, Swing, Hold, Hold];
        assert_eq!(stances(&rates), expected);
    }

    #[test]
    fn without_a_stand_down_the_target_is_the_swings() {
        let mut slew = TorqueSlew::default();
        let wanted = Vector3::new(0.7, -0.3, 0.2);
        assert_eq!(slew.target(wanted, 0.1, 0.01), wanted);
        assert!(!slew.catching_up());
    }

    #[test]
    fn a_resume_moves_at_the_rate_in_a_straight_line_then_lets_go() {
        let mut slew = TorqueSlew::default();
        let home = Vector3::new(0.0, 0.56, 0.0);
        slew.stand_down(home);
        let wanted = Vector3::new(0.3, -0.34, 0.5);
        let (rate, dt) = (0.1, 0.01);
        let mut last = home;
        let mut cycles = 0;
        while slew.catching_up() {
            let t = slew.target(wanted, rate, dt);
            // At the rate; the step that lets go no larger than CAUGHT_UP_NM.
            let bound = if slew.catching_up() {
                rate * dt
            } else {
                CAUGHT_UP_NM
            };
            assert!(tilt_torque_change_nm(&t, &last) <= bound + 1e-12);
            // On the line from home to the wanted torque.
            let along = (t - home).xy();
            let line = (wanted - home).xy();
            assert!((along.x * line.y - along.y * line.x).abs() < 1e-12);
            assert_eq!(t.z, wanted.z);
            last = t;
            cycles += 1;
            assert!(cycles < 10_000);
        }
        // |wanted - home| = 0.9487 N·m at 0.001 N·m a cycle, the last 0.02 in one step.
        let expected = ((0.9487 - CAUGHT_UP_NM) / (rate * dt)).ceil() as i32;
        assert!(
            (cycles - expected).abs() <= 1,
            "{cycles} cycles, {expected} expected"
        );
        assert_eq!(slew.target(wanted * 2.0, rate, dt), wanted * 2.0);
    }

    #[test]
    fn a_wanted_torque_moving_away_keeps_the_resume_going() {
        let mut slew = TorqueSlew::default();
        slew.stand_down(Vector3::zeros());
        for i in 0..100 {
            // Runs away at twice the rate: never caught.
            let wanted = Vector3::new(0.1 + 0.002 * f64::from(i), 0.0, 0.0);
            let t = slew.target(wanted, 0.1, 0.01);
            assert!((t.x - 0.001 * f64::from(i + 1)).abs() < 1e-12);
        }
        assert!(slew.catching_up());
    }
}
