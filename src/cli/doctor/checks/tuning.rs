//! What the autopilot's tuning means for the swing, from the parameters it answered with.
//!
//! Four settings interact with the swing, and the SITL's PX4 and ArduPilot personalities
//! (`aadc sim --controller px4|ardupilot --param NAME=VALUE`, the paper's vehicle) measured
//! how (README, "The autopilot's tuning and the swing"):
//! - the rate integrators' limit (`MC_RR/PR_INT_LIM`, `ATC_RAT_RLL/PIT_IMAX`): in a hover they
//!   hold the arm's static torque; a limit below that load leaves the rest to a standing
//!   attitude error the position loop has to tilt away;
//! - the rate integrators' gain (`MC_ROLL/PITCHRATE_I`, `ATC_RAT_RLL/PIT_I`): how fast they
//!   absorb a slow torque, the same slow torque the swing takes over;
//! - the position loop's stiffness (`MPC_XY_P` × `MPC_XY_VEL_P_ACC`, `PSC_POSXY_P` ×
//!   `PSC_VELXY_P`): how far a torque drifts the vehicle before it answers, with or without
//!   the swing;
//! - the yaw headroom (`MC_AIRMODE`, `MOT_YAW_HEADROOM`): the sweeps' worst cases are yaw
//!   torques beyond the rotors' authority, where the daemon stands the swing down.
//!
//! The integrator load is this vehicle's: the arm's static torque at the home pose with the
//! configured payload, over the frame's unit torque under each project's mixer normalisation
//! ([`IntegratorLoad`]). A finding is a note, never a reason to refuse: the runs it cites are
//! the paper vehicle's, and a value the autopilot did not answer with is said to be unread.

use autopilot_params::gain_scale::{Frame, Normalisation, unit_torque_nm};
use autopilot_params::{Param, ardupilot, px4};

use crate::cli::doctor::findings::{Finding, Topic};
use crate::cli::doctor::observations::{AutopilotKind, LinkObservation, answered};

/// One stack's parameters (names and defaults from the table the SITL flies) and measured
/// figures for the four interactions.
struct Stack {
    name: &'static str,
    /// Roll and pitch integrator limits.
    int_lim: [Param; 2],
    /// How its mixer normalises torque: what a unit of the integrators is in N·m.
    normalisation: Normalisation,
    /// Roll and pitch integrator gains.
    int_gain: [Param; 2],
    /// The position loop's P and velocity P.
    stiffness: [Param; 2],
    /// What the runs showed at an interacting value of each: (setting, figures).
    low_limit_run: &'static str,
    high_gain_run: &'static str,
    soft_position_run: &'static str,
    /// The yaw headroom parameter, and what its values mean.
    yaw: Param,
    yaw_meaning: fn(f64) -> String,
    /// How the SITL's mixer stands against that parameter.
    sitl_yaw: &'static str,
}

const PX4: Stack = Stack {
    name: "PX4",
    int_lim: [px4::MC_RR_INT_LIM, px4::MC_PR_INT_LIM],
    normalisation: Normalisation::Px4,
    int_gain: [px4::MC_ROLLRATE_I, px4::MC_PITCHRATE_I],
    stiffness: [px4::MPC_XY_P, px4::MPC_XY_VEL_P_ACC],
    low_limit_run: LOW_LIMIT_RUN_PX4,
    high_gain_run: HIGH_GAIN_RUN_PX4,
    soft_position_run: SOFT_POSITION_RUN_PX4,
    yaw: px4::MC_AIRMODE,
    yaw_meaning: px4_airmode,
    sitl_yaw: "as MC_AIRMODE 0 does",
};

const ARDUPILOT: Stack = Stack {
    name: "ArduPilot",
    int_lim: [ardupilot::ATC_RAT_RLL_IMAX, ardupilot::ATC_RAT_PIT_IMAX],
    normalisation: Normalisation::ArduPilot,
    int_gain: [ardupilot::ATC_RAT_RLL_I, ardupilot::ATC_RAT_PIT_I],
    stiffness: [ardupilot::PSC_POSXY_P, ardupilot::PSC_VELXY_P],
    low_limit_run: LOW_LIMIT_RUN_ARDUPILOT,
    high_gain_run: HIGH_GAIN_RUN_ARDUPILOT,
    soft_position_run: SOFT_POSITION_RUN_ARDUPILOT,
    yaw: ardupilot::MOT_YAW_HEADROOM,
    yaw_meaning: ardupilot_yaw_headroom,
    sitl_yaw: "with no MOT_YAW_HEADROOM reserved",
};

