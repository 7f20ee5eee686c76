//! The rules for what the daemon takes from the autopilot, used by the core and by
//! `aadc doctor` alike: which heartbeat is an autopilot's, which streams a configuration
//! needs, how a sample is validated, and how motor reports make one propeller wrench.

use mavlink::MessageData;
use mavlink::dialects::ardupilotmega::{
    ACTUATOR_OUTPUT_STATUS_DATA, ATTITUDE_QUATERNION_DATA, ESC_STATUS_DATA, HEARTBEAT_DATA,
    HIGHRES_IMU_DATA, MavAutopilot, MavMessage, MavType, SERVO_OUTPUT_RAW_DATA,
};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use crate::airframe::{Airframe, AirframeError, PropellerWrench};
use crate::config::{RateSource, TorqueSource};

/// Whether a heartbeat is an autopilot's (not a ground station's or a companion computer's).
pub fn is_autopilot(hb: &HEARTBEAT_DATA) -> bool {
    hb.autopilot != MavAutopilot::MAV_AUTOPILOT_INVALID
        && hb.mavtype != MavType::MAV_TYPE_GCS
        && hb.mavtype != MavType::MAV_TYPE_ONBOARD_CONTROLLER
}

/// The MAVLink message id and name of a torque source, to request and report it.
pub fn torque_source_message(source: TorqueSource) -> (u32, &'static str) {
    match source {
        TorqueSource::ActuatorOutputStatus => (
            ACTUATOR_OUTPUT_STATUS_DATA::ID,
            ACTUATOR_OUTPUT_STATUS_DATA::NAME,
        ),
        TorqueSource::ServoOutputRaw => (SERVO_OUTPUT_RAW_DATA::ID, SERVO_OUTPUT_RAW_DATA::NAME),
        TorqueSource::EscStatus => (ESC_STATUS_DATA::ID, ESC_STATUS_DATA::NAME),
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

/// Collects motor reports; ESC_STATUS carries four ESCs per message, so a hexarotor needs two.
#[derive(Debug, Clone)]
pub struct MotorAssembler {
    rpm: Vec<Option<i32>>,
}

impl MotorAssembler {
    pub fn new(rotors: usize) -> Self {
        Self {
            rpm: vec![None; rotors],
        }
    }

    /// Feeds one message; `None` when it is not the configured source (or not yet complete).
    pub fn take(
        &mut self,
        source: TorqueSource,
        msg: &MavMessage,
        airframe: &Airframe,
    ) -> Option<Result<PropellerWrench, AirframeError>> {
        let n = airframe.rotor_count();
        match (source, msg) {
            (TorqueSource::ActuatorOutputStatus, MavMessage::ACTUATOR_OUTPUT_STATUS(a)) => {
                if (a.active as usize) < n {
                    return Some(Err(AirframeError::WrongCount {
                        got: a.active as usize,
                        want: n,
                    }));
                }
                Some(airframe.wrench_from_normalised(&a.actuator[..n.min(32)]))
            }
            (TorqueSource::ServoOutputRaw, MavMessage::SERVO_OUTPUT_RAW(s)) => {
                if s.port != 0 {
                    return None; // outputs 9-16 live on port 1; motors are on the first port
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
                Some(airframe.wrench_from_pwm(&all[..n.min(16)]))
            }
            (TorqueSource::EscStatus, MavMessage::ESC_STATUS(e)) => {
                let first = e.index as usize;
                if first >= n {
                    return None;
                }
                for (k, rpm) in e.rpm.iter().enumerate() {
                    if let Some(slot) = self.rpm.get_mut(first + k) {
                        *slot = Some(*rpm);
                    }
                }
                // Complete once the message carrying the last motor has come.
                if first + 4 < n || self.rpm.iter().any(Option::is_none) {
                    return None;
                }
                let rpm: Vec<i32> = self.rpm.iter().map(|r| r.unwrap_or(0)).collect();
                Some(airframe.wrench_from_rpm(&rpm))
            }
            _ => None,
        }
    }
}
