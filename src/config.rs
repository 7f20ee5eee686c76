//! The one typed configuration of `aadc`: vehicle, arm, solver, observer, MAVLink, servos, daemon.
//!
//! Defaults are the paper's hexarotor with the OpenMANIPULATOR-X exactly as in method.md.
//! `Config::load` reads TOML, rejects unknown keys and checks every value, so a bad file fails
//! with an error naming the file, the key and what was expected.

mod comments;
mod signing;
mod validate;

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

pub use comments::to_commented_toml;

use crate::airframe::Rotor;
use crate::airframe::geometry::{Layout, MotorNumbering};

/// Why a configuration could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read. (The cause is in the message, not also a `source()`, so
    /// an error chain prints it once.)
    #[error("cannot read configuration file {path}: {error}")]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    /// The file is not valid TOML or does not match the schema (toml's message names the
    /// line, column and key).
    #[error("configuration file {origin}: {message}")]
    Parse { origin: String, message: String },
    /// The file `mavlink.signing_key_file` names cannot be read or is not a key.
    #[error("key `mavlink.signing_key_file`: signing key file {path}: {reason}")]
    SigningKey { path: PathBuf, reason: String },
    /// A value is out of range or inconsistent with another.
    #[error("configuration file {origin}: key `{key}`: expected {expected}, got {got}")]
    Invalid {
        origin: String,
        key: String,
        expected: String,
        got: String,
    },
}

/// The whole configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    pub vehicle: VehicleConfig,
    pub arm: ArmConfig,
    pub solver: SolverConfig,
    pub observer: ObserverConfig,
    pub mavlink: MavlinkConfig,
    pub servos: ServoConfig,
    pub daemon: DaemonConfig,
}

impl Config {
    /// The vehicle with its arm, without the payload, kg.
    pub fn mass_with_arm_kg(&self) -> f64 {
        self.vehicle.mass_kg + self.arm.links.iter().map(|l| l.mass_kg).sum::<f64>()
    }

    /// Reads, parses and validates the TOML file at `path`.
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|error| ConfigError::Io {
            path: path.to_path_buf(),
            error,
        })?;
        Config::from_toml_str(&text, &path.display().to_string())
    }

    /// Parses and validates TOML text; `origin` names the source in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Config, ConfigError> {
        let config: Config = toml::from_str(text).map_err(|e| {
            let key = e.span().and_then(|s| key_at(text, s.start));
            let message = e.to_string().trim_end().to_string();
            ConfigError::Parse {
                origin: origin.to_string(),
                message: match key {
                    Some(k) => format!("key `{k}`: {message}"),
                    None => message,
                },
            }
        })?;
        if let Some(d) = crate::toml_arrays::dropped_values(text, &config) {
            return Err(ConfigError::Invalid {
                origin: origin.to_string(),
                expected: d.expected(),
                got: d.got(),
                key: d.key,
            });
        }
        config.validate(origin)?;
        Ok(config)
    }

    /// The configuration at `path`, or the built-in default without one.
    pub fn load_or_default(path: Option<&Path>) -> Result<Config, ConfigError> {
        match path {
            Some(p) => Config::load(p),
            None => Ok(Config::default()),
        }
    }

    /// The MAVLink signing key `mavlink.signing_key_file` names, read and checked (`None`
    /// without one). `aadc run` signs with it; `aadc config` checks it the same way.
    pub fn signing_key(&self) -> Result<Option<[u8; 32]>, ConfigError> {
        match self.mavlink.signing_key_file.as_str() {
            "" => Ok(None),
            path => signing::read(Path::new(path)).map(Some),
        }
    }

    /// Checks every value; `origin` names the source in errors.
    pub fn validate(&self, origin: &str) -> Result<(), ConfigError> {
        validate::check(self).map_err(|v| ConfigError::Invalid {
            origin: origin.to_string(),
            key: v.key,
            expected: v.expected,
            got: v.got,
        })
    }
}

