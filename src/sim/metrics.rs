//! The figures of merit of one run (`metrics.json`) and of a pair of runs (`comparison.json`),
//! over the measured part of a trace: scenario time 0 to `duration_s`, after the pre-roll.

use serde::{Deserialize, Serialize};

use super::Mode;
use super::trace::TraceRow;

/// The rotor constants that turn a speed into a drag torque: `k_m · k_f · Ω²`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RotorDrag {
    /// Thrust coefficient `k_f`, N/(rad/s)².
    pub thrust_coeff: f64,
    /// Drag torque per unit thrust `k_m`, m.
    pub torque_per_thrust_m: f64,
}

impl Default for RotorDrag {
    /// The paper vehicle's rotors (method.md).
    fn default() -> Self {
        Self {
            thrust_coeff: 8.54858e-6,
            torque_per_thrust_m: 0.016,
        }
    }
}

impl RotorDrag {
    /// Mechanical power a rotor spends against its drag at `speed`, W.
    fn power_w(&self, speed_rad_s: f64) -> f64 {
        self.torque_per_thrust_m * self.thrust_coeff * speed_rad_s * speed_rad_s * speed_rad_s.abs()
    }
}

/// `metrics.json` of one run, field names as interfaces.md fixes them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    pub scenario: String,
    pub mode: String,
    pub duration_s: f64,
    pub max_horizontal_offset_m: f64,
    pub rms_horizontal_offset_m: f64,
    pub max_tilt_deg: f64,
    pub rms_tilt_deg: f64,
    /// Time mean of the norm of the propellers' roll/pitch torque.
    pub mean_abs_control_torque_nm: f64,
    /// Time mean of the mean of the rotor speeds.
    pub mean_motor_speed_rad_s: f64,
    pub max_motor_speed_rad_s: f64,
    /// ∫ Σ rotor drag torque × speed dt.
    pub rotor_energy_j: f64,
    /// Peak |yaw rate| (body r), rad/s: far above a hover's, the vehicle lost yaw control.
    #[serde(default)]
    pub max_yaw_rate_rad_s: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub solver_median_us: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub solver_p99_us: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub solver_max_us: Option<f64>,
}

/// Why no metrics could be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MetricsError {
    #[error("the trace has no samples between scenario time 0 and {duration_s} s")]
    EmptyWindow { duration_s: f64 },
    #[error("trace row at t = {t_s} s holds a non-finite {what}")]
    NonFinite { t_s: f64, what: &'static str },
}

/// Where the measured part of a run starts and ends; rows outside are pre-roll or overrun.
fn measured(rows: &[TraceRow], duration_s: f64) -> Vec<&TraceRow> {
    const EDGE_S: f64 = 1e-9;
    rows.iter()
        .filter(|r| r.t_s >= -EDGE_S && r.t_s <= duration_s + EDGE_S)
        .collect()
}

/// Trapezoidal integral of `f` over the rows' times.
fn integral(rows: &[&TraceRow], f: impl Fn(&TraceRow) -> f64) -> f64 {
    rows.windows(2)
        .map(|w| 0.5 * (f(w[0]) + f(w[1])) * (w[1].t_s - w[0].t_s))
        .sum()
}

/// Time mean of `f`; a single sample is its own mean.
fn time_mean(rows: &[&TraceRow], f: impl Fn(&TraceRow) -> f64) -> f64 {
    let span = rows[rows.len() - 1].t_s - rows[0].t_s;
    if span > 0.0 {
        integral(rows, f) / span
    } else {
        f(rows[0])
    }
}

fn max_of(rows: &[&TraceRow], f: impl Fn(&TraceRow) -> f64) -> f64 {
    rows.iter().map(|r| f(r)).fold(f64::NEG_INFINITY, f64::max)
}

