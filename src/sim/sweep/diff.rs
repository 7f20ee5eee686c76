//! `aadc sweep diff`: two campaigns of the same cases, flown under two configurations (or
//! controllers, or rig latencies), compared case by case.
//!
//! A campaign's report says how the swing does against no swing. A change of tuning is judged
//! by what it does to each case: two distributions can have the same median while the change
//! moves half the cases up and half down, and a lower median can come with a case that is now
//! worse than no swing. So the diff pairs the cases (the same scenario, flown by both), counts
//! how many got better and how many worse, asks a sign test whether that split could be
//! chance, and names the cases that moved most, as scenario files ready to fly again.

use std::fmt::Write as _;
use std::path::Path;

use serde::Serialize;

use super::report::{CDF_X_CUT, as_no_swing, staircase};
use super::stats::{Distribution, FIGURES};
use super::{Campaign, Case, Source, SweepFile, differences};
use crate::outdir::OutDir;
use crate::plot::{Dots, Line, Panel, RGBColor, draw_scatter_log_x, draw_xy_figure};
use crate::postflight::summary::median;

/// The default band, as a fraction of the base ratio, within which a case counts as unchanged
/// (a change of rig or solver tolerance moves every figure by a few tenths of a percent).
pub const DEFAULT_TOLERANCE: f64 = 0.02;

/// The figure the cases are ranked by, and judged worse than no swing on.
const RANKED: &str = "max_horizontal_offset_m";

/// One case flown by both campaigns, scored in both.
#[derive(Debug, Clone, Copy)]
pub struct Pair<'a> {
    pub base: &'a Case,
    pub new: &'a Case,
}

impl Pair<'_> {
    /// NEW's ratio over BASE's for `field` (both AADC / no-swing), when both are defined and
    /// BASE's is not zero.
    pub fn change(&self, field: &str) -> Option<f64> {
        let (b, n) = (self.base.ratio(field)?, self.new.ratio(field)?);
        let c = n / b;
        c.is_finite().then_some(c)
    }
}

/// How one figure's ratios moved over the paired cases.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FigureDiff {
    /// The `comparison.json` field.
    pub field: String,
    pub base: Option<Distribution>,
    pub new: Option<Distribution>,
    /// Cases whose ratio fell below BASE's by more than the tolerance.
    pub better: usize,
    /// Within the tolerance of BASE's.
    pub same: usize,
    /// Rose above BASE's by more than the tolerance.
    pub worse: usize,
    /// The median over the cases of NEW's ratio / BASE's.
    pub median_change: Option<f64>,
    /// Two-sided exact sign test over the better and worse cases: the chance of a split at
    /// least this uneven if the change made no difference.
    pub sign_test_p: Option<f64>,
}

/// A case that moved across 1 (as good as no swing) on the ranked figure.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Crossing {
    pub index: usize,
    pub name: String,
    pub base: f64,
    pub new: f64,
}

/// The comparison of two campaigns.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Diff {
    /// Cases scored in both.
    pub paired: usize,
    /// Scored in one campaign only (left out, or counted apart as a lost-yaw case, in the other).
    pub scored_in_one: usize,
    /// What differs between the campaigns, as `aadc sweep --resume` names it.
    pub differences: Vec<String>,
    pub tolerance: f64,
    /// Per figure of [`FIGURES`], in order.
    pub figures: Vec<FigureDiff>,
    /// Max-offset ratio at most 1 in BASE, above 1 in NEW.
    pub newly_worse: Vec<Crossing>,
    /// Above 1 in BASE, at most 1 in NEW.
    pub no_longer_worse: Vec<Crossing>,
}

/// A case is in the statistics of its campaign ([`stats::scored_and_spun`]).
fn scored(c: &Case) -> bool {
    c.comparison.is_some() && !c.lost_yaw_control()
}

