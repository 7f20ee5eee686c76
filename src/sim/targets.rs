//! What the swing must achieve on the built-in scenarios, as ratios AADC / no swing: on
//! sim1 and sim2 at most half the no-swing peak horizontal offset, and on sim2 also at most
//! half its RMS offset, under a third of its control torque and less rotor energy.

use super::metrics::Comparison;

/// An upper bound on one ratio of `comparison.json`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Target {
    /// The `comparison.json` field.
    pub field: &'static str,
    pub bound: f64,
    /// `true`: the ratio must be strictly below `bound`; `false`: at most `bound`.
    pub strict: bool,
}

impl Target {
    const fn at_most(field: &'static str, bound: f64) -> Self {
        Self {
            field,
            bound,
            strict: false,
        }
    }

    /// Whether `ratio` meets the target; an undefined ratio does not.
    pub fn met_by(&self, ratio: Option<f64>) -> bool {
        match ratio {
            Some(r) if self.strict => r < self.bound,
            Some(r) => r <= self.bound,
            None => false,
        }
    }

    /// `≤ 0.5` or `< 1`.
    pub fn describe(&self) -> String {
        format!("{} {}", if self.strict { "<" } else { "≤" }, self.bound)
    }
}

/// The targets of a built-in scenario; none for others.
pub fn for_scenario(name: &str) -> Vec<Target> {
    match name {
        "sim1" => vec![Target::at_most("max_horizontal_offset_m", 0.5)],
        "sim2" => vec![
            Target::at_most("max_horizontal_offset_m", 0.5),
            Target::at_most("rms_horizontal_offset_m", 0.5),
            Target::at_most("mean_abs_control_torque_nm", 0.3),
            Target {
                field: "rotor_energy_j",
                bound: 1.0,
                strict: true,
            },
        ],
        _ => Vec::new(),
    }
}

/// Each target with the ratio it was judged on and whether it is met.
pub fn judge(comparison: &Comparison) -> Vec<(Target, Option<f64>, bool)> {
    for_scenario(&comparison.scenario)
        .into_iter()
        .map(|t| {
            let r = comparison.ratio(t.field);
            (t, r, t.met_by(r))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounds_and_strictness() {
        let energy = for_scenario("sim2")[3];
        assert!(energy.met_by(Some(0.99)));
        assert!(!energy.met_by(Some(1.0)));
        let offset = for_scenario("sim2")[0];
        assert!(offset.met_by(Some(0.5)));
        assert!(!offset.met_by(Some(0.51)));
        assert!(!offset.met_by(None));
        assert!(for_scenario("gusty").is_empty());
        // Every target names a field that comparison.json has.
        let c = Comparison {
            scenario: "sim2".into(),
            ratios: [
                Some(0.4),
                Some(0.6),
                None,
                None,
                Some(0.1),
                None,
                None,
                Some(0.9),
            ],
        };
        let met: Vec<bool> = judge(&c).iter().map(|j| j.2).collect();
        assert_eq!(met, [true, false, true, true]);
    }
}
