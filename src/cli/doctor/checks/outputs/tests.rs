use super::super::fixtures;
use super::*;
use crate::cli::doctor::findings::Severity;
use crate::config::{Config, ThrustModelKind, TorqueSource};
use crate::core::CoreSettings;

fn expect_from(edit: impl FnOnce(&mut Config)) -> Expectations {
    let mut c = Config::default();
    edit(&mut c);
    let mut e = fixtures::expectations();
    e.motor_map = CoreSettings::from_config(&c).unwrap().motor_map();
    e
}

use fixtures::heard_from as seen;

fn set(params: &mut [(String, f64)], name: &str, value: f64) {
    params.iter_mut().find(|(n, _)| n == name).unwrap().1 = value;
}

/// An ArduPilot hexarotor, motor k on output k, its motor curve at ArduPilot's defaults.
fn ardupilot_defaults() -> Vec<(String, f64)> {
    let mut p: Vec<(String, f64)> = (1..=ardupilot::OUTPUTS)
        .map(|n| {
            let f = if n <= 6 {
                ardupilot::motor_function(n)
            } else {
                0.0
            };
            (ardupilot::output_function(n), f)
        })
        .collect();
    for param in [
        ardupilot::MOT_PWM_MIN,
        ardupilot::MOT_PWM_MAX,
        ardupilot::MOT_SPIN_MIN,
        ardupilot::MOT_SPIN_MAX,
        ardupilot::MOT_THST_EXPO,
    ] {
        p.push((param.name.into(), param.default));
    }
    p
}

fn problems(f: &[Finding]) -> Vec<&Finding> {
    f.iter()
        .filter(|f| f.severity == Severity::Problem)
        .collect()
}

#[test]
fn the_default_configuration_agrees_with_the_paper_vehicles_px4() {
    let f = check(
        &fixtures::expectations(),
        &seen(AutopilotKind::Px4, fixtures::px4_params()),
    );
    assert_eq!(f.len(), 1);
    assert_eq!(f[0].severity, Severity::Ok, "{f:#?}");
}

#[test]
fn a_px4_with_motors_swapped_and_another_curve_is_told_key_values_and_fix() {
    let mut params = fixtures::px4_params();
    set(&mut params, "PWM_MAIN_FUNC1", 102.0);
    set(&mut params, "PWM_MAIN_FUNC2", 101.0);
    set(&mut params, "THR_MDL_FAC", 0.3);
    let f = check(&fixtures::expectations(), &seen(AutopilotKind::Px4, params));
    let p = problems(&f);
    assert_eq!(p.len(), 2, "{f:#?}");
    assert!(
        p[0].what
            .contains("vehicle.output_channels = [1, 2, 3, 4, 5, 6]"),
        "{}",
        p[0].what
    );
    assert!(p[0].what.contains("[2, 1, 3, 4, 5, 6]"), "{}", p[0].what);
    assert_eq!(p[0].fix, "set vehicle.output_channels = [2, 1, 3, 4, 5, 6]");
    assert!(p[1].what.contains("THR_MDL_FAC = 0.3"), "{}", p[1].what);
    assert!(p[1].fix.contains("thrust_model = \"px4\"") && p[1].fix.contains("0.3"));
}

#[test]
fn a_px4_config_disagreeing_on_thr_mdl_fac_and_pwm_range_is_told() {
    let e = expect_from(|c| {
        c.vehicle.thrust_model = ThrustModelKind::Px4;
        c.vehicle.thr_mdl_fac = 0.5;
        c.vehicle.pwm_min_us = 1100.0.into();
    });
    let f = check(&e, &seen(AutopilotKind::Px4, fixtures::px4_params()));
    let what: Vec<&str> = problems(&f).iter().map(|f| f.what.as_str()).collect();
    assert_eq!(
        what,
        vec![
            "vehicle.pwm_min_us = 1100, the autopilot has PWM_MAIN_MINn = 1000 on outputs [1, 2, 3, 4, 5, 6]",
            "vehicle.thr_mdl_fac = 0.5, the autopilot has THR_MDL_FAC = 1",
        ]
    );
}

