//! The summary of a flight log: how long, how much time in each state, every state change,
//! faults and failsafes, refused poses, solver times, torque peaks, and what could not be
//! read. Markdown, for `summary.md` and the terminal alike. Gathered a cycle at a time
//! ([`Stats`]), so a flight of any length is summarised in bounded memory with the numbers a
//! sort of all its rows would give.

use std::fmt::Write as _;

use super::ranks::{OrderStats, nearest_rank};
use crate::core::SupervisorState;
use crate::flightlog::read::LogRow;

/// The value at nearest rank `p` (0..=1) of sorted, non-empty `sorted`.
pub fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[nearest_rank(sorted.len(), p) - 1]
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

/// Cuts a log into spells of one state each, a cycle at a time: a spell lasts until the
/// next one starts (the last until the last row).
fn extend_spells(spells: &mut Vec<Spell>, r: &LogRow) {
    match spells.last_mut() {
        Some(s) if s.state == r.state => s.to_s = r.t_s,
        Some(s) => {
            s.to_s = r.t_s;
            spells.push(Spell {
                state: r.state,
                from_s: r.t_s,
                to_s: r.t_s,
            });
        }
        None => spells.push(Spell {
            state: r.state,
            from_s: r.t_s,
            to_s: r.t_s,
        }),
    }
}

