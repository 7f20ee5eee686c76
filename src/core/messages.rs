//! Builders for the MAVLink messages the daemon sends, and for the gripper command it obeys
//! (which the simulation's ground station and the tests send).

use mavlink::dialects::ardupilotmega::{
    COMMAND_ACK_DATA, COMMAND_LONG_DATA, DEBUG_VECT_DATA, FILE_TRANSFER_PROTOCOL_DATA,
    HEARTBEAT_DATA, MavAutopilot, MavCmd, MavLandedState, MavMessage, MavModeFlag, MavParamType,
    MavResult, MavSeverity, MavState, MavType, NAMED_VALUE_FLOAT_DATA, PARAM_VALUE_DATA,
    STATUSTEXT_DATA,
};
use nalgebra::Vector3;

use super::interface::SupervisorState;
use super::params::PARAMS;

pub fn heartbeat(state: SupervisorState) -> MavMessage {
    let system_status = match state {
        SupervisorState::Idle => MavState::MAV_STATE_STANDBY,
        SupervisorState::Active => MavState::MAV_STATE_ACTIVE,
        SupervisorState::Failsafe | SupervisorState::Fault => MavState::MAV_STATE_CRITICAL,
    };
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status,
        mavlink_version: 3,
    })
}

/// What the swing makes of a new landed state (`in_air` as [`super::link::Autopilot::in_air`]
/// gives it), to say in a STATUSTEXT.
pub fn landed_state_text(in_air: Option<bool>, state: MavLandedState) -> &'static str {
    match (in_air, state) {
        (Some(true), _) => "AADC: in the air, the swing may run",
        (None, _) => "AADC: landed state unknown, armed is enough",
        (_, MavLandedState::MAV_LANDED_STATE_TAKEOFF) => "AADC: taking off, the swing waits",
        (_, MavLandedState::MAV_LANDED_STATE_LANDING) => "AADC: landing, the swing waits",
        _ => "AADC: on the ground, the swing waits",
    }
}

/// STATUSTEXT, cut to the 50 characters one message carries.
pub fn status_text(severity: MavSeverity, text: &str) -> MavMessage {
    let mut bytes = [0u8; 50];
    let mut end = text.len().min(50);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    bytes[..end].copy_from_slice(&text.as_bytes()[..end]);
    MavMessage::STATUSTEXT(STATUSTEXT_DATA {
        severity,
        text: bytes.into(),
        id: 0,
        chunk_seq: 0,
    })
}

pub fn param_value(index: usize, value: f32) -> MavMessage {
    MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
        param_value: value,
        param_count: PARAMS.len() as u16,
        param_index: index as u16,
        param_id: PARAMS[index].name.into(),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    })
}

pub fn command_ack(
    command: MavCmd,
    result: MavResult,
    target_system: u8,
    target_component: u8,
) -> MavMessage {
    MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command,
        result,
        progress: 0,
        result_param2: 0,
        target_system,
        target_component,
    })
}

/// MAVLink FTP (FILE_TRANSFER_PROTOCOL's payload): the opcodes and errors the daemon answers
/// with, and where the header's fields sit.
mod ftp {
    pub const TERMINATE_SESSION: u8 = 1;
    pub const RESET_SESSIONS: u8 = 2;
    pub const LIST_DIRECTORY: u8 = 3;
    pub const OPEN_FILE_RO: u8 = 4;
    pub const READ_FILE: u8 = 5;
    pub const WRITE_FILE: u8 = 7;
    pub const REMOVE_FILE: u8 = 8;
    pub const REMOVE_DIRECTORY: u8 = 10;
    pub const CALC_FILE_CRC32: u8 = 14;
    pub const BURST_READ_FILE: u8 = 15;
    pub const LIST_DIRECTORY_WITH_TIME: u8 = 16;
    pub const ACK: u8 = 128;
    pub const NAK: u8 = 129;
    pub const ERR_INVALID_SESSION: u8 = 4;
    pub const ERR_UNKNOWN_COMMAND: u8 = 7;
    pub const ERR_FILE_NOT_FOUND: u8 = 10;
    /// Byte offsets: seq (u16 LE), session, opcode, size, req_opcode; data from 12.
    pub const SEQ: usize = 0;
    pub const SESSION: usize = 2;
    pub const OPCODE: usize = 3;
    pub const SIZE: usize = 4;
    pub const REQ_OPCODE: usize = 5;
    pub const DATA: usize = 12;
}

