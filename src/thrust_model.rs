//! What an autopilot's motor output values mean: which output channel drives which motor, and
//! the thrust curve that turned the motor's thrust demand into the channel's value.
//!
//! The autopilots do not report rotor speeds or thrusts: they report what they wrote to the
//! output channels, in the driver's units (µs for PWM), in channel order (method.md, "Vehicle";
//! ../shared/reference/airframes.md §2-4). To rebuild the propellers' torque the daemon undoes
//! the autopilot's own linearisation:
//! - `speed_linear` (the built-in paper vehicle): `s = (PWM − min)/(max − min)` is the rotor
//!   speed over its maximum, so the thrust fraction is `s²` (PX4's curve with THR_MDL_FAC = 1);
//! - `px4`: thrust fraction `f·s² + (1 − f)·s`, `f` = THR_MDL_FAC, `s` as above with
//!   PWM_MAIN_MINn/MAXn (per output: each motor has its own range);
//! - `ardupilot`: `a = (PWM − MOT_PWM_MIN)/(MOT_PWM_MAX − MOT_PWM_MIN)`,
//!   `r = (a − MOT_SPIN_MIN)/(MOT_SPIN_MAX − MOT_SPIN_MIN)`, thrust fraction `e·r² + (1 − e)·r`,
//!   `e` = MOT_THST_EXPO (battery compensation off, ArduPilot's default).
//!
//! A thrust fraction is of the rotor's full thrust `k_f Ω_max²`, so the rotor speed is
//! `Ω_max √fraction`. The autopilot's side of each curve (thrust demand to µs) lives in the
//! SITL (`sitl::mav::personality`), written from the same formulas; the tests round-trip them.

use crate::airframe::geometry::MAX_ROTORS;
use crate::config::{PulseUs, ThrustModelKind, VehicleConfig};

/// The lowest and highest pulse any autopilot drives an ESC with (PX4's PWM_MAIN_MINn and
/// PWM_MAIN_MAXn ranges: 800..1400 and 1600..2200 µs). A value outside is no motor command.
pub const PWM_LIMITS_US: (f64, f64) = (
    autopilot_params::px4::OUTPUT_MIN_RANGE_US.0,
    autopilot_params::px4::OUTPUT_MAX_RANGE_US.1,
);

/// The most output channels one message can name: SERVO_OUTPUT_RAW port 0 carries outputs
/// 1-16 (ArduPilot: port 1 is 17-32), PX4 has at most 16 PWM_MAIN outputs.
pub const MAX_OUTPUT_CHANNEL: u8 = 16;

/// The curve from a channel's value to its motor's thrust.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ThrustCurve {
    /// Rotor speed linear in the pulse.
    SpeedLinear,
    /// PX4's THR_MDL_FAC.
    Px4 { thr_mdl_fac: f64 },
    /// ArduPilot's MOT_SPIN_MIN/MAX and MOT_THST_EXPO.
    ArduPilot {
        spin_min: f64,
        spin_max: f64,
        thrust_expo: f64,
    },
}

/// A channel value's meaning: each motor's pulse range and the curve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThrustModel {
    /// Motor i's pulse of zero and of full output, µs (its output channel's range).
    pub ranges_us: [(f64, f64); MAX_ROTORS],
    pub curve: ThrustCurve,
}

impl ThrustModel {
    /// The model `vehicle.thrust_model` and its parameters name.
    pub fn from_config(v: &VehicleConfig) -> ThrustModel {
        let curve = match v.thrust_model {
            ThrustModelKind::SpeedLinear => ThrustCurve::SpeedLinear,
            ThrustModelKind::Px4 => ThrustCurve::Px4 {
                thr_mdl_fac: v.thr_mdl_fac,
            },
            ThrustModelKind::Ardupilot => ThrustCurve::ArduPilot {
                spin_min: v.spin_min,
                spin_max: v.spin_max,
                thrust_expo: v.thrust_expo,
            },
        };
        ThrustModel {
            ranges_us: std::array::from_fn(|i| (v.pwm_min_us.motor(i), v.pwm_max_us.motor(i))),
            curve,
        }
    }

    /// Motor `motor`'s (0-based) pulse range, µs.
    pub fn range_us(&self, motor: usize) -> (f64, f64) {
        self.ranges_us
            .get(motor)
            .copied()
            .unwrap_or((f64::NAN, f64::NAN))
    }

