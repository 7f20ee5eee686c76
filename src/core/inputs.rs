//! The rules for what the daemon takes from the autopilot, used by the core and by
//! `aadc doctor` alike: which heartbeat is an autopilot's, which streams a configuration
//! needs, how a sample is validated, and how motor reports become rotor speeds.

use mavlink::MessageData;
use mavlink::dialects::ardupilotmega::{
    ACTUATOR_OUTPUT_STATUS_DATA, ATTITUDE_QUATERNION_DATA, ESC_STATUS_DATA,
    ESC_TELEMETRY_1_TO_4_DATA, ESC_TELEMETRY_5_TO_8_DATA, ESC_TELEMETRY_9_TO_12_DATA,
    ESC_TELEMETRY_13_TO_16_DATA, EXTENDED_SYS_STATE_DATA, HEARTBEAT_DATA, HIGHRES_IMU_DATA,
    MavAutopilot, MavMessage, MavType, SERVO_OUTPUT_RAW_DATA,
};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use crate::config::{RateSource, TorqueSource};
use crate::routing::FrameKind;
use crate::thrust_model::{PWM_LIMITS_US, ThrustModel};

/// Whether a heartbeat is an autopilot's (not a ground station's or a companion computer's).
pub fn is_autopilot(hb: &HEARTBEAT_DATA) -> bool {
    hb.autopilot != MavAutopilot::MAV_AUTOPILOT_INVALID
        && hb.mavtype != MavType::MAV_TYPE_GCS
        && hb.mavtype != MavType::MAV_TYPE_ONBOARD_CONTROLLER
}

/// The MAVLink message id and name of a torque source, to request and report it (for ESC
/// telemetry the first group's: ArduPilot sends every group on that one request).
pub fn torque_source_message(source: TorqueSource) -> (u32, &'static str) {
    match source {
        TorqueSource::ActuatorOutputStatus => (
            ACTUATOR_OUTPUT_STATUS_DATA::ID,
            ACTUATOR_OUTPUT_STATUS_DATA::NAME,
        ),
        TorqueSource::ServoOutputRaw => (SERVO_OUTPUT_RAW_DATA::ID, SERVO_OUTPUT_RAW_DATA::NAME),
        TorqueSource::EscStatus => (ESC_STATUS_DATA::ID, ESC_STATUS_DATA::NAME),
        TorqueSource::EscTelemetry => (
            ESC_TELEMETRY_1_TO_4_DATA::ID,
            ESC_TELEMETRY_1_TO_4_DATA::NAME,
        ),
    }
}

/// A torque source as `mavlink.torque_source` names it (`servo_output_raw`).
pub fn torque_source_key(source: TorqueSource) -> String {
    serde_json::to_value(source)
        .ok()
        .and_then(|v| v.as_str().map(str::to_string))
        .unwrap_or_default()
}

/// Every message id a torque source arrives in.
pub fn torque_source_messages(source: TorqueSource) -> &'static [u32] {
    match source {
        TorqueSource::ActuatorOutputStatus => &[ACTUATOR_OUTPUT_STATUS_DATA::ID],
        TorqueSource::ServoOutputRaw => &[SERVO_OUTPUT_RAW_DATA::ID],
        TorqueSource::EscStatus => &[ESC_STATUS_DATA::ID],
        TorqueSource::EscTelemetry => &[
            ESC_TELEMETRY_1_TO_4_DATA::ID,
            ESC_TELEMETRY_5_TO_8_DATA::ID,
            ESC_TELEMETRY_9_TO_12_DATA::ID,
            ESC_TELEMETRY_13_TO_16_DATA::ID,
        ],
    }
}

/// Every torque source.
pub const TORQUE_SOURCES: [TorqueSource; 4] = [
    TorqueSource::ActuatorOutputStatus,
    TorqueSource::ServoOutputRaw,
    TorqueSource::EscStatus,
    TorqueSource::EscTelemetry,
];

