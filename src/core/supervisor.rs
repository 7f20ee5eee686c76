//! The supervisor's rules: which state follows from what the core knows now.

use super::interface::SupervisorState;

/// What the supervisor decides from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Conditions {
    /// AADC_ENABLE = 1.
    pub enabled: bool,
    /// The autopilot's heartbeat says armed.
    pub armed: bool,
    /// The vehicle may be swung for: in the air, by the autopilot's landed state, or no
    /// landed state to go by (`daemon.swing_only_in_air`).
    pub in_air: bool,
    /// The autopilot's data has ever arrived complete (every input fresh at once): streams
    /// that start one after another at start-up are not a loss of data.
    pub data_seen: bool,
    /// Attitude, rates, motor outputs and heartbeat are all recent enough.
    pub data_fresh: bool,
    /// A servo reported a hardware error or stopped answering (latched).
    pub servo_fault: bool,
    /// At least one complete reading of the joints has arrived.
    pub pose_known: bool,
}

/// The next state:
/// - fault on a servo fault, from any state; it stays until the fault clears;
/// - failsafe when data that was arriving stops;
/// - active only while enabled, armed, in the air, with fresh data and a known pose;
/// - idle otherwise.
pub fn next_state(_current: SupervisorState, c: &Conditions) -> SupervisorState {
    if c.servo_fault {
        SupervisorState::Fault
    } else if c.data_seen && !c.data_fresh {
        SupervisorState::Failsafe
    } else if c.enabled && c.armed && c.in_air && c.data_fresh && c.pose_known {
        SupervisorState::Active
    } else {
        SupervisorState::Idle
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use SupervisorState::*;

    const GOOD: Conditions = Conditions {
        enabled: true,
        armed: true,
        in_air: true,
        data_seen: true,
        data_fresh: true,
        servo_fault: false,
        pose_known: true,
    };

    #[test]
    fn swings_only_when_enabled_armed_fresh_and_healthy() {
        assert_eq!(next_state(Idle, &GOOD), Active);
        assert_eq!(
            next_state(
                Active,
                &Conditions {
                    in_air: false,
                    ..GOOD
                }
            ),
            Idle
        );
        assert_eq!(
            next_state(
                Active,
                &Conditions {
                    enabled: false,
                    ..GOOD
                }
            ),
            Idle
        );
        assert_eq!(
            next_state(
                Active,
                &Conditions {
                    armed: false,
                    ..GOOD
                }
            ),
            Idle
        );
        assert_eq!(
            next_state(
                Idle,
                &Conditions {
                    pose_known: false,
                    ..GOOD
                }
            ),
            Idle
        );
    }

    #[test]
    fn stale_data_is_failsafe_only_after_it_has_been_seen() {
        let stale = Conditions {
            data_fresh: false,
            ..GOOD
        };
        assert_eq!(next_state(Active, &stale), Failsafe);
        assert_eq!(next_state(Idle, &stale), Failsafe);
        assert_eq!(
            next_state(
                Idle,
                &Conditions {
                    data_seen: false,
                    ..stale
                }
            ),
            Idle
        );
        assert_eq!(next_state(Failsafe, &GOOD), Active);
    }

    #[test]
    fn servo_fault_wins_over_everything() {
        let fault = Conditions {
            servo_fault: true,
            ..GOOD
        };
        for s in [Idle, Active, Failsafe, Fault] {
            assert_eq!(next_state(s, &fault), Fault);
        }
        assert_eq!(
            next_state(
                Fault,
                &Conditions {
                    enabled: false,
                    ..GOOD
                }
            ),
            Idle
        );
    }
}
