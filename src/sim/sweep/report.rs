//! What a campaign writes, all from its [`SweepFile`] alone (so a merged campaign writes the
//! same as an unsharded one): `sweep.json`, `report.md`, `cdf.png`, `timescale.png`, the
//! campaign's own `family.toml` (or nothing for a directory) and `config.toml`, and the worst
//! cases as scenario files under `worst/`, each ready for `aadc sim --scenario`.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context as _;

use super::stats::{self, FIGURES, Summary};
use super::timescale;
use super::{Campaign, Case, Source, SweepFile};
use crate::config::Config;
use crate::outdir::OutDir;
use crate::plot::{Dots, Line, Panel, RGBColor, draw_scatter_log_x, draw_xy_figure};

/// The scored cases, worst max-offset ratio first (index order among equals).
fn worst_first(cases: &[Case]) -> Vec<&Case> {
    let mut scored: Vec<&Case> = cases.iter().filter(|c| c.comparison.is_some()).collect();
    let key = |c: &Case| c.ratio("max_horizontal_offset_m").unwrap_or(f64::INFINITY);
    scored.sort_by(|a, b| key(b).total_cmp(&key(a)).then(a.index.cmp(&b.index)));
    scored
}

/// `worst/01-random-1-17.toml`.
fn worst_file(rank: usize, case: &Case) -> String {
    format!("worst/{:02}-{}.toml", rank + 1, case.name)
}

fn fmt_ratio(r: Option<f64>) -> String {
    r.map_or_else(|| "–".into(), |r| format!("{r:.3}"))
}

/// The keys of `config` (TOML) that differ from the built-in default, as `key = value`.
fn changed_keys(config: &str) -> Vec<String> {
    let parse = super::toml_leaves;
    let default = parse(&toml::to_string(&Config::default()).expect("the default serialises"));
    parse(config)
        .into_iter()
        .filter(|(k, v)| default.get(k) != Some(v))
        .map(|(k, v)| format!("{k} = {v}"))
        .collect()
}

/// The command that flies the whole campaign again from the files written next to it.
fn command(campaign: &Campaign) -> String {
    let controller = campaign
        .controller
        .map_or(String::new(), |c| format!(" --controller {c}"))
        + &crate::sim::runner::latency_flag(campaign.command_latency_ms);
    match &campaign.source {
        Source::Family { seed, count, .. } => format!(
            "aadc sweep --family family.toml --seed {seed} --count {count}{controller} --config config.toml --out OUT"
        ),
        Source::Files { directory, .. } => {
            format!("aadc sweep --scenarios {directory}{controller} --config config.toml --out OUT")
        }
    }
}

