//! Scenarios: what happens to the vehicle and when (interfaces.md, method.md).
//!
//! Scenario time counts from the end of the settling pre-roll: it is negative
//! while the vehicle settles in trimmed hover and 0 where the measured part
//! begins. Disturbances and the payload drop are given in scenario time.

use std::f64::consts::PI;
use std::path::Path;
use std::sync::Arc;

use nalgebra::Vector3;
use rand::SeedableRng as _;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution as _, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::autopilot::Controller;
use crate::sensors::GYRO_NOISE_DENSITY;

/// Default settling pre-roll (method.md): trimmed hover, not measured.
pub const DEFAULT_SETTLE_S: f64 = 20.0;

/// Why a scenario could not be loaded. `Field` names the offending field.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The cause is in the message, not also a `source()`, so an error chain prints it once.
    #[error("scenario file {path}: {error}")]
    Io { path: String, error: std::io::Error },
    #[error("scenario TOML: {0}")]
    Toml(String),
    #[error("scenario field `{field}`: {problem}")]
    Field { field: String, problem: String },
    #[error("`{0}` is neither a built-in scenario (sim1, sim2) nor a scenario file")]
    UnknownBuiltin(String),
}

/// What a disturbance term acts along: a torque about a body axis (N·m), or a force along a
/// horizontal world axis (N, the wind's drag on the vehicle, applied at the scenario's
/// `force_at_m`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Axis {
    Roll,
    Pitch,
    Yaw,
    North,
    East,
}

impl Axis {
    /// The name a scenario file gives the axis.
    pub fn name(self) -> &'static str {
        match self {
            Axis::Roll => "roll",
            Axis::Pitch => "pitch",
            Axis::Yaw => "yaw",
            Axis::North => "north",
            Axis::East => "east",
        }
    }

    /// Whether the term is a force (N) rather than a torque (N·m).
    pub fn is_force(self) -> bool {
        matches!(self, Axis::North | Axis::East)
    }

    /// The unit of the term's amplitude.
    pub fn unit(self) -> &'static str {
        if self.is_force() { "N" } else { "N·m" }
    }

    /// The component of the body-frame torque (roll, pitch, yaw) or of the world-frame force
    /// (north, east, down) the term adds to.
    fn index(self) -> usize {
        match self {
            Axis::Roll | Axis::North => 0,
            Axis::Pitch | Axis::East => 1,
            Axis::Yaw => 2,
        }
    }
}

/// The time profile of one disturbance term, active for `start_s <= t <= end_s`.
#[derive(Debug, Clone, PartialEq)]
pub enum Profile {
    /// `amplitude * sin(2π (t - start_s) / period_s)`.
    Sine { period_s: f64 },
    /// `amplitude` while active.
    Step,
    /// Band-limited random torque with RMS `amplitude`.
    Turbulence(Turbulence),
}

/// Seeded band-limited random torque, the realistic disturbance: white noise through a
/// first-order low-pass with corner `corner_hz` (a Gauss-Markov process, the shape of the
/// Dryden gust model's longitudinal spectrum, `S(f) ∝ 1 / (1 + (f / corner_hz)²)`), of unit
/// RMS, scaled by the disturbance's amplitude.
///
/// The process is drawn once, from `seed` alone, on its own time grid
/// ([`TURBULENCE_GRID_PER_CORNER`] points per `1 / corner_hz`), with the exact discretisation
/// of the filter and its stationary law at the first point, and read between grid points by
/// linear interpolation. So the torque at a given time is the same whatever rate the plant
/// samples it at, and the same seed gives the same torque on every machine (ChaCha8).
#[derive(Debug, Clone, PartialEq)]
pub struct Turbulence {
    pub corner_hz: f64,
    pub seed: u64,
    /// Grid spacing, s.
    grid_dt_s: f64,
    /// The unit-RMS process on the grid, from the disturbance's `start_s`.
    unit: Arc<[f64]>,
}

/// Grid points per `1 / corner_hz`: the interpolation then keeps ≥ 99 % of the variance.
pub const TURBULENCE_GRID_PER_CORNER: f64 = 100.0;

