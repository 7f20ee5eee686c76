//! `cases.partial.jsonl`: every finished case of a campaign as it completes, so that a
//! campaign stopped part-way (Ctrl-C, a cluster's time limit sending SIGTERM, a lost node)
//! keeps what it flew, and `aadc sweep … --resume` flies only the rest.
//!
//! The first line is a header naming the campaign and the shard; each further line is one
//! [`Case`] as JSON, in the order the cases finished, written with one `write` and its
//! newline, so a kill leaves at most the last line without its newline: such a line is
//! ignored on reading. The file is replaced whole when a run starts (a new run: the header
//! alone; a resumed run: the header and the cases it keeps) and removed once the campaign's
//! `report.md` is written. A case is a deterministic function of the campaign and its index,
//! so the cases kept and the cases flown after a resume make the same `sweep.json` as an
//! uninterrupted run.

use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use anyhow::Context as _;
use serde::{Deserialize, Serialize};

use super::{Campaign, Case, Shard, SweepFile, differences};
use crate::config::Config;

/// The journal's name in a campaign's `--out`.
pub const FILE: &str = "cases.partial.jsonl";

/// The header's format tag.
const FORMAT: &str = "aadc-sweep-cases 1";

/// The journal's first line.
#[derive(Serialize, Deserialize)]
struct Header {
    format: String,
    campaign: Campaign,
    shard: Option<Shard>,
}

/// An open journal, appended to by every worker.
#[derive(Debug)]
pub struct Journal {
    path: PathBuf,
    file: Mutex<std::fs::File>,
}

impl Journal {
    /// Replaces `dir`'s journal (atomically: the old one stays until the new one is whole)
    /// with one for `campaign`'s `shard` that holds `kept`, and opens it to append.
    pub fn start(
        dir: &Path,
        campaign: &Campaign,
        shard: Option<Shard>,
        kept: &[Case],
    ) -> anyhow::Result<Journal> {
        let header = Header {
            format: FORMAT.into(),
            campaign: campaign.clone(),
            shard,
        };
        let mut text = line(&header);
        for case in kept {
            text.push_str(&line(case));
        }
        let path = dir.join(FILE);
        crate::outdir::write_whole(&path, text.as_bytes())?;
        let file = std::fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .with_context(|| format!("opening {}", path.display()))?;
        Ok(Journal {
            path,
            file: Mutex::new(file),
        })
    }

    /// Appends one finished case.
    pub fn append(&self, case: &Case) -> anyhow::Result<()> {
        let text = line(case);
        let mut file = self.file.lock().expect("no worker panics holding it");
        file.write_all(text.as_bytes())
            .and_then(|()| file.flush())
            .with_context(|| format!("recording case {} in {}", case.index, self.path.display()))
    }

    /// The campaign is written: the journal goes.
    pub fn remove(self) -> anyhow::Result<()> {
        drop(self.file);
        std::fs::remove_file(&self.path)
            .with_context(|| format!("removing {}", self.path.display()))
    }
}

/// `value` as one line of JSON.
fn line(value: &impl Serialize) -> String {
    let mut text = serde_json::to_string(value).expect("a journal line serialises");
    text.push('\n');
    text
}

/// The cases of `campaign`'s `shard` already flown into `dir`, for `--resume`: those of its
/// journal, else (a campaign that finished) those of its `sweep.json`, else none. Refuses a
/// directory that holds another campaign or slice, naming what differs, and a case whose
/// scenario is not the one the campaign gives it now under `config` (a scenario file edited
/// since, or a build that draws a family otherwise).
pub fn finished(
    dir: &Path,
    campaign: &Campaign,
    shard: Option<Shard>,
    config: &Config,
) -> anyhow::Result<Vec<Case>> {
    let journal = dir.join(FILE);
    let sweep_json = dir.join("sweep.json");
    let (origin, there, there_shard, cases) = if journal.exists() {
        let (header, cases) = read(&journal)?;
        (journal, header.campaign, header.shard, cases)
    } else if sweep_json.exists() {
        let file = SweepFile::load(&sweep_json)?;
        (sweep_json, file.campaign, file.shard, file.cases)
    } else {
        return Ok(Vec::new());
    };
    let differ = differences((&there, there_shard), (campaign, shard));
    anyhow::ensure!(
        differ.is_empty(),
        "--resume: {} holds another campaign than this command's (there: the file's, here: the command's): {}; \
         resume with the command that started it, or leave out --resume to start afresh",
        origin.display(),
        differ.join("; ")
    );
    let len = campaign.source.len();
    let slice = shard.unwrap_or(Shard::WHOLE);
    let mut kept = BTreeMap::new();
    for case in cases {
        anyhow::ensure!(
            case.index < len && slice.holds(case.index),
            "{}: case {} is not one of this campaign's slice ({len} cases, shard {}/{})",
            origin.display(),
            case.index,
            slice.index,
            slice.count
        );
        let now = campaign.scenario(case.index, config)?.to_toml();
        anyhow::ensure!(
            case.scenario == now,
            "--resume: {}: case {} ({}) flew another scenario than this campaign gives it now \
             (a scenario file changed, or another aadc build drew it); leave out --resume to start afresh",
            origin.display(),
            case.index,
            case.name
        );
        kept.entry(case.index).or_insert(case);
    }
    Ok(kept.into_values().collect())
}

