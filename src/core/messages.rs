//! Builders for the MAVLink messages the daemon sends, and for the gripper command it obeys
//! (which the simulation's ground station and the tests send).

use mavlink::dialects::ardupilotmega::{
    COMMAND_ACK_DATA, COMMAND_LONG_DATA, DEBUG_VECT_DATA, HEARTBEAT_DATA, MavAutopilot, MavCmd,
    MavMessage, MavModeFlag, MavParamType, MavResult, MavSeverity, MavState, MavType,
    NAMED_VALUE_FLOAT_DATA, PARAM_VALUE_DATA, STATUSTEXT_DATA,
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