/// The two campaigns' cases paired by index, after checking they flew the same scenarios.
fn pair<'a>(
    (base_name, base): (&str, &'a SweepFile),
    (new_name, new): (&str, &'a SweepFile),
) -> anyhow::Result<(Vec<Pair<'a>>, usize)> {
    for (name, file) in [(base_name, base), (new_name, new)] {
        anyhow::ensure!(
            file.shard.is_none(),
            "{name} is one shard of a campaign: `aadc sweep merge` its shards first, then diff the merged sweep.json"
        );
    }
    let same_cases = base.cases.len() == new.cases.len()
        && base
            .cases
            .iter()
            .zip(&new.cases)
            .all(|(b, n)| b.index == n.index && b.scenario == n.scenario);
    if !same_cases {
        let first = base
            .cases
            .iter()
            .zip(&new.cases)
            .find(|(b, n)| b.index != n.index || b.scenario != n.scenario)
            .map_or_else(
                || format!("{} cases there, {} here", base.cases.len(), new.cases.len()),
                |(b, _)| format!("case {} ({}) is another scenario", b.index, b.name),
            );
        let source: Vec<String> = differences((&base.campaign, None), (&new.campaign, None))
            .into_iter()
            .filter(|d| {
                d.starts_with("family")
                    || d.starts_with("seed")
                    || d.starts_with("count")
                    || d.starts_with("scenarios")
            })
            .collect();
        let why = if source.is_empty() {
            String::new()
        } else {
            format!(" ({})", source.join("; "))
        };
        anyhow::bail!(
            "{base_name} and {new_name} did not fly the same cases{why}: {first}. A diff pairs \
             the cases one by one: fly both campaigns with the same --family, --family-set, \
             --seed and --count (or the same --scenarios), changing only --config, --set, \
             --controller or --command-latency-ms"
        );
    }
    let mut one_only = 0;
    let pairs = base
        .cases
        .iter()
        .zip(&new.cases)
        .filter(|(b, n)| {
            one_only += usize::from(scored(b) != scored(n));
            scored(b) && scored(n)
        })
        .map(|(base, new)| Pair { base, new })
        .collect();
    Ok((pairs, one_only))
}

/// The two-sided exact sign test: the chance that `n = better + worse` fair coin flips split
/// at least as unevenly as `better` to `worse`. `None` with no case either way.
pub fn sign_test_p(better: usize, worse: usize) -> Option<f64> {
    let n = better + worse;
    if n == 0 {
        return None;
    }
    let k = better.min(worse);
    // Σ_{i ≤ k} C(n, i) / 2^n, summed in logs so that large campaigns do not underflow.
    let ln_half_n = n as f64 * 0.5f64.ln();
    let mut ln_choose = 0.0; // ln C(n, 0)
    let mut tail = 0.0;
    for i in 0..=k {
        if i > 0 {
            ln_choose += ((n - i + 1) as f64).ln() - (i as f64).ln();
        }
        tail += (ln_choose + ln_half_n).exp();
    }
    Some((2.0 * tail).min(1.0))
}

fn figure_diff(pairs: &[Pair], field: &str, tolerance: f64) -> FigureDiff {
    let (mut better, mut same, mut worse) = (0, 0, 0);
    let mut changes: Vec<f64> = pairs.iter().filter_map(|p| p.change(field)).collect();
    for c in &changes {
        if *c < 1.0 - tolerance {
            better += 1;
        } else if *c > 1.0 + tolerance {
            worse += 1;
        } else {
            same += 1;
        }
    }
    changes.sort_by(f64::total_cmp);
    FigureDiff {
        field: field.to_string(),
        base: Distribution::of(pairs.iter().map(|p| p.base.ratio(field))),
        new: Distribution::of(pairs.iter().map(|p| p.new.ratio(field))),
        better,
        same,
        worse,
        median_change: (!changes.is_empty()).then(|| median(&changes)),
        sign_test_p: sign_test_p(better, worse),
    }
}

/// A [`Diff`] with the pairs it was made from, for the report and the files.
pub struct Compared<'a> {
    pub diff: Diff,
    pairs: Vec<Pair<'a>>,
    /// The pairs with a defined change of the ranked figure, most worsened first (index
    /// order among equals).
    ranked: Vec<(Pair<'a>, f64)>,
}

impl<'a> Compared<'a> {
    /// The `top` largest losses: worse by more than the tolerance, most worsened first.
    fn losses(&self, top: usize) -> impl Iterator<Item = &(Pair<'a>, f64)> {
        let tolerance = self.diff.tolerance;
        self.ranked
            .iter()
            .filter(move |(_, c)| *c > 1.0 + tolerance)
            .take(top)
    }

    /// The `top` largest gains: better by more than the tolerance, most improved first.
    fn gains(&self, top: usize) -> impl Iterator<Item = &(Pair<'a>, f64)> {
        let tolerance = self.diff.tolerance;
        self.ranked
            .iter()
            .rev()
            .filter(move |(_, c)| *c < 1.0 - tolerance)
            .take(top)
    }
}

/// Compares NEW against BASE over their paired cases.
pub fn compare<'a>(
    base: (&str, &'a SweepFile),
    new: (&str, &'a SweepFile),
    tolerance: f64,
) -> anyhow::Result<Compared<'a>> {
    anyhow::ensure!(
        (0.0..1.0).contains(&tolerance),
        "--tolerance {tolerance}: give a fraction in [0, 1), e.g. 0.02 for 2 %"
    );
    let (pairs, scored_in_one) = pair(base, new)?;
    let crossing = |p: &Pair| {
        Some(Crossing {
            index: p.base.index,
            name: p.base.name.clone(),
            base: p.base.ratio(RANKED)?,
            new: p.new.ratio(RANKED)?,
        })
    };
    let crossings: Vec<Crossing> = pairs.iter().filter_map(crossing).collect();
    let diff = Diff {
        paired: pairs.len(),
        scored_in_one,
        differences: differences((&base.1.campaign, None), (&new.1.campaign, None)),
        tolerance,
        figures: FIGURES
            .iter()
            .map(|(field, _)| figure_diff(&pairs, field, tolerance))
            .collect(),
        newly_worse: crossings
            .iter()
            .filter(|c| c.base <= 1.0 && c.new > 1.0)
            .cloned()
            .collect(),
        no_longer_worse: crossings
            .iter()
            .filter(|c| c.base > 1.0 && c.new <= 1.0)
            .cloned()
            .collect(),
    };
    let mut ranked: Vec<(Pair, f64)> = pairs
        .iter()
        .filter_map(|p| Some((*p, p.change(RANKED)?)))
        .collect();
    ranked.sort_by(|(a, x), (b, y)| y.total_cmp(x).then(a.base.index.cmp(&b.base.index)));
    Ok(Compared {
        diff,
        pairs,
        ranked,
    })
}

fn fmt_opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "–".into(), |v| format!("{v:.digits$}"))
}

