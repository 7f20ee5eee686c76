//! What `aadc replay` writes into its output directory:
//! - `trace.csv`: the flight log's columns (so `aadc log plot` reads it too) with the solve
//!   time left empty, then `q1_plan_rad`..`q4_plan_rad` (the solver's pose before shaping),
//!   `solver_iterations`, and, when the recording has the daemon's own telemetry,
//!   `rec_tau_lum_x_nm`..`rec_tau_lum_z_nm` (its τ̂_lum as flown). A pure function of the
//!   recording, the configuration and the parameters: the same bytes every time;
//! - `messages.csv` (`system,component,message,count,first_unix_s,last_unix_s`): who sent
//!   what in the recording, each sender's messages counted by type with their first and last
//!   arrival (UNIX s), to check against another reader of the same file;
//! - `solve_times.csv` (`t_s,solve_us,iterations,status`): this machine's wall-clock solve
//!   times, which vary from run to run;
//! - the flight log's PNG figures and `report.md`.

use std::fmt::Write as _;
use std::path::Path;

use super::census::{self, Source};
use super::drive::{ArmAssumption, Replay, Row};
use super::input::Decoded;
use crate::flightlog::read::{FlightLogData, LogRow};
use crate::flightlog::{HEADER, format_record, push_number};
use crate::outdir::OutDir;
use crate::postflight::{Gathered, PoseTorque};
use crate::solver::SolveStatus;

const PLAN_COLUMNS: [&str; 4] = ["q1_plan_rad", "q2_plan_rad", "q3_plan_rad", "q4_plan_rad"];
const RECORDED_COLUMNS: [&str; 3] = ["rec_tau_lum_x_nm", "rec_tau_lum_y_nm", "rec_tau_lum_z_nm"];

fn has_recorded(rows: &[Row]) -> bool {
    rows.iter().any(|r| r.recorded_tau_lum.is_some())
}

fn extra_columns(rows: &[Row]) -> Vec<&'static str> {
    let mut cols: Vec<&str> = PLAN_COLUMNS.to_vec();
    cols.push("solver_iterations");
    if has_recorded(rows) {
        cols.extend(RECORDED_COLUMNS);
    }
    cols
}

fn extra_values(row: &Row, recorded: bool) -> Vec<f64> {
    let mut v: Vec<f64> = row.q_plan.unwrap_or([f64::NAN; 4]).to_vec();
    v.push(row.iterations.map_or(f64::NAN, f64::from));
    if recorded {
        v.extend(row.recorded_tau_lum.unwrap_or([f64::NAN; 3]));
    }
    v
}

/// `trace.csv`'s text.
pub fn trace_csv(rows: &[Row]) -> String {
    let recorded = has_recorded(rows);
    let mut out = format!("{HEADER},{}\n", extra_columns(rows).join(","));
    for row in rows {
        let mut record = row.record.clone();
        record.solve_us = f64::NAN; // wall clock: in solve_times.csv
        format_record(&mut out, &record);
        out.pop(); // the newline
        for v in extra_values(row, recorded) {
            push_number(&mut out, v);
        }
        out.push('\n');
    }
    out
}

/// `messages.csv`'s text.
pub fn messages_csv(sources: &[Source]) -> String {
    let mut out = String::from("system,component,message,count,first_unix_s,last_unix_s\n");
    for s in sources {
        for (name, n, first, last) in s.message_spans() {
            let _ = writeln!(
                out,
                "{},{},{name},{n},{:.6},{:.6}",
                s.system,
                s.component,
                first as f64 * 1e-6,
                last as f64 * 1e-6
            );
        }
    }
    out
}

/// The report's account of who sent what, times from the recording's first record.
/// Rates are shown unless the recorder's clock stepped (`rates` false): arrival times across
/// a step say nothing of one.
fn sources_table(sources: &[Source], rates: bool) -> String {
    let t0 = sources.iter().map(|s| s.first_unix_us).min().unwrap_or(0);
    let rel = |us: u64| us.saturating_sub(t0) as f64 * 1e-6;
    let mut text = String::from(
        "**The recording** (every sender; `messages.csv` has each message's count and span):\n\n\
         | sender | frames | MAVLink 1 | signed | from (s) | to (s) | messages (most first) |\n\
         |---|---|---|---|---|---|---|",
    );
    for s in sources {
        let mut m: Vec<(&str, u64, u64, u64)> = s.message_spans();
        m.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(b.0)));
        let listed: Vec<String> = m
            .iter()
            .map(|&(name, n, first, last)| {
                if rates && last > first {
                    let hz = (n - 1) as f64 / ((last - first) as f64 * 1e-6);
                    format!("{name} ×{n} ({hz:.1} Hz)")
                } else {
                    format!("{name} ×{n}")
                }
            })
            .collect();
        let _ = write!(
            text,
            "\n| {} | {} | {} | {} | {:.2} | {:.2} | {} |",
            s.who(),
            s.frames(),
            s.v1_frames,
            s.signed_frames,
            rel(s.first_unix_us),
            rel(s.last_unix_us),
            listed.join(", ")
        );
    }
    text
}