/// Whether the daemon takes messages with this id at all, whatever its configuration: a
/// heartbeat, a request to it (parameters and commands, [`FrameKind::Request`]), the attitude,
/// the raw gyro, any torque source, the landed state. The link parses no other message (it
/// still routes and records the frame): an autopilot streams many the daemon has no use for
/// (ATTITUDE, LOCAL_POSITION_NED, ... at up to 100 Hz each), and decoding them cost more than
/// the rest of their way.
pub fn is_taken(message_id: u32) -> bool {
    FrameKind::of_message_id(message_id) != FrameKind::Other
        || message_id == ATTITUDE_QUATERNION_DATA::ID
        || message_id == HIGHRES_IMU_DATA::ID
        || message_id == EXTENDED_SYS_STATE_DATA::ID
        || TORQUE_SOURCES
            .iter()
            .any(|s| torque_source_messages(*s).contains(&message_id))
}

/// Whether an autopilot of this kind sends the torque source at all: ArduPilot has no
/// ACTUATOR_OUTPUT_STATUS and no ESC_STATUS stream, PX4 no ESC_TELEMETRY_*
/// (../shared/reference/mavlink.md §2, airframes.md §5). `None` for another autopilot.
pub fn autopilot_sends(autopilot: MavAutopilot, source: TorqueSource) -> Option<bool> {
    match autopilot {
        MavAutopilot::MAV_AUTOPILOT_PX4 => Some(source != TorqueSource::EscTelemetry),
        MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA => Some(matches!(
            source,
            TorqueSource::ServoOutputRaw | TorqueSource::EscTelemetry
        )),
        _ => None,
    }
}

/// One stream the daemon asks the autopilot for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StreamSpec {
    pub message_id: u32,
    pub name: &'static str,
    pub rate_hz: f64,
    /// The configuration key that sets the rate.
    pub rate_key: &'static str,
}

/// The streams a configuration needs, in the order they are requested: the attitude, the
/// separate rate source if one is configured, the motor outputs.
pub fn required_streams(
    rate_source: RateSource,
    torque_source: TorqueSource,
    attitude_hz: f64,
    actuator_hz: f64,
) -> Vec<StreamSpec> {
    let mut streams = vec![StreamSpec {
        message_id: ATTITUDE_QUATERNION_DATA::ID,
        name: ATTITUDE_QUATERNION_DATA::NAME,
        rate_hz: attitude_hz,
        rate_key: "mavlink.attitude_hz",
    }];
    if rate_source == RateSource::HighresImu {
        streams.push(StreamSpec {
            message_id: HIGHRES_IMU_DATA::ID,
            name: HIGHRES_IMU_DATA::NAME,
            rate_hz: attitude_hz,
            rate_key: "mavlink.attitude_hz",
        });
    }
    let (message_id, name) = torque_source_message(torque_source);
    streams.push(StreamSpec {
        message_id,
        name,
        rate_hz: actuator_hz,
        rate_key: "mavlink.actuator_hz",
    });
    streams
}

/// Why a sample was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputError {
    NonFinite,
    NotUnitQuaternion,
    RateTooHigh,
}

/// How far from 1 a quaternion's norm may be (float32 round-off is ~1e-7; an autopilot's
/// estimator keeps it within 1e-4; anything further is a corrupt sample).
const QUATERNION_NORM_TOLERANCE: f64 = 1e-2;

/// An attitude/rate sample at the autopilot's timestamp.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeSample {
    pub t_s: f64,
    pub attitude: UnitQuaternion<f64>,
    pub rates: Vector3<f64>,
}

pub fn attitude_quaternion(
    a: &ATTITUDE_QUATERNION_DATA,
    max_rate: f64,
) -> Result<AttitudeSample, InputError> {
    let q = [a.q1, a.q2, a.q3, a.q4].map(f64::from);
    let rates = Vector3::new(a.rollspeed, a.pitchspeed, a.yawspeed).map(f64::from);
    if q.iter().chain(rates.iter()).any(|v| !v.is_finite()) {
        return Err(InputError::NonFinite);
    }
    let quaternion = Quaternion::new(q[0], q[1], q[2], q[3]);
    if (quaternion.norm() - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
        return Err(InputError::NotUnitQuaternion);
    }
    check_rates(&rates, max_rate)?;
    Ok(AttitudeSample {
        t_s: f64::from(a.time_boot_ms) * 1e-3,
        attitude: UnitQuaternion::from_quaternion(quaternion),
        rates,
    })
}

