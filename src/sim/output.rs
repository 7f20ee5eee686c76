//! Writes a set of runs into the output directory in the layout interfaces.md fixes:
//! one run: `metrics.json`, `trace.csv`; compare: `no-swing/` and `aadc/` with those, and
//! `comparison.json`; in both, the PNG figures and `report.md` at the top.

use std::path::Path;
use std::time::Instant;

use anyhow::Context as _;

use super::Mode;
use super::figures::{self, AADC_COLOR, NO_SWING_COLOR, RunSeries};
use super::metrics::{Comparison, Metrics, RotorDrag};
use super::report::{self, ReportInput, ReportRun};
use super::trace::{self, TraceRow};
use crate::outdir::OutDir;

/// What one run recorded.
#[derive(Debug, Clone, PartialEq)]
pub struct RunRecord {
    pub mode: Mode,
    pub rows: Vec<TraceRow>,
    /// `(scenario time s, solve µs)` of every solve the daemon made.
    pub solve_times: Vec<(f64, f64)>,
    /// What the daemon counted (refusals, solver failures, branch escapes) by the end.
    pub counters: crate::core::Counters,
    /// Gripper writes the servo did not acknowledge, when and why.
    pub gripper_failures: Vec<String>,
    /// The hover calibration the operator applied in the pre-roll (scenario time, estimate).
    pub hover_calibration: Option<(f64, crate::core::calibration::HoverEstimate)>,
}

/// What the scenario is, for the metrics and the report.
pub struct ScenarioSummary {
    pub name: String,
    pub duration_s: f64,
    /// Markdown lines describing it.
    pub description: String,
    /// Whether it has force terms (not in the trace's disturbance torque).
    pub has_forces: bool,
}

impl ScenarioSummary {
    /// The summary of `scenario`: its name, duration and [`super::describe::describe`]'s lines.
    pub fn of(scenario: &sitl::scenario::Scenario) -> ScenarioSummary {
        ScenarioSummary {
            name: scenario.name.clone(),
            duration_s: scenario.duration_s,
            description: super::describe::describe(scenario),
            has_forces: scenario.has_forces(),
        }
    }
}

/// The scores written.
pub struct Written {
    pub metrics: Vec<Metrics>,
    pub comparison: Option<Comparison>,
}

fn write_json(
    out: &OutDir,
    name: impl AsRef<Path>,
    value: &impl serde::Serialize,
) -> anyhow::Result<()> {
    let mut text = serde_json::to_string_pretty(value)?;
    text.push('\n');
    out.write(name, text.as_bytes())
}

/// The files of one layout that the other does not write: a run into a directory that holds
/// the other layout's removes them, so no earlier comparison sits beside a new single run.
const SINGLE_ONLY: [&str; 2] = ["metrics.json", "trace.csv"];
const COMPARE_ONLY: [&str; 5] = [
    "comparison.json",
    "aadc/metrics.json",
    "aadc/trace.csv",
    "no-swing/metrics.json",
    "no-swing/trace.csv",
];

/// Opens `out` for a run of one mode or, with `compare`, both (see [`crate::outdir`]):
/// `report.md` is written last.
pub fn begin(out: &Path, compare: bool) -> anyhow::Result<OutDir> {
    OutDir::begin(
        out,
        "report.md",
        if compare { &SINGLE_ONLY } else { &COMPARE_ONLY },
    )
}

/// The metrics of each of `runs`, in order, and their comparison when both modes flew.
pub fn score(
    scenario: &ScenarioSummary,
    runs: &[RunRecord],
    rotors: RotorDrag,
) -> anyhow::Result<Written> {
    let metrics = runs
        .iter()
        .map(|run| {
            Metrics::from_trace(
                &scenario.name,
                run.mode,
                scenario.duration_s,
                &run.rows,
                &run.solve_times,
                rotors,
            )
            .with_context(|| format!("scoring the {} run", run.mode.as_str()))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let comparison = match (
        runs.iter().position(|r| r.mode == Mode::NoSwing),
        runs.iter().position(|r| r.mode == Mode::Aadc),
    ) {
        (Some(ns), Some(a)) => Some(Comparison::new(&metrics[ns], &metrics[a])),
        _ => None,
    };
    Ok(Written {
        metrics,
        comparison,
    })
}

/// Scores `runs` (one, or no-swing and AADC) and writes everything into `out` (from
/// [`begin`] with as many modes), `report.md` last.
pub fn write(
    out: OutDir,
    scenario: &ScenarioSummary,
    runs: &[RunRecord],
    rotors: RotorDrag,
    joint_limits: ([f64; 4], [f64; 4]),
    command: &str,
    started: Instant,
) -> anyhow::Result<Written> {
    let compare = runs.len() > 1;
    let Written {
        metrics,
        comparison,
    } = score(scenario, runs, rotors)?;
    for (run, m) in runs.iter().zip(&metrics) {
        let dir = if compare { run.mode.as_str() } else { "" };
        write_json(&out, Path::new(dir).join("metrics.json"), m)?;
        out.write(
            Path::new(dir).join("trace.csv"),
            trace::to_csv(&run.rows).as_bytes(),
        )?;
    }
    if let Some(c) = &comparison {
        write_json(&out, "comparison.json", c)?;
    }
    let series: Vec<RunSeries<'_>> = runs
        .iter()
        .map(|r| RunSeries {
            label: if r.mode == Mode::Aadc {
                "AADC"
            } else {
                "no swing"
            },
            color: if r.mode == Mode::Aadc {
                AADC_COLOR
            } else {
                NO_SWING_COLOR
            },
            rows: &r.rows,
        })
        .collect();
    let figures = figures::write_all(out.path(), &series, scenario.duration_s)?;
    let text = report::render(&ReportInput {
        command: command.to_string(),
        scenario_description: scenario.description.clone(),
        has_forces: scenario.has_forces,
        runs: runs
            .iter()
            .zip(&metrics)
            .map(|(r, m)| ReportRun {
                metrics: m,
                rows: &r.rows,
                counters: &r.counters,
                gripper_failures: &r.gripper_failures,
            })
            .collect(),
        comparison: comparison.as_ref(),
        figures,
        wall_s: started.elapsed().as_secs_f64(),
        joint_limits,
    });
    out.finish(text.as_bytes())?;
    Ok(Written {
        metrics,
        comparison,
    })
}
