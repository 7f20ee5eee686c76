//! The summary of a flight log: how long, how much time in each state, every state change,
//! faults and failsafes, refused poses, solver times, torque peaks, and what could not be
//! read. Markdown, for `summary.md` and the terminal alike.

use std::fmt::Write as _;

use crate::core::SupervisorState;
use crate::flightlog::read::{FlightLogData, LogRow};

/// The value at nearest rank `p` (0..=1) of sorted, non-empty `sorted`.
pub fn percentile(sorted: &[f64], p: f64) -> f64 {
    let n = sorted.len();
    let rank = ((p * n as f64).ceil() as usize).clamp(1, n);
    sorted[rank - 1]
}

/// The median of sorted, non-empty `sorted` (the mean of the middle two for an even count).
pub fn median(sorted: &[f64]) -> f64 {
    let n = sorted.len();
    if n % 2 == 1 {
        sorted[n / 2]
    } else {
        0.5 * (sorted[n / 2 - 1] + sorted[n / 2])
    }
}

/// Median, 99th percentile (nearest rank) and maximum of solve times, µs.
pub fn solve_time_stats(mut times_us: Vec<f64>) -> Option<(f64, f64, f64)> {
    if times_us.is_empty() {
        return None;
    }
    times_us.sort_by(f64::total_cmp);
    let n = times_us.len();
    Some((
        median(&times_us),
        percentile(&times_us, 0.99),
        times_us[n - 1],
    ))
}

/// A stretch of consecutive cycles in one state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spell {
    pub state: SupervisorState,
    pub from_s: f64,
    pub to_s: f64,
}

/// The log cut into spells of one state each; a spell lasts until the next one starts (the
/// last until the last row).
pub fn spells(rows: &[LogRow]) -> Vec<Spell> {
    let mut out: Vec<Spell> = Vec::new();
    for r in rows {
        match out.last_mut() {
            Some(s) if s.state == r.state => s.to_s = r.t_s,
            Some(s) => {
                s.to_s = r.t_s;
                out.push(Spell {
                    state: r.state,
                    from_s: r.t_s,
                    to_s: r.t_s,
                });
            }
            None => out.push(Spell {
                state: r.state,
                from_s: r.t_s,
                to_s: r.t_s,
            }),
        }
    }
    out
}

/// A cycle where the daemon knew the arm's pose and was not in fault, yet commanded nothing:
/// its pose check refused the goal.
pub fn refused(r: &LogRow) -> bool {
    r.state != SupervisorState::Fault
        && r.q_meas_rad.iter().all(|v| v.is_finite())
        && r.q_cmd_rad.iter().any(|v| v.is_nan())
}

fn fmt_s(v: f64) -> String {
    format!("{v:.2}")
}

/// Runs of consecutive rows where `f` holds: `(first t, last t, rows)`.
fn runs_where(rows: &[LogRow], f: impl Fn(&LogRow) -> bool) -> Vec<(f64, f64, usize)> {
    let mut out: Vec<(f64, f64, usize)> = Vec::new();
    let mut inside = false;
    for r in rows {
        let now = f(r);
        match (now, inside, out.last_mut()) {
            (true, true, Some(last)) => {
                last.1 = r.t_s;
                last.2 += 1;
            }
            (true, _, _) => out.push((r.t_s, r.t_s, 1)),
            _ => {}
        }
        inside = now;
    }
    out
}

fn peak(rows: &[LogRow], f: impl Fn(&LogRow) -> f64) -> Option<(f64, f64)> {
    rows.iter()
        .map(|r| (f(r), r.t_s))
        .filter(|(v, _)| v.is_finite())
        .fold(None, |best: Option<(f64, f64)>, (v, t)| match best {
            Some((b, _)) if b.abs() >= v.abs() => best,
            _ => Some((v, t)),
        })
}

/// Most state changes listed one by one; the rest are counted.
const LISTED_CHANGES: usize = 25;

