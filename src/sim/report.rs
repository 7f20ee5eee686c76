//! `report.md`: the scenario, the table of figures of merit, the targets, how much of the
//! disturbance the arm could cancel, and the figures.

use std::fmt::Write as _;

use super::diagnosis;
use super::figures::Figure;
use super::metrics::{COMPARED, Comparison, Metrics};
use super::targets;
use super::trace::TraceRow;

/// One run as the report needs it.
pub struct ReportRun<'a> {
    pub metrics: &'a Metrics,
    pub rows: &'a [TraceRow],
    pub counters: &'a crate::core::Counters,
    pub gripper_failures: &'a [String],
}

/// Everything `report.md` shows.
pub struct ReportInput<'a> {
    /// The command that reproduces the run.
    pub command: String,
    /// A few lines describing the scenario (markdown).
    pub scenario_description: String,
    /// Whether the scenario has force terms, whose moment the disturbance rows leave out.
    pub has_forces: bool,
    /// One run, or no-swing then AADC.
    pub runs: Vec<ReportRun<'a>>,
    pub comparison: Option<&'a Comparison>,
    pub figures: Vec<&'static Figure>,
    /// Wall time of the whole command so far, s.
    pub wall_s: f64,
    /// The daemon's joint limits (lower, upper), rad.
    pub joint_limits: ([f64; 4], [f64; 4]),
}

fn fmt_num(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else if v.abs() >= 100.0 {
        format!("{v:.1}")
    } else if v.abs() >= 1.0 {
        format!("{v:.3}")
    } else {
        format!("{v:.4}")
    }
}

fn fmt_opt(v: Option<f64>) -> String {
    v.map_or_else(|| "–".into(), fmt_num)
}

fn table(out: &mut String, input: &ReportInput<'_>) {
    let modes: Vec<&str> = input.runs.iter().map(|r| r.metrics.mode.as_str()).collect();
    let targets = input.comparison.map(targets::judge).unwrap_or_default();
    let _ = write!(out, "| figure | unit |");
    for m in &modes {
        let _ = write!(out, " {m} |");
    }
    if input.comparison.is_some() {
        out.push_str(" aadc / no-swing | target |");
    }
    out.push('\n');
    out.push_str(&"|---".repeat(2 + modes.len() + if input.comparison.is_some() { 2 } else { 0 }));
    out.push_str("|\n");
    for (i, (name, unit)) in COMPARED.iter().enumerate() {
        let _ = write!(out, "| `{name}` | {unit} |");
        for r in &input.runs {
            let _ = write!(out, " {} |", fmt_num(r.metrics.compared()[i]));
        }
        if let Some(c) = input.comparison {
            let ratio = c.ratios[i];
            let target = targets
                .iter()
                .find(|(t, _, _)| t.field == *name)
                .map_or_else(String::new, |(t, _, met)| {
                    format!(
                        "{} {}",
                        t.describe(),
                        if *met { "✅ met" } else { "❌ missed" }
                    )
                });
            let _ = write!(out, " {} | {target} |", fmt_opt(ratio));
        }
        out.push('\n');
    }
    if let Some(aadc) = input.runs.iter().find(|r| r.metrics.mode == "aadc") {
        let m = aadc.metrics;
        let _ = writeln!(
            out,
            "\nSolver time per solve (aadc run, wall clock on this machine): median {} µs, p99 {} µs, max {} µs.",
            fmt_opt(m.solver_median_us),
            fmt_opt(m.solver_p99_us),
            fmt_opt(m.solver_max_us)
        );
    }
}

/// The rows of the measured part of a run.
fn measured<'a>(run: &ReportRun<'a>) -> Vec<&'a TraceRow> {
    let d = run.metrics.duration_s;
    run.rows
        .iter()
        .filter(|r| r.t_s >= 0.0 && r.t_s <= d)
        .collect()
}

/// Time-RMS of a roll/pitch vector over the measured rows (uniform weights per sample).
fn rms_roll_pitch(rows: &[&TraceRow], f: impl Fn(&TraceRow) -> [f64; 2]) -> f64 {
    let n = rows.len().max(1) as f64;
    (rows
        .iter()
        .map(|r| f(r).iter().map(|v| v * v).sum::<f64>())
        .sum::<f64>()
        / n)
        .sqrt()
}

fn peak_roll_pitch(rows: &[&TraceRow], f: impl Fn(&TraceRow) -> [f64; 2]) -> f64 {
    rows.iter()
        .map(|r| f(r)[0].hypot(f(r)[1]))
        .fold(0.0, f64::max)
}