/// The most `[[disturbance]]` terms a scenario may have: the plant sums them all on every
/// 1 ms step, so a thousand cost it about as much as the rest of the step, and a million
/// would slow `aadc sim` a thousandfold and let `aadc-sitl` fall behind real time.
pub const MAX_DISTURBANCES: usize = 1000;

/// The largest gyro noise density a scenario may give, rad/s/√Hz: 300 times the built-in
/// figure, σ = 2 rad/s per sample at 400 Hz, already a vehicle no autopilot can hold.
pub const MAX_GYRO_NOISE_RAD_S_PER_RT_HZ: f64 = 0.1;

/// The farthest from the body's origin a force may act, m: no multirotor is larger.
pub const MAX_FORCE_ARM_M: f64 = 5.0;

/// The most grid points one turbulence term may take (8 bytes each).
const TURBULENCE_MAX_POINTS: usize = 4_000_000;

impl Turbulence {
    /// The process from `seed` covering `span_s` seconds from its start.
    fn new(corner_hz: f64, seed: u64, span_s: f64) -> Result<Self, String> {
        let grid_dt_s = 1.0 / (TURBULENCE_GRID_PER_CORNER * corner_hz);
        let points = (span_s.max(0.0) / grid_dt_s).ceil() + 2.0;
        if points > TURBULENCE_MAX_POINTS as f64 {
            return Err(format!(
                "{span_s} s of turbulence at corner_hz = {corner_hz} needs {points:.0} grid points \
                 (at most {TURBULENCE_MAX_POINTS}): shorten the term (end_s, duration_s) or lower corner_hz"
            ));
        }
        let a = (-2.0 * PI * corner_hz * grid_dt_s).exp();
        let b = (1.0 - a * a).sqrt();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut normal = || -> f64 { StandardNormal.sample(&mut rng) };
        let mut x = normal();
        let unit = (0..points as usize)
            .map(|_| {
                let now = x;
                x = a * x + b * normal();
                now
            })
            .collect();
        Ok(Self {
            corner_hz,
            seed,
            grid_dt_s,
            unit,
        })
    }

    /// The unit-RMS process `since_start_s` seconds after the term's start.
    fn unit_at(&self, since_start_s: f64) -> f64 {
        let x = (since_start_s / self.grid_dt_s).max(0.0);
        let last = self.unit.len() - 1;
        let i = (x.floor() as usize).min(last);
        if i == last {
            return self.unit[last];
        }
        let frac = x - i as f64;
        self.unit[i] + frac * (self.unit[i + 1] - self.unit[i])
    }
}

/// One disturbance term: a torque about a body axis or a force along a world axis.
#[derive(Debug, Clone, PartialEq)]
pub struct Disturbance {
    pub axis: Axis,
    pub profile: Profile,
    /// The sine's peak, the step's level, the turbulence's RMS, in the axis's unit
    /// ([`Axis::unit`]: N·m for a torque, N for a force).
    pub amplitude: f64,
    pub start_s: f64,
    pub end_s: f64,
}

impl Disturbance {
    /// The term at scenario time `t`, in the axis's unit.
    pub fn value(&self, t: f64) -> f64 {
        if !(self.start_s <= t && t <= self.end_s) {
            return 0.0;
        }
        match &self.profile {
            Profile::Step => self.amplitude,
            Profile::Sine { period_s } => {
                self.amplitude * (2.0 * PI * (t - self.start_s) / period_s).sin()
            }
            Profile::Turbulence(turbulence) => {
                self.amplitude * turbulence.unit_at(t - self.start_s)
            }
        }
    }

