//! An autopilot's MAVLink side as a state machine: streams at their
//! intervals per link, MAV_CMD_SET_MESSAGE_INTERVAL / REQUEST_MESSAGE with
//! COMMAND_ACK, PARAM_REQUEST_READ / PARAM_REQUEST_LIST answered with
//! PARAM_VALUE, and forwarding between the onboard and the ground-station
//! link of whatever is not addressed to the autopilot alone (MAV_X_FORWARD).
//! What it sends, in which units, is its `Personality` (PX4 or ArduPilot).
//! Bytes in, bytes out, time as an argument.

use mavlink::dialects::ardupilotmega::{self as apm, MavMessage};
use mavlink::{MavHeader, Message};
use nalgebra::UnitQuaternion;

use super::frame::{self, LinkStats};
use super::personality::{AutopilotKind, CHANNELS, Personality};
use crate::arm::V3;
use crate::rotors::{PerRotor, RotorParams};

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
    /// Commanded rotor speeds, rad/s (motor order; slots past the vehicle's rotors unused).
    pub rotor_cmd: PerRotor,
    /// Actual rotor speeds, rad/s.
    pub rotor_speed: PerRotor,
    /// Rotor speed at full output, rad/s.
    pub max_rotor_speed: f64,
    /// Mechanical power of each rotor (drag torque × speed), W.
    pub rotor_power_w: PerRotor,
}

/// The supply voltage the ESC reports give (PX4's ESC_STATUS, ArduPilot's ESC_TELEMETRY), V:
/// a 6S pack; each rotor's current is its power over it.
const ESC_SUPPLY_V: f64 = 22.2;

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
    EscTelemetry,
    /// The landed state: the simulated vehicle is always flying, IN_AIR.
    ExtendedSysState,
}

const STREAMS: [Stream; 10] = [
    Stream::Heartbeat,
    Stream::Attitude,
    Stream::AttitudeQuaternion,
    Stream::HighresImu,
    Stream::LocalPositionNed,
    Stream::ActuatorOutputStatus,
    Stream::ServoOutputRaw,
    Stream::EscStatus,
    Stream::EscTelemetry,
    Stream::ExtendedSysState,
];

impl Stream {
    fn message_id(self) -> u32 {
        use mavlink::MessageData;
        match self {
            Stream::Heartbeat => apm::HEARTBEAT_DATA::ID,
            Stream::Attitude => apm::ATTITUDE_DATA::ID,
            Stream::AttitudeQuaternion => apm::ATTITUDE_QUATERNION_DATA::ID,
            Stream::HighresImu => apm::HIGHRES_IMU_DATA::ID,
            Stream::LocalPositionNed => apm::LOCAL_POSITION_NED_DATA::ID,
            Stream::ActuatorOutputStatus => apm::ACTUATOR_OUTPUT_STATUS_DATA::ID,
            Stream::ServoOutputRaw => apm::SERVO_OUTPUT_RAW_DATA::ID,
            Stream::EscStatus => apm::ESC_STATUS_DATA::ID,
            // ArduPilot's MSG_ESC_TELEMETRY: one request sends every group of four.
            Stream::EscTelemetry => apm::ESC_TELEMETRY_1_TO_4_DATA::ID,
            Stream::ExtendedSysState => apm::EXTENDED_SYS_STATE_DATA::ID,
        }
    }
    /// Whether this autopilot has the stream at all (ArduPilot sends no
    /// ACTUATOR_OUTPUT_STATUS and no ESC_STATUS; PX4 no ESC_TELEMETRY_*).
    fn offered_by(self, kind: AutopilotKind) -> bool {
        match self {
            Stream::ActuatorOutputStatus | Stream::EscStatus => kind == AutopilotKind::Px4,
            Stream::EscTelemetry => kind == AutopilotKind::ArduPilot,
            _ => true,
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
            Stream::EscTelemetry => 10.0,
            Stream::ExtendedSysState => 1.0,
        }
    }
    fn from_message_id(id: u32, kind: AutopilotKind) -> Option<Stream> {
        STREAMS
            .into_iter()
            .find(|s| s.message_id() == id && s.offered_by(kind))
    }
}