/// HIGHRES_IMU's gyro as body rates, at its timestamp (s).
pub fn highres_imu(
    imu: &HIGHRES_IMU_DATA,
    max_rate: f64,
) -> Result<(f64, Vector3<f64>), InputError> {
    let rates = Vector3::new(imu.xgyro, imu.ygyro, imu.zgyro).map(f64::from);
    if rates.iter().any(|v| !v.is_finite()) {
        return Err(InputError::NonFinite);
    }
    check_rates(&rates, max_rate)?;
    Ok((imu.time_usec as f64 * 1e-6, rates))
}

fn check_rates(rates: &Vector3<f64>, max_rate: f64) -> Result<(), InputError> {
    if rates.iter().any(|v| v.abs() > max_rate) {
        Err(InputError::RateTooHigh)
    } else {
        Ok(())
    }
}

/// Why a motor report gives no rotor speeds.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MotorError {
    #[error("the report has {got} outputs, motor {motor} is on output channel {channel}")]
    MissingChannel {
        motor: usize,
        channel: usize,
        got: usize,
    },
    #[error(
        "motor {motor} (output channel {channel}) reports {value} µs, not a pulse an ESC is driven with"
    )]
    BadPulse {
        motor: usize,
        channel: usize,
        value: f64,
    },
    #[error("motor {motor} reports {value} rpm")]
    BadRpm { motor: usize, value: f64 },
    #[error(
        "motor {motor} reports {value} rpm, over {limit_rpm:.0} rpm (twice the configured full-thrust speed)"
    )]
    RpmTooHigh {
        motor: usize,
        value: f64,
        limit_rpm: f64,
    },
}

/// The fastest a measured rotor speed may be, as a multiple of the configured full-thrust
/// speed: twice it is four times full thrust, which no motor of the airframe makes. A
/// reading beyond it is an ESC's glitch (a telemetry frame's all-ones value, a wrapped
/// counter), and taken as a speed it would be a torque of thousands of N·m in the observer.
const MAX_SPEED_OVER_FULL_THRUST: f64 = 2.0;

/// How the daemon reads the vehicle's motors: the message, each motor's output channel and
/// the thrust curve that made the channel's value (`crate::thrust_model`).
#[derive(Debug, Clone, PartialEq)]
pub struct MotorMap {
    pub source: TorqueSource,
    /// Motor i's output channel, 1-based (`vehicle.output_channels`).
    pub output_channels: Vec<u8>,
    pub thrust_model: ThrustModel,
    /// The rotor speed at full thrust, rad/s.
    pub omega_max_rad_s: f64,
}

/// Turns motor reports into rotor speeds (rad/s, motor order): ACTUATOR_OUTPUT_STATUS and
/// SERVO_OUTPUT_RAW carry each output channel's pulse (µs) and go through the channel map and
/// the thrust curve; ESC_STATUS carries rpm in motor order and ESC_TELEMETRY_1_TO_4, 5_TO_8,
/// ... rpm by output channel, four a message, so a set is complete once the message carrying
/// the last needed slot has come (earlier slots keep their latest value).
#[derive(Debug, Clone)]
pub struct MotorReader {
    map: MotorMap,
    /// Latest rpm per ESC slot (motor index for ESC_STATUS, channel − 1 for ESC telemetry).
    rpm: Vec<Option<f64>>,
    /// The ESC slot of each motor, and the last slot a complete set needs.
    slots: Vec<usize>,
    last_slot: usize,
}