    /// A turbulence term: RMS `rms` (in the axis's unit), drawn from `seed`, covering
    /// `[start_s, end_s]` (but generated no further than `horizon_s`, the end of the scenario).
    pub fn turbulence(
        axis: Axis,
        rms: f64,
        corner_hz: f64,
        seed: u64,
        (start_s, end_s): (f64, f64),
        horizon_s: f64,
    ) -> Result<Self, String> {
        let span_s = end_s.min(horizon_s) - start_s;
        Ok(Self {
            axis,
            profile: Profile::Turbulence(Turbulence::new(corner_hz, seed, span_s)?),
            amplitude: rms,
            start_s,
            end_s,
        })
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
    /// Where the force terms act, m in the body frame from its origin (the bare vehicle's
    /// centre of mass): the centre of pressure of the vehicle's drag. Off the system's centre
    /// of mass (the arm and payload hang below the origin) a force also turns the vehicle.
    pub force_at_m: [f64; 3],
    /// The gyro's white-noise density, rad/s/√Hz ([`GYRO_NOISE_DENSITY`] unless the file
    /// says): a vibrating airframe's residual after the autopilot's filters is many times
    /// the sensor's own.
    pub gyro_noise_rad_s_per_rt_hz: f64,
    /// The autopilot cascade that flies the vehicle.
    pub controller: Controller,
    /// The simulated vehicle where it differs from the configuration's: the keys of a
    /// `[vehicle]` table, read by `aadc` as the configuration's `[vehicle]` keys (the daemon
    /// keeps the configuration's values: a model error).
    pub vehicle: Option<toml::Table>,
    /// The same for the arm's `[arm]` keys.
    pub arm: Option<toml::Table>,
}

/// The file format of interfaces.md, plus the `turbulence` kind.
#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct ScenarioFile {
    name: String,
    duration_s: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    settle_s: Option<f64>,
    load_kg: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    drop_load_at_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    controller: Option<Controller>,
    #[serde(default)]
    disturbance: Vec<DisturbanceFile>,
    #[serde(skip_serializing_if = "Option::is_none")]
    force_at_m: Option<[f64; 3]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    gyro_noise_rad_s_per_rt_hz: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    vehicle: Option<toml::Table>,
    #[serde(skip_serializing_if = "Option::is_none")]
    arm: Option<toml::Table>,
}

/// One `[[disturbance]]`: `amplitude_nm` for a sine (with `period_s`) or a step, `rms_nm`,
/// `corner_hz` and `seed` for turbulence; a force term (`axis = "north" | "east"`) takes
/// `amplitude_n` and `rms_n` instead.
#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct DisturbanceFile {
    axis: Axis,
    kind: Kind,
    #[serde(skip_serializing_if = "Option::is_none")]
    amplitude_nm: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    amplitude_n: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    period_s: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    rms_nm: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    rms_n: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    corner_hz: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    seed: Option<u64>,
    start_s: f64,
    end_s: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
enum Kind {
    Sine,
    Step,
    Turbulence,
}

impl Kind {
    fn as_str(self) -> &'static str {
        match self {
            Kind::Sine => "sine",
            Kind::Step => "step",
            Kind::Turbulence => "turbulence",
        }
    }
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

