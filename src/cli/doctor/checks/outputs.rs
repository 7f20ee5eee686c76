//! The configuration's output mapping and thrust curve against the autopilot's own
//! parameters: a motor on another channel, or another curve, makes the daemon rebuild the
//! wrong torque from correct motor reports (../shared/reference/airframes.md §2-4).

use super::Expectations;
use crate::cli::doctor::findings::{Finding, Topic};
use crate::cli::doctor::observations::{AutopilotKind, LinkObservation};
use crate::core::inputs;
use crate::thrust_model::ThrustCurve;

/// PX4's PWM_MAIN outputs the doctor asks about (the FMU's eight).
const PX4_MAIN_OUTPUTS: usize = 8;
/// ArduPilot's SERVOn outputs the doctor asks about (SERVO_OUTPUT_RAW port 0's sixteen).
const ARDUPILOT_OUTPUTS: usize = 16;

/// The parameters that say where the motors are and how a thrust becomes a pulse.
pub fn params_to_read(kind: AutopilotKind) -> Vec<String> {
    match kind {
        AutopilotKind::Px4 => (1..=PX4_MAIN_OUTPUTS)
            .flat_map(|n| {
                [
                    format!("PWM_MAIN_FUNC{n}"),
                    format!("PWM_MAIN_MIN{n}"),
                    format!("PWM_MAIN_MAX{n}"),
                ]
            })
            .chain(["THR_MDL_FAC".to_string()])
            .collect(),
        AutopilotKind::ArduPilot => (1..=ARDUPILOT_OUTPUTS)
            .map(|n| format!("SERVO{n}_FUNCTION"))
            .chain(
                [
                    "MOT_PWM_MIN",
                    "MOT_PWM_MAX",
                    "MOT_SPIN_MIN",
                    "MOT_SPIN_MAX",
                    "MOT_THST_EXPO",
                ]
                .map(String::from),
            )
            .collect(),
        AutopilotKind::Other => vec![],
    }
}

/// The output function motor k (1-based) has: PX4 Motor1-12 = 101-112, ArduPilot Motor1-8 =
/// 33-40, Motor9-12 = 82-85.
fn motor_function(kind: AutopilotKind, k: usize) -> f64 {
    match kind {
        AutopilotKind::ArduPilot if k > 8 => 73.0 + k as f64,
        AutopilotKind::ArduPilot => 32.0 + k as f64,
        _ => 100.0 + k as f64,
    }
}

/// Floats from the parameter protocol: equal to a config value within this (REAL32 round-off).
const PARAM_TOLERANCE: f64 = 1e-4;