/// The log cut into spells of one state each (see [`Stats::spells`]).
pub fn spells(rows: &[LogRow]) -> Vec<Spell> {
    let mut out = Vec::new();
    rows.iter().for_each(|r| extend_spells(&mut out, r));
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

/// The largest finite value by magnitude and its time; the earliest of equals.
fn keep_peak(best: &mut Option<(f64, f64)>, v: f64, t_s: f64) {
    if !v.is_finite() {
        return;
    }
    match best {
        Some((b, _)) if b.abs() >= v.abs() => {}
        _ => *best = Some((v, t_s)),
    }
}

/// Most state changes listed one by one; the rest are counted.
const LISTED_CHANGES: usize = 25;

/// The percentiles of the solve times the summary shows (with the count and the maximum).
const SOLVE_PERCENTILES: [f64; 3] = [0.5, 0.9, 0.99];

/// What the summary says of a log, gathered a cycle at a time ([`Stats::push`]) in memory
/// that does not grow with the log's length: counts, sums, peaks and the first and last
/// times, the spells of each state (which grow with the state changes, not the cycles), and
/// the cycle intervals and solve times as [`OrderStats`], whose median and percentiles are
/// exact, from this pass alone or from a second one over the same rows ([`Stats::finish`]).
#[derive(Debug, Clone, Default)]
pub struct Stats {
    rows: usize,
    first_t_s: f64,
    last_t_s: f64,
    spells: Vec<Spell>,
    intervals_s: OrderStats,
    /// `(spells, cycles, first t)` of the cycles [`refused`], and whether the last one was.
    refusals: (usize, usize, f64),
    refusing: bool,
    solve_us: OrderStats,
    solve_max_us: f64,
    /// Each solver status with its count, in the order first seen.
    statuses: Vec<(String, usize)>,
    /// Peak `(value, t)` of the estimated lumped and the target torque, per axis.
    peaks: [[Option<(f64, f64)>; 3]; 2],
}

/// A solve time the summary counts: a cycle that solved.
fn solved(r: &LogRow) -> Option<f64> {
    (r.solve_us.is_finite() && r.solve_us > 0.0).then_some(r.solve_us)
}

impl Stats {
    /// Counts one cycle (rows in log order).
    pub fn push(&mut self, r: &LogRow) {
        if self.rows == 0 {
            self.first_t_s = r.t_s;
        } else {
            self.intervals_s.push(r.t_s - self.last_t_s);
        }
        self.rows += 1;
        self.last_t_s = r.t_s;
        extend_spells(&mut self.spells, r);
        let now = refused(r);
        if now {
            if !self.refusing {
                self.refusals.0 += 1;
                if self.refusals.0 == 1 {
                    self.refusals.2 = r.t_s;
                }
            }
            self.refusals.1 += 1;
        }
        self.refusing = now;
        if let Some(us) = solved(r) {
            self.solve_us.push(us);
            self.solve_max_us = self.solve_max_us.max(us);
        }
        if !r.solver_status.is_empty() {
            match self
                .statuses
                .iter_mut()
                .find(|(s, _)| *s == r.solver_status)
            {
                Some(e) => e.1 += 1,
                None => self.statuses.push((r.solver_status.clone(), 1)),
            }
        }
        for (a, (lum, target)) in r.tau_lum_nm.iter().zip(&r.tau_target_nm).enumerate() {
            keep_peak(&mut self.peaks[0][a], *lum, r.t_s);
            keep_peak(&mut self.peaks[1][a], *target, r.t_s);
        }
    }

    /// The spells of each state, in log order.
    pub fn spells(&self) -> &[Spell] {
        &self.spells
    }

    /// `(first, last)` time of the rows, s, if there were any.
    pub fn span_s(&self) -> Option<(f64, f64)> {
        (self.rows > 0).then_some((self.first_t_s, self.last_t_s))
    }

    /// The median interval and the solve-time percentiles: from `second_pass` (which gives
    /// [`Stats::push`]'s rows again, in the same order) only where the first pass does not
    /// know them exactly. Errors are `second_pass`'s, or that it gave other rows.
    pub fn finish(
        self,
        second_pass: impl FnOnce(&mut dyn FnMut(&LogRow)) -> anyhow::Result<()>,
    ) -> anyhow::Result<Finished> {
        let n_dt = self.intervals_s.len();
        let n_solve = self.solve_us.len();
        // The upper median of the intervals, as `sorted[n / 2]`.
        let upper_median: Vec<usize> = (n_dt > 0).then_some(n_dt / 2 + 1).into_iter().collect();
        let mut dt = self.intervals_s.query(&upper_median);
        let ranks: Vec<usize> = if n_solve > 0 {
            SOLVE_PERCENTILES
                .iter()
                .map(|p| nearest_rank(n_solve, *p))
                .collect()
        } else {
            Vec::new()
        };
        let mut solve = self.solve_us.query(&ranks);
        if dt.needs_second_pass() || solve.needs_second_pass() {
            let (mut rows, mut last_t_s) = (0usize, f64::NAN);
            second_pass(&mut |r: &LogRow| {
                if rows > 0 {
                    dt.push(r.t_s - last_t_s);
                }
                rows += 1;
                last_t_s = r.t_s;
                if let Some(us) = solved(r) {
                    solve.push(us);
                }
            })?;
            anyhow::ensure!(
                rows == self.rows,
                "the flight log changed while it was read ({} cycles, then {rows}): plot a copy of it",
                self.rows
            );
        }
        Ok(Finished {
            median_interval_s: dt.values().first().copied(),
            solve_percentiles_us: solve.values(),
            stats: self,
        })
    }
}

/// [`Stats`] with its order statistics found: what [`render`] shows.
#[derive(Debug, Clone)]
pub struct Finished {
    stats: Stats,
    median_interval_s: Option<f64>,
    /// The values of [`SOLVE_PERCENTILES`], µs; empty without solves.
    solve_percentiles_us: Vec<f64>,
}

impl Finished {
    pub fn stats(&self) -> &Stats {
        &self.stats
    }
}

/// What a summary shows besides its [`Finished`] counts.
pub struct Sections<'a> {
    /// Lines the caller adds after the title (what a replay assumed, for instance).
    pub notes: &'a [String],
    /// The swing's effect ([`super::effect`]), Markdown, after the torque peaks.
    pub effect: &'a str,
    /// `(file, caption)` of the PNGs written beside it.
    pub figures: &'a [(&'a str, &'a str)],
}

