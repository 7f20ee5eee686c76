//! What goes into and out of the core, apart from MAVLink messages (which use the `mavlink`
//! crate's types directly): servo requests and their outcomes, and the per-cycle log record.

use nalgebra::Vector3;

use crate::solver::SolveStatus;

/// Raw DYNAMIXEL position units per radian.
const RAW_PER_RAD: f64 = dynamixel::xm430::PULSES_PER_REV / std::f64::consts::TAU;
/// The raw position of 0 rad.
const RAW_ZERO: f64 = dynamixel::xm430::CENTER_RAW as f64;

/// Joint angle (rad) → raw servo position, with the joint's sign and zero offset
/// (`q = sign · servo_rad + offset`, interfaces.md "Servo conventions").
pub fn joint_to_raw(q_rad: f64, sign: f64, offset_rad: f64) -> i32 {
    let servo_rad = (q_rad - offset_rad) / sign;
    (RAW_ZERO + servo_rad * RAW_PER_RAD).round() as i32
}

/// Raw servo position → joint angle (rad).
pub fn raw_to_joint(raw: i32, sign: f64, offset_rad: f64) -> f64 {
    sign * (f64::from(raw) - RAW_ZERO) / RAW_PER_RAD + offset_rad
}

/// One thing the core wants done on the servo bus. The shell runs it with the DYNAMIXEL
/// client (the simulation with the mock bus) and feeds the outcome back.
#[derive(Debug, Clone, PartialEq)]
pub enum ServoRequest {
    /// Sync Write of Goal Position (raw units) to these servos; no replies expected.
    WriteGoals { goals: Vec<(u8, i32)> },
    /// Read Present Velocity and Position of these servos (Fast Sync Read, or Sync Read where the servos do
    /// not support it); the outcome goes to [`crate::core::Core::handle_servo_readings`].
    ReadPositions { ids: Vec<u8> },
    /// Write Goal Position of the gripper servo (raw units).
    WriteGripper { id: u8, raw: i32 },
    /// Read Shutdown, Torque Enable and Hardware Error Status of these servos (one block, as
    /// [`ServoRequest::ReadPositions`] reads), after the cycle's position read, and only if by
    /// the bus's timing it is answered by `by_s` (before the next cycle's read; infinite: in
    /// any case); the outcome goes to [`crate::core::Core::handle_servo_health`]. A newer one
    /// replaces one still waiting.
    ReadHealth { ids: Vec<u8>, by_s: f64 },
    /// Sync Writes, in order, without replies: what a rebooted servo lost
    /// ([`crate::servo_setup::restore`]), sent when a servo fault stands.
    Restore { writes: Vec<RegisterWrite> },
}

/// One register written to several servos in one Sync Write, each its own value.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RegisterWrite {
    pub register: &'static dynamixel::xm430::Register,
    pub values: Vec<(u8, i64)>,
}

/// Why a servo gave no usable reading.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ServoFailure {
    #[error("no reply")]
    NoReply,
    #[error("corrupt reply")]
    Corrupt,
    /// The servo refused the instruction with its Alert bit set (a hardware error stands).
    #[error("hardware error")]
    HardwareAlert,
    /// The servo refused the read with this Protocol 2.0 error number (7: Access): it
    /// answers, but not that read.
    #[error("refused (error {error_number})")]
    Refused { error_number: u8 },
    #[error("{0}")]
    Other(String),
}

/// One servo's reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoReading {
    pub position_raw: i32,
    /// Present Velocity (0.229 rpm per unit), when the read included it.
    pub velocity_raw: Option<i32>,
    /// The status packet's Alert bit: the servo has a hardware error (overload, overheating,
    /// voltage...); which, and whether its torque is off, its registers say
    /// ([`ServoRequest::ReadHealth`]).
    pub hardware_alert: bool,
}

/// The outcome of one read of several servos, per ID.
#[derive(Debug, Clone, PartialEq)]
pub struct Readings<T> {
    pub outcomes: Vec<(u8, Result<T, ServoFailure>)>,
}

impl<T> Readings<T> {
    /// Servo `id`'s outcome, if the read asked it.
    pub fn of(&self, id: u8) -> Option<&Result<T, ServoFailure>> {
        self.outcomes.iter().find(|(i, _)| *i == id).map(|(_, r)| r)
    }
}

/// The outcome of one [`ServoRequest::ReadPositions`].
pub type ServoReadings = Readings<ServoReading>;

/// The outcome of one [`ServoRequest::ReadHealth`].
pub type ServoHealthReadings = Readings<super::servo_health::ServoHealth>;

/// The daemon's supervisor state (interfaces.md: AADC_STATE 0..3).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SupervisorState {
    /// Not swinging: the arm goes to (or holds) the home pose at a limited speed.
    Idle,
    /// Swinging: every cycle the arm goes where its torque cancels the disturbance.
    Active,
    /// The autopilot's data stopped: the arm returns home at a limited speed.
    Failsafe,
    /// A servo reported a hardware error or stopped answering: hold, command nothing.
    Fault,
}

impl SupervisorState {
    /// Every state, in code order.
    pub const ALL: [SupervisorState; 4] = [Self::Idle, Self::Active, Self::Failsafe, Self::Fault];

    /// The state of a [`SupervisorState::name`], as the flight log writes it.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.name() == name)
    }

    pub fn code(self) -> u8 {
        match self {
            Self::Idle => 0,
            Self::Active => 1,
            Self::Failsafe => 2,
            Self::Fault => 3,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Idle => "idle",
            Self::Active => "active",
            Self::Failsafe => "failsafe",
            Self::Fault => "fault",
        }
    }
}

/// One control cycle, for the flight log.
#[derive(Debug, Clone, PartialEq)]
pub struct CycleRecord {
    pub t_s: f64,
    pub state: SupervisorState,
    /// Attitude quaternion (w, x, y, z), body to NED; NaN before the first sample.
    pub attitude: [f64; 4],
    pub rates: Vector3<f64>,
    pub tau_lum: Vector3<f64>,
    pub tau_target: Vector3<f64>,
    /// The pose commanded this cycle, or `None` when nothing was commanded (fault, no pose yet).
    pub q_cmd: Option<[f64; 4]>,
    /// The last measured pose, if any.
    pub q_meas: Option<[f64; 4]>,
    /// The solver's time this cycle, µs (0 when no solve ran).
    pub solve_us: f64,
    /// How the solve ended, when one ran.
    pub solver_status: Option<SolveStatus>,
    /// The swing's authority over the observer's disturbance, roll and pitch (1 while it is
    /// not judged).
    pub authority: [f64; 2],
    /// The propellers' torque of the latest motor report, as the observer is given it (body
    /// frame, at the thrust-constant scale in force), N·m; NaN before the first report. What
    /// the swing is for: with it on, this is what the propellers still have to make.
    pub tau_prop: Vector3<f64>,
    /// The total thrust of the same report, N; NaN before the first.
    pub thrust_n: f64,
}

/// Counts of what the core refused or noticed, for tests, logs and `aadc doctor`.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Counters {
    pub rejected_non_finite: u64,
    pub rejected_quaternion: u64,
    pub rejected_rates: u64,
    pub rejected_time: u64,
    pub rejected_motor_reports: u64,
    pub refused_poses: u64,
    pub refused_unsigned: u64,
    pub solver_failures: u64,
    pub servo_misses: u64,
    /// Servo warnings raised: a joint servo reporting an error bit it keeps its torque for
    /// (an input-voltage alarm), counted once each time it starts.
    pub servo_warnings: u64,
    pub branch_escapes: u64,
}
