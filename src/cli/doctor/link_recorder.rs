//! Turns the messages heard on the autopilot link into a `LinkObservation`. Sans-IO: the
//! gatherer feeds it decoded messages with the time they arrived.

use mavlink::MavlinkVersion;
use mavlink::dialects::ardupilotmega::{
    MavCmd, MavLandedState, MavMessage, MavModeFlag, MavParamType, MavResult,
};

use super::observations::{
    Arrival, AutopilotHeartbeat, AutopilotKind, IntervalAnswer, LinkObservation, MotorSample,
    StreamObservation,
};
use crate::core::inputs::{self, MotorMap, MotorReader};

/// What the recorder is building.
#[derive(Debug)]
pub struct LinkRecorder {
    url: String,
    /// Our component id: acknowledgements for other components' requests are not ours.
    own_component: u8,
    torque_stream_id: u32,
    /// The daemon's own reading of the motor reports.
    motors: MotorReader,
    heartbeat: Option<AutopilotHeartbeat>,
    other_heartbeats: usize,
    mavlink1_frames: usize,
    /// Start of the measurement window, s; `None` until it opens.
    window_start_s: Option<f64>,
    streams: Vec<StreamObservation>,
    motor_samples: Vec<MotorSample>,
    /// The autopilot's parameters that answered PARAM_REQUEST_READ, decoded.
    params: Vec<(String, f64)>,
    landed_state: Option<MavLandedState>,
}

impl LinkRecorder {
    pub fn new(url: &str, own_component: u8, stream_ids: &[u32], motor_map: MotorMap) -> Self {
        Self {
            url: url.to_string(),
            own_component,
            torque_stream_id: inputs::torque_source_message(motor_map.source).0,
            motors: MotorReader::new(motor_map),
            heartbeat: None,
            other_heartbeats: 0,
            mavlink1_frames: 0,
            window_start_s: None,
            streams: stream_ids
                .iter()
                .map(|&message_id| StreamObservation {
                    message_id,
                    answer: IntervalAnswer::NotAnswered,
                    arrivals: vec![],
                })
                .collect(),
            motor_samples: vec![],
            params: vec![],
            landed_state: None,
        }
    }

    pub fn autopilot(&self) -> Option<AutopilotHeartbeat> {
        self.heartbeat
    }

    /// Streams whose interval request has no answer yet.
    pub fn unanswered(&self) -> Vec<u32> {
        self.streams
            .iter()
            .filter(|s| s.answer == IntervalAnswer::NotAnswered)
            .map(|s| s.message_id)
            .collect()
    }

    /// Whether the autopilot has answered for parameter `name`.
    pub fn has_param(&self, name: &str) -> bool {
        self.params.iter().any(|(n, _)| n == name)
    }

    /// Arrivals count from `now_s` on.
    pub fn open_window(&mut self, now_s: f64) {
        self.window_start_s = Some(now_s);
    }

