//! Where the swing helps, by how fast the disturbance moves.
//!
//! The arm answers a torque some 0.4–0.5 s late (the observer's lag and the arm's own), so
//! what a campaign's single median hides is a trend with the disturbance's timescale: slow
//! torques are cancelled, torques that swing within a few seconds are cancelled late, and
//! below about two seconds the late answer adds to them. The report groups the scored cases
//! by the timescale of each case's dominant roll/pitch term (the one of the largest RMS
//! torque: a sine's period, a turbulence term's `1 / corner_hz`; steps apart), so a user can
//! read off the band their own job's torques fall in.

use sitl::scenario::{Axis, Disturbance, Profile, Scenario};

use super::Case;
use super::stats::Distribution;

/// What sets the pace of a case's roll/pitch disturbance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pace {
    /// A sine of this period, s.
    Sine(f64),
    /// Turbulence of this timescale, `1 / corner_hz`, s.
    Turbulence(f64),
    /// A step: an edge, then a constant torque.
    Step,
}

impl Pace {
    /// The sine's period or the turbulence's timescale, s; `None` for a step.
    pub fn timescale_s(self) -> Option<f64> {
        match self {
            Pace::Sine(t) | Pace::Turbulence(t) => Some(t),
            Pace::Step => None,
        }
    }
}

/// The pace of `scenario`'s roll/pitch term of the largest RMS torque (a sine's peak over
/// √2, a step's level, a turbulence term's RMS); in a scenario without one, of its force term
/// of the largest RMS force (the wind tilts the vehicle as a torque would); `None` without
/// either.
pub fn dominant_pace(scenario: &Scenario) -> Option<Pace> {
    let largest = |terms: &mut dyn Iterator<Item = &Disturbance>| {
        terms
            .map(|d| match &d.profile {
                Profile::Sine { period_s } => {
                    (d.amplitude.abs() / 2f64.sqrt(), Pace::Sine(*period_s))
                }
                Profile::Step => (d.amplitude.abs(), Pace::Step),
                Profile::Turbulence(t) => (d.amplitude.abs(), Pace::Turbulence(1.0 / t.corner_hz)),
            })
            .max_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, pace)| pace)
    };
    let terms = &scenario.disturbances;
    largest(
        &mut terms
            .iter()
            .filter(|d| matches!(d.axis, Axis::Roll | Axis::Pitch)),
    )
    .or_else(|| largest(&mut terms.iter().filter(|d| d.axis.is_force())))
}

/// Each case with the pace of its scenario ([`dominant_pace`]; `None` for a scenario that
/// does not read, which a campaign's own cases always do).
pub fn paced<'a>(cases: &[&'a Case]) -> Vec<(Option<Pace>, &'a Case)> {
    cases
        .iter()
        .map(|c| {
            let pace = Scenario::from_toml(&c.scenario)
                .ok()
                .and_then(|s| dominant_pace(&s));
            (pace, *c)
        })
        .collect()
}

/// Whether any of `paced`'s cases has a timescale (a sine or turbulence leads it): the
/// cases the report's `timescale.png` shows.
pub fn any_timed(paced: &[(Option<Pace>, &Case)]) -> bool {
    paced
        .iter()
        .any(|(p, _)| p.and_then(Pace::timescale_s).is_some())
}

/// The bands of the timescale the report shows, s: `[lower, upper)`.
pub const BANDS_S: [(f64, f64); 5] = [
    (0.0, 2.0),
    (2.0, 3.0),
    (3.0, 5.0),
    (5.0, 10.0),
    (10.0, f64::INFINITY),
];

/// One row of the report's table: a band (or the steps, or the rest) and its cases'
/// max-offset ratios.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    pub label: String,
    pub max_offset: Distribution,
    pub cases: usize,
}

