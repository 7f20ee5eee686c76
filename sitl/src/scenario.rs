//! Scenarios: what happens to the vehicle and when (interfaces.md, method.md).
//!
//! Scenario time counts from the end of the settling pre-roll: it is negative
//! while the vehicle settles in trimmed hover and 0 where the measured part
//! begins. Disturbances and the payload drop are given in scenario time.

use std::f64::consts::PI;
use std::path::Path;

use nalgebra::Vector3;
use serde::Deserialize;

/// Default settling pre-roll (method.md): trimmed hover, not measured.
pub const DEFAULT_SETTLE_S: f64 = 20.0;

/// Why a scenario could not be loaded. `Field` names the offending field.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error("scenario file {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("scenario TOML: {0}")]
    Toml(String),
    #[error("scenario field `{field}`: {problem}")]
    Field { field: String, problem: String },
    #[error("`{0}` is neither a built-in scenario (sim1, sim2) nor a scenario file")]
    UnknownBuiltin(String),
}

/// The body axis a disturbance torque acts about.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Axis {
    Roll,
    Pitch,
    Yaw,
}

impl Axis {
    fn index(self) -> usize {
        match self {
            Axis::Roll => 0,
            Axis::Pitch => 1,
            Axis::Yaw => 2,
        }
    }
}

/// The time profile of one disturbance term, active for `start_s <= t <= end_s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Profile {
    /// `amplitude * sin(2π (t - start_s) / period_s)`.
    Sine { period_s: f64 },
    /// `amplitude` while active.
    Step,
}

/// One torque term on the body, N·m about a body axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Disturbance {
    pub axis: Axis,
    pub profile: Profile,
    pub amplitude_nm: f64,
    pub start_s: f64,
    pub end_s: f64,
}

impl Disturbance {
    /// The torque at scenario time `t` (N·m, about `self.axis`).
    pub fn value(&self, t: f64) -> f64 {
        if !(self.start_s <= t && t <= self.end_s) {
            return 0.0;
        }
        match self.profile {
            Profile::Step => self.amplitude_nm,
            Profile::Sine { period_s } => {
                self.amplitude_nm * (2.0 * PI * (t - self.start_s) / period_s).sin()
            }
        }
    }
}

/// A validated scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    pub name: String,
    /// Measured time, after the pre-roll.
    pub duration_s: f64,
    /// Settling pre-roll in trimmed hover before scenario time 0.
    pub settle_s: f64,
    /// Payload held at the start.
    pub load_kg: f64,
    /// Scenario time at which the gripper opens and the payload falls away.
    pub drop_load_at_s: Option<f64>,
    pub disturbances: Vec<Disturbance>,
}

/// The file format, exactly as interfaces.md writes it.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ScenarioFile {
    name: String,
    duration_s: f64,
    settle_s: Option<f64>,
    load_kg: f64,
    drop_load_at_s: Option<f64>,
    #[serde(default)]
    disturbance: Vec<DisturbanceFile>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct DisturbanceFile {
    axis: Axis,
    kind: Kind,
    amplitude_nm: f64,
    period_s: Option<f64>,
    start_s: f64,
    end_s: f64,
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(rename_all = "lowercase")]
enum Kind {
    Sine,
    Step,
}

fn field_error(field: impl Into<String>, problem: impl Into<String>) -> ScenarioError {
    ScenarioError::Field {
        field: field.into(),
        problem: problem.into(),
    }
}

fn finite(field: &str, v: f64) -> Result<f64, ScenarioError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(field_error(
            field,
            format!("must be a finite number, got {v}"),
        ))
    }
}

fn positive(field: &str, v: f64) -> Result<f64, ScenarioError> {
    if finite(field, v)? > 0.0 {
        Ok(v)
    } else {
        Err(field_error(field, format!("must be > 0, got {v}")))
    }
}

fn non_negative(field: &str, v: f64) -> Result<f64, ScenarioError> {
    if finite(field, v)? >= 0.0 {
        Ok(v)
    } else {
        Err(field_error(field, format!("must be >= 0, got {v}")))
    }
}

impl Scenario {
    /// A built-in scenario by name (`sim1`, `sim2`), else a TOML file at that path.
    pub fn load(name_or_path: &str) -> Result<Scenario, ScenarioError> {
        match Scenario::builtin(name_or_path) {
            Some(s) => Ok(s),
            None if Path::new(name_or_path).exists() => {
                Scenario::from_file(Path::new(name_or_path))
            }
            None => Err(ScenarioError::UnknownBuiltin(name_or_path.to_string())),
        }
    }

