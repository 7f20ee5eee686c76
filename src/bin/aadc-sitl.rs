//! `aadc-sitl`: the software-in-the-loop aerial manipulator (interfaces.md). The simulated
//! vehicle is the one `--config` describes (`aadc::sim::vehicle::plant_params`), with the
//! scenario's own `[vehicle]` and `[arm]` keys over it, the arm at the configuration's home
//! pose.

use std::process::ExitCode;

use aadc::cli::sitl::Args;
use aadc::config::Config;
use aadc::sim::vehicle::{autopilot, plant_params, truth_config};
use clap::Parser;
use sitl::mav::AutopilotKind;
use sitl::scenario::Scenario;
use sitl::shell::{Options, run_blocking};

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