/// The dotted key whose line holds byte `offset` of `text` (section from the header above it).
fn key_at(text: &str, offset: usize) -> Option<String> {
    let before = text.get(..offset)?;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let line = text[line_start..].lines().next()?;
    let key = line.split_once('=')?.0.trim();
    let section = before[..line_start].lines().rev().find_map(|l| {
        let t = l.trim();
        t.starts_with('[')
            .then(|| t.trim_matches(|c| c == '[' || c == ']').trim().to_string())
    });
    Some(match section {
        Some(s) => format!("{s}.{key}"),
        None => key.to_string(),
    })
}

/// The multirotor (paper §4.1 and method.md's defaults for what the paper leaves open).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleConfig {
    pub mass_kg: f64,
    pub inertia_kg_m2: [f64; 3],
    pub gravity_m_s2: f64,
    pub rotor_arm_m: f64,
    pub rotor_thrust_coeff: f64,
    pub rotor_drag_coeff_m: f64,
    pub motor_lag_s: f64,
    pub motor_speed_max_rad_s: f64,
    /// The rotor layout (`airframe::geometry`): a named one on arms of `rotor_arm_m`, or
    /// `custom` with `rotors`.
    pub airframe: Layout,
    /// Whose motor order a named layout follows.
    pub motor_numbering: MotorNumbering,
    /// A custom layout's rotors, motor 1 first.
    pub rotors: Vec<Rotor>,
    // What the autopilot's motor outputs mean (`crate::thrust_model`): motor i is on output
    // channel `output_channels[i-1]` (empty: on output i); the thrust curve and its parameters (the autopilot's own:
    // PX4 PWM_MAIN_MINn/MAXn and THR_MDL_FAC, ArduPilot MOT_PWM_MIN/MAX, MOT_SPIN_MIN/MAX,
    // MOT_THST_EXPO).
    pub output_channels: Vec<u8>,
    pub thrust_model: ThrustModelKind,
    pub pwm_min_us: PulseUs,
    pub pwm_max_us: PulseUs,
    pub thr_mdl_fac: f64,
    pub spin_min: f64,
    pub spin_max: f64,
    pub thrust_expo: f64,
}

/// An end of the ESC pulse range, µs: one value for every motor, or one per motor (motor i's
/// output channel's: PX4's PWM_MAIN_MINn/MAXn are set per output).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum PulseUs {
    All(f64),
    PerMotor(Vec<f64>),
}

impl PulseUs {
    /// Motor `i`'s (0-based) pulse; NaN past the end of a per-motor list (which
    /// `Config::validate` refuses).
    pub fn motor(&self, i: usize) -> f64 {
        match self {
            PulseUs::All(us) => *us,
            PulseUs::PerMotor(us) => us.get(i).copied().unwrap_or(f64::NAN),
        }
    }
}

impl From<f64> for PulseUs {
    fn from(us: f64) -> Self {
        PulseUs::All(us)
    }
}

impl std::fmt::Display for PulseUs {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PulseUs::All(us) => write!(f, "{us}"),
            PulseUs::PerMotor(us) => write!(f, "{us:?}"),
        }
    }
}

/// The autopilot's thrust curve, from a motor output to its thrust (`crate::thrust_model`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ThrustModelKind {
    /// Rotor speed linear in the pulse (the built-in paper vehicle).
    SpeedLinear,
    /// PX4: THR_MDL_FAC over PWM_MAIN_MINn..MAXn.
    Px4,
    /// ArduPilot: MOT_THST_EXPO between MOT_SPIN_MIN and MOT_SPIN_MAX of MOT_PWM_MIN..MAX.
    Ardupilot,
}

