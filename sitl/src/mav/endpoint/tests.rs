use super::*;
use crate::mav::personality::{AutopilotKind, Personality};
use std::collections::HashMap;

fn snapshot(t: f64) -> Snapshot {
    Snapshot {
        time_s: t,
        position: V3::new(0.1, -0.2, -5.0),
        velocity: V3::new(0.01, 0.02, -0.03),
        attitude: UnitQuaternion::from_euler_angles(0.05, -0.1, 0.3),
        gyro: V3::new(0.01, -0.02, 0.03),
        accel: V3::new(0.0, 0.0, -9.81),
        // Eight slots: a hexarotor reports the first six, an octorotor all.
        rotor_cmd: [550.0, 660.0, 770.0, 880.0, 990.0, 1100.0, 440.0, 330.0],
        rotor_speed: [500.0, 600.0, 700.0, 800.0, 900.0, 1000.0, 400.0, 300.0],
        max_rotor_speed: 1100.0,
        rotor_power_w: [10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0],
    }
}

/// Runs the endpoint at 1 kHz over [t0, t1) and decodes everything it sends.
fn run(ep: &mut Endpoint, t0: f64, t1: f64) -> Vec<(Link, MavHeader, MavMessage)> {
    let mut out = Vec::new();
    let mut k = 0;
    loop {
        let t = t0 + k as f64 * 1e-3;
        if t >= t1 - 1e-9 {
            break;
        }
        if ep.due(t) {
            let mut bytes = Vec::new();
            ep.poll(&snapshot(t), &mut bytes);
            for (link, b) in bytes {
                for (h, m) in frame::decode(&b) {
                    out.push((link, h, m));
                }
            }
        }
        k += 1;
    }
    out
}

fn counts(msgs: &[(Link, MavHeader, MavMessage)]) -> HashMap<(Link, u32), usize> {
    let mut c = HashMap::new();
    for (l, _, m) in msgs {
        *c.entry((*l, mavlink::Message::message_id(m))).or_default() += 1;
    }
    c
}

fn command(target_comp: u8, cmd: apm::MavCmd, p1: f32, p2: f32) -> Vec<u8> {
    let msg = MavMessage::COMMAND_LONG(apm::COMMAND_LONG_DATA {
        param1: p1,
        param2: p2,
        command: cmd,
        target_system: 1,
        target_component: target_comp,
        ..Default::default()
    });
    frame::encode(
        MavHeader {
            system_id: 1,
            component_id: 191,
            sequence: 0,
        },
        &msg,
    )
}

#[test]
fn default_streams_at_px4_onboard_rates_on_both_links() {
    let mut ep = Endpoint::new(1);
    let c = counts(&run(&mut ep, 0.0, 2.0));
    for link in Link::ALL {
        use mavlink::MessageData;
        for (id, per_2s) in [
            (apm::HEARTBEAT_DATA::ID, 2),
            (apm::ATTITUDE_DATA::ID, 200),
            (apm::ATTITUDE_QUATERNION_DATA::ID, 100),
            (apm::HIGHRES_IMU_DATA::ID, 100),
            (apm::LOCAL_POSITION_NED_DATA::ID, 60),
            (apm::ACTUATOR_OUTPUT_STATUS_DATA::ID, 100),
            (apm::SERVO_OUTPUT_RAW_DATA::ID, 20),
        ] {
            let n = c.get(&(link, id)).copied().unwrap_or(0);
            assert!(n.abs_diff(per_2s) <= 1, "{link:?} msg {id}: {n}");
        }
        // Six ESCs: two ESC_STATUS messages per period.
        assert_eq!(c[&(link, apm::ESC_STATUS_DATA::ID)], 40);
    }
}