    /// The paper's two experiments (method.md).
    pub fn builtin(name: &str) -> Option<Scenario> {
        match name {
            // Simulation I: the gripper opens at 10 s and the 0.4 kg ball falls.
            "sim1" => Some(Scenario {
                name: "sim1".into(),
                duration_s: 20.0,
                settle_s: DEFAULT_SETTLE_S,
                load_kg: 0.4,
                drop_load_at_s: Some(10.0),
                disturbances: vec![],
            }),
            // Simulation II: τ_roll = -0.6 sin(π(t-10)/5) on [10, 25],
            // τ_pitch = 1.2 sin(π(t-5)/15) on [5, 20].
            "sim2" => Some(Scenario {
                name: "sim2".into(),
                duration_s: 30.0,
                settle_s: DEFAULT_SETTLE_S,
                load_kg: 0.4,
                drop_load_at_s: None,
                disturbances: vec![
                    Disturbance {
                        axis: Axis::Roll,
                        profile: Profile::Sine { period_s: 10.0 },
                        amplitude_nm: -0.6,
                        start_s: 10.0,
                        end_s: 25.0,
                    },
                    Disturbance {
                        axis: Axis::Pitch,
                        profile: Profile::Sine { period_s: 30.0 },
                        amplitude_nm: 1.2,
                        start_s: 5.0,
                        end_s: 20.0,
                    },
                ],
            }),
            _ => None,
        }
    }

    pub fn from_file(path: &Path) -> Result<Scenario, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Scenario::from_toml(&text)
    }

    /// Parses and validates the TOML format of interfaces.md.
    pub fn from_toml(text: &str) -> Result<Scenario, ScenarioError> {
        let file: ScenarioFile =
            toml::from_str(text).map_err(|e| ScenarioError::Toml(e.to_string()))?;
        if file.name.trim().is_empty() {
            return Err(field_error("name", "must not be empty"));
        }
        let duration_s = positive("duration_s", file.duration_s)?;
        let settle_s = non_negative("settle_s", file.settle_s.unwrap_or(DEFAULT_SETTLE_S))?;
        let load_kg = non_negative("load_kg", file.load_kg)?;
        let drop_load_at_s = match file.drop_load_at_s {
            None => None,
            Some(t) => {
                let t = non_negative("drop_load_at_s", t)?;
                if t > duration_s {
                    return Err(field_error(
                        "drop_load_at_s",
                        format!("{t} is after the end of the scenario (duration_s = {duration_s})"),
                    ));
                }
                if load_kg == 0.0 {
                    return Err(field_error(
                        "drop_load_at_s",
                        "there is no payload to drop (load_kg = 0)",
                    ));
                }
                Some(t)
            }
        };
        let disturbances = file
            .disturbance
            .iter()
            .enumerate()
            .map(|(i, d)| d.validate(i))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Scenario {
            name: file.name,
            duration_s,
            settle_s,
            load_kg,
            drop_load_at_s,
            disturbances,
        })
    }

    /// The disturbance torque on the body (N·m, body frame) at scenario time `t`;
    /// zero during the pre-roll.
    pub fn disturbance(&self, t: f64) -> Vector3<f64> {
        let mut tau = Vector3::zeros();
        if t < 0.0 {
            return tau;
        }
        for d in &self.disturbances {
            tau[d.axis.index()] += d.value(t);
        }
        tau
    }

    /// Whether the payload is still held at scenario time `t`.
    pub fn load_held(&self, t: f64) -> bool {
        self.drop_load_at_s.is_none_or(|drop| t < drop)
    }
}

