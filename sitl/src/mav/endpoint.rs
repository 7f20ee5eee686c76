//! A PX4-like autopilot's MAVLink side as a state machine: streams at their
//! intervals per link, MAV_CMD_SET_MESSAGE_INTERVAL / REQUEST_MESSAGE with
//! COMMAND_ACK, and forwarding between the onboard and the ground-station
//! link of whatever is not addressed to the autopilot alone (MAV_X_FORWARD).
//! Bytes in, bytes out, time as an argument.

use mavlink::dialects::ardupilotmega::{self as apm, MavMessage};
use mavlink::{MavHeader, Message};
use nalgebra::UnitQuaternion;

use super::frame::{self, LinkStats};
use crate::arm::V3;
use crate::rotors::ROTORS;

/// The two links PX4 SITL offers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Link {
    /// To the companion computer (the daemon).
    Onboard,
    /// To a ground station.
    Gcs,
}

impl Link {
    pub const ALL: [Link; 2] = [Link::Onboard, Link::Gcs];
    fn index(self) -> usize {
        self as usize
    }
    fn other(self) -> Link {
        match self {
            Link::Onboard => Link::Gcs,
            Link::Gcs => Link::Onboard,
        }
    }
}

/// What the autopilot knows at the moment it sends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Snapshot {
    /// Seconds since boot.
    pub time_s: f64,
    pub position: V3,
    pub velocity: V3,
    pub attitude: UnitQuaternion<f64>,
    /// Gyro reading, rad/s.
    pub gyro: V3,
    /// Accelerometer reading (specific force, body), m/s².
    pub accel: V3,
    /// Commanded rotor speeds, rad/s.
    pub rotor_cmd: [f64; ROTORS],
    /// Actual rotor speeds, rad/s.
    pub rotor_speed: [f64; ROTORS],
    /// Rotor speed at full output, rad/s.
    pub max_rotor_speed: f64,
    /// Mechanical power of each rotor (drag torque × speed), W.
    pub rotor_power_w: [f64; ROTORS],
}

/// The streams, their message ids and PX4's onboard-mode default rates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Stream {
    Heartbeat,
    Attitude,
    AttitudeQuaternion,
    HighresImu,
    LocalPositionNed,
    ActuatorOutputStatus,
    ServoOutputRaw,
    EscStatus,
}

const STREAMS: [Stream; 8] = [
    Stream::Heartbeat,
    Stream::Attitude,
    Stream::AttitudeQuaternion,
    Stream::HighresImu,
    Stream::LocalPositionNed,
    Stream::ActuatorOutputStatus,
    Stream::ServoOutputRaw,
    Stream::EscStatus,
];

impl Stream {
    fn message_id(self) -> u32 {
        match self {
            Stream::Heartbeat => 0,
            Stream::Attitude => 30,
            Stream::AttitudeQuaternion => 31,
            Stream::HighresImu => 105,
            Stream::LocalPositionNed => 32,
            Stream::ActuatorOutputStatus => 375,
            Stream::ServoOutputRaw => 36,
            Stream::EscStatus => 291,
        }
    }
    fn default_rate_hz(self) -> f64 {
        match self {
            Stream::Heartbeat => 1.0,
            Stream::Attitude => 100.0,
            Stream::AttitudeQuaternion => 50.0,
            Stream::HighresImu => 50.0,
            Stream::LocalPositionNed => 30.0,
            Stream::ActuatorOutputStatus => 50.0,
            Stream::ServoOutputRaw => 10.0,
            Stream::EscStatus => 10.0,
        }
    }
    fn from_message_id(id: u32) -> Option<Stream> {
        STREAMS.into_iter().find(|s| s.message_id() == id)
    }
}

#[derive(Debug, Clone, Copy)]
struct Schedule {
    interval_s: Option<f64>,
    next_s: f64,
    /// Sent once at the next poll (MAV_CMD_REQUEST_MESSAGE).
    requested: bool,
}

#[derive(Debug, Clone)]
struct LinkState {
    sequence: u8,
    stats: LinkStats,
    schedule: [Schedule; STREAMS.len()],
    /// Forwarded frames and replies waiting for the next poll.
    queued: Vec<Vec<u8>>,
}

