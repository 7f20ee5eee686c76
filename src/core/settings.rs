//! The part of the configuration the core works from, checked once at start.

use nalgebra::Matrix3;

use crate::airframe::Airframe;

/// Which autopilot message carries the motor outputs the propeller torque is rebuilt from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TorqueSource {
    /// ACTUATOR_OUTPUT_STATUS, normalised (PX4).
    ActuatorOutputStatus,
    /// SERVO_OUTPUT_RAW, PWM µs (PX4 and ArduPilot).
    ServoOutputRaw,
    /// ESC_STATUS, measured rpm (PX4).
    EscStatus,
}

impl TorqueSource {
    /// The MAVLink message id to request.
    pub fn message_id(self) -> u32 {
        match self {
            Self::ActuatorOutputStatus => 375,
            Self::ServoOutputRaw => 36,
            Self::EscStatus => 291,
        }
    }

    pub fn message_name(self) -> &'static str {
        match self {
            Self::ActuatorOutputStatus => "ACTUATOR_OUTPUT_STATUS",
            Self::ServoOutputRaw => "SERVO_OUTPUT_RAW",
            Self::EscStatus => "ESC_STATUS",
        }
    }
}

/// Which message the body rates (and the observer's sample clock) come from. The attitude
/// (for gravity in the body frame) always comes from ATTITUDE_QUATERNION.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RateSource {
    AttitudeQuaternion,
    HighresImu,
}

/// Everything the core needs to know at start.
#[derive(Debug, Clone)]
pub struct CoreSettings {
    /// Our system id; 0 = take the autopilot's from its heartbeat.
    pub system_id: u8,
    pub component_id: u8,
    pub attitude_hz: f64,
    pub actuator_hz: f64,
    pub torque_source: TorqueSource,
    pub rate_source: RateSource,
    pub telemetry_hz: f64,
    pub heartbeat_timeout_s: f64,
    /// When set, PARAM_SET and commands must arrive signed.
    pub require_signed: bool,
    pub cycle_hz: f64,
    /// The autopilot's data may be this old before the supervisor goes to failsafe.
    pub failsafe_timeout_s: f64,
    pub enable_at_start: bool,
    pub inertia: Matrix3<f64>,
    pub gravity_m_s2: f64,
    pub airframe: Airframe,
    pub eso_bandwidth: [f64; 3],
    pub w1: f64,
    pub w2: f64,
    pub d_s: f64,
    /// The payload the model assumes while the gripper holds it.
    pub load_kg: f64,
    /// Whether the gripper holds the payload at start.
    pub load_held_at_start: bool,
    pub joint_ids: [u8; 4],
    pub gripper_id: u8,
    pub signs: [f64; 4],
    pub zero_offsets_rad: [f64; 4],
    pub home_pose: [f64; 4],
    /// Joint speed limit while swinging.
    pub max_joint_speed_rad_s: f64,
    /// Joint speed when going home (start-up, idle, failsafe) and when changing branch.
    pub return_speed_rad_s: f64,
    pub gripper_open_rad: f64,
    pub gripper_closed_rad: f64,
    /// This many consecutive failed reads of one servo make a fault.
    pub servo_miss_limit: u32,
}

/// A setting that makes no sense.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("daemon setting `{field}`: {problem}")]
pub struct SettingsError {
    pub field: &'static str,
    pub problem: String,
}

impl CoreSettings {
    pub fn validate(&self) -> Result<(), SettingsError> {
        let positive = [
            ("attitude_hz", self.attitude_hz),
            ("actuator_hz", self.actuator_hz),
            ("telemetry_hz", self.telemetry_hz),
            ("heartbeat_timeout_s", self.heartbeat_timeout_s),
            ("cycle_hz", self.cycle_hz),
            ("failsafe_timeout_s", self.failsafe_timeout_s),
            ("gravity_m_s2", self.gravity_m_s2),
            ("max_joint_speed_rad_s", self.max_joint_speed_rad_s),
            ("return_speed_rad_s", self.return_speed_rad_s),
        ];
        for (field, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(SettingsError {
                    field,
                    problem: format!("must be positive, got {v}"),
                });
            }
        }
        if self.signs.iter().any(|s| *s != 1.0 && *s != -1.0) {
            return Err(SettingsError {
                field: "signs",
                problem: "each must be 1 or -1".into(),
            });
        }
        if self.servo_miss_limit == 0 {
            return Err(SettingsError {
                field: "servo_miss_limit",
                problem: "must be at least 1".into(),
            });
        }
        Ok(())
    }
}
