//! The supervisor's states: idle, failsafe, fault, and when the cycle runs.

use super::*;

#[test]
fn idle_goes_home_slowly_from_the_start_pose() {
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    rig.servo_raw = [2048 + 400, 2048, 2048, 2048]; // joint 1 at ~0.61 rad
    rig.run(0.5);
    assert_eq!(rig.core.state(), SupervisorState::Idle);
    let q = rig.core.commanded_pose().unwrap();
    // 0.5 rad/s for about 0.5 s from 0.614 rad.
    assert!(q[0] > 0.614 - 0.26 && q[0] < 0.614 - 0.23, "q1 = {}", q[0]);
    rig.run(2.0);
    assert!(rig.at_home());
}

/// A poll within half a period of the cycle's tick runs the cycle (the shell polls on every
/// wake-up, so a cycle runs right after a sample arrives); the timer is only needed half a
/// period after the tick, and the cadence holds.
#[test]
fn a_cycle_runs_on_any_poll_within_half_a_period_of_its_tick() {
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    let cycles = |rig: &mut Rig| {
        rig.collect();
        rig.logs.len()
    };
    rig.core.handle_timeout(0.0);
    assert_eq!(cycles(&mut rig), 1);
    assert!((rig.core.poll_timeout() - 0.015).abs() < 1e-12);
    rig.core.handle_timeout(0.0049);
    assert_eq!(cycles(&mut rig), 1, "too early for the next cycle");
    rig.core.handle_timeout(0.0051);
    assert_eq!(
        cycles(&mut rig),
        2,
        "within the window before the tick at 0.01"
    );
    rig.core.handle_timeout(0.0149);
    assert_eq!(cycles(&mut rig), 2, "too early for the tick at 0.02");
    rig.core.handle_timeout(0.0249);
    assert_eq!(
        cycles(&mut rig),
        3,
        "within the window after the tick at 0.02"
    );
    rig.core.handle_timeout(0.0249);
    assert_eq!(cycles(&mut rig), 3, "the tick at 0.03 is still too far off");
    assert!((rig.core.poll_timeout() - 0.035).abs() < 1e-12);
}

/// While the rate source streams, the cycle follows its sample: the sample runs it at once and
/// its next tick is a period later; a message that is not the sample (motor outputs) does not
/// run it; a sample less than a fifth of a period after the cycle before waits that long;
/// without its sample the cycle runs half a period after its tick.
#[test]
fn while_the_samples_stream_a_cycle_follows_the_sample_it_uses() {
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    let ap = Rig::header(AP_SYS, AP_COMP);
    let hb = rig.heartbeat();
    rig.core.handle_mavlink(0.0, &ap, &hb, false);
    let mut cycles = 0;
    let mut cycles_at = |rig: &mut Rig, t: f64, msgs: &[MavMessage]| {
        for m in msgs {
            rig.core.handle_mavlink(t, &ap, m, false);
        }
        rig.core.handle_timeout(t);
        rig.collect();
        let ran = rig.logs.len() - cycles;
        cycles = rig.logs.len();
        ran
    };
    // Cycle ticks every 10 ms.
    assert_eq!(cycles_at(&mut rig, 0.0, &[]), 1);
    rig.sample_ms += 10;
    let att = rig.attitude();
    assert_eq!(
        cycles_at(&mut rig, 0.003, &[att]),
        1,
        "at once on its sample"
    );
    let act = rig.actuator_status();
    assert_eq!(
        cycles_at(&mut rig, 0.008, &[act]),
        0,
        "motor outputs are not its sample"
    );
    assert!(
        (rig.core.poll_timeout() - 0.018).abs() < 1e-12,
        "waits for it until half a period after its tick"
    );
    rig.sample_ms += 10;
    let att = rig.attitude();
    assert_eq!(
        cycles_at(&mut rig, 0.0135, &[att]),
        1,
        "late: at once on its sample"
    );
    rig.sample_ms += 10;
    let att = rig.attitude();
    assert_eq!(
        cycles_at(&mut rig, 0.0145, &[att]),
        0,
        "1 ms after the cycle before"
    );
    assert!(
        (rig.core.poll_timeout() - 0.0155).abs() < 1e-12,
        "due a fifth of a period after the cycle before"
    );
    assert_eq!(cycles_at(&mut rig, 0.0155, &[]), 1);
    assert_eq!(
        cycles_at(&mut rig, 0.0304, &[]),
        0,
        "waiting for its sample"
    );
    assert!((rig.core.poll_timeout() - 0.0305).abs() < 1e-12);
    let t = rig.core.poll_timeout();
    assert_eq!(
        cycles_at(&mut rig, t, &[]),
        1,
        "half a period after its tick without it"
    );
}