impl LinkState {
    fn new() -> LinkState {
        LinkState {
            sequence: 0,
            stats: LinkStats::default(),
            schedule: STREAMS.map(|s| Schedule {
                interval_s: Some(1.0 / s.default_rate_hz()),
                next_s: 0.0,
                requested: false,
            }),
            queued: Vec::new(),
        }
    }
}

#[derive(Debug, Clone)]
pub struct Endpoint {
    system_id: u8,
    component_id: u8,
    links: [LinkState; 2],
}

impl Endpoint {
    /// An autopilot with MAVLink system id `system_id`, component 1.
    pub fn new(system_id: u8) -> Endpoint {
        Endpoint {
            system_id,
            component_id: 1,
            links: [LinkState::new(), LinkState::new()],
        }
    }

    pub fn system_id(&self) -> u8 {
        self.system_id
    }

    /// Sets a stream's interval on one link, as SET_MESSAGE_INTERVAL would
    /// (`None` stops it). Returns false for a message the vehicle does not stream.
    pub fn set_stream_interval(
        &mut self,
        link: Link,
        message_id: u32,
        interval_s: Option<f64>,
        now_s: f64,
    ) -> bool {
        let Some(s) = Stream::from_message_id(message_id) else {
            return false;
        };
        let sched = self.schedule(link, s);
        sched.interval_s = interval_s
            .filter(|iv| iv.is_finite() && *iv > 0.0)
            .map(|iv| iv.max(1e-3));
        sched.next_s = now_s;
        true
    }

    /// Stops every stream on `link` (an in-process run with nobody on it).
    pub fn silence(&mut self, link: Link) {
        for s in &mut self.links[link.index()].schedule {
            s.interval_s = None;
        }
    }

    pub fn stats(&self, link: Link) -> LinkStats {
        self.links[link.index()].stats
    }

    /// Bytes that arrived on `link` at `now_s`.
    pub fn receive(&mut self, link: Link, bytes: &[u8], now_s: f64) {
        let frames = frame::scan(bytes, &mut self.links[link.index()].stats);
        for f in frames {
            let (to_sys, to_comp) = (
                f.message.target_system_id(),
                f.message.target_component_id(),
            );
            let sys_ok = to_sys.is_none_or(|s| s == 0 || s == self.system_id);
            let comp_ok = to_comp.is_none_or(|c| c == 0 || c == self.component_id);
            let only_us = to_sys == Some(self.system_id) && to_comp == Some(self.component_id);
            if !only_us {
                self.links[link.other().index()].queued.push(f.raw.clone());
            }
            if sys_ok && comp_ok {
                self.handle(link, &f.header, &f.message, now_s);
            }
        }
    }

    fn handle(&mut self, link: Link, from: &MavHeader, msg: &MavMessage, now_s: f64) {
        let MavMessage::COMMAND_LONG(cmd) = msg else {
            return;
        };
        use apm::MavCmd::*;
        use apm::MavResult::*;
        let result = match cmd.command {
            MAV_CMD_SET_MESSAGE_INTERVAL => self.set_interval(link, cmd.param1, cmd.param2, now_s),
            MAV_CMD_REQUEST_MESSAGE => match stream_of(cmd.param1) {
                Some(s) => {
                    self.schedule(link, s).requested = true;
                    MAV_RESULT_ACCEPTED
                }
                None => MAV_RESULT_DENIED,
            },
            _ => MAV_RESULT_UNSUPPORTED,
        };
        let ack = MavMessage::COMMAND_ACK(apm::COMMAND_ACK_DATA {
            command: cmd.command,
            result,
            progress: 0,
            result_param2: 0,
            target_system: from.system_id as u8,
            target_component: from.component_id,
        });
        let bytes = self.encode(link, &ack);
        self.links[link.index()].queued.push(bytes);
    }

    /// param2: interval in µs; -1 stops the stream, 0 restores its default.
    fn set_interval(
        &mut self,
        link: Link,
        id: f32,
        interval_us: f32,
        now_s: f64,
    ) -> apm::MavResult {
        use apm::MavResult::*;
        let Some(s) = stream_of(id) else {
            return MAV_RESULT_DENIED;
        };
        let interval = if interval_us == -1.0 {
            None
        } else if interval_us == 0.0 {
            Some(1.0 / s.default_rate_hz())
        } else if interval_us.is_finite() && interval_us > 0.0 {
            // One plant step (1 ms) is the finest the vehicle can honour.
            Some((interval_us as f64 * 1e-6).max(1e-3))
        } else {
            return MAV_RESULT_DENIED;
        };
        let sched = self.schedule(link, s);
        sched.interval_s = interval;
        sched.next_s = now_s;
        MAV_RESULT_ACCEPTED
    }