/// `report.md`.
pub fn render(file: &SweepFile, worst: usize) -> String {
    let campaign = &file.campaign;
    let summary = Summary::of(&file.cases);
    let mut out = String::new();
    let title = match &campaign.source {
        Source::Family { family, seed, .. } => {
            format!("family `{}`, seed {seed}", family.name)
        }
        Source::Files { directory, .. } => format!("the scenarios of `{directory}`"),
    };
    let flown_by = campaign.controller.map_or(String::new(), |c| {
        format!(", flown by the `{c}` controller")
    }) + &if campaign.command_latency_ms > 0.0 {
        format!(", {} ms command latency", campaign.command_latency_ms)
    } else {
        String::new()
    };
    let _ = writeln!(out, "# aadc sweep: {title}{flown_by}\n");
    if let Some(s) = file.shard {
        let _ = writeln!(
            out,
            "**Shard {}/{} only**: merge the shards (`aadc sweep merge`) for the campaign's report.\n",
            s.index, s.count
        );
    }
    let _ = writeln!(
        out,
        "Flown again by `{}` in this directory (each case as `aadc sim --mode compare` flies it).\n",
        command(campaign)
    );
    match &campaign.source {
        Source::Family { family, count, .. } => {
            let _ = writeln!(
                out,
                "{count} scenarios drawn from the family (`family.toml`; `aadc sweep --help` says how each range is used):\n\n```toml\n{}```\n",
                family.to_toml()
            );
        }
        Source::Files { files, .. } => {
            let _ = writeln!(out, "{} scenario files.\n", files.len());
        }
    }
    let changed = changed_keys(&campaign.config);
    if changed.is_empty() {
        let _ = writeln!(out, "Daemon configuration: the built-in default.\n");
    } else {
        let _ = writeln!(
            out,
            "Daemon configuration (`config.toml`): the built-in default but\n"
        );
        for c in &changed {
            let _ = writeln!(out, "- `{c}`");
        }
        out.push('\n');
    }
    let _ = writeln!(
        out,
        "{} cases flown; {} left out (no-swing peak offset below {} m: nothing for the swing to win, e.g. yaw alone); {} counted apart (the no-swing flight lost yaw control, spinning past {} rad/s: no hover to hold, and the swing stands down while the vehicle spins); {} in the statistics. Branch escapes over the AADC runs: {}.\n",
        summary.cases,
        summary.excluded,
        campaign.min_no_swing_offset_m,
        summary.lost_yaw,
        super::LOST_YAW_RATE_RAD_S,
        summary.scored,
        summary.branch_escapes
    );
    if let Some(d) = &summary.lost_yaw_max_offset {
        let _ = writeln!(
            out,
            "In the cases counted apart, the max-offset ratio: median {:.3}, p90 {:.3}, worst {:.3}, {} worse than no swing.\n",
            d.median, d.p90, d.worst, d.worse_than_no_swing
        );
    }
    out.push_str("| ratio AADC / no-swing | median | p90 | worst | worse than no swing |\n");
    out.push_str("|---|---|---|---|---|\n");
    for (field, name) in FIGURES {
        match summary.distribution(field) {
            Some(d) => {
                let _ = writeln!(
                    out,
                    "| {name} (`{field}`) | {:.3} | {:.3} | {:.3} | {} |",
                    d.median, d.p90, d.worst, d.worse_than_no_swing
                );
            }
            None => {
                let _ = writeln!(out, "| {name} (`{field}`) | – | – | – | – |");
            }
        }
    }
    out.push_str("\nTargets:\n\n");
    for j in stats::judge(&summary) {
        let _ = writeln!(
            out,
            "- {}: {} — {}",
            j.target.describe(),
            j.value_text(),
            if j.met { "✅ met" } else { "❌ missed" }
        );
    }
    out.push_str("\n![Cumulative distribution of the ratios AADC / no-swing](cdf.png)\n\n");
    by_timescale(&mut out, &file.cases);
    let ranked = worst_first(&file.cases);
    if file.shard.is_none() && !ranked.is_empty() {
        let _ = writeln!(
            out,
            "## The {} worst cases by max offset ratio\n\nEach file re-runs its case: `{}`.\n",
            worst.min(ranked.len()),
            file.campaign.sim_command("FILE", "config.toml", "DIR")
        );
        out.push_str(
            "| case | max offset | RMS offset | max tilt | control torque | no-swing max offset (m) | escapes | file |\n",
        );
        out.push_str("|---|---|---|---|---|---|---|---|\n");
        for (rank, c) in ranked.iter().take(worst).enumerate() {
            let _ = write!(out, "| {} |", c.name);
            for (field, _) in FIGURES {
                let _ = write!(out, " {} |", fmt_ratio(c.ratio(field)));
            }
            let _ = writeln!(
                out,
                " {:.4} | {} | [{f}]({f}) |",
                c.no_swing.max_horizontal_offset_m,
                c.branch_escapes,
                f = worst_file(rank, c)
            );
        }
    }
    out
}

