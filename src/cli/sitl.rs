//! The command line of `aadc-sitl` (`src/bin/aadc-sitl.rs`), here so that the README's
//! examples can be checked against the same parser the binary runs.

use std::path::PathBuf;

/// The simulated multirotor with its arm: plant, autopilot, MAVLink and the servo bus.
#[derive(Debug, clap::Parser)]
#[command(name = "aadc-sitl", version)]
pub struct Args {
    /// Built-in scenario (sim1, sim2) or a scenario TOML file.
    #[arg(long, value_name = "NAME|FILE")]
    pub scenario: String,
    /// The configuration whose `[vehicle]` and `[arm]` describe the simulated vehicle
    /// (default: the built-in paper hexarotor); the arm boots at its `servos.home_pose_rad`,
    /// where the daemon holds it while idle, as in `aadc sim`.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// The onboard link, as PX4 SITL offers it to a companion computer.
    #[arg(long, value_name = "URL", default_value = "udpout:127.0.0.1:14540")]
    pub autopilot: String,
    /// The ground-station link.
    #[arg(long, value_name = "URL", default_value = "udpin:0.0.0.0:14550")]
    pub gcs: String,
    /// Where to link the servo bus pty (default: a temporary path, printed at start).
    #[arg(long, value_name = "PATH")]
    pub servo_link: Option<PathBuf>,
    /// Record the servo bus session (both directions, bus time) to this file, in the format
    /// `dxl-mockbus --record` writes and the replay tests read.
    #[arg(long, value_name = "FILE")]
    pub servo_record: Option<PathBuf>,
    /// Real-time factor, 0.01 to 100 (1 = wall clock).
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Write the true state as CSV here at exit.
    #[arg(long, value_name = "FILE")]
    pub truth_out: Option<PathBuf>,
    /// Turn the gyro noise off (it is on by default).
    #[arg(long)]
    pub no_gyro_noise: bool,
    /// Seed of the sensor noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The autopilot the vehicle plays: px4 (ACTUATOR_OUTPUT_STATUS in µs, ESC_STATUS; the
    /// paper vehicle's PWM linear in rotor speed, THR_MDL_FAC = 1) or ardupilot
    /// (SERVO_OUTPUT_RAW, ESC_TELEMETRY_1_TO_4; ArduPilot's MOT_* defaults).
    #[arg(long, default_value = "px4", value_parser = ["px4", "ardupilot"])]
    pub autopilot_kind: String,
    /// Set one of the autopilot's parameters, NAME=VALUE (repeatable): its output and motor
    /// parameters, or the flying cascade's (PX4's MC_*/MPC_*/IMU_*, ArduPilot's
    /// ATC_*/PSC_*/...), which it then flies; e.g. `--param THR_MDL_FAC=0.4
    /// --param PWM_MAIN_FUNC1=102 --param PWM_MAIN_FUNC2=101 --param MC_PR_INT_LIM=0.15`.
    #[arg(long = "param", value_name = "NAME=VALUE")]
    pub params: Vec<String>,
    /// The autopilot cascade: paper, px4 or ardupilot (default: the scenario's `controller`,
    /// else paper).
    #[arg(long, value_name = "NAME")]
    pub controller: Option<sitl::autopilot::Controller>,
}