    pub fn record(
        &mut self,
        version: MavlinkVersion,
        system_id: u8,
        component_id: u8,
        msg: &MavMessage,
        now_s: f64,
    ) {
        if version == MavlinkVersion::V1 {
            self.mavlink1_frames += 1;
            return;
        }
        if let MavMessage::HEARTBEAT(hb) = msg {
            if !inputs::is_autopilot(hb)
                || self
                    .heartbeat
                    .is_some_and(|h| h.system_id != system_id || h.component_id != component_id)
            {
                self.other_heartbeats += 1;
                return;
            }
            self.heartbeat = Some(AutopilotHeartbeat {
                system_id,
                component_id,
                kind: AutopilotKind::of(hb.autopilot),
                armed: hb
                    .base_mode
                    .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED),
            });
            return;
        }
        let Some(autopilot) = self.heartbeat else {
            return;
        };
        if system_id != autopilot.system_id {
            return;
        }
        if let MavMessage::EXTENDED_SYS_STATE(s) = msg {
            if component_id == autopilot.component_id {
                self.landed_state = Some(s.landed_state);
            }
            return;
        }
        if let MavMessage::PARAM_VALUE(p) = msg {
            if component_id == autopilot.component_id {
                let name = p.param_id.to_str().unwrap_or("").to_string();
                let value = param_value(autopilot.kind, p.param_type, p.param_value);
                match self.params.iter_mut().find(|(n, _)| *n == name) {
                    Some(slot) => slot.1 = value,
                    None => self.params.push((name, value)),
                }
            }
            return;
        }
        if let MavMessage::COMMAND_ACK(ack) = msg {
            let for_us = ack.target_component == 0 || ack.target_component == self.own_component;
            if for_us && ack.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL {
                // The ack does not say which stream it answers: it answers the oldest open request.
                if let Some(s) = self
                    .streams
                    .iter_mut()
                    .find(|s| s.answer == IntervalAnswer::NotAnswered)
                {
                    s.answer = match ack.result {
                        MavResult::MAV_RESULT_ACCEPTED => IntervalAnswer::Accepted,
                        other => IntervalAnswer::Refused(format!("{other:?}")),
                    };
                }
            }
            return;
        }
        let Some(start_s) = self.window_start_s else {
            return;
        };
        let id = msg.message_id();
        if self.motors.is_source(id) {
            // Every message of the torque source counts for its stream (the ESC groups after
            // the first included); a report that carries no motor (another port) does not.
            let is_port_1 = matches!(msg, MavMessage::SERVO_OUTPUT_RAW(s) if s.port != 0);
            if is_port_1 {
                return;
            }
            if let Some(sample) = self.motors.take(msg) {
                self.motor_samples.push(sample);
            }
            if id != self.torque_stream_id {
                return;
            }
        }
        let Some(stream) = self.streams.iter_mut().find(|s| s.message_id == id) else {
            return;
        };
        stream.arrivals.push(Arrival {
            at_s: now_s - start_s,
            sender_time_s: sender_time_s(msg),
        });
    }

    /// The observation, for a window that lasted `window_s` (0 if it never opened) after
    /// waiting `heartbeat_wait_s` for the heartbeat.
    pub fn finish(self, heartbeat_wait_s: f64, window_s: f64) -> LinkObservation {
        LinkObservation::Listened {
            url: self.url,
            heartbeat_wait_s,
            heartbeat: self.heartbeat,
            other_heartbeats: self.other_heartbeats,
            mavlink1_frames: self.mavlink1_frames,
            window_s: if self.window_start_s.is_some() {
                window_s
            } else {
                0.0
            },
            streams: self.streams,
            motor_samples: self.motor_samples,
            autopilot_params: self.params,
            landed_state: self.landed_state,
        }
    }
}

/// A PARAM_VALUE's value: PX4 sends an integer parameter's bytes in the float
/// (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE), ArduPilot casts it to float (C_CAST).
fn param_value(kind: AutopilotKind, param_type: MavParamType, value: f32) -> f64 {
    use MavParamType::*;
    let bytes = value.to_bits();
    match (kind, param_type) {
        (AutopilotKind::Px4, MAV_PARAM_TYPE_INT32) => f64::from(bytes as i32),
        (AutopilotKind::Px4, MAV_PARAM_TYPE_UINT32) => f64::from(bytes),
        (AutopilotKind::Px4, MAV_PARAM_TYPE_INT16) => f64::from(bytes as u16 as i16),
        (AutopilotKind::Px4, MAV_PARAM_TYPE_UINT16) => f64::from(bytes as u16),
        (AutopilotKind::Px4, MAV_PARAM_TYPE_INT8) => f64::from(bytes as u8 as i8),
        (AutopilotKind::Px4, MAV_PARAM_TYPE_UINT8) => f64::from(bytes as u8),
        _ => f64::from(value),
    }
}

use mavlink::Message as _;

