//! The part of the configuration the core works from, checked once at start.

use nalgebra::Matrix3;

use crate::airframe::Airframe;

pub use crate::config::{RateSource, TorqueSource};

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
    /// The observer counts the arm's locked inertia and measured momentum (`observer.arm_motion`).
    pub observer_arm_motion: bool,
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
    /// Joint acceleration limit while swinging.
    pub max_joint_accel_rad_s2: f64,
    /// Joint speed when going home (start-up, idle, failsafe) and when changing branch.
    pub return_speed_rad_s: f64,
    pub gripper_open_rad: f64,
    pub gripper_closed_rad: f64,
    /// Above this yaw rate the swing stands down and the arm goes home (see `daemon.max_swing_yaw_rate_rad_s`).
    pub swing_max_yaw_rate_rad_s: f64,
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
            ("max_joint_accel_rad_s2", self.max_joint_accel_rad_s2),
            ("return_speed_rad_s", self.return_speed_rad_s),
            ("swing_max_yaw_rate_rad_s", self.swing_max_yaw_rate_rad_s),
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

impl CoreSettings {
    /// The core's settings from the configuration. `require_signed` follows whether a signing
    /// key is configured.
    pub fn from_config(config: &crate::config::Config) -> Result<Self, SettingsError> {
        let v = &config.vehicle;
        let m = &config.mavlink;
        let s = &config.servos;
        let d = &config.daemon;
        let airframe = Airframe::hex_x(
            v.rotor_arm_m,
            v.rotor_thrust_coeff,
            v.rotor_drag_coeff_m,
            v.motor_speed_max_rad_s,
        )
        .map_err(|e| SettingsError {
            field: "vehicle",
            problem: e.to_string(),
        })?;
        let scalar = |field: &'static str, values: &[f64]| {
            let first = values[0];
            if values.iter().all(|v| *v == first) {
                Ok(first)
            } else {
                Err(SettingsError {
                    field,
                    problem: format!(
                        "the daemon uses one weight for the whole diagonal, got {values:?}"
                    ),
                })
            }
        };
        let settings = CoreSettings {
            system_id: m.system_id,
            component_id: m.component_id,
            attitude_hz: m.attitude_hz,
            actuator_hz: m.actuator_hz,
            torque_source: m.torque_source,
            rate_source: m.rate_source,
            telemetry_hz: m.telemetry_hz,
            heartbeat_timeout_s: m.heartbeat_timeout_s,
            require_signed: !m.signing_key_file.is_empty(),
            cycle_hz: d.cycle_hz,
            failsafe_timeout_s: d.failsafe_timeout_s,
            enable_at_start: d.enable_at_start,
            inertia: Matrix3::from_diagonal(&v.inertia_kg_m2.into()),
            gravity_m_s2: v.gravity_m_s2,
            airframe,
            eso_bandwidth: config.observer.bandwidth_rad_s,
            observer_arm_motion: config.observer.arm_motion,
            w1: scalar("solver.w1", &config.solver.w1)?,
            w2: scalar("solver.w2", &config.solver.w2)?,
            d_s: config.solver.d_s_m,
            load_kg: config.arm.payload_kg,
            load_held_at_start: config.arm.payload_kg > 0.0,
            joint_ids: s.joint_ids,
            gripper_id: s.gripper_id,
            signs: s.signs,
            zero_offsets_rad: s.zero_offsets_rad,
            home_pose: s.home_pose_rad,
            max_joint_speed_rad_s: s.max_joint_speed_rad_s,
            max_joint_accel_rad_s2: s.max_joint_accel_rad_s2,
            return_speed_rad_s: (0.25 * s.max_joint_speed_rad_s).min(0.5),
            gripper_open_rad: s.gripper_open_rad,
            gripper_closed_rad: s.gripper_closed_rad,
            swing_max_yaw_rate_rad_s: d.max_swing_yaw_rate_rad_s,
            servo_miss_limit: 3,
        };
        settings.validate()?;
        Ok(settings)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_configuration_gives_valid_settings() {
        let s = CoreSettings::from_config(&crate::config::Config::default()).unwrap();
        assert_eq!(
            (s.component_id, s.cycle_hz, s.failsafe_timeout_s),
            (191, 100.0, 0.5)
        );
        assert_eq!(s.w1, 3.0);
        assert!(!s.require_signed && !s.enable_at_start);
        assert_eq!(s.airframe, Airframe::paper_hexarotor());
    }

    #[test]
    fn unequal_weights_are_refused_with_the_key() {
        let mut c = crate::config::Config::default();
        c.solver.w1 = [3.0, 3.0, 1.0];
        assert_eq!(
            CoreSettings::from_config(&c).unwrap_err().field,
            "solver.w1"
        );
    }
}