#[test]
fn not_armed_means_no_swing() {
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    rig.armed = false;
    rig.tau_lum = Vector3::new(0.3, 0.0, 0.0);
    rig.set_param("AADC_ENABLE", 1.0, false);
    rig.run(3.0);
    assert_eq!(rig.core.state(), SupervisorState::Idle);
    assert!(rig.at_home());
}

/// The autopilot's landed state gates the swing: on the ground and while taking off the arm
/// stays home, in the air it swings, landing it goes home; a landed state that stops coming
/// holds, and is asked for again. Each change of what the swing does is said once.
#[test]
fn the_swing_waits_for_the_air_and_goes_home_for_the_landing() {
    use MavLandedState::*;
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    rig.landed = Some(MAV_LANDED_STATE_ON_GROUND);
    rig.tau_lum = Vector3::new(0.3, -0.5, 0.0);
    rig.set_param("AADC_ENABLE", 1.0, false);
    rig.run(3.0);
    assert_eq!(rig.core.state(), SupervisorState::Idle);
    assert!(rig.at_home());
    rig.landed = Some(MAV_LANDED_STATE_TAKEOFF);
    rig.run(2.0);
    assert_eq!(rig.core.state(), SupervisorState::Idle);
    assert!(rig.at_home());
    rig.landed = Some(MAV_LANDED_STATE_IN_AIR);
    rig.run(3.0);
    assert_eq!(rig.core.state(), SupervisorState::Active);
    assert!(!rig.at_home());
    rig.landed = Some(MAV_LANDED_STATE_LANDING);
    rig.run(20.0);
    assert_eq!(rig.core.state(), SupervisorState::Idle);
    assert!(rig.at_home());
    let said: Vec<_> = rig
        .status_texts()
        .into_iter()
        .filter(|t| t.contains("swing waits") || t.contains("in the air"))
        .collect();
    assert_eq!(
        said,
        [
            "AADC: on the ground, the swing waits",
            "AADC: in the air, the swing may run",
            "AADC: landing, the swing waits",
        ]
    );
    // The landed state stops coming: the last one (landing) holds, and it is asked for again.
    rig.landed = None;
    rig.take_sent();
    rig.run(16.0);
    assert_eq!(rig.core.state(), SupervisorState::Idle);
    let asked = rig
        .take_sent()
        .iter()
        .filter(|m| {
            matches!(m, MavMessage::COMMAND_LONG(c)
                if c.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL
                    && c.param1 == <EXTENDED_SYS_STATE_DATA as mavlink::MessageData>::ID as f32
                    && c.param2 == 500_000.0)
        })
        .count();
    assert!((1..=2).contains(&asked), "asked {asked} times in 16 s");
    // UNDEFINED says nothing: the armed flag alone decides.
    rig.landed = Some(MAV_LANDED_STATE_UNDEFINED);
    rig.run(2.0);
    assert_eq!(rig.core.state(), SupervisorState::Active);
}

/// With `daemon.swing_only_in_air` off, armed is enough, and the landed state is not asked for.
#[test]
fn without_the_landed_state_gate_armed_is_enough() {
    let mut s = settings(TorqueSource::ActuatorOutputStatus);
    s.swing_only_in_air = false;
    let mut rig = Rig::new(s);
    rig.landed = Some(MavLandedState::MAV_LANDED_STATE_ON_GROUND);
    rig.tau_lum = Vector3::new(0.3, -0.5, 0.0);
    rig.set_param("AADC_ENABLE", 1.0, false);
    rig.run(3.0);
    assert_eq!(rig.core.state(), SupervisorState::Active);
    assert!(!rig.at_home());
    assert!(!rig.status_texts().iter().any(|t| t.contains("the ground")),);
}