/// A journal's header and its whole case lines (a last line without its newline was cut by
/// a kill and is left out).
fn read(path: &Path) -> anyhow::Result<(Header, Vec<Case>)> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let whole = text.rfind('\n').map_or("", |end| &text[..end]);
    let mut lines = whole.lines().enumerate();
    let header: Header = lines
        .next()
        .and_then(|(_, l)| serde_json::from_str(l).ok())
        .filter(|h: &Header| h.format == FORMAT)
        .with_context(|| {
            format!(
                "{}: line 1 is not a header of format `{FORMAT}`",
                path.display()
            )
        })?;
    let cases = lines
        .map(|(n, l)| {
            serde_json::from_str(l)
                .with_context(|| format!("{}: line {} is not a case", path.display(), n + 1))
        })
        .collect::<anyhow::Result<Vec<Case>>>()?;
    Ok((header, cases))
}

#[cfg(test)]
mod tests {
    use super::super::tests::{case_with, file};
    use super::*;

    /// Case `index` of the test campaign with the scenario it draws.
    fn flown(index: usize, ratio: f64) -> Case {
        let campaign = file(None, vec![]).campaign;
        Case {
            scenario: campaign
                .scenario(index, &Config::default())
                .unwrap()
                .to_toml(),
            ..case_with(index, ratio)
        }
    }

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("aadc-journal-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn a_cut_last_line_is_ignored_and_the_rest_kept() {
        let dir = scratch("cut");
        let campaign = file(None, vec![]).campaign;
        let journal = Journal::start(&dir, &campaign, None, &[flown(3, 0.4)]).unwrap();
        journal.append(&flown(0, 0.2)).unwrap();
        journal.append(&flown(3, 0.4)).unwrap();
        drop(journal);
        // A kill in the middle of a line.
        let mut text = std::fs::read_to_string(dir.join(FILE)).unwrap();
        let cut = line(&flown(1, 0.3));
        text.push_str(&cut[..cut.len() / 2]);
        std::fs::write(dir.join(FILE), &text).unwrap();
        let kept = finished(&dir, &campaign, None, &Config::default()).unwrap();
        assert_eq!(kept, vec![flown(0, 0.2), flown(3, 0.4)]);
        // A whole line that is not a case is corruption, not a kill: named, not skipped.
        std::fs::write(dir.join(FILE), text.replace(&cut[..cut.len() / 2], "{}\n")).unwrap();
        let err = finished(&dir, &campaign, None, &Config::default())
            .unwrap_err()
            .to_string();
        assert!(err.contains("line 5 is not a case"), "{err}");
        // A case that flew another scenario than the campaign now gives it (a scenario file
        // edited, another build's draw) is not mixed in.
        let edited = Case {
            scenario: flown(1, 0.3).scenario,
            ..flown(2, 0.3)
        };
        Journal::start(&dir, &campaign, None, &[edited]).unwrap();
        let err = finished(&dir, &campaign, None, &Config::default())
            .unwrap_err()
            .to_string();
        assert!(err.contains("case 2 (c2) flew another scenario"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn another_campaign_is_refused_naming_what_differs() {
        let dir = scratch("other");
        let campaign = file(None, vec![]).campaign;
        Journal::start(&dir, &campaign, Some(Shard { index: 1, count: 2 }), &[]).unwrap();
        let mut other = campaign.clone();
        if let super::super::Source::Family { seed, family, .. } = &mut other.source {
            *seed = 2;
            family.duration_s = 4.0;
        }
        other.config = "[servos]\nmax_joint_accel_rad_s2 = 3.0\n".into();
        let err = finished(&dir, &other, None, &Config::default())
            .unwrap_err()
            .to_string();
        for what in [
            "family: duration_s = 30.0 there, 4.0 here",
            "seed: 1 there, 2 here",
            "configuration: servos.max_joint_accel_rad_s2 = (none) there, 3.0 here",
            "shard: 1/2 there, none here",
            "leave out --resume",
        ] {
            assert!(err.contains(what), "{what}: {err}");
        }
        // Nothing flown yet: nothing kept, no error.
        let empty = scratch("empty");
        assert!(
            finished(&empty, &campaign, None, &Config::default())
                .unwrap()
                .is_empty()
        );
        std::fs::remove_dir_all(&dir).unwrap();
        std::fs::remove_dir_all(&empty).unwrap();
    }
}
