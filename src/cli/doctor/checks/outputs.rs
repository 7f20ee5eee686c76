//! The configuration's output mapping and thrust curve against the autopilot's own
//! parameters: a motor on another channel, or another curve, makes the daemon rebuild the
//! wrong torque from correct motor reports (../shared/reference/airframes.md §2-4).

use autopilot_params::{ardupilot, px4};

use super::Expectations;
use crate::cli::doctor::findings::{Finding, Topic};
use crate::cli::doctor::observations::{AutopilotKind, LinkObservation, answered};
use crate::core::inputs;
use crate::thrust_model::ThrustCurve;

/// The parameters that say where the motors are and how a thrust becomes a pulse: PX4's
/// PWM_MAIN outputs (the FMU's eight), ArduPilot's SERVOn outputs (SERVO_OUTPUT_RAW port 0's
/// sixteen).
pub fn params_to_read(kind: AutopilotKind) -> Vec<String> {
    match kind {
        AutopilotKind::Px4 => (1..=px4::MAIN_OUTPUTS)
            .flat_map(|n| {
                [
                    px4::output_function(n),
                    px4::output_min(n),
                    px4::output_max(n),
                ]
            })
            .chain([px4::THR_MDL_FAC.name.to_string()])
            .collect(),
        AutopilotKind::ArduPilot => (1..=ardupilot::OUTPUTS)
            .map(ardupilot::output_function)
            .chain(
                [
                    ardupilot::MOT_PWM_MIN,
                    ardupilot::MOT_PWM_MAX,
                    ardupilot::MOT_SPIN_MIN,
                    ardupilot::MOT_SPIN_MAX,
                    ardupilot::MOT_THST_EXPO,
                ]
                .map(|p| p.name.to_string()),
            )
            .collect(),
        AutopilotKind::Other => vec![],
    }
}

/// Floats from the parameter protocol: equal to a config value within this (REAL32 round-off).
const PARAM_TOLERANCE: f64 = 1e-4;

fn differs(config: f64, autopilot: f64) -> bool {
    (autopilot - config).abs() > PARAM_TOLERANCE * autopilot.abs().max(1.0)
}

