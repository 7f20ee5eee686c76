//! Which autopilot the vehicle claims to be, and so what its MAVLink side sends: the
//! heartbeat's autopilot type, which motor messages in which units, and the parameters that
//! say how motors map to output channels and how a thrust demand becomes a pulse
//! (../shared/reference/airframes.md §2-5):
//! - PX4: ACTUATOR_OUTPUT_STATUS and SERVO_OUTPUT_RAW carry each output channel's pulse in µs,
//!   ESC_STATUS the rotor speeds in rpm in motor order; PWM_MAIN_FUNCn (Motor1-12 = 101-112)
//!   maps channels to motors, PWM_MAIN_MINn/MAXn and THR_MDL_FAC shape the pulse.
//! - ArduPilot: SERVO_OUTPUT_RAW (port 0, outputs 1-16) and ESC_TELEMETRY_1_TO_4, 5_TO_8, ...
//!   (rpm by output channel), no ACTUATOR_OUTPUT_STATUS, no ESC_STATUS; SERVOn_FUNCTION
//!   (Motor1-8 = 33-40, Motor9-12 = 82-85) maps outputs to motors, MOT_PWM_MIN/MAX,
//!   MOT_SPIN_MIN/MAX and MOT_THST_EXPO shape the pulse.
//!
//! The heartbeat's vehicle type follows the rotor count as both autopilots set it: ArduPilot's
//! `AP_MotorsMatrix` (`setup_quad_matrix` QUADROTOR, `setup_hexa_matrix` and `setup_y6_matrix`
//! HEXAROTOR, `setup_octa_matrix` OCTOROTOR; a scripted matrix by its motor count: 3 TRICOPTER,
//! 4 QUADROTOR, 6 HEXAROTOR, 8 OCTOROTOR, else GENERIC) and PX4's multicopter start script
//! (`MAV_TYPE` from the mixer: quad 2, hexa_x/hexa_+/hexa_cox 13, octo_x/octo_+/octo_cox 14,
//! tri 15). So a Y6 (coaxial hex) is a HEXAROTOR on both.
//!
//! The autopilot's side of each thrust curve (thrust demand to pulse) is here; the daemon's
//! inverse is `aadc::thrust_model`, from the same published formulas, and the tests
//! round-trip the two. The built-in paper vehicle's convention (pulse linear in rotor speed,
//! 1000-2000 µs) is PX4's curve with THR_MDL_FAC = 1, which is this SITL's PX4 default.

use autopilot_params::{ardupilot as ap, px4};
use mavlink::dialects::ardupilotmega::{MavParamType, MavType};

use crate::autopilot::Controller;

/// The autopilot the SITL plays.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum AutopilotKind {
    #[default]
    Px4,
    ArduPilot,
}

impl std::str::FromStr for AutopilotKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "px4" => Ok(AutopilotKind::Px4),
            "ardupilot" => Ok(AutopilotKind::ArduPilot),
            other => Err(format!(
                "unknown autopilot kind {other:?}: px4 or ardupilot"
            )),
        }
    }
}

/// As `--autopilot-kind` takes it.
impl std::fmt::Display for AutopilotKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            AutopilotKind::Px4 => "px4",
            AutopilotKind::ArduPilot => "ardupilot",
        })
    }
}

/// One parameter as the autopilot stores it.
#[derive(Debug, Clone, PartialEq)]
pub struct Param {
    pub name: String,
    pub value: f64,
    pub kind: MavParamType,
}

/// What the vehicle claims to be, with its parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct Personality {
    kind: AutopilotKind,
    motors: usize,
    params: Vec<Param>,
}

pub use autopilot_params::ardupilot::motor_function as ardupilot_motor_function;
pub use autopilot_params::px4::motor_function as px4_motor_function;

/// The output channels the SITL has (SERVO1-16; PX4's PWM_MAIN are the first [`PX4_CHANNELS`]).
pub const CHANNELS: usize = ap::OUTPUTS;

/// PX4's PWM_MAIN outputs (an FMU with an IO board: MAIN 1-8).
pub const PX4_CHANNELS: usize = px4::MAIN_OUTPUTS;

/// The heartbeat's MAV_TYPE of a multirotor of `motors` rotors (the module doc says whose rule).
pub fn mav_type(motors: usize) -> MavType {
    match motors {
        3 => MavType::MAV_TYPE_TRICOPTER,
        4 => MavType::MAV_TYPE_QUADROTOR,
        6 => MavType::MAV_TYPE_HEXAROTOR,
        8 => MavType::MAV_TYPE_OCTOROTOR,
        _ => MavType::MAV_TYPE_GENERIC,
    }
}