    /// The fraction of full thrust (0..=1) a pulse of `pwm_us` makes on motor `motor`
    /// (0-based). Pulses below the curve's start make none and above its end full thrust, as
    /// the autopilot's own inverse clamps.
    pub fn thrust_fraction(&self, motor: usize, pwm_us: f64) -> f64 {
        let (min_us, max_us) = self.range_us(motor);
        let s = (pwm_us - min_us) / (max_us - min_us);
        let fraction = match self.curve {
            ThrustCurve::SpeedLinear => {
                let s = s.clamp(0.0, 1.0);
                s * s
            }
            ThrustCurve::Px4 { thr_mdl_fac: f } => {
                let s = s.clamp(0.0, 1.0);
                f * s * s + (1.0 - f) * s
            }
            ThrustCurve::ArduPilot {
                spin_min,
                spin_max,
                thrust_expo: e,
            } => {
                let r = ((s - spin_min) / (spin_max - spin_min)).clamp(0.0, 1.0);
                e * r * r + (1.0 - e) * r
            }
        };
        fraction.clamp(0.0, 1.0)
    }

    /// The rotor speed over its maximum (0..=1) for a pulse of `pwm_us` on motor `motor`.
    pub fn speed_fraction(&self, motor: usize, pwm_us: f64) -> f64 {
        self.thrust_fraction(motor, pwm_us).sqrt()
    }
}

/// Why a channel map or thrust curve is refused: the key, what it must be, what it is.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("key `{key}`: expected {expected}, got {got}")]
pub struct OutputConfigError {
    pub key: String,
    pub expected: String,
    pub got: String,
}

fn refuse(key: &str, expected: String, got: String) -> Result<(), OutputConfigError> {
    Err(OutputConfigError {
        key: key.to_string(),
        expected,
        got,
    })
}

/// Each motor's output channel (1-based): `vehicle.output_channels`, or motor i on output i
/// when it is empty (both autopilots' default: ArduPilot's `set_aux_channel_default`, PX4's
/// airframes).
pub fn output_channels(configured: &[u8], motors: usize) -> Vec<u8> {
    if configured.is_empty() {
        (1..=motors.min(usize::from(MAX_OUTPUT_CHANNEL)) as u8).collect()
    } else {
        configured.to_vec()
    }
}

/// `vehicle.output_channels` for an airframe of `motors` rotors: empty, or one channel per
/// motor, each named once, within 1..=16.
pub fn check_output_channels(channels: &[u8], motors: usize) -> Result<(), OutputConfigError> {
    const KEY: &str = "vehicle.output_channels";
    if channels.is_empty() {
        return Ok(());
    }
    if channels.len() != motors {
        return refuse(
            KEY,
            format!(
                "one output channel for each of the airframe's {motors} motors \
                 (motor i on output_channels[i-1])"
            ),
            format!("{} channels {channels:?}", channels.len()),
        );
    }
    for (i, &c) in channels.iter().enumerate() {
        if !(1..=MAX_OUTPUT_CHANNEL).contains(&c) {
            return refuse(
                KEY,
                format!(
                    "channels 1..={MAX_OUTPUT_CHANNEL} (SERVO_OUTPUT_RAW port 0 carries outputs 1-16)"
                ),
                format!("channel {c} for motor {}", i + 1),
            );
        }
        if let Some(j) = channels[..i].iter().position(|&d| d == c) {
            return refuse(
                KEY,
                "each channel once (one output drives one motor)".to_string(),
                format!("channel {c} for motors {} and {}", j + 1, i + 1),
            );
        }
    }
    Ok(())
}