fn check_finite(rows: &[&TraceRow]) -> Result<(), MetricsError> {
    for r in rows {
        let groups: [(&'static str, &[f64]); 5] = [
            ("time", std::slice::from_ref(&r.t_s)),
            ("position", &r.position_m),
            ("attitude", &r.attitude_rad),
            ("motor speed", r.motor_speeds()),
            ("control torque", &r.control_torque_nm),
        ];
        if let Some((what, _)) = groups
            .iter()
            .find(|(_, v)| v.iter().any(|x| !x.is_finite()))
        {
            return Err(MetricsError::NonFinite { t_s: r.t_s, what });
        }
    }
    Ok(())
}

impl Metrics {
    /// The figures of merit of a run of `scenario` in `mode` lasting `duration_s` measured
    /// seconds. `solve_times` are `(scenario time s, solve µs)` of every solve; only those in
    /// the measured part count, and only `aadc` runs report them.
    pub fn from_trace(
        scenario: &str,
        mode: Mode,
        duration_s: f64,
        rows: &[TraceRow],
        solve_times: &[(f64, f64)],
        rotors: RotorDrag,
    ) -> Result<Self, MetricsError> {
        let m = measured(rows, duration_s);
        if m.is_empty() {
            return Err(MetricsError::EmptyWindow { duration_s });
        }
        check_finite(&m)?;
        let offset_sq = |r: &TraceRow| r.horizontal_offset_m().powi(2);
        let tilt_sq = |r: &TraceRow| r.tilt_rad().powi(2);
        let mean_speed = |r: &TraceRow| {
            let w = r.motor_speeds();
            w.iter().sum::<f64>() / w.len().max(1) as f64
        };
        let drag_power = |r: &TraceRow| r.motor_speeds().iter().map(|&w| rotors.power_w(w)).sum();
        let stats = match mode {
            Mode::Aadc => crate::postflight::summary::solve_time_stats(
                solve_times
                    .iter()
                    .filter(|(t, _)| *t >= 0.0 && *t <= duration_s)
                    .map(|&(_, us)| us)
                    .collect(),
            ),
            Mode::NoSwing => None,
        };
        Ok(Self {
            scenario: scenario.to_string(),
            mode: mode.as_str().to_string(),
            duration_s,
            max_horizontal_offset_m: max_of(&m, TraceRow::horizontal_offset_m),
            rms_horizontal_offset_m: time_mean(&m, offset_sq).sqrt(),
            max_tilt_deg: max_of(&m, TraceRow::tilt_rad).to_degrees(),
            rms_tilt_deg: time_mean(&m, tilt_sq).sqrt().to_degrees(),
            mean_abs_control_torque_nm: time_mean(&m, TraceRow::control_torque_norm_nm),
            mean_motor_speed_rad_s: time_mean(&m, mean_speed),
            max_motor_speed_rad_s: max_of(&m, |r| {
                r.motor_speeds()
                    .iter()
                    .copied()
                    .fold(f64::NEG_INFINITY, f64::max)
            }),
            rotor_energy_j: integral(&m, drag_power),
            max_yaw_rate_rad_s: max_of(&m, |r| r.rates_rad_s[2].abs()),
            solver_median_us: stats.map(|s| s.0),
            solver_p99_us: stats.map(|s| s.1),
            solver_max_us: stats.map(|s| s.2),
        })
    }
}

/// The figures of merit a comparison takes the ratio of, with their units, in
/// `metrics.json` order.
pub const COMPARED: [(&str, &str); 8] = [
    ("max_horizontal_offset_m", "m"),
    ("rms_horizontal_offset_m", "m"),
    ("max_tilt_deg", "deg"),
    ("rms_tilt_deg", "deg"),
    ("mean_abs_control_torque_nm", "N·m"),
    ("mean_motor_speed_rad_s", "rad/s"),
    ("max_motor_speed_rad_s", "rad/s"),
    ("rotor_energy_j", "J"),
];

impl Metrics {
    /// The compared figures, in [`COMPARED`] order.
    pub fn compared(&self) -> [f64; 8] {
        [
            self.max_horizontal_offset_m,
            self.rms_horizontal_offset_m,
            self.max_tilt_deg,
            self.rms_tilt_deg,
            self.mean_abs_control_torque_nm,
            self.mean_motor_speed_rad_s,
            self.max_motor_speed_rad_s,
            self.rotor_energy_j,
        ]
    }

    /// The compared figure named `field` (a [`COMPARED`] name).
    pub fn figure(&self, field: &str) -> Option<f64> {
        COMPARED
            .iter()
            .position(|(name, _)| *name == field)
            .map(|i| self.compared()[i])
    }
}

/// `comparison.json`: each figure of [`COMPARED`] as the ratio aadc / no-swing, under the
/// figure's own name; `null` where the no-swing figure is zero.
#[derive(Debug, Clone, PartialEq)]
pub struct Comparison {
    pub scenario: String,
    /// In [`COMPARED`] order.
    pub ratios: [Option<f64>; 8],
}

fn ratio(aadc: f64, no_swing: f64) -> Option<f64> {
    let r = aadc / no_swing;
    r.is_finite().then_some(r)
}

impl Comparison {
    pub fn new(no_swing: &Metrics, aadc: &Metrics) -> Self {
        let (a, n) = (aadc.compared(), no_swing.compared());
        Self {
            scenario: aadc.scenario.clone(),
            ratios: std::array::from_fn(|i| ratio(a[i], n[i])),
        }
    }

    /// The ratio of the figure named `field`; `None` if undefined or not compared.
    pub fn ratio(&self, field: &str) -> Option<f64> {
        COMPARED
            .iter()
            .position(|(name, _)| *name == field)
            .and_then(|i| self.ratios[i])
    }
}

impl Serialize for Comparison {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut map = serializer.serialize_map(Some(1 + COMPARED.len()))?;
        map.serialize_entry("scenario", &self.scenario)?;
        for ((name, _), r) in COMPARED.iter().zip(&self.ratios) {
            map.serialize_entry(name, r)?;
        }
        map.end()
    }
}