/// A pulse limit that is set per output (PX4's `name`n) against the configuration's per-motor
/// value: `found[i]` is motor i's output (1-based), `config(i)` its configured value,
/// `autopilot(n)` output n's parameter. On a disagreement: the configured value(s), the
/// disagreeing outputs' parameters, and the value to configure (one, or one per motor).
fn pulse_disagreement(
    found: &[Option<usize>],
    config: impl Fn(usize) -> f64,
    autopilot: impl Fn(usize) -> Option<f64>,
    name: &str,
) -> Option<(String, String, String)> {
    let motors: Vec<(f64, Option<f64>)> = found
        .iter()
        .enumerate()
        .map(|(i, ch)| (config(i), ch.and_then(&autopilot)))
        .collect();
    let mut off: Vec<(usize, f64)> = found
        .iter()
        .zip(&motors)
        .filter_map(|(ch, (c, a))| Some((ch.as_ref()?, c, a.as_ref()?)))
        .filter(|(_, c, a)| differs(**c, **a))
        .map(|(ch, _, a)| (*ch, *a))
        .collect();
    if off.is_empty() {
        return None;
    }
    off.sort_by_key(|(ch, _)| *ch);
    let one_or_list = |values: Vec<f64>| {
        if values.windows(2).all(|w| w[0] == w[1]) {
            values.first().map_or(String::new(), |v| v.to_string())
        } else {
            format!("{values:?}")
        }
    };
    let config = one_or_list(motors.iter().map(|(c, _)| *c).collect());
    let mut groups: Vec<(f64, Vec<usize>)> = vec![];
    for (ch, v) in off {
        match groups.iter_mut().find(|(g, _)| *g == v) {
            Some((_, chs)) => chs.push(ch),
            None => groups.push((v, vec![ch])),
        }
    }
    let autopilot_text = groups
        .iter()
        .map(|(v, chs)| match chs.as_slice() {
            [ch] => format!("{name}{ch} = {v}"),
            _ => format!("{name}n = {v} on outputs {chs:?}"),
        })
        .collect::<Vec<_>>()
        .join(", ");
    let fix = one_or_list(motors.iter().map(|(c, a)| a.unwrap_or(*c)).collect());
    Some((config, autopilot_text, fix))
}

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
    let Some(mavlink_kind) = hb.kind.mav_autopilot() else {
        return vec![Finding::not_checked(
            topic,
            "the autopilot is neither PX4 nor ArduPilot: its output mapping and thrust curve \
             were not compared with vehicle.output_channels and vehicle.thrust_model",
        )];
    };
    let mut findings = vec![];
    if inputs::autopilot_sends(mavlink_kind, map.source) == Some(false) {
        let (_, name) = inputs::torque_source_message(map.source);
        let (source, model) = match hb.kind {
            AutopilotKind::ArduPilot => ("servo_output_raw\" (or \"esc_telemetry", "ardupilot"),
            _ => ("actuator_output_status\" (or \"esc_status", "px4"),
        };
        findings.push(Finding::problem(
            topic,
            format!("mavlink.torque_source: this autopilot does not send {name}"),
            format!(
                "set mavlink.torque_source = \"{source}\") and vehicle.thrust_model = \"{model}\""
            ),
        ));
    }
    let param = |name: &str| answered(autopilot_params, name);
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
            topic,
            format!("{key} = {config}, the autopilot has {autopilot}"),
            fix,
        ));
    };

    // Where each motor is.
    type Numbering = (usize, fn(usize) -> String, fn(usize) -> f64);
    let (outputs, func_name, motor_function): Numbering = match hb.kind {
        AutopilotKind::Px4 => (px4::MAIN_OUTPUTS, px4::output_function, px4::motor_function),
        _ => (
            ardupilot::OUTPUTS,
            ardupilot::output_function,
            ardupilot::motor_function,
        ),
    };
    let mut found: Vec<Option<usize>> = vec![];
    for k in 1..=map.output_channels.len() {
        let function = motor_function(k);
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

    // The thrust curve. PX4 sets the pulse range per output: each motor against its own
    // channel's.
    let model = &map.thrust_model;
    if hb.kind == AutopilotKind::Px4 {
        for (key, name, end) in [
            ("pwm_min_us", "PWM_MAIN_MIN", 0),
            ("pwm_max_us", "PWM_MAIN_MAX", 1),
        ] {
            let pick = |(min_us, max_us): (f64, f64)| if end == 0 { min_us } else { max_us };
            if let Some((config, autopilot, fix)) = pulse_disagreement(
                &found,
                |motor| pick(model.range_us(motor)),
                |ch| param(&format!("{name}{ch}")),
                name,
            ) {
                disagree(
                    format!("vehicle.{key}"),
                    config,
                    autopilot,
                    format!("set vehicle.{key} = {fix}"),
                );
            }
        }
    }
    let mut compare = |key: &str, config: f64, name: &str| {
        if let Some(v) = param(name)
            && differs(config, v)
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
            match curve {
                ThrustCurve::Px4 { thr_mdl_fac } => {
                    compare("thr_mdl_fac", thr_mdl_fac, px4::THR_MDL_FAC.name)
                }
                // Speed linear in the pulse is PX4's curve at THR_MDL_FAC = 1.
                ThrustCurve::SpeedLinear => {
                    if let Some(f) = param(px4::THR_MDL_FAC.name)
                        && (f - px4::SPEED_LINEAR_THR_MDL_FAC).abs() > PARAM_TOLERANCE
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
                        param(px4::THR_MDL_FAC.name).unwrap_or(px4::THR_MDL_FAC.default)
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
            // One range for every motor: ArduPilot's (the check refuses a list that differs).
            let (min_us, max_us) = model.range_us(0);
            compare("pwm_min_us", min_us, ardupilot::MOT_PWM_MIN.name);
            compare("pwm_max_us", max_us, ardupilot::MOT_PWM_MAX.name);
            compare("spin_min", spin_min, ardupilot::MOT_SPIN_MIN.name);
            compare("spin_max", spin_max, ardupilot::MOT_SPIN_MAX.name);
            compare("thrust_expo", thrust_expo, ardupilot::MOT_THST_EXPO.name);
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
                        get(ardupilot::MOT_THST_EXPO.name),
                        get(ardupilot::MOT_SPIN_MIN.name),
                        get(ardupilot::MOT_SPIN_MAX.name)
                    ),
                    format!(
                        "set vehicle.thrust_model = \"ardupilot\" with pwm_min_us = {}, pwm_max_us = {}, \
                         spin_min = {}, spin_max = {}, thrust_expo = {}",
                        get(ardupilot::MOT_PWM_MIN.name),
                        get(ardupilot::MOT_PWM_MAX.name),
                        get(ardupilot::MOT_SPIN_MIN.name),
                        get(ardupilot::MOT_SPIN_MAX.name),
                        get(ardupilot::MOT_THST_EXPO.name)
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