#[test]
fn fields_carry_the_motor_outputs_and_armed_hexarotor() {
    let mut ep = Endpoint::new(1);
    let msgs = run(&mut ep, 0.0, 0.11);
    let mut esc_seen = 0;
    for (_, h, m) in &msgs {
        assert_eq!((h.system_id, h.component_id), (1, 1));
        match m {
            MavMessage::HEARTBEAT(hb) => {
                assert_eq!(hb.mavtype, apm::MavType::MAV_TYPE_HEXAROTOR);
                assert_eq!(hb.autopilot, apm::MavAutopilot::MAV_AUTOPILOT_PX4);
                assert!(
                    hb.base_mode
                        .contains(apm::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED)
                );
            }
            MavMessage::ACTUATOR_OUTPUT_STATUS(a) => {
                // PX4: the channels' pulses in µs, `active` the number of outputs.
                assert_eq!(a.active, 6);
                assert!((a.actuator[0] - 1500.0).abs() < 1e-3, "{}", a.actuator[0]);
                assert!((a.actuator[5] - 2000.0).abs() < 1e-3 && a.actuator[6] == 0.0);
            }
            MavMessage::SERVO_OUTPUT_RAW(s) => {
                assert_eq!(
                    (s.servo1_raw, s.servo4_raw, s.servo6_raw, s.servo7_raw),
                    (1500, 1800, 2000, 0)
                );
            }
            MavMessage::ESC_STATUS(e) => {
                esc_seen += 1;
                let first = if e.index == 0 { 500.0 } else { 900.0 };
                assert_eq!(
                    e.rpm[0],
                    (first * 60.0 / std::f64::consts::TAU).round() as i32
                );
                if e.index == 4 {
                    assert_eq!(e.rpm[2], 0);
                }
            }
            MavMessage::ATTITUDE(a) => {
                assert!((a.roll - 0.05).abs() < 1e-6 && (a.yaw - 0.3).abs() < 1e-6);
                assert!((a.pitchspeed + 0.02).abs() < 1e-7);
            }
            MavMessage::LOCAL_POSITION_NED(p) => assert!((p.z + 5.0).abs() < 1e-6),
            _ => {}
        }
    }
    assert!(esc_seen >= 2);
}

/// What one 0.11 s run of a PX4 endpoint of `motors` motors on outputs 1..=motors sends:
/// (heartbeat types, ACTUATOR_OUTPUT_STATUS, SERVO_OUTPUT_RAW, ESC_STATUS).
#[allow(clippy::type_complexity)]
fn outputs_of(
    motors: usize,
) -> (
    Vec<apm::MavType>,
    Vec<apm::ACTUATOR_OUTPUT_STATUS_DATA>,
    Vec<apm::SERVO_OUTPUT_RAW_DATA>,
    Vec<apm::ESC_STATUS_DATA>,
) {
    let p = Personality::new(AutopilotKind::Px4, motors);
    let mut ep = Endpoint::with_personality(1, p).unwrap();
    let (mut hb, mut aos, mut raw, mut esc) = (vec![], vec![], vec![], vec![]);
    for (l, _, m) in run(&mut ep, 0.0, 0.11) {
        if l != Link::Onboard {
            continue;
        }
        match m {
            MavMessage::HEARTBEAT(h) => hb.push(h.mavtype),
            MavMessage::ACTUATOR_OUTPUT_STATUS(a) => aos.push(a),
            MavMessage::SERVO_OUTPUT_RAW(s) => raw.push(s),
            MavMessage::ESC_STATUS(e) => esc.push(e),
            _ => {}
        }
    }
    (hb, aos, raw, esc)
}

#[test]
fn a_quad_and_an_octorotor_report_exactly_their_motors() {
    let (hb, aos, raw, esc) = outputs_of(4);
    assert_eq!(hb, [apm::MavType::MAV_TYPE_QUADROTOR]);
    for a in &aos {
        assert_eq!(a.active, 4);
        assert!(a.actuator[..4].iter().all(|&us| us >= 1000.0));
        assert!(a.actuator[4..].iter().all(|&us| us == 0.0));
    }
    let s = &raw[0];
    assert_eq!(
        (s.servo4_raw, s.servo5_raw, s.servo6_raw),
        (1800, 0, 0),
        "outputs 5 and 6 drive nothing on a quad"
    );
    // Four ESCs: one ESC_STATUS per period, all four slots motors.
    assert!(
        esc.iter()
            .all(|e| e.index == 0 && e.rpm.iter().all(|&r| r > 0))
    );

    let (hb, aos, raw, esc) = outputs_of(8);
    assert_eq!(hb, [apm::MavType::MAV_TYPE_OCTOROTOR]);
    assert!(aos.iter().all(|a| a.active == 8));
    // Motor 8's command 330 rad/s is 0.3 of full speed: 1300 µs on output 8.
    assert!(
        (aos[0].actuator[7] - 1300.0).abs() < 1e-3,
        "{}",
        aos[0].actuator[7]
    );
    assert_eq!(
        (raw[0].servo7_raw, raw[0].servo8_raw, raw[0].servo9_raw),
        (1400, 1300, 0)
    );
    let second = esc.iter().find(|e| e.index == 4).unwrap();
    assert_eq!(
        second.rpm[3],
        (300.0 * 60.0 / std::f64::consts::TAU).round() as i32
    );
}

