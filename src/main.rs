//! The `aadc` command line: one subcommand per job, each implemented in its own module.

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "aadc",
    version,
    about = "Active anti-disturbance control for an aerial manipulator: the arm swings so its gravity torque cancels the disturbance"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the companion daemon (MAVLink in, observer, swing solver, servos out).
    Run(aadc::cli::run::Args),
    /// Run a scenario on the built-in SITL faster than real time, with metrics, figures and a report.
    #[cfg(feature = "sim")]
    Sim(aadc::cli::sim::Args),
    /// A Monte-Carlo campaign: many scenarios flown in compare mode on all cores, with the
    /// distribution of the ratios, a report and the worst cases (`aadc sweep merge` for shards,
    /// `aadc sweep diff` to compare two campaigns case by case).
    #[cfg(feature = "sim")]
    #[command(long_about = aadc::cli::sweep::ABOUT)]
    Sweep(Box<aadc::cli::sweep::Args>),
    /// Solve the swing NLP for JSON lines read from standard input.
    Solve(aadc::cli::solve::Args),
    /// Print the arm model's torque and centres of mass for one pose.
    Model(aadc::cli::model::Args),
    /// Print the configuration (the built-in default, or FILE checked) as commented TOML.
    Config(aadc::cli::config::Args),
    /// Tools for a DYNAMIXEL bus: scan, ping, read, write, reboot, setup.
    Servo(aadc::cli::servo::Args),
    /// Check the autopilot link and the servo bus; exit 0 only when ready to fly.
    Doctor(aadc::cli::doctor::Args),
    /// After a flight: figures and a summary of a flight log.
    #[cfg(feature = "plot")]
    Log(aadc::cli::log::Args),
    /// Replay a recorded autopilot stream (.tlog) through the daemon's core offline: what it would have done.
    #[cfg(feature = "sim")]
    Replay(aadc::cli::replay::Args),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run(a) => aadc::cli::run::run(a),
        #[cfg(feature = "sim")]
        Command::Sim(a) => aadc::cli::sim::run(a),
        #[cfg(feature = "sim")]
        Command::Sweep(a) => aadc::cli::sweep::run(*a),
        Command::Solve(a) => aadc::cli::solve::run(a),
        Command::Model(a) => aadc::cli::model::run(a),
        Command::Config(a) => aadc::cli::config::run(a),
        Command::Servo(a) => aadc::cli::servo::run(a),
        Command::Doctor(a) => aadc::cli::doctor::run(a),
        #[cfg(feature = "plot")]
        Command::Log(a) => aadc::cli::log::run(a),
        #[cfg(feature = "sim")]
        Command::Replay(a) => aadc::cli::replay::run(a),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("aadc: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
