//! The MAVLink endpoint: heartbeats, stream requests, the parameter protocol, commands,
//! signing, telemetry.

use super::*;

#[test]
fn heartbeats_at_1_hz_and_streams_requested_from_the_learned_autopilot() {
    let mut rig = Rig::new(settings(TorqueSource::ServoOutputRaw));
    rig.autopilot_alive = false;
    rig.run(0.5);
    // Before any autopilot: heartbeats, but nobody to request streams from.
    let sent = rig.take_sent();
    assert!(
        sent.iter()
            .all(|m| !matches!(m, MavMessage::COMMAND_LONG(_)))
    );
    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        base_mode: MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED,
        mavtype: MavType::MAV_TYPE_HEXAROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
        ..Default::default()
    });
    rig.core
        .handle_mavlink(rig.t, &Rig::header(7, 1), &hb, false);
    rig.run(4.0);
    let sent = rig.take_sent();
    let heartbeats: Vec<_> = sent
        .iter()
        .filter_map(|m| match m {
            MavMessage::HEARTBEAT(h) => Some(h),
            _ => None,
        })
        .collect();
    assert_eq!(heartbeats.len(), 4, "4 s at 1 Hz");
    assert!(
        heartbeats
            .iter()
            .all(|h| h.mavtype == MavType::MAV_TYPE_ONBOARD_CONTROLLER
                && h.autopilot == MavAutopilot::MAV_AUTOPILOT_INVALID
                && h.system_status == MavState::MAV_STATE_STANDBY)
    );
    assert_eq!(rig.core.mav_header().system_id, 7);
    assert_eq!(rig.core.mav_header().component_id, 191);
    let requests: Vec<(f32, f32, u8)> = sent
        .iter()
        .filter_map(|m| match m {
            MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
                Some((c.param1, c.param2, c.target_system))
            }
            _ => None,
        })
        .collect();
    // The streams never come (autopilot_alive is false): re-requested every 2 s.
    for id in [31.0, 36.0] {
        let n = requests
            .iter()
            .filter(|r| r.0 == id && r.1 == 10_000.0 && r.2 == 7)
            .count();
        assert_eq!(n, 2, "message {id}: {requests:?}");
    }
}

/// With `mavlink.system_id = 0` the daemon follows the first autopilot it hears; a second
/// autopilot on the link changes nothing: not our system id, not the streams' target, not the
/// data the cycle uses (when the first one stops, its data is lost though the second's goes on).
#[test]
fn the_first_autopilot_heard_is_followed_and_a_second_one_is_ignored() {
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    rig.set_param("AADC_ENABLE", 1.0, false);
    rig.run(2.0);
    assert_eq!(rig.core.state(), SupervisorState::Active);
    assert_eq!(rig.core.autopilot_id(), Some((AP_SYS, AP_COMP)));
    rig.take_sent();
    let other = Rig::header(AP_SYS + 8, AP_COMP);
    let second = |rig: &mut Rig| {
        let hb = rig.heartbeat();
        let act = rig.actuator_status();
        let att = rig.attitude();
        for msg in [hb, act, att] {
            rig.core.handle_mavlink(rig.t, &other, &msg, false);
        }
    };
    for _ in 0..100 {
        second(&mut rig);
        rig.run(0.01);
    }
    assert_eq!(rig.core.autopilot_id(), Some((AP_SYS, AP_COMP)));
    assert_eq!(rig.core.mav_header().system_id, u32::from(AP_SYS));
    let sent = rig.take_sent();
    assert!(
        sent.iter()
            .all(|m| !matches!(m, MavMessage::COMMAND_LONG(c) if c.target_system != AP_SYS)),
        "a request to the second autopilot: {sent:?}"
    );
    // The first autopilot goes quiet; the second's heartbeat and data do not stand in for it.
    rig.autopilot_alive = false;
    for _ in 0..300 {
        second(&mut rig);
        rig.run(0.01);
    }
    assert_eq!(rig.core.state(), SupervisorState::Failsafe);
    assert_eq!(rig.core.autopilot_id(), Some((AP_SYS, AP_COMP)));
}