/// The max-offset ratios by the pace of each scored case's dominant roll/pitch term
/// ([`timescale::rows`]); nothing when no case is scored.
fn by_timescale(out: &mut String, cases: &[Case]) {
    let (scored, _) = stats::scored_and_spun(cases);
    let paced = timescale::paced(&scored);
    let rows = timescale::rows(&paced);
    if rows.is_empty() {
        return;
    }
    out.push_str(
        "## By the disturbance's timescale\n\nThe scored cases grouped by the roll/pitch term of the largest RMS torque in each (without one, the force term of the largest RMS force): a sine's period, a turbulence term's 1 / corner_hz, or a step. The arm answers a torque about 0.45 s late: below a period of about 3 s it cancels little, below 2 s it adds (README, \"Where the swing cannot help\").\n\n",
    );
    out.push_str(
        "| dominant term | cases | max offset: median | p90 | worst | worse than no swing |\n",
    );
    out.push_str("|---|---|---|---|---|---|\n");
    for r in rows {
        let d = &r.max_offset;
        let _ = writeln!(
            out,
            "| {} | {} | {:.3} | {:.3} | {:.3} | {} |",
            r.label, r.cases, d.median, d.p90, d.worst, d.worse_than_no_swing
        );
    }
    out.push('\n');
    if timescale::any_timed(&paced) {
        out.push_str("![Max-offset ratio by the dominant term's timescale](timescale.png)\n\n");
    }
}

/// A worst case's scenario file: the scenario with where it came from and how it scored.
fn worst_scenario(file: &SweepFile, case: &Case) -> String {
    let origin = match (&file.campaign.source, case.seed) {
        (Source::Family { family, seed, .. }, Some(case_seed)) => format!(
            "case {} of family `{}` (campaign seed {seed}, case seed {case_seed})",
            case.index, family.name
        ),
        _ => format!("case {} ({})", case.index, case.name),
    };
    let mut out = format!("# aadc sweep: {origin}.\n# Ratios AADC / no-swing:");
    for (field, name) in FIGURES {
        let _ = write!(out, " {name} {}", fmt_ratio(case.ratio(field)));
        if field != FIGURES[FIGURES.len() - 1].0 {
            out.push(',');
        }
    }
    let _ = writeln!(
        out,
        ".\n# Re-run: {}\n",
        file.campaign
            .sim_command("THIS_FILE", "config.toml", &case.name)
    );
    out.push_str(&case.scenario);
    out
}

/// `line` with the cumulative distribution of `values` as its points: a staircase, a step up
/// of 1/n at each value, from 0 to 1.
pub(super) fn staircase(mut line: Line, mut values: Vec<f64>) -> Line {
    values.sort_by(f64::total_cmp);
    let n = values.len() as f64;
    line.points = values
        .iter()
        .enumerate()
        .flat_map(|(i, &v)| [(v, i as f64 / n), (v, (i + 1) as f64 / n)])
        .collect();
    line
}

/// The dashed vertical line at a ratio of 1 (as good as no swing) of a ratio CDF.
pub(super) fn as_no_swing() -> Line {
    let mut line = Line::new("as no swing (1)", RGBColor(40, 40, 40), true);
    line.points = vec![(1.0, 0.0), (1.0, 1.0)];
    line
}

/// Where `cdf.png`'s ratio axis ends at the latest.
pub(super) const CDF_X_CUT: f64 = 3.0;

/// `cdf.png`: the cumulative distribution of each ratio of [`FIGURES`] over the scored
/// cases, a staircase per figure, and a dashed line at 1 (as good as no swing).
fn write_cdf(path: &Path, cases: &[Case]) -> anyhow::Result<()> {
    const COLORS: [RGBColor; 4] = [
        RGBColor(30, 90, 200),
        RGBColor(205, 70, 40),
        RGBColor(40, 150, 70),
        RGBColor(140, 70, 170),
    ];
    let mut x_max: f64 = 1.0;
    let mut lines: Vec<Line> = FIGURES
        .iter()
        .zip(COLORS)
        .map(|((field, name), color)| {
            let line = Line::new(format!("{name} ratio"), color, false);
            let line = staircase(line, cases.iter().filter_map(|c| c.ratio(field)).collect());
            x_max = line.points.last().map_or(x_max, |&(w, _)| x_max.max(w));
            line
        })
        .collect();
    lines.push(as_no_swing());
    // A few cases whose no-swing figure is tiny reach ratios of ten and more: cut the axis
    // so the bulk stays readable, and say so.
    let cut = x_max > CDF_X_CUT;
    let title = if cut {
        format!(
            "Ratios AADC / no-swing: cumulative distribution over the cases (axis cut at {CDF_X_CUT})"
        )
    } else {
        "Ratios AADC / no-swing: cumulative distribution over the cases".to_string()
    };
    let panel = Panel::new(title, "fraction of cases", lines);
    let x_end = if cut { CDF_X_CUT } else { 1.05 * x_max };
    draw_xy_figure(path, &panel, "ratio AADC / no-swing", (0.0, x_end))
}