impl<'de> Deserialize<'de> for Comparison {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        struct Raw {
            scenario: String,
            #[serde(flatten)]
            ratios: std::collections::HashMap<String, Option<f64>>,
        }
        let mut raw = Raw::deserialize(deserializer)?;
        let mut ratios = [None; 8];
        for ((name, _), r) in COMPARED.iter().zip(&mut ratios) {
            *r = raw
                .ratios
                .remove(*name)
                .ok_or_else(|| serde::de::Error::missing_field(name))?;
        }
        Ok(Self {
            scenario: raw.scenario,
            ratios,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::super::trace::tests::still_row;
    use super::*;

    fn close(a: f64, b: f64) {
        assert!((a - b).abs() <= 1e-9 * b.abs().max(1.0), "{a} != {b}");
    }

    /// Rows every 0.5 s from -1 to 2 s: x = t, y = 0 in the measured part; a large offset in
    /// the pre-roll that must not count.
    fn ramp_trace() -> Vec<TraceRow> {
        (-2..=4)
            .map(|k| {
                let t = 0.5 * f64::from(k);
                let mut r = still_row(t);
                r.position_m = if t < 0.0 {
                    [9.0, 9.0, 0.0]
                } else {
                    [t, 0.0, -1.0]
                };
                r
            })
            .collect()
    }

    fn no_swing_ramp() -> Metrics {
        let rows = ramp_trace();
        Metrics::from_trace("t", Mode::NoSwing, 2.0, &rows, &[], RotorDrag::default()).unwrap()
    }

    #[test]
    fn offsets_count_only_the_measured_part() {
        let m = no_swing_ramp();
        close(m.max_horizontal_offset_m, 2.0);
        // Trapezoid of t² on 0, 0.5, .. 2: 0.25·(0 + 2·(0.25 + 1 + 2.25) + 4)·0.5 = 2.75 over 2 s.
        close(m.rms_horizontal_offset_m, (2.75f64 / 2.0).sqrt());
        assert_eq!(m.solver_median_us, None);
    }

    #[test]
    fn tilt_torque_speed_and_energy_by_hand() {
        let rows: Vec<TraceRow> = [0.0, 1.0, 2.0]
            .iter()
            .map(|&t| {
                let mut r = still_row(t);
                r.attitude_rad = [0.1 * t, 0.0, 0.0];
                r.control_torque_nm = [3.0 * t, 4.0 * t];
                r.motor_rad_s = [
                    400.0,
                    400.0,
                    400.0,
                    400.0,
                    400.0,
                    400.0 + 100.0 * t,
                    0.0,
                    0.0,
                ];
                // A turn the wrong way at t = 1: the peak counts by its size.
                r.rates_rad_s = [9.0, 9.0, if t == 1.0 { -4.0 } else { 1.0 }];
                r
            })
            .collect();
        let rotors = RotorDrag {
            thrust_coeff: 1e-5,
            torque_per_thrust_m: 0.02,
        };
        let m = Metrics::from_trace("t", Mode::NoSwing, 2.0, &rows, &[], rotors).unwrap();
        close(m.max_tilt_deg, 0.2f64.to_degrees());
        // Trapezoid of (0.1 t)² on 0, 1, 2: (0 + 2·0.01 + 0.04)/2 = 0.03 over 2 s.
        close(m.rms_tilt_deg, 0.015f64.sqrt().to_degrees());
        // |τ| = 5 t; its mean over 0..2 is 5.
        close(m.mean_abs_control_torque_nm, 5.0);
        // Mean speed 400 + 100 t / 6; time mean 400 + 100/6.
        close(m.mean_motor_speed_rad_s, 400.0 + 100.0 / 6.0);
        close(m.max_motor_speed_rad_s, 600.0);
        close(m.max_yaw_rate_rad_s, 4.0);
        let p = |w: f64| 0.02 * 1e-5 * w * w * w;
        let power = |t: f64| 5.0 * p(400.0) + p(400.0 + 100.0 * t);
        close(
            m.rotor_energy_j,
            0.5 * (power(0.0) + power(1.0)) + 0.5 * (power(1.0) + power(2.0)),
        );
    }

    #[test]
    fn solver_statistics_for_aadc_runs_only() {
        let rows = ramp_trace();
        // 100 solves in the window (1..=100 µs) and one huge in the pre-roll that must not count.
        let mut times: Vec<(f64, f64)> = (1..=100)
            .map(|k| (0.01 * f64::from(k), f64::from(k)))
            .collect();
        times.push((-0.5, 1e6));
        let m =
            Metrics::from_trace("t", Mode::Aadc, 2.0, &rows, &times, RotorDrag::default()).unwrap();
        assert_eq!(m.solver_median_us, Some(50.5));
        assert_eq!(m.solver_p99_us, Some(99.0));
        assert_eq!(m.solver_max_us, Some(100.0));
        let json = serde_json::to_value(&m).unwrap();
        assert_eq!(json["mode"], "aadc");
        assert!(json.get("solver_p99_us").is_some());
        let ns = Metrics::from_trace("t", Mode::NoSwing, 2.0, &rows, &times, RotorDrag::default())
            .unwrap();
        assert!(
            serde_json::to_value(&ns)
                .unwrap()
                .get("solver_p99_us")
                .is_none()
        );
    }

    #[test]
    fn empty_window_and_nan_are_errors() {
        let pre_roll_only = vec![still_row(-1.0), still_row(-0.5)];
        assert_eq!(
            Metrics::from_trace(
                "t",
                Mode::Aadc,
                1.0,
                &pre_roll_only,
                &[],
                RotorDrag::default()
            ),
            Err(MetricsError::EmptyWindow { duration_s: 1.0 })
        );
        let mut bad = ramp_trace();
        bad[4].attitude_rad[1] = f64::NAN;
        let err =
            Metrics::from_trace("t", Mode::Aadc, 2.0, &bad, &[], RotorDrag::default()).unwrap_err();
        assert_eq!(
            err,
            MetricsError::NonFinite {
                t_s: 1.0,
                what: "attitude"
            }
        );
    }

    #[test]
    fn comparison_is_aadc_over_no_swing() {
        let base = no_swing_ramp();
        let mut better = base.clone();
        better.mode = "aadc".into();
        better.max_horizontal_offset_m *= 0.25;
        better.rotor_energy_j = 3.0;
        let c = Comparison::new(&base, &better);
        close(c.ratio("max_horizontal_offset_m").unwrap(), 0.25);
        close(c.ratio("rms_horizontal_offset_m").unwrap(), 1.0);
        // The still rows have no torque and no rotor speed: ratios of zero are undefined.
        assert_eq!(c.ratio("mean_abs_control_torque_nm"), None);
        assert_eq!(c.ratio("rotor_energy_j"), None);
        let json = serde_json::to_value(&c).unwrap();
        assert!(json["rotor_energy_j"].is_null());
        assert_eq!(json["scenario"], "t");
        close(json["max_horizontal_offset_m"].as_f64().unwrap(), 0.25);
        assert_eq!(json.as_object().unwrap().len(), 9);
        assert_eq!(serde_json::from_value::<Comparison>(json).unwrap(), c);
    }
}