// The SITL's runs behind the advice (sim2, `aadc sim --mode compare`, release, seed 1; ratios
// AADC / no swing), README "The autopilot's tuning and the swing".
const LOW_LIMIT_RUN_PX4: &str = "in the SITL (sim2) MC_PR_INT_LIM = 0.05 raised the no-swing RMS \
     offset from 0.064 to 0.083 m while the swing's stayed at 0.020 m (the swing balances the arm \
     and takes that load off the integrator), but whenever the arm goes home (swing disabled, a \
     lost link, a fast spin) the whole load is back";
const HIGH_GAIN_RUN_PX4: &str = "in the SITL (sim2) MC_ROLLRATE_I = MC_PITCHRATE_I = 0.5 cut the \
     no-swing max offset from 0.124 to 0.054 m and the swing's from 0.039 to 0.025 m: the ratio \
     rose from 0.31 to 0.47, the swing's benefit shrinks as the integrator does the same work";
const SOFT_POSITION_RUN_PX4: &str = "in the SITL (sim2) MPC_XY_P = 0.4 drifted 0.205 m without the \
     swing (0.124 m at the default) and 0.056 m with it (ratio 0.27 against 0.31): the swing wins \
     more the softer the loop";
const LOW_LIMIT_RUN_ARDUPILOT: &str = "in the SITL (sim2) ATC_RAT_PIT_IMAX = 0.08 raised the \
     no-swing RMS offset from 0.123 to 0.133 m while the swing's stayed at 0.029 m (the swing \
     balances the arm and takes that load off the integrator), but whenever the arm goes home \
     (swing disabled, a lost link, a fast spin) the whole load is back";
const HIGH_GAIN_RUN_ARDUPILOT: &str = "in the SITL (sim2) ATC_RAT_RLL_I = ATC_RAT_PIT_I = 0.34 cut \
     the no-swing max offset from 0.238 to 0.108 m and the swing's from 0.057 to 0.031 m: the \
     ratio rose from 0.24 to 0.29, the swing's benefit shrinks as the integrator does the same \
     work";
const SOFT_POSITION_RUN_ARDUPILOT: &str = "in the SITL (sim2) PSC_POSXY_P = 0.4 drifted 0.410 m \
     without the swing (0.238 m at the default) and 0.091 m with it (ratio 0.22 against 0.24): \
     the swing wins more the softer the loop";

fn px4_airmode(v: f64) -> String {
    match v.round() as i64 {
        0 => "0: when the motors saturate, yaw gets only what roll, pitch and thrust leave".into(),
        1 => "1 (roll/pitch airmode): yaw still gives way first when the motors saturate".into(),
        2 => "2 (roll/pitch/yaw airmode): yaw keeps its authority by raising the thrust".into(),
        _ => format!("{v}: not one of PX4's values (0, 1, 2)"),
    }
}

fn ardupilot_yaw_headroom(v: f64) -> String {
    format!("{v:.0} PWM: the mixer keeps that much of the output range for yaw before it gives way")
}

/// The rate integrators' share (roll, pitch) that holds the arm's static torque in a hover:
/// what the integrator limits are judged against.
#[derive(Debug, Clone, PartialEq)]
pub struct IntegratorLoad {
    /// The payload the arm holds, kg.
    pub payload_kg: f64,
    /// PX4's normalised roll and pitch torque.
    pub px4: [f64; 2],
    /// ArduPilot's.
    pub ardupilot: [f64; 2],
}