/// The summary of `data`, titled `title`. `notes` are lines the caller adds (what a replay
/// assumed, for instance); `figures` are `(file, caption)` of the PNGs written beside it.
pub fn render(
    title: &str,
    data: &FlightLogData,
    notes: &[String],
    figures: &[(&str, &str)],
) -> String {
    let mut out = String::new();
    let rows = &data.rows;
    let _ = writeln!(out, "# {title}\n");
    for n in notes {
        let _ = writeln!(out, "{n}\n");
    }
    let (Some(first), Some(last)) = (rows.first(), rows.last()) else {
        let _ = writeln!(out, "The log has no readable cycles.");
        warnings(&mut out, data);
        return out;
    };
    let duration = last.t_s - first.t_s;
    let mut dts: Vec<f64> = rows.windows(2).map(|w| w[1].t_s - w[0].t_s).collect();
    dts.sort_by(f64::total_cmp);
    let rate = dts
        .get(dts.len() / 2)
        .filter(|d| **d > 0.0)
        .map_or(String::new(), |d| {
            format!(" (one every {:.2} ms, {:.0} Hz)", d * 1e3, 1.0 / d)
        });
    let _ = writeln!(
        out,
        "**Duration** {} s (t = {} to {} s), {} cycles{rate}.\n",
        fmt_s(duration),
        fmt_s(first.t_s),
        fmt_s(last.t_s),
        rows.len()
    );
    let spells = spells(rows);
    let _ = writeln!(
        out,
        "## Time in each state\n\n| state | time (s) | share | spells |\n|---|---|---|---|"
    );
    for state in SupervisorState::ALL {
        let mine: Vec<&Spell> = spells.iter().filter(|s| s.state == state).collect();
        let t = mine.iter().fold(0.0, |t, s| t + (s.to_s - s.from_s));
        let share = if duration > 0.0 {
            format!("{:.1} %", 100.0 * t / duration)
        } else {
            "–".into()
        };
        let _ = writeln!(
            out,
            "| {} | {} | {share} | {} |",
            state.name(),
            fmt_s(t),
            mine.len()
        );
    }
    let changes: Vec<(&Spell, &Spell)> = spells.windows(2).map(|w| (&w[0], &w[1])).collect();
    let _ = writeln!(out, "\n## State changes ({})\n", changes.len());
    if changes.is_empty() {
        let _ = writeln!(out, "None: {} throughout.", first.state.name());
    } else {
        let _ = writeln!(out, "| t (s) | from | to |\n|---|---|---|");
        for (a, b) in changes.iter().take(LISTED_CHANGES) {
            let _ = writeln!(
                out,
                "| {} | {} | {} |",
                fmt_s(b.from_s),
                a.state.name(),
                b.state.name()
            );
        }
        if changes.len() > LISTED_CHANGES {
            let _ = writeln!(out, "\n… and {} more.", changes.len() - LISTED_CHANGES);
        }
    }
    let _ = writeln!(out, "\n## Faults and failsafes\n");
    let bad: Vec<&Spell> = spells
        .iter()
        .filter(|s| matches!(s.state, SupervisorState::Fault | SupervisorState::Failsafe))
        .collect();
    if bad.is_empty() {
        let _ = writeln!(out, "None.");
    }
    for s in bad {
        let _ = writeln!(
            out,
            "- **{}** at {} s for {} s",
            s.state.name(),
            fmt_s(s.from_s),
            fmt_s(s.to_s - s.from_s)
        );
    }
    let refusals = runs_where(rows, refused);
    let _ = writeln!(out, "\n## Refused poses\n");
    if refusals.is_empty() {
        let _ = writeln!(out, "None.");
    } else {
        let cycles: usize = refusals.iter().map(|r| r.2).sum();
        let _ = writeln!(
            out,
            "{cycles} cycles in {} spells commanded nothing although the arm's pose was known \
             (the pose check refused the goal); the first at {} s.",
            refusals.len(),
            fmt_s(refusals[0].0)
        );
    }
    solver(&mut out, rows);
    torques(&mut out, rows);
    warnings(&mut out, data);
    if !figures.is_empty() {
        let _ = writeln!(out, "\n## Figures\n");
        for (file, caption) in figures {
            let _ = writeln!(out, "### {caption}\n\n![{caption}]({file})\n");
        }
    }
    out
}

fn solver(out: &mut String, rows: &[LogRow]) {
    let mut times: Vec<f64> = rows
        .iter()
        .map(|r| r.solve_us)
        .filter(|v| v.is_finite() && *v > 0.0)
        .collect();
    let _ = writeln!(out, "\n## Solver\n");
    if times.is_empty() {
        let _ = writeln!(out, "No solves (the swing never ran).");
        return;
    }
    times.sort_by(f64::total_cmp);
    let _ = writeln!(
        out,
        "| solves | median (µs) | p90 (µs) | p99 (µs) | max (µs) |\n|---|---|---|---|---|\n| {} | {:.1} | {:.1} | {:.1} | {:.1} |",
        times.len(),
        percentile(&times, 0.5),
        percentile(&times, 0.9),
        percentile(&times, 0.99),
        times[times.len() - 1]
    );
    let mut statuses: Vec<(&str, usize)> = Vec::new();
    for r in rows.iter().filter(|r| !r.solver_status.is_empty()) {
        match statuses
            .iter_mut()
            .find(|(s, _)| *s == r.solver_status.as_str())
        {
            Some(e) => e.1 += 1,
            None => statuses.push((r.solver_status.as_str(), 1)),
        }
    }
    statuses.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(b.0)));
    let list: Vec<String> = statuses.iter().map(|(s, n)| format!("{s} {n}")).collect();
    if !list.is_empty() {
        let _ = writeln!(out, "\nSolver status: {}.", list.join(", "));
    }
}

