//! `aadc sweep`: a Monte-Carlo campaign of compare runs, `aadc sweep merge` for the shards of
//! one, and `aadc sweep diff` for two campaigns of the same cases.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context as _;

use crate::config::Config;
use crate::sim::progress::ProgressBoard;
use crate::sim::sweep::family::{self, Family};
use crate::sim::sweep::stats::{self, Summary};
use crate::sim::sweep::{self, Campaign, Flight, Shard, Source, SweepFile, report, settings};

/// The long help of `aadc sweep`.
pub const ABOUT: &str = "\
Flies many scenarios as `aadc sim --mode compare` does, on all cores, and writes the
distribution of the ratios AADC / no-swing: sweep.json, report.md (with the max-offset ratios
by the timescale of each case's dominant roll/pitch term), cdf.png, timescale.png, the worst
cases as scenario files (worst/*.toml, for `aadc sim --scenario`), family.toml and config.toml.

Scenarios come from a family (`--family`, drawn with `--seed`) or a directory (`--scenarios`).
Case i of a family is drawn from its own seed (from --seed and i alone), so a case is the same
in any campaign size, shard or thread count. A family draws, all uniform and independent:
`disturbances` terms (an integer range), each on an axis of `axes`, of a kind of `kinds`
(repeat an entry to weight it): `sine` (peak in ±`amplitude_nm`, period in `period_s`),
`step` (level in ±`amplitude_nm`), `turbulence` (RMS in `rms_nm`, corner in `corner_hz`);
on the force axes `north` and `east` (the wind's drag, at `force_at_m` in the body frame) the
same with `amplitude_n` and `rms_n`, in N; each active from a start in [0, duration_s - min_active_s] to an end in
[start + min_active_s, duration_s]; a payload of `payload_kg` (a list), released with
probability `drop_probability` at a time in `drop_at_s`. Cases whose no-swing peak offset is
below `min_no_swing_offset_m` (nothing to win, e.g. yaw alone) are counted, left out; cases
whose no-swing flight lost yaw control (spun past 3 rad/s: a yaw torque beyond the airframe's
authority) are flown both ways and counted apart, their max-offset ratios reported on their own.
Model errors (the simulated vehicle differs from --config's; off at 0): every link's mass
scaled by 1 + e with e in ±`link_mass_error` (0.2: ±20 %), the rotor thrust constant by
1 + e with e in ±`rotor_constant_error`, every centre-of-mass coordinate of every link moved
by up to ±`com_error_m`; e.g. `--family-set link_mass_error=0.2`. A case's scenario file
carries them as its [vehicle] and [arm] tables.

Built-in families: `random` (1-4 sines of period 4-30 s and steps on roll/pitch/yaw, up to
0.8 N·m each; payload 0/0.2/0.4 kg, dropped in a third of the flights with one; 30 s after
20 s settling), `turbulence` (1-3 turbulence terms, RMS 0.05-0.3 N·m, corner 0.1-1 Hz, on
for at least 10 s) and `wind` (1-3 horizontal forces, north or east, at the body's origin,
the bare vehicle's centre of mass: sines and steps of 0.5-4 N, turbulence of 0.3-2 N RMS).
`--family FILE` reads a TOML of the same keys (missing keys: `random`'s);
`aadc sweep --print-family NAME` prints one to start from.

Across machines: `--shard K/N` flies the cases i with i mod N = K (0 <= K < N) and writes
that shard's sweep.json; `aadc sweep merge --out DIR A/sweep.json B/sweep.json ...` checks the
shards are one campaign, complete, and writes the report an unsharded run would.

Each case is recorded in OUT/cases.partial.jsonl as it finishes. A campaign stopped part-way
(Ctrl-C, SIGTERM at a cluster job's time limit) keeps them: the same command with `--resume`
checks OUT holds the same campaign, flies only the missing cases and writes what an
uninterrupted run writes (the file is removed once report.md is written).

The last line on standard output is `sweep-summary {JSON}`: the statistics, the targets and
the throughput, for scripts. Of this invocation: `cases_flown` (cases it flew; on --resume not
the kept ones), `cases_resumed` (kept from OUT/cases.partial.jsonl), `sim_runs_flown` (its
simulation runs: no swing for each flown case, AADC unless the case was left out),
`compare_runs_per_s` (cases_flown / wall_s). The whole campaign's counts are in `summary`.";

/// Arguments of `aadc sweep`.
#[derive(Debug, clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct Args {
    #[command(subcommand)]
    pub command: Option<SweepCommand>,
    #[command(flatten)]
    pub campaign: CampaignArgs,
}

#[derive(Debug, clap::Subcommand)]
pub enum SweepCommand {
    /// Combine the shards' sweep.json into the campaign's report, as an unsharded run writes it.
    Merge(MergeArgs),
    /// Compare two campaigns of the same cases (flown under two configurations, controllers
    /// or latencies) case by case: diff.md, diff.json, cdf.png, change.png, losses/*.toml.
    #[command(long_about = DIFF_ABOUT)]
    Diff(DiffArgs),
}

/// The long help of `aadc sweep diff`.
const DIFF_ABOUT: &str = "\
Compares two campaigns that flew the same cases (the same --family, --family-set, --seed and
--count, or the same --scenarios) under two configurations, controllers or rig latencies, case
by case: for each ratio AADC / no-swing, both campaigns' median / p90 / worst / cases worse
than no swing over the cases scored in both, how many cases got better, stayed within
--tolerance, or got worse, the median change NEW / BASE, and a two-sided sign test of better
against worse (the chance of a split at least that uneven if the change did nothing). It
names the cases that crossed no swing's max offset either way, and writes the largest losses
as scenario files (losses/*.toml) with the commands that fly each as BASE and as NEW did
(base.toml and new.toml are the two configurations). Writes diff.md (also printed),
diff.json, cdf.png (both campaigns' distributions) and change.png (each case's change against
its BASE ratio) into --out. The last line on standard output is `sweep-diff {JSON}`.
--check exits non-zero when a case no worse than no swing in BASE is worse in NEW.";

#[derive(Debug, clap::Args)]
pub struct DiffArgs {
    /// The campaign compared against: its sweep.json, or the directory holding it.
    #[arg(value_name = "BASE")]
    pub base: PathBuf,
    /// The campaign judged: its sweep.json, or the directory holding it.
    #[arg(value_name = "NEW")]
    pub new: PathBuf,
    /// Where to write the comparison (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// A case within this fraction of BASE's ratio counts as unchanged.
    #[arg(long, default_value_t = sweep::diff::DEFAULT_TOLERANCE)]
    pub tolerance: f64,
    /// How many of the largest losses and gains to list (the losses also as scenario files).
    #[arg(long, default_value_t = 5)]
    pub top: usize,
    /// Exit with an error when a case no worse than no swing in BASE is worse in NEW.
    #[arg(long)]
    pub check: bool,
}

#[derive(Debug, clap::Args)]
pub struct MergeArgs {
    /// The shards' sweep.json files (all shards of one campaign).
    #[arg(required = true, value_name = "SWEEP_JSON")]
    pub files: Vec<PathBuf>,
    /// Where to write the merged campaign.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// How many worst cases to write as scenario files.
    #[arg(long, default_value_t = 5)]
    pub worst: usize,
}

#[derive(Debug, clap::Args)]
pub struct CampaignArgs {
    /// A built-in family (`random`, `turbulence`, `wind`) or a family TOML file.
    #[arg(
        long,
        value_name = "NAME|FILE",
        default_value = "random",
        conflicts_with = "scenarios"
    )]
    pub family: String,
    /// Change one key of the family, e.g. `--family-set 'payload_kg=[0.4]'` (repeatable).
    #[arg(long, value_name = "KEY=VALUE", conflicts_with = "scenarios")]
    pub family_set: Vec<String>,
    /// How many scenarios to draw.
    #[arg(long, default_value_t = 100, conflicts_with = "scenarios")]
    pub count: usize,
    /// The campaign's seed.
    #[arg(long, default_value_t = 1, conflicts_with = "scenarios")]
    pub seed: u64,
    /// Fly the scenario files (*.toml) of DIR instead of drawing from a family.
    #[arg(long, value_name = "DIR")]
    pub scenarios: Option<PathBuf>,
    /// With --scenarios: leave out cases whose no-swing peak offset is below this, m.
    #[arg(long, default_value_t = Family::default().min_no_swing_offset_m, requires = "scenarios")]
    pub min_offset_m: f64,
    /// The daemon's configuration (default: the built-in one).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Change one key of the daemon's configuration, e.g.
    /// `--set servos.max_joint_accel_rad_s2=10` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// The SITL autopilot cascade for every case: `paper`, `px4` or `ardupilot` (default: each
    /// scenario's `controller`, else `paper`).
    #[arg(long, value_name = "NAME")]
    pub controller: Option<sitl::autopilot::Controller>,
    /// The rig's command latency for every case, ms, as `aadc sim --command-latency-ms`.
    #[arg(long, value_name = "MS", default_value_t = 0.0)]
    pub command_latency_ms: f64,
    /// Fly only shard K of N (0 <= K < N): the cases i with i mod N = K.
    #[arg(long, value_name = "K/N")]
    pub shard: Option<String>,
    /// Worker threads, at least 1 (default: one per core).
    #[arg(long, value_parser = at_least_one)]
    pub jobs: Option<usize>,
    /// How many worst cases to write as scenario files.
    #[arg(long, default_value_t = 5)]
    pub worst: usize,
    /// Also write each case's full `aadc sim` output (traces, figures) under OUT/cases/.
    #[arg(long)]
    pub case_figures: bool,
    /// Exit with an error when a target of the report is missed.
    #[arg(long)]
    pub check: bool,
    /// Print the family NAME (or FILE, checked) as TOML and exit.
    #[arg(long, value_name = "NAME|FILE", exclusive = true)]
    pub print_family: Option<String>,
    /// Keep the cases an interrupted run of the same campaign into --out finished (its
    /// cases.partial.jsonl, or a finished campaign's sweep.json) and fly only the rest; the
    /// campaign (family, seed, count, shard, configuration, controller, scenarios) must be
    /// the same, and each kept case's scenario the one it would fly now. Without anything to
    /// resume, flies every case.
    #[arg(long)]
    pub resume: bool,
    /// Where to write the campaign (created if missing).
    #[arg(long, value_name = "DIR", required_unless_present = "print_family")]
    pub out: Option<PathBuf>,
}

/// A built-in family by name, else a family file.
fn load_family(name_or_path: &str) -> anyhow::Result<Family> {
    if let Some(f) = Family::preset(name_or_path) {
        return Ok(f);
    }
    let path = Path::new(name_or_path);
    anyhow::ensure!(
        path.exists(),
        "`{name_or_path}` is neither a built-in family ({}) nor a family file",
        family::PRESETS.join(", ")
    );
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    Family::from_toml(&text, &path.display().to_string())
}

fn at_least_one(text: &str) -> Result<usize, String> {
    match text.parse::<usize>() {
        Ok(0) => Err("at least 1 worker thread is needed".into()),
        Ok(n) => Ok(n),
        Err(e) => Err(format!("{e}")),
    }
}

/// The daemon's configuration: the file or the default, with the `--set` changes.
fn daemon_config(args: &CampaignArgs) -> anyhow::Result<Config> {
    let base = Config::load_or_default(args.config.as_deref())?;
    settings::apply(&base, &args.set, "the daemon configuration", |t, o| {
        Ok(Config::from_toml_str(t, o)?)
    })
}

fn campaign(args: &CampaignArgs, config: &Config) -> anyhow::Result<Campaign> {
    let campaign = match &args.scenarios {
        Some(dir) => Campaign::new(Source::directory(dir)?, config, args.min_offset_m),
        None => {
            let base = load_family(&args.family)?;
            let family = settings::apply(&base, &args.family_set, "the family", |t, o| {
                Family::from_toml(t, o)
            })?;
            anyhow::ensure!(args.count > 0, "--count must be at least 1");
            Campaign::of_family(family, args.seed, args.count, config)
        }
    }?;
    Ok(Campaign {
        controller: args.controller,
        command_latency_ms: crate::sim::runner::check_command_latency_ms(args.command_latency_ms)
            .context("--command-latency-ms")?,
        ..campaign
    })
}

/// Runs `aadc sweep` (or `aadc sweep merge`).
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        Some(SweepCommand::Merge(m)) => return merge(m),
        Some(SweepCommand::Diff(d)) => return diff(d),
        None => {}
    }
    let args = args.campaign;
    if let Some(name) = &args.print_family {
        print!("{}", load_family(name)?.to_toml());
        return Ok(());
    }
    let out = args.out.as_deref().expect("clap requires --out");
    let started = Instant::now();
    let config = daemon_config(&args)?;
    let campaign = campaign(&args, &config)?;
    let shard = args.shard.as_deref().map(Shard::parse).transpose()?;
    let jobs = args
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let finished = if args.resume {
        sweep::journal::finished(out, &campaign, shard, &config)?
    } else {
        Vec::new()
    };
    let out_dir = report::begin(out)?;
    let journal = sweep::journal::Journal::start(out, &campaign, shard, &finished)?;
    crate::outdir::say_on_interrupt(&format!(
        "aadc: interrupted: {} holds no complete campaign (its sweep.json and report.md are written at the end, report.md last); \
         the finished cases are kept in {}: `{}` flies only the rest",
        out.display(),
        out.join(sweep::journal::FILE).display(),
        resume_command()
    ));
    let case_dir = out.join("cases");
    let flight = Flight {
        campaign: &campaign,
        config: &config,
        shard,
        jobs,
        case_dir: args.case_figures.then_some(case_dir.as_path()),
        finished,
        journal: Some(&journal),
    };
    let kept: std::collections::BTreeSet<usize> = flight.finished.iter().map(|c| c.index).collect();
    let flying = sweep::to_fly(&flight);
    if args.resume {
        eprintln!(
            "resuming: {} cases flown before, {flying} to fly",
            flight.finished.len()
        );
    }
    let bar = ProgressBoard::new().cases(flying);
    let file = sweep::fly(&flight, &|| bar.done())?;
    bar.finish();
    let wall_s = started.elapsed().as_secs_f64();
    report::write(out_dir, &file, args.worst)?;
    journal.remove()?;
    let flown = || file.cases.iter().filter(|c| !kept.contains(&c.index));
    let throughput = Throughput {
        wall_s,
        jobs,
        cases_flown: flown().count(),
        cases_resumed: kept.len(),
        sim_runs_flown: flown().map(sweep::Case::sim_runs).sum(),
    };
    finish(&file, out, Some(throughput), args.check)
}

/// What one `aadc sweep` invocation flew and how fast: on `--resume` only the cases it flew
/// itself, not those kept from the journal.
struct Throughput {
    wall_s: f64,
    jobs: usize,
    cases_flown: usize,
    cases_resumed: usize,
    sim_runs_flown: usize,
}

/// This process's command line with `--resume`, quoted for a POSIX shell.
fn resume_command() -> String {
    let quote = |a: String| {
        let plain = !a.is_empty()
            && a.chars()
                .all(|c| c.is_ascii_alphanumeric() || "-_./=:,+@%".contains(c));
        if plain {
            a
        } else {
            format!("'{}'", a.replace('\'', "'\\''"))
        }
    };
    let mut words: Vec<String> = std::env::args().map(quote).collect();
    if !words.iter().any(|w| w == "--resume") {
        words.push("--resume".into());
    }
    words.join(" ")
}

fn merge(args: MergeArgs) -> anyhow::Result<()> {
    let files = args
        .files
        .iter()
        .map(|p| Ok((p.display().to_string(), SweepFile::load(p)?)))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let merged = sweep::merge(files)?;
    report::write(report::begin(&args.out)?, &merged, args.worst)?;
    finish(&merged, &args.out, None, false)
}

/// A sweep.json given as the file or the directory that holds it.
fn sweep_json(path: &Path) -> PathBuf {
    if path.is_dir() {
        path.join("sweep.json")
    } else {
        path.to_path_buf()
    }
}

fn diff(args: DiffArgs) -> anyhow::Result<()> {
    let (base_path, new_path) = (sweep_json(&args.base), sweep_json(&args.new));
    let (base_name, new_name) = (
        base_path.display().to_string(),
        new_path.display().to_string(),
    );
    let (base, new) = (SweepFile::load(&base_path)?, SweepFile::load(&new_path)?);
    let compared = sweep::diff::compare((&base_name, &base), (&new_name, &new), args.tolerance)?;
    let sides = sweep::diff::Sides {
        base: (&base_name, &base),
        new: (&new_name, &new),
        top: args.top,
    };
    print!("{}", sweep::diff::write(&args.out, &compared, &sides)?);
    let diff = &compared.diff;
    println!("written to {}", args.out.display());
    println!("sweep-diff {}", serde_json::to_string(&diff)?);
    anyhow::ensure!(
        !args.check || diff.newly_worse.is_empty(),
        "--check: {} case(s) no worse than no swing in BASE are worse in NEW",
        diff.newly_worse.len()
    );
    Ok(())
}

/// Prints the table and the machine-readable summary line.
fn finish(
    file: &SweepFile,
    out: &Path,
    timing: Option<Throughput>,
    check: bool,
) -> anyhow::Result<()> {
    let summary = Summary::of(&file.cases);
    let judged = stats::judge(&summary);
    println!(
        "{} cases, {} left out, {} lost yaw control (counted apart), {} scored",
        summary.cases, summary.excluded, summary.lost_yaw, summary.scored
    );
    if let Some(d) = &summary.lost_yaw_max_offset {
        println!(
            "  lost yaw control, max offset ratio: median {:.3}, p90 {:.3}, worst {:.3}, {} worse than no swing",
            d.median, d.p90, d.worst, d.worse_than_no_swing
        );
    }
    for (field, name) in stats::FIGURES {
        if let Some(d) = summary.distribution(field) {
            println!(
                "  {name:>14} ratio: median {:.3}, p90 {:.3}, worst {:.3}, {} worse than no swing",
                d.median, d.p90, d.worst, d.worse_than_no_swing
            );
        }
    }
    for j in &judged {
        println!(
            "  {}: {} {}",
            j.target.describe(),
            j.value_text(),
            if j.met { "met" } else { "MISSED" }
        );
    }
    let mut line = serde_json::json!({
        "summary": summary,
        "targets_met": judged.iter().all(|j| j.met),
        "out": out.display().to_string(),
    });
    if let Some(t) = timing {
        let resumed = if t.cases_resumed > 0 {
            format!(" ({} kept from before)", t.cases_resumed)
        } else {
            String::new()
        };
        println!(
            "wrote {} in {:.1} s: {} cases flown{resumed}, {} compare runs/s on {} threads",
            out.join("report.md").display(),
            t.wall_s,
            t.cases_flown,
            fmt_rate(t.cases_flown, t.wall_s),
            t.jobs
        );
        line["wall_s"] = t.wall_s.into();
        line["cases_flown"] = t.cases_flown.into();
        line["cases_resumed"] = t.cases_resumed.into();
        line["sim_runs_flown"] = t.sim_runs_flown.into();
        line["compare_runs_per_s"] = (t.cases_flown as f64 / t.wall_s).into();
    } else {
        println!("wrote {}", out.join("report.md").display());
    }
    println!("sweep-summary {line}");
    if check {
        let missed: Vec<String> = judged
            .iter()
            .filter(|j| !j.met)
            .map(|j| j.target.describe())
            .collect();
        anyhow::ensure!(missed.is_empty(), "targets missed: {}", missed.join("; "));
    }
    Ok(())
}

fn fmt_rate(cases: usize, wall_s: f64) -> String {
    format!("{:.2}", cases as f64 / wall_s.max(1e-9))
}
