use super::*;
use crate::config::{Config, ThrustModelKind};
use sitl::mav::personality::{AutopilotKind, Personality};

fn model(kind: ThrustModelKind, edit: impl FnOnce(&mut VehicleConfig)) -> ThrustModel {
    let mut v = Config::default().vehicle;
    v.thrust_model = kind;
    edit(&mut v);
    check_thrust_model(&v, 6).unwrap();
    ThrustModel::from_config(&v)
}

#[test]
fn ardupilot_curve_is_the_published_inverse() {
    // airframes.md §3: a = (PWM − MIN)/(MAX − MIN), r = (a − SPIN_MIN)/(SPIN_MAX − SPIN_MIN),
    // T = e·r² + (1 − e)·r, computed by hand at 1600 µs with the defaults.
    let m = model(ThrustModelKind::Ardupilot, |_| {});
    let a: f64 = 0.6;
    let r = (a - 0.15) / 0.8;
    assert!((m.thrust_fraction(0, 1600.0) - (0.65 * r * r + 0.35 * r)).abs() < 1e-12);
    // Below MOT_SPIN_MIN no thrust, above MOT_SPIN_MAX full thrust.
    assert_eq!(m.thrust_fraction(0, 1100.0), 0.0);
    assert_eq!(m.thrust_fraction(0, 1980.0), 1.0);
}

#[test]
fn px4_curve_is_thr_mdl_fac_over_the_pwm_range() {
    let m = model(ThrustModelKind::Px4, |v| {
        v.thr_mdl_fac = 0.3;
        v.pwm_min_us = 1100.0.into();
        v.pwm_max_us = 1900.0.into();
    });
    let s: f64 = (1500.0 - 1100.0) / 800.0;
    assert!((m.thrust_fraction(0, 1500.0) - (0.3 * s * s + 0.7 * s)).abs() < 1e-12);
    // THR_MDL_FAC = 0: thrust linear in the pulse, so the speed goes as its square root.
    let linear = model(ThrustModelKind::Px4, |_| {});
    assert!((linear.thrust_fraction(0, 1250.0) - 0.25).abs() < 1e-12);
    assert!((linear.speed_fraction(0, 1250.0) - 0.5).abs() < 1e-12);
}

#[test]
fn speed_linear_is_px4_at_thr_mdl_fac_one() {
    let paper = model(ThrustModelKind::SpeedLinear, |_| {});
    let px4 = model(ThrustModelKind::Px4, |v| v.thr_mdl_fac = 1.0);
    for pwm in [1000.0, 1234.5, 1500.0, 1999.0] {
        assert!((paper.speed_fraction(0, pwm) - (pwm - 1000.0) / 1000.0).abs() < 1e-12);
        assert!((paper.thrust_fraction(0, pwm) - px4.thrust_fraction(0, pwm)).abs() < 1e-12);
    }
}