/// A p-value: two decimals, or two significant digits in exponent form below 0.01.
fn fmt_p(p: f64) -> String {
    if p >= 0.01 {
        format!("{p:.2}")
    } else {
        format!("{p:.1e}")
    }
}

fn fmt_distribution(d: &Option<Distribution>) -> String {
    d.as_ref().map_or_else(
        || "–".into(),
        |d| {
            format!(
                "{:.3} / {:.3} / {:.2} / {}",
                d.median, d.p90, d.worst, d.worse_than_no_swing
            )
        },
    )
}

/// `family `random`, seed 1, 100 cases` and how it was flown.
fn describe(campaign: &Campaign, cases: usize) -> String {
    let source = match &campaign.source {
        Source::Family { family, seed, .. } => {
            format!("family `{}`, seed {seed}, {cases} cases", family.name)
        }
        Source::Files { directory, .. } => format!("scenarios of {directory}, {cases} cases"),
    };
    let controller = campaign
        .controller
        .map_or("each scenario's controller".into(), |c| {
            format!("controller {c}")
        });
    let latency = if campaign.command_latency_ms > 0.0 {
        format!(", commands {} ms late", campaign.command_latency_ms)
    } else {
        String::new()
    };
    format!("{source}; {controller}{latency}")
}

/// `losses/01-random-1-17.toml`.
fn loss_file(rank: usize, case: &Case) -> String {
    format!("losses/{:02}-{}.toml", rank + 1, case.name)
}

