//! The `aadc` command line ([`Cli`], which the binary parses and the README's examples are
//! checked against) and its subcommands, one module each.

use clap::{Parser, Subcommand};

pub mod config;
pub mod doctor;
#[cfg(feature = "plot")]
pub mod log;
pub mod model;
#[cfg(feature = "sim")]
pub mod replay;
pub mod run;
pub mod servo;
#[cfg(feature = "sim")]
pub mod sim;
#[cfg(feature = "sim")]
pub mod sitl;
pub mod solve;
#[cfg(feature = "sim")]
pub mod sweep;

/// The `aadc` command line.
#[derive(Parser)]
#[command(
    name = "aadc",
    version,
    about = "Active anti-disturbance control for an aerial manipulator: the arm swings so its gravity torque cancels the disturbance"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand)]
pub enum Command {
    /// Run the companion daemon (MAVLink in, observer, swing solver, servos out).
    Run(run::Args),
    /// Run a scenario on the built-in SITL faster than real time, with metrics, figures and a report.
    #[cfg(feature = "sim")]
    Sim(sim::Args),
    /// A Monte-Carlo campaign: many scenarios flown in compare mode on all cores, with the
    /// distribution of the ratios, a report and the worst cases (`aadc sweep merge` for shards,
    /// `aadc sweep diff` to compare two campaigns case by case).
    #[cfg(feature = "sim")]
    #[command(long_about = sweep::ABOUT)]
    Sweep(Box<sweep::Args>),
    /// Solve the swing NLP for JSON lines read from standard input.
    Solve(solve::Args),
    /// Print the arm model's torque and centres of mass for one pose.
    Model(model::Args),
    /// Print the configuration (the built-in default, or FILE checked) as commented TOML.
    Config(config::Args),
    /// Tools for a DYNAMIXEL bus: scan, ping, read, write, reboot, setup.
    Servo(servo::Args),
    /// Check the autopilot link and the servo bus; exit 0 only when ready to fly.
    Doctor(doctor::Args),
    /// After a flight: figures and a summary of a flight log.
    #[cfg(feature = "plot")]
    Log(log::Args),
    /// Replay a recorded autopilot stream (.tlog) through the daemon's core offline: what it would have done.
    #[cfg(feature = "sim")]
    Replay(replay::Args),
}

/// Runs the subcommand `cli` names.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Run(a) => run::run(a),
        #[cfg(feature = "sim")]
        Command::Sim(a) => sim::run(a),
        #[cfg(feature = "sim")]
        Command::Sweep(a) => sweep::run(*a),
        Command::Solve(a) => solve::run(a),
        Command::Model(a) => model::run(a),
        Command::Config(a) => config::run(a),
        Command::Servo(a) => servo::run(a),
        Command::Doctor(a) => doctor::run(a),
        #[cfg(feature = "plot")]
        Command::Log(a) => log::run(a),
        #[cfg(feature = "sim")]
        Command::Replay(a) => replay::run(a),
    }
}