#[test]
fn set_message_interval_is_acknowledged_and_applies_to_its_link() {
    let mut ep = Endpoint::new(1);
    ep.receive(
        Link::Onboard,
        &command(1, apm::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, 30.0, 20_000.0),
        0.0,
    );
    ep.receive(
        Link::Onboard,
        &command(1, apm::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, 36.0, -1.0),
        0.0,
    );
    ep.receive(
        Link::Onboard,
        &command(
            1,
            apm::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            12345.0,
            1000.0,
        ),
        0.0,
    );
    let msgs = run(&mut ep, 0.0, 1.0);
    let acks: Vec<_> = msgs
        .iter()
        .filter_map(|(l, _, m)| match m {
            MavMessage::COMMAND_ACK(a) => Some((*l, a.result, a.target_component)),
            _ => None,
        })
        .collect();
    use apm::MavResult::*;
    assert_eq!(
        acks,
        vec![
            (Link::Onboard, MAV_RESULT_ACCEPTED, 191),
            (Link::Onboard, MAV_RESULT_ACCEPTED, 191),
            (Link::Onboard, MAV_RESULT_DENIED, 191)
        ]
    );
    let c = counts(&msgs);
    assert!(c[&(Link::Onboard, 30)].abs_diff(50) <= 1);
    assert!(c[&(Link::Gcs, 30)].abs_diff(100) <= 1);
    assert_eq!(c.get(&(Link::Onboard, 36)), None);
    // The command addressed to the autopilot alone is not forwarded.
    assert!(
        !msgs
            .iter()
            .any(|(l, _, m)| *l == Link::Gcs && matches!(m, MavMessage::COMMAND_LONG(_)))
    );
}

#[test]
fn messages_for_other_components_are_forwarded_raw() {
    let mut ep = Endpoint::new(1);
    // GCS → daemon (component 191): forwarded to the onboard link untouched, not acked.
    let to_daemon = command(191, apm::MavCmd::MAV_CMD_DO_GRIPPER, 1.0, 0.0);
    ep.receive(Link::Gcs, &to_daemon, 0.0);
    let mut out = Vec::new();
    ep.poll(&snapshot(0.0), &mut out);
    assert!(
        out.iter()
            .any(|(l, b)| *l == Link::Onboard && *b == to_daemon)
    );
    assert!(
        !out.iter()
            .flat_map(|(_, b)| frame::decode(b))
            .any(|(_, m)| matches!(m, MavMessage::COMMAND_ACK(_)))
    );
    // A broadcast from the daemon (heartbeat) reaches the GCS.
    let hb = frame::encode(
        MavHeader {
            system_id: 1,
            component_id: 191,
            sequence: 4,
        },
        &MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA::default()),
    );
    ep.receive(Link::Onboard, &hb, 0.0005);
    let mut out = Vec::new();
    ep.poll(&snapshot(0.001), &mut out);
    assert!(out.iter().any(|(l, b)| *l == Link::Gcs && *b == hb));
    // Unknown commands for the autopilot get UNSUPPORTED.
    ep.receive(
        Link::Gcs,
        &command(1, apm::MavCmd::MAV_CMD_DO_GRIPPER, 1.0, 0.0),
        0.002,
    );
    let mut out = Vec::new();
    ep.poll(&snapshot(0.002), &mut out);
    let ack = out
        .iter()
        .filter(|(l, _)| *l == Link::Gcs)
        .flat_map(|(_, b)| frame::decode(b))
        .find_map(|(_, m)| match m {
            MavMessage::COMMAND_ACK(a) => Some(a.result),
            _ => None,
        });
    assert_eq!(ack, Some(apm::MavResult::MAV_RESULT_UNSUPPORTED));
}