#[test]
fn link_cut_gives_failsafe_statustext_and_a_slow_return_home() {
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    rig.tau_lum = Vector3::new(0.0, -0.6, 0.0);
    rig.set_param("AADC_ENABLE", 1.0, false);
    rig.run(6.0);
    assert_eq!(rig.core.state(), SupervisorState::Active);
    let swung = rig.core.commanded_pose().unwrap();
    assert!(swung.iter().any(|v| v.abs() > 0.2), "{swung:?}");
    rig.take_sent();
    rig.autopilot_alive = false;
    rig.run(0.45);
    assert_eq!(
        rig.core.state(),
        SupervisorState::Active,
        "within the 0.5 s timeout"
    );
    rig.run(0.1);
    assert_eq!(rig.core.state(), SupervisorState::Failsafe);
    let texts = rig.status_texts();
    assert!(
        texts.iter().any(|t| t.contains("active -> failsafe")),
        "{texts:?}"
    );
    let hb_critical = rig.sent.iter().any(|m| matches!(m, MavMessage::HEARTBEAT(h) if h.system_status == MavState::MAV_STATE_CRITICAL));
    rig.run(1.0);
    let hb_critical = hb_critical || rig.sent.iter().any(|m| matches!(m, MavMessage::HEARTBEAT(h) if h.system_status == MavState::MAV_STATE_CRITICAL));
    assert!(hb_critical);
    let step = rig.max_step(100);
    assert!(
        step <= 0.5 * 0.01 + 1e-12,
        "return faster than 0.5 rad/s: {step}"
    );
    rig.run(10.0);
    assert!(rig.at_home());
    // The link comes back: swinging resumes.
    rig.autopilot_alive = true;
    rig.run(2.0);
    assert_eq!(rig.core.state(), SupervisorState::Active);
}

#[test]
fn a_servo_hardware_error_is_a_fault_that_holds_and_clears_only_when_disabled() {
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    rig.tau_lum = Vector3::new(0.0, -0.6, 0.0);
    rig.set_param("AADC_ENABLE", 1.0, false);
    rig.run(3.0);
    rig.servo_mode = ServoMode::Alert;
    rig.run(0.05);
    assert_eq!(rig.core.state(), SupervisorState::Fault);
    assert!(
        rig.status_texts()
            .iter()
            .any(|t| t.contains("-> fault") && t.contains("servo 12"))
    );
    let writes_before = rig.goal_writes().len();
    rig.run(1.0);
    assert_eq!(
        rig.goal_writes().len(),
        writes_before,
        "nothing commanded in fault"
    );
    rig.servo_mode = ServoMode::Follow;
    rig.run(0.5);
    assert_eq!(
        rig.core.state(),
        SupervisorState::Fault,
        "latched while enabled"
    );
    rig.set_param("AADC_ENABLE", 0.0, false);
    rig.run(0.05);
    assert_eq!(rig.core.state(), SupervisorState::Idle);
}

#[test]
fn a_servo_that_stops_answering_is_a_fault_after_a_tenth_of_a_second() {
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    rig.run(1.0);
    rig.servo_mode = ServoMode::Silent;
    rig.run(0.08);
    assert_eq!(
        rig.core.state(),
        SupervisorState::Idle,
        "late replies tolerated"
    );
    rig.run(0.04);
    assert_eq!(rig.core.state(), SupervisorState::Fault);
    assert!(
        rig.status_texts()
            .iter()
            .any(|t| t.contains("stopped answering"))
    );
}