impl Default for VehicleConfig {
    fn default() -> Self {
        VehicleConfig {
            mass_kg: 2.65,
            inertia_kg_m2: [0.067, 0.067, 0.127],
            gravity_m_s2: 9.81,
            rotor_arm_m: 0.275,
            rotor_thrust_coeff: 8.54858e-6,
            rotor_drag_coeff_m: 0.016,
            motor_lag_s: 0.02,
            motor_speed_max_rad_s: 1100.0,
            airframe: Layout::HexX,
            motor_numbering: MotorNumbering::Px4,
            rotors: Vec::new(),
            // Motor i on output i.
            output_channels: Vec::new(),
            thrust_model: ThrustModelKind::SpeedLinear,
            pwm_min_us: PulseUs::All(1000.0),
            pwm_max_us: PulseUs::All(2000.0),
            // The autopilots' own defaults (PX4 THR_MDL_FAC; ArduPilot MOT_SPIN_MIN/MAX,
            // MOT_THST_EXPO), used when `thrust_model` names that autopilot.
            thr_mdl_fac: autopilot_params::px4::THR_MDL_FAC.default,
            spin_min: autopilot_params::ardupilot::MOT_SPIN_MIN.default,
            spin_max: autopilot_params::ardupilot::MOT_SPIN_MAX.default,
            thrust_expo: autopilot_params::ardupilot::MOT_THST_EXPO.default,
        }
    }
}

/// One row of the modified-DH (Craig) table: `T = RotX(alpha) TransX(a) RotZ(q + theta_offset) TransZ(d)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DhRow {
    pub alpha_rad: f64,
    pub a_m: f64,
    pub d_m: f64,
    pub theta_offset_rad: f64,
}

/// One link's mass properties, in its own DH frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkConfig {
    pub mass_kg: f64,
    pub com_m: [f64; 3],
    pub inertia_kg_m2: [[f64; 3]; 3],
}

/// The arm: kinematics, mass properties, mount, limits, payload.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ArmConfig {
    pub mount_m: [f64; 3],
    pub q_min_rad: [f64; 4],
    pub q_max_rad: [f64; 4],
    pub payload_kg: f64,
    pub payload_point_m: [f64; 3],
    pub dh: [DhRow; 4],
    pub links: [LinkConfig; 4],
}

/// OpenMANIPULATOR-X link 4 centre of mass (paper Table 1), also the default payload point.
const LINK4_COM_M: [f64; 3] = [0.060527, -0.006058, -0.000021];

impl Default for ArmConfig {
    fn default() -> Self {
        let e4 = 1e-4;
        let row = |alpha_rad, a_m, d_m, theta_offset_rad| DhRow {
            alpha_rad,
            a_m,
            d_m,
            theta_offset_rad,
        };
        let link = |mass_kg, com_m, i: [[f64; 3]; 3]| LinkConfig {
            mass_kg,
            com_m,
            inertia_kg_m2: i.map(|r| r.map(|v| v * e4)),
        };
        ArmConfig {
            mount_m: [0.0, 0.0, 0.05],
            q_min_rad: [-std::f64::consts::PI, -2.05, -2.0, -1.8],
            q_max_rad: [std::f64::consts::PI, 2.05, 1.53, 2.0],
            payload_kg: 0.4,
            payload_point_m: LINK4_COM_M,
            dh: [
                row(0.0, 0.012, 0.0935, 0.0),
                row(-std::f64::consts::FRAC_PI_2, 0.0, 0.0, -1.3855),
                row(0.0, 0.13023, 0.0, 1.3855),
                row(0.0, 0.124, 0.0, 0.0),
            ],
            links: [
                link(
                    0.238,
                    [-0.006794, 0.000253, -0.048813],
                    [
                        [2.90202, 0.00335, 0.32543],
                        [0.00335, 3.24158, 0.02059],
                        [0.32543, 0.02059, 1.41275],
                    ],
                ),
                link(
                    0.123,
                    [0.107084, -0.010616, 0.000467],
                    [
                        [0.33028, -0.06189, 0.01212],
                        [-0.06189, 1.84812, -0.0002],
                        [0.01212, -0.0002, 1.89169],
                    ],
                ),
                link(
                    0.118,
                    [0.094329, 0.0, 0.000489],
                    [
                        [0.20796, 0.00002, 0.01064],
                        [0.00002, 1.45545, 0.0],
                        [0.01064, 0.0, 1.38574],
                    ],
                ),
                link(
                    0.224,
                    LINK4_COM_M,
                    [
                        [1.43765, 0.21123, 0.00001],
                        [0.21123, 2.12697, 0.00485],
                        [0.00001, 0.00485, 1.80588],
                    ],
                ),
            ],
        }
    }
}

