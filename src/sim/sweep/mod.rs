//! `aadc sweep`: a Monte-Carlo campaign of `aadc sim` compare runs over many scenarios.
//!
//! A campaign is its scenarios (drawn from a [`family::Family`] with a seed, or a directory of
//! scenario files) and the daemon's configuration. Each case is flown exactly as
//! `aadc sim --mode compare` flies it ([`runner::run`] in both modes, scored by
//! [`output::score`]), the cases spread over the cores. `sweep.json` holds everything the
//! report is made from and nothing that depends on the machine (no wall-clock solve times), so
//! a campaign cut into deterministic shards ([`Shard`]) on many machines and merged
//! ([`merge`]) gives the same `sweep.json` and `report.md` as one run.

pub mod diff;
pub mod family;
pub mod journal;
pub mod report;
pub mod settings;
pub mod stats;
pub mod timescale;

use std::path::Path;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use anyhow::Context as _;
use serde::{Deserialize, Serialize};
use sitl::autopilot::Controller;
use sitl::scenario::Scenario;

use super::Mode;
use super::metrics::{Comparison, Metrics};
use super::output::{self, ScenarioSummary};
use super::runner::{self, Setup};
use crate::config::Config;
use family::Family;

/// The format tag of `sweep.json`.
pub const FORMAT: &str = "aadc-sweep 1";

/// Where a campaign's scenarios come from. One per campaign, so the family's size does not
/// matter.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    /// Cases `0..count` of `family` with campaign seed `seed`.
    Family {
        family: Family,
        seed: u64,
        count: usize,
    },
    /// The scenario files of a directory, in file-name order.
    Files {
        directory: String,
        files: Vec<String>,
    },
}

impl Source {
    /// How many cases the whole campaign has.
    pub fn len(&self) -> usize {
        match self {
            Source::Family { count, .. } => *count,
            Source::Files { files, .. } => files.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The scenario of case `index`; a family's model errors are drawn around `config`.
    pub fn scenario(&self, index: usize, config: &Config) -> anyhow::Result<Scenario> {
        match self {
            Source::Family { family, seed, .. } => Ok(family.draw_with_model(*seed, index, config)),
            Source::Files { directory, files } => {
                let path = Path::new(directory).join(&files[index]);
                Scenario::from_file(&path).with_context(|| format!("loading {}", path.display()))
            }
        }
    }

    /// The seed case `index` was drawn from, for a family.
    pub fn case_seed(&self, index: usize) -> Option<u64> {
        match self {
            Source::Family { seed, .. } => Some(family::case_seed(*seed, index)),
            Source::Files { .. } => None,
        }
    }

    /// A directory's scenario files (`*.toml`), checked to load.
    pub fn directory(dir: &Path) -> anyhow::Result<Source> {
        let mut files = Vec::new();
        for entry in std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))? {
            let path = entry?.path();
            if path.extension().is_some_and(|e| e == "toml") {
                Scenario::from_file(&path)
                    .with_context(|| format!("loading {}", path.display()))?;
                let name = path.file_name().expect("a file has a name");
                files.push(name.to_string_lossy().into_owned());
            }
        }
        files.sort();
        anyhow::ensure!(
            !files.is_empty(),
            "{} holds no scenario files (*.toml)",
            dir.display()
        );
        Ok(Source::Files {
            directory: dir.display().to_string(),
            files,
        })
    }
}

/// Slice `index` of `count` (0-based): the cases whose index is `index` modulo `count`.
///
/// Read back from a `sweep.json`, a shard is checked as `--shard` is (`0 <= index < count`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "ShardFile")]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

/// A shard as written, before its check.
#[derive(Deserialize)]
struct ShardFile {
    index: usize,
    count: usize,
}

impl TryFrom<ShardFile> for Shard {
    type Error = String;

    fn try_from(f: ShardFile) -> Result<Self, String> {
        Shard::new(f.index, f.count).ok_or_else(|| {
            format!(
                "shard {}/{}: expected index/count with 0 <= index < count",
                f.index, f.count
            )
        })
    }
}

impl Shard {
    /// The whole campaign as one shard.
    pub const WHOLE: Shard = Shard { index: 0, count: 1 };