/// A servo that rebooted where it stood (a dip of its supply: torque off, no error left) is a
/// fault naming it within a health read's period and a cycle or two, though it is still at its
/// goal (on a real arm the joint then sags under the arm's weight); the fault restores what a
/// reboot loses (the profile, torque on: the servo holds), and in fault nothing is commanded.
/// Cleared by the README's rule, the arm goes home and swings again without another fault.
#[test]
fn a_servo_that_rebooted_at_its_goal_is_a_fault_that_restores_it() {
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    rig.tau_lum = Vector3::new(0.0, -0.6, 0.0);
    rig.set_param("AADC_ENABLE", 1.0, false);
    rig.run(3.0);
    assert_eq!(rig.core.state(), SupervisorState::Active);
    let rebooted_at = rig.logs.len();
    rig.servo_mode = ServoMode::Limp;
    rig.run(0.5);
    let fault_at = rig
        .logs
        .iter()
        .position(|r| r.state == SupervisorState::Fault)
        .expect("a fault");
    let late_s = 0.01 * (fault_at - rebooted_at) as f64;
    assert!(
        late_s <= servo_health::HEALTH_READ_PERIOD_S + 0.03,
        "fault {late_s} s after the reboot"
    );
    assert!(
        rig.status_texts()
            .iter()
            .any(|t| t == "AADC: active -> fault: servo 12 torque off"),
        "{:?}",
        rig.status_texts()
    );
    let writes_before = rig.goal_writes().len();
    rig.run(1.0);
    assert_eq!(rig.goal_writes().len(), writes_before);
    let restores: Vec<_> = rig
        .servo_requests
        .iter()
        .filter_map(|r| match r {
            ServoRequest::Restore { writes } => Some(writes),
            _ => None,
        })
        .collect();
    assert_eq!(restores, [&rig.core.settings.servo_restore]);
    rig.set_param("AADC_ENABLE", 0.0, false);
    rig.run(4.0);
    assert_eq!(rig.core.state(), SupervisorState::Idle);
    rig.set_param("AADC_ENABLE", 1.0, false);
    // The disturbance turns: the swing sends the arm elsewhere, and servo 12 follows.
    rig.tau_lum = Vector3::new(0.0, 0.6, 0.0);
    rig.run(4.0);
    assert_eq!(rig.core.state(), SupervisorState::Active);
    assert_eq!(
        rig.status_texts()
            .iter()
            .filter(|t| t.contains("-> fault"))
            .count(),
        1,
        "{:?}",
        rig.status_texts()
    );
}

/// A servo that answers with its torque on but stays where it is while its goal moves on
/// (goals that never reach it) is a fault naming it, [`safety::FOLLOW_TIMEOUT_S`] after it
/// fell [`safety::FOLLOW_GAP_RAD`] behind.
#[test]
fn a_servo_that_answers_but_does_not_follow_its_goal_is_a_fault() {
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    rig.tau_lum = Vector3::new(0.0, -0.6, 0.0);
    rig.set_param("AADC_ENABLE", 1.0, false);
    rig.run(3.0);
    assert_eq!(rig.core.state(), SupervisorState::Active);
    rig.servo_mode = ServoMode::Stuck;
    rig.tau_lum = Vector3::new(0.0, 0.6, 0.0);
    rig.run(6.0);
    assert_eq!(rig.core.state(), SupervisorState::Fault);
    assert!(
        rig.status_texts()
            .iter()
            .any(|t| t == "AADC: active -> fault: servo 12 not following"),
        "{:?}",
        rig.status_texts()
    );
    let gap = |r: &CycleRecord| {
        let (cmd, meas) = (r.q_cmd?, r.q_meas?);
        Some(safety::max_joint_gap(&cmd, &meas))
    };
    let fault_at = rig
        .logs
        .iter()
        .position(|r| r.state == SupervisorState::Fault)
        .unwrap();
    let far_from = rig
        .logs
        .iter()
        .position(|r| gap(r).is_some_and(|g| g > safety::FOLLOW_GAP_RAD))
        .unwrap();
    let late_s = 0.01 * (fault_at - far_from) as f64;
    assert!(
        (safety::FOLLOW_TIMEOUT_S - 0.02..=safety::FOLLOW_TIMEOUT_S + 0.05).contains(&late_s),
        "fault {late_s} s after the gap"
    );
}

/// A fault latched on a symptom (a servo that stopped following) and then read from the
/// servo's registers (an overload) says the registers' cause too, once.
#[test]
fn a_hardware_cause_read_after_the_fault_latched_is_said_once() {
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    rig.tau_lum = Vector3::new(0.0, -0.6, 0.0);
    rig.set_param("AADC_ENABLE", 1.0, false);
    rig.run(3.0);
    rig.servo_mode = ServoMode::Stuck;
    rig.tau_lum = Vector3::new(0.0, 0.6, 0.0);
    rig.run(6.0);
    assert_eq!(rig.core.state(), SupervisorState::Fault);
    rig.servo_mode = ServoMode::Alert;
    rig.run(2.0);
    let texts = rig.status_texts();
    let said = |text: &str| texts.iter().filter(|t| *t == text).count();
    assert_eq!(
        said("AADC: active -> fault: servo 12 not following"),
        1,
        "{texts:?}"
    );
    assert_eq!(said("AADC: servo 12 off: overload"), 1, "{texts:?}");
}