/// `timescale.png`: each scored case's max-offset ratio against the timescale of its dominant
/// roll/pitch term ([`timescale::dominant_pace`]), sines and turbulence apart, a dashed line at 1
/// (as good as no swing); steps, which have no timescale, and ratios above [`CDF_X_CUT`] are
/// left out and the title says how many. Nothing is written without a timed case
/// ([`timescale::any_timed`]).
fn write_timescale(path: &Path, cases: &[Case]) -> anyhow::Result<()> {
    use timescale::Pace;
    let (scored, _) = stats::scored_and_spun(cases);
    let paced = timescale::paced(&scored);
    if !timescale::any_timed(&paced) {
        return Ok(());
    }
    let (mut sines, mut gusts, mut left_out) = (Vec::new(), Vec::new(), 0);
    let (mut x_lo, mut x_hi, mut y_hi) = (f64::INFINITY, 0.0_f64, 1.2_f64);
    for (pace, case) in &paced {
        let ratio = case.ratio("max_horizontal_offset_m");
        let (Some(t), Some(r)) = (pace.and_then(Pace::timescale_s), ratio) else {
            left_out += 1;
            continue;
        };
        (x_lo, x_hi) = (x_lo.min(t), x_hi.max(t));
        if r > CDF_X_CUT {
            left_out += 1;
            continue;
        }
        y_hi = y_hi.max(r);
        match pace {
            Some(Pace::Sine(_)) => sines.push((t, r)),
            _ => gusts.push((t, r)),
        }
    }
    let dots = [
        Dots {
            label: "sine: its period".into(),
            color: RGBColor(30, 90, 200),
            points: sines,
        },
        Dots {
            label: "turbulence: 1 / corner".into(),
            color: RGBColor(205, 70, 40),
            points: gusts,
        },
    ];
    let dots: Vec<Dots> = dots.into_iter().filter(|d| !d.points.is_empty()).collect();
    let mut title = "Max-offset ratio by the dominant term's timescale".to_string();
    if left_out > 0 {
        title += &format!(" ({left_out} left out: steps, untimed, > {CDF_X_CUT})");
    }
    draw_scatter_log_x(
        path,
        &title,
        (
            "timescale of the dominant roll/pitch term (s, log axis)",
            "max offset ratio AADC / no-swing",
        ),
        &dots,
        ((0.8 * x_lo, 1.25 * x_hi), (0.0, 1.08 * y_hi)),
        ("as no swing (1)", 1.0),
    )
}

/// Opens `out` for a campaign (see [`crate::outdir`]): an earlier campaign's `sweep.json`
/// and `family.toml` go first, `report.md` is written last. (`worst/` is replaced when the
/// new one is written: its scenarios may be the very campaign being flown.)
pub fn begin(out: &Path) -> anyhow::Result<OutDir> {
    OutDir::begin(out, "report.md", &["sweep.json", "family.toml"])
}

/// Writes everything of `file` into `out` (from [`begin`]), `report.md` last; `worst` worst
/// cases as scenario files.
pub fn write(out: OutDir, file: &SweepFile, worst: usize) -> anyhow::Result<()> {
    out.write("sweep.json", file.to_json().as_bytes())?;
    out.write("config.toml", file.campaign.config.as_bytes())?;
    if let Source::Family { family, .. } = &file.campaign.source {
        out.write("family.toml", family.to_toml().as_bytes())?;
    }
    write_cdf(&out.path().join("cdf.png"), &file.cases)?;
    write_timescale(&out.path().join("timescale.png"), &file.cases)?;
    if file.shard.is_none() {
        let dir = out.path().join("worst");
        if dir.exists() {
            std::fs::remove_dir_all(&dir).with_context(|| format!("clearing {}", dir.display()))?;
        }
        for (rank, case) in worst_first(&file.cases).iter().take(worst).enumerate() {
            out.write(
                worst_file(rank, case),
                worst_scenario(file, case).as_bytes(),
            )?;
        }
    }
    out.finish(render(file, worst).as_bytes())
}