impl IntegratorLoad {
    /// The load of the arm's hover torque `arm_torque_nm` (level, body frame) on `frame`.
    pub fn new(arm_torque_nm: [f64; 3], payload_kg: f64, frame: &Frame) -> IntegratorLoad {
        let share = |rule| {
            let unit = unit_torque_nm(frame, rule);
            [0, 1].map(|i| {
                let u = unit[i];
                if u > 0.0 {
                    arm_torque_nm[i].abs() / u
                } else {
                    f64::INFINITY
                }
            })
        };
        IntegratorLoad {
            payload_kg,
            px4: share(Normalisation::Px4),
            ardupilot: share(Normalisation::ArduPilot),
        }
    }

    fn of(&self, rule: Normalisation) -> [f64; 2] {
        match rule {
            Normalisation::Px4 => self.px4,
            Normalisation::ArduPilot => self.ardupilot,
        }
    }
}

/// The parameters the doctor asks the autopilot for, by stack.
pub fn params_to_read(kind: AutopilotKind) -> Vec<String> {
    let Some(s) = stack(kind) else {
        return vec![];
    };
    s.int_lim
        .iter()
        .chain(&s.int_gain)
        .chain(&s.stiffness)
        .chain(std::iter::once(&s.yaw))
        .map(|p| p.name.to_string())
        .collect()
}

fn stack(kind: AutopilotKind) -> Option<&'static Stack> {
    match kind {
        AutopilotKind::Px4 => Some(&PX4),
        AutopilotKind::ArduPilot => Some(&ARDUPILOT),
        AutopilotKind::Other => None,
    }
}

pub fn check(load: &IntegratorLoad, link: &LinkObservation) -> Vec<Finding> {
    let LinkObservation::Listened {
        heartbeat: Some(hb),
        autopilot_params,
        ..
    } = link
    else {
        return vec![];
    };
    let Some(s) = stack(hb.kind) else {
        return vec![];
    };
    let read = |name: &str| answered(autopilot_params, name);
    let [lim_roll, lim_pitch] = s.int_lim.map(|p| read(p.name));
    let [gain_roll, gain_pitch] = s.int_gain.map(|p| read(p.name));
    let [p, vel_p] = s.stiffness.map(|p| read(p.name));
    vec![
        integrator_limit(s, load, lim_roll, lim_pitch),
        integrator_gain(s, gain_roll, gain_pitch),
        position_stiffness(s, p, vel_p),
        yaw_headroom(s, read(s.yaw.name)),
    ]
}

/// A parameter's value as the autopilot stores it (REAL32), without the widening's digits.
fn shown(v: f64) -> f32 {
    v as f32
}

fn unread(s: &Stack, params: &[Param]) -> Finding {
    let names: Vec<&str> = params.iter().map(|p| p.name).collect();
    Finding::not_checked(
        Topic::Tuning,
        format!(
            "{} did not answer for {}: its effect on the swing is not judged",
            s.name,
            names.join(", ")
        ),
    )
}

fn integrator_limit(
    s: &Stack,
    load: &IntegratorLoad,
    roll: Option<f64>,
    pitch: Option<f64>,
) -> Finding {
    let (Some(roll), Some(pitch)) = (roll, pitch) else {
        return unread(s, &s.int_lim);
    };
    let [roll_p, pitch_p] = s.int_lim;
    let values = format!(
        "{} = {}, {} = {} (default {})",
        roll_p.name,
        shown(roll),
        pitch_p.name,
        shown(pitch),
        pitch_p.default
    );
    let [load_roll, load_pitch] = load.of(s.normalisation);
    let percent = |load: f64, lim: f64| 100.0 * load / lim.max(f64::MIN_POSITIVE);
    let what = format!(
        "{values}: the rate integrators hold the arm's static torque in a hover; with its {} kg \
         payload at the daemon's home pose the arm takes {load_roll:.3} of the roll integrator \
         and {load_pitch:.3} of the pitch integrator, {:.0} % and {:.0} % of these limits",
        load.payload_kg,
        percent(load_roll, roll),
        percent(load_pitch, pitch)
    );
    if load_roll > roll || load_pitch > pitch {
        let needed = load_roll.max(load_pitch);
        let to = if pitch_p.default > needed {
            format!("to {} (the default) or more", pitch_p.default)
        } else {
            format!("well above {needed:.3}, which the arm alone takes")
        };
        Finding::note(
            Topic::Tuning,
            format!("{what}: they cannot hold it; {}", s.low_limit_run),
            format!(
                "raise {} and {} {to}, or trim the arm's static torque (home pose, payload) \
                 below the limit",
                roll_p.name, pitch_p.name
            ),
        )
    } else {
        Finding::ok(Topic::Tuning, what)
    }
}