    /// Shard `index` of `count`, if `index < count`.
    pub fn new(index: usize, count: usize) -> Option<Shard> {
        (index < count).then_some(Shard { index, count })
    }

    /// `K/N` with `0 <= K < N`.
    pub fn parse(text: &str) -> anyhow::Result<Shard> {
        let parsed = text
            .split_once('/')
            .and_then(|(k, n)| Shard::new(k.trim().parse().ok()?, n.trim().parse().ok()?));
        match parsed {
            Some(shard) => Ok(shard),
            None => anyhow::bail!(
                "--shard `{text}`: expected K/N with 0 <= K < N, e.g. 0/4 (Slurm: $SLURM_ARRAY_TASK_ID/N)"
            ),
        }
    }

    pub fn holds(&self, case: usize) -> bool {
        case % self.count == self.index
    }

    /// The `k`-th case (0-based) this shard holds of a campaign of `len` cases, computed
    /// rather than listed: a campaign's size is bounded by time, not by memory.
    pub fn nth_case(&self, k: usize, len: usize) -> Option<usize> {
        k.checked_mul(self.count)?
            .checked_add(self.index)
            .filter(|&i| i < len)
    }

    /// How many of a campaign's `len` cases this shard holds.
    pub fn cases_of(&self, len: usize) -> usize {
        len.checked_sub(self.index)
            .map_or(0, |after| after.div_ceil(self.count))
    }
}

/// What the campaign shares: its scenarios and the daemon's configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Campaign {
    pub source: Source,
    /// The daemon's configuration as TOML (as `aadc config` would print it, without comments).
    pub config: String,
    /// Cases whose no-swing peak offset is below this are left out of the statistics.
    pub min_no_swing_offset_m: f64,
    /// The SITL autopilot cascade every case is flown with, over the scenarios' own.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub controller: Option<Controller>,
    /// The rig's command latency every case is flown with, ms (`runner::Setup`).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub command_latency_ms: f64,
}

fn is_zero(ms: &f64) -> bool {
    *ms == 0.0
}

/// The leaves of a TOML document as `dotted.key = value`, for naming the keys in which two
/// documents differ (unparsable text has none).
pub(crate) fn toml_leaves(text: &str) -> std::collections::BTreeMap<String, String> {
    fn flatten(
        prefix: &str,
        table: &toml::Table,
        out: &mut std::collections::BTreeMap<String, String>,
    ) {
        for (k, v) in table {
            let key = if prefix.is_empty() {
                k.clone()
            } else {
                format!("{prefix}.{k}")
            };
            match v {
                toml::Value::Table(t) => flatten(&key, t, out),
                other => {
                    out.insert(key, other.to_string());
                }
            }
        }
    }
    let mut out = std::collections::BTreeMap::new();
    if let Ok(t) = toml::from_str::<toml::Table>(text) {
        flatten("", &t, &mut out);
    }
    out
}

/// `key: A there, B here` for each key whose value differs between the two documents.
fn differing_leaves(there: &str, here: &str) -> Vec<String> {
    let (a, b) = (toml_leaves(there), toml_leaves(here));
    let keys: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
    let none = "(none)".to_string();
    keys.into_iter()
        .filter(|k| a.get(*k) != b.get(*k))
        .map(|k| {
            format!(
                "{k} = {} there, {} here",
                a.get(k).unwrap_or(&none),
                b.get(k).unwrap_or(&none)
            )
        })
        .collect()
}

impl Campaign {
    /// The campaign of `source` under the daemon's `config`.
    pub fn new(
        source: Source,
        config: &Config,
        min_no_swing_offset_m: f64,
    ) -> anyhow::Result<Self> {
        Ok(Self {
            source,
            config: toml::to_string(config)?,
            min_no_swing_offset_m,
            controller: None,
            command_latency_ms: 0.0,
        })
    }

    /// The `aadc sim` command that flies a case of this campaign as the campaign flew it:
    /// its `scenario` file with the configuration file `config`, into `out`. The controller
    /// is in the case's scenario file too; the command latency is only here.
    pub fn sim_command(&self, scenario: &str, config: &str, out: &str) -> String {
        let controller = self
            .controller
            .map_or(String::new(), |c| format!(" --controller {c}"));
        format!(
            "aadc sim --scenario {scenario} --mode compare --config {config}{controller}{} --out {out}",
            crate::sim::runner::latency_flag(self.command_latency_ms)
        )
    }