#[cfg(test)]
mod tests {
    use super::super::tests::case_with;
    use super::*;

    /// A case whose scenario is one pitch term `kind` (`sine` of `period_s`, or `step`).
    fn paced_case(index: usize, ratio: f64, kind: &str) -> Case {
        let size = match kind {
            "step" => "amplitude_nm = 0.3".to_string(),
            _ => format!("amplitude_nm = 0.5\nperiod_s = {}", 1.0 + index as f64),
        };
        Case {
            scenario: format!(
                "name = \"c{index}\"\nduration_s = 30.0\nload_kg = 0.0\n[[disturbance]]\naxis = \"pitch\"\nkind = \"{kind}\"\n{size}\nstart_s = 1.0\nend_s = 20.0\n"
            ),
            ..case_with(index, ratio)
        }
    }

    #[test]
    fn the_timescale_figure_comes_with_timed_cases_only() {
        let dir = std::env::temp_dir().join(format!("aadc-sweep-timescale-{}", std::process::id()));
        let timed: Vec<Case> = (0..4)
            .map(|i| paced_case(i, 0.3 * i as f64, "sine"))
            .collect();
        write(
            begin(&dir.join("timed")).unwrap(),
            &super::super::tests::file(None, timed),
            2,
        )
        .unwrap();
        let png = std::fs::read(dir.join("timed/timescale.png")).unwrap();
        assert!(png.starts_with(b"\x89PNG"), "a PNG");
        let report = std::fs::read_to_string(dir.join("timed/report.md")).unwrap();
        assert!(report.contains("## By the disturbance's timescale"));
        assert!(report.contains("](timescale.png)"));
        let steps: Vec<Case> = (0..3).map(|i| paced_case(i, 0.5, "step")).collect();
        write(
            begin(&dir.join("steps")).unwrap(),
            &super::super::tests::file(None, steps),
            2,
        )
        .unwrap();
        assert!(!dir.join("steps/timescale.png").exists());
        let report = std::fs::read_to_string(dir.join("steps/report.md")).unwrap();
        assert!(report.contains("| steps | 3 |"), "{report}");
        assert!(!report.contains("timescale.png"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn changed_keys_are_listed() {
        let mut c = Config::default();
        assert!(changed_keys(&toml::to_string(&c).unwrap()).is_empty());
        c.servos.max_joint_accel_rad_s2 = 10.0;
        assert_eq!(
            changed_keys(&toml::to_string(&c).unwrap()),
            ["servos.max_joint_accel_rad_s2 = 10.0"]
        );
    }

    #[test]
    fn worst_cases_come_first() {
        let cases: Vec<Case> = [0.3, 1.2, 0.5, 1.2]
            .iter()
            .enumerate()
            .map(|(i, &r)| case_with(i, r))
            .collect();
        let order: Vec<usize> = worst_first(&cases).iter().map(|c| c.index).collect();
        assert_eq!(order, [1, 3, 2, 0]);
        assert_eq!(worst_file(0, &cases[1]), "worst/01-c1.toml");
    }

    #[test]
    fn the_repeat_command_keeps_the_controller_and_the_latency() {
        let mut campaign = Campaign::of_family(
            super::super::family::Family::default(),
            3,
            7,
            &Config::default(),
        )
        .unwrap();
        assert!(!command(&campaign).contains("--controller"));
        campaign.controller = Some(sitl::autopilot::Controller::ArduPilot);
        assert_eq!(
            command(&campaign),
            "aadc sweep --family family.toml --seed 3 --count 7 --controller ardupilot --config config.toml --out OUT"
        );
        campaign.command_latency_ms = 2.5;
        assert_eq!(
            command(&campaign),
            "aadc sweep --family family.toml --seed 3 --count 7 --controller ardupilot --command-latency-ms 2.5 --config config.toml --out OUT"
        );
        let file = SweepFile {
            format: super::super::FORMAT.into(),
            campaign: campaign.clone(),
            shard: None,
            cases: vec![],
        };
        let back: SweepFile = serde_json::from_str(&serde_json::to_string(&file).unwrap()).unwrap();
        assert_eq!(back.campaign.command_latency_ms, 2.5);
    }
}