#[test]
fn malformed_input_is_counted_and_the_endpoint_goes_on() {
    let mut ep = Endpoint::new(1);
    let good = command(1, apm::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, 30.0, 0.0);
    let mut bad = good.clone();
    bad[12] ^= 0xFF;
    ep.receive(Link::Gcs, &[0xFD, 1, 2, 3], 0.0);
    ep.receive(Link::Gcs, &bad, 0.0);
    ep.receive(Link::Gcs, &good[..good.len() - 3], 0.0);
    ep.receive(Link::Gcs, &good, 0.0);
    let s = ep.stats(Link::Gcs);
    assert_eq!(s.frames, 1);
    assert!(s.malformed >= 3, "{s:?}");
    let msgs = run(&mut ep, 0.0, 0.01);
    assert!(
        msgs.iter()
            .any(|(_, _, m)| matches!(m, MavMessage::COMMAND_ACK(_)))
    );
}

#[test]
fn a_silenced_link_sends_nothing_and_streams_can_be_set_directly() {
    let mut ep = Endpoint::new(1);
    ep.silence(Link::Gcs);
    assert!(ep.set_stream_interval(Link::Onboard, 30, Some(0.005), 0.0));
    assert!(!ep.set_stream_interval(Link::Onboard, 4242, Some(0.005), 0.0));
    let c = counts(&run(&mut ep, 0.0, 1.0));
    assert!(!c.keys().any(|(l, _)| *l == Link::Gcs));
    assert!(c[&(Link::Onboard, 30)].abs_diff(200) <= 1);
}

fn ardupilot_remapped() -> Endpoint {
    // Motors 1-6 on outputs 3-8, as a wiring that needed outputs 1-2 for something else.
    let mut p = Personality::new(AutopilotKind::ArduPilot, 6);
    for n in 1..=8 {
        let f = if n >= 3 { 30.0 + n as f64 } else { 0.0 };
        p.set(&format!("SERVO{n}_FUNCTION"), f).unwrap();
    }
    Endpoint::with_personality(1, p).unwrap()
}

#[test]
fn ardupilot_sends_servo_output_raw_and_esc_telemetry_by_output_channel_only() {
    let mut ep = ardupilot_remapped();
    let msgs = run(&mut ep, 0.0, 1.0);
    let c = counts(&msgs);
    use mavlink::MessageData;
    for absent in [
        apm::ACTUATOR_OUTPUT_STATUS_DATA::ID,
        apm::ESC_STATUS_DATA::ID,
    ] {
        assert!(!c.contains_key(&(Link::Onboard, absent)), "{absent}");
    }
    let (mut raw, mut tlm14, mut tlm58) = (0, 0, 0);
    let p = ep.personality().clone();
    for (_, _, m) in &msgs {
        match m {
            MavMessage::HEARTBEAT(hb) => {
                assert_eq!(hb.autopilot, apm::MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA)
            }
            MavMessage::SERVO_OUTPUT_RAW(s) => {
                raw += 1;
                assert_eq!(
                    (s.port, s.servo1_raw, s.servo2_raw, s.servo9_raw),
                    (0, 0, 0, 0)
                );
                // Motor 1 (550 of 1100 rad/s: a quarter of full thrust) on output 3.
                let want = p.pulse_us(2, 0.25).round() as u16;
                assert_eq!(s.servo3_raw, want);
                assert_eq!(s.servo8_raw, p.pulse_us(7, 1.0).round() as u16);
                assert_eq!(s.servo8_raw, 1950, "full thrust is MOT_SPIN_MAX");
            }
            MavMessage::ESC_TELEMETRY_1_TO_4(e) => {
                tlm14 += 1;
                // Outputs 3 and 4 carry motors 1 and 2 (500, 600 rad/s actual).
                assert_eq!(e.rpm[..2], [0, 0]);
                assert_eq!(
                    e.rpm[2],
                    (500.0 * 60.0 / std::f64::consts::TAU).round() as u16
                );
                assert_eq!(
                    e.rpm[3],
                    (600.0 * 60.0 / std::f64::consts::TAU).round() as u16
                );
            }
            MavMessage::ESC_TELEMETRY_5_TO_8(e) => {
                tlm58 += 1;
                assert_eq!(
                    e.rpm[3],
                    (1000.0 * 60.0 / std::f64::consts::TAU).round() as u16
                );
            }
            MavMessage::ESC_TELEMETRY_9_TO_12(_) => panic!("no motor on outputs 9-12"),
            _ => {}
        }
    }
    assert!(
        raw >= 9 && tlm14 >= 9 && tlm58 == tlm14,
        "{raw} {tlm14} {tlm58}"
    );
}