impl MotorReader {
    pub fn new(map: MotorMap) -> Self {
        let slots: Vec<usize> = match map.source {
            TorqueSource::EscStatus => (0..map.output_channels.len()).collect(),
            _ => map
                .output_channels
                .iter()
                .map(|&c| usize::from(c).saturating_sub(1))
                .collect(),
        };
        let last_slot = slots.iter().copied().max().unwrap_or(0);
        Self {
            rpm: vec![None; last_slot + 1],
            slots,
            last_slot,
            map,
        }
    }

    pub fn map(&self) -> &MotorMap {
        &self.map
    }

    /// Feeds one message: `None` when it is not the configured source (another
    /// SERVO_OUTPUT_RAW port, an ESC set not yet complete), else the rotor speeds in motor
    /// order or why the report is unusable.
    pub fn take(&mut self, msg: &MavMessage) -> Option<Result<Vec<f64>, MotorError>> {
        match (self.map.source, msg) {
            (TorqueSource::ActuatorOutputStatus, MavMessage::ACTUATOR_OUTPUT_STATUS(a)) => {
                // PX4 sets `active` to the number of outputs it filled.
                let active = (a.active as usize).min(a.actuator.len());
                Some(
                    self.speeds_from_pulses(
                        &a.actuator[..active]
                            .iter()
                            .map(|&v| f64::from(v))
                            .collect::<Vec<_>>(),
                    ),
                )
            }
            (TorqueSource::ServoOutputRaw, MavMessage::SERVO_OUTPUT_RAW(s)) => {
                if s.port != 0 {
                    return None; // port 1 carries outputs 17-32, no motor's
                }
                let all = [
                    s.servo1_raw,
                    s.servo2_raw,
                    s.servo3_raw,
                    s.servo4_raw,
                    s.servo5_raw,
                    s.servo6_raw,
                    s.servo7_raw,
                    s.servo8_raw,
                    s.servo9_raw,
                    s.servo10_raw,
                    s.servo11_raw,
                    s.servo12_raw,
                    s.servo13_raw,
                    s.servo14_raw,
                    s.servo15_raw,
                    s.servo16_raw,
                ];
                Some(self.speeds_from_pulses(&all.map(f64::from)))
            }
            (TorqueSource::EscStatus, MavMessage::ESC_STATUS(e)) => {
                self.take_rpm(usize::from(e.index), e.rpm.map(f64::from))
            }
            (TorqueSource::EscTelemetry, msg) => {
                let (first, rpm) = match msg {
                    MavMessage::ESC_TELEMETRY_1_TO_4(e) => (0, e.rpm),
                    MavMessage::ESC_TELEMETRY_5_TO_8(e) => (4, e.rpm),
                    MavMessage::ESC_TELEMETRY_9_TO_12(e) => (8, e.rpm),
                    MavMessage::ESC_TELEMETRY_13_TO_16(e) => (12, e.rpm),
                    _ => return None,
                };
                self.take_rpm(first, rpm.map(f64::from))
            }
            _ => None,
        }
    }

    /// Whether `id` is a message of the configured source (ESC telemetry comes as several).
    pub fn is_source(&self, id: u32) -> bool {
        torque_source_messages(self.map.source).contains(&id)
    }

    fn speeds_from_pulses(&self, pulses_us: &[f64]) -> Result<Vec<f64>, MotorError> {
        let (lo, hi) = PWM_LIMITS_US;
        self.slots
            .iter()
            .enumerate()
            .map(|(i, &slot)| {
                let (motor, channel) = (i + 1, slot + 1);
                let Some(&p) = pulses_us.get(slot) else {
                    return Err(MotorError::MissingChannel {
                        motor,
                        channel,
                        got: pulses_us.len(),
                    });
                };
                // 0 is an output no one drives; NaN or a value outside any ESC's range is
                // not a motor command (a normalised value here is a misconfigured source).
                if !(p.is_finite() && (lo..=hi).contains(&p)) {
                    return Err(MotorError::BadPulse {
                        motor,
                        channel,
                        value: p,
                    });
                }
                Ok(self.map.thrust_model.speed_fraction(i, p) * self.map.omega_max_rad_s)
            })
            .collect()
    }