/// Whether the autopilot `kind` plays sends the message `message_id` as a stream at all
/// (ArduPilot has no ACTUATOR_OUTPUT_STATUS or ESC_STATUS, PX4 no ESC_TELEMETRY_*).
pub fn streams(kind: AutopilotKind, message_id: u32) -> bool {
    Stream::from_message_id(message_id, kind).is_some()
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
    fn new(kind: AutopilotKind) -> LinkState {
        LinkState {
            sequence: 0,
            stats: LinkStats::default(),
            schedule: STREAMS.map(|s| Schedule {
                interval_s: s.offered_by(kind).then(|| 1.0 / s.default_rate_hz()),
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
    personality: Personality,
    /// Each motor's output channel (0-based), from the personality's output functions.
    motor_channels: Vec<usize>,
    links: [LinkState; 2],
}

impl Endpoint {
    /// An autopilot with MAVLink system id `system_id`, component 1, the paper vehicle's PX4.
    pub fn new(system_id: u8) -> Endpoint {
        let personality = Personality::new(AutopilotKind::Px4, RotorParams::default().used());
        Self::with_personality(system_id, personality)
            .expect("the default personality maps every motor")
    }

    /// An autopilot that is `personality`; an error if its output functions do not drive
    /// every motor exactly once.
    pub fn with_personality(system_id: u8, personality: Personality) -> Result<Endpoint, String> {
        let motor_channels = personality.motor_channels()?;
        let kind = personality.kind();
        Ok(Endpoint {
            system_id,
            component_id: 1,
            personality,
            motor_channels,
            links: [LinkState::new(kind), LinkState::new(kind)],
        })
    }

    pub fn personality(&self) -> &Personality {
        &self.personality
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
        let Some(s) = Stream::from_message_id(message_id, self.personality.kind()) else {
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
        match msg {
            MavMessage::PARAM_REQUEST_READ(r) => {
                let index = if r.param_index >= 0 {
                    Some(r.param_index as usize)
                } else {
                    let name = r.param_id.to_str().unwrap_or("");
                    self.personality
                        .params()
                        .iter()
                        .position(|p| p.name == name)
                };
                // An unknown name gets no answer, as both autopilots do it.
                if let Some(i) = index.filter(|i| *i < self.personality.params().len()) {
                    self.queue_param(link, i);
                }
                return;
            }
            MavMessage::PARAM_REQUEST_LIST(_) => {
                for i in 0..self.personality.params().len() {
                    self.queue_param(link, i);
                }
                return;
            }
            _ => {}
        }
        let MavMessage::COMMAND_LONG(cmd) = msg else {
            return;
        };
        use apm::MavCmd::*;
        use apm::MavResult::*;
        let result = match cmd.command {
            MAV_CMD_SET_MESSAGE_INTERVAL => self.set_interval(link, cmd.param1, cmd.param2, now_s),
            MAV_CMD_REQUEST_MESSAGE => match stream_of(cmd.param1, self.personality.kind()) {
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
        let Some(s) = stream_of(id, self.personality.kind()) else {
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

    /// PARAM_VALUE of parameter `index`, encoded as the autopilot does it: PX4 puts an
    /// integer's bytes into the float (PARAM_ENCODE_BYTEWISE), ArduPilot casts it.
    fn queue_param(&mut self, link: Link, index: usize) {
        let params = self.personality.params();
        let p = &params[index];
        let integer = p.kind != apm::MavParamType::MAV_PARAM_TYPE_REAL32;
        let param_value = match (self.personality.kind(), integer) {
            (AutopilotKind::Px4, true) => f32::from_bits(p.value as i32 as u32),
            _ => p.value as f32,
        };
        let msg = MavMessage::PARAM_VALUE(apm::PARAM_VALUE_DATA {
            param_value,
            param_count: params.len() as u16,
            param_index: index as u16,
            param_id: p.name.as_str().into(),
            param_type: p.kind,
        });
        let bytes = self.encode(link, &msg);
        self.links[link.index()].queued.push(bytes);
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
                    sched.next_s = next_sample_s(sched.next_s, iv, now_s);
                }
                sched.requested = false;
                let (sys, comp) = (self.system_id, self.component_id);
                let sequence = &mut self.links[link.index()].sequence;
                let outputs = Outputs {
                    personality: &self.personality,
                    motor_channels: &self.motor_channels,
                };
                Self::messages(*stream, snap, &outputs, &mut |msg| {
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
    fn messages(
        stream: Stream,
        s: &Snapshot,
        outputs: &Outputs,
        emit: &mut impl FnMut(MavMessage),
    ) {
        let time_boot_ms = (s.time_s * 1e3).max(0.0) as u32;
        let time_usec = (s.time_s * 1e6).max(0.0) as u64;
        let (roll, pitch, yaw) = s.attitude.euler_angles();
        let kind = outputs.personality.kind();
        match stream {
            Stream::Heartbeat => emit(MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA {
                custom_mode: match kind {
                    // PX4 custom mode: main mode POSCTL (3) in bits 16-23.
                    AutopilotKind::Px4 => 3 << 16,
                    // ArduCopter's flight mode number: LOITER.
                    AutopilotKind::ArduPilot => 5,
                },
                mavtype: outputs.personality.mav_type(),
                autopilot: match kind {
                    AutopilotKind::Px4 => apm::MavAutopilot::MAV_AUTOPILOT_PX4,
                    AutopilotKind::ArduPilot => apm::MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
                },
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
                let pulses = outputs.pulses_us(s);
                let mut actuator = [0.0f32; 32];
                for (a, p) in actuator.iter_mut().zip(&pulses) {
                    *a = *p as f32;
                }
                emit(MavMessage::ACTUATOR_OUTPUT_STATUS(
                    apm::ACTUATOR_OUTPUT_STATUS_DATA {
                        time_usec,
                        // PX4 copies actuator_outputs.noutputs: a count of outputs.
                        active: outputs.output_count() as u32,
                        actuator,
                    },
                ))
            }
            Stream::ServoOutputRaw => {
                let pwm = outputs.pulses_us(s).map(|p| p.round() as u16);
                emit(MavMessage::SERVO_OUTPUT_RAW(apm::SERVO_OUTPUT_RAW_DATA {
                    time_usec: time_usec as u32,
                    port: 0,
                    servo1_raw: pwm[0],
                    servo2_raw: pwm[1],
                    servo3_raw: pwm[2],
                    servo4_raw: pwm[3],
                    servo5_raw: pwm[4],
                    servo6_raw: pwm[5],
                    servo7_raw: pwm[6],
                    servo8_raw: pwm[7],
                    servo9_raw: pwm[8],
                    servo10_raw: pwm[9],
                    servo11_raw: pwm[10],
                    servo12_raw: pwm[11],
                    servo13_raw: pwm[12],
                    servo14_raw: pwm[13],
                    servo15_raw: pwm[14],
                    servo16_raw: pwm[15],
                }))
            }
            Stream::EscStatus => {
                // PX4: four ESCs per message in motor order; index 0 carries 1-4, 4 carries 5-8.
                let motors = outputs.motor_channels.len();
                for block in 0..motors.div_ceil(4) {
                    let mut d = apm::ESC_STATUS_DATA {
                        time_usec,
                        index: (block * 4) as u8,
                        ..Default::default()
                    };
                    for k in 0..4 {
                        let motor = block * 4 + k;
                        if motor < motors {
                            d.rpm[k] = rpm(s.rotor_speed[motor]).round() as i32;
                            d.voltage[k] = ESC_SUPPLY_V as f32;
                            d.current[k] = (s.rotor_power_w[motor] / ESC_SUPPLY_V) as f32;
                        }
                    }
                    emit(MavMessage::ESC_STATUS(d));
                }
            }
            Stream::EscTelemetry => {
                // ArduPilot: slot k of group g is output channel 4g + k + 1; groups with no
                // motor's ESC are not sent. rpm is unsigned, voltage cV, current cA.
                let mut groups = [[None::<usize>; 4]; CHANNELS / 4];
                for (motor, &ch) in outputs.motor_channels.iter().enumerate() {
                    groups[ch / 4][ch % 4] = Some(motor);
                }
                for (g, slots) in groups.iter().enumerate() {
                    if slots.iter().all(Option::is_none) {
                        continue;
                    }
                    let (mut rpms, mut volts, mut amps, mut count) =
                        ([0u16; 4], [0u16; 4], [0u16; 4], [0u16; 4]);
                    for (k, slot) in slots.iter().enumerate() {
                        if let Some(m) = *slot {
                            rpms[k] = rpm(s.rotor_speed[m]).round().clamp(0.0, 65535.0) as u16;
                            volts[k] = (ESC_SUPPLY_V * 100.0) as u16;
                            amps[k] = (s.rotor_power_w[m] / ESC_SUPPLY_V * 100.0).round() as u16;
                            count[k] = (s.time_s * 10.0) as u16;
                        }
                    }
                    let temperature = [40u8; 4];
                    let totalcurrent = [0u16; 4];
                    macro_rules! group {
                        ($variant:ident, $data:ident) => {
                            emit(MavMessage::$variant(apm::$data {
                                temperature,
                                voltage: volts,
                                current: amps,
                                totalcurrent,
                                rpm: rpms,
                                count,
                            }))
                        };
                    }
                    match g {
                        0 => group!(ESC_TELEMETRY_1_TO_4, ESC_TELEMETRY_1_TO_4_DATA),
                        1 => group!(ESC_TELEMETRY_5_TO_8, ESC_TELEMETRY_5_TO_8_DATA),
                        2 => group!(ESC_TELEMETRY_9_TO_12, ESC_TELEMETRY_9_TO_12_DATA),
                        _ => group!(ESC_TELEMETRY_13_TO_16, ESC_TELEMETRY_13_TO_16_DATA),
                    }
                }
            }
            Stream::ExtendedSysState => emit(MavMessage::EXTENDED_SYS_STATE(
                apm::EXTENDED_SYS_STATE_DATA {
                    vtol_state: apm::MavVtolState::MAV_VTOL_STATE_UNDEFINED,
                    landed_state: apm::MavLandedState::MAV_LANDED_STATE_IN_AIR,
                },
            )),
        }
    }
}

/// rad/s to rpm.
/// When a stream sample sent at `now_s`, due at `due_s`, is followed by the next: one
/// interval on, on the stream's steady clock, unless this one went out half an interval or
/// more late; then one interval after it, so that a late sample and the next never go out
/// back to back (PX4's `MavlinkStream::update` rule: a fixed increment while the time since
/// the last send is under 1.5 intervals, the actual send time after).
fn next_sample_s(due_s: f64, interval_s: f64, now_s: f64) -> f64 {
    if now_s - due_s < 0.5 * interval_s {
        due_s + interval_s
    } else {
        now_s + interval_s
    }
}

fn rpm(omega_rad_s: f64) -> f64 {
    omega_rad_s * 60.0 / std::f64::consts::TAU
}

/// The output stage: the personality and where each motor is.
struct Outputs<'a> {
    personality: &'a Personality,
    motor_channels: &'a [usize],
}

impl Outputs<'_> {
    /// Every output channel's pulse, µs (0 on a channel no motor drives): each motor's speed
    /// command as a thrust demand `(Ω_cmd/Ω_max)²` through the personality's curve.
    fn pulses_us(&self, s: &Snapshot) -> [f64; CHANNELS] {
        let mut pulses = [0.0; CHANNELS];
        for (motor, &ch) in self.motor_channels.iter().enumerate() {
            let speed = (s.rotor_cmd[motor] / s.max_rotor_speed).clamp(0.0, 1.0);
            pulses[ch] = self.personality.pulse_us(ch, speed * speed);
        }
        pulses
    }

    /// Outputs up to the highest one a motor drives.
    fn output_count(&self) -> usize {
        self.motor_channels.iter().max().map_or(0, |c| c + 1)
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

fn stream_of(id: f32, kind: AutopilotKind) -> Option<Stream> {
    if id.is_finite() && id >= 0.0 && id.fract() == 0.0 {
        Stream::from_message_id(id as u32, kind)
    } else {
        None
    }
}

#[cfg(test)]
mod tests;