/// The answer to a MAVLink FTP request, to `(target_system, target_component)`. The daemon
/// keeps no files: resetting or ending sessions is acknowledged (there are none), a request
/// naming a path is refused as FileNotFound, one naming a session as InvalidSession, anything
/// else as UnknownCommand. A ground station that tries FTP first (MAVProxy's parameter
/// download, `@PARAM/param.pck`) then falls back at once instead of waiting out its retries.
pub fn ftp_reply(request: &[u8; 251], (target_system, target_component): (u8, u8)) -> MavMessage {
    use ftp::*;
    let opcode = request[OPCODE];
    let mut payload = [0u8; 251];
    let seq = u16::from_le_bytes([request[SEQ], request[SEQ + 1]]).wrapping_add(1);
    payload[SEQ..SEQ + 2].copy_from_slice(&seq.to_le_bytes());
    payload[SESSION] = request[SESSION];
    payload[REQ_OPCODE] = opcode;
    let error = match opcode {
        TERMINATE_SESSION | RESET_SESSIONS => None,
        LIST_DIRECTORY
        | OPEN_FILE_RO
        | REMOVE_FILE
        | REMOVE_DIRECTORY
        | CALC_FILE_CRC32
        | LIST_DIRECTORY_WITH_TIME => Some(ERR_FILE_NOT_FOUND),
        READ_FILE | WRITE_FILE | BURST_READ_FILE => Some(ERR_INVALID_SESSION),
        _ => Some(ERR_UNKNOWN_COMMAND),
    };
    match error {
        None => payload[OPCODE] = ACK,
        Some(code) => {
            payload[OPCODE] = NAK;
            payload[SIZE] = 1;
            payload[DATA] = code;
        }
    }
    MavMessage::FILE_TRANSFER_PROTOCOL(FILE_TRANSFER_PROTOCOL_DATA {
        target_network: 0,
        target_system,
        target_component,
        payload,
    })
}

/// MAV_CMD_DO_GRIPPER to release the payload: param1 the gripper instance (1), param2 the
/// action (0 = release; [`crate::core::Core`] also takes 1 = grab).
pub fn gripper_release(target_system: u8, target_component: u8) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        command: MavCmd::MAV_CMD_DO_GRIPPER,
        param1: 1.0,
        param2: 0.0,
        target_system,
        target_component,
        ..Default::default()
    })
}

/// MAV_CMD_SET_MESSAGE_INTERVAL for `message_id` at `rate_hz`.
pub fn set_message_interval(
    message_id: u32,
    rate_hz: f64,
    target_system: u8,
    target_component: u8,
) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: message_id as f32,
        param2: (1e6 / rate_hz) as f32,
        param3: 0.0,
        param4: 0.0,
        param5: 0.0,
        param6: 0.0,
        param7: 0.0,
        command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        target_system,
        target_component,
        confirmation: 0,
    })
}

pub fn debug_vect(name: &str, time_usec: u64, v: &Vector3<f64>) -> MavMessage {
    MavMessage::DEBUG_VECT(DEBUG_VECT_DATA {
        time_usec,
        x: v.x as f32,
        y: v.y as f32,
        z: v.z as f32,
        name: name.into(),
    })
}

pub fn named_value_float(name: &str, time_boot_ms: u32, value: f32) -> MavMessage {
    MavMessage::NAMED_VALUE_FLOAT(NAMED_VALUE_FLOAT_DATA {
        time_boot_ms,
        value,
        name: name.into(),
    })
}

/// A fixed-size MAVLink name field as text (up to the first NUL).
pub fn name_of<const N: usize>(field: &mavlink::types::CharArray<N>) -> String {
    field.to_str().unwrap_or("").to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each kind of FTP request gets its answer: the opcode back (ACK or NAK), the error, the
    /// sequence one on (wrapping), the session and the request's opcode echoed.
    #[test]
    fn ftp_requests_are_answered_by_kind() {
        for (opcode, answer, error) in [
            (ftp::RESET_SESSIONS, ftp::ACK, None),
            (ftp::TERMINATE_SESSION, ftp::ACK, None),
            (ftp::OPEN_FILE_RO, ftp::NAK, Some(ftp::ERR_FILE_NOT_FOUND)),
            (ftp::LIST_DIRECTORY, ftp::NAK, Some(ftp::ERR_FILE_NOT_FOUND)),
            (ftp::READ_FILE, ftp::NAK, Some(ftp::ERR_INVALID_SESSION)),
            (
                ftp::BURST_READ_FILE,
                ftp::NAK,
                Some(ftp::ERR_INVALID_SESSION),
            ),
            (6, ftp::NAK, Some(ftp::ERR_UNKNOWN_COMMAND)), // CreateFile
        ] {
            let mut request = [0u8; 251];
            request[..6].copy_from_slice(&[0xff, 0xff, 9, opcode, 0, 0]);
            let MavMessage::FILE_TRANSFER_PROTOCOL(r) = ftp_reply(&request, (1, 255)) else {
                panic!("not an FTP message");
            };
            assert_eq!((r.target_system, r.target_component), (1, 255));
            let p = r.payload;
            assert_eq!(u16::from_le_bytes([p[0], p[1]]), 0, "seq wraps");
            assert_eq!((p[2], p[3], p[5]), (9, answer, opcode), "opcode {opcode}");
            match error {
                Some(e) => assert_eq!((p[4], p[12]), (1, e), "opcode {opcode}"),
                None => assert_eq!(p[4], 0, "opcode {opcode}"),
            }
        }
    }
}