/// How much of the true disturbance the commanded swing cancelled: the numbers that show
/// whether a missed target is the arm's authority or the controller.
fn authority(out: &mut String, run: &ReportRun<'_>, has_forces: bool) {
    let rows = measured(run);
    if rows.is_empty() {
        return;
    }
    let dist = |r: &TraceRow| [r.disturbance_nm[0], r.disturbance_nm[1]];
    let swing = |r: &TraceRow| [r.swing_torque_nm[0], r.swing_torque_nm[1]];
    let residual = |r: &TraceRow| {
        [
            r.disturbance_nm[0] + r.swing_torque_nm[0],
            r.disturbance_nm[1] + r.swing_torque_nm[1],
        ]
    };
    let est_error = |r: &TraceRow| {
        [
            r.lumped_estimate_nm[0] - r.disturbance_nm[0],
            r.lumped_estimate_nm[1] - r.disturbance_nm[1],
        ]
    };
    let dist_rms = rms_roll_pitch(&rows, dist);
    let _ = writeln!(
        out,
        "\n## Disturbance against the arm (aadc run, roll/pitch, N·m)\n"
    );
    if has_forces {
        let _ = writeln!(
            out,
            "The scenario's forces are not in the disturbance rows: their moment depends on \
             where the vehicle's centre of mass is, which the arm moves; the observer's \
             estimate includes it.\n"
        );
    }
    let _ = writeln!(out, "| | peak | RMS |\n|---|---|---|");
    for (label, f) in [
        (
            "true disturbance (scenario)",
            &dist as &dyn Fn(&TraceRow) -> [f64; 2],
        ),
        ("torque of the commanded pose", &swing),
        ("residual: disturbance + commanded pose", &residual),
        ("observer error: estimate − disturbance", &est_error),
    ] {
        let _ = writeln!(
            out,
            "| {label} | {} | {} |",
            fmt_num(peak_roll_pitch(&rows, f)),
            fmt_num(rms_roll_pitch(&rows, f))
        );
    }
    let bins: Vec<String> = (0..(run.metrics.duration_s / 5.0).ceil() as usize)
        .map(|k| {
            let (a, b) = (5.0 * k as f64, 5.0 * (k + 1) as f64);
            let part: Vec<&TraceRow> = rows
                .iter()
                .copied()
                .filter(|r| r.t_s >= a && r.t_s < b)
                .collect();
            format!(
                "| {a:.0}-{b:.0} s | {} | {} |",
                fmt_num(rms_roll_pitch(&part, dist)),
                fmt_num(rms_roll_pitch(&part, residual))
            )
        })
        .collect();
    let _ = writeln!(
        out,
        "\n| window | disturbance RMS | residual RMS |\n|---|---|---|\n{}",
        bins.join("\n")
    );
    let c = run.counters;
    let _ = writeln!(
        out,
        "\nThe daemon counted {} branch escapes, {} refused poses, {} solver failures, {} servo misses.",
        c.branch_escapes, c.refused_poses, c.solver_failures, c.servo_misses
    );
    if let Some(first) = run.gripper_failures.first() {
        let _ = writeln!(
            out,
            "\nThe gripper servo did not acknowledge {} writes (the first at {first}).",
            run.gripper_failures.len()
        );
    }
    if dist_rms > 0.0 {
        let _ = writeln!(
            out,
            "\nThe swing cancelled {:.0} % of the disturbance's RMS (residual / disturbance = {:.3}).",
            100.0 * (1.0 - rms_roll_pitch(&rows, residual) / dist_rms),
            rms_roll_pitch(&rows, residual) / dist_rms
        );
    }
}

/// How much of each run's control torque is fast, and how long the swing's joints sat on a
/// bound: the two ways the swing here falls short of cancelling.
fn effort(out: &mut String, input: &ReportInput<'_>) {
    let _ = writeln!(out, "\n## Where the control torque goes\n");
    let _ = writeln!(
        out,
        "| run | mean \\|τ\\| (N·m) | RMS of its part faster than 0.5 s (N·m) |\n|---|---|---|"
    );
    for r in &input.runs {
        let rows = measured(r);
        let _ = writeln!(
            out,
            "| {} | {} | {} |",
            r.metrics.mode,
            fmt_num(r.metrics.mean_abs_control_torque_nm),
            fmt_num(diagnosis::fast_control_torque_rms(&rows))
        );
    }
    if let Some(a) = input.runs.iter().find(|r| r.metrics.mode == "aadc") {
        let rows = measured(a);
        let (lo, hi) = &input.joint_limits;
        let t = diagnosis::time_at_bound(&rows, lo, hi, 0.01);
        let _ = writeln!(
            out,
            "\nThe fast part is the vehicle answering the arm's own motion (its reaction torque is not in \
             the daemon's hover model, so the observer sees it as disturbance). Seconds with a joint \
             within 0.01 rad of its bound (aadc run): joint 1 {:.1}, joint 2 {:.1}, joint 3 {:.1}, joint 4 {:.1}.",
            t[0], t[1], t[2], t[3]
        );
    }
}

