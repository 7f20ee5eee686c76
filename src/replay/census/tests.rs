use mavlink::dialects::ardupilotmega::{
    ATTITUDE_DATA, ATTITUDE_QUATERNION_DATA, HEARTBEAT_DATA, SERVO_OUTPUT_RAW_DATA,
};
use mavlink::{MavHeader, MavlinkVersion, MessageData as _};

use super::*;
use crate::config::{Config, TorqueSource};

fn frame(t_ms: u64, system: u8, component: u8, message: MavMessage) -> Frame {
    Frame {
        unix_us: 1_700_000_000_000_000 + 1000 * t_ms,
        offset: 0,
        version: MavlinkVersion::V2,
        header: MavHeader {
            system_id: u32::from(system),
            component_id: component,
            sequence: 0,
        },
        message,
        signed: false,
    }
}

fn heartbeat(mavtype: MavType, autopilot: MavAutopilot) -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        mavtype,
        autopilot,
        ..Default::default()
    })
}

/// ArduPilot as a ground station's link hears it (ATTITUDE, SERVO_OUTPUT_RAW), and the GCS.
fn ardupilot_gcs_link() -> Vec<Frame> {
    let ap = heartbeat(
        MavType::MAV_TYPE_HEXAROTOR,
        MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
    );
    let gcs = heartbeat(MavType::MAV_TYPE_GCS, MavAutopilot::MAV_AUTOPILOT_INVALID);
    let mut frames = vec![frame(0, 1, 1, ap.clone()), frame(5, 255, 190, gcs)];
    for k in 0..10 {
        frames.push(frame(
            10 + 100 * k,
            1,
            1,
            MavMessage::ATTITUDE(ATTITUDE_DATA::default()),
        ));
        frames.push(frame(
            20 + 100 * k,
            1,
            1,
            MavMessage::SERVO_OUTPUT_RAW(SERVO_OUTPUT_RAW_DATA::default()),
        ));
    }
    frames.push(frame(1000, 1, 1, ap));
    frames
}

#[test]
fn every_sender_is_counted_by_message_with_its_span() {
    let s = of(&ardupilot_gcs_link());
    assert_eq!(s.len(), 2);
    assert_eq!((s[0].system, s[0].component), (1, 1));
    assert_eq!(s[0].frames(), 22);
    assert_eq!(s[0].count_of(&[ATTITUDE_DATA::ID]), 10);
    assert_eq!(
        s[0].count_of(&[ATTITUDE_DATA::ID, SERVO_OUTPUT_RAW_DATA::ID]),
        20
    );
    assert_eq!(s[0].last_unix_us - s[0].first_unix_us, 1_000_000);
    let spans = s[0].message_spans();
    let attitude = spans.iter().find(|e| e.0 == "ATTITUDE").unwrap();
    assert_eq!((attitude.1, attitude.3 - attitude.2), (10, 900_000));
    assert_eq!(
        s[0].who(),
        "1/1 (MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_TYPE_HEXAROTOR)"
    );
    assert_eq!(s[1].who(), "255/190 (MAV_TYPE_GCS)");
    assert_eq!(s[1].frames(), 1);
}

#[test]
fn a_recording_without_the_needed_streams_says_which_what_came_instead_and_the_fix() {
    let frames = ardupilot_gcs_link();
    let settings = CoreSettings::from_config(&Config::default()).unwrap();
    let why = missing_inputs(&of(&frames), (1, 1), &settings, "qgc.tlog").unwrap();
    assert!(
        why.starts_with(
            "qgc.tlog: cannot drive the daemon: no ATTITUDE_QUATERNION from autopilot 1/1 \
             (MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_TYPE_HEXAROTOR): the daemon asks for it at 100 Hz \
             (mavlink.attitude_hz)"
        ),
        "{why}"
    );
    assert!(
        why.contains("no ACTUATOR_OUTPUT_STATUS from autopilot 1/1"),
        "{why}"
    );
    assert!(
        why.contains("it sent SERVO_OUTPUT_RAW (mavlink.torque_source = \"servo_output_raw\")"),
        "{why}"
    );
    assert!(
        why.contains("\n  255/190 (MAV_TYPE_GCS): HEARTBEAT ×1"),
        "{why}"
    );
    // With the streams it needs, nothing is missing.
    let mut frames = frames;
    frames.push(frame(
        1100,
        1,
        1,
        MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA::default()),
    ));
    let mut config = Config::default();
    config.mavlink.torque_source = TorqueSource::ServoOutputRaw;
    let settings = CoreSettings::from_config(&config).unwrap();
    assert_eq!(missing_inputs(&of(&frames), (1, 1), &settings, "t"), None);
}

#[test]
fn other_vehicles_on_the_link_are_named_by_the_daemons_rule() {
    let mut frames = ardupilot_gcs_link();
    let px4 = heartbeat(MavType::MAV_TYPE_QUADROTOR, MavAutopilot::MAV_AUTOPILOT_PX4);
    frames.push(frame(1200, 2, 1, px4));
    let gimbal = heartbeat(
        MavType::MAV_TYPE_GIMBAL,
        MavAutopilot::MAV_AUTOPILOT_INVALID,
    );
    frames.push(frame(1300, 1, 154, gimbal));
    let sources = of(&frames);
    let others: Vec<String> = other_autopilots(&sources, (1, 1))
        .iter()
        .map(|s| s.who())
        .collect();
    assert_eq!(others, ["2/1 (MAV_AUTOPILOT_PX4, MAV_TYPE_QUADROTOR)"]);
    assert_eq!(
        other_autopilots(&sources, (2, 1))[0].who(),
        sources[0].who()
    );
}