/// A case's scenario file with how it moved and the commands that fly it both ways.
fn loss_scenario(pair: &Pair, change: f64, base: &Campaign, new: &Campaign) -> String {
    format!(
        "# aadc sweep diff: case {} ({}), max-offset ratio AADC / no-swing {} in BASE, {} in NEW \
         ({change:.3}x).\n# Fly it as BASE did: {}\n# and as NEW did:    {}\n\n{}",
        pair.base.index,
        pair.base.name,
        fmt_opt(pair.base.ratio(RANKED), 3),
        fmt_opt(pair.new.ratio(RANKED), 3),
        base.sim_command(
            "THIS_FILE",
            "base.toml",
            &format!("base-{}", pair.base.name)
        ),
        new.sim_command("THIS_FILE", "new.toml", &format!("new-{}", pair.base.name)),
        pair.base.scenario
    )
}

/// What `diff.md` needs besides the [`Diff`].
pub struct Sides<'a> {
    pub base: (&'a str, &'a SweepFile),
    pub new: (&'a str, &'a SweepFile),
    /// How many of the largest losses and gains to list.
    pub top: usize,
}

/// `diff.md`.
pub fn render(compared: &Compared, sides: &Sides) -> String {
    let diff = &compared.diff;
    let (base_name, base) = sides.base;
    let (new_name, new) = sides.new;
    let mut out = String::new();
    let _ = writeln!(out, "# Sweep diff: NEW against BASE\n");
    let _ = writeln!(
        out,
        "- BASE: `{base_name}` ({})",
        describe(&base.campaign, base.cases.len())
    );
    let _ = writeln!(
        out,
        "- NEW: `{new_name}` ({})",
        describe(&new.campaign, new.cases.len())
    );
    if diff.differences.is_empty() {
        let _ = writeln!(out, "- What differs: nothing (the same campaign twice).");
    } else {
        let _ = writeln!(out, "- What differs (BASE there, NEW here):");
        for d in &diff.differences {
            let _ = writeln!(out, "  - {d}");
        }
    }
    let _ = writeln!(
        out,
        "- Paired: {} cases scored in both; {} scored in one only (left out or counted apart \
         as a lost-yaw flight in the other), not compared.\n",
        diff.paired, diff.scored_in_one
    );
    let pct = 100.0 * diff.tolerance;
    let _ = writeln!(out, "## Ratios AADC / no-swing over the paired cases\n");
    let _ = writeln!(
        out,
        "A case is better or worse when NEW's ratio is more than {pct:.0} % below or above \
         BASE's. The sign test's p is the chance of a split of better against worse cases at \
         least this uneven if the change made no difference.\n"
    );
    let _ = writeln!(
        out,
        "| figure | BASE median / p90 / worst / worse than no swing | NEW | better / same / worse | median NEW / BASE | sign test p |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|---|");
    for (f, (_, name)) in diff.figures.iter().zip(FIGURES) {
        let _ = writeln!(
            out,
            "| {name} | {} | {} | {} / {} / {} | {} | {} |",
            fmt_distribution(&f.base),
            fmt_distribution(&f.new),
            f.better,
            f.same,
            f.worse,
            fmt_opt(f.median_change, 3),
            f.sign_test_p.map_or("–".into(), fmt_p)
        );
    }
    let list = |cs: &[Crossing]| {
        if cs.is_empty() {
            "none".to_string()
        } else {
            cs.iter()
                .map(|c| format!("{} ({:.3} → {:.3})", c.name, c.base, c.new))
                .collect::<Vec<_>>()
                .join(", ")
        }
    };
    let _ = writeln!(out, "\n## Cases that crossed no swing's max offset\n");
    let _ = writeln!(
        out,
        "- Now worse than no swing: {}",
        list(&diff.newly_worse)
    );
    let _ = writeln!(
        out,
        "- No longer worse than no swing: {}",
        list(&diff.no_longer_worse)
    );
    let row = |out: &mut String, (p, c): &(Pair, f64), file: &str| {
        let _ = writeln!(
            out,
            "| {} | {} | {} | {c:.3} | {file} |",
            p.base.name,
            fmt_opt(p.base.ratio(RANKED), 3),
            fmt_opt(p.new.ratio(RANKED), 3)
        );
    };
    let header = "| case | BASE | NEW | NEW / BASE | scenario |\n|---|---|---|---|---|";
    let _ = writeln!(
        out,
        "\n## Largest losses (max-offset ratio)\n\nEach is written as a scenario file with \
         the commands that fly it as BASE and as NEW did (`base.toml` and `new.toml` here \
         are the two configurations).\n"
    );
    let losses: Vec<_> = compared.losses(sides.top).collect();
    if losses.is_empty() {
        let _ = writeln!(out, "No case is worse by more than {pct:.0} %.");
    } else {
        let _ = writeln!(out, "{header}");
        for (rank, entry) in losses.iter().enumerate() {
            let file = format!("`{}`", loss_file(rank, entry.0.base));
            row(&mut out, entry, &file);
        }
    }
    let _ = writeln!(out, "\n## Largest gains (max-offset ratio)\n");
    let gains: Vec<_> = compared.gains(sides.top).collect();
    if gains.is_empty() {
        let _ = writeln!(out, "No case is better by more than {pct:.0} %.");
    } else {
        let _ = writeln!(out, "{header}");
        for entry in gains {
            row(&mut out, entry, "");
        }
    }
    out
}

