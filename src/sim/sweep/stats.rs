//! The distribution of a campaign's ratios AADC / no-swing and the targets it is judged on.

use serde::Serialize;

use super::Case;
use crate::postflight::summary::{median, percentile};

/// The figures whose ratio a campaign summarises: `comparison.json` field and a short name.
pub const FIGURES: [(&str, &str); 4] = [
    ("max_horizontal_offset_m", "max offset"),
    ("rms_horizontal_offset_m", "RMS offset"),
    ("max_tilt_deg", "max tilt"),
    ("mean_abs_control_torque_nm", "control torque"),
];

/// One figure's ratios over the scored cases.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Distribution {
    pub median: f64,
    pub p90: f64,
    pub worst: f64,
    /// Cases whose ratio is above 1: worse with the swing than without.
    pub worse_than_no_swing: usize,
    /// Cases whose ratio is undefined (the no-swing figure was zero).
    pub undefined: usize,
}

impl Distribution {
    /// `None` when no case has a defined ratio.
    pub(super) fn of(ratios: impl Iterator<Item = Option<f64>>) -> Option<Self> {
        let mut undefined = 0;
        let mut values: Vec<f64> = ratios
            .filter_map(|r| {
                undefined += usize::from(r.is_none());
                r
            })
            .collect();
        if values.is_empty() {
            return None;
        }
        values.sort_by(f64::total_cmp);
        Some(Self {
            median: median(&values),
            p90: percentile(&values, 0.9),
            worst: values[values.len() - 1],
            worse_than_no_swing: values.iter().filter(|&&r| r > 1.0).count(),
            undefined,
        })
    }
}

/// The flown cases split into those in the statistics and those counted apart because the
/// no-swing flight lost yaw control ([`Case::lost_yaw_control`]); excluded cases in neither.
pub fn scored_and_spun(cases: &[Case]) -> (Vec<&Case>, Vec<&Case>) {
    cases
        .iter()
        .filter(|c| c.comparison.is_some())
        .partition(|c| !c.lost_yaw_control())
}

/// The campaign's statistics.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// Cases flown.
    pub cases: usize,
    /// Left out: the no-swing peak offset was below the campaign's floor.
    pub excluded: usize,
    /// Counted apart: the no-swing flight lost yaw control ([`Case::lost_yaw_control`]).
    pub lost_yaw: usize,
    /// The max-offset ratios of those, for the report (`None` with none).
    pub lost_yaw_max_offset: Option<Distribution>,
    /// Cases in the statistics.
    pub scored: usize,
    /// Per figure of [`FIGURES`], by its field name (`None` with nothing scored).
    #[serde(serialize_with = "as_map")]
    pub ratios: Vec<(String, Option<Distribution>)>,
    /// Branch escapes over all AADC runs.
    pub branch_escapes: u64,
}

/// The pairs as a JSON object, in their order.
fn as_map<S: serde::Serializer>(
    pairs: &[(String, Option<Distribution>)],
    serializer: S,
) -> Result<S::Ok, S::Error> {
    serializer.collect_map(pairs.iter().map(|(k, v)| (k, v)))
}

impl Summary {
    pub fn of(cases: &[Case]) -> Self {
        let (scored, spun) = scored_and_spun(cases);
        Self {
            cases: cases.len(),
            excluded: cases.len() - scored.len() - spun.len(),
            lost_yaw: spun.len(),
            lost_yaw_max_offset: Distribution::of(
                spun.iter().map(|c| c.ratio("max_horizontal_offset_m")),
            ),
            scored: scored.len(),
            ratios: FIGURES
                .iter()
                .map(|(field, _)| {
                    let d = Distribution::of(scored.iter().map(|c| c.ratio(field)));
                    (field.to_string(), d)
                })
                .collect(),
            branch_escapes: scored.iter().map(|c| c.branch_escapes).sum(),
        }
    }

    /// The distribution of the figure named `field`.
    pub fn distribution(&self, field: &str) -> Option<&Distribution> {
        self.ratios
            .iter()
            .find(|(f, _)| f == field)
            .and_then(|(_, d)| d.as_ref())
    }
}

/// One bound a campaign must keep.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Target {
    pub field: &'static str,
    pub statistic: Statistic,
    pub bound: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Statistic {
    Median,
    P90,
    /// The number of cases worse than no swing.
    WorseThanNoSwing,
}

/// What the swing must achieve on any random family: median max-offset ratio ≤ 0.45, p90
/// ≤ 0.65, no case worse than no swing, median max-tilt ratio ≤ 1.
pub const TARGETS: [Target; 4] = [
    Target {
        field: "max_horizontal_offset_m",
        statistic: Statistic::Median,
        bound: 0.45,
    },
    Target {
        field: "max_horizontal_offset_m",
        statistic: Statistic::P90,
        bound: 0.65,
    },
    Target {
        field: "max_horizontal_offset_m",
        statistic: Statistic::WorseThanNoSwing,
        bound: 0.0,
    },
    Target {
        field: "max_tilt_deg",
        statistic: Statistic::Median,
        bound: 1.0,
    },
];