    /// The scenario case `index` flies: the source's, with the campaign's controller over
    /// its own.
    pub fn scenario(&self, index: usize, config: &Config) -> anyhow::Result<Scenario> {
        let mut scenario = self.source.scenario(index, config)?;
        if let Some(c) = self.controller {
            scenario.controller = c;
        }
        Ok(scenario)
    }

    /// `count` cases drawn from `family` with the campaign seed `seed`, scored above the
    /// family's own no-swing floor.
    pub fn of_family(
        family: Family,
        seed: u64,
        count: usize,
        config: &Config,
    ) -> anyhow::Result<Self> {
        let floor = family.min_no_swing_offset_m;
        Self::new(
            Source::Family {
                family,
                seed,
                count,
            },
            config,
            floor,
        )
    }
}

/// What tells two campaigns (or two slices of them) apart: one line per difference, "what: its
/// value there (`self`), its value here (`here`)"; empty for the same campaign.
pub fn differences(
    (there, there_shard): (&Campaign, Option<Shard>),
    (here, here_shard): (&Campaign, Option<Shard>),
) -> Vec<String> {
    let mut out = Vec::new();
    match (&there.source, &here.source) {
        (
            Source::Family {
                family: fa,
                seed: sa,
                count: ca,
            },
            Source::Family {
                family: fb,
                seed: sb,
                count: cb,
            },
        ) => {
            if fa != fb {
                let keys = differing_leaves(&fa.to_toml(), &fb.to_toml());
                out.push(format!("family: {}", keys.join(", ")));
            }
            if sa != sb {
                out.push(format!("seed: {sa} there, {sb} here"));
            }
            if ca != cb {
                out.push(format!("count: {ca} there, {cb} here"));
            }
        }
        (
            Source::Files {
                directory: da,
                files: xa,
            },
            Source::Files {
                directory: db,
                files: xb,
            },
        ) => {
            if da != db {
                out.push(format!("scenarios: directory {da} there, {db} here"));
            }
            if xa != xb {
                out.push(format!(
                    "scenarios: files {} there, {} here",
                    xa.join(" "),
                    xb.join(" ")
                ));
            }
        }
        (a, b) => {
            let what = |s: &Source| match s {
                Source::Family { family, .. } => format!("the family `{}`", family.name),
                Source::Files { directory, .. } => format!("the directory {directory}"),
            };
            out.push(format!("scenarios: {} there, {} here", what(a), what(b)));
        }
    }
    if there.config != here.config {
        let keys = differing_leaves(&there.config, &here.config);
        out.push(format!("configuration: {}", keys.join(", ")));
    }
    if there.min_no_swing_offset_m != here.min_no_swing_offset_m {
        out.push(format!(
            "no-swing offset floor: {} m there, {} m here",
            there.min_no_swing_offset_m, here.min_no_swing_offset_m
        ));
    }
    if there.controller != here.controller {
        let name = |c: Option<Controller>| c.map_or("each scenario's".into(), |c| c.to_string());
        out.push(format!(
            "controller: {} there, {} here",
            name(there.controller),
            name(here.controller)
        ));
    }
    if there.command_latency_ms != here.command_latency_ms {
        out.push(format!(
            "command latency: {} ms there, {} ms here",
            there.command_latency_ms, here.command_latency_ms
        ));
    }
    if there_shard != here_shard {
        let name =
            |s: Option<Shard>| s.map_or("none".into(), |s| format!("{}/{}", s.index, s.count));
        out.push(format!(
            "shard: {} there, {} here",
            name(there_shard),
            name(here_shard)
        ));
    }
    out
}

/// One flown case.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Case {
    pub index: usize,
    pub name: String,
    /// The seed a family case was drawn from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// The scenario, in the scenario file format.
    pub scenario: String,
    pub no_swing: Metrics,
    /// `None` for an excluded case: nothing to compare with, so not flown.
    pub aadc: Option<Metrics>,
    pub comparison: Option<Comparison>,
    /// Branch escapes and solver failures in the AADC run.
    pub branch_escapes: u64,
    pub solver_failures: u64,
}