/// The SITL's autopilot side (thrust demand to pulse) and the daemon's inverse are written
/// separately from the same formulas: every thrust demand must come back.
#[test]
fn the_sitls_pulses_round_trip_through_the_daemons_curves() {
    type Case<'a> = (AutopilotKind, &'a [(&'a str, f64)], ThrustModel);
    let cases: [Case; 4] = [
        (
            AutopilotKind::Px4,
            &[],
            model(ThrustModelKind::SpeedLinear, |_| {}),
        ),
        (
            AutopilotKind::Px4,
            &[
                ("THR_MDL_FAC", 0.45),
                ("PWM_MAIN_MIN3", 1075.0),
                ("PWM_MAIN_MAX3", 1950.0),
            ],
            model(ThrustModelKind::Px4, |v| {
                v.thr_mdl_fac = 0.45;
                v.pwm_min_us = 1075.0.into();
                v.pwm_max_us = 1950.0.into();
            }),
        ),
        (
            AutopilotKind::ArduPilot,
            &[],
            model(ThrustModelKind::Ardupilot, |_| {}),
        ),
        (
            AutopilotKind::ArduPilot,
            &[
                ("MOT_THST_EXPO", -0.4),
                ("MOT_SPIN_MIN", 0.05),
                ("MOT_SPIN_MAX", 1.0),
                ("MOT_PWM_MIN", 1100.0),
                ("MOT_PWM_MAX", 1900.0),
            ],
            model(ThrustModelKind::Ardupilot, |v| {
                v.thrust_expo = -0.4;
                v.spin_min = 0.05;
                v.spin_max = 1.0;
                v.pwm_min_us = 1100.0.into();
                v.pwm_max_us = 1900.0.into();
            }),
        ),
    ];
    for (kind, params, daemon) in cases {
        let mut sitl = Personality::new(kind, 6);
        for (name, value) in params {
            sitl.set(name, *value).unwrap();
        }
        for k in 0..=100 {
            let thrust = k as f64 / 100.0;
            let pulse = sitl.pulse_us(2, thrust);
            let back = daemon.thrust_fraction(2, pulse);
            assert!(
                (back - thrust).abs() < 1e-9,
                "{kind:?} {params:?}: {thrust} -> {pulse} µs -> {back}"
            );
        }
    }
}

/// PX4's pulse range is per output: a quad whose ESCs were calibrated to different ranges,
/// wired to outputs 3, 4, 1, 2, read motor by motor through each motor's own range.
#[test]
fn per_motor_pulse_ranges_round_trip_on_their_own_channels() {
    let text = "[vehicle]\nairframe = \"quad_x\"\nrotor_thrust_coeff = 1.6e-5\n\
                output_channels = [3, 4, 1, 2]\nthrust_model = \"px4\"\nthr_mdl_fac = 0.3\n\
                pwm_min_us = [1100, 1075, 1000, 1125]\npwm_max_us = 1900\n";
    let c = Config::from_toml_str(text, "test.toml").unwrap();
    let daemon = ThrustModel::from_config(&c.vehicle);
    let mins = [1100.0, 1075.0, 1000.0, 1125.0];
    let mut sitl = Personality::for_outputs(AutopilotKind::Px4, &[2, 3, 0, 1]).unwrap();
    sitl.set("THR_MDL_FAC", 0.3).unwrap();
    for (motor, (min, ch)) in mins.iter().zip([3, 4, 1, 2]).enumerate() {
        sitl.set(&format!("PWM_MAIN_MIN{ch}"), *min).unwrap();
        sitl.set(&format!("PWM_MAIN_MAX{ch}"), 1900.0).unwrap();
        assert_eq!(daemon.range_us(motor), (*min, 1900.0));
        for k in 0..=20 {
            let thrust = k as f64 / 20.0;
            let pulse = sitl.pulse_us(ch - 1, thrust);
            let back = daemon.thrust_fraction(motor, pulse);
            assert!(
                (back - thrust).abs() < 1e-9,
                "motor {motor}: {thrust} -> {pulse} -> {back}"
            );
        }
    }
    // The one-range form is the same range on every motor.
    let one = Config::from_toml_str("[vehicle]\npwm_min_us = 1100\n", "one.toml").unwrap();
    let one = ThrustModel::from_config(&one.vehicle);
    assert!((0..6).all(|m| one.range_us(m) == (1100.0, 2000.0)));
}

#[test]
fn a_per_motor_pulse_list_of_the_wrong_length_or_range_is_refused_with_the_motor() {
    let err = |text: &str| format!("{}", Config::from_toml_str(text, "t.toml").unwrap_err());
    let e = err("[vehicle]\npwm_min_us = [1000, 1000, 1000]\n");
    assert!(
        e.contains("vehicle.pwm_min_us") && e.contains("one per motor (6)"),
        "{e}"
    );
    let e = err(
        "[vehicle]\nthrust_model = \"px4\"\npwm_max_us = [2000, 2000, 2000, 2000, 2500, 2000]\n",
    );
    assert!(
        e.contains("vehicle.pwm_max_us") && e.contains("2500 for motor 5"),
        "{e}"
    );
    let e = err("[vehicle]\npwm_min_us = [1000, 1000, 1000, 1000, 1000, 1950]\n");
    assert!(
        e.contains("vehicle.pwm_max_us") && e.contains("for motor 6"),
        "{e}"
    );
    // ArduPilot's motors share MOT_PWM_MIN/MAX.
    let e = err(
        "[vehicle]\nthrust_model = \"ardupilot\"\npwm_min_us = [1000, 1000, 1100, 1000, 1000, 1000]\n",
    );
    assert!(e.contains("MOT_PWM_MIN"), "{e}");
    assert!(Config::from_toml_str(
        "[vehicle]\nthrust_model = \"ardupilot\"\npwm_min_us = [1100, 1100, 1100, 1100, 1100, 1100]\n",
        "t.toml"
    )
    .is_ok());
}

#[test]
fn a_channel_named_twice_or_a_missing_motor_is_refused_with_the_key() {
    let twice = check_output_channels(&[1, 2, 3, 3, 5, 6], 6).unwrap_err();
    assert_eq!(twice.key, "vehicle.output_channels");
    assert!(
        twice.got.contains("channel 3 for motors 3 and 4"),
        "{twice}"
    );
    let short = check_output_channels(&[1, 2, 3, 4, 5], 6).unwrap_err();
    assert!(short.expected.contains("6 motors"), "{short}");
    let zero = check_output_channels(&[0, 2, 3, 4, 5, 6], 6).unwrap_err();
    assert!(zero.got.contains("channel 0 for motor 1"), "{zero}");
    assert!(check_output_channels(&[5, 6, 1, 2, 3, 4], 6).is_ok());
}

#[test]
fn thrust_parameters_outside_the_autopilots_ranges_are_refused() {
    let refused = |kind, edit: fn(&mut VehicleConfig)| {
        let mut v = Config::default().vehicle;
        v.thrust_model = kind;
        edit(&mut v);
        check_thrust_model(&v, 6).unwrap_err()
    };
    let e = refused(ThrustModelKind::Ardupilot, |v| v.spin_min = 0.4);
    assert_eq!(e.key, "vehicle.spin_min");
    assert!(e.expected.contains("MOT_SPIN_MIN"), "{e}");
    let e = refused(ThrustModelKind::Ardupilot, |v| v.thrust_expo = 1.5);
    assert_eq!(e.key, "vehicle.thrust_expo");
    let e = refused(ThrustModelKind::Ardupilot, |v| v.pwm_min_us = 0.0.into());
    assert!(e.expected.contains("RC3_MIN"), "{e}");
    let e = refused(ThrustModelKind::Px4, |v| v.thr_mdl_fac = -0.1);
    assert_eq!(e.key, "vehicle.thr_mdl_fac");
    let e = refused(ThrustModelKind::Px4, |v| v.pwm_max_us = 2500.0.into());
    assert!(e.expected.contains("PWM_MAIN_MAXn"), "{e}");
    let e = refused(ThrustModelKind::SpeedLinear, |v| {
        v.pwm_min_us = 1500.0.into();
        v.pwm_max_us = 1550.0.into()
    });
    assert_eq!(e.key, "vehicle.pwm_max_us");
    // Through the configuration loader, the key and the reason reach the user.
    let err = Config::from_toml_str(
        "[vehicle]\nthrust_model = \"ardupilot\"\nspin_max = 0.5\n",
        "test.toml",
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("vehicle.spin_max") && err.contains("MOT_SPIN_MAX"),
        "{err}"
    );
    let err = Config::from_toml_str("[vehicle]\noutput_channels = [1, 2, 3, 4, 5, 5]\n", "t")
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("vehicle.output_channels") && err.contains("twice")
            || err.contains("each channel once"),
        "{err}"
    );
}
