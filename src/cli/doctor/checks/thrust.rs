//! The torque source against the hover thrust: in a steady hover the motor outputs, through
//! the airframe's rotor model, must add up to the vehicle's weight. If they do not, the torque
//! the daemon rebuilds from them (and so its disturbance estimate) is wrong by the same factor.

use super::Expectations;
use crate::cli::doctor::findings::{Finding, Topic};
use crate::cli::doctor::observations::LinkObservation;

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
            Ok(speeds) => expect
                .airframe
                .wrench_from_speeds(speeds)
                .map_err(|e| e.to_string()),
            Err(e) => Err(e.to_string()),
        };
        match wrench {
            Ok(w) => thrust_sum += w.thrust,
            Err(e) => {
                return vec![Finding::problem(
                    topic,
                    format!("the motor outputs do not fit the configuration: {e}"),
                    format!(
                        "vehicle.output_channels {:?} must name each motor's output (PX4: \
                         PWM_MAIN_FUNCn, ArduPilot: SERVOn_FUNCTION) and the ESCs must be driven \
                         with pulses within vehicle.pwm_min_us..pwm_max_us",
                        expect.motor_map.output_channels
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
         vehicle.mass_kg and arm.payload_kg against the scale, vehicle.thrust_model and its \
         pulse range against the autopilot's (PX4 PWM_MAIN_MINn/MAXn and THR_MDL_FAC, ArduPilot \
         MOT_PWM_MIN/MAX, MOT_SPIN_MIN/MAX, MOT_THST_EXPO), and that mavlink.torque_source \
         names the message that carries the motors",
    )]
}

#[cfg(test)]
mod tests {
    use super::super::fixtures;
    use super::*;
    use crate::cli::doctor::findings::Severity;
    use crate::cli::doctor::observations::MotorSample;
    use crate::core::inputs::MotorError;

    fn with_samples(samples: Vec<MotorSample>, armed: bool) -> Vec<Finding> {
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
    fn an_unusable_report_is_a_problem_naming_the_channel_map() {
        let bad = Err(MotorError::BadPulse {
            motor: 6,
            channel: 6,
            value: 0.0,
        });
        let f = with_samples(vec![bad], true);
        assert_eq!(f[0].severity, Severity::Problem);
        assert!(f[0].fix.contains("output_channels"), "{}", f[0].fix);
    }

    #[test]
    fn too_few_rotor_speeds_is_a_problem() {
        let f = with_samples(vec![Ok(vec![700.0; 4])], true);
        assert_eq!(f[0].severity, Severity::Problem);
    }

    #[test]
    fn disarmed_is_not_checked_rather_than_a_problem() {
        let f = with_samples(vec![Ok(vec![0.0; 6])], false);
        assert_eq!(f[0].severity, Severity::NotChecked);
    }
}