/// A no-swing flight whose yaw rate passed this lost its heading (rad/s): holding it, the
/// vehicle turns at a fraction of a rad/s at most, while a yaw torque beyond the airframe's
/// authority (the rotors' drag torque: about 0.4 N·m on the paper hexarotor) spins it at
/// 5-40 rad/s. Measured on `random` seed 1: no-swing peaks up to 1.6 rad/s, then nothing
/// until 5.4 rad/s.
pub const LOST_YAW_RATE_RAD_S: f64 = 3.0;

impl Case {
    /// The simulation runs flying it took: the no-swing run, and the AADC run unless the
    /// case was excluded.
    pub fn sim_runs(&self) -> usize {
        1 + usize::from(self.aadc.is_some())
    }

    /// The no-swing flight lost yaw control (it spun past [`LOST_YAW_RATE_RAD_S`]): no hover to
    /// hold, and the swing stands down by design while the vehicle spins
    /// (`daemon.max_swing_yaw_rate_rad_s`), so the case compares two spinning flights and is
    /// counted apart. Judged on the no-swing flight alone: a swing that makes a vehicle spin
    /// that holds its heading without it stays in the statistics.
    pub fn lost_yaw_control(&self) -> bool {
        self.no_swing.max_yaw_rate_rad_s > LOST_YAW_RATE_RAD_S
    }

    /// The ratio AADC / no-swing of the figure named `field`.
    pub fn ratio(&self, field: &str) -> Option<f64> {
        self.comparison.as_ref().and_then(|c| c.ratio(field))
    }
}

/// `sweep.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepFile {
    pub format: String,
    pub campaign: Campaign,
    /// The slice this file holds; `None` for the whole campaign.
    pub shard: Option<Shard>,
    /// In case order.
    pub cases: Vec<Case>,
}

impl SweepFile {
    pub fn load(path: &Path) -> anyhow::Result<SweepFile> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let file: SweepFile = serde_json::from_str(&text)
            .with_context(|| format!("{} is not a sweep.json", path.display()))?;
        anyhow::ensure!(
            file.format == FORMAT,
            "{}: format `{}`, expected `{FORMAT}`",
            path.display(),
            file.format
        );
        Ok(file)
    }

    /// The file as written: the record, then the statistics (ignored when read back).
    pub fn to_json(&self) -> String {
        #[derive(Serialize)]
        struct Written<'a> {
            #[serde(flatten)]
            file: &'a SweepFile,
            summary: stats::Summary,
        }
        let mut text = serde_json::to_string_pretty(&Written {
            file: self,
            summary: stats::Summary::of(&self.cases),
        })
        .expect("a sweep file serialises");
        text.push('\n');
        text
    }
}

/// Combines shards' files into the whole campaign's: the same campaign in every one, each
/// shard of one split exactly once, every case present.
pub fn merge(files: Vec<(String, SweepFile)>) -> anyhow::Result<SweepFile> {
    let Some((first_name, first)) = files.first() else {
        anyhow::bail!("nothing to merge: give the shards' sweep.json files");
    };
    let campaign = first.campaign.clone();
    let count = first.shard.map_or(1, |s| s.count);
    let mut seen = std::collections::BTreeMap::<usize, &str>::new();
    for (name, f) in &files {
        let shard = f.shard.unwrap_or(Shard::WHOLE);
        let differ = differences((&f.campaign, None), (&campaign, None));
        anyhow::ensure!(
            differ.is_empty(),
            "{name} is another campaign than {first_name}: {}",
            differ.join("; ")
        );
        anyhow::ensure!(
            shard.count == count,
            "{name} is shard {}/{}, {first_name} is of {count} shards",
            shard.index,
            shard.count
        );
        if let Some(other) = seen.insert(shard.index, name) {
            anyhow::bail!("{name} and {other} are both shard {}/{count}", shard.index);
        }
    }
    if let Some(k) = (0..count).find(|k| !seen.contains_key(k)) {
        anyhow::bail!("shard {k}/{count} is missing");
    }
    let mut cases: Vec<Case> = files.into_iter().flat_map(|(_, f)| f.cases).collect();
    cases.sort_by_key(|c| c.index);
    let expected = campaign.source.len();
    let complete = cases.len() == expected && cases.iter().enumerate().all(|(i, c)| c.index == i);
    anyhow::ensure!(
        complete,
        "the shards hold {} cases, the campaign has {expected} (0..{expected} once each)",
        cases.len()
    );
    Ok(SweepFile {
        format: FORMAT.into(),
        campaign,
        shard: None,
        cases,
    })
}

