//! The autopilot's samples and motor reports: validation, the rate source, assembly.

use super::*;

#[test]
fn raw_conversion_follows_the_servo_convention_with_sign_and_offset() {
    assert_eq!(interface::joint_to_raw(0.0, 1.0, 0.0), 2048);
    assert_eq!(interface::joint_to_raw(PI / 2.0, 1.0, 0.0), 3072);
    assert_eq!(interface::joint_to_raw(PI / 2.0, -1.0, 0.0), 1024);
    let q = interface::raw_to_joint(interface::joint_to_raw(0.7, -1.0, 0.1), -1.0, 0.1);
    assert!((q - 0.7).abs() < PI / 4096.0);
}

/// A rig with `rate_source = highres_imu`, swinging against a roll/pitch disturbance for
/// `seconds`, ATTITUDE_QUATERNION's rates ramping at `quaternion_rate_ramp` rad/s².
fn swinging_on_highres_imu(quaternion_rate_ramp: f32, seconds: f64) -> Rig {
    let mut s = settings(TorqueSource::ActuatorOutputStatus);
    s.rate_source = RateSource::HighresImu;
    let mut rig = Rig::new(s);
    rig.highres_imu_with_bad_quaternion_rates = Some(quaternion_rate_ramp);
    rig.tau_lum = Vector3::new(0.3, -0.5, 0.0);
    rig.set_param("AADC_ENABLE", 1.0, false);
    rig.run(seconds);
    rig
}

/// With `rate_source = highres_imu` the observer takes the gyro from HIGHRES_IMU, which the
/// daemon requests; rates in ATTITUDE_QUATERNION that would bias the estimate are not used.
#[test]
fn highres_imu_as_rate_source_is_requested_and_feeds_the_observer() {
    // Rates ramping at 0.5 rad/s² would read as J·0.5 ≈ 0.03 N·m of lumped torque.
    let rig = swinging_on_highres_imu(0.5, 6.0);
    assert_eq!(rig.core.state(), SupervisorState::Active);
    let lum = rig.core.tau_lum();
    assert!((lum - rig.tau_lum).norm() < 0.005, "estimate {lum:?}");
    let requested: Vec<f32> = rig
        .sent
        .iter()
        .filter_map(|m| match m {
            MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
                Some(c.param1)
            }
            _ => None,
        })
        .collect();
    for id in [31.0, 105.0, 375.0] {
        assert!(
            requested.contains(&id),
            "message {id} not requested: {requested:?}"
        );
    }

    // The same rig on the quaternion's rates is off by the ramp: the test can fail.
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    rig.highres_imu_with_bad_quaternion_rates = Some(0.5);
    rig.tau_lum = Vector3::new(0.3, -0.5, 0.0);
    rig.set_param("AADC_ENABLE", 1.0, false);
    rig.run(6.0);
    let lum = rig.core.tau_lum();
    assert!((lum - rig.tau_lum).norm() > 0.02, "estimate {lum:?}");
}

/// With the gyro from HIGHRES_IMU the rate samples keep coming when ATTITUDE_QUATERNION
/// stops: the attitude (gravity's direction for the arm's torque) is an input of its own, and
/// going stale it is a loss of data like any other; when it comes back the swing resumes.
#[test]
fn with_highres_imu_rates_an_attitude_that_stops_is_a_failsafe() {
    let mut rig = swinging_on_highres_imu(0.0, 3.0);
    let timeout_s = rig.core.settings.failsafe_timeout_s;
    assert_eq!(rig.core.state(), SupervisorState::Active);
    rig.attitude_alive = false;
    rig.logs.clear();
    rig.run(timeout_s + 0.1);
    assert_eq!(rig.core.state(), SupervisorState::Failsafe);
    let swung = rig
        .logs
        .iter()
        .filter(|r| r.state == SupervisorState::Active)
        .count();
    assert!(
        swung as f64 <= timeout_s / 0.01 + 1.0,
        "swung {swung} cycles on a stale attitude"
    );
    assert!(
        rig.status_texts()
            .iter()
            .any(|t| t == "AADC: active -> failsafe: autopilot data lost"),
        "{:?}",
        rig.status_texts()
    );
    rig.attitude_alive = true;
    rig.run(0.5);
    assert_eq!(rig.core.state(), SupervisorState::Active);
}

