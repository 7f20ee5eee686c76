//! What the autopilot's tuning means for the swing, by flight stack. Not a check the vehicle
//! can fail: the parameters that interact with the swing, and what the SITL's PX4 and
//! ArduPilot personalities (`aadc sim --controller`) showed about them on the paper's vehicle.

use crate::cli::doctor::findings::{Finding, Topic};
use crate::cli::doctor::observations::{AutopilotKind, LinkObservation};

pub fn check(link: &LinkObservation) -> Vec<Finding> {
    let LinkObservation::Listened {
        heartbeat: Some(hb),
        ..
    } = link
    else {
        return vec![];
    };
    let note = match hb.kind {
        AutopilotKind::Px4 => {
            "PX4: the swing takes over the slow torque the rate integrators \
             (MC_ROLLRATE_I, MC_PITCHRATE_I) would otherwise hold, up to MC_RR_INT_LIM / \
             MC_PR_INT_LIM of the frame's torque; in simulation the paper's arm with its payload held \
             in trim used 74 % of MC_PR_INT_LIM at its default 0.3, so keep the limits at their defaults or \
             above and tune the rate loop (MC_*RATE_P/I/D) with the arm mounted and at home. \
             MPC_XY_P and MPC_XY_VEL_*_ACC set how far the vehicle drifts before the \
             position loop answers: softer gains leave more offset for the swing to remove"
        }
        AutopilotKind::ArduPilot => {
            "ArduPilot: the swing takes over the slow torque the rate integrators \
             (ATC_RAT_RLL_I, ATC_RAT_PIT_I) would otherwise hold, up to ATC_RAT_*_IMAX of the \
             frame's torque; in simulation the paper's arm with its payload held in trim \
             used 62 % of ATC_RAT_PIT_IMAX at its default 0.5, so keep IMAX at its default or above and run \
             AutoTune with the arm mounted and at home. PSC_POSXY_P and PSC_VELXY_P/I/D set how \
             far the vehicle drifts before the position loop answers; ATC_INPUT_TC only shapes \
             pilot and navigation inputs, not the response to a torque"
        }
        AutopilotKind::Other => return vec![],
    };
    vec![Finding::ok(Topic::Tuning, note)]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cli::doctor::observations::AutopilotHeartbeat;

    fn seen(kind: AutopilotKind) -> LinkObservation {
        let mut link = crate::cli::doctor::checks::fixtures::healthy().link;
        if let LinkObservation::Listened { heartbeat, .. } = &mut link {
            *heartbeat = Some(AutopilotHeartbeat {
                kind,
                ..heartbeat.expect("the healthy fixture has a heartbeat")
            });
        }
        link
    }

    #[test]
    fn each_stack_hears_of_its_own_parameters() {
        let px4 = check(&seen(AutopilotKind::Px4));
        assert!(px4[0].what.contains("MC_PR_INT_LIM") && !px4[0].what.contains("ATC_"));
        let ap = check(&seen(AutopilotKind::ArduPilot));
        assert!(ap[0].what.contains("ATC_RAT_PIT_IMAX") && !ap[0].what.contains("MC_"));
        assert!(check(&seen(AutopilotKind::Other)).is_empty());
        // A note, never a reason to refuse.
        assert!(crate::cli::doctor::findings::ready(&px4));
    }
}