/// `change.png`: each paired case's change of the max-offset ratio (NEW / BASE) against its
/// BASE ratio, on a log axis, a dashed line at 1 (no change). Nothing without a defined pair.
fn write_change(path: &Path, pairs: &[Pair]) -> anyhow::Result<()> {
    let points: Vec<(f64, f64)> = pairs
        .iter()
        .filter_map(|p| Some((p.base.ratio(RANKED)?, p.change(RANKED)?)))
        .filter(|(b, _)| *b > 0.0)
        .collect();
    if points.is_empty() {
        return Ok(());
    }
    let (mut x_lo, mut x_hi, mut y_lo, mut y_hi) = (f64::INFINITY, 0.0_f64, 0.9_f64, 1.1_f64);
    for &(x, y) in &points {
        (x_lo, x_hi) = (x_lo.min(x), x_hi.max(x));
        (y_lo, y_hi) = (y_lo.min(y), y_hi.max(y));
    }
    let dots = [Dots {
        label: "a case".into(),
        color: RGBColor(30, 90, 200),
        points,
    }];
    let pad = 0.05 * (y_hi - y_lo);
    draw_scatter_log_x(
        path,
        "Max-offset ratio: NEW / BASE per case, against BASE's",
        (
            "BASE max-offset ratio AADC / no-swing (log axis)",
            "NEW / BASE (above 1: worse)",
        ),
        &dots,
        ((0.8 * x_lo, 1.25 * x_hi), (y_lo - pad, y_hi + pad)),
        ("no change (1)", 1.0),
    )
}

/// `cdf.png`: the paired cases' max-offset and control-torque ratios, BASE's and NEW's
/// cumulative distributions, a dashed line at 1 (as good as no swing).
fn write_cdf(path: &Path, pairs: &[Pair]) -> anyhow::Result<()> {
    let mut lines = Vec::new();
    let mut x_max: f64 = 1.0;
    let series = [
        (RANKED, "max offset", RGBColor(30, 90, 200)),
        (
            "mean_abs_control_torque_nm",
            "control torque",
            RGBColor(140, 70, 170),
        ),
    ];
    for (field, name, color) in series {
        for (side, dashed) in [("BASE", true), ("NEW", false)] {
            let values = pairs
                .iter()
                .filter_map(|p| if dashed { p.base } else { p.new }.ratio(field))
                .collect();
            let line = staircase(Line::new(format!("{name}, {side}"), color, dashed), values);
            x_max = line.points.last().map_or(x_max, |&(w, _)| x_max.max(w));
            lines.push(line);
        }
    }
    lines.push(as_no_swing());
    let x_end = (1.05 * x_max).min(CDF_X_CUT);
    let panel = Panel::new(
        "Ratios AADC / no-swing over the paired cases: BASE dashed, NEW solid",
        "fraction of cases",
        lines,
    );
    draw_xy_figure(path, &panel, "ratio AADC / no-swing", (0.0, x_end))
}