pub fn check(expect: &Expectations, link: &LinkObservation) -> Vec<Finding> {
    let LinkObservation::Listened {
        heartbeat: Some(hb),
        autopilot_params,
        ..
    } = link
    else {
        return vec![];
    };
    let topic = Topic::MotorOutputs;
    let map = &expect.motor_map;
    let mavlink_kind = match hb.kind {
        AutopilotKind::Px4 => mavlink::dialects::ardupilotmega::MavAutopilot::MAV_AUTOPILOT_PX4,
        AutopilotKind::ArduPilot => {
            mavlink::dialects::ardupilotmega::MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA
        }
        AutopilotKind::Other => {
            return vec![Finding::not_checked(
                topic,
                "the autopilot is neither PX4 nor ArduPilot: its output mapping and thrust curve \
                 were not compared with vehicle.output_channels and vehicle.thrust_model",
            )];
        }
    };
    let mut findings = vec![];
    if inputs::autopilot_sends(mavlink_kind, map.source) == Some(false) {
        let (_, name) = inputs::torque_source_message(map.source);
        let (source, model) = match hb.kind {
            AutopilotKind::ArduPilot => ("servo_output_raw\" (or \"esc_telemetry", "ardupilot"),
            _ => ("actuator_output_status\" (or \"esc_status", "px4"),
        };
        findings.push(Finding::problem(
            topic.clone(),
            format!("mavlink.torque_source: this autopilot does not send {name}"),
            format!(
                "set mavlink.torque_source = \"{source}\") and vehicle.thrust_model = \"{model}\""
            ),
        ));
    }
    let param = |name: &str| {
        autopilot_params
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| *v)
    };
    if autopilot_params.is_empty() {
        findings.push(Finding::not_checked(
            topic,
            "the autopilot answered no PARAM_REQUEST_READ: vehicle.output_channels and \
             vehicle.thrust_model were not compared with its parameters",
        ));
        return findings;
    }
    let mut disagree = |key: String, config: String, autopilot: String, fix: String| {
        findings.push(Finding::problem(
            topic.clone(),
            format!("{key} = {config}, the autopilot has {autopilot}"),
            fix,
        ));
    };

    // Where each motor is.
    let (outputs, func_name): (usize, fn(usize) -> String) = match hb.kind {
        AutopilotKind::Px4 => (PX4_MAIN_OUTPUTS, |n| format!("PWM_MAIN_FUNC{n}")),
        _ => (ARDUPILOT_OUTPUTS, |n| format!("SERVO{n}_FUNCTION")),
    };
    let mut found: Vec<Option<usize>> = vec![];
    for k in 1..=map.output_channels.len() {
        let function = motor_function(hb.kind, k);
        let on: Vec<usize> = (1..=outputs)
            .filter(|&n| param(&func_name(n)).is_some_and(|v| (v - function).abs() < 0.5))
            .collect();
        found.push(on.first().copied());
    }
    if found.iter().all(Option::is_some) {
        let autopilot: Vec<u8> = found.iter().map(|c| c.unwrap_or(0) as u8).collect();
        if autopilot != map.output_channels {
            disagree(
                "vehicle.output_channels".into(),
                format!("{:?}", map.output_channels),
                format!("the motors on outputs {autopilot:?}"),
                format!("set vehicle.output_channels = {autopilot:?}"),
            );
        }
    } else {
        let missing: Vec<usize> = found
            .iter()
            .enumerate()
            .filter(|(_, c)| c.is_none())
            .map(|(k, _)| k + 1)
            .collect();
        disagree(
            "vehicle.output_channels".into(),
            format!("{:?}", map.output_channels),
            format!("no output function for motors {missing:?} among its {outputs} outputs"),
            "map every motor to an output on the autopilot (PX4: Actuators setup, PWM_MAIN_FUNCn; \
             ArduPilot: SERVOn_FUNCTION), then set vehicle.output_channels to match"
                .into(),
        );
    }

    // The thrust curve.
    let model = &map.thrust_model;
    let mut compare = |key: &str, config: f64, name: &str| {
        if let Some(v) = param(name)
            && (v - config).abs() > PARAM_TOLERANCE * v.abs().max(1.0)
        {
            disagree(
                format!("vehicle.{key}"),
                format!("{config}"),
                format!("{name} = {v}"),
                format!("set vehicle.{key} = {v} (the autopilot's {name})"),
            );
        }
    };
    match (hb.kind, model.curve) {
        (AutopilotKind::Px4, curve) => {
            if let Some(Some(ch)) = found.first() {
                compare("pwm_min_us", model.pwm_min_us, &format!("PWM_MAIN_MIN{ch}"));
                compare("pwm_max_us", model.pwm_max_us, &format!("PWM_MAIN_MAX{ch}"));
            }
            match curve {
                ThrustCurve::Px4 { thr_mdl_fac } => {
                    compare("thr_mdl_fac", thr_mdl_fac, "THR_MDL_FAC")
                }
                // Speed linear in the pulse is PX4's curve at THR_MDL_FAC = 1.
                ThrustCurve::SpeedLinear => {
                    if let Some(f) = param("THR_MDL_FAC")
                        && (f - 1.0).abs() > PARAM_TOLERANCE
                    {
                        disagree(
                            "vehicle.thrust_model".into(),
                            "\"speed_linear\" (THR_MDL_FAC = 1)".into(),
                            format!("THR_MDL_FAC = {f}"),
                            format!(
                                "set vehicle.thrust_model = \"px4\" and vehicle.thr_mdl_fac = {f}"
                            ),
                        );
                    }
                }
                ThrustCurve::ArduPilot { .. } => disagree(
                    "vehicle.thrust_model".into(),
                    "\"ardupilot\"".into(),
                    "PX4's THR_MDL_FAC curve".into(),
                    format!(
                        "set vehicle.thrust_model = \"px4\" and vehicle.thr_mdl_fac = {}",
                        param("THR_MDL_FAC").unwrap_or(0.0)
                    ),
                ),
            }
        }
        (
            _,
            ThrustCurve::ArduPilot {
                spin_min,
                spin_max,
                thrust_expo,
            },
        ) => {
            compare("pwm_min_us", model.pwm_min_us, "MOT_PWM_MIN");
            compare("pwm_max_us", model.pwm_max_us, "MOT_PWM_MAX");
            compare("spin_min", spin_min, "MOT_SPIN_MIN");
            compare("spin_max", spin_max, "MOT_SPIN_MAX");
            compare("thrust_expo", thrust_expo, "MOT_THST_EXPO");
        }
        (_, _) => {
            // Rotor-speed sources (ESC rpm) do not go through the curve.
            if !matches!(
                map.source,
                crate::config::TorqueSource::EscTelemetry | crate::config::TorqueSource::EscStatus
            ) {
                let get = |n: &str| param(n).map_or("?".to_string(), |v| v.to_string());
                disagree(
                    "vehicle.thrust_model".into(),
                    "not \"ardupilot\"".into(),
                    format!(
                        "ArduPilot's curve (MOT_THST_EXPO = {}, MOT_SPIN_MIN = {}, MOT_SPIN_MAX = {})",
                        get("MOT_THST_EXPO"),
                        get("MOT_SPIN_MIN"),
                        get("MOT_SPIN_MAX")
                    ),
                    format!(
                        "set vehicle.thrust_model = \"ardupilot\" with pwm_min_us = {}, pwm_max_us = {}, \
                         spin_min = {}, spin_max = {}, thrust_expo = {}",
                        get("MOT_PWM_MIN"),
                        get("MOT_PWM_MAX"),
                        get("MOT_SPIN_MIN"),
                        get("MOT_SPIN_MAX"),
                        get("MOT_THST_EXPO")
                    ),
                );
            }
        }
    }
    if findings.is_empty() {
        findings.push(Finding::ok(
            topic,
            format!(
                "vehicle.output_channels {:?} and the thrust curve agree with the autopilot's parameters",
                map.output_channels
            ),
        ));
    }
    findings
}

#[cfg(test)]
mod tests;