/// Why `name` cannot name a scenario, if it cannot: it becomes a file and a directory name
/// (`aadc sweep` writes `worst/01-NAME.toml` and `cases/NAME/`), so it must stay one path
/// component: not empty, no `/` or `\\`, no control characters, not `.` or `..`.
pub fn name_problem(name: &str) -> Option<String> {
    if name.trim().is_empty() {
        return Some("must not be empty".into());
    }
    if name.contains(['/', '\\'])
        || name.chars().any(char::is_control)
        || name == "."
        || name == ".."
    {
        return Some(format!(
            "`{}` is not a file name (no `/`, `\\`, control characters, `.` or `..`): the name becomes one",
            name.escape_default()
        ));
    }
    None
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
                force_at_m: [0.0; 3],
                gyro_noise_rad_s_per_rt_hz: GYRO_NOISE_DENSITY,
                controller: Controller::Paper,
                vehicle: None,
                arm: None,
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
                        amplitude: -0.6,
                        start_s: 10.0,
                        end_s: 25.0,
                    },
                    Disturbance {
                        axis: Axis::Pitch,
                        profile: Profile::Sine { period_s: 30.0 },
                        amplitude: 1.2,
                        start_s: 5.0,
                        end_s: 20.0,
                    },
                ],
                force_at_m: [0.0; 3],
                gyro_noise_rad_s_per_rt_hz: GYRO_NOISE_DENSITY,
                controller: Controller::Paper,
                vehicle: None,
                arm: None,
            }),
            _ => None,
        }
    }

    pub fn from_file(path: &Path) -> Result<Scenario, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|error| ScenarioError::Io {
            path: path.display().to_string(),
            error,
        })?;
        Scenario::from_toml(&text)
    }

    /// Parses and validates the TOML format of interfaces.md.
    pub fn from_toml(text: &str) -> Result<Scenario, ScenarioError> {
        let file: ScenarioFile =
            toml::from_str(text).map_err(|e| ScenarioError::Toml(e.to_string()))?;
        if let Some(problem) = name_problem(&file.name) {
            return Err(field_error("name", problem));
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
        if file.disturbance.len() > MAX_DISTURBANCES {
            return Err(field_error(
                "disturbance",
                format!(
                    "{} terms: at most {MAX_DISTURBANCES} (sum them into fewer, or split the scenario)",
                    file.disturbance.len()
                ),
            ));
        }
        let disturbances = file
            .disturbance
            .iter()
            .enumerate()
            .map(|(i, d)| d.validate(i, duration_s))
            .collect::<Result<Vec<_>, _>>()?;
        let force_at_m = file.force_at_m.unwrap_or_default();
        if let Some(x) = force_at_m
            .iter()
            .find(|x| !(x.is_finite() && x.abs() <= MAX_FORCE_ARM_M))
        {
            return Err(field_error(
                "force_at_m",
                format!(
                    "{x} is no point on the vehicle: each coordinate within ±{MAX_FORCE_ARM_M} m of the body's origin"
                ),
            ));
        }
        let gyro_noise_rad_s_per_rt_hz = file.gyro_noise_rad_s_per_rt_hz.map_or(
            Ok(GYRO_NOISE_DENSITY),
            |d| {
                let d = non_negative("gyro_noise_rad_s_per_rt_hz", d)?;
                if d > MAX_GYRO_NOISE_RAD_S_PER_RT_HZ {
                    return Err(field_error(
                        "gyro_noise_rad_s_per_rt_hz",
                        format!(
                            "{d} rad/s/√Hz is no gyro: at most {MAX_GYRO_NOISE_RAD_S_PER_RT_HZ} \
                             (the built-in {GYRO_NOISE_DENSITY} is a pessimistic sensor's)"
                        ),
                    ));
                }
                Ok(d)
            },
        )?;
        Ok(Scenario {
            name: file.name,
            duration_s,
            settle_s,
            load_kg,
            drop_load_at_s,
            disturbances,
            force_at_m,
            gyro_noise_rad_s_per_rt_hz,
            controller: file.controller.unwrap_or_default(),
            vehicle: file.vehicle,
            arm: file.arm,
        })
    }

    /// The disturbance torque on the body (N·m, body frame) at scenario time `t`;
    /// zero during the pre-roll. The force terms are not in it ([`Scenario::force`]).
    pub fn disturbance(&self, t: f64) -> Vector3<f64> {
        self.sum(t, false)
    }

    /// The disturbance force on the vehicle (N, world frame: north, east, down) at scenario
    /// time `t`, acting at `force_at_m`; zero during the pre-roll.
    pub fn force(&self, t: f64) -> Vector3<f64> {
        self.sum(t, true)
    }

    fn sum(&self, t: f64, forces: bool) -> Vector3<f64> {
        let mut total = Vector3::zeros();
        if t < 0.0 {
            return total;
        }
        for d in self
            .disturbances
            .iter()
            .filter(|d| d.axis.is_force() == forces)
        {
            total[d.axis.index()] += d.value(t);
        }
        total
    }

    /// Whether any term is a force.
    pub fn has_forces(&self) -> bool {
        self.disturbances.iter().any(|d| d.axis.is_force())
    }

    /// The scenario in the file format [`Scenario::from_toml`] reads back to the same scenario.
    pub fn to_toml(&self) -> String {
        let file = ScenarioFile {
            name: self.name.clone(),
            duration_s: self.duration_s,
            settle_s: Some(self.settle_s),
            load_kg: self.load_kg,
            drop_load_at_s: self.drop_load_at_s,
            controller: (self.controller != Controller::Paper).then_some(self.controller),
            disturbance: self.disturbances.iter().map(DisturbanceFile::of).collect(),
            force_at_m: (self.force_at_m != [0.0; 3]).then_some(self.force_at_m),
            gyro_noise_rad_s_per_rt_hz: (self.gyro_noise_rad_s_per_rt_hz != GYRO_NOISE_DENSITY)
                .then_some(self.gyro_noise_rad_s_per_rt_hz),
            vehicle: self.vehicle.clone(),
            arm: self.arm.clone(),
        };
        toml::to_string(&file).expect("a scenario always has a TOML form")
    }

    /// Whether the payload is still held at scenario time `t`.
    pub fn load_held(&self, t: f64) -> bool {
        self.drop_load_at_s.is_none_or(|drop| t < drop)
    }
}