/// Writes `diff.md` (last), `diff.json`, `cdf.png`, `change.png`, `base.toml`, `new.toml`
/// and the largest losses' scenario files under `losses/` into `out`; returns `diff.md`'s text.
pub fn write(out: &Path, compared: &Compared, sides: &Sides) -> anyhow::Result<String> {
    let dir = OutDir::begin(out, "diff.md", &[])?;
    let pairs = &compared.pairs;
    let mut json = serde_json::to_string_pretty(&compared.diff)?;
    json.push('\n');
    dir.write("diff.json", json.as_bytes())?;
    dir.write("base.toml", sides.base.1.campaign.config.as_bytes())?;
    dir.write("new.toml", sides.new.1.campaign.config.as_bytes())?;
    write_cdf(&dir.path().join("cdf.png"), pairs)?;
    write_change(&dir.path().join("change.png"), pairs)?;
    let losses = dir.path().join("losses");
    if losses.exists() {
        std::fs::remove_dir_all(&losses)?;
    }
    for (rank, (p, c)) in compared.losses(sides.top).enumerate() {
        let text = loss_scenario(p, *c, &sides.base.1.campaign, &sides.new.1.campaign);
        dir.write(loss_file(rank, p.base), text.as_bytes())?;
    }
    let text = render(compared, sides);
    dir.finish(text.as_bytes())?;
    Ok(text)
}

#[cfg(test)]
mod tests {
    use super::super::tests::{case_with, file};
    use super::*;

    fn campaign_of(ratios: &[f64]) -> SweepFile {
        let cases = ratios
            .iter()
            .enumerate()
            .map(|(i, r)| {
                let mut c = case_with(i, *r);
                c.scenario = format!("name = \"c{i}\"\n");
                c
            })
            .collect();
        file(None, cases)
    }

    /// Values of the binomial distribution's tails (n, k): P(X <= k) doubled.
    #[test]
    fn the_sign_test_gives_the_binomial_tails() {
        assert_eq!(sign_test_p(0, 0), None);
        // n = 5, none one way: 2 / 32.
        assert!((sign_test_p(5, 0).unwrap() - 0.0625).abs() < 1e-12);
        // n = 10, one one way: 2 · 11 / 1024.
        assert!((sign_test_p(1, 9).unwrap() - 22.0 / 1024.0).abs() < 1e-12);
        // An even split is no evidence at all.
        assert_eq!(sign_test_p(7, 7), Some(1.0));
        // n = 20, 5 one way: 2 · (1 + 20 + 190 + 1140 + 4845 + 15504) / 2^20.
        let tail = 1.0 + 20.0 + 190.0 + 1140.0 + 4845.0 + 15504.0;
        assert!((sign_test_p(15, 5).unwrap() - 2.0 * tail / 1_048_576.0).abs() < 1e-12);
        // A campaign of thousands does not underflow.
        let p = sign_test_p(1100, 900).unwrap();
        assert!(p > 0.0 && p < 1e-5, "{p}");
    }