    fn take_rpm(&mut self, first: usize, rpm: [f64; 4]) -> Option<Result<Vec<f64>, MotorError>> {
        let limit_rpm =
            MAX_SPEED_OVER_FULL_THRUST * self.map.omega_max_rad_s * 60.0 / std::f64::consts::TAU;
        if first > self.last_slot {
            return None;
        }
        for (k, v) in rpm.into_iter().enumerate() {
            if let Some(slot) = self.rpm.get_mut(first + k) {
                *slot = Some(v);
            }
        }
        if first + 4 <= self.last_slot {
            return None;
        }
        let mut speeds = Vec::with_capacity(self.slots.len());
        for (i, &slot) in self.slots.iter().enumerate() {
            let v = self.rpm[slot]?;
            // Negative rpm (an ESC turning backwards) is no thrust the model knows.
            if !(v.is_finite() && v >= 0.0) {
                return Some(Err(MotorError::BadRpm {
                    motor: i + 1,
                    value: v,
                }));
            }
            if v > limit_rpm {
                return Some(Err(MotorError::RpmTooHigh {
                    motor: i + 1,
                    value: v,
                    limit_rpm,
                }));
            }
            speeds.push(v * std::f64::consts::TAU / 60.0);
        }
        Some(Ok(speeds))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Config, ThrustModelKind};
    use mavlink::dialects::ardupilotmega::{ESC_TELEMETRY_1_TO_4_DATA, ESC_TELEMETRY_5_TO_8_DATA};

    fn reader(source: TorqueSource, channels: &[u8], kind: ThrustModelKind) -> MotorReader {
        let mut v = Config::default().vehicle;
        v.thrust_model = kind;
        MotorReader::new(MotorMap {
            source,
            output_channels: channels.to_vec(),
            thrust_model: ThrustModel::from_config(&v),
            omega_max_rad_s: 1100.0,
        })
    }

    fn esc_status(index: u8, rpm: [i32; 4]) -> MavMessage {
        MavMessage::ESC_STATUS(ESC_STATUS_DATA {
            index,
            rpm,
            ..Default::default()
        })
    }

    /// The link parses what any configuration asks for (its streams, every message of its
    /// torque source), the heartbeats and the requests; not the streams an autopilot sends
    /// unasked.
    #[test]
    fn what_any_configuration_reads_is_taken_and_the_unasked_streams_are_not() {
        use mavlink::dialects::ardupilotmega::{
            ATTITUDE_DATA, COMMAND_INT_DATA, COMMAND_LONG_DATA, LOCAL_POSITION_NED_DATA,
            PARAM_REQUEST_LIST_DATA, PARAM_REQUEST_READ_DATA, PARAM_SET_DATA, SYS_STATUS_DATA,
        };
        for rate in [RateSource::AttitudeQuaternion, RateSource::HighresImu] {
            for torque in TORQUE_SOURCES {
                for s in required_streams(rate, torque, 200.0, 200.0) {
                    assert!(is_taken(s.message_id), "{} ({rate:?}, {torque:?})", s.name);
                }
                for &id in torque_source_messages(torque) {
                    assert!(is_taken(id), "{id} of {torque:?}");
                }
            }
        }
        for id in [
            HEARTBEAT_DATA::ID,
            PARAM_REQUEST_LIST_DATA::ID,
            PARAM_REQUEST_READ_DATA::ID,
            PARAM_SET_DATA::ID,
            COMMAND_LONG_DATA::ID,
            COMMAND_INT_DATA::ID,
        ] {
            assert!(is_taken(id), "{id}");
        }
        for id in [
            ATTITUDE_DATA::ID,
            LOCAL_POSITION_NED_DATA::ID,
            SYS_STATUS_DATA::ID,
        ] {
            assert!(!is_taken(id), "{id}");
        }
    }