/// The thrust curve's parameters against the ranges the autopilot itself accepts (ArduPilot:
/// MOT_SPIN_MIN 0..0.3, MOT_SPIN_MAX 0.9..1, MOT_THST_EXPO −1..1 in `AP_Motors`' parameter
/// tables; PX4: THR_MDL_FAC 0..1, PWM_MAIN_MINn 800..1400, PWM_MAIN_MAXn 1600..2200), for an
/// airframe of `motors` rotors: a per-motor pulse list has one value per motor, and ArduPilot,
/// whose motor outputs share MOT_PWM_MIN/MAX, takes one range for all.
pub fn check_thrust_model(v: &VehicleConfig, motors: usize) -> Result<(), OutputConfigError> {
    let range = |key: &str, x: f64, (lo, hi): (f64, f64), whose: &str| {
        if x.is_finite() && lo <= x && x <= hi {
            Ok(())
        } else {
            refuse(
                &format!("vehicle.{key}"),
                format!("{lo}..={hi} ({whose})"),
                x.to_string(),
            )
        }
    };
    // Each motor's pulse, named by motor when the key is a list.
    let pulses = |key: &str, p: &PulseUs, limits: (f64, f64), whose: &str| match p {
        PulseUs::All(us) => range(key, *us, limits, whose),
        PulseUs::PerMotor(list) => {
            if list.len() != motors {
                return refuse(
                    &format!("vehicle.{key}"),
                    format!("one pulse for all motors, or a list of one per motor ({motors})"),
                    format!("{} values {list:?}", list.len()),
                );
            }
            for (i, &us) in list.iter().enumerate() {
                range(key, us, limits, whose).map_err(|e| OutputConfigError {
                    got: format!("{} for motor {}", e.got, i + 1),
                    ..e
                })?;
            }
            Ok(())
        }
    };
    let (min_limits, max_limits, whose_min, whose_max) = match v.thrust_model {
        ThrustModelKind::SpeedLinear => (
            PWM_LIMITS_US,
            PWM_LIMITS_US,
            "an ESC pulse, µs",
            "an ESC pulse, µs",
        ),
        ThrustModelKind::Px4 => (
            autopilot_params::px4::OUTPUT_MIN_RANGE_US,
            autopilot_params::px4::OUTPUT_MAX_RANGE_US,
            "PX4's PWM_MAIN_MINn, µs",
            "PX4's PWM_MAIN_MAXn, µs",
        ),
        ThrustModelKind::Ardupilot => (
            autopilot_params::ardupilot::MOT_PWM_RANGE_US,
            autopilot_params::ardupilot::MOT_PWM_RANGE_US,
            "ArduPilot's MOT_PWM_MIN as a pulse, µs; for 0 (= RC3_MIN) give RC3_MIN itself",
            "ArduPilot's MOT_PWM_MAX as a pulse, µs; for 0 (= RC3_MAX) give RC3_MAX itself",
        ),
    };
    pulses("pwm_min_us", &v.pwm_min_us, min_limits, whose_min)?;
    pulses("pwm_max_us", &v.pwm_max_us, max_limits, whose_max)?;
    match v.thrust_model {
        ThrustModelKind::SpeedLinear => {}
        ThrustModelKind::Px4 => {
            range(
                "thr_mdl_fac",
                v.thr_mdl_fac,
                autopilot_params::px4::THR_MDL_FAC_RANGE,
                "PX4's THR_MDL_FAC",
            )?;
        }
        ThrustModelKind::Ardupilot => {
            for (key, p, name) in [
                ("pwm_min_us", &v.pwm_min_us, "MOT_PWM_MIN"),
                ("pwm_max_us", &v.pwm_max_us, "MOT_PWM_MAX"),
            ] {
                if let PulseUs::PerMotor(list) = p
                    && list.iter().any(|us| *us != list[0])
                {
                    return refuse(
                        &format!("vehicle.{key}"),
                        format!("one pulse for all motors (ArduPilot's motors share {name})"),
                        format!("{list:?}"),
                    );
                }
            }
            range(
                "spin_min",
                v.spin_min,
                autopilot_params::ardupilot::MOT_SPIN_MIN_RANGE,
                "ArduPilot's MOT_SPIN_MIN",
            )?;
            range(
                "spin_max",
                v.spin_max,
                autopilot_params::ardupilot::MOT_SPIN_MAX_RANGE,
                "ArduPilot's MOT_SPIN_MAX",
            )?;
            range(
                "thrust_expo",
                v.thrust_expo,
                autopilot_params::ardupilot::MOT_THST_EXPO_RANGE,
                "ArduPilot's MOT_THST_EXPO",
            )?;
        }
    }
    for i in 0..motors {
        let (min_us, max_us) = (v.pwm_min_us.motor(i), v.pwm_max_us.motor(i));
        if !autopilot_params::pulse_span_ok(min_us, max_us) {
            return refuse(
                "vehicle.pwm_max_us",
                format!(
                    "at least {} µs above vehicle.pwm_min_us = {min_us}",
                    autopilot_params::MIN_PULSE_SPAN_US
                ),
                match (&v.pwm_min_us, &v.pwm_max_us) {
                    (PulseUs::All(_), PulseUs::All(_)) => max_us.to_string(),
                    _ => format!("{max_us} for motor {}", i + 1),
                },
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests;