fn integrator_gain(s: &Stack, roll: Option<f64>, pitch: Option<f64>) -> Finding {
    let (Some(roll), Some(pitch)) = (roll, pitch) else {
        return unread(s, &s.int_gain);
    };
    let [roll_p, pitch_p] = s.int_gain;
    let k = roll.max(pitch) / pitch_p.default;
    let what = format!(
        "{} = {}, {} = {} ({k:.1}× the default {}): the rate integrators absorb a slow torque at \
         this rate, the same slow torque the swing takes over",
        roll_p.name,
        shown(roll),
        pitch_p.name,
        shown(pitch),
        pitch_p.default
    );
    if k > 1.5 {
        Finding::note(
            Topic::Tuning,
            format!("{what}; {}", s.high_gain_run),
            String::new(),
        )
    } else {
        Finding::ok(Topic::Tuning, what)
    }
}

fn position_stiffness(s: &Stack, p: Option<f64>, vel_p: Option<f64>) -> Finding {
    let (Some(p), Some(vel_p)) = (p, vel_p) else {
        return unread(s, &s.stiffness);
    };
    let [p0, v0] = s.stiffness.map(|p| p.default);
    let k = (p * vel_p) / (p0 * v0);
    let what = format!(
        "{} = {}, {} = {}: the position loop's stiffness (their product) is {k:.2}× the \
         default's ({p0} × {v0}); the drift a torque causes before the loop answers grows as it \
         softens, with the swing and without",
        s.stiffness[0].name,
        shown(p),
        s.stiffness[1].name,
        shown(vel_p)
    );
    if k < 0.67 {
        Finding::note(
            Topic::Tuning,
            format!("{what}; {}", s.soft_position_run),
            String::new(),
        )
    } else {
        Finding::ok(Topic::Tuning, what)
    }
}