#[test]
fn parameters_list_read_set_and_refuse_out_of_range() {
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    rig.run(0.1);
    rig.take_sent();
    rig.send_from_gcs(
        MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
            target_system: AP_SYS,
            target_component: 191,
        }),
        false,
    );
    let list = param_values(&rig.take_sent());
    let names: Vec<&str> = list.iter().map(|p| p.0.as_str()).collect();
    assert_eq!(names, PARAMS.map(|p| p.name), "the table, in its order");
    assert!(
        list.iter()
            .enumerate()
            .all(|(i, p)| p.2 as usize == i && p.3 as usize == PARAMS.len())
    );
    assert_eq!(list[0].1, 0.0, "AADC_ENABLE starts at the configured 0");
    assert_eq!(list[2].1, 8.0);

    rig.send_from_gcs(
        MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
            param_index: -1,
            target_system: AP_SYS,
            target_component: 191,
            param_id: "AADC_W1".into(),
        }),
        false,
    );
    assert_eq!(
        param_values(&rig.take_sent()),
        vec![("AADC_W1".to_string(), 3.0, 4, PARAMS.len() as u16)]
    );

    rig.set_param("AADC_ESO_W_P", 20.0, false);
    assert_eq!(param_values(&rig.take_sent())[0].1, 20.0);
    assert_eq!(rig.core.control.eso.bandwidth(), [8.0, 20.0, 2.0]);

    rig.set_param("AADC_ESO_W_P", 1000.0, false);
    let texts = rig.status_texts();
    let reply = param_values(&rig.take_sent());
    assert_eq!(
        reply[0].1, 20.0,
        "refused: the reply carries the unchanged value"
    );
    assert!(
        texts
            .iter()
            .any(|t| t.contains("AADC_ESO_W_P") && t.contains("out of range")),
        "{texts:?}"
    );
    assert_eq!(rig.core.control.eso.bandwidth(), [8.0, 20.0, 2.0]);

    // A huge value's refusal still carries the reason and the range within one STATUSTEXT.
    rig.set_param("AADC_W1", 3.4e12, false);
    let texts = rig.status_texts();
    assert!(
        texts
            .iter()
            .any(|t| t == "AADC_W1 3.4e12 out of range [0.001, 1000]"),
        "{texts:?}"
    );
    rig.take_sent();

    // Addressed to another component: not ours to answer.
    rig.send_from_gcs(
        MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
            target_system: AP_SYS,
            target_component: 1,
        }),
        false,
    );
    assert!(param_values(&rig.take_sent()).is_empty());
}

#[test]
fn gripper_command_is_acked_moves_the_gripper_and_changes_the_model_load() {
    let mut s = settings(TorqueSource::ActuatorOutputStatus);
    s.load_kg = 0.4;
    s.load_held_at_start = true;
    let mut rig = Rig::new(s);
    assert_eq!(rig.core.load_kg() as f32, 0.4);
    rig.command(MavCmd::MAV_CMD_DO_GRIPPER, 0.0, 191, false);
    assert_eq!(
        acks(&rig.take_sent()),
        vec![(
            MavCmd::MAV_CMD_DO_GRIPPER,
            MavResult::MAV_RESULT_ACCEPTED,
            GCS_SYS,
            GCS_COMP
        )]
    );
    assert_eq!(rig.core.load_kg(), 0.0);
    let raw_open = interface::joint_to_raw(0.8, 1.0, 0.0);
    assert!(rig.servo_requests.contains(&ServoRequest::WriteGripper {
        id: 15,
        raw: raw_open
    }));
    rig.command(MavCmd::MAV_CMD_DO_GRIPPER, 1.0, 191, false);
    assert_eq!(acks(&rig.take_sent())[0].1, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(rig.core.load_kg() as f32, 0.4);
    rig.command(MavCmd::MAV_CMD_DO_GRIPPER, 7.0, 191, false);
    assert_eq!(acks(&rig.take_sent())[0].1, MavResult::MAV_RESULT_DENIED);
}

#[test]
fn unknown_commands_get_unsupported_and_broadcast_ones_no_answer() {
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    rig.command(MavCmd::MAV_CMD_DO_SET_SERVO, 0.0, 191, false);
    assert_eq!(
        acks(&rig.take_sent())[0].1,
        MavResult::MAV_RESULT_UNSUPPORTED
    );
    rig.command(MavCmd::MAV_CMD_DO_SET_SERVO, 0.0, 0, false);
    assert!(acks(&rig.take_sent()).is_empty());
    rig.command(MavCmd::MAV_CMD_DO_GRIPPER, 0.0, 0, false);
    assert_eq!(acks(&rig.take_sent())[0].1, MavResult::MAV_RESULT_ACCEPTED);
}

#[test]
fn with_signing_required_unsigned_sets_and_commands_are_refused() {
    let mut s = settings(TorqueSource::ActuatorOutputStatus);
    s.require_signed = true;
    let mut rig = Rig::new(s);
    rig.set_param("AADC_ENABLE", 1.0, false);
    assert_eq!(param_values(&rig.take_sent())[0].1, 0.0);
    assert!(!rig.core.params().enabled());
    rig.command(MavCmd::MAV_CMD_DO_GRIPPER, 0.0, 191, false);
    assert_eq!(acks(&rig.take_sent())[0].1, MavResult::MAV_RESULT_DENIED);
    assert_eq!(rig.core.counters().refused_unsigned, 2);
    rig.set_param("AADC_ENABLE", 1.0, true);
    assert_eq!(param_values(&rig.take_sent())[0].1, 1.0);
    assert!(rig.core.params().enabled());
}

#[test]
fn telemetry_at_20_hz_with_the_interface_names() {
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    rig.run(1.0);
    rig.take_sent();
    rig.run(2.0);
    let sent = rig.take_sent();
    let count = |name: &str| {
        sent.iter()
            .filter(|m| match m {
                MavMessage::DEBUG_VECT(d) => messages::name_of(&d.name) == name,
                MavMessage::NAMED_VALUE_FLOAT(n) => messages::name_of(&n.name) == name,
                _ => false,
            })
            .count()
    };
    for name in ["TAU_LUM", "TAU_CMD", "AADC_US", "AADC_STATE", "AADC_SWARN"] {
        assert!((39..=41).contains(&count(name)), "{name}: {}", count(name));
    }
}