fn torques(out: &mut String, rows: &[LogRow]) {
    let _ = writeln!(
        out,
        "\n## Torque peaks (N·m)\n\n| | roll | pitch | yaw |\n|---|---|---|---|"
    );
    for (label, f) in [
        (
            "estimated lumped",
            (|r: &LogRow, a: usize| r.tau_lum_nm[a]) as fn(&LogRow, usize) -> f64,
        ),
        ("target (−τ̂ while active)", |r, a| r.tau_target_nm[a]),
    ] {
        let cells: Vec<String> = (0..3)
            .map(|a| {
                peak(rows, |r| f(r, a)).map_or("–".into(), |(v, t)| format!("{v:.3} at {t:.1} s"))
            })
            .collect();
        let _ = writeln!(out, "| {label} | {} |", cells.join(" | "));
    }
}

fn warnings(out: &mut String, data: &FlightLogData) {
    if data.warnings.is_empty() {
        return;
    }
    let _ = writeln!(out, "\n## Could not be read\n");
    for w in &data.warnings {
        let _ = writeln!(out, "- {w}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(t_s: f64, state: SupervisorState) -> LogRow {
        LogRow {
            t_s,
            state,
            attitude: [1.0, 0.0, 0.0, 0.0],
            rates_rad_s: [0.0; 3],
            tau_lum_nm: [0.0; 3],
            tau_target_nm: [0.0; 3],
            q_cmd_rad: [0.0; 4],
            q_meas_rad: [0.0; 4],
            solve_us: 0.0,
            solver_status: String::new(),
            authority: [1.0; 2],
            extra: vec![],
        }
    }

    /// 10 s idle, 5 s active (one solve a cycle, 10..59 µs), 1 s failsafe, 4 s idle, at 10 Hz.
    fn flight() -> FlightLogData {
        let rows = (0..=200)
            .map(|k| {
                let t = 0.1 * f64::from(k);
                let state = match t {
                    t if t < 10.0 - 1e-9 => SupervisorState::Idle,
                    t if t < 15.0 - 1e-9 => SupervisorState::Active,
                    t if t < 16.0 - 1e-9 => SupervisorState::Failsafe,
                    _ => SupervisorState::Idle,
                };
                let mut r = row(t, state);
                if state == SupervisorState::Active {
                    r.solve_us = 10.0 + f64::from(k - 100);
                    r.solver_status = if k == 120 { "max_iterations" } else { "solved" }.into();
                    r.tau_lum_nm = [0.0, (t - 10.0) * 0.2, 0.0];
                }
                if (16.0..16.25).contains(&t) {
                    r.q_cmd_rad = [f64::NAN; 4];
                }
                r
            })
            .collect();
        FlightLogData {
            rows,
            extra_columns: vec![],
            warnings: vec!["f.csv: line 203 (byte offset 9999): torn".into()],
        }
    }

    #[test]
    fn spells_and_times_add_up_to_the_duration() {
        let data = flight();
        let s = spells(&data.rows);
        assert_eq!(s.len(), 4);
        let total: f64 = s.iter().map(|s| s.to_s - s.from_s).sum();
        assert!((total - 20.0).abs() < 1e-9);
        assert!((s[1].from_s - 10.0).abs() < 1e-9 && (s[1].to_s - 15.0).abs() < 1e-9);
        assert_eq!(s[2].state, SupervisorState::Failsafe);
    }

    #[test]
    fn the_summary_says_what_happened() {
        let text = render("Flight", &flight(), &[], &[("state.png", "States")]);
        assert!(text.contains("**Duration** 20.00 s"), "{text}");
        assert!(
            text.contains("201 cycles (one every 100.00 ms, 10 Hz)"),
            "{text}"
        );
        assert!(text.contains("| idle | 14.00 | 70.0 % | 2 |"), "{text}");
        assert!(text.contains("| active | 5.00 | 25.0 % | 1 |"), "{text}");
        assert!(text.contains("| 15.00 | active | failsafe |"), "{text}");
        assert!(
            text.contains("- **failsafe** at 15.00 s for 1.00 s"),
            "{text}"
        );
        assert!(text.contains("3 cycles in 1 spells"), "{text}");
        // 50 solves of 10..59 µs: nearest-rank p90 is the 45th, 54 µs.
        assert!(
            text.contains("| 50 | 34.0 | 54.0 | 59.0 | 59.0 |"),
            "{text}"
        );
        assert!(text.contains("solved 49, max_iterations 1"), "{text}");
        assert!(text.contains("0.980 at 14.9 s"), "{text}");
        assert!(text.contains("byte offset 9999"));
        assert!(text.contains("![States](state.png)"));
    }

    #[test]
    fn percentiles_are_nearest_rank() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(percentile(&v, 0.99), 99.0);
        assert_eq!(percentile(&v, 0.5), 50.0);
        assert_eq!(percentile(&[7.0], 0.9), 7.0);
        assert_eq!(
            solve_time_stats(vec![3.0, 1.0, 2.0, 4.0]),
            Some((2.5, 4.0, 4.0))
        );
    }
}