/// The swing NLP's weights and constraint, and the SQP's limits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SolverConfig {
    pub w1: [f64; 3],
    pub w2: [f64; 4],
    pub d_s_m: f64,
    pub max_iterations: u32,
    pub max_time_us: u64,
    pub step_tolerance_rad: f64,
    pub max_step_rad: f64,
}

impl Default for SolverConfig {
    fn default() -> Self {
        SolverConfig {
            w1: [3.0; 3],
            w2: [1.0; 4],
            d_s_m: 0.0,
            max_iterations: 30,
            max_time_us: 2000,
            step_tolerance_rad: 1e-10,
            max_step_rad: 1.0,
        }
    }
}

/// The extended state observer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObserverConfig {
    pub bandwidth_rad_s: [f64; 3],
    pub arm_motion: bool,
}

impl Default for ObserverConfig {
    fn default() -> Self {
        ObserverConfig {
            bandwidth_rad_s: [8.0, 8.0, 2.0],
            arm_motion: false,
        }
    }
}

/// Which message the body rates (and the observer's sample clock) come from. The attitude
/// (for gravity in the body frame) always comes from ATTITUDE_QUATERNION.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RateSource {
    AttitudeQuaternion,
    HighresImu,
}

/// Where the propellers' torque is reconstructed from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TorqueSource {
    ActuatorOutputStatus,
    ServoOutputRaw,
    EscStatus,
    /// ArduPilot's ESC_TELEMETRY_1_TO_4 (and 5_TO_8, ...): rpm by output channel.
    EscTelemetry,
}

/// The autopilot link.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MavlinkConfig {
    pub url: String,
    pub system_id: u8,
    pub component_id: u8,
    pub attitude_hz: f64,
    pub actuator_hz: f64,
    pub torque_source: TorqueSource,
    pub rate_source: RateSource,
    pub telemetry_hz: f64,
    pub heartbeat_timeout_s: f64,
    pub signing_key_file: String,
    pub allow_from: Vec<String>,
}

impl Default for MavlinkConfig {
    fn default() -> Self {
        MavlinkConfig {
            url: "udpin:0.0.0.0:14540".to_string(),
            system_id: 0,
            component_id: 191,
            attitude_hz: 100.0,
            actuator_hz: 100.0,
            torque_source: TorqueSource::ActuatorOutputStatus,
            rate_source: RateSource::AttitudeQuaternion,
            telemetry_hz: 20.0,
            heartbeat_timeout_s: 3.0,
            signing_key_file: String::new(),
            allow_from: Vec::new(),
        }
    }
}

/// The DYNAMIXEL bus and the joint/servo conventions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ServoConfig {
    pub path: String,
    pub baud: u32,
    pub joint_ids: [u8; 4],
    pub gripper_id: u8,
    pub signs: [f64; 4],
    pub zero_offsets_rad: [f64; 4],
    pub profile_velocity_raw: u32,
    pub profile_acceleration_raw: u32,
    pub home_pose_rad: [f64; 4],
    pub max_joint_speed_rad_s: f64,
    pub max_joint_accel_rad_s2: f64,
    pub base_joint_speed_rad_s: f64,
    pub base_joint_accel_rad_s2: f64,
    pub base_profile_acceleration_raw: u32,
    pub max_reaction_torque_nm: f64,
    pub gripper_open_rad: f64,
    pub gripper_closed_rad: f64,
    pub read_timeout_ms: u64,
}

impl ServoConfig {
    /// How much longer than the bus's own timing the host waits for a reply in the control
    /// loop (`servos.read_timeout_ms`), s.
    pub fn read_timeout_s(&self) -> f64 {
        self.read_timeout_ms as f64 * 1e-3
    }
}

