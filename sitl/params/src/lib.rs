//! The PX4 and ArduPilot parameters that more than one part of aadc must agree on: their
//! names, their defaults in each project's own units, and how each project numbers its motor
//! output functions (../shared/reference/airframes.md §2-5). The SITL's PX4 and ArduPilot
//! cascades fly these defaults and its personalities serve them; `aadc doctor` asks a real
//! autopilot for the same names and judges its answers against the same defaults; the
//! configuration's thrust-curve keys default to them. [`gain_scale`] is how each project's
//! mixer normalises torque, which the SITL's rate gains and the doctor's integrator loads both
//! need. A leaf crate (nalgebra its one dependency), so that the onboard build, which leaves
//! the simulation (the `sitl` crate) out, reads it too.

pub mod gain_scale;

/// The least a motor's maximum pulse lies above its minimum, µs. Thrust is read off where the
/// pulse sits between the two, so a narrower range makes a microsecond of jitter a large
/// share of the thrust (at 100 µs, 1 %), and a maximum at or below the minimum no thrust curve
/// at all.
pub const MIN_PULSE_SPAN_US: f64 = 100.0;

/// Whether a motor's pulse range, minimum `min_us` to maximum `max_us`, is one aadc flies:
/// the maximum at least [`MIN_PULSE_SPAN_US`] above the minimum. The one rule for the
/// daemon's configuration (`vehicle.pwm_min_us` / `pwm_max_us`) and the SITL's parameters
/// (PX4's PWM_MAIN_MINn / MAXn, ArduPilot's MOT_PWM_MIN / MAX).
pub fn pulse_span_ok(min_us: f64, max_us: f64) -> bool {
    max_us >= min_us + MIN_PULSE_SPAN_US
}

/// One parameter: its name as the autopilot stores it, its default in the project's units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Param {
    pub name: &'static str,
    pub default: f64,
}

const fn param(name: &'static str, default: f64) -> Param {
    Param { name, default }
}

/// PX4 (output functions from `output_functions.yaml`, pulse limits from `pwm_out/module.yaml`,
/// the thrust model from `motor_params.yaml`; the tuning from PX4's parameter reference).
pub mod px4 {
    use super::{Param, param};

    /// The PWM_MAIN outputs (an FMU with an IO board: MAIN 1-8).
    pub const MAIN_OUTPUTS: usize = 8;

    /// The output function of motor k (1-based): Motor1-12 = 101-112.
    pub fn motor_function(k: usize) -> f64 {
        100.0 + k as f64
    }

    /// Output n's (1-based) function parameter.
    pub fn output_function(n: usize) -> String {
        format!("PWM_MAIN_FUNC{n}")
    }

    /// Output n's (1-based) minimum pulse, µs (default 1000).
    pub fn output_min(n: usize) -> String {
        format!("PWM_MAIN_MIN{n}")
    }

    /// Output n's (1-based) maximum pulse, µs (default 2000).
    pub fn output_max(n: usize) -> String {
        format!("PWM_MAIN_MAX{n}")
    }

    pub const OUTPUT_MIN_DEFAULT_US: f64 = 1000.0;
    pub const OUTPUT_MAX_DEFAULT_US: f64 = 2000.0;
    /// The values PX4 takes for PWM_MAIN_MINn and PWM_MAIN_MAXn, µs (`pwm_out/module.yaml`).
    pub const OUTPUT_MIN_RANGE_US: (f64, f64) = (800.0, 1400.0);
    pub const OUTPUT_MAX_RANGE_US: (f64, f64) = (1600.0, 2200.0);
    /// The values PX4 takes for THR_MDL_FAC.
    pub const THR_MDL_FAC_RANGE: (f64, f64) = (0.0, 1.0);

    /// The range PX4 takes for the output parameter `name` (a minimum or maximum pulse, the
    /// thrust model factor), if it is one of those.
    pub fn output_range(name: &str) -> Option<(f64, f64)> {
        let numbered = |prefix: &str| {
            name.strip_prefix(prefix).is_some_and(|n| {
                n.parse::<usize>()
                    .is_ok_and(|n| (1..=MAIN_OUTPUTS).contains(&n))
            })
        };
        if name == THR_MDL_FAC.name {
            Some(THR_MDL_FAC_RANGE)
        } else if numbered("PWM_MAIN_MIN") {
            Some(OUTPUT_MIN_RANGE_US)
        } else if numbered("PWM_MAIN_MAX") {
            Some(OUTPUT_MAX_RANGE_US)
        } else {
            None
        }
    }

    /// The thrust model factor: thrust = f·s² + (1 − f)·s of the output s (0..1).
    pub const THR_MDL_FAC: Param = param("THR_MDL_FAC", 0.0);

    /// The THR_MDL_FAC that makes rotor speed linear in the output (thrust ∝ speed², so
    /// thrust = s²): the paper vehicle's convention, the daemon's `speed_linear` model.
    pub const SPEED_LINEAR_THR_MDL_FAC: f64 = 1.0;