#[test]
fn invalid_samples_are_rejected_and_counted() {
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    rig.run(1.0);
    let ap = Rig::header(AP_SYS, AP_COMP);
    let mut bad = |f: &dyn Fn(&mut ATTITUDE_QUATERNION_DATA)| {
        let MavMessage::ATTITUDE_QUATERNION(mut a) = rig.attitude() else {
            unreachable!()
        };
        f(&mut a);
        rig.core
            .handle_mavlink(rig.t, &ap, &MavMessage::ATTITUDE_QUATERNION(a), false);
    };
    bad(&|a| a.rollspeed = f32::NAN);
    bad(&|a| a.q1 = 0.8);
    bad(&|a| a.yawspeed = 40.0);
    bad(&|a| a.time_boot_ms -= 50);
    let c = rig.core.counters();
    assert_eq!(
        (
            c.rejected_non_finite,
            c.rejected_quaternion,
            c.rejected_rates,
            c.rejected_time
        ),
        (1, 1, 1, 1)
    );
    assert!(rig.core.tau_lum().iter().all(|v| v.is_finite()));
    let pwm_zero = MavMessage::SERVO_OUTPUT_RAW(SERVO_OUTPUT_RAW_DATA::default());
    let mut rig2 = Rig::new(settings(TorqueSource::ServoOutputRaw));
    rig2.run(1.0);
    rig2.core.handle_mavlink(rig2.t, &ap, &pwm_zero, false);
    assert_eq!(rig2.core.counters().rejected_motor_reports, 1);
}

#[test]
fn esc_status_needs_both_halves_of_a_hexarotor() {
    use mavlink::dialects::ardupilotmega::ESC_STATUS_DATA;
    let mut rig = Rig::new(settings(TorqueSource::EscStatus));
    rig.autopilot_alive = false;
    let ap = Rig::header(AP_SYS, AP_COMP);
    let hb = rig.heartbeat();
    rig.core.handle_mavlink(0.0, &ap, &hb, false);
    let esc = |index: u8| {
        MavMessage::ESC_STATUS(ESC_STATUS_DATA {
            time_usec: 1,
            rpm: [7000; 4],
            voltage: [0.0; 4],
            current: [0.0; 4],
            index,
        })
    };
    rig.core.handle_mavlink(0.0, &ap, &esc(0), false);
    assert!(rig.core.control.tau_prop.is_none());
    rig.core.handle_mavlink(0.0, &ap, &esc(4), false);
    let (tau, _) = rig.core.control.tau_prop.unwrap();
    assert!(tau.norm() < 1e-9, "equal speeds make no torque: {tau:?}");
}

#[test]
fn one_sample_from_far_in_the_future_is_rejected_without_a_failsafe() {
    for rate_source in [RateSource::AttitudeQuaternion, RateSource::HighresImu] {
        let mut s = settings(TorqueSource::ActuatorOutputStatus);
        s.rate_source = rate_source;
        // Shorter than the 50 samples a clock restart takes, so waiting for one would show.
        s.failsafe_timeout_s = 0.3;
        let mut rig = Rig::new(s);
        if rate_source == RateSource::HighresImu {
            rig.highres_imu_with_bad_quaternion_rates = Some(0.0);
        }
        rig.tau_lum = Vector3::new(0.0, -0.6, 0.0);
        rig.set_param("AADC_ENABLE", 1.0, false);
        rig.run(3.0);
        assert_eq!(rig.core.state(), SupervisorState::Active);
        let ap = Rig::header(AP_SYS, AP_COMP);
        let hour_ahead_ms = 3_600_000;
        let outlier = match rate_source {
            RateSource::AttitudeQuaternion => {
                let MavMessage::ATTITUDE_QUATERNION(mut a) = rig.attitude() else {
                    unreachable!()
                };
                a.time_boot_ms += hour_ahead_ms;
                MavMessage::ATTITUDE_QUATERNION(a)
            }
            RateSource::HighresImu => MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
                time_usec: u64::from(rig.sample_ms + hour_ahead_ms) * 1000,
                zacc: -9.81,
                fields_updated: HighresImuUpdatedFlags::all(),
                ..Default::default()
            }),
        };
        rig.core.handle_mavlink(rig.t, &ap, &outlier, false);
        rig.logs.clear();
        rig.run(1.0);
        assert!(
            rig.logs.iter().all(|r| r.state == SupervisorState::Active),
            "{rate_source:?}: the arm left the swing for one bad timestamp"
        );
        assert_eq!(rig.core.counters().rejected_time, 1, "{rate_source:?}");
    }
}

#[test]
fn an_autopilot_clock_that_jumps_ahead_for_good_is_followed() {
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    rig.run(1.0);
    // Every sample from now on is an hour ahead: after the same count as a restart, the
    // core takes the new clock rather than going to failsafe for ever.
    rig.sample_ms += 3_600_000;
    rig.run(1.0);
    assert_eq!(rig.core.state(), SupervisorState::Idle);
    assert!(
        rig.status_texts()
            .iter()
            .any(|t| t.contains("autopilot clock jumped")),
        "{:?}",
        rig.status_texts()
    );
}