fn yaw_headroom(s: &Stack, value: Option<f64>) -> Finding {
    let Some(v) = value else {
        return unread(s, &[s.yaw]);
    };
    Finding::ok(
        Topic::Tuning,
        format!(
            "{} = {}; the sweeps' cases where the swing did worse than none are mostly yaw \
             torques beyond the rotors' authority: the vehicle spins, and the daemon stands the \
             swing down above daemon.max_swing_yaw_rate_rad_s (the SITL's mixer, which those \
             runs flew, gives yaw what roll, pitch and thrust leave, {})",
            s.yaw.name,
            (s.yaw_meaning)(v),
            s.sitl_yaw
        ),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cli::doctor::findings::{Severity, ready};

    use crate::cli::doctor::checks::fixtures::heard_from as seen;

    /// The default configuration's load: the paper vehicle with its 0.4 kg ball.
    fn paper_load() -> IntegratorLoad {
        crate::cli::doctor::checks::fixtures::expectations().integrator_load
    }

    /// The healthy PX4's parameters (its tuning at PX4's defaults) with `name` set to `value`.
    fn px4_with(name: &str, value: f64) -> Vec<(String, f64)> {
        let mut p = crate::cli::doctor::checks::fixtures::px4_params();
        let entry = p
            .iter_mut()
            .find(|(n, _)| n == name)
            .expect("in the fixture");
        entry.1 = value;
        p
    }

    #[test]
    fn defaults_are_fine_and_each_interacting_value_is_named_with_its_runs() {
        let f = check(
            &paper_load(),
            &seen(AutopilotKind::Px4, px4_with("MC_AIRMODE", 0.0)),
        );
        assert_eq!(f.len(), 4);
        assert!(f.iter().all(|f| f.severity == Severity::Ok), "{f:#?}");
        assert!(f[0].what.contains("MC_PR_INT_LIM = 0.3") && f[0].what.contains("27 %"));
        for (name, value, expect) in [
            ("MC_PR_INT_LIM", 0.05, "cannot hold it"),
            ("MC_PITCHRATE_I", 0.5, "2.5× the default"),
            ("MPC_XY_P", 0.4, "0.42× the default"),
        ] {
            let f = check(
                &paper_load(),
                &seen(AutopilotKind::Px4, px4_with(name, value)),
            );
            let notes: Vec<_> = f.iter().filter(|f| f.severity == Severity::Note).collect();
            assert_eq!(notes.len(), 1, "{name}: {f:#?}");
            assert!(notes[0].what.contains(expect), "{name}: {}", notes[0].what);
            assert!(notes[0].what.contains(&format!("{name} = {value}")));
            assert!(ready(&f), "a note never refuses");
        }
        let f = check(
            &paper_load(),
            &seen(AutopilotKind::Px4, px4_with("MC_PR_INT_LIM", 0.05)),
        );
        assert!(
            f[0].fix
                .contains("raise MC_RR_INT_LIM and MC_PR_INT_LIM to 0.3")
        );
        let f = check(
            &paper_load(),
            &seen(AutopilotKind::Px4, px4_with("MC_AIRMODE", 2.0)),
        );
        assert!(
            f[3].what.contains("yaw keeps its authority"),
            "{}",
            f[3].what
        );
    }

    #[test]
    fn ardupilot_hears_of_its_own_parameters_and_unread_ones_are_said_so() {
        let f = check(
            &paper_load(),
            &seen(
                AutopilotKind::ArduPilot,
                vec![
                    ("ATC_RAT_RLL_IMAX".into(), 0.5),
                    ("ATC_RAT_PIT_IMAX".into(), 0.1),
                    ("MOT_YAW_HEADROOM".into(), 200.0),
                ],
            ),
        );
        assert_eq!(f[0].severity, Severity::Note);
        assert!(f[0].what.contains("ATC_RAT_PIT_IMAX = 0.1") && f[0].what.contains("114 %"));
        assert!(!f.iter().any(|f| f.what.contains("MC_")));
        // The gains and the position loop were not answered.
        assert_eq!(f[1].severity, Severity::NotChecked);
        assert!(
            f[1].what.contains("ATC_RAT_RLL_I, ATC_RAT_PIT_I"),
            "{}",
            f[1].what
        );
        assert_eq!(f[2].severity, Severity::NotChecked);
        assert!(f[3].what.contains("200 PWM"));
        assert!(check(&paper_load(), &seen(AutopilotKind::Other, vec![])).is_empty());
        assert!(params_to_read(AutopilotKind::ArduPilot).contains(&"PSC_VELXY_P".to_string()));
        assert!(params_to_read(AutopilotKind::Other).is_empty());
    }

    #[test]
    fn the_load_is_the_frames_and_either_axis_over_its_limit_is_named() {
        use crate::airframe::Airframe;
        let frame = |arm_m: f64| {
            Airframe::hex_x(arm_m, 8.54858e-6, 0.016, 1100.0)
                .unwrap()
                .mixer_frame([0.067, 0.067, 0.127])
        };
        let torque_nm = [0.05, -0.56, 0.0];
        let wide = IntegratorLoad::new(torque_nm, 0.4, &frame(0.275));
        let narrow = IntegratorLoad::new(torque_nm, 0.4, &frame(0.1375));
        for (w, n) in wide
            .px4
            .iter()
            .chain(&wide.ardupilot)
            .zip(narrow.px4.iter().chain(&narrow.ardupilot))
        {
            // Half the rotor arm, half the unit torque: the same torque is twice the share.
            assert!((n / w - 2.0).abs() < 1e-9, "{w} {n}");
        }
        // A roll load over the roll limit is named though pitch has room.
        let load = IntegratorLoad {
            payload_kg: 0.4,
            px4: [0.2, 0.01],
            ardupilot: [0.0; 2],
        };
        let f = check(
            &load,
            &seen(AutopilotKind::Px4, px4_with("MC_RR_INT_LIM", 0.1)),
        );
        assert_eq!(f[0].severity, Severity::Note, "{f:#?}");
        assert!(
            f[0].what.contains("0.200 of the roll integrator"),
            "{}",
            f[0].what
        );
        assert!(
            f[0].fix.contains("to 0.3 (the default) or more"),
            "{}",
            f[0].fix
        );
    }
}
