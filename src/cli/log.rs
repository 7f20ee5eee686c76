//! `aadc log plot FLIGHT.csv --out DIR`: a flight log as figures and a summary, for the person
//! who looks at every flight afterwards.

use std::path::PathBuf;

use crate::config::Config;
use crate::flightlog::read;
use crate::postflight::{self, PoseTorque};

/// Arguments of `aadc log`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// Figures (state, attitude, rates, torques, joints, solve time) and a summary (duration,
    /// time in each state, faults, refused poses, solve time percentiles) of a flight log.
    Plot(PlotArgs),
}

#[derive(Debug, clap::Args)]
pub struct PlotArgs {
    /// The flight log (`aadc-<unix seconds>.csv` from `aadc run`, or a replay's `trace.csv`).
    #[arg(value_name = "FLIGHT.csv")]
    pub log: PathBuf,
    /// Where to write the PNGs and summary.md (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// The configuration the flight was flown with, for the arm model the poses' torques are
    /// computed with (default: the built-in one).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

/// Runs `aadc log`.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        Command::Plot(a) => plot(a),
    }
}

fn plot(args: PlotArgs) -> anyhow::Result<()> {
    let config = Config::load_or_default(args.config.as_deref())?;
    let data = read::read(&args.log)?;
    for w in &data.warnings {
        eprintln!("aadc: warning: {w}");
    }
    anyhow::ensure!(
        !data.rows.is_empty(),
        "{}: no readable cycles in the flight log",
        args.log.display()
    );
    let pose = PoseTorque::new(&config);
    let name = args.log.file_name().map_or_else(
        || args.log.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let notes = [format!(
        "The poses' torques assume the configured payload ({} kg) held throughout: the log does not record the gripper.",
        pose.load_kg
    )];
    let text = postflight::write_summary_and_figures(
        &args.out,
        &format!("Flight log `{name}`"),
        &data,
        &pose,
        &notes,
    )?;
    print!("{text}");
    eprintln!("aadc: wrote {}", args.out.join("summary.md").display());
    Ok(())
}