    #[test]
    fn actuator_output_status_is_read_in_us_through_the_channel_map() {
        let mut r = reader(
            TorqueSource::ActuatorOutputStatus,
            &[2, 1, 3, 4, 5, 8],
            ThrustModelKind::SpeedLinear,
        );
        let mut actuator = [0.0f32; 32];
        for (ch, us) in [1500.0, 1200.0, 1300.0, 1400.0, 1600.0, 0.0, 0.0, 1900.0]
            .iter()
            .enumerate()
        {
            actuator[ch] = *us;
        }
        let msg = |active, actuator| {
            MavMessage::ACTUATOR_OUTPUT_STATUS(ACTUATOR_OUTPUT_STATUS_DATA {
                time_usec: 0,
                active,
                actuator,
            })
        };
        let w = r.take(&msg(8, actuator)).unwrap().unwrap();
        let want = [0.2, 0.5, 0.3, 0.4, 0.6, 0.9].map(|s| s * 1100.0);
        for (got, want) in w.iter().zip(want) {
            assert!((got - want).abs() < 1e-9, "{w:?}");
        }
        // Fewer outputs than the highest motor channel: an error naming it, not a cut.
        assert_eq!(
            r.take(&msg(6, actuator)).unwrap().unwrap_err(),
            MotorError::MissingChannel {
                motor: 6,
                channel: 8,
                got: 6
            }
        );
        // A normalised value (the wrong unit) is no pulse.
        actuator[0] = 0.5;
        assert!(matches!(
            r.take(&msg(8, actuator)).unwrap(),
            Err(MotorError::BadPulse {
                motor: 2,
                channel: 1,
                ..
            })
        ));
    }

    #[test]
    fn servo_output_raw_port_0_carries_sixteen_outputs_through_ardupilots_curve() {
        let mut r = reader(
            TorqueSource::ServoOutputRaw,
            &[11, 12, 13, 14, 15, 16],
            ThrustModelKind::Ardupilot,
        );
        let raw = |port| {
            MavMessage::SERVO_OUTPUT_RAW(SERVO_OUTPUT_RAW_DATA {
                port,
                servo11_raw: 1150,
                servo12_raw: 1950,
                servo13_raw: 1550,
                servo14_raw: 1550,
                servo15_raw: 1550,
                servo16_raw: 1550,
                ..Default::default()
            })
        };
        assert!(r.take(&raw(1)).is_none(), "port 1 is outputs 17-32");
        let w = r.take(&raw(0)).unwrap().unwrap();
        // MOT_SPIN_MIN's pulse is zero thrust, MOT_SPIN_MAX's full; 1550 µs is r = 0.5.
        let half = (0.65f64 * 0.25 + 0.35 * 0.5).sqrt() * 1100.0;
        assert!(w[0].abs() < 1e-9 && (w[1] - 1100.0).abs() < 1e-9, "{w:?}");
        assert!((w[2] - half).abs() < 1e-9, "{w:?}");
    }

    #[test]
    fn esc_telemetry_is_by_output_channel_and_complete_with_the_last_group() {
        let mut r = reader(
            TorqueSource::EscTelemetry,
            &[3, 4, 5, 6, 7, 8],
            ThrustModelKind::SpeedLinear,
        );
        assert!(r.is_source(ESC_TELEMETRY_5_TO_8_DATA::ID));
        let g1 = MavMessage::ESC_TELEMETRY_1_TO_4(ESC_TELEMETRY_1_TO_4_DATA {
            rpm: [9, 9, 600, 1200],
            ..Default::default()
        });
        let g2 = MavMessage::ESC_TELEMETRY_5_TO_8(ESC_TELEMETRY_5_TO_8_DATA {
            rpm: [1800, 2400, 3000, 3600],
            ..Default::default()
        });
        assert!(r.take(&g2).is_none(), "motors 1-2 not heard yet");
        assert!(
            r.take(&g1).is_none(),
            "the set completes with the group of the last channel"
        );
        let w = r.take(&g2).unwrap().unwrap();
        let want = [600.0, 1200.0, 1800.0, 2400.0, 3000.0, 3600.0]
            .map(|rpm: f64| rpm * std::f64::consts::TAU / 60.0);
        assert_eq!(w, want.to_vec());
        // ESC_STATUS is the wrong source for this reader.
        assert!(
            r.take(&MavMessage::ESC_STATUS(ESC_STATUS_DATA::default()))
                .is_none()
        );
    }