/// A target with the value it was judged on.
#[derive(Debug, Clone, PartialEq)]
pub struct Judged {
    pub target: Target,
    /// `None`: nothing scored.
    pub value: Option<f64>,
    pub met: bool,
}

impl Target {
    /// `median max offset ratio ≤ 0.45`.
    pub fn describe(&self) -> String {
        let name = FIGURES
            .iter()
            .find(|(f, _)| *f == self.field)
            .map_or(self.field, |(_, n)| n);
        match self.statistic {
            Statistic::Median => format!("median {name} ratio ≤ {}", self.bound),
            Statistic::P90 => format!("p90 {name} ratio ≤ {}", self.bound),
            Statistic::WorseThanNoSwing => {
                format!("cases worse than no swing in {name} ≤ {}", self.bound)
            }
        }
    }

    pub fn judge(&self, summary: &Summary) -> Judged {
        let value = summary
            .distribution(self.field)
            .map(|d| match self.statistic {
                Statistic::Median => d.median,
                Statistic::P90 => d.p90,
                Statistic::WorseThanNoSwing => d.worse_than_no_swing as f64,
            });
        Judged {
            target: *self,
            value,
            met: value.is_some_and(|v| v <= self.bound),
        }
    }
}

impl Judged {
    /// The value as the report shows it: a ratio to three places, a count whole.
    pub fn value_text(&self) -> String {
        match (self.value, self.target.statistic) {
            (None, _) => "–".into(),
            (Some(v), Statistic::WorseThanNoSwing) => format!("{v:.0}"),
            (Some(v), _) => format!("{v:.3}"),
        }
    }
}

/// Every target of [`TARGETS`], judged.
pub fn judge(summary: &Summary) -> Vec<Judged> {
    TARGETS.iter().map(|t| t.judge(summary)).collect()
}

#[cfg(test)]
mod tests {
    use super::super::tests::case_with;
    use super::*;

    #[test]
    fn distribution_by_hand() {
        // Ratios 0.1 .. 1.1 over eleven cases, one excluded, one with an undefined tilt.
        let mut cases: Vec<Case> = (1..=11).map(|k| case_with(k, 0.1 * k as f64)).collect();
        cases.push(Case {
            comparison: None,
            ..case_with(12, 0.2)
        });
        let s = Summary::of(&cases);
        assert_eq!((s.cases, s.excluded, s.scored), (12, 1, 11));
        let d = s.distribution("max_horizontal_offset_m").unwrap();
        assert!((d.median - 0.6).abs() < 1e-12);
        // Nearest rank: ceil(0.9 · 11) = 10th of 11.
        assert!((d.p90 - 1.0).abs() < 1e-12);
        assert!((d.worst - 1.1).abs() < 1e-12);
        assert_eq!(d.worse_than_no_swing, 1);
        let judged = judge(&s);
        assert_eq!(
            judged.iter().map(|j| j.met).collect::<Vec<_>>(),
            [false, false, false, true]
        );
        assert_eq!(
            judged[0].target.describe(),
            "median max offset ratio ≤ 0.45"
        );
        assert!(Summary::of(&[]).distribution("max_tilt_deg").is_none());
        assert!(!TARGETS[0].judge(&Summary::of(&[])).met);
    }

    /// A case whose no-swing flight spun is counted apart, judged on the no-swing flight
    /// alone: the same spin in the AADC flight only (the swing made it) stays scored.
    #[test]
    fn a_case_whose_no_swing_flight_spun_is_counted_apart() {
        let spun = |index: usize, ratio: f64, no_swing_r: f64, aadc_r: f64| {
            let mut c = case_with(index, ratio);
            c.no_swing.max_yaw_rate_rad_s = no_swing_r;
            if let Some(a) = c.aadc.as_mut() {
                a.max_yaw_rate_rad_s = aadc_r;
            }
            c
        };
        let cases = [
            case_with(0, 0.3),
            spun(1, 1.4, 12.0, 12.0),
            spun(2, 0.9, 5.0, 0.5),
            spun(3, 1.2, 0.5, 12.0),
            spun(4, 0.4, 2.9, 2.9),
        ];
        let s = Summary::of(&cases);
        assert_eq!((s.cases, s.excluded, s.lost_yaw, s.scored), (5, 0, 2, 3));
        let d = s.distribution("max_horizontal_offset_m").unwrap();
        assert_eq!(d.worse_than_no_swing, 1, "the swing's own spin counts");
        assert!((d.worst - 1.2).abs() < 1e-12);
        let apart = s.lost_yaw_max_offset.as_ref().unwrap();
        assert!((apart.worst - 1.4).abs() < 1e-12);
        assert_eq!(apart.worse_than_no_swing, 1);
        assert!(Summary::of(&cases[..1]).lost_yaw_max_offset.is_none());
    }
}
