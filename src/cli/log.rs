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
    /// Plot only the cycles from this time on, s (the log's `t_s`).
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    pub from: Option<f64>,
    /// Plot only the cycles up to this time, s.
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    pub to: Option<f64>,
}

/// Keeps the rows of `data` within `[from, to]` (either end open); returns what the summary
/// says of the window, or why it holds nothing.
fn window(
    data: &mut read::FlightLogData,
    from: Option<f64>,
    to: Option<f64>,
    file: &str,
) -> anyhow::Result<Option<String>> {
    if from.is_none() && to.is_none() {
        return Ok(None);
    }
    let (lo, hi) = (
        from.unwrap_or(f64::NEG_INFINITY),
        to.unwrap_or(f64::INFINITY),
    );
    anyhow::ensure!(
        lo.is_finite() || hi.is_finite(),
        "--from/--to: times must be finite numbers of seconds"
    );
    anyhow::ensure!(lo <= hi, "--from {lo} is after --to {hi}");
    let first = data.rows.first().map_or(f64::NAN, |r| r.t_s);
    let last = data.rows.last().map_or(f64::NAN, |r| r.t_s);
    let all = data.rows.len();
    data.rows.retain(|r| (lo..=hi).contains(&r.t_s));
    anyhow::ensure!(
        !data.rows.is_empty(),
        "{file}: no cycles between {lo} and {hi} s (--from/--to): the log runs from {first:.2} to {last:.2} s"
    );
    Ok(Some(format!(
        "Plotted {} of the log's {all} cycles: t = {:.2} to {:.2} s (`--from`/`--to`) of the log's {first:.2} to {last:.2} s.",
        data.rows.len(),
        data.rows[0].t_s,
        data.rows[data.rows.len() - 1].t_s,
    )))
}

/// Runs `aadc log`.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        Command::Plot(a) => plot(a),
    }
}

fn plot(args: PlotArgs) -> anyhow::Result<()> {
    let config = Config::load_or_default(args.config.as_deref())?;
    let mut data = read::read(&args.log)?;
    for w in &data.warnings {
        eprintln!("aadc: warning: {w}");
    }
    anyhow::ensure!(
        !data.rows.is_empty(),
        "{}: no readable cycles in the flight log",
        args.log.display()
    );
    let windowed = window(
        &mut data,
        args.from,
        args.to,
        &args.log.display().to_string(),
    )?;
    let pose = PoseTorque::new(&config);
    let name = args.log.file_name().map_or_else(
        || args.log.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let mut notes: Vec<String> = windowed.into_iter().collect();
    notes.push(format!(
        "The poses' torques assume the configured payload ({} kg) held throughout: the log does not record the gripper.",
        pose.load_kg
    ));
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