    #[test]
    fn esc_status_is_in_motor_order_and_a_reversed_esc_is_an_error() {
        let mut r = reader(
            TorqueSource::EscStatus,
            &[6, 5, 4, 3, 2, 1],
            ThrustModelKind::SpeedLinear,
        );
        assert!(r.take(&esc_status(0, [60, 120, 180, 240])).is_none());
        let w = r.take(&esc_status(4, [300, -360, 0, 0])).unwrap();
        assert_eq!(
            w,
            Err(MotorError::BadRpm {
                motor: 6,
                value: -360.0
            })
        );
        let w = r.take(&esc_status(4, [300, 360, 0, 0])).unwrap().unwrap();
        assert!((w[0] - std::f64::consts::TAU).abs() < 1e-12 && w.len() == 6);
    }

    /// A glitching ESC's reading (DShot telemetry's all-ones 65535, an i32 counter gone
    /// wild) is refused naming the motor; a speed under twice full thrust's is still taken.
    #[test]
    fn an_rpm_beyond_twice_the_full_thrust_speed_is_refused() {
        let full_rpm = 1100.0 * 60.0 / std::f64::consts::TAU;
        let mut r = reader(
            TorqueSource::EscTelemetry,
            &[1, 2, 3, 4],
            ThrustModelKind::SpeedLinear,
        );
        let telemetry = |rpm| {
            MavMessage::ESC_TELEMETRY_1_TO_4(ESC_TELEMETRY_1_TO_4_DATA {
                rpm,
                ..Default::default()
            })
        };
        let fast = (1.9 * full_rpm) as u16;
        let w = r
            .take(&telemetry([fast, 7000, 7000, 7000]))
            .unwrap()
            .unwrap();
        assert!((w[0] / 1100.0 - 1.9).abs() < 1e-3, "{w:?}");
        assert!(matches!(
            r.take(&telemetry([7000, 7000, u16::MAX, 7000])).unwrap(),
            Err(MotorError::RpmTooHigh { motor: 3, value, .. }) if value == 65535.0
        ));
        let mut r = reader(
            TorqueSource::EscStatus,
            &[1, 2, 3, 4, 5, 6],
            ThrustModelKind::SpeedLinear,
        );
        assert!(
            r.take(&esc_status(0, [7000, i32::MAX, 7000, 7000]))
                .is_none()
        );
        let e = r.take(&esc_status(4, [7000; 4])).unwrap().unwrap_err();
        assert!(matches!(e, MotorError::RpmTooHigh { motor: 2, .. }), "{e}");
        assert!(
            e.to_string().contains("motor 2 reports 2147483647 rpm"),
            "{e}"
        );
    }

    #[test]
    fn each_autopilot_sends_only_its_own_sources() {
        use MavAutopilot::*;
        use TorqueSource::*;
        assert_eq!(
            autopilot_sends(MAV_AUTOPILOT_ARDUPILOTMEGA, ActuatorOutputStatus),
            Some(false)
        );
        assert_eq!(
            autopilot_sends(MAV_AUTOPILOT_ARDUPILOTMEGA, EscStatus),
            Some(false)
        );
        assert_eq!(
            autopilot_sends(MAV_AUTOPILOT_ARDUPILOTMEGA, EscTelemetry),
            Some(true)
        );
        assert_eq!(
            autopilot_sends(MAV_AUTOPILOT_PX4, EscTelemetry),
            Some(false)
        );
        assert_eq!(
            autopilot_sends(MAV_AUTOPILOT_PX4, ActuatorOutputStatus),
            Some(true)
        );
        assert_eq!(autopilot_sends(MAV_AUTOPILOT_GENERIC, ServoOutputRaw), None);
    }
}
