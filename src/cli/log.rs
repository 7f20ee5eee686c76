//! `aadc log plot FLIGHT.csv --out DIR`: a flight log as figures and a summary, for the person
//! who looks at every flight afterwards.

use std::path::PathBuf;

use crate::config::Config;
use crate::flightlog::read;
use crate::outdir::OutDir;
use crate::postflight::{Gathered, PoseTorque};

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

/// The `--from`/`--to` window, s (either end open), checked before the log is read.
#[derive(Debug, Clone, Copy)]
struct Window {
    lo: f64,
    hi: f64,
    given: bool,
}

impl Window {
    fn new(from: Option<f64>, to: Option<f64>) -> anyhow::Result<Self> {
        let (lo, hi) = (
            from.unwrap_or(f64::NEG_INFINITY),
            to.unwrap_or(f64::INFINITY),
        );
        let given = from.is_some() || to.is_some();
        if given {
            anyhow::ensure!(
                lo.is_finite() || hi.is_finite(),
                "--from/--to: times must be finite numbers of seconds"
            );
            anyhow::ensure!(lo <= hi, "--from {lo} is after --to {hi}");
        }
        Ok(Self { lo, hi, given })
    }

    fn holds(&self, t_s: f64) -> bool {
        (self.lo..=self.hi).contains(&t_s)
    }
}

/// How many cycles, from when to when: of the whole log, and of the window.
#[derive(Debug, Clone, Copy, Default)]
struct Count {
    rows: usize,
    first_s: f64,
    last_s: f64,
}

impl Count {
    fn push(&mut self, t_s: f64) {
        if self.rows == 0 {
            self.first_s = t_s;
        }
        self.rows += 1;
        self.last_s = t_s;
    }
}

/// What the summary says of the window, or why it holds nothing; `None` without one.
fn window_note(
    window: &Window,
    all: &Count,
    kept: &Count,
    file: &str,
) -> anyhow::Result<Option<String>> {
    if !window.given {
        return Ok(None);
    }
    let (lo, hi) = (window.lo, window.hi);
    let (first, last) = (all.first_s, all.last_s);
    anyhow::ensure!(
        kept.rows > 0,
        "{file}: no cycles between {lo} and {hi} s (--from/--to): the log runs from {first:.2} to {last:.2} s"
    );
    Ok(Some(format!(
        "Plotted {} of the log's {} cycles: t = {:.2} to {:.2} s (`--from`/`--to`) of the log's {first:.2} to {last:.2} s.",
        kept.rows, all.rows, kept.first_s, kept.last_s,
    )))
}

/// Runs `aadc log`.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        Command::Plot(a) => plot(a),
    }
}

/// Reads the log once, a cycle at a time, into the figures' envelopes and the summary's
/// counts (and a second time only for a median or percentile the first pass cannot pin; see
/// [`crate::postflight::summary::Stats::finish`]).
fn plot(args: PlotArgs) -> anyhow::Result<()> {
    let config = Config::load_or_default(args.config.as_deref())?;
    let window = Window::new(args.from, args.to)?;
    let file = args.log.display().to_string();
    let reader = read::open(&args.log)?;
    let pose = PoseTorque::new(&config);
    let mut gathered = Gathered::new(reader.extra_columns(), &pose);
    let (mut all, mut kept) = (Count::default(), Count::default());
    let done = reader.rows(|r| {
        all.push(r.t_s);
        if window.holds(r.t_s) {
            kept.push(r.t_s);
            gathered.push(&r);
        }
    })?;
    for w in &done.warnings {
        eprintln!("aadc: warning: {w}");
    }
    anyhow::ensure!(all.rows > 0, "{file}: no readable cycles in the flight log");
    let windowed = window_note(&window, &all, &kept, &file)?;
    let name = args
        .log
        .file_name()
        .map_or_else(|| file.clone(), |n| n.to_string_lossy().into_owned());
    let mut notes: Vec<String> = windowed.into_iter().collect();
    notes.push(format!(
        "The poses' torques assume the configured payload ({} kg) held throughout: the log does not record the gripper.",
        pose.load_kg
    ));
    let again = |sink: &mut dyn FnMut(&read::LogRow)| -> anyhow::Result<()> {
        read::open(&args.log)?.until(done.end_offset).rows(|r| {
            if window.holds(r.t_s) {
                sink(&r);
            }
        })?;
        Ok(())
    };
    let ready = gathered.finish(again)?;
    let out = OutDir::begin(&args.out, "summary.md", &[])?;
    let text = ready.write(
        &args.out,
        &format!("Flight log `{name}`"),
        &done.warnings,
        &notes,
    )?;
    out.finish(text.as_bytes())?;
    print!("{text}");
    eprintln!("aadc: wrote {}", args.out.join("summary.md").display());
    Ok(())
}