/// An input-voltage alarm with the torque on (a battery sagging under load) is no fault: the
/// swing goes on, a STATUSTEXT says it once when it starts and once when it clears, the
/// counter counts each start, and AADC_SWARN says how many joint servos warn now.
#[test]
fn an_input_voltage_alarm_with_the_torque_on_is_a_warning_and_the_swing_goes_on() {
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    rig.tau_lum = Vector3::new(0.0, -0.6, 0.0);
    rig.set_param("AADC_ENABLE", 1.0, false);
    rig.run(3.0);
    rig.take_sent();
    rig.servo_mode = ServoMode::LowVoltage;
    // The disturbance turns: the arm keeps working.
    rig.tau_lum = Vector3::new(0.0, 0.6, 0.0);
    let writes_before = rig.goal_writes().len();
    rig.run(2.0);
    assert_eq!(rig.core.state(), SupervisorState::Active);
    assert!(rig.goal_writes().len() > writes_before + 150, "goals go on");
    let warnings = |rig: &Rig| {
        rig.status_texts()
            .iter()
            .filter(|t| t.as_str() == "AADC: servo 12 voltage warning: swinging on")
            .count()
    };
    assert_eq!(warnings(&rig), 1, "{:?}", rig.status_texts());
    assert_eq!(rig.core.counters().servo_warnings, 1);
    let swarn = |sent: &[MavMessage]| -> Vec<f32> {
        sent.iter()
            .filter_map(|m| match m {
                MavMessage::NAMED_VALUE_FLOAT(n) if messages::name_of(&n.name) == "AADC_SWARN" => {
                    Some(n.value)
                }
                _ => None,
            })
            .collect()
    };
    assert_eq!(swarn(&rig.sent).last(), Some(&1.0));
    // The alarm clears: said once, the count stays, the telemetry goes back to 0.
    rig.servo_mode = ServoMode::Follow;
    rig.run(0.5);
    assert_eq!(swarn(&rig.sent).last(), Some(&0.0));
    assert_eq!(
        rig.status_texts()
            .iter()
            .filter(|t| t.as_str() == "AADC: servo 12 warning cleared")
            .count(),
        1
    );
    // Again: a second warning. Then the servo drops its torque as well: a fault.
    rig.servo_mode = ServoMode::LowVoltage;
    rig.run(0.5);
    assert_eq!(rig.core.counters().servo_warnings, 2);
    assert_eq!(rig.core.state(), SupervisorState::Active);
    rig.servo_mode = ServoMode::Limp;
    rig.run(0.3);
    assert_eq!(rig.core.state(), SupervisorState::Fault);
    assert!(
        !rig.status_texts()
            .iter()
            .any(|t| t.contains("not following")),
        "{:?}",
        rig.status_texts()
    );
}

/// A servo that refuses the health read leaves its torque-off check blind: said once, loudly
/// (an error STATUSTEXT), while the swing goes on on its position reads.
#[test]
fn a_refused_health_read_is_said_once_and_the_swing_goes_on() {
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    rig.tau_lum = Vector3::new(0.0, -0.6, 0.0);
    rig.set_param("AADC_ENABLE", 1.0, false);
    rig.run(3.0);
    rig.servo_mode = ServoMode::RefusesHealth;
    rig.run(1.0);
    assert_eq!(rig.core.state(), SupervisorState::Active);
    let said = |rig: &Rig| {
        rig.status_texts()
            .iter()
            .filter(|t| t.as_str() == "AADC: servo 12 refuses health read (error 7)")
            .count()
    };
    assert_eq!(said(&rig), 1, "{:?}", rig.status_texts());
    let error = rig.sent.iter().any(|m| {
        matches!(m, MavMessage::STATUSTEXT(t)
            if t.severity == MavSeverity::MAV_SEVERITY_ERROR
                && t.text.to_str().unwrap_or("").contains("refuses health read"))
    });
    assert!(error, "an error STATUSTEXT");
}

#[test]
fn nothing_is_commanded_before_the_servos_have_been_read() {
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    rig.servo_mode = ServoMode::Silent;
    rig.run(0.02);
    assert!(rig.goal_writes().is_empty());
    assert!(rig.core.commanded_pose().is_none());
}

