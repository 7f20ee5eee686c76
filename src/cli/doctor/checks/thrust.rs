//! The torque source against the hover thrust: in a steady hover the motor outputs, through
//! the airframe's rotor model, must add up to the vehicle's weight. If they do not, the torque
//! the daemon rebuilds from them (and so its disturbance estimate) is wrong by the same factor.

use super::Expectations;
use crate::cli::doctor::findings::{Finding, Topic};
use crate::cli::doctor::observations::{LinkObservation, MotorOutputs};

/// Thrust within this fraction of the weight passes (a hover's vertical accelerations and the
/// tilt's cosine stay well inside it; a wrong PWM range or speed limit does not).
const THRUST_TOLERANCE: f64 = 0.25;

pub fn check(expect: &Expectations, link: &LinkObservation) -> Vec<Finding> {
    let LinkObservation::Listened {
        heartbeat: Some(hb),
        motor_samples,
        ..
    } = link
    else {
        return vec![];
    };
    let topic = Topic::TorqueSource;
    if !hb.armed {
        return vec![Finding::not_checked(
            topic,
            "the vehicle is disarmed, so its motor outputs cannot be compared with its weight; \
             run `aadc doctor` again in a steady hover to check the torque source",
        )];
    }
    if motor_samples.is_empty() {
        return vec![Finding::not_checked(
            topic,
            "no motor outputs arrived to compare with the weight",
        )];
    }
    let mut thrust_sum = 0.0;
    for sample in motor_samples {
        let wrench = match sample {
            MotorOutputs::Normalised(u) => expect.airframe.wrench_from_normalised(first(u, expect)),
            MotorOutputs::Pwm(p) => expect.airframe.wrench_from_pwm(first(p, expect)),
            MotorOutputs::Rpm(r) => expect.airframe.wrench_from_rpm(first(r, expect)),
        };
        match wrench {
            Ok(w) => thrust_sum += w.thrust,
            Err(e) => {
                return vec![Finding::problem(
                    topic,
                    format!("the motor outputs do not fit the airframe: {e}"),
                    format!(
                        "the airframe's {} motors must be the autopilot's first {} outputs \
                         (PX4: Actuators setup, Motor 1..n on outputs 1..n; ArduPilot: \
                         SERVO1..n_FUNCTION = Motor1..n) and the ESCs driven 1000-2000 µs",
                        expect.airframe.rotor_count(),
                        expect.airframe.rotor_count()
                    ),
                )];
            }
        }
    }
    let thrust_n = thrust_sum / motor_samples.len() as f64;
    let ratio = thrust_n / expect.weight_n;
    let what = format!(
        "the motor outputs make {thrust_n:.1} N of thrust, the vehicle weighs {:.1} N (ratio {ratio:.2})",
        expect.weight_n
    );
    if (ratio - 1.0).abs() <= THRUST_TOLERANCE {
        // The daemon's own hover calibration (core::calibration) makes the same comparison
        // over a settled hover, tilt-corrected, and also finds the static torque offset.
        let calibration = crate::core::calibration::thrust_scale(
            expect.weight_n,
            thrust_n,
            1.0,
            1.0,
        )
        .map_or(String::new(), |scale| {
            format!(
                "; if this is a steady hover, the hover calibration's thrust-constant scale is \
                     about AADC_KF_SCALE = {scale:.3} (the daemon offers it, with the torque \
                     offset, in a STATUSTEXT and the AADC_KF telemetry once it has hovered \
                     settled with the swing off)"
            )
        });
        return vec![Finding::ok(topic, format!("{what}{calibration}"))];
    }
    vec![Finding::problem(
        topic,
        format!("{what}; if the vehicle is hovering this is wrong"),
        "check vehicle.rotor_thrust_coeff and vehicle.motor_speed_max_rad_s against the motors, \
         vehicle.mass_kg and arm.payload_kg against the scale, that SERVO_OUTPUT_RAW's PWM range is \
         1000-2000 µs (PX4 PWM_MAIN_MINn/MAXn, ArduPilot MOT_PWM_MIN/MAX), and that \
         mavlink.torque_source names the message that carries the motors",
    )]
}

/// The outputs that drive the airframe's rotors: the first `rotor_count` (all, if fewer, so the
/// airframe reports the wrong count).
fn first<'a, T>(outputs: &'a [T], expect: &Expectations) -> &'a [T] {
    &outputs[..outputs.len().min(expect.airframe.rotor_count())]
}

#[cfg(test)]
mod tests {
    use super::super::fixtures;
    use super::*;
    use crate::cli::doctor::findings::Severity;

    fn with_samples(samples: Vec<MotorOutputs>, armed: bool) -> Vec<Finding> {
        let mut seen = fixtures::healthy();
        if let LinkObservation::Listened {
            motor_samples,
            heartbeat: Some(hb),
            ..
        } = &mut seen.link
        {
            *motor_samples = samples;
            hb.armed = armed;
        }
        check(&fixtures::expectations(), &seen.link)
    }

    #[test]
    fn hover_outputs_matching_the_weight_pass() {
        let w = fixtures::expectations().weight_n;
        let f = with_samples(vec![fixtures::hover_outputs(w * 1.1)], true);
        assert_eq!(f[0].severity, Severity::Ok, "{f:#?}");
    }

    #[test]
    fn a_hover_shows_the_thrust_constant_scale_it_implies() {
        // Outputs making 10 % more thrust than the weight: the rotor model is 10 % strong.
        let w = fixtures::expectations().weight_n;
        let f = with_samples(vec![fixtures::hover_outputs(w * 1.1)], true);
        assert!(f[0].what.contains("AADC_KF_SCALE = 0.909"), "{}", f[0].what);
    }

    #[test]
    fn outputs_off_by_a_wrong_speed_limit_are_a_problem() {
        // The autopilot's u for the true hover, read with a speed limit 30% too high: thrust ×1.69.
        let w = fixtures::expectations().weight_n;
        let f = with_samples(vec![fixtures::hover_outputs(w * 1.69)], true);
        assert_eq!(f[0].severity, Severity::Problem);
        assert!(f[0].fix.contains("motor_speed_max_rad_s"));
    }

    #[test]
    fn pwm_hover_is_converted_through_the_pwm_map() {
        let w = fixtures::expectations().weight_n;
        let Some(MotorOutputs::Normalised(u)) = Some(fixtures::hover_outputs(w)) else {
            unreachable!()
        };
        let pwm: Vec<u16> = u
            .iter()
            .map(|&u| (1000.0 + 1000.0 * u).round() as u16)
            .chain([0, 0])
            .collect();
        let f = with_samples(vec![MotorOutputs::Pwm(pwm)], true);
        assert_eq!(f[0].severity, Severity::Ok, "{f:#?}");
    }

    #[test]
    fn an_undriven_motor_channel_is_a_problem() {
        let f = with_samples(
            vec![MotorOutputs::Pwm(vec![
                1500, 1500, 1500, 1500, 1500, 0, 0, 0,
            ])],
            true,
        );
        assert_eq!(f[0].severity, Severity::Problem);
        assert!(f[0].what.contains("PWM"), "{}", f[0].what);
    }

    #[test]
    fn too_few_outputs_is_a_problem() {
        let f = with_samples(vec![MotorOutputs::Rpm(vec![7000; 4])], true);
        assert_eq!(f[0].severity, Severity::Problem);
    }

    #[test]
    fn disarmed_is_not_checked_rather_than_a_problem() {
        let f = with_samples(vec![MotorOutputs::Normalised(vec![0.0; 6])], false);
        assert_eq!(f[0].severity, Severity::NotChecked);
    }
}
