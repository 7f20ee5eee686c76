//! The families of random scenarios `aadc sweep` draws from: what a campaign means by "random".
//!
//! A family is a set of ranges (TOML, every key optional, the built-in `random` family's value
//! by default). Scenario `i` of a campaign with seed `S` is drawn from its own seed,
//! [`case_seed`]`(S, i)`, alone, so a case is the same whatever the campaign's size, its shard
//! or the number of threads, and its scenario file re-runs it exactly.
//!
//! A scenario of the family (all draws uniform and independent):
//! - `duration_s` measured after `settle_s` of trimmed hover;
//! - `disturbances` terms (an integer in the range), each on an axis of `axes` and of a kind
//!   of `kinds` (a list: repeat an entry to weight it);
//!   - `sine`: amplitude magnitude in `amplitude_nm`, random sign, period in `period_s`;
//!   - `step`: level magnitude in `amplitude_nm`, random sign;
//!   - `turbulence`: RMS in `rms_nm`, corner in `corner_hz`, its own seed;
//!   - on a force axis (`north`, `east`: the wind's drag, acting at `force_at_m`) the same
//!     with `amplitude_n` and `rms_n`, in N;
//!   - active from a start uniform in `[0, duration_s − min_active_s]` to an end uniform in
//!     `[start + min_active_s, duration_s]`;
//! - a payload of `payload_kg` (a list); with a payload, with probability `drop_probability`
//!   the gripper opens at a time in `drop_at_s`;
//! - model errors, the simulated vehicle differing from the daemon's configuration (the
//!   scenario's `[vehicle]` and `[arm]` tables, see `sim::vehicle::truth_config`), each off at
//!   0: every link's mass scaled by `1 + e` with `e` in `±link_mass_error`, the rotor
//!   thrust constant by `1 + e` with `e` in `±rotor_constant_error`, every coordinate of every
//!   link's centre of mass moved by up to `±com_error_m`. They are drawn from the case seed's
//!   second ChaCha stream, so they never shift the first stream's draws: each case's
//!   disturbances and payload are the same with the model errors on and off.

use rand::{Rng as _, SeedableRng as _};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use sitl::autopilot::Controller;
use sitl::scenario::{Axis, Disturbance, Profile, Scenario};

use crate::config::Config;

/// A disturbance kind a family may draw.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Kind {
    Sine,
    Step,
    Turbulence,
}

/// The ranges a family draws from; see the module docs for how each is used.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Family {
    /// The family's name: the drawn scenarios are named `{name}-{seed}-{index}`.
    pub name: String,
    pub duration_s: f64,
    pub settle_s: f64,
    /// Fewest and most terms (inclusive).
    pub disturbances: [u32; 2],
    pub axes: Vec<Axis>,
    pub kinds: Vec<Kind>,
    /// Magnitude of a sine's peak or a step's level, N·m.
    pub amplitude_nm: [f64; 2],
    pub period_s: [f64; 2],
    /// A turbulence term's RMS, N·m.
    pub rms_nm: [f64; 2],
    /// A force term's sine peak or step level, N.
    pub amplitude_n: [f64; 2],
    /// A force term's turbulence RMS, N.
    pub rms_n: [f64; 2],
    /// Where the force terms act, m from the body's origin in the body frame.
    pub force_at_m: [f64; 3],
    pub corner_hz: [f64; 2],
    /// The shortest a term is active.
    pub min_active_s: f64,
    pub payload_kg: Vec<f64>,
    /// Probability that a payload is released during the flight.
    pub drop_probability: f64,
    pub drop_at_s: [f64; 2],
    /// Cases whose no-swing peak horizontal offset is below this (nothing for the swing to
    /// win, e.g. yaw alone) are counted but left out of the statistics.
    pub min_no_swing_offset_m: f64,
    /// Largest relative error of each link's mass (0.2: ±20 %).
    pub link_mass_error: f64,
    /// Largest relative error of the rotor thrust constant (0.1: ±10 %).
    pub rotor_constant_error: f64,
    /// Largest error of each coordinate of each link's centre of mass, m.
    pub com_error_m: f64,
}