/// A term's amplitude and RMS fields of one unit, as (key, value) pairs.
type LevelFields = [(&'static str, Option<f64>); 2];

impl DisturbanceFile {
    /// The amplitude and RMS fields in the axis's unit, and the two of the other unit, which
    /// the term must not have.
    fn unit_fields(&self) -> (LevelFields, LevelFields) {
        let torque = [("amplitude_nm", self.amplitude_nm), ("rms_nm", self.rms_nm)];
        let force = [("amplitude_n", self.amplitude_n), ("rms_n", self.rms_n)];
        if self.axis.is_force() {
            (force, torque)
        } else {
            (torque, force)
        }
    }

    /// `horizon_s`: the scenario's end, as far as a turbulence term is generated.
    fn validate(&self, i: usize, horizon_s: f64) -> Result<Disturbance, ScenarioError> {
        let name = |f: &str| format!("disturbance[{i}].{f}");
        let kind = self.kind.as_str();
        let required = |field: &str, v: Option<f64>| {
            v.ok_or_else(|| field_error(name(field), format!("required for kind = \"{kind}\"")))
        };
        let forbid = |field: &str, given: bool| {
            if given {
                Err(field_error(
                    name(field),
                    format!("not a field of kind = \"{kind}\""),
                ))
            } else {
                Ok(())
            }
        };
        let ([(amplitude_key, amplitude), (rms_key, rms)], other_unit) = self.unit_fields();
        for (key, value) in other_unit {
            if value.is_some() {
                let (what, unit) = if self.axis.is_force() {
                    ("a force", "amplitude_n / rms_n, in N")
                } else {
                    ("a torque", "amplitude_nm / rms_nm, in N·m")
                };
                return Err(field_error(
                    name(key),
                    format!("axis = \"{}\" is {what}: give {unit}", self.axis.name()),
                ));
            }
        }
        let start_s = finite(&name("start_s"), self.start_s)?;
        let end_s = finite(&name("end_s"), self.end_s)?;
        if end_s < start_s {
            return Err(field_error(
                name("end_s"),
                format!("{end_s} is before start_s = {start_s}"),
            ));
        }
        if self.kind != Kind::Sine {
            forbid("period_s", self.period_s.is_some())?;
        }
        if self.kind == Kind::Turbulence {
            forbid(amplitude_key, amplitude.is_some())?;
            let rms = non_negative(&name(rms_key), required(rms_key, rms)?)?;
            let corner_hz = positive(&name("corner_hz"), required("corner_hz", self.corner_hz)?)?;
            let seed = self
                .seed
                .ok_or_else(|| field_error(name("seed"), "required for kind = \"turbulence\""))?;
            return Disturbance::turbulence(
                self.axis,
                rms,
                corner_hz,
                seed,
                (start_s, end_s),
                horizon_s,
            )
            .map_err(|problem| field_error(name("corner_hz"), problem));
        }
        forbid(rms_key, rms.is_some())?;
        forbid("corner_hz", self.corner_hz.is_some())?;
        forbid("seed", self.seed.is_some())?;
        let amplitude = finite(&name(amplitude_key), required(amplitude_key, amplitude)?)?;
        let profile = match self.kind {
            Kind::Sine => Profile::Sine {
                period_s: positive(&name("period_s"), required("period_s", self.period_s)?)?,
            },
            _ => Profile::Step,
        };
        Ok(Disturbance {
            axis: self.axis,
            profile,
            amplitude,
            start_s,
            end_s,
        })
    }

    /// The file form of `d`.
    fn of(d: &Disturbance) -> Self {
        let (kind, period_s, corner_hz, seed) = match &d.profile {
            Profile::Sine { period_s } => (Kind::Sine, Some(*period_s), None, None),
            Profile::Step => (Kind::Step, None, None, None),
            Profile::Turbulence(t) => (Kind::Turbulence, None, Some(t.corner_hz), Some(t.seed)),
        };
        let turbulent = kind == Kind::Turbulence;
        let force = d.axis.is_force();
        let level = |turbulence: bool, is_force: bool| {
            (turbulent == turbulence && force == is_force).then_some(d.amplitude)
        };
        Self {
            axis: d.axis,
            kind,
            amplitude_nm: level(false, false),
            amplitude_n: level(false, true),
            period_s,
            rms_nm: level(true, false),
            rms_n: level(true, true),
            corner_hz,
            seed,
            start_s: d.start_s,
            end_s: d.end_s,
        }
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

    const GUSTY_TURBULENCE: &str = r#"
name = "turbulent"
duration_s = 2000.0
load_kg = 0.2
[[disturbance]]
axis = "roll"
kind = "turbulence"
rms_nm = 0.3
corner_hz = 0.5
seed = 42
start_s = 0.0
end_s = 2000.0
"#;

    fn turbulent() -> Scenario {
        Scenario::from_toml(GUSTY_TURBULENCE).unwrap()
    }

    /// Mean power at `f_hz` of `x` sampled at `rate_hz`: periodograms of 20 s segments by
    /// direct DFT at that one frequency (a whole number of cycles per segment), averaged.
    fn power_at(x: &[f64], rate_hz: f64, f_hz: f64) -> f64 {
        let seg = (20.0 * rate_hz) as usize;
        let segments: Vec<&[f64]> = x.chunks_exact(seg).collect();
        let total: f64 = segments
            .iter()
            .map(|s| {
                let (mut re, mut im) = (0.0, 0.0);
                for (k, v) in s.iter().enumerate() {
                    let phase = 2.0 * PI * f_hz * k as f64 / rate_hz;
                    re += v * phase.cos();
                    im += v * phase.sin();
                }
                (re * re + im * im) / seg as f64
            })
            .sum();
        total / segments.len() as f64
    }

    #[test]
    fn turbulence_has_its_rms_and_corner() {
        let s = turbulent();
        let rate_hz = 20.0;
        let x: Vec<f64> = (0..(2000.0 * rate_hz) as usize)
            .map(|k| s.disturbance(k as f64 / rate_hz)[0])
            .collect();
        let rms = (x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64).sqrt();
        assert!((rms - 0.3).abs() < 0.3 * 0.05, "RMS {rms}");
        let mean = x.iter().sum::<f64>() / x.len() as f64;
        assert!(mean.abs() < 0.03, "mean {mean}");
        // A first-order spectrum: flat well below the corner, half power at it, a hundredth
        // a decade above it.
        // Theory: 1/(1 + 0.01) at 0.05 Hz, 1/2 at 0.5 Hz, 1/101 at 5 Hz.
        let low = power_at(&x, rate_hz, 0.05);
        let at_corner = power_at(&x, rate_hz, 0.5) / low;
        let decade_above = power_at(&x, rate_hz, 5.0) / low;
        assert!((0.4..0.62).contains(&at_corner), "at corner {at_corner}");
        assert!(
            (0.005..0.015).contains(&decade_above),
            "a decade above {decade_above}"
        );
        // Pitch and yaw are untouched.
        assert_eq!(s.disturbance(100.0)[1], 0.0);
    }

    #[test]
    fn turbulence_is_its_seed_and_not_the_sample_rate() {
        let a = turbulent();
        let b = turbulent();
        let other =
            Scenario::from_toml(&GUSTY_TURBULENCE.replace("seed = 42", "seed = 43")).unwrap();
        // Same seed, same torque; another seed, another torque.
        let t = 123.4567;
        assert_eq!(a.disturbance(t), b.disturbance(t));
        assert_ne!(a.disturbance(t), other.disturbance(t));
        // Sampled at 1 kHz or 37 Hz, the coarse samples are the fine ones at the same times,
        // and the RMS over a stretch is the same.
        let rms = |rate_hz: f64| {
            let n = (200.0 * rate_hz) as usize;
            let sum: f64 = (0..n)
                .map(|k| a.disturbance(100.0 + k as f64 / rate_hz)[0].powi(2))
                .sum();
            (sum / n as f64).sqrt()
        };
        let (fine, coarse) = (rms(1000.0), rms(37.0));
        assert!((fine - coarse).abs() < 0.05 * fine, "{fine} vs {coarse}");
        // Continuous: no jump between neighbouring milliseconds bigger than the process allows.
        let jump = (0..10_000)
            .map(|k| {
                let t = 50.0 + k as f64 * 1e-3;
                (a.disturbance(t + 1e-3)[0] - a.disturbance(t)[0]).abs()
            })
            .fold(0.0, f64::max);
        assert!(jump < 0.1, "jump {jump}");
        // Off outside its window.
        let windowed =
            Scenario::from_toml(&GUSTY_TURBULENCE.replace("start_s = 0.0", "start_s = 10.0"))
                .unwrap();
        assert_eq!(windowed.disturbance(9.99)[0], 0.0);
        assert_ne!(windowed.disturbance(10.5)[0], 0.0);
    }

    #[test]
    fn scenarios_round_trip_through_toml() {
        for s in [
            Scenario::builtin("sim1").unwrap(),
            Scenario::builtin("sim2").unwrap(),
            Scenario::from_toml(EXAMPLE).unwrap(),
            turbulent(),
        ] {
            let text = s.to_toml();
            assert_eq!(Scenario::from_toml(&text).unwrap(), s, "{text}");
        }
        assert!(turbulent().to_toml().contains("kind = \"turbulence\""));
    }

    const WINDY: &str = r#"
name = "windy"
duration_s = 30.0
load_kg = 0.0
force_at_m = [0.0, 0.0, -0.05]
[[disturbance]]
axis = "north"
kind = "step"
amplitude_n = 2.5
start_s = 1.0
end_s = 20.0
[[disturbance]]
axis = "east"
kind = "turbulence"
rms_n = 1.0
corner_hz = 0.3
seed = 4
start_s = 0.0
end_s = 30.0
[[disturbance]]
axis = "roll"
kind = "step"
amplitude_nm = 0.2
start_s = 0.0
end_s = 30.0
"#;

    #[test]
    fn force_terms_are_forces_and_torque_terms_torques() {
        let s = Scenario::from_toml(WINDY).unwrap();
        assert_eq!(s.force_at_m, [0.0, 0.0, -0.05]);
        assert!(s.has_forces());
        assert_eq!(s.disturbance(5.0), Vector3::new(0.2, 0.0, 0.0));
        let f = s.force(5.0);
        assert_eq!((f.x, f.z), (2.5, 0.0));
        assert!(f.y != 0.0 && f.y.abs() < 6.0, "{f}");
        assert_eq!(s.force(25.0).x, 0.0);
        assert_eq!(s.force(-1.0), Vector3::zeros());
        let text = s.to_toml();
        assert!(
            text.contains("amplitude_n = 2.5") && text.contains("rms_n = 1.0"),
            "{text}"
        );
        assert_eq!(Scenario::from_toml(&text).unwrap(), s);
        assert!(!Scenario::builtin("sim2").unwrap().has_forces());
    }

    #[test]
    fn the_gyro_noise_is_the_built_in_sensors_unless_the_file_says() {
        let base = "name = \"a\"\nduration_s = 10.0\nload_kg = 0.0\n";
        let plain = Scenario::from_toml(base).unwrap();
        assert_eq!(plain.gyro_noise_rad_s_per_rt_hz, GYRO_NOISE_DENSITY);
        assert!(!plain.to_toml().contains("gyro_noise"));
        let noisy =
            Scenario::from_toml(&format!("{base}gyro_noise_rad_s_per_rt_hz = 0.003\n")).unwrap();
        assert_eq!(noisy.gyro_noise_rad_s_per_rt_hz, 0.003);
        assert_eq!(Scenario::from_toml(&noisy.to_toml()).unwrap(), noisy);
        for bad in ["-1e-4", "0.5", "inf"] {
            let text = format!("{base}gyro_noise_rad_s_per_rt_hz = {bad}\n");
            assert_eq!(field_of(&text), "gyro_noise_rad_s_per_rt_hz", "{bad}");
        }
    }

    #[test]
    fn a_force_term_takes_newtons_and_a_torque_term_newton_metres() {
        let term = |axis: &str, level: &str| {
            format!(
                "name = \"a\"\nduration_s = 10.0\nload_kg = 0.0\n[[disturbance]]\naxis = \"{axis}\"\n\
                 kind = \"step\"\n{level}\nstart_s = 0.0\nend_s = 1.0\n"
            )
        };
        let err = Scenario::from_toml(&term("east", "amplitude_nm = 1.0")).unwrap_err();
        assert!(
            err.to_string().contains("disturbance[0].amplitude_nm")
                && err.to_string().contains("give amplitude_n / rms_n, in N"),
            "{err}"
        );
        let err = Scenario::from_toml(&term("pitch", "amplitude_n = 1.0")).unwrap_err();
        assert!(
            err.to_string().contains("disturbance[0].amplitude_n`")
                && err.to_string().contains("is a torque"),
            "{err}"
        );
        assert_eq!(
            field_of(&term("north", "")),
            "disturbance[0].amplitude_n",
            "a force step needs its level"
        );
        for bad in ["[0.0, 0.0, 6.0]", "[nan, 0.0, 0.0]"] {
            let text =
                format!("name = \"a\"\nduration_s = 10.0\nload_kg = 0.0\nforce_at_m = {bad}\n");
            assert_eq!(field_of(&text), "force_at_m", "{bad}");
        }
    }

    #[test]
    fn the_controller_key_picks_the_cascade() {
        let base = "name = \"a\"\nduration_s = 10.0\nload_kg = 0.0\n";
        assert_eq!(
            Scenario::from_toml(base).unwrap().controller,
            Controller::Paper
        );
        for c in Controller::ALL {
            let s = Scenario::from_toml(&format!("{base}controller = \"{c}\"\n")).unwrap();
            assert_eq!(s.controller, c);
            let mut with_terms = turbulent();
            with_terms.controller = c;
            assert_eq!(
                Scenario::from_toml(&with_terms.to_toml()).unwrap(),
                with_terms
            );
        }
        let err = Scenario::from_toml(&format!("{base}controller = \"betaflight\"\n"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("controller") && err.contains("px4"), "{err}");
    }

    #[test]
    fn turbulence_fields_are_checked() {
        let base = "name = \"a\"\nduration_s = 10.0\nload_kg = 0.0\n[[disturbance]]\naxis = \"pitch\"\nstart_s = 0.0\nend_s = 10.0\n";
        let with = |extra: &str| format!("{base}{extra}");
        assert_eq!(
            field_of(&with("kind = \"turbulence\"\ncorner_hz = 1.0\nseed = 1\n")),
            "disturbance[0].rms_nm"
        );
        assert_eq!(
            field_of(&with(
                "kind = \"turbulence\"\nrms_nm = 0.2\ncorner_hz = 0.0\nseed = 1\n"
            )),
            "disturbance[0].corner_hz"
        );
        assert_eq!(
            field_of(&with(
                "kind = \"turbulence\"\nrms_nm = 0.2\ncorner_hz = 1.0\n"
            )),
            "disturbance[0].seed"
        );
        assert_eq!(
            field_of(&with(
                "kind = \"turbulence\"\namplitude_nm = 0.2\nrms_nm = 0.2\ncorner_hz = 1.0\nseed = 1\n"
            )),
            "disturbance[0].amplitude_nm"
        );
        assert_eq!(
            field_of(&with("kind = \"step\"\namplitude_nm = 0.2\nseed = 1\n")),
            "disturbance[0].seed"
        );
        // A term that would need gigabytes says so instead of allocating them.
        let huge = "name = \"a\"\nduration_s = 1e7\nload_kg = 0.0\n[[disturbance]]\naxis = \"pitch\"\nkind = \"turbulence\"\nrms_nm = 0.2\ncorner_hz = 5.0\nseed = 1\nstart_s = 0.0\nend_s = 1e7\n";
        let err = Scenario::from_toml(huge).unwrap_err().to_string();
        assert!(err.contains("grid points"), "{err}");
    }
}