    fn schedule(&mut self, link: Link, s: Stream) -> &mut Schedule {
        let i = STREAMS.iter().position(|x| *x == s).unwrap_or(0);
        &mut self.links[link.index()].schedule[i]
    }

    /// Whether anything is due on any link at `now_s` (cheap; lets the caller
    /// skip building a snapshot).
    pub fn due(&self, now_s: f64) -> bool {
        self.links.iter().any(|l| {
            !l.queued.is_empty()
                || l.schedule
                    .iter()
                    .any(|s| s.requested || s.interval_s.is_some() && now_s >= s.next_s)
        })
    }

    /// Everything to send at `now_s`: queued forwards and replies, then due streams.
    pub fn poll(&mut self, snap: &Snapshot, out: &mut Vec<(Link, Vec<u8>)>) {
        let now_s = snap.time_s;
        for link in Link::ALL {
            for bytes in self.links[link.index()].queued.drain(..) {
                out.push((link, bytes));
            }
            for (k, stream) in STREAMS.iter().enumerate() {
                let sched = &mut self.links[link.index()].schedule[k];
                let periodic = sched.interval_s.is_some_and(|_| now_s >= sched.next_s);
                if !(periodic || sched.requested) {
                    continue;
                }
                if let (true, Some(iv)) = (periodic, sched.interval_s) {
                    sched.next_s += iv;
                    // After a stall, resume the cadence instead of bursting.
                    if sched.next_s <= now_s {
                        sched.next_s = now_s + iv;
                    }
                }
                sched.requested = false;
                let (sys, comp) = (self.system_id, self.component_id);
                let sequence = &mut self.links[link.index()].sequence;
                Self::messages(*stream, snap, &mut |msg| {
                    out.push((link, encode_as(sys, comp, sequence, &msg)));
                });
            }
        }
    }

    fn encode(&mut self, link: Link, msg: &MavMessage) -> Vec<u8> {
        let sequence = &mut self.links[link.index()].sequence;
        encode_as(self.system_id, self.component_id, sequence, msg)
    }