impl Personality {
    /// The autopilot's parameters for a vehicle of `motors` rotors, motor k on channel k, with
    /// the defaults of the paper vehicle (PX4) or of ArduPilot.
    pub fn new(kind: AutopilotKind, motors: usize) -> Personality {
        let channels: Vec<usize> = (0..motors).collect();
        Personality::for_outputs(kind, &channels)
            .expect("motor k on output k: every autopilot has an output for each of 8 motors")
    }

    /// The autopilot's parameters for a vehicle whose motor k (0-based) is on output channel
    /// `motor_channels[k]` (0-based), with the defaults of the paper vehicle (PX4) or of
    /// ArduPilot; an error names a channel the autopilot does not have.
    pub fn for_outputs(
        kind: AutopilotKind,
        motor_channels: &[usize],
    ) -> Result<Personality, String> {
        let outputs = match kind {
            AutopilotKind::Px4 => PX4_CHANNELS,
            AutopilotKind::ArduPilot => CHANNELS,
        };
        if let Some((motor, ch)) = motor_channels
            .iter()
            .enumerate()
            .find(|(_, ch)| **ch >= outputs)
        {
            return Err(format!(
                "motor {} on output {}: this autopilot has outputs 1-{outputs}",
                motor + 1,
                ch + 1
            ));
        }
        let motor_on = |n: usize| motor_channels.iter().position(|ch| ch + 1 == n);
        let mut params = Vec::new();
        let mut add =
            |name: String, value: f64, kind: MavParamType| params.push(Param { name, value, kind });
        use MavParamType::*;
        match kind {
            AutopilotKind::Px4 => {
                for n in 1..=PX4_CHANNELS {
                    let function = motor_on(n).map_or(0.0, |m| px4_motor_function(m + 1));
                    add(px4::output_function(n), function, MAV_PARAM_TYPE_INT32);
                }
                for n in 1..=PX4_CHANNELS {
                    add(
                        px4::output_min(n),
                        px4::OUTPUT_MIN_DEFAULT_US,
                        MAV_PARAM_TYPE_INT32,
                    );
                    add(
                        px4::output_max(n),
                        px4::OUTPUT_MAX_DEFAULT_US,
                        MAV_PARAM_TYPE_INT32,
                    );
                }
                // The paper vehicle's pulse linear in rotor speed, not PX4's default 0.
                let fac = px4::SPEED_LINEAR_THR_MDL_FAC;
                add(px4::THR_MDL_FAC.name.into(), fac, MAV_PARAM_TYPE_REAL32);
            }
            AutopilotKind::ArduPilot => {
                for n in 1..=CHANNELS {
                    let function = motor_on(n).map_or(0.0, |m| ardupilot_motor_function(m + 1));
                    add(ap::output_function(n), function, MAV_PARAM_TYPE_INT16);
                }
                for p in [ap::MOT_PWM_MIN, ap::MOT_PWM_MAX] {
                    add(p.name.into(), p.default, MAV_PARAM_TYPE_INT16);
                }
                for p in [ap::MOT_SPIN_MIN, ap::MOT_SPIN_MAX, ap::MOT_THST_EXPO] {
                    add(p.name.into(), p.default, MAV_PARAM_TYPE_REAL32);
                }
            }
        }
        Ok(Personality {
            kind,
            motors: motor_channels.len(),
            params,
        })
    }

    /// The personality of [`for_outputs`](Self::for_outputs) with `NAME=VALUE` settings applied
    /// in order (`aadc-sitl --param`).
    pub fn with_settings(
        kind: AutopilotKind,
        motor_channels: &[usize],
        settings: &[String],
    ) -> Result<Personality, String> {
        Personality::with_cascade_settings(kind, motor_channels, Controller::Paper, settings)
    }

    /// The personality of [`for_outputs`](Self::for_outputs) that also serves the parameters of
    /// the cascade `controller` ([`serve_cascade`](Self::serve_cascade)), with `NAME=VALUE`
    /// settings applied in order to either kind.
    pub fn with_cascade_settings(
        kind: AutopilotKind,
        motor_channels: &[usize],
        controller: Controller,
        settings: &[String],
    ) -> Result<Personality, String> {
        let mut p = Personality::for_outputs(kind, motor_channels)?;
        p.serve_cascade(controller);
        p.apply(settings)?;
        Ok(p)
    }