fn sender_time_s(msg: &MavMessage) -> Option<f64> {
    match msg {
        MavMessage::ATTITUDE_QUATERNION(m) => Some(f64::from(m.time_boot_ms) * 1e-3),
        MavMessage::HIGHRES_IMU(m) => Some(m.time_usec as f64 * 1e-6),
        MavMessage::ACTUATOR_OUTPUT_STATUS(m) => Some(m.time_usec as f64 * 1e-6),
        MavMessage::SERVO_OUTPUT_RAW(m) => Some(f64::from(m.time_usec) * 1e-6),
        // ESC_STATUS comes in groups of four motors with one timestamp: arrival time it is.
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::TorqueSource;
    use mavlink::MessageData;
    use mavlink::dialects::ardupilotmega::*;

    fn heartbeat(autopilot: MavAutopilot, mavtype: MavType, armed: bool) -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype,
            autopilot,
            base_mode: if armed {
                MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED
            } else {
                MavModeFlag::empty()
            },
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        })
    }

    fn px4(armed: bool) -> MavMessage {
        heartbeat(
            MavAutopilot::MAV_AUTOPILOT_PX4,
            MavType::MAV_TYPE_HEXAROTOR,
            armed,
        )
    }

    fn attitude(t_ms: u32) -> MavMessage {
        MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
            time_boot_ms: t_ms,
            q1: 1.0,
            ..Default::default()
        })
    }

    fn ack(result: MavResult) -> MavMessage {
        MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            result,
            ..Default::default()
        })
    }

    const V2: MavlinkVersion = MavlinkVersion::V2;

    /// The default configuration's motor reading, from `source`.
    fn map(source: TorqueSource) -> MotorMap {
        let mut c = crate::config::Config::default();
        c.mavlink.torque_source = source;
        crate::core::CoreSettings::from_config(&c)
            .unwrap()
            .motor_map()
    }

    #[test]
    fn records_the_autopilot_acks_and_arrivals_inside_the_window_only() {
        let mut r = LinkRecorder::new(
            "udpin:x",
            191,
            &[
                ATTITUDE_QUATERNION_DATA::ID,
                ACTUATOR_OUTPUT_STATUS_DATA::ID,
            ],
            map(TorqueSource::ActuatorOutputStatus),
        );
        r.record(
            V2,
            255,
            190,
            &heartbeat(
                MavAutopilot::MAV_AUTOPILOT_INVALID,
                MavType::MAV_TYPE_GCS,
                false,
            ),
            0.0,
        );
        r.record(V2, 1, 1, &attitude(5), 0.05); // before any autopilot heartbeat: ignored
        r.record(V2, 1, 1, &px4(true), 0.1);
        assert_eq!(r.autopilot().unwrap().kind, AutopilotKind::Px4);
        let mut for_gcs = ack(MavResult::MAV_RESULT_DENIED);
        if let MavMessage::COMMAND_ACK(a) = &mut for_gcs {
            a.target_component = 190;
        }
        r.record(V2, 1, 1, &for_gcs, 0.15); // answers a ground station's request, not ours
        r.record(V2, 1, 1, &ack(MavResult::MAV_RESULT_ACCEPTED), 0.2);
        r.record(V2, 1, 1, &ack(MavResult::MAV_RESULT_DENIED), 0.2);
        r.record(V2, 1, 1, &attitude(300), 0.3); // window not open yet
        r.open_window(0.5);
        r.record(V2, 1, 1, &attitude(500), 0.51);
        r.record(V2, 2, 1, &attitude(510), 0.52); // another vehicle
        let status = MavMessage::ACTUATOR_OUTPUT_STATUS(ACTUATOR_OUTPUT_STATUS_DATA {
            time_usec: 500_000,
            active: 6,
            // µs: half the speed range on the paper vehicle's 1000-2000 µs, 550 rad/s.
            actuator: [1500.0; 32],
        });
        r.record(V2, 1, 1, &status, 0.53);
        r.record(MavlinkVersion::V1, 1, 1, &attitude(520), 0.54);
        let landed = |landed_state| {
            MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
                landed_state,
            })
        };
        r.record(
            V2,
            1,
            1,
            &landed(MavLandedState::MAV_LANDED_STATE_ON_GROUND),
            0.55,
        );
        // Another component's (a gimbal's, say) is not the autopilot's.
        r.record(
            V2,
            1,
            154,
            &landed(MavLandedState::MAV_LANDED_STATE_IN_AIR),
            0.56,
        );
        let LinkObservation::Listened {
            heartbeat,
            other_heartbeats,
            mavlink1_frames,
            streams,
            motor_samples,
            window_s,
            landed_state,
            ..
        } = r.finish(2.5, 2.0)
        else {
            panic!()
        };
        assert_eq!(
            landed_state,
            Some(MavLandedState::MAV_LANDED_STATE_ON_GROUND)
        );
        assert!(heartbeat.unwrap().armed);
        assert_eq!((other_heartbeats, mavlink1_frames, window_s), (1, 1, 2.0));
        assert_eq!(streams[0].answer, IntervalAnswer::Accepted);
        assert_eq!(
            streams[1].answer,
            IntervalAnswer::Refused("MAV_RESULT_DENIED".into())
        );
        assert_eq!(streams[0].arrivals.len(), 1);
        assert!((streams[0].arrivals[0].at_s - 0.01).abs() < 1e-12);
        assert_eq!(streams[0].arrivals[0].sender_time_s, Some(0.5));
        assert_eq!(motor_samples, vec![Ok(vec![550.0; 6])]);
    }

    #[test]
    fn esc_status_is_assembled_across_messages() {
        let mut r = LinkRecorder::new(
            "udpin:x",
            191,
            &[ATTITUDE_QUATERNION_DATA::ID, ESC_STATUS_DATA::ID],
            map(TorqueSource::EscStatus),
        );
        r.record(V2, 1, 1, &px4(true), 0.0);
        r.open_window(0.0);
        let esc = |index, rpm| {
            MavMessage::ESC_STATUS(ESC_STATUS_DATA {
                index,
                rpm,
                ..Default::default()
            })
        };
        r.record(V2, 1, 1, &esc(0, [1, 2, 3, 4]), 0.1);
        r.record(V2, 1, 1, &esc(4, [5, 6, 0, 0]), 0.11);
        r.record(V2, 1, 1, &esc(0, [7, 7, 7, 7]), 0.2);
        let LinkObservation::Listened {
            motor_samples,
            streams,
            ..
        } = r.finish(1.0, 1.0)
        else {
            panic!()
        };
        let rad_s = |rpm: f64| rpm * std::f64::consts::TAU / 60.0;
        assert_eq!(
            motor_samples,
            vec![
                Ok([1.0, 2.0, 3.0, 4.0, 5.0, 6.0].map(rad_s).to_vec()),
                // The second index-0 block makes no set on its own: motors 5-6 come at index 4.
            ]
        );
        assert_eq!(streams[1].arrivals.len(), 3);
    }

    #[test]
    fn servo_output_raw_of_another_port_is_not_the_motors() {
        let mut r = LinkRecorder::new(
            "udpin:x",
            191,
            &[SERVO_OUTPUT_RAW_DATA::ID],
            map(TorqueSource::ServoOutputRaw),
        );
        r.record(
            V2,
            1,
            1,
            &heartbeat(
                MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
                MavType::MAV_TYPE_HEXAROTOR,
                false,
            ),
            0.0,
        );
        r.open_window(0.0);
        let raw = |port| {
            MavMessage::SERVO_OUTPUT_RAW(SERVO_OUTPUT_RAW_DATA {
                port,
                servo1_raw: 1100,
                ..Default::default()
            })
        };
        r.record(V2, 1, 1, &raw(1), 0.1);
        r.record(V2, 1, 1, &raw(0), 0.2);
        let LinkObservation::Listened {
            motor_samples,
            streams,
            heartbeat,
            ..
        } = r.finish(1.0, 1.0)
        else {
            panic!()
        };
        assert_eq!(heartbeat.unwrap().kind, AutopilotKind::ArduPilot);
        assert_eq!(motor_samples.len(), 1);
        assert_eq!(streams[0].arrivals.len(), 1);
    }
}