    /// Roll, pitch and yaw rate integrator limits (normalised torque).
    pub const MC_RR_INT_LIM: Param = param("MC_RR_INT_LIM", 0.3);
    pub const MC_PR_INT_LIM: Param = param("MC_PR_INT_LIM", 0.3);
    pub const MC_YR_INT_LIM: Param = param("MC_YR_INT_LIM", 0.3);
    /// Roll, pitch and yaw rate integrator gains.
    pub const MC_ROLLRATE_I: Param = param("MC_ROLLRATE_I", 0.2);
    pub const MC_PITCHRATE_I: Param = param("MC_PITCHRATE_I", 0.2);
    pub const MC_YAWRATE_I: Param = param("MC_YAWRATE_I", 0.1);
    /// The position loop's gain, 1/s.
    pub const MPC_XY_P: Param = param("MPC_XY_P", 0.95);
    /// The horizontal velocity loop's gain, (m/s²)/(m/s).
    pub const MPC_XY_VEL_P_ACC: Param = param("MPC_XY_VEL_P_ACC", 1.8);
    /// Airmode: 0 off, 1 roll/pitch, 2 roll/pitch/yaw.
    pub const MC_AIRMODE: Param = param("MC_AIRMODE", 0.0);
}

/// ArduPilot Copter (output functions from `SRV_Channel`, the motor curve from
/// `AP_MotorsMulticopter`; the tuning from Copter's parameter reference).
pub mod ardupilot {
    use super::{Param, param};

    /// The SERVOn outputs (SERVO_OUTPUT_RAW port 0 carries 1-16).
    pub const OUTPUTS: usize = 16;

    /// The SERVOn_FUNCTION of motor k (1-based): Motor1-8 = 33-40, Motor9-12 = 82-85.
    pub fn motor_function(k: usize) -> f64 {
        if k <= 8 {
            32.0 + k as f64
        } else {
            73.0 + k as f64
        }
    }

    /// Output n's (1-based) function parameter.
    pub fn output_function(n: usize) -> String {
        format!("SERVO{n}_FUNCTION")
    }

    /// The motors' pulse range, µs: 1000-2000 in newer builds (older ones default to 0, the
    /// throttle channel's range).
    pub const MOT_PWM_MIN: Param = param("MOT_PWM_MIN", 1000.0);
    pub const MOT_PWM_MAX: Param = param("MOT_PWM_MAX", 2000.0);
    /// Where thrust starts and ends, as fractions of the pulse range.
    pub const MOT_SPIN_MIN: Param = param("MOT_SPIN_MIN", 0.15);
    pub const MOT_SPIN_MAX: Param = param("MOT_SPIN_MAX", 0.95);
    /// The thrust curve's expo: thrust = e·a² + (1 − e)·a of the spin range's fraction a.
    pub const MOT_THST_EXPO: Param = param("MOT_THST_EXPO", 0.65);
    /// The values Copter takes for MOT_PWM_MIN/MAX as pulses, µs (0, "the throttle
    /// channel's", is not one: give that channel's pulse itself).
    pub const MOT_PWM_RANGE_US: (f64, f64) = (800.0, 2200.0);
    /// The values Copter takes for MOT_SPIN_MIN, MOT_SPIN_MAX and MOT_THST_EXPO.
    pub const MOT_SPIN_MIN_RANGE: (f64, f64) = (0.0, 0.3);
    pub const MOT_SPIN_MAX_RANGE: (f64, f64) = (0.9, 1.0);
    pub const MOT_THST_EXPO_RANGE: (f64, f64) = (-1.0, 1.0);

    /// The range Copter takes for the motor parameter `name` (the pulse range, the spin
    /// range, the expo), if it is one of those.
    pub fn output_range(name: &str) -> Option<(f64, f64)> {
        [
            (MOT_PWM_MIN, MOT_PWM_RANGE_US),
            (MOT_PWM_MAX, MOT_PWM_RANGE_US),
            (MOT_SPIN_MIN, MOT_SPIN_MIN_RANGE),
            (MOT_SPIN_MAX, MOT_SPIN_MAX_RANGE),
            (MOT_THST_EXPO, MOT_THST_EXPO_RANGE),
        ]
        .into_iter()
        .find_map(|(p, range)| (p.name == name).then_some(range))
    }

    /// Roll, pitch and yaw rate integrator limits (normalised torque).
    pub const ATC_RAT_RLL_IMAX: Param = param("ATC_RAT_RLL_IMAX", 0.5);
    pub const ATC_RAT_PIT_IMAX: Param = param("ATC_RAT_PIT_IMAX", 0.5);
    pub const ATC_RAT_YAW_IMAX: Param = param("ATC_RAT_YAW_IMAX", 0.5);
    /// Roll, pitch and yaw rate integrator gains.
    pub const ATC_RAT_RLL_I: Param = param("ATC_RAT_RLL_I", 0.135);
    pub const ATC_RAT_PIT_I: Param = param("ATC_RAT_PIT_I", 0.135);
    pub const ATC_RAT_YAW_I: Param = param("ATC_RAT_YAW_I", 0.018);
    /// The position loop's gain, 1/s.
    pub const PSC_POSXY_P: Param = param("PSC_POSXY_P", 1.0);
    /// The horizontal velocity loop's gain, (m/s²)/(m/s).
    pub const PSC_VELXY_P: Param = param("PSC_VELXY_P", 2.0);
    /// The output range the mixer keeps for yaw, PWM.
    pub const MOT_YAW_HEADROOM: Param = param("MOT_YAW_HEADROOM", 200.0);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn motor_functions_are_the_projects_numbers() {
        assert_eq!(px4::motor_function(1), 101.0);
        assert_eq!(px4::motor_function(12), 112.0);
        assert_eq!(ardupilot::motor_function(1), 33.0);
        assert_eq!(ardupilot::motor_function(8), 40.0);
        assert_eq!(ardupilot::motor_function(9), 82.0);
        assert_eq!(ardupilot::motor_function(12), 85.0);
        assert_eq!(px4::output_min(3), "PWM_MAIN_MIN3");
        assert_eq!(ardupilot::output_function(12), "SERVO12_FUNCTION");
    }
}