/// The scored cases with their paces (`paces`, from [`paced`]) grouped into one row per band
/// with cases, then the steps, then the cases with no roll/pitch term or an unreadable
/// scenario; empty groups left out.
pub fn rows(paces: &[(Option<Pace>, &Case)]) -> Vec<Row> {
    let mut groups: Vec<(String, Vec<&Case>)> = BANDS_S
        .iter()
        .map(|&(lo, hi)| {
            let label = if hi.is_finite() {
                format!("{lo}–{hi} s")
            } else {
                format!("{lo} s and slower")
            };
            let members = paces
                .iter()
                .filter(|(p, _)| {
                    p.and_then(Pace::timescale_s)
                        .is_some_and(|t| (lo..hi).contains(&t))
                })
                .map(|(_, c)| *c)
                .collect();
            (label, members)
        })
        .collect();
    groups.push((
        "steps".into(),
        paces
            .iter()
            .filter(|(p, _)| *p == Some(Pace::Step))
            .map(|(_, c)| *c)
            .collect(),
    ));
    groups.push((
        "no roll/pitch torque or force term (yaw, a payload drop)".into(),
        paces
            .iter()
            .filter(|(p, _)| p.is_none())
            .map(|(_, c)| *c)
            .collect(),
    ));
    groups
        .into_iter()
        .filter_map(|(label, members)| {
            let d = Distribution::of(members.iter().map(|c| c.ratio("max_horizontal_offset_m")))?;
            Some(Row {
                label,
                max_offset: d,
                cases: members.len(),
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::super::tests::case_with;
    use super::*;

    fn scenario(terms: &str) -> String {
        format!("name = \"t\"\nduration_s = 30.0\nload_kg = 0.0\n{terms}")
    }

    fn term(axis: &str, kind: &str, size: &str) -> String {
        format!(
            "[[disturbance]]\naxis = \"{axis}\"\nkind = \"{kind}\"\n{size}\nstart_s = 1.0\nend_s = 20.0\n"
        )
    }

    fn pace_of(text: &str) -> Option<Pace> {
        dominant_pace(&Scenario::from_toml(&scenario(text)).unwrap())
    }

    #[test]
    fn the_dominant_term_is_the_roll_or_pitch_one_of_the_largest_rms() {
        let sine = |axis, peak: f64, period: f64| {
            term(
                axis,
                "sine",
                &format!("amplitude_nm = {peak}\nperiod_s = {period}"),
            )
        };
        let step = |axis, level: f64| term(axis, "step", &format!("amplitude_nm = {level}"));
        let gust = |axis, rms: f64, corner: f64| {
            term(
                axis,
                "turbulence",
                &format!("rms_nm = {rms}\ncorner_hz = {corner}\nseed = 3"),
            )
        };
        // A 0.5 N·m peak sine is 0.354 N·m RMS: a 0.3 N·m step is smaller, 0.4 larger.
        let mixed = |level| sine("roll", 0.5, 1.5) + &step("pitch", level);
        assert_eq!(pace_of(&mixed(0.3)), Some(Pace::Sine(1.5)));
        assert_eq!(pace_of(&mixed(0.4)), Some(Pace::Step));
        // A negative peak counts by its size; yaw never counts.
        assert_eq!(
            pace_of(&(sine("pitch", -0.6, 7.0) + &sine("yaw", 0.8, 1.0))),
            Some(Pace::Sine(7.0))
        );
        assert_eq!(
            pace_of(&gust("roll", 0.2, 0.5)),
            Some(Pace::Turbulence(2.0))
        );
        assert_eq!(pace_of(&sine("yaw", 0.8, 1.0)), None);
        assert_eq!(pace_of(""), None);
        // Without a roll/pitch torque the largest force leads; with one, the torque does.
        let wind = |axis, peak: f64, period: f64| {
            term(
                axis,
                "sine",
                &format!("amplitude_n = {peak}\nperiod_s = {period}"),
            )
        };
        let force_step = term("east", "step", "amplitude_n = 1.0");
        assert_eq!(
            pace_of(&(wind("north", 2.0, 6.0) + &force_step)),
            Some(Pace::Sine(6.0))
        );
        assert_eq!(
            pace_of(&(wind("north", 1.0, 6.0) + &force_step)),
            Some(Pace::Step)
        );
        assert_eq!(
            pace_of(&(wind("north", 3.0, 6.0) + &sine("roll", 0.1, 9.0))),
            Some(Pace::Sine(9.0))
        );
    }

    #[test]
    fn cases_are_grouped_by_band_with_steps_and_the_rest_apart() {
        let with = |index, ratio, text: &str| Case {
            scenario: scenario(text),
            ..case_with(index, ratio)
        };
        let sine = |period: f64| {
            term(
                "pitch",
                "sine",
                &format!("amplitude_nm = 0.5\nperiod_s = {period}"),
            )
        };
        let cases = [
            with(0, 1.2, &sine(1.5)),
            with(1, 0.8, &sine(1.9)),
            with(2, 0.6, &sine(2.0)),
            with(3, 0.4, &sine(12.0)),
            with(4, 0.5, &term("roll", "step", "amplitude_nm = 0.3")),
            with(5, 0.9, &term("yaw", "step", "amplitude_nm = 0.3")),
            Case {
                scenario: "not a scenario".into(),
                ..case_with(6, 0.7)
            },
        ];
        let scored: Vec<&Case> = cases.iter().collect();
        let rows = rows(&paced(&scored));
        let labels: Vec<&str> = rows.iter().map(|r| r.label.as_str()).collect();
        assert_eq!(
            labels,
            [
                "0–2 s",
                "2–3 s",
                "10 s and slower",
                "steps",
                "no roll/pitch torque or force term (yaw, a payload drop)"
            ]
        );
        let counts: Vec<usize> = rows.iter().map(|r| r.cases).collect();
        assert_eq!(counts, [2, 1, 1, 1, 2]);
        let fast = &rows[0].max_offset;
        assert!((fast.median - 1.0).abs() < 1e-12, "{fast:?}");
        assert!((fast.worst - 1.2).abs() < 1e-12);
        assert_eq!(fast.worse_than_no_swing, 1);
        assert!((rows[2].max_offset.median - 0.4).abs() < 1e-12);
        assert!(super::rows(&[]).is_empty());
    }
}