    /// Also serves the parameters of the cascade `controller` at their defaults (none for the
    /// paper's): the vehicle flies the cascade's values as they are served (`Vehicle::new`).
    pub fn serve_cascade(&mut self, controller: Controller) {
        for (name, value) in controller.default_tuning() {
            if self.param(name).is_none() {
                self.params.push(Param {
                    name: name.to_string(),
                    value,
                    kind: MavParamType::MAV_PARAM_TYPE_REAL32,
                });
            }
        }
    }

    /// Applies `NAME=VALUE` settings in order, then checks the output map as a whole.
    pub fn apply(&mut self, settings: &[String]) -> Result<(), String> {
        for setting in settings {
            let (name, value) = setting
                .split_once('=')
                .ok_or_else(|| format!("parameter setting {setting:?}: expected NAME=VALUE"))?;
            let value: f64 = value
                .trim()
                .parse()
                .map_err(|_| format!("parameter setting {setting:?}: {value:?} is not a number"))?;
            self.set(name.trim(), value)?;
        }
        self.motor_channels()?;
        self.check_pulse_spans()
    }

    /// Each output's pulse range against [`autopilot_params::pulse_span_ok`], the rule the
    /// daemon's configuration is held to: a minimum and a maximum are only consistent
    /// together, so they are checked once every setting is in.
    fn check_pulse_spans(&self) -> Result<(), String> {
        let pairs: Vec<(String, String)> = match self.kind {
            AutopilotKind::Px4 => (1..=px4::MAIN_OUTPUTS)
                .map(|n| (px4::output_min(n), px4::output_max(n)))
                .collect(),
            AutopilotKind::ArduPilot => {
                vec![(ap::MOT_PWM_MIN.name.into(), ap::MOT_PWM_MAX.name.into())]
            }
        };
        for (min_name, max_name) in pairs {
            let (Some(min_us), Some(max_us)) = (self.param(&min_name), self.param(&max_name))
            else {
                continue;
            };
            if !autopilot_params::pulse_span_ok(min_us, max_us) {
                return Err(format!(
                    "{max_name} = {max_us:?}: expected at least {} µs above {min_name} = {min_us:?}",
                    autopilot_params::MIN_PULSE_SPAN_US
                ));
            }
        }
        Ok(())
    }

    pub fn kind(&self) -> AutopilotKind {
        self.kind
    }

    /// How many motors the vehicle has.
    pub fn motors(&self) -> usize {
        self.motors
    }

    /// The heartbeat's vehicle type.
    pub fn mav_type(&self) -> MavType {
        mav_type(self.motors)
    }

    pub fn params(&self) -> &[Param] {
        &self.params
    }

    pub fn param(&self, name: &str) -> Option<f64> {
        self.params.iter().find(|p| p.name == name).map(|p| p.value)
    }

    /// Sets an existing parameter (a `--param NAME=VALUE` of `aadc-sitl`). The output map is
    /// checked as a whole (`motor_channels`) once every setting is in.
    pub fn set(&mut self, name: &str, value: f64) -> Result<(), String> {
        let Some(p) = self.params.iter_mut().find(|p| p.name == name) else {
            return Err(format!("{name} is not a parameter of this autopilot"));
        };
        if !value.is_finite() {
            return Err(format!("{name} = {value} is not a number"));
        }
        let range = match self.kind {
            AutopilotKind::Px4 => px4::output_range(name),
            AutopilotKind::ArduPilot => ap::output_range(name),
        };
        if let Some((lo, hi)) = range.filter(|(lo, hi)| !(*lo..=*hi).contains(&value)) {
            return Err(format!("{name} = {value:?}: expected {lo}..={hi}"));
        }
        p.value = value;
        Ok(())
    }

    /// The output channel (0-based) of each motor, from the output functions.
    pub fn motor_channels(&self) -> Result<Vec<usize>, String> {
        (1..=self.motors)
            .map(|k| {
                let (output_function, function): (fn(usize) -> String, f64) = match self.kind {
                    AutopilotKind::Px4 => (px4::output_function, px4_motor_function(k)),
                    AutopilotKind::ArduPilot => (ap::output_function, ardupilot_motor_function(k)),
                };
                let found: Vec<usize> = (1..=CHANNELS)
                    .filter(|&n| self.param(&output_function(n)) == Some(function))
                    .collect();
                match found.as_slice() {
                    [n] => Ok(n - 1),
                    [] => Err(format!("no output has motor {k}'s function {function}")),
                    _ => Err(format!(
                        "motor {k}'s function {function} is on outputs {found:?}"
                    )),
                }
            })
            .collect()
    }

