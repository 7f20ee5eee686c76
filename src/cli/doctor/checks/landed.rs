//! Whether the swing can tell the ground from the air. With `daemon.swing_only_in_air` the
//! daemon swings only while the autopilot's landed state (EXTENDED_SYS_STATE) says IN_AIR;
//! an autopilot that sends none is taken at its armed flag, so an armed vehicle on the ground
//! would swing its arm against the ground's reaction. The doctor usually runs on the ground,
//! so any landed state it hears is fine: that it comes is what counts.

use mavlink::dialects::ardupilotmega::MavLandedState;

use super::Expectations;
use crate::cli::doctor::findings::{Finding, Topic};
use crate::cli::doctor::observations::LinkObservation;
use crate::core::landed_state_in_air;

pub fn check(expect: &Expectations, link: &LinkObservation) -> Vec<Finding> {
    let LinkObservation::Listened {
        heartbeat: Some(_),
        landed_state,
        ..
    } = link
    else {
        // No autopilot heard: the link's own findings say so.
        return vec![];
    };
    if !expect.landed_state {
        return vec![];
    }
    let finding = match landed_state.map(|s| (s, landed_state_in_air(s))) {
        Some((state, Some(in_air))) => Finding::ok(
            Topic::LandedState,
            format!(
                "the autopilot reports its landed state ({}): the swing {}",
                name(state),
                if in_air {
                    "may run now"
                } else {
                    "waits for IN_AIR"
                }
            ),
        ),
        seen => Finding::note(
            Topic::LandedState,
            format!(
                "the autopilot {} (EXTENDED_SYS_STATE): the swing cannot tell the ground from \
                 the air and will run whenever it is enabled and the autopilot armed, on the \
                 ground too",
                if seen.is_some() {
                    "reports its landed state as UNDEFINED"
                } else {
                    "sent no landed state when asked"
                }
            ),
            "set AADC_ENABLE to 1 only once airborne; the daemon asks for EXTENDED_SYS_STATE \
             with MAV_CMD_SET_MESSAGE_INTERVAL, which PX4 and current ArduPilot Copter answer: \
             check that this link forwards it",
        ),
    };
    vec![finding]
}

/// The landed state's MAVLink name without its prefix.
fn name(state: MavLandedState) -> String {
    let full = format!("{state:?}");
    full.trim_start_matches("MAV_LANDED_STATE_").to_string()
}

#[cfg(test)]
mod tests {
    use super::super::fixtures;
    use super::*;
    use crate::cli::doctor::findings::Severity;

    fn with_landed_state(state: Option<MavLandedState>) -> LinkObservation {
        let mut link = fixtures::healthy().link;
        if let LinkObservation::Listened { landed_state, .. } = &mut link {
            *landed_state = state;
        }
        link
    }

    #[test]
    fn a_reported_landed_state_is_ok_and_none_is_a_note_that_says_what_follows() {
        let expect = fixtures::expectations();
        let f = check(
            &expect,
            &with_landed_state(Some(MavLandedState::MAV_LANDED_STATE_ON_GROUND)),
        );
        assert_eq!(f.len(), 1);
        assert_eq!(f[0].severity, Severity::Ok);
        assert!(f[0].what.contains("ON_GROUND") && f[0].what.contains("waits for IN_AIR"));

        for state in [None, Some(MavLandedState::MAV_LANDED_STATE_UNDEFINED)] {
            let f = check(&expect, &with_landed_state(state));
            assert_eq!(f.len(), 1);
            assert_eq!(f[0].severity, Severity::Note, "{f:#?}");
            assert!(f[0].what.contains("on the ground too"), "{}", f[0].what);
            assert!(f[0].fix.contains("AADC_ENABLE"), "{}", f[0].fix);
        }
    }

    #[test]
    fn with_the_gate_off_the_landed_state_is_not_judged() {
        let expect = Expectations {
            landed_state: false,
            ..fixtures::expectations()
        };
        assert!(check(&expect, &with_landed_state(None)).is_empty());
    }
}
