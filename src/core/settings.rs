//! The part of the configuration the core works from. It is made only from a configuration
//! that passed [`Config::validate`], so it carries no checks of its own.

use nalgebra::Matrix3;

use crate::airframe::Airframe;
use crate::config::{Config, ConfigError};
use crate::core::effectiveness::AuthorityLimits;
use crate::core::inputs::{self, MotorMap, StreamSpec};
use crate::thrust_model::ThrustModel;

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
    /// The vehicle with its arm, without the payload, kg: with the payload the model
    /// counts, the weight a hover holds.
    pub mass_kg: f64,
    pub gravity_m_s2: f64,
    pub airframe: Airframe,
    /// Motor i's output channel, 1-based (`vehicle.output_channels`).
    pub output_channels: Vec<u8>,
    /// What a motor output's value means (`vehicle.thrust_model` and its parameters).
    pub thrust_model: ThrustModel,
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
    /// Per-joint speed limits while swinging (the base's own, then the others').
    pub max_joint_speed_rad_s: [f64; 4],
    /// Per-joint acceleration limits while swinging.
    pub max_joint_accel_rad_s2: [f64; 4],
    /// Bound on each joint's roll/pitch reaction torque from its acceleration, N·m (0: none).
    pub max_reaction_torque_nm: f64,
    /// Joint speed when going home (start-up, idle, failsafe) and when changing branch.
    pub return_speed_rad_s: f64,
    pub gripper_open_rad: f64,
    pub gripper_closed_rad: f64,
    /// Above this yaw rate the swing stands down (see `daemon.max_swing_yaw_rate_rad_s`).
    pub swing_max_yaw_rate_rad_s: f64,
    /// How fast the arm's torque may change standing down and resuming, N·m/s
    /// (`daemon.stand_down_torque_rate_nm_s`).
    pub stand_down_torque_rate_nm_s: f64,
    /// Standing down, above this yaw rate the arm goes home (`daemon.spin_home_yaw_rate_rad_s`).
    pub spin_home_yaw_rate_rad_s: f64,
    /// The swing's authority over the observer's disturbance (`daemon.authority_*`).
    pub authority: AuthorityLimits,
    /// The swing leaves the arm's tilt torque alone (`daemon.keep_arm_tilt_torque`).
    pub keep_arm_tilt_torque: bool,
    /// The swing waits while the autopilot reports its vehicle not in the air
    /// (`daemon.swing_only_in_air`).
    pub swing_only_in_air: bool,
    /// This many consecutive failed reads of one servo make a fault.
    pub servo_miss_limit: u32,
    /// What a servo loses when it reboots, written when a servo fault stands
    /// ([`crate::servo_setup::restore`]).
    pub servo_restore: Vec<crate::core::RegisterWrite>,
}

impl CoreSettings {
    /// The streams the daemon asks the autopilot for, and `aadc doctor` expects.
    pub fn required_streams(&self) -> Vec<StreamSpec> {
        inputs::required_streams(
            self.rate_source,
            self.torque_source,
            self.attitude_hz,
            self.actuator_hz,
        )
    }

    /// How the motors are read: the torque source through the channel map and thrust curve.
    pub fn motor_map(&self) -> MotorMap {
        MotorMap {
            source: self.torque_source,
            output_channels: self.output_channels.clone(),
            thrust_model: self.thrust_model,
            omega_max_rad_s: self.airframe.omega_max(),
        }
    }

    /// The core's settings from the configuration, after the configuration's checks
    /// ([`Config::validate`], the one place every value is checked): every driver builds the
    /// core's settings here, so a value `aadc config` accepts is one `aadc run`, `aadc sim`
    /// and `aadc doctor` accept too, even after a driver has adjusted the configuration (the
    /// simulation's payload, the sweep's draws). `require_signed` follows whether a signing
    /// key is configured.
    pub fn from_config(config: &Config) -> Result<Self, ConfigError> {
        config.validate("in use")?;
        let v = &config.vehicle;
        let m = &config.mavlink;
        let s = &config.servos;
        let d = &config.daemon;
        let airframe = Airframe::from_config(v).map_err(|e| ConfigError::Invalid {
            origin: "in use".into(),
            key: "vehicle".into(),
            expected: "a vehicle the airframe model accepts".into(),
            got: e.to_string(),
        })?;
        Ok(CoreSettings {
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
            mass_kg: config.mass_with_arm_kg(),
            gravity_m_s2: v.gravity_m_s2,
            output_channels: crate::thrust_model::output_channels(
                &v.output_channels,
                airframe.rotor_count(),
            ),
            airframe,
            thrust_model: ThrustModel::from_config(v),
            eso_bandwidth: config.observer.bandwidth_rad_s,
            observer_arm_motion: config.observer.arm_motion,
            w1: config.solver.w1[0],
            w2: config.solver.w2[0],
            d_s: config.solver.d_s_m,
            load_kg: config.arm.payload_kg,
            load_held_at_start: config.arm.payload_kg > 0.0,
            joint_ids: s.joint_ids,
            gripper_id: s.gripper_id,
            signs: s.signs,
            zero_offsets_rad: s.zero_offsets_rad,
            home_pose: s.home_pose_rad,
            max_joint_speed_rad_s: base_and_others(
                s.base_joint_speed_rad_s,
                s.max_joint_speed_rad_s,
            ),
            max_joint_accel_rad_s2: base_and_others(
                s.base_joint_accel_rad_s2,
                s.max_joint_accel_rad_s2,
            ),
            max_reaction_torque_nm: s.max_reaction_torque_nm,
            return_speed_rad_s: (0.25 * s.max_joint_speed_rad_s).min(0.5),
            gripper_open_rad: s.gripper_open_rad,
            gripper_closed_rad: s.gripper_closed_rad,
            swing_max_yaw_rate_rad_s: config.daemon.max_swing_yaw_rate_rad_s,
            stand_down_torque_rate_nm_s: config.daemon.stand_down_torque_rate_nm_s,
            spin_home_yaw_rate_rad_s: config.daemon.spin_home_yaw_rate_rad_s,
            authority: AuthorityLimits {
                window_s: config.daemon.authority_window_s,
                rate_per_s: config.daemon.authority_rate_per_s,
                floor_nm: config.daemon.authority_floor_nm,
                min: config.daemon.authority_min,
                band_rad_s: config.daemon.authority_band_rad_s,
            },
            keep_arm_tilt_torque: config.daemon.keep_arm_tilt_torque,
            swing_only_in_air: config.daemon.swing_only_in_air,
            servo_miss_limit: 3,
            servo_restore: crate::servo_setup::restore(s),
        })
    }
}

/// Joint 1's value, then the same value for joints 2-4.
fn base_and_others(base: f64, others: f64) -> [f64; 4] {
    [base, others, others, others]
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
        let e = CoreSettings::from_config(&c).unwrap_err();
        assert!(
            matches!(&e, ConfigError::Invalid { key, .. } if key == "solver.w1[2]"),
            "{e}"
        );
    }
}