#[test]
fn px4_pulse_ranges_are_compared_output_by_output() {
    // Motors 1 and 2 swapped onto outputs 2 and 1; output 2 (motor 1) calibrated to 1100 µs.
    let mut params = fixtures::px4_params();
    set(&mut params, "PWM_MAIN_FUNC1", 102.0);
    set(&mut params, "PWM_MAIN_FUNC2", 101.0);
    set(&mut params, "PWM_MAIN_MIN2", 1100.0);
    let per_motor = |c: &mut Config| {
        c.vehicle.output_channels = vec![2, 1, 3, 4, 5, 6];
        c.vehicle.pwm_min_us =
            crate::config::PulseUs::PerMotor(vec![1100.0, 1000.0, 1000.0, 1000.0, 1000.0, 1000.0]);
    };
    let f = check(
        &expect_from(per_motor),
        &seen(AutopilotKind::Px4, params.clone()),
    );
    assert!(problems(&f).is_empty(), "{f:#?}");
    // The one-range configuration disagrees on motor 1's output only, and is told the list.
    let f = check(
        &expect_from(|c| c.vehicle.output_channels = vec![2, 1, 3, 4, 5, 6]),
        &seen(AutopilotKind::Px4, params),
    );
    let p = problems(&f);
    assert_eq!(p.len(), 1, "{f:#?}");
    assert_eq!(
        p[0].what,
        "vehicle.pwm_min_us = 1000, the autopilot has PWM_MAIN_MIN2 = 1100"
    );
    assert_eq!(
        p[0].fix,
        "set vehicle.pwm_min_us = [1100.0, 1000.0, 1000.0, 1000.0, 1000.0, 1000.0]"
    );
}

#[test]
fn ardupilot_with_the_default_configuration_is_told_every_mismatch() {
    let f = check(
        &fixtures::expectations(),
        &seen(AutopilotKind::ArduPilot, ardupilot_defaults()),
    );
    let p = problems(&f);
    // ACTUATOR_OUTPUT_STATUS does not exist on ArduPilot, and its curve is not speed_linear.
    assert_eq!(p.len(), 2, "{f:#?}");
    assert!(
        p[0].what.contains("does not send ACTUATOR_OUTPUT_STATUS"),
        "{}",
        p[0].what
    );
    assert!(p[0].fix.contains("servo_output_raw"));
    assert!(
        p[1].fix.contains("thrust_model = \"ardupilot\""),
        "{}",
        p[1].fix
    );
    assert!(p[1].fix.contains("spin_min = 0.15"), "{}", p[1].fix);
}

#[test]
fn ardupilot_agrees_once_configured_and_servo_functions_are_read() {
    let e = expect_from(|c| {
        c.mavlink.torque_source = TorqueSource::ServoOutputRaw;
        c.vehicle.thrust_model = ThrustModelKind::Ardupilot;
        c.vehicle.output_channels = vec![3, 4, 5, 6, 7, 8];
    });
    let mut params = ardupilot_defaults();
    for n in 1..=8 {
        let f = if n >= 3 { 32.0 + (n - 2) as f64 } else { 0.0 };
        set(&mut params, &format!("SERVO{n}_FUNCTION"), f);
    }
    let f = check(&e, &seen(AutopilotKind::ArduPilot, params.clone()));
    assert_eq!(f.len(), 1);
    assert_eq!(f[0].severity, Severity::Ok, "{f:#?}");
    set(&mut params, "MOT_THST_EXPO", 0.2);
    set(&mut params, "SERVO8_FUNCTION", 0.0);
    let f = check(&e, &seen(AutopilotKind::ArduPilot, params));
    let p = problems(&f);
    assert_eq!(p.len(), 2, "{f:#?}");
    assert!(
        p[0].what.contains("no output function for motors [6]"),
        "{}",
        p[0].what
    );
    assert_eq!(
        p[1].what,
        "vehicle.thrust_expo = 0.65, the autopilot has MOT_THST_EXPO = 0.2"
    );
}

#[test]
fn no_parameter_answers_is_not_checked_rather_than_passed() {
    let f = check(&fixtures::expectations(), &seen(AutopilotKind::Px4, vec![]));
    assert_eq!(f[0].severity, Severity::NotChecked);
}
