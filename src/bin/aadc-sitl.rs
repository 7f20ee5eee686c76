//! `aadc-sitl`: the software-in-the-loop aerial manipulator (interfaces.md). The simulated
//! vehicle is the one `--config` describes (`aadc::sim::vehicle::plant_params`), with the
//! scenario's own `[vehicle]` and `[arm]` keys over it, the arm at the configuration's home
//! pose.

use std::path::PathBuf;
use std::process::ExitCode;

use aadc::config::Config;
use aadc::sim::vehicle::{autopilot, plant_params, truth_config};
use clap::Parser;
use sitl::autopilot::Controller;
use sitl::mav::AutopilotKind;
use sitl::scenario::Scenario;
use sitl::shell::{Options, run_blocking};

/// The simulated multirotor with its arm: plant, autopilot, MAVLink and the servo bus.
#[derive(Debug, Parser)]
#[command(name = "aadc-sitl", version)]
struct Args {
    /// Built-in scenario (sim1, sim2) or a scenario TOML file.
    #[arg(long)]
    scenario: String,
    /// The configuration whose `[vehicle]` and `[arm]` describe the simulated vehicle
    /// (default: the built-in paper hexarotor); the arm boots at its `servos.home_pose_rad`,
    /// where the daemon holds it while idle, as in `aadc sim`.
    #[arg(long)]
    config: Option<PathBuf>,
    /// The onboard link, as PX4 SITL offers it to a companion computer.
    #[arg(long, default_value = "udpout:127.0.0.1:14540")]
    autopilot: String,
    /// The ground-station link.
    #[arg(long, default_value = "udpin:0.0.0.0:14550")]
    gcs: String,
    /// Where to link the servo bus pty (default: a temporary path, printed at start).
    #[arg(long)]
    servo_link: Option<PathBuf>,
    /// Record the servo bus session (both directions, bus time) to this file, in the format
    /// `dxl-mockbus --record` writes and the replay tests read.
    #[arg(long)]
    servo_record: Option<PathBuf>,
    /// Real-time factor, 0.01 to 100 (1 = wall clock).
    #[arg(long, default_value_t = 1.0)]
    speed: f64,
    /// Write the true state as CSV here at exit.
    #[arg(long)]
    truth_out: Option<PathBuf>,
    /// Turn the gyro noise off (it is on by default).
    #[arg(long)]
    no_gyro_noise: bool,
    /// Seed of the sensor noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The autopilot the vehicle plays: px4 (ACTUATOR_OUTPUT_STATUS in µs, ESC_STATUS; the
    /// paper vehicle's PWM linear in rotor speed, THR_MDL_FAC = 1) or ardupilot
    /// (SERVO_OUTPUT_RAW, ESC_TELEMETRY_1_TO_4; ArduPilot's MOT_* defaults).
    #[arg(long, default_value = "px4", value_parser = ["px4", "ardupilot"])]
    autopilot_kind: String,
    /// Set one of the autopilot's parameters, NAME=VALUE (repeatable): its output and motor
    /// parameters, or the flying cascade's (PX4's MC_*/MPC_*/IMU_*, ArduPilot's
    /// ATC_*/PSC_*/...), which it then flies; e.g. `--param THR_MDL_FAC=0.4
    /// --param PWM_MAIN_FUNC1=102 --param PWM_MAIN_FUNC2=101 --param MC_PR_INT_LIM=0.15`.
    #[arg(long = "param", value_name = "NAME=VALUE")]
    params: Vec<String>,
    /// The autopilot cascade: paper, px4 or ardupilot (default: the scenario's `controller`,
    /// else paper).
    #[arg(long, value_name = "NAME")]
    controller: Option<Controller>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let mut scenario = match Scenario::load(&args.scenario) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("aadc-sitl: {e}");
            return ExitCode::from(2);
        }
    };
    if let Some(c) = args.controller {
        scenario.controller = c;
    }
    // The simulated vehicle and the autopilot it plays, both from the configuration.
    let vehicle = Config::load_or_default(args.config.as_deref())
        .map_err(anyhow::Error::from)
        .and_then(|config| truth_config(&config, &scenario))
        .and_then(|truth| {
            let kind = args
                .autopilot_kind
                .parse::<AutopilotKind>()
                .map_err(anyhow::Error::msg)?;
            Ok((
                plant_params(&truth)?,
                autopilot(&truth, kind, scenario.controller, &args.params)?,
                truth.servos.home_pose_rad,
            ))
        });
    let (plant, personality, arm_pose_rad) = match vehicle {
        Ok(v) => v,
        Err(e) => {
            eprintln!("aadc-sitl: {e:#}");
            return ExitCode::from(2);
        }
    };
    let opts = Options {
        scenario,
        plant,
        autopilot_url: args.autopilot,
        gcs_url: args.gcs,
        servo_link: args.servo_link,
        servo_record: args.servo_record,
        speed: args.speed,
        truth_out: args.truth_out,
        gyro_noise: !args.no_gyro_noise,
        seed: args.seed,
        personality,
        arm_pose_rad,
    };
    match run_blocking(opts) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("aadc-sitl: {e:#}");
            ExitCode::FAILURE
        }
    }
}