impl DisturbanceFile {
    fn validate(&self, i: usize) -> Result<Disturbance, ScenarioError> {
        let name = |f: &str| format!("disturbance[{i}].{f}");
        let amplitude_nm = finite(&name("amplitude_nm"), self.amplitude_nm)?;
        let start_s = finite(&name("start_s"), self.start_s)?;
        let end_s = finite(&name("end_s"), self.end_s)?;
        if end_s < start_s {
            return Err(field_error(
                name("end_s"),
                format!("{end_s} is before start_s = {start_s}"),
            ));
        }
        let profile = match (self.kind, self.period_s) {
            (Kind::Sine, Some(p)) => Profile::Sine {
                period_s: positive(&name("period_s"), p)?,
            },
            (Kind::Sine, None) => {
                return Err(field_error(
                    name("period_s"),
                    "required for kind = \"sine\"",
                ));
            }
            (Kind::Step, Some(_)) => {
                return Err(field_error(
                    name("period_s"),
                    "only meaningful for kind = \"sine\"",
                ));
            }
            (Kind::Step, None) => Profile::Step,
        };
        Ok(Disturbance {
            axis: self.axis,
            profile,
            amplitude_nm,
            start_s,
            end_s,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const EXAMPLE: &str = r#"
name = "gusty"
duration_s = 30.0
settle_s = 20.0
load_kg = 0.4
drop_load_at_s = 12.0
[[disturbance]]
axis = "pitch"
kind = "sine"
amplitude_nm = 1.2
period_s = 30.0
start_s = 5.0
end_s = 20.0
[[disturbance]]
axis = "roll"
kind = "step"
amplitude_nm = -0.5
start_s = 8.0
end_s = 14.0
"#;

    #[test]
    fn interfaces_example_parses() {
        let s = Scenario::from_toml(EXAMPLE).unwrap();
        assert_eq!(s.name, "gusty");
        assert_eq!(s.drop_load_at_s, Some(12.0));
        assert_eq!(s.disturbances.len(), 2);
        // Roll step on [8, 14], pitch sine with 30 s period from 5 s.
        let tau = s.disturbance(12.5);
        assert_eq!(tau[0], -0.5);
        assert!((tau[1] - 1.2 * (2.0 * PI * 7.5 / 30.0).sin()).abs() < 1e-15);
        assert_eq!(tau[2], 0.0);
        assert_eq!(s.disturbance(14.01)[0], 0.0);
        assert!(s.load_held(11.99) && !s.load_held(12.0));
    }

    #[test]
    fn settle_defaults_to_twenty_seconds() {
        let s = Scenario::from_toml("name = \"a\"\nduration_s = 1.0\nload_kg = 0.0\n").unwrap();
        assert_eq!(s.settle_s, DEFAULT_SETTLE_S);
        assert!(s.disturbances.is_empty());
    }

    #[test]
    fn sim2_matches_the_paper_formula() {
        let s = Scenario::builtin("sim2").unwrap();
        for k in 0..=3000 {
            let t = k as f64 * 0.01;
            let roll = if (10.0..=25.0).contains(&t) {
                -0.6 * (PI * (t - 10.0) / 5.0).sin()
            } else {
                0.0
            };
            let pitch = if (5.0..=20.0).contains(&t) {
                1.2 * (PI * (t - 5.0) / 15.0).sin()
            } else {
                0.0
            };
            let tau = s.disturbance(t);
            assert!((tau[0] - roll).abs() < 1e-12, "roll at {t}");
            assert!((tau[1] - pitch).abs() < 1e-12, "pitch at {t}");
        }
        assert_eq!(s.disturbance(-3.0), Vector3::zeros());
    }

    #[test]
    fn sim1_drops_the_ball_at_ten_seconds() {
        let s = Scenario::load("sim1").unwrap();
        assert_eq!(s.load_kg, 0.4);
        assert!(s.load_held(9.999) && !s.load_held(10.0));
        assert_eq!(s.disturbance(10.0), Vector3::zeros());
    }

    fn field_of(text: &str) -> String {
        match Scenario::from_toml(text) {
            Err(ScenarioError::Field { field, .. }) => field,
            other => panic!("expected a field error, got {other:?}"),
        }
    }

    #[test]
    fn errors_name_the_field() {
        let base = "name = \"a\"\nduration_s = 10.0\nload_kg = 0.4\n";
        assert_eq!(
            field_of("name = \"a\"\nduration_s = -1.0\nload_kg = 0.0\n"),
            "duration_s"
        );
        assert_eq!(field_of(&format!("{base}settle_s = -2.0\n")), "settle_s");
        assert_eq!(
            field_of(&format!("{base}drop_load_at_s = 11.0\n")),
            "drop_load_at_s"
        );
        assert_eq!(
            field_of(&format!(
                "{base}[[disturbance]]\naxis = \"roll\"\nkind = \"sine\"\namplitude_nm = 1.0\nstart_s = 0.0\nend_s = 1.0\n"
            )),
            "disturbance[0].period_s"
        );
        assert_eq!(
            field_of(&format!(
                "{base}[[disturbance]]\naxis = \"roll\"\nkind = \"step\"\namplitude_nm = 1.0\nstart_s = 5.0\nend_s = 1.0\n"
            )),
            "disturbance[0].end_s"
        );
        assert_eq!(
            field_of(&format!(
                "{base}[[disturbance]]\naxis = \"yaw\"\nkind = \"step\"\namplitude_nm = nan\nstart_s = 0.0\nend_s = 1.0\n"
            )),
            "disturbance[0].amplitude_nm"
        );
    }

    #[test]
    fn toml_errors_say_what_is_wrong() {
        let missing = Scenario::from_toml("name = \"a\"\nload_kg = 0.0\n").unwrap_err();
        assert!(missing.to_string().contains("duration_s"), "{missing}");
        let bad_axis = Scenario::from_toml(
            "name = \"a\"\nduration_s = 1.0\nload_kg = 0.0\n[[disturbance]]\naxis = \"sideways\"\nkind = \"step\"\namplitude_nm = 1.0\nstart_s = 0.0\nend_s = 1.0\n",
        )
        .unwrap_err();
        assert!(bad_axis.to_string().contains("sideways"), "{bad_axis}");
        let unknown =
            Scenario::from_toml("name = \"a\"\nduration_s = 1.0\nload_kg = 0.0\nwind = 3\n")
                .unwrap_err();
        assert!(unknown.to_string().contains("wind"), "{unknown}");
        assert!(matches!(
            Scenario::load("no-such-scenario"),
            Err(ScenarioError::UnknownBuiltin(_))
        ));
    }
}