fn solve_times_csv(rows: &[Row]) -> String {
    let mut out = String::from("t_s,solve_us,iterations,status\n");
    for r in rows.iter().filter(|r| r.record.solve_us > 0.0) {
        let _ = writeln!(
            out,
            "{:.6},{:.1},{},{}",
            r.record.t_s,
            r.record.solve_us,
            r.iterations.unwrap_or(0),
            r.record.solver_status.map_or("", SolveStatus::as_str)
        );
    }
    out
}

/// The replay as a flight log in memory (solve times included), for the figures and summary.
pub fn as_flight_log(rows: &[Row], warnings: Vec<String>) -> FlightLogData {
    let recorded = has_recorded(rows);
    FlightLogData {
        rows: rows
            .iter()
            .map(|r| LogRow::of_record(&r.record, extra_values(r, recorded)))
            .collect(),
        extra_columns: extra_columns(rows).iter().map(|c| c.to_string()).collect(),
        warnings,
    }
}

/// What the report's head needs.
pub struct ReportHead<'a> {
    pub file: &'a str,
    pub command: &'a str,
    pub wall_s: f64,
    pub decoded: &'a Decoded,
    pub arm: ArmAssumption,
    pub held_pose: Option<[f64; 4]>,
}

/// Most STATUSTEXTs listed.
const LISTED_TEXTS: usize = 30;