impl Default for ServoConfig {
    fn default() -> Self {
        ServoConfig {
            path: "/dev/ttyUSB0".to_string(),
            baud: 1_000_000,
            joint_ids: [11, 12, 13, 14],
            gripper_id: 15,
            signs: [1.0; 4],
            zero_offsets_rad: [0.0; 4],
            // The XM430-W350's no-load speed (46 rpm) and about 5 rad/s²: a step profile
            // (0) would kick the vehicle with the arm's reaction torque at every goal, and
            // in the SITL that destabilises the swing loop.
            profile_velocity_raw: 200,
            profile_acceleration_raw: 13,
            home_pose_rad: [0.0, -1.0, 1.0, 0.0],
            max_joint_speed_rad_s: 2.0,
            max_joint_accel_rad_s2: 5.0,
            base_joint_speed_rad_s: 4.0,
            base_joint_accel_rad_s2: 8.0,
            base_profile_acceleration_raw: 21,
            max_reaction_torque_nm: 0.1,
            gripper_open_rad: 0.8,
            gripper_closed_rad: 0.0,
            read_timeout_ms: 10,
        }
    }
}

/// The daemon's loop and safety.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DaemonConfig {
    pub enable_at_start: bool,
    pub cycle_hz: f64,
    pub failsafe_timeout_s: f64,
    pub max_swing_yaw_rate_rad_s: f64,
    pub stand_down_torque_rate_nm_s: f64,
    pub spin_home_yaw_rate_rad_s: f64,
    pub authority_window_s: f64,
    pub authority_rate_per_s: f64,
    pub authority_floor_nm: f64,
    pub authority_min: f64,
    pub authority_band_rad_s: f64,
    pub keep_arm_tilt_torque: bool,
    pub swing_only_in_air: bool,
    pub log_dir: String,
    pub tlog: bool,
}

impl Default for DaemonConfig {
    fn default() -> Self {
        DaemonConfig {
            enable_at_start: false,
            cycle_hz: 100.0,
            failsafe_timeout_s: 0.5,
            // The arm's hover torque model leaves out the centrifugal and gyroscopic loads of
            // a turning arm: at 2 rad/s a link 0.2 m off the yaw axis feels 0.8 m/s², 8 % of g.
            max_swing_yaw_rate_rad_s: 2.0,
            // PX4's and ArduPilot's rate integrators hold the arm's static torque; at
            // 0.1 N·m/s the home pose's 0.56 N·m comes and goes over 5-6 s, slow enough for
            // them to follow.
            stand_down_torque_rate_nm_s: 0.1,
            // At 10 rad/s the centrifugal acceleration of an arm's centre of mass 5 cm off the
            // yaw axis is half of g.
            spin_home_yaw_rate_rad_s: 10.0,
            // Long enough to hold a few periods of the torques the arm lags (above ~0.3 Hz),
            // short against the 10 s and more a gust or a sine lasts.
            authority_window_s: 2.0,
            // From full authority to none in 2 s: slower than the window fills.
            authority_rate_per_s: 0.5,
            // A torque below this moves the vehicle less than the judgement's own noise.
            authority_floor_nm: 0.05,
            // 1 keeps the whole disturbance: judged authority is off by default (README,
            // "The swing's authority": on the turbulence sweeps it helped the paper's
            // controller and not PX4's or ArduPilot's).
            authority_min: 1.0,
            authority_band_rad_s: 0.0,
            // A held arm's gravity torque changes with the body's tilt (a pendulum's); the
            // vehicle without the swing has it, and cancelling it costs offset (README,
            // "The arm's tilt torque"). Off: keeping it cuts the turbulence sweep's worse
            // cases under the paper's controller and PX4 but not under ArduPilot's.
            keep_arm_tilt_torque: false,
            // On the ground the observer's "disturbance" is the ground's reaction: swinging
            // against it moves the arm by the legs and the ground for nothing, and the
            // take-off would start from that pose.
            swing_only_in_air: true,
            log_dir: "aadc-logs".to_string(),
            tlog: true,
        }
    }
}

#[cfg(test)]
mod tests;