    /// The messages of one stream, handed to `emit` (ESC_STATUS makes two).
    fn messages(stream: Stream, s: &Snapshot, emit: &mut impl FnMut(MavMessage)) {
        let time_boot_ms = (s.time_s * 1e3).max(0.0) as u32;
        let time_usec = (s.time_s * 1e6).max(0.0) as u64;
        let (roll, pitch, yaw) = s.attitude.euler_angles();
        let u: [f64; ROTORS] = s.rotor_cmd.map(|w| (w / s.max_rotor_speed).clamp(0.0, 1.0));
        match stream {
            Stream::Heartbeat => emit(MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA {
                // PX4 custom mode: main mode POSCTL (3) in bits 16-23.
                custom_mode: 3 << 16,
                mavtype: apm::MavType::MAV_TYPE_HEXAROTOR,
                autopilot: apm::MavAutopilot::MAV_AUTOPILOT_PX4,
                base_mode: apm::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED
                    | apm::MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                    | apm::MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED
                    | apm::MavModeFlag::MAV_MODE_FLAG_MANUAL_INPUT_ENABLED,
                system_status: apm::MavState::MAV_STATE_ACTIVE,
                mavlink_version: 3,
            })),
            Stream::Attitude => emit(MavMessage::ATTITUDE(apm::ATTITUDE_DATA {
                time_boot_ms,
                roll: roll as f32,
                pitch: pitch as f32,
                yaw: yaw as f32,
                rollspeed: s.gyro.x as f32,
                pitchspeed: s.gyro.y as f32,
                yawspeed: s.gyro.z as f32,
            })),
            Stream::AttitudeQuaternion => {
                let q = s.attitude.quaternion();
                emit(MavMessage::ATTITUDE_QUATERNION(
                    apm::ATTITUDE_QUATERNION_DATA {
                        time_boot_ms,
                        q1: q.w as f32,
                        q2: q.i as f32,
                        q3: q.j as f32,
                        q4: q.k as f32,
                        rollspeed: s.gyro.x as f32,
                        pitchspeed: s.gyro.y as f32,
                        yawspeed: s.gyro.z as f32,
                        repr_offset_q: [0.0; 4],
                    },
                ))
            }
            Stream::HighresImu => {
                // A plain earth field (0.21, 0, 0.42) gauss in NED, seen from the body.
                let mag = s
                    .attitude
                    .inverse_transform_vector(&V3::new(0.21, 0.0, 0.42));
                let altitude = -s.position.z;
                let pressure_hpa = 1013.25 * (1.0 - 2.25577e-5 * altitude).powf(5.25588);
                emit(MavMessage::HIGHRES_IMU(apm::HIGHRES_IMU_DATA {
                    time_usec,
                    xacc: s.accel.x as f32,
                    yacc: s.accel.y as f32,
                    zacc: s.accel.z as f32,
                    xgyro: s.gyro.x as f32,
                    ygyro: s.gyro.y as f32,
                    zgyro: s.gyro.z as f32,
                    xmag: mag.x as f32,
                    ymag: mag.y as f32,
                    zmag: mag.z as f32,
                    abs_pressure: pressure_hpa as f32,
                    diff_pressure: 0.0,
                    pressure_alt: altitude as f32,
                    temperature: 25.0,
                    fields_updated: apm::HighresImuUpdatedFlags::from_bits_truncate(0x1FFF),
                    id: 0,
                }))
            }
            Stream::LocalPositionNed => emit(MavMessage::LOCAL_POSITION_NED(
                apm::LOCAL_POSITION_NED_DATA {
                    time_boot_ms,
                    x: s.position.x as f32,
                    y: s.position.y as f32,
                    z: s.position.z as f32,
                    vx: s.velocity.x as f32,
                    vy: s.velocity.y as f32,
                    vz: s.velocity.z as f32,
                },
            )),
            Stream::ActuatorOutputStatus => {
                let mut actuator = [0.0f32; 32];
                for (a, ui) in actuator.iter_mut().zip(&u) {
                    *a = *ui as f32;
                }
                emit(MavMessage::ACTUATOR_OUTPUT_STATUS(
                    apm::ACTUATOR_OUTPUT_STATUS_DATA {
                        time_usec,
                        active: (1 << ROTORS) - 1,
                        actuator,
                    },
                ))
            }
            Stream::ServoOutputRaw => {
                let pwm = u.map(|ui| (1000.0 + 1000.0 * ui).round() as u16);
                emit(MavMessage::SERVO_OUTPUT_RAW(apm::SERVO_OUTPUT_RAW_DATA {
                    time_usec: time_usec as u32,
                    servo1_raw: pwm[0],
                    servo2_raw: pwm[1],
                    servo3_raw: pwm[2],
                    servo4_raw: pwm[3],
                    servo5_raw: pwm[4],
                    servo6_raw: pwm[5],
                    ..Default::default()
                }))
            }
            Stream::EscStatus => {
                // Four ESCs per message: index 0 carries 1-4, index 4 carries 5-6.
                const VOLTS: f64 = 22.2;
                for block in 0..ROTORS.div_ceil(4) {
                    let mut d = apm::ESC_STATUS_DATA {
                        time_usec,
                        index: (block * 4) as u8,
                        ..Default::default()
                    };
                    for k in 0..4 {
                        if let Some(w) = s.rotor_speed.get(block * 4 + k) {
                            d.rpm[k] = (w * 60.0 / std::f64::consts::TAU).round() as i32;
                            d.voltage[k] = VOLTS as f32;
                            d.current[k] = (s.rotor_power_w[block * 4 + k] / VOLTS) as f32;
                        }
                    }
                    emit(MavMessage::ESC_STATUS(d));
                }
            }
        }
    }
}

/// One frame from (system, component), taking the link's next sequence number.
fn encode_as(system_id: u8, component_id: u8, sequence: &mut u8, msg: &MavMessage) -> Vec<u8> {
    let header = MavHeader {
        system_id: system_id as u32,
        component_id,
        sequence: *sequence,
    };
    *sequence = sequence.wrapping_add(1);
    frame::encode(header, msg)
}

fn stream_of(id: f32) -> Option<Stream> {
    if id.is_finite() && id >= 0.0 && id.fract() == 0.0 {
        Stream::from_message_id(id as u32)
    } else {
        None
    }
}

#[cfg(test)]
mod tests;