impl Default for Family {
    /// `random`: 1-4 sines (periods 4-30 s) and steps on roll, pitch and yaw, up to 0.8 N·m
    /// each; payload 0, 0.2 or 0.4 kg, dropped in a third of the flights that carry one.
    fn default() -> Self {
        Self {
            name: "random".into(),
            duration_s: 30.0,
            settle_s: 20.0,
            disturbances: [1, 4],
            axes: vec![Axis::Roll, Axis::Pitch, Axis::Yaw],
            kinds: vec![Kind::Sine, Kind::Step],
            amplitude_nm: [0.1, 0.8],
            period_s: [4.0, 30.0],
            rms_nm: [0.05, 0.3],
            amplitude_n: [0.5, 4.0],
            rms_n: [0.3, 2.0],
            force_at_m: [0.0; 3],
            corner_hz: [0.1, 1.0],
            min_active_s: 3.0,
            payload_kg: vec![0.0, 0.2, 0.4],
            drop_probability: 1.0 / 3.0,
            drop_at_s: [5.0, 25.0],
            min_no_swing_offset_m: 0.005,
            link_mass_error: 0.0,
            rotor_constant_error: 0.0,
            com_error_m: 0.0,
        }
    }
}

/// The built-in families' names, for `--family NAME`.
pub const PRESETS: [&str; 3] = ["random", "turbulence", "wind"];

impl Family {
    /// A built-in family: `random` (the default); `turbulence`: 1-3 turbulence terms on
    /// roll, pitch and yaw (RMS 0.05-0.3 N·m, corner 0.1-1 Hz), each on for at least 10 s,
    /// with the same payloads and drops; `wind`: 1-3 horizontal forces at the body's origin
    /// (the bare vehicle's centre of mass), north or east, sines and steps of 0.5-4 N and
    /// turbulence of 0.3-2 N RMS, the same payloads and drops: the wind's drag, which the
    /// autopilot answers by tilting, and which turns the vehicle too, the arm's mass hanging
    /// below the origin.
    pub fn preset(name: &str) -> Option<Family> {
        match name {
            "random" => Some(Family::default()),
            "turbulence" => Some(Family {
                name: "turbulence".into(),
                disturbances: [1, 3],
                kinds: vec![Kind::Turbulence],
                min_active_s: 10.0,
                ..Family::default()
            }),
            "wind" => Some(Family {
                name: "wind".into(),
                disturbances: [1, 3],
                axes: vec![Axis::North, Axis::East],
                kinds: vec![Kind::Sine, Kind::Step, Kind::Turbulence],
                ..Family::default()
            }),
            _ => None,
        }
    }

    /// A family from TOML; keys left out keep the `random` family's values.
    pub fn from_toml(text: &str, origin: &str) -> anyhow::Result<Family> {
        let family: Family = toml::from_str(text)
            .map_err(|e| anyhow::anyhow!("family {origin}: {}", e.to_string().trim_end()))?;
        if let Some(d) = crate::toml_arrays::dropped_values(text, &family) {
            anyhow::bail!(
                "family {origin}: `{}`: expected {}, got {}",
                d.key,
                d.expected(),
                d.got()
            );
        }
        family
            .check()
            .map_err(|e| anyhow::anyhow!("family {origin}: {e}"))?;
        Ok(family)
    }