#[test]
fn ardupilot_refuses_streams_it_does_not_have() {
    let mut ep = ardupilot_remapped();
    ep.receive(
        Link::Onboard,
        &command(
            1,
            apm::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            375.0,
            10_000.0,
        ),
        0.0,
    );
    let acks: Vec<_> = run(&mut ep, 0.0, 0.002)
        .into_iter()
        .filter_map(|(_, _, m)| match m {
            MavMessage::COMMAND_ACK(a) => Some(a.result),
            _ => None,
        })
        .collect();
    assert_eq!(acks, vec![apm::MavResult::MAV_RESULT_DENIED]);
}

fn param_request(index: i16, name: &str) -> Vec<u8> {
    frame::encode(
        MavHeader {
            system_id: 1,
            component_id: 191,
            sequence: 0,
        },
        &MavMessage::PARAM_REQUEST_READ(apm::PARAM_REQUEST_READ_DATA {
            param_index: index,
            target_system: 1,
            target_component: 1,
            param_id: name.into(),
        }),
    )
}

fn param_values(ep: &mut Endpoint) -> Vec<apm::PARAM_VALUE_DATA> {
    run(ep, 0.0, 0.002)
        .into_iter()
        .filter_map(|(l, _, m)| match m {
            MavMessage::PARAM_VALUE(p) if l == Link::Onboard => Some(p),
            _ => None,
        })
        .collect()
}

#[test]
fn parameters_are_read_by_name_index_and_list_in_each_autopilots_encoding() {
    let mut p = Personality::new(AutopilotKind::Px4, 6);
    p.set("THR_MDL_FAC", 0.4).unwrap();
    let mut ep = Endpoint::with_personality(1, p).unwrap();
    ep.receive(Link::Onboard, &param_request(-1, "PWM_MAIN_FUNC3"), 0.0);
    ep.receive(Link::Onboard, &param_request(-1, "THR_MDL_FAC"), 0.0);
    ep.receive(Link::Onboard, &param_request(-1, "NO_SUCH_PARAM"), 0.0);
    let got = param_values(&mut ep);
    assert_eq!(got.len(), 2);
    assert_eq!(got[0].param_id.to_str().unwrap(), "PWM_MAIN_FUNC3");
    assert_eq!(got[0].param_type, apm::MavParamType::MAV_PARAM_TYPE_INT32);
    // PX4 sends an integer's bytes in the float.
    assert_eq!(got[0].param_value.to_bits(), 103);
    assert!((got[1].param_value - 0.4).abs() < 1e-7);
    let index = got[1].param_index;
    ep.receive(Link::Onboard, &param_request(index as i16, ""), 0.0);
    assert_eq!(
        param_values(&mut ep)[0].param_id.to_str().unwrap(),
        "THR_MDL_FAC"
    );

    let mut ep = ardupilot_remapped();
    ep.receive(
        Link::Onboard,
        &frame::encode(
            MavHeader::default(),
            &MavMessage::PARAM_REQUEST_LIST(apm::PARAM_REQUEST_LIST_DATA {
                target_system: 1,
                target_component: 1,
            }),
        ),
        0.0,
    );
    let all = param_values(&mut ep);
    assert_eq!(all.len(), usize::from(all[0].param_count));
    let servo3 = all
        .iter()
        .find(|p| p.param_id.to_str().unwrap() == "SERVO3_FUNCTION")
        .unwrap();
    // ArduPilot casts: Motor1 = 33.
    assert_eq!(
        (servo3.param_value, servo3.param_type),
        (33.0, apm::MavParamType::MAV_PARAM_TYPE_INT16)
    );
}