/// The summary of a log, titled `title`, with the reader's `warnings`.
pub fn render(title: &str, done: &Finished, warnings: &[String], sections: &Sections) -> String {
    let Sections {
        notes,
        effect,
        figures,
    } = *sections;
    let mut out = String::new();
    let stats = &done.stats;
    let _ = writeln!(out, "# {title}\n");
    for n in notes {
        let _ = writeln!(out, "{n}\n");
    }
    let Some((first_t_s, last_t_s)) = stats.span_s() else {
        let _ = writeln!(out, "The log has no readable cycles.");
        write_warnings(&mut out, warnings);
        return out;
    };
    let duration = last_t_s - first_t_s;
    let rate = done
        .median_interval_s
        .filter(|d| *d > 0.0)
        .map_or(String::new(), |d| {
            format!(" (one every {:.2} ms, {:.0} Hz)", d * 1e3, 1.0 / d)
        });
    let _ = writeln!(
        out,
        "**Duration** {} s (t = {} to {} s), {} cycles{rate}.\n",
        fmt_s(duration),
        fmt_s(first_t_s),
        fmt_s(last_t_s),
        stats.rows
    );
    let spells = &stats.spells;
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
        let _ = writeln!(out, "None: {} throughout.", spells[0].state.name());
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
    let (refusals, cycles, first_refused_s) = stats.refusals;
    let _ = writeln!(out, "\n## Refused poses\n");
    if refusals == 0 {
        let _ = writeln!(out, "None.");
    } else {
        let _ = writeln!(
            out,
            "{cycles} cycles in {refusals} spells commanded nothing although the arm's pose was known \
             (the pose check refused the goal); the first at {} s.",
            fmt_s(first_refused_s)
        );
    }
    solver(&mut out, done);
    torques(&mut out, stats);
    out.push_str(effect);
    write_warnings(&mut out, warnings);
    if !figures.is_empty() {
        let _ = writeln!(out, "\n## Figures\n");
        for (file, caption) in figures {
            let _ = writeln!(out, "### {caption}\n\n![{caption}]({file})\n");
        }
    }
    out
}

fn solver(out: &mut String, done: &Finished) {
    let _ = writeln!(out, "\n## Solver\n");
    let [p50, p90, p99] = done.solve_percentiles_us[..] else {
        let _ = writeln!(out, "No solves (the swing never ran).");
        return;
    };
    let stats = &done.stats;
    let _ = writeln!(
        out,
        "| solves | median (µs) | p90 (µs) | p99 (µs) | max (µs) |\n|---|---|---|---|---|\n| {} | {p50:.1} | {p90:.1} | {p99:.1} | {:.1} |",
        stats.solve_us.len(),
        stats.solve_max_us,
    );
    let mut statuses: Vec<(&str, usize)> = stats
        .statuses
        .iter()
        .map(|(s, n)| (s.as_str(), *n))
        .collect();
    statuses.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(b.0)));
    let list: Vec<String> = statuses.iter().map(|(s, n)| format!("{s} {n}")).collect();
    if !list.is_empty() {
        let _ = writeln!(out, "\nSolver status: {}.", list.join(", "));
    }
}

fn torques(out: &mut String, stats: &Stats) {
    let _ = writeln!(
        out,
        "\n## Torque peaks (N·m)\n\n| | roll | pitch | yaw |\n|---|---|---|---|"
    );
    for (label, peaks) in ["estimated lumped", "target (−τ̂ while active)"]
        .into_iter()
        .zip(&stats.peaks)
    {
        let cells: Vec<String> = peaks
            .iter()
            .map(|p| p.map_or("–".into(), |(v, t)| format!("{v:.3} at {t:.1} s")))
            .collect();
        let _ = writeln!(out, "| {label} | {} |", cells.join(" | "));
    }
}

fn write_warnings(out: &mut String, warnings: &[String]) {
    if warnings.is_empty() {
        return;
    }
    let _ = writeln!(out, "\n## Could not be read\n");
    for w in warnings {
        let _ = writeln!(out, "- {w}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::flightlog::read::FlightLogData;

    fn row(t_s: f64, state: SupervisorState) -> LogRow {
        LogRow::quiet(t_s, state)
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

    /// The summary of rows in memory, in two passes.
    fn render_rows(title: &str, data: &FlightLogData, figures: &[(&str, &str)]) -> String {
        let mut stats = Stats::default();
        data.rows.iter().for_each(|r| stats.push(r));
        let done = stats
            .finish(|sink| {
                data.rows.iter().for_each(sink);
                Ok(())
            })
            .unwrap();
        let sections = Sections {
            notes: &[],
            effect: "",
            figures,
        };
        render(title, &done, &data.warnings, &sections)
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
        let text = render_rows("Flight", &flight(), &[("state.png", "States")]);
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