    /// The family as TOML, every key written.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a family always has a TOML form")
    }

    /// Every range ordered and within what a scenario accepts.
    pub fn check(&self) -> anyhow::Result<()> {
        let range = |key: &str, [lo, hi]: [f64; 2], min: f64| -> anyhow::Result<()> {
            anyhow::ensure!(
                lo.is_finite() && hi.is_finite() && min <= lo && lo <= hi,
                "`{key}` = [{lo}, {hi}]: expected [low, high] with {min} <= low <= high"
            );
            Ok(())
        };
        if let Some(problem) = sitl::scenario::name_problem(&self.name) {
            anyhow::bail!("`name`: {problem}");
        }
        anyhow::ensure!(
            self.duration_s.is_finite() && self.duration_s > 0.0,
            "`duration_s` = {}: expected > 0",
            self.duration_s
        );
        anyhow::ensure!(
            self.settle_s.is_finite() && self.settle_s >= 0.0,
            "`settle_s` = {}: expected >= 0",
            self.settle_s
        );
        crate::sim::runner::check_flight_span(self.settle_s, self.duration_s)?;
        let [lo, hi] = self.disturbances;
        anyhow::ensure!(
            lo <= hi,
            "`disturbances` = [{lo}, {hi}]: expected [fewest, most]"
        );
        anyhow::ensure!(
            hi as usize <= sitl::scenario::MAX_DISTURBANCES,
            "`disturbances` = [{lo}, {hi}]: a scenario has at most {} terms",
            sitl::scenario::MAX_DISTURBANCES
        );
        anyhow::ensure!(
            hi == 0 || (!self.axes.is_empty() && !self.kinds.is_empty()),
            "`axes` and `kinds` must not be empty when the family draws disturbances"
        );
        range("amplitude_nm", self.amplitude_nm, 0.0)?;
        range("period_s", self.period_s, f64::MIN_POSITIVE)?;
        range("rms_nm", self.rms_nm, 0.0)?;
        range("amplitude_n", self.amplitude_n, 0.0)?;
        range("rms_n", self.rms_n, 0.0)?;
        anyhow::ensure!(
            self.force_at_m
                .iter()
                .all(|x| x.is_finite() && x.abs() <= sitl::scenario::MAX_FORCE_ARM_M),
            "`force_at_m` = {:?}: expected each coordinate within ±{} m",
            self.force_at_m,
            sitl::scenario::MAX_FORCE_ARM_M
        );
        range("corner_hz", self.corner_hz, f64::MIN_POSITIVE)?;
        anyhow::ensure!(
            self.min_active_s.is_finite()
                && self.min_active_s >= 0.0
                && self.min_active_s <= self.duration_s,
            "`min_active_s` = {}: expected within [0, duration_s = {}]",
            self.min_active_s,
            self.duration_s
        );
        anyhow::ensure!(
            !self.payload_kg.is_empty()
                && self.payload_kg.iter().all(|m| m.is_finite() && *m >= 0.0),
            "`payload_kg` = {:?}: expected a non-empty list of masses >= 0",
            self.payload_kg
        );
        anyhow::ensure!(
            (0.0..=1.0).contains(&self.drop_probability),
            "`drop_probability` = {}: expected within [0, 1]",
            self.drop_probability
        );
        range("drop_at_s", self.drop_at_s, 0.0)?;
        anyhow::ensure!(
            self.drop_probability == 0.0 || self.drop_at_s[1] <= self.duration_s,
            "`drop_at_s` = {:?} ends after duration_s = {}",
            self.drop_at_s,
            self.duration_s
        );
        anyhow::ensure!(
            self.min_no_swing_offset_m.is_finite() && self.min_no_swing_offset_m >= 0.0,
            "`min_no_swing_offset_m` = {}: expected >= 0",
            self.min_no_swing_offset_m
        );
        for (key, value, most) in [
            ("link_mass_error", self.link_mass_error, 0.9),
            ("rotor_constant_error", self.rotor_constant_error, 0.9),
            ("com_error_m", self.com_error_m, 0.1),
        ] {
            anyhow::ensure!(
                value.is_finite() && (0.0..=most).contains(&value),
                "`{key}` = {value}: expected within [0, {most}]"
            );
        }
        Ok(())
    }

    /// Whether the family draws model errors.
    pub fn draws_model_errors(&self) -> bool {
        self.link_mass_error > 0.0 || self.rotor_constant_error > 0.0 || self.com_error_m > 0.0
    }

    /// Scenario `index` of the campaign with its model errors drawn around `config` (the
    /// daemon's), as the scenario's `[vehicle]` and `[arm]` tables.
    pub fn draw_with_model(&self, campaign_seed: u64, index: usize, config: &Config) -> Scenario {
        let mut scenario = self.draw(campaign_seed, index);
        if !self.draws_model_errors() {
            return scenario;
        }
        let mut rng = ChaCha8Rng::seed_from_u64(case_seed(campaign_seed, index));
        rng.set_stream(1);
        let mut spread = |e: f64| uniform(&mut rng, [-e, e]);
        let mut links = config.arm.links;
        for link in &mut links {
            link.mass_kg *= 1.0 + spread(self.link_mass_error);
            for c in &mut link.com_m {
                *c += spread(self.com_error_m);
            }
        }
        let k_f = config.vehicle.rotor_thrust_coeff * (1.0 + spread(self.rotor_constant_error));
        let table = |pairs: Vec<(&str, toml::Value)>| -> toml::Table {
            pairs.into_iter().map(|(k, v)| (k.to_string(), v)).collect()
        };
        scenario.vehicle = Some(table(vec![("rotor_thrust_coeff", toml::Value::Float(k_f))]));
        scenario.arm = Some(table(vec![(
            "links",
            toml::Value::try_from(links).expect("links have a TOML form"),
        )]));
        scenario
    }

    /// Scenario `index` of the campaign with seed `campaign_seed`.
    pub fn draw(&self, campaign_seed: u64, index: usize) -> Scenario {
        let seed = case_seed(campaign_seed, index);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let duration_s = self.duration_s;
        let terms = rng.random_range(self.disturbances[0]..=self.disturbances[1]);
        let disturbances = (0..terms)
            .map(|_| self.draw_term(&mut rng))
            .collect::<Vec<_>>();
        let load_kg = self.payload_kg[rng.random_range(0..self.payload_kg.len())];
        let drops = load_kg > 0.0 && rng.random_bool(self.drop_probability);
        let drop_load_at_s = drops.then(|| uniform(&mut rng, self.drop_at_s));
        Scenario {
            name: format!("{}-{campaign_seed}-{index}", self.name),
            duration_s,
            settle_s: self.settle_s,
            load_kg,
            drop_load_at_s,
            disturbances,
            force_at_m: self.force_at_m,
            controller: Controller::default(),
            vehicle: None,
            arm: None,
        }
    }

    fn draw_term(&self, rng: &mut ChaCha8Rng) -> Disturbance {
        let axis = self.axes[rng.random_range(0..self.axes.len())];
        let kind = self.kinds[rng.random_range(0..self.kinds.len())];
        let start_s = uniform(rng, [0.0, self.duration_s - self.min_active_s]);
        let end_s = uniform(rng, [start_s + self.min_active_s, self.duration_s]);
        let signed = |rng: &mut ChaCha8Rng, range| {
            let magnitude = uniform(rng, range);
            if rng.random_bool(0.5) {
                magnitude
            } else {
                -magnitude
            }
        };
        let (amplitude_range, rms_range) = if axis.is_force() {
            (self.amplitude_n, self.rms_n)
        } else {
            (self.amplitude_nm, self.rms_nm)
        };
        match kind {
            Kind::Sine => {
                let amplitude = signed(rng, amplitude_range);
                Disturbance {
                    axis,
                    profile: Profile::Sine {
                        period_s: uniform(rng, self.period_s),
                    },
                    amplitude,
                    start_s,
                    end_s,
                }
            }
            Kind::Step => Disturbance {
                axis,
                profile: Profile::Step,
                amplitude: signed(rng, amplitude_range),
                start_s,
                end_s,
            },
            Kind::Turbulence => {
                let rms = uniform(rng, rms_range);
                let corner_hz = uniform(rng, self.corner_hz);
                let seed = rng.random::<u64>() >> 1;
                Disturbance::turbulence(
                    axis,
                    rms,
                    corner_hz,
                    seed,
                    (start_s, end_s),
                    self.duration_s,
                )
                .unwrap_or_else(|e| panic!("a checked family draws valid turbulence: {e}"))
            }
        }
    }
}