/// How a campaign is flown.
pub struct Flight<'a> {
    pub campaign: &'a Campaign,
    pub config: &'a Config,
    pub shard: Option<Shard>,
    /// Worker threads.
    pub jobs: usize,
    /// Where to write each case's full `aadc sim` output (figures, traces), if asked.
    pub case_dir: Option<&'a Path>,
    /// Cases flown before (`--resume`), not flown again.
    pub finished: Vec<Case>,
    /// Where each case is recorded as it finishes, if anywhere.
    pub journal: Option<&'a journal::Journal>,
}

impl<'a> Flight<'a> {
    /// Every case of `campaign`, one worker per core, nothing written.
    pub fn on_all_cores(campaign: &'a Campaign, config: &'a Config) -> Self {
        Self {
            campaign,
            config,
            shard: None,
            jobs: std::thread::available_parallelism().map_or(1, |n| n.get()),
            case_dir: None,
            finished: Vec::new(),
            journal: None,
        }
    }
}

/// Flies the campaign's cases (those of the shard) but the finished ones, recording each in
/// the journal and calling `done` after it; the cases, the finished ones among them, come back
/// in index order. The first failure stops the campaign and names its case.
pub fn fly(flight: &Flight<'_>, done: &(dyn Fn() + Sync)) -> anyhow::Result<SweepFile> {
    let len = flight.campaign.source.len();
    let shard = flight.shard.unwrap_or(Shard::WHOLE);
    let finished: std::collections::BTreeSet<usize> =
        flight.finished.iter().map(|c| c.index).collect();
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let results = Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..flight.jobs.max(1) {
            scope.spawn(|| {
                while !failed.load(Ordering::Relaxed) {
                    let Some(index) = shard.nth_case(next.fetch_add(1, Ordering::Relaxed), len)
                    else {
                        break;
                    };
                    if finished.contains(&index) {
                        continue;
                    }
                    let result = fly_case(flight, index).and_then(|case| {
                        if let Some(journal) = flight.journal {
                            journal.append(&case)?;
                        }
                        Ok(case)
                    });
                    failed.fetch_or(result.is_err(), Ordering::Relaxed);
                    results
                        .lock()
                        .expect("no worker panics holding it")
                        .push(result);
                    done();
                }
            });
        }
    });
    let mut cases = results
        .into_inner()
        .expect("no worker panicked")
        .into_iter()
        .collect::<anyhow::Result<Vec<_>>>()?;
    cases.extend(flight.finished.iter().cloned());
    cases.sort_by_key(|c| c.index);
    Ok(SweepFile {
        format: FORMAT.into(),
        campaign: flight.campaign.clone(),
        shard: flight.shard,
        cases,
    })
}

/// How many of the campaign's cases (those of the shard) are still to fly.
pub fn to_fly(flight: &Flight<'_>) -> usize {
    let shard = flight.shard.unwrap_or(Shard::WHOLE);
    shard
        .cases_of(flight.campaign.source.len())
        .saturating_sub(flight.finished.len())
}

/// Metrics without the solver's wall-clock timing, which depends on the machine.
fn machine_free(mut m: Metrics) -> Metrics {
    m.solver_median_us = None;
    m.solver_p99_us = None;
    m.solver_max_us = None;
    m
}