    #[test]
    fn cases_are_paired_counted_and_the_crossings_named() {
        let base = campaign_of(&[0.5, 0.9, 1.2, 0.6, 0.4]);
        let new = campaign_of(&[0.4, 1.1, 0.8, 0.6, 0.405]);
        let compared = compare(("a", &base), ("b", &new), 0.02).unwrap();
        let d = &compared.diff;
        assert_eq!(d.paired, 5);
        let offset = &d.figures[0];
        assert_eq!(offset.field, RANKED);
        // 0.5 → 0.4 and 1.2 → 0.8 better, 0.9 → 1.1 worse, 0.6 and 0.4 → 0.405 within 2 %.
        assert_eq!((offset.better, offset.same, offset.worse), (2, 2, 1));
        assert_eq!(offset.base.as_ref().unwrap().worse_than_no_swing, 1);
        assert_eq!(offset.new.as_ref().unwrap().worse_than_no_swing, 1);
        let names = |cs: &[Crossing]| cs.iter().map(|c| c.name.clone()).collect::<Vec<_>>();
        assert_eq!(names(&d.newly_worse), ["c1"]);
        assert_eq!(names(&d.no_longer_worse), ["c2"]);
        // The changes 0.8, 1.0, 2/3, 1.0125, 1.222…: median 1.0.
        assert!((offset.median_change.unwrap() - 1.0).abs() < 1e-12);
        let md = render(
            &compared,
            &Sides {
                base: ("a", &base),
                new: ("b", &new),
                top: 5,
            },
        );
        assert!(
            md.contains("Now worse than no swing: c1 (0.900 → 1.100)"),
            "{md}"
        );
        assert!(md.contains("`losses/01-c1.toml`"), "{md}");
        assert!(md.contains("What differs: nothing"), "{md}");
    }

    #[test]
    fn other_scenarios_and_shards_are_refused_with_the_fix() {
        let base = campaign_of(&[0.5, 0.9]);
        let mut other = campaign_of(&[0.5, 0.9]);
        other.cases[1].scenario = "name = \"else\"\n".into();
        let e = compare(("a", &base), ("b", &other), 0.02)
            .err()
            .expect("refused");
        let msg = e.to_string();
        assert!(msg.contains("case 1 (c1) is another scenario"), "{msg}");
        assert!(msg.contains("the same --family"), "{msg}");
        let shorter = campaign_of(&[0.5]);
        let msg = compare(("a", &base), ("b", &shorter), 0.02)
            .err()
            .expect("refused")
            .to_string();
        assert!(msg.contains("2 cases there, 1 here"), "{msg}");
        let shard = file(Some(super::super::Shard { index: 0, count: 2 }), vec![]);
        let msg = compare(("a", &base), ("s", &shard), 0.02)
            .err()
            .expect("refused")
            .to_string();
        assert!(msg.contains("`aadc sweep merge` its shards first"), "{msg}");
    }

    #[test]
    fn a_case_scored_in_one_campaign_only_is_not_compared() {
        let base = campaign_of(&[0.5, 0.9, 0.7]);
        let mut new = campaign_of(&[0.5, 0.9, 0.7]);
        new.cases[2].comparison = None;
        new.cases[2].aadc = None;
        let compared = compare(("a", &base), ("b", &new), 0.02).unwrap();
        let d = &compared.diff;
        assert_eq!((d.paired, d.scored_in_one), (2, 1));
    }

    #[test]
    fn the_losses_are_written_as_scenarios_that_fly_both_ways() {
        let dir = std::env::temp_dir().join(format!("aadc-sweep-diff-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let base = campaign_of(&[0.5, 0.6, 0.7]);
        let new = campaign_of(&[0.8, 0.6, 0.71]);
        let compared = compare(("a", &base), ("b", &new), 0.02).unwrap();
        let sides = Sides {
            base: ("a", &base),
            new: ("b", &new),
            top: 5,
        };
        write(&dir, &compared, &sides).unwrap();
        let loss = std::fs::read_to_string(dir.join("losses/01-c0.toml")).unwrap();
        assert!(loss.contains("--config base.toml"), "{loss}");
        assert!(loss.ends_with("name = \"c0\"\n"), "{loss}");
        assert!(
            !dir.join("losses/02-c2.toml").exists(),
            "within the tolerance"
        );
        for f in [
            "diff.md",
            "diff.json",
            "cdf.png",
            "change.png",
            "base.toml",
            "new.toml",
        ] {
            assert!(dir.join(f).exists(), "{f}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