/// At start-up the autopilot's streams begin one after another (the heartbeat, then the
/// attitude, the motor outputs a little later): until every input has been fresh at once the
/// daemon is idle, not in failsafe, and it goes active when the last stream starts.
#[test]
fn streams_that_start_one_after_another_are_not_a_failsafe() {
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    rig.set_param("AADC_ENABLE", 1.0, false);
    let ap = Rig::header(AP_SYS, AP_COMP);
    for _ in 0..20 {
        rig.t += 0.01;
        rig.sample_ms += 10;
        let hb = rig.heartbeat();
        rig.core.handle_mavlink(rig.t, &ap, &hb, false);
        let att = rig.attitude();
        rig.core.handle_mavlink(rig.t, &ap, &att, false);
        rig.core.handle_timeout(rig.t);
        rig.collect();
        assert_eq!(
            rig.core.state(),
            SupervisorState::Idle,
            "attitude without motor outputs yet, at {} s",
            rig.t
        );
    }
    rig.run(1.0);
    assert_eq!(rig.core.state(), SupervisorState::Active);
    let texts = rig.status_texts();
    assert!(!texts.iter().any(|t| t.contains("failsafe")), "{texts:?}");
}

/// The roll/pitch torque of the point arm at each commanded pose from log record `from` on.
fn commanded_torques(rig: &Rig, from: usize) -> Vec<Vector3<f64>> {
    let g = Vector3::new(0.0, 0.0, 9.81);
    rig.logs[from..]
        .iter()
        .map(|r| PointArm.torque(&r.q_cmd.unwrap(), 0.0, &g))
        .collect()
}

/// A rig swinging against a roll/pitch disturbance for 8 s.
fn swinging_rig() -> Rig {
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    rig.tau_lum = Vector3::new(0.3, -0.5, 0.0);
    rig.set_param("AADC_ENABLE", 1.0, false);
    rig.run(8.0);
    rig
}

#[test]
fn disabled_in_flight_the_arm_goes_home_at_the_torque_rate() {
    let mut rig = swinging_rig();
    let s = rig.core.settings.clone();
    assert_eq!(rig.core.state(), SupervisorState::Active);
    let start = rig.logs.len() - 1;
    rig.set_param("AADC_ENABLE", 0.0, false);
    rig.run(20.0);
    assert_eq!(rig.core.state(), SupervisorState::Idle);
    let torques = commanded_torques(&rig, start);
    for w in torques.windows(2) {
        let change = safety::tilt_torque_change_nm(&w[1], &w[0]);
        assert!(
            change <= s.stand_down_torque_rate_nm_s * 0.01 + 1e-9,
            "{change} N·m in one cycle"
        );
    }
    // About 0.58 N·m from the swing's pose to home's: more than 5 s at 0.1 N·m/s.
    let gap = safety::tilt_torque_change_nm(&torques[0], torques.last().unwrap());
    assert!(gap > 0.4, "{gap} N·m");
    assert!(rig.at_home());
}

#[test]
fn in_failsafe_the_arm_goes_home_gently_but_within_bounded_time() {
    let mut rig = swinging_rig();
    let s = rig.core.settings.clone();
    let swung = rig.core.commanded_pose().unwrap();
    rig.autopilot_alive = false;
    rig.run(0.6);
    assert_eq!(rig.core.state(), SupervisorState::Failsafe);
    let start = rig.logs.len() - 1;
    let floor = 0.5 * s.return_speed_rad_s;
    let longest = swung
        .iter()
        .zip(&s.home_pose)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    rig.run(longest / floor + 0.1);
    assert!(rig.at_home(), "not home after {:.1} s", longest / floor);
    let poses: Vec<[f64; 4]> = rig.logs[start..].iter().map(|r| r.q_cmd.unwrap()).collect();
    let mut torque_bound = false;
    for w in poses.windows(2) {
        if w[0] == s.home_pose {
            break;
        }
        let step = safety::max_joint_gap(&w[0], &w[1]);
        assert!(step <= s.return_speed_rad_s * 0.01 + 1e-12, "{step} rad");
        let arrived = w[1] == s.home_pose;
        assert!(arrived || step >= floor * 0.01 - 1e-12, "{step} rad");
        // Slower than the return speed somewhere: the torque's rate set the pace.
        torque_bound |= !arrived && step < s.return_speed_rad_s * 0.01 - 1e-9;
    }
    assert!(torque_bound, "never slowed for the torque");
}