    /// The pulse (µs) on a motor's channel for a thrust demand of `fraction` (0..=1 of full
    /// thrust), as the autopilot's mixer output stage makes it.
    pub fn pulse_us(&self, channel: usize, fraction: f64) -> f64 {
        let t = if fraction.is_finite() {
            fraction.clamp(0.0, 1.0)
        } else {
            0.0
        };
        let n = channel + 1;
        let get = |name: String, default: f64| self.param(&name).unwrap_or(default);
        let get_p = |p: autopilot_params::Param| self.param(p.name).unwrap_or(p.default);
        match self.kind {
            AutopilotKind::Px4 => {
                let (min, max) = (
                    get(px4::output_min(n), px4::OUTPUT_MIN_DEFAULT_US),
                    get(px4::output_max(n), px4::OUTPUT_MAX_DEFAULT_US),
                );
                let s = quadratic_inverse(get_p(px4::THR_MDL_FAC), t);
                min + (max - min) * s
            }
            AutopilotKind::ArduPilot => {
                let (min, max) = (get_p(ap::MOT_PWM_MIN), get_p(ap::MOT_PWM_MAX));
                let (spin_min, spin_max) = (get_p(ap::MOT_SPIN_MIN), get_p(ap::MOT_SPIN_MAX));
                let r = quadratic_inverse(get_p(ap::MOT_THST_EXPO), t);
                let a = spin_min + (spin_max - spin_min) * r;
                min + (max - min) * a
            }
        }
    }
}