/// One case: no swing first; AADC too unless the case is excluded.
fn fly_case(flight: &Flight<'_>, index: usize) -> anyhow::Result<Case> {
    let source = &flight.campaign.source;
    let scenario = flight.campaign.scenario(index, flight.config)?;
    let context = || format!("case {index} ({})", scenario.name);
    let setup = Setup::with_config(&scenario, flight.config)
        .and_then(|s| s.with_command_latency_ms(flight.campaign.command_latency_ms))
        .with_context(context)?;
    let summary = ScenarioSummary::of(&scenario);
    let mut runs = vec![runner::run(&setup, Mode::NoSwing, &mut |_| {}).with_context(context)?];
    let no_swing = output::score(&summary, &runs, setup.rotor_drag()).with_context(context)?;
    let excluded =
        no_swing.metrics[0].max_horizontal_offset_m < flight.campaign.min_no_swing_offset_m;
    if !excluded {
        runs.push(runner::run(&setup, Mode::Aadc, &mut |_| {}).with_context(context)?);
    }
    if let Some(dir) = flight.case_dir {
        let limits = (setup.config.arm.q_min_rad, setup.config.arm.q_max_rad);
        let command = format!("aadc sim --scenario {}.toml --mode compare", scenario.name);
        output::write(
            output::begin(&dir.join(&scenario.name), runs.len() > 1)?,
            &summary,
            &runs,
            setup.rotor_drag(),
            limits,
            &command,
            std::time::Instant::now(),
        )
        .with_context(context)?;
    }
    let scored = output::score(&summary, &runs, setup.rotor_drag()).with_context(context)?;
    let mut metrics = scored.metrics.into_iter().map(machine_free);
    let counters = &runs.last().expect("no-swing flew").counters;
    let aadc_flew = !excluded;
    Ok(Case {
        index,
        name: scenario.name.clone(),
        seed: source.case_seed(index),
        scenario: scenario.to_toml(),
        no_swing: metrics.next().expect("no-swing scored"),
        aadc: metrics.next(),
        comparison: scored.comparison,
        branch_escapes: if aadc_flew {
            counters.branch_escapes
        } else {
            0
        },
        solver_failures: if aadc_flew {
            counters.solver_failures
        } else {
            0
        },
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::sim::metrics::COMPARED;

    fn metrics(mode: &str, offset_m: f64) -> Metrics {
        Metrics {
            scenario: "s".into(),
            mode: mode.into(),
            duration_s: 30.0,
            max_horizontal_offset_m: offset_m,
            rms_horizontal_offset_m: offset_m / 2.0,
            max_tilt_deg: 1.0,
            rms_tilt_deg: 0.5,
            mean_abs_control_torque_nm: 0.4,
            mean_motor_speed_rad_s: 560.0,
            max_motor_speed_rad_s: 600.0,
            rotor_energy_j: 15000.0,
            max_yaw_rate_rad_s: 0.1,
            solver_median_us: None,
            solver_p99_us: None,
            solver_max_us: None,
        }
    }

    /// A scored case whose max-offset ratio is `ratio`.
    pub(crate) fn case_with(index: usize, ratio: f64) -> Case {
        let no_swing = metrics("no-swing", 0.05);
        let aadc = metrics("aadc", 0.05 * ratio);
        Case {
            index,
            name: format!("c{index}"),
            seed: Some(index as u64),
            scenario: String::new(),
            comparison: Some(Comparison::new(&no_swing, &aadc)),
            no_swing,
            aadc: Some(aadc),
            branch_escapes: 1,
            solver_failures: 0,
        }
    }

    pub(crate) fn file(shard: Option<Shard>, cases: Vec<Case>) -> SweepFile {
        SweepFile {
            format: FORMAT.into(),
            campaign: Campaign {
                source: Source::Family {
                    family: Family::default(),
                    seed: 1,
                    count: 5,
                },
                config: String::new(),
                min_no_swing_offset_m: 0.005,
                controller: None,
                command_latency_ms: 0.0,
            },
            shard,
            cases,
        }
    }

    fn sharded(count: usize) -> Vec<(String, SweepFile)> {
        (0..count)
            .map(|k| {
                let shard = Shard { index: k, count };
                let cases = (0..5)
                    .filter(|&i| shard.holds(i))
                    .map(|i| case_with(i, 0.1 * i as f64))
                    .collect();
                (format!("shard{k}"), file(Some(shard), cases))
            })
            .collect()
    }

    #[test]
    fn shards_merge_into_the_whole() {
        let whole = file(None, (0..5).map(|i| case_with(i, 0.1 * i as f64)).collect());
        let mut shards = sharded(2);
        shards.reverse();
        assert_eq!(merge(shards).unwrap(), whole);
        // Through the file format, as the merge command reads them.
        let round: Vec<(String, SweepFile)> = sharded(3)
            .into_iter()
            .map(|(n, f)| (n, serde_json::from_str(&f.to_json()).unwrap()))
            .collect();
        assert_eq!(merge(round).unwrap().to_json(), whole.to_json());
    }

    #[test]
    fn a_bad_merge_says_why() {
        let err = |files| merge(files).unwrap_err().to_string();
        let mut missing = sharded(3);
        missing.remove(1);
        assert!(err(missing).contains("shard 1/3 is missing"));
        let mut twice = sharded(2);
        twice.push(twice[0].clone());
        assert!(err(twice).contains("both shard 0/2"));
        let mut other = sharded(2);
        other[1].1.campaign.min_no_swing_offset_m = 0.01;
        assert!(err(other).contains("another campaign"));
        let mut mixed = sharded(2);
        mixed.push(sharded(3).remove(2));
        assert!(err(mixed).contains("of 2 shards"));
        let mut short = sharded(2);
        short[0].1.cases.pop();
        assert!(err(short).contains("hold 4 cases"));
        assert!(err(vec![]).contains("nothing to merge"));
    }

    #[test]
    fn shards_partition_the_cases() {
        assert_eq!(Shard::parse("2/4").unwrap(), Shard { index: 2, count: 4 });
        for bad in ["4/4", "1", "a/b", "-1/3", "0/0"] {
            assert!(Shard::parse(bad).is_err(), "{bad}");
        }
        let shards: Vec<Shard> = (0..3).map(|index| Shard { index, count: 3 }).collect();
        for case in 0..20 {
            assert_eq!(shards.iter().filter(|s| s.holds(case)).count(), 1);
        }
        // Every compared field survives the file format.
        let c = case_with(0, 0.5);
        let back: Case = serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
        assert_eq!(back, c);
        assert_eq!(c.comparison.unwrap().ratios.len(), COMPARED.len());
    }

    #[test]
    fn a_shard_lists_its_cases_without_listing_the_campaign() {
        for len in [0, 1, 2, 5, 17] {
            for count in 1..6 {
                for index in 0..count {
                    let shard = Shard::new(index, count).unwrap();
                    let held: Vec<usize> = (0..len).filter(|&i| shard.holds(i)).collect();
                    let nth: Vec<usize> = (0..).map_while(|k| shard.nth_case(k, len)).collect();
                    assert_eq!(nth, held, "{index}/{count} of {len}");
                    assert_eq!(shard.cases_of(len), held.len(), "{index}/{count} of {len}");
                }
            }
        }
        // A campaign far larger than memory: its cases are computed, none overflows.
        let last = Shard::new(2, 3).unwrap();
        assert_eq!(last.cases_of(usize::MAX), usize::MAX / 3);
        assert_eq!(
            last.nth_case(usize::MAX / 3 - 1, usize::MAX),
            Some(usize::MAX - 1)
        );
        assert_eq!(last.nth_case(usize::MAX / 3, usize::MAX), None);
        assert_eq!(Shard::WHOLE.cases_of(usize::MAX), usize::MAX);
    }

    #[test]
    fn a_corrupt_shard_in_a_file_is_refused_by_the_rule_of_the_flag() {
        let mut text = sharded(2).remove(1).1.to_json();
        for (bad, why) in [
            ("\"index\": 5,\n    \"count\": 2", "shard 5/2"),
            ("\"index\": 0,\n    \"count\": 0", "shard 0/0"),
        ] {
            let good = "\"index\": 1,\n    \"count\": 2";
            assert!(text.contains(good), "{text}");
            let corrupt = text.replace(good, bad);
            let err = serde_json::from_str::<SweepFile>(&corrupt)
                .unwrap_err()
                .to_string();
            assert!(err.contains(why), "{err}");
        }
        // A valid shard of an absurd campaign is merely missing its siblings.
        text = text.replace("\"count\": 2", &format!("\"count\": {}", usize::MAX));
        let lone: SweepFile = serde_json::from_str(&text).unwrap();
        let err = merge(vec![("lone".into(), lone)]).unwrap_err().to_string();
        assert!(err.contains("shard 0/"), "{err}");
    }
}