fn head(h: &ReportHead<'_>, replay: &Replay) -> Vec<String> {
    let d = h.decoded;
    let mut notes = vec![format!(
        "What the daemon would have done with this recording: {} frames ({} MAVLink 1) over {:.2} s of \
         the recording, from autopilot {}/{}, fed to the daemon's core at their arrival times{}. \
         Reproduce with `{}` (took {:.2} s wall time).",
        replay.frames_fed,
        d.v1_frames,
        replay.span_s,
        replay.autopilot.0,
        replay.autopilot.1,
        if replay.own_frames > 0 {
            format!(
                "; the recording daemon's own {} frames were not fed",
                replay.own_frames
            )
        } else {
            String::new()
        },
        h.command,
        h.wall_s
    )];
    notes.push(format!(
        "**Assumed.** The recording has no servo replies: {}. The recorded vehicle did not answer the \
         replayed swing: attitude, rates and motor outputs are the flight's (what the swing would have \
         done to the flight is `aadc sim`'s to show). The poses' torques assume the configured payload held.",
        h.arm.describe()
    ));
    notes.push(sources_table(
        &replay.sources,
        replay.clock.steps.is_empty(),
    ));
    let others: Vec<String> = census::other_autopilots(&replay.sources, replay.autopilot)
        .iter()
        .map(|s| s.who())
        .collect();
    if !others.is_empty() {
        notes.push(format!(
            "Also heard, not followed (the daemon follows the first autopilot heard): {}. To replay \
             another, set `mavlink.system_id` to its system in the configuration (`--config`).",
            others.join(", ")
        ));
    }
    for (system, component, n) in &replay.attitude_from_euler {
        notes.push(format!(
            "{system}/{component} sent ATTITUDE (Euler angles) and no ATTITUDE_QUATERNION: its {n} ATTITUDE \
             frames were fed to the core as ATTITUDE_QUATERNION (the same estimate, same time and rates)."
        ));
    }
    if let (ArmAssumption::Held, Some(q)) = (h.arm, h.held_pose) {
        notes.push(format!("The arm stood at {q:?} rad (`--arm-pose`)."));
    }
    let params: Vec<String> = replay
        .params
        .iter()
        .map(|(n, v)| format!("`{n}` = {v}"))
        .collect();
    notes.push(format!(
        "**Parameters** (AADC_ENABLE = 1 unless `--set`): {}.",
        params.join(", ")
    ));
    let sets = |list: &[(f64, String, f32)]| -> String {
        list.iter()
            .map(|(t, n, v)| format!("{n} = {v} at {t:.2} s"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    if !replay.recorded_sets.is_empty() {
        notes.push(format!(
            "Recorded parameter sets passed to the core: {}.",
            sets(&replay.recorded_sets)
        ));
    }
    if !replay.ignored_sets.is_empty() {
        notes.push(format!(
            "Recorded parameter sets not applied (the replay fixes these): {}.",
            sets(&replay.ignored_sets)
        ));
    }
    if !d.unknown.is_empty() {
        let list: Vec<String> = d
            .unknown
            .iter()
            .map(|(id, n)| format!("id {id} ×{n}"))
            .collect();
        notes.push(format!(
            "Frames of messages this build does not know (skipped): {}.",
            list.join(", ")
        ));
    }
    let c = &replay.clock;
    for step in &c.steps {
        notes.push(format!(
            "**The recorder's clock stepped** {} by {:.3} s at byte offset {} ({:.2} s into the replay): {}",
            if step.by_s < 0.0 { "back" } else { "forward" },
            step.by_s.abs(),
            step.offset,
            step.at_s,
            if step.by_s < 0.0 {
                "the replay goes on from the time before the step."
            } else {
                "the autopilot's boot time ran on as if no time had passed, so the step was taken out."
            }
        ));
    }
    for gap in &c.gaps {
        notes.push(format!(
            "No records for {:.2} s from {:.2} s (byte offset {}): replayed as a silence (the autopilot's boot \
             time ran on as long, or nothing tells otherwise).",
            gap.len_s, gap.at_s, gap.offset
        ));
    }
    if c.reordered > 0 {
        notes.push(format!(
            "{} records arrived a little earlier than the one before (written out of order); they were \
             replayed at the time before.",
            c.reordered
        ));
    }
    if !replay.statustexts.is_empty() {
        let mut text = String::from("**The daemon would have said** (STATUSTEXT):\n");
        for (t, s) in replay.statustexts.iter().take(LISTED_TEXTS) {
            let _ = write!(text, "\n- {t:.2} s: {s}");
        }
        if replay.statustexts.len() > LISTED_TEXTS {
            let _ = write!(
                text,
                "\n- … and {} more",
                replay.statustexts.len() - LISTED_TEXTS
            );
        }
        notes.push(text);
    }
    let c = &replay.counters;
    notes.push(format!(
        "The core counted {} refused poses, {} solver failures, {} branch escapes, {} rejected samples \
         (non-finite {}, quaternion {}, rates {}, time {}), {} rejected motor reports.",
        c.refused_poses,
        c.solver_failures,
        c.branch_escapes,
        c.rejected_non_finite + c.rejected_quaternion + c.rejected_rates + c.rejected_time,
        c.rejected_non_finite,
        c.rejected_quaternion,
        c.rejected_rates,
        c.rejected_time,
        c.rejected_motor_reports
    ));
    notes.push(
        "`trace.csv` is a pure function of the recording, the configuration and the parameters (the \
         same bytes every run); the solve times are this machine's wall clock (`solve_times.csv`)."
            .into(),
    );
    notes
}

/// Opens `out` for a replay (see [`crate::outdir`]): `report.md` is written last.
pub fn begin(out: &Path) -> anyhow::Result<OutDir> {
    OutDir::begin(out, "report.md", &[])
}

/// Writes everything into `out` (from [`begin`]), `report.md` last; returns the report's text.
pub fn write(
    out: OutDir,
    replay: &Replay,
    h: &ReportHead<'_>,
    pose: &PoseTorque,
) -> anyhow::Result<String> {
    out.write("trace.csv", trace_csv(&replay.rows).as_bytes())?;
    out.write("solve_times.csv", solve_times_csv(&replay.rows).as_bytes())?;
    out.write("messages.csv", messages_csv(&replay.sources).as_bytes())?;
    let data = as_flight_log(&replay.rows, h.decoded.warnings.clone());
    let title = format!("`aadc replay`: `{}`", h.file);
    let text = Gathered::of_replay(&data, pose)?.write(
        out.path(),
        &title,
        &data.warnings,
        &head(h, replay),
    )?;
    out.finish(text.as_bytes())?;
    Ok(text)
}