/// The `x` in 0..=1 with `e·x² + (1 − e)·x = t`: PX4's FunctionMotors inversion of
/// THR_MDL_FAC and ArduPilot's `thrust_to_actuator` with battery compensation off (b = L = 1).
pub fn quadratic_inverse(e: f64, t: f64) -> f64 {
    let x = if e.abs() < 1e-9 {
        t
    } else {
        ((e - 1.0) + ((1.0 - e) * (1.0 - e) + 4.0 * e * t).max(0.0).sqrt()) / (2.0 * e)
    };
    x.clamp(0.0, 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEX: [usize; 6] = [0, 1, 2, 3, 4, 5];

    #[test]
    fn default_maps_put_motor_k_on_output_k() {
        for kind in [AutopilotKind::Px4, AutopilotKind::ArduPilot] {
            let p = Personality::new(kind, 6);
            assert_eq!(p.motor_channels().unwrap(), vec![0, 1, 2, 3, 4, 5]);
        }
        let p = Personality::new(AutopilotKind::ArduPilot, 6);
        assert_eq!(p.param("SERVO3_FUNCTION"), Some(35.0));
        assert_eq!(ardupilot_motor_function(9), 82.0);
    }

    #[test]
    fn a_channel_map_becomes_the_output_functions() {
        // A quad wired to outputs 5, 6, 1, 2: the functions sit on those outputs only.
        let map = [4, 5, 0, 1];
        let px4 = Personality::for_outputs(AutopilotKind::Px4, &map).unwrap();
        assert_eq!(px4.motor_channels().unwrap(), map);
        let functions: Vec<f64> = (1..=8)
            .map(|n| px4.param(&format!("PWM_MAIN_FUNC{n}")).unwrap())
            .collect();
        assert_eq!(functions, [103.0, 104.0, 0.0, 0.0, 101.0, 102.0, 0.0, 0.0]);
        let ap = Personality::for_outputs(AutopilotKind::ArduPilot, &[11, 0, 1, 2]).unwrap();
        assert_eq!(ap.param("SERVO12_FUNCTION"), Some(33.0));
        assert_eq!(ap.param("SERVO3_FUNCTION"), Some(36.0));
        assert_eq!(ap.param("SERVO4_FUNCTION"), Some(0.0));
        assert_eq!(ap.motor_channels().unwrap(), [11, 0, 1, 2]);
        // PX4 has no PWM_MAIN9.
        let e = Personality::for_outputs(AutopilotKind::Px4, &[0, 1, 2, 8]).unwrap_err();
        assert!(
            e.contains("motor 4 on output 9") && e.contains("1-8"),
            "{e}"
        );
        assert_eq!(px4.motors(), 4);
        assert_eq!(px4.mav_type(), MavType::MAV_TYPE_QUADROTOR);
        assert_eq!(mav_type(6), MavType::MAV_TYPE_HEXAROTOR);
        assert_eq!(mav_type(8), MavType::MAV_TYPE_OCTOROTOR);
        assert_eq!(mav_type(5), MavType::MAV_TYPE_GENERIC);
    }

    #[test]
    fn a_motor_on_two_outputs_or_none_is_refused() {
        let twice = |kind, setting: &str| {
            Personality::with_settings(kind, &HEX, &[setting.to_string()]).unwrap_err()
        };
        assert!(twice(AutopilotKind::Px4, "PWM_MAIN_FUNC2=101").contains("outputs [1, 2]"));
        assert!(twice(AutopilotKind::ArduPilot, "SERVO6_FUNCTION=0").contains("no output"));
        assert!(twice(AutopilotKind::Px4, "NOT_A_PARAM=1").contains("not a parameter"));
        assert!(twice(AutopilotKind::Px4, "THR_MDL_FAC").contains("NAME=VALUE"));
        // An output parameter outside what its project takes, said with the range.
        for (kind, setting, said) in [
            (
                AutopilotKind::Px4,
                "THR_MDL_FAC=1e300",
                "THR_MDL_FAC = 1e300: expected 0..=1",
            ),
            (
                AutopilotKind::Px4,
                "PWM_MAIN_MIN3=500",
                "PWM_MAIN_MIN3 = 500.0: expected 800..=1400",
            ),
            (
                AutopilotKind::Px4,
                "PWM_MAIN_MAX8=2500",
                "expected 1600..=2200",
            ),
            (
                AutopilotKind::ArduPilot,
                "MOT_SPIN_MAX=0.5",
                "expected 0.9..=1",
            ),
            (
                AutopilotKind::ArduPilot,
                "MOT_THST_EXPO=-2",
                "expected -1..=1",
            ),
            (
                AutopilotKind::ArduPilot,
                "MOT_PWM_MIN=0",
                "expected 800..=2200",
            ),
        ] {
            let err = twice(kind, setting);
            assert!(err.contains(said), "{setting}: {err}");
        }
        // Within them, and the parameters without one (output functions), taken.
        Personality::with_settings(
            AutopilotKind::Px4,
            &HEX,
            &["THR_MDL_FAC=0.4".into(), "PWM_MAIN_MIN1=1100".into()],
        )
        .unwrap();
        // A pulse range is checked whole, with the rule the daemon's configuration has.
        let flat = Personality::with_settings(
            AutopilotKind::ArduPilot,
            &HEX,
            &["MOT_PWM_MIN=1500".into(), "MOT_PWM_MAX=1450".into()],
        )
        .unwrap_err();
        assert!(
            flat.contains(
                "MOT_PWM_MAX = 1450.0: expected at least 100 µs above MOT_PWM_MIN = 1500.0"
            ),
            "{flat}"
        );
        let narrow = Personality::with_settings(
            AutopilotKind::Px4,
            &HEX,
            &["PWM_MAIN_MIN4=1400".into(), "PWM_MAIN_MAX4=1600".into()],
        );
        assert!(narrow.is_ok(), "{narrow:?}");
        // Raised in the order that passes through a narrow range on the way: taken.
        Personality::with_settings(
            AutopilotKind::ArduPilot,
            &HEX,
            &["MOT_PWM_MIN=1950".into(), "MOT_PWM_MAX=2100".into()],
        )
        .unwrap();
        // A swap is two settings that are only consistent together.
        let swapped = Personality::with_settings(
            AutopilotKind::Px4,
            &HEX,
            &["PWM_MAIN_FUNC1=102".into(), "PWM_MAIN_FUNC2=101".into()],
        )
        .unwrap();
        assert_eq!(swapped.motor_channels().unwrap()[..2], [1, 0]);
    }

    #[test]
    fn the_curves_are_the_published_formulas() {
        // PX4 THR_MDL_FAC = 0.3 at a 50 % thrust demand: s solves 0.3 s² + 0.7 s = 0.5.
        let mut p = Personality::new(AutopilotKind::Px4, 6);
        p.set("THR_MDL_FAC", 0.3).unwrap();
        let s = (p.pulse_us(0, 0.5) - 1000.0) / 1000.0;
        assert!((0.3 * s * s + 0.7 * s - 0.5).abs() < 1e-12);
        // ArduPilot defaults: zero thrust is MOT_SPIN_MIN, full thrust MOT_SPIN_MAX.
        let a = Personality::new(AutopilotKind::ArduPilot, 6);
        assert!((a.pulse_us(0, 0.0) - 1150.0).abs() < 1e-9);
        assert!((a.pulse_us(0, 1.0) - 1950.0).abs() < 1e-9);
        let r = quadratic_inverse(0.65, 0.4);
        assert!((0.65 * r * r + 0.35 * r - 0.4).abs() < 1e-12);
        // The paper vehicle: pulse linear in speed, thrust fraction (Ω/Ω_max)².
        let paper = Personality::new(AutopilotKind::Px4, 6);
        assert!((paper.pulse_us(0, 0.25) - 1500.0).abs() < 1e-9);
    }
}
