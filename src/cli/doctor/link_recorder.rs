//! Turns the messages heard on the autopilot link into a `LinkObservation`. Sans-IO: the
//! gatherer feeds it decoded messages with the time they arrived.

use mavlink::MavlinkVersion;
use mavlink::dialects::ardupilotmega::{MavAutopilot, MavMessage, MavModeFlag, MavResult, MavType};

use super::observations::{
    Arrival, AutopilotHeartbeat, AutopilotKind, IntervalAnswer, LinkObservation, MotorOutputs,
    StreamObservation,
};

/// The stream requests the doctor makes, as MAV_CMD_SET_MESSAGE_INTERVAL acknowledges them.
const SET_MESSAGE_INTERVAL: u32 = 511;

/// What the recorder is building.
#[derive(Debug)]
pub struct LinkRecorder {
    url: String,
    /// Our component id: acknowledgements for other components' requests are not ours.
    own_component: u8,
    torque_stream_id: u32,
    motor_count: usize,
    heartbeat: Option<AutopilotHeartbeat>,
    other_heartbeats: usize,
    mavlink1_frames: usize,
    /// Start of the measurement window, s; `None` until it opens.
    window_start_s: Option<f64>,
    streams: Vec<StreamObservation>,
    motor_samples: Vec<MotorOutputs>,
    /// ESC_STATUS carries four motors per message: rpm gathered until a full set is in.
    esc_rpm: Vec<Option<i32>>,
}

impl LinkRecorder {
    pub fn new(
        url: &str,
        own_component: u8,
        stream_ids: &[u32],
        torque_stream_id: u32,
        motor_count: usize,
    ) -> Self {
        Self {
            url: url.to_string(),
            own_component,
            torque_stream_id,
            motor_count,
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
            esc_rpm: vec![None; motor_count],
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
            let is_autopilot = hb.autopilot != MavAutopilot::MAV_AUTOPILOT_INVALID
                && !matches!(
                    hb.mavtype,
                    MavType::MAV_TYPE_GCS | MavType::MAV_TYPE_ONBOARD_CONTROLLER
                );
            if !is_autopilot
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
                kind: match hb.autopilot {
                    MavAutopilot::MAV_AUTOPILOT_PX4 => AutopilotKind::Px4,
                    MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA => AutopilotKind::ArduPilot,
                    _ => AutopilotKind::Other,
                },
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
        if let MavMessage::COMMAND_ACK(ack) = msg {
            let for_us = ack.target_component == 0 || ack.target_component == self.own_component;
            if for_us && ack.command as u32 == SET_MESSAGE_INTERVAL {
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
        let Some(stream) = self.streams.iter_mut().find(|s| s.message_id == id) else {
            return;
        };
        if id == self.torque_stream_id {
            match motor_outputs(msg, self.motor_count, &mut self.esc_rpm) {
                Some(m) => self.motor_samples.push(m),
                None if matches!(msg, MavMessage::ESC_STATUS(_)) => {}
                None => return,
            }
        }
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
        }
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

/// The motor outputs in a torque-source message; `None` for a message that carries none of
/// the motors (another SERVO_OUTPUT_RAW port) or an ESC_STATUS set still incomplete.
fn motor_outputs(
    msg: &MavMessage,
    motor_count: usize,
    esc_rpm: &mut [Option<i32>],
) -> Option<MotorOutputs> {
    match msg {
        MavMessage::ACTUATOR_OUTPUT_STATUS(m) => {
            let active = (m.active as usize).min(m.actuator.len());
            Some(MotorOutputs::Normalised(m.actuator[..active].to_vec()))
        }
        MavMessage::SERVO_OUTPUT_RAW(m) if m.port == 0 => Some(MotorOutputs::Pwm(vec![
            m.servo1_raw,
            m.servo2_raw,
            m.servo3_raw,
            m.servo4_raw,
            m.servo5_raw,
            m.servo6_raw,
            m.servo7_raw,
            m.servo8_raw,
        ])),
        MavMessage::ESC_STATUS(m) => {
            for (k, &rpm) in m.rpm.iter().enumerate() {
                if let Some(slot) = esc_rpm.get_mut(usize::from(m.index) + k) {
                    *slot = Some(rpm);
                }
            }
            if esc_rpm.iter().all(Option::is_some) {
                let rpm: Vec<i32> = esc_rpm.iter_mut().map(|r| r.take().unwrap_or(0)).collect();
                return Some(MotorOutputs::Rpm(
                    rpm[..motor_count.min(rpm.len())].to_vec(),
                ));
            }
            None
        }
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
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

    #[test]
    fn records_the_autopilot_acks_and_arrivals_inside_the_window_only() {
        let mut r = LinkRecorder::new("udpin:x", 191, &[31, 375], 375, 6);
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
            actuator: [0.5; 32],
        });
        r.record(V2, 1, 1, &status, 0.53);
        r.record(MavlinkVersion::V1, 1, 1, &attitude(520), 0.54);
        let LinkObservation::Listened {
            heartbeat,
            other_heartbeats,
            mavlink1_frames,
            streams,
            motor_samples,
            window_s,
            ..
        } = r.finish(2.5, 2.0)
        else {
            panic!()
        };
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
        assert_eq!(motor_samples, vec![MotorOutputs::Normalised(vec![0.5; 6])]);
    }

    #[test]
    fn esc_status_is_assembled_across_messages() {
        let mut r = LinkRecorder::new("udpin:x", 191, &[31, 291], 291, 6);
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
        assert_eq!(
            motor_samples,
            vec![MotorOutputs::Rpm(vec![1, 2, 3, 4, 5, 6])]
        );
        assert_eq!(streams[1].arrivals.len(), 3);
    }

    #[test]
    fn servo_output_raw_of_another_port_is_not_the_motors() {
        let mut r = LinkRecorder::new("udpin:x", 191, &[36], 36, 6);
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