/// The whole of `report.md`. `figure_prefix` is where the PNGs are relative to the report.
pub fn render(input: &ReportInput<'_>) -> String {
    let mut out = String::new();
    let name = input
        .runs
        .first()
        .map_or("", |r| r.metrics.scenario.as_str());
    let _ = writeln!(out, "# `aadc sim`: scenario `{name}`\n");
    let _ = writeln!(out, "{}\n", input.scenario_description.trim_end());
    let _ = writeln!(
        out,
        "All figures are over the measured part (scenario time 0 to {} s), after the settling pre-roll. \
         Reproduce with `{}` (took {:.2} s wall time).\n",
        input.runs.first().map_or(0.0, |r| r.metrics.duration_s),
        input.command,
        input.wall_s
    );
    let _ = writeln!(out, "## Results\n");
    table(&mut out, input);
    if let Some(c) = input.comparison {
        let judged = targets::judge(c);
        if !judged.is_empty() {
            let each: Vec<String> = judged
                .iter()
                .map(|(target, ratio, met)| {
                    format!(
                        "{} {} ({}, {})",
                        target.field,
                        target.describe(),
                        ratio.map_or("undefined".to_string(), |r| format!("{r:.3}")),
                        if *met { "met" } else { "missed" }
                    )
                })
                .collect();
            let _ = writeln!(
                out,
                "\nTargets, as ratios AADC / no swing: {}; {}.",
                each.join(", "),
                if judged.iter().all(|j| j.2) {
                    "all met"
                } else {
                    "not all met"
                }
            );
        }
    }
    if let Some(aadc) = input.runs.iter().find(|r| r.metrics.mode == "aadc") {
        authority(&mut out, aadc, input.has_forces);
    }
    effort(&mut out, input);
    if !input.figures.is_empty() {
        let _ = writeln!(out, "\n## Figures\n");
        for f in &input.figures {
            let _ = writeln!(out, "### {}\n\n![{}]({})\n", f.caption, f.caption, f.file);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::super::Mode;
    use super::super::metrics::RotorDrag;
    use super::super::trace::tests::still_row;
    use super::*;

    fn run_with(offset: f64, mode: Mode) -> (Metrics, Vec<TraceRow>) {
        let rows: Vec<TraceRow> = (0..=10)
            .map(|k| {
                let mut r = still_row(0.1 * f64::from(k));
                r.position_m = [offset, 0.0, -1.0];
                r.motor_rad_s = [500.0; sitl::rotors::MAX_ROTORS];
                r.control_torque_nm = [0.0, offset];
                r.disturbance_nm = [0.0, 1.0, 0.0];
                r.swing_torque_nm = [0.0, if mode == Mode::Aadc { -0.75 } else { 0.0 }, 0.0];
                r
            })
            .collect();
        let m = Metrics::from_trace(
            "sim2",
            mode,
            1.0,
            &rows,
            &[(0.5, 40.0)],
            RotorDrag::default(),
        )
        .unwrap();
        (m, rows)
    }

    #[test]
    fn table_shows_ratios_targets_and_the_residual() {
        let (ns, ns_rows) = run_with(0.4, Mode::NoSwing);
        let (a, a_rows) = run_with(0.1, Mode::Aadc);
        let c = Comparison::new(&ns, &a);
        let text = render(&ReportInput {
            command: "aadc sim --scenario sim2 --mode compare --out x".into(),
            scenario_description: "test".into(),
            has_forces: false,
            runs: vec![
                ReportRun {
                    metrics: &ns,
                    rows: &ns_rows,
                    counters: &Default::default(),
                    gripper_failures: &[],
                },
                ReportRun {
                    metrics: &a,
                    rows: &a_rows,
                    counters: &Default::default(),
                    gripper_failures: &[],
                },
            ],
            comparison: Some(&c),
            figures: vec![],
            wall_s: 0.5,
            joint_limits: ([-3.0; 4], [3.0; 4]),
        });
        assert!(
            text.contains(
                "| `max_horizontal_offset_m` | m | 0.4000 | 0.1000 | 0.2500 | ≤ 0.5 ✅ met |"
            ),
            "{text}"
        );
        // Equal rotor speeds: energy ratio 1, which misses "< 1".
        assert!(text.contains("| `rotor_energy_j` | J |"));
        assert!(text.contains("< 1 ❌ missed"), "{text}");
        assert!(
            text.contains("rotor_energy_j < 1 (1.000, missed); not all met"),
            "{text}"
        );
        // The swing cancels 0.75 of a 1 N·m disturbance.
        assert!(text.contains("cancelled 75 %"), "{text}");
        assert!(text.contains("| 0-5 s | 1.000 | 0.2500 |"), "{text}");
        assert!(text.contains("median 40.000 µs"), "{text}");
    }
}