/// Uniform in `[lo, hi]` (`lo` when the range is empty).
fn uniform(rng: &mut ChaCha8Rng, [lo, hi]: [f64; 2]) -> f64 {
    if hi > lo {
        rng.random_range(lo..=hi)
    } else {
        lo
    }
}

/// The seed case `index` of a campaign is drawn from: SplitMix64 of the pair, below 2⁶³ so a
/// TOML integer holds it.
pub fn case_seed(campaign_seed: u64, index: usize) -> u64 {
    let mut z = campaign_seed
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(index as u64)
        .wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    (z ^ (z >> 31)) >> 1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_stay_in_the_family() {
        let f = Family::default();
        let mut drops = 0;
        let mut counts = [0usize; 5];
        for i in 0..400 {
            let s = f.draw(7, i);
            assert_eq!(s.name, format!("random-7-{i}"));
            assert_eq!((s.duration_s, s.settle_s), (30.0, 20.0));
            assert!([0.0, 0.2, 0.4].contains(&s.load_kg));
            counts[s.disturbances.len()] += 1;
            if let Some(t) = s.drop_load_at_s {
                assert!(s.load_kg > 0.0 && (5.0..=25.0).contains(&t));
                drops += 1;
            }
            for d in &s.disturbances {
                assert!((0.1..=0.8).contains(&d.amplitude.abs()), "{d:?}");
                assert!(d.start_s >= 0.0 && d.end_s <= 30.0);
                assert!(d.end_s - d.start_s >= 3.0 - 1e-12);
                match d.profile {
                    Profile::Sine { period_s } => assert!((4.0..=30.0).contains(&period_s)),
                    Profile::Step => {}
                    Profile::Turbulence(_) => panic!("the random family draws no turbulence"),
                }
            }
            // Every drawn scenario is one the file format takes back unchanged.
            assert_eq!(Scenario::from_toml(&s.to_toml()).unwrap(), s);
        }
        assert_eq!(counts[0], 0);
        assert!(counts[1..].iter().all(|&c| c > 60), "{counts:?}");
        // A third of the two thirds with a payload.
        assert!((50..130).contains(&drops), "{drops}");
    }

    #[test]
    fn the_wind_family_draws_forces_only() {
        let f = Family::preset("wind").unwrap();
        let (mut sines, mut steps, mut gusts) = (0, 0, 0);
        for i in 0..200 {
            let s = f.draw(3, i);
            assert!(!s.disturbances.is_empty() && s.disturbances.len() <= 3);
            assert_eq!(s.disturbance(10.0), nalgebra::Vector3::zeros());
            for d in &s.disturbances {
                assert!(d.axis.is_force(), "{d:?}");
                match d.profile {
                    Profile::Sine { .. } => sines += 1,
                    Profile::Step => steps += 1,
                    Profile::Turbulence(_) => gusts += 1,
                }
                let range = if matches!(d.profile, Profile::Turbulence(_)) {
                    0.3..=2.0
                } else {
                    0.5..=4.0
                };
                assert!(range.contains(&d.amplitude.abs()), "{d:?}");
            }
            assert_eq!(Scenario::from_toml(&s.to_toml()).unwrap(), s);
        }
        assert!(
            sines > 50 && steps > 50 && gusts > 50,
            "{sines} {steps} {gusts}"
        );
    }

    #[test]
    fn a_case_is_its_seed_and_index_alone() {
        let f = Family::preset("turbulence").unwrap();
        assert_eq!(f.draw(3, 11), f.draw(3, 11));
        assert_ne!(f.draw(3, 11), f.draw(3, 12));
        assert_ne!(f.draw(3, 11).disturbances, f.draw(4, 11).disturbances);
        let s = f.draw(3, 11);
        assert!(
            s.disturbances
                .iter()
                .all(|d| matches!(d.profile, Profile::Turbulence(_)))
        );
        assert_eq!(Scenario::from_toml(&s.to_toml()).unwrap(), s);
        assert!(case_seed(u64::MAX, usize::MAX) < 1 << 63);
    }

    #[test]
    fn model_errors_stay_in_their_ranges_and_leave_the_rest_alone() {
        let config = Config::default();
        let plain = Family::default();
        assert_eq!(plain.draw_with_model(5, 3, &config), plain.draw(5, 3));
        let f = Family {
            link_mass_error: 0.2,
            rotor_constant_error: 0.1,
            com_error_m: 0.01,
            ..Family::default()
        };
        let mut k_f_seen = Vec::new();
        for i in 0..50 {
            let s = f.draw_with_model(5, i, &config);
            let bare = plain.draw(5, i);
            assert_eq!(s.disturbances, bare.disturbances);
            assert_eq!(
                (s.load_kg, s.drop_load_at_s),
                (bare.load_kg, bare.drop_load_at_s)
            );
            // The tables are what the simulated vehicle is built from, and survive the file.
            let truth = crate::sim::vehicle::truth_config(&config, &s).unwrap();
            assert_eq!(Scenario::from_toml(&s.to_toml()).unwrap(), s);
            let k = truth.vehicle.rotor_thrust_coeff / config.vehicle.rotor_thrust_coeff;
            assert!((0.9..=1.1).contains(&k), "{k}");
            k_f_seen.push(k);
            for (t, c) in truth.arm.links.iter().zip(&config.arm.links) {
                let m = t.mass_kg / c.mass_kg;
                assert!((0.8..=1.2).contains(&m), "{m}");
                for (a, b) in t.com_m.iter().zip(&c.com_m) {
                    assert!((a - b).abs() <= 0.01 + 1e-15, "{a} {b}");
                }
                assert_eq!(t.inertia_kg_m2, c.inertia_kg_m2);
            }
            assert_eq!(truth.vehicle.mass_kg, config.vehicle.mass_kg);
        }
        // Spread over the range, not one value.
        let (lo, hi) = k_f_seen
            .iter()
            .fold((f64::MAX, f64::MIN), |(l, h), &k| (l.min(k), h.max(k)));
        assert!(lo < 0.94 && hi > 1.06, "{lo} {hi}");
        let err = |text: &str| Family::from_toml(text, "bad.toml").unwrap_err().to_string();
        assert!(err("link_mass_error = -0.1\n").contains("`link_mass_error`"));
        assert!(err("com_error_m = 0.5\n").contains("`com_error_m`"));
    }

    #[test]
    fn family_files_override_and_are_checked() {
        let f = Family::from_toml(
            "name = \"gusts\"\nkinds = [\"turbulence\", \"step\"]\nduration_s = 12.0\ndrop_at_s = [2.0, 10.0]\n",
            "gusts.toml",
        )
        .unwrap();
        assert_eq!(f.name, "gusts");
        assert_eq!(f.period_s, [4.0, 30.0]);
        assert_eq!(Family::from_toml(&f.to_toml(), "round trip").unwrap(), f);
        let err = |text: &str| Family::from_toml(text, "bad.toml").unwrap_err().to_string();
        assert!(err("period_s = [30.0, 4.0]\n").contains("`period_s`"));
        assert!(err("wind = 3\n").contains("wind"));
        assert!(err("duration_s = 10.0\n").contains("`drop_at_s`"));
        assert!(err("payload_kg = []\n").contains("`payload_kg`"));
        assert!(err("amplitude_nm = [-0.5, 0.5]\n").contains("`amplitude_nm`"));
        assert!(err("kinds = [\"gust\"]\n").contains("gust"));
        // Absurd sizes are refused before anything flies, by the rules a scenario's obey.
        let e = err("duration_s = 1e9\ndrop_probability = 0.0\n");
        assert!(e.contains("at most 3600 s"), "{e}");
        let e = err("disturbances = [1, 1000000]\n");
        assert!(e.contains("at most 1000 terms"), "{e}");
        // The name becomes the cases' file names.
        let e = err("name = \"../../x\"\n");
        assert!(e.contains("`name`") && e.contains("not a file name"), "{e}");
    }
}
