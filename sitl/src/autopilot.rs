//! The autopilot: one of three cascades holding a hover setpoint, and the allocation of
//! thrust and torque to six rotor speeds. It knows the body's mass and inertia, not the arm:
//! the arm is a disturbance to it, as on a real vehicle.
//!
//! The cascades (the SITL's "controller personalities", interfaces.md):
//! - [`paper`]: the paper's nominal controller (eqs 18-27), the default, the one the paper's
//!   figures were made with;
//! - [`px4`]: PX4's multicopter position, attitude and rate controllers with their default
//!   parameters;
//! - [`ardupilot`]: ArduPilot Copter's AC_PosControl, AC_AttitudeControl (input shaping) and
//!   AC_PID rate loops with their default parameters.
//!
//! All three answer the same calls ([`Autopilot`]): an update at the control rate, and the
//! steady output and the trim for the hover equilibrium the flight starts in. Each names its
//! own four trim unknowns (the integrators that hold the vehicle still, and for the paper the
//! yaw at which its attitude law is at rest).

pub mod ardupilot;
pub mod filter;
pub use autopilot_params::gain_scale;
pub mod paper;
pub mod px4;
#[cfg(test)]
mod step_tests;

use nalgebra::{Matrix4, Rotation3, SMatrix, UnitQuaternion, Vector4};
use serde::{Deserialize, Serialize};

use crate::arm::{M3, V3};
use crate::rotors::{MAX_ROTORS, PerRotor, RotorParams};

pub use paper::Gains;

/// Which cascade flies the vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Controller {
    /// The paper's nominal controller (eqs 18-27).
    #[default]
    Paper,
    /// PX4's mc_pos_control, mc_att_control and mc_rate_control.
    Px4,
    /// ArduPilot Copter's AC_PosControl, AC_AttitudeControl and AC_PID.
    #[serde(rename = "ardupilot")]
    ArduPilot,
}

impl Controller {
    pub const ALL: [Controller; 3] = [Controller::Paper, Controller::Px4, Controller::ArduPilot];

    pub fn as_str(self) -> &'static str {
        match self {
            Controller::Paper => "paper",
            Controller::Px4 => "px4",
            Controller::ArduPilot => "ardupilot",
        }
    }

    /// The cascade's parameters at their defaults, under its project's names and units.
    pub fn default_tuning(self) -> Vec<(&'static str, f64)> {
        AutopilotParams::default().with_controller(self).tuning()
    }

    /// The rate the cascade's innermost loop runs at, Hz: the paper's 250 Hz; PX4's rate loop
    /// at the gyro rate (`IMU_GYRO_RATEMAX` = 400 Hz by default); ArduPilot's main loop
    /// (`SCHED_LOOP_RATE` = 400 Hz), which runs all of Copter's controllers.
    pub fn rate_hz(self) -> f64 {
        match self {
            Controller::Paper => 250.0,
            Controller::Px4 => px4::RATE_LOOP_HZ,
            Controller::ArduPilot => ardupilot::LOOP_HZ,
        }
    }
}

impl std::fmt::Display for Controller {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for Controller {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Controller::ALL
            .into_iter()
            .find(|c| c.as_str() == s)
            .ok_or_else(|| format!("unknown controller `{s}` (paper, px4 or ardupilot)"))
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct AutopilotParams {
    /// Which cascade flies.
    pub controller: Controller,
    /// The paper controller's gains (the other cascades carry their projects' defaults).
    pub gains: Gains,
    /// Vehicle mass the controller assumes (`m_s`), kg.
    pub mass: f64,
    /// Body inertia the controller assumes (`I_b`), kg·m².
    pub inertia: M3,
    pub gravity: f64,
    /// Control rate, Hz: the rate of the cascade's innermost loop.
    pub rate_hz: f64,
    /// Time constant of the paper controller's filters on the differentiated ω_d and ω_r, s.
    pub filter_tau_s: f64,
    pub rotors: RotorParams,
    /// The PX4 cascade's parameters (its defaults unless set).
    pub px4: px4::Px4Params,
    /// The ArduPilot cascade's parameters (its defaults unless set).
    pub ardupilot: ardupilot::ArduPilotParams,
}

impl Default for AutopilotParams {
    fn default() -> Self {
        AutopilotParams {
            controller: Controller::Paper,
            gains: Gains::default(),
            mass: 2.65 + 0.702 + 0.4,
            inertia: M3::from_diagonal(&V3::new(0.067, 0.067, 0.127)),
            gravity: 9.81,
            rate_hz: Controller::Paper.rate_hz(),
            filter_tau_s: 0.01,
            rotors: RotorParams::default(),
            px4: px4::Px4Params::default(),
            ardupilot: ardupilot::ArduPilotParams::default(),
        }
    }
}

impl AutopilotParams {
    /// The same vehicle flown by `controller`, at that cascade's rate.
    pub fn with_controller(self, controller: Controller) -> AutopilotParams {
        AutopilotParams {
            controller,
            rate_hz: controller.rate_hz(),
            ..self
        }
    }

    /// The flying cascade's parameters under its project's names and units, as the SITL
    /// serves them over MAVLink (none for the paper's controller).
    pub fn tuning(&self) -> Vec<(&'static str, f64)> {
        match self.controller {
            Controller::Paper => vec![],
            Controller::Px4 => self.px4.named(),
            Controller::ArduPilot => self.ardupilot.named(),
        }
    }

    /// Sets one of the flying cascade's parameters by its project's name and units.
    pub fn set_tuning(&mut self, name: &str, value: f64) -> Result<(), String> {
        match self.controller {
            Controller::Paper => Err(format!(
                "{name}: the paper's controller has no autopilot parameters"
            )),
            Controller::Px4 => self.px4.set(name, value),
            Controller::ArduPilot => self.ardupilot.set(name, value),
        }
    }

    /// The frame as the mixers see it, with the inertia the autopilot assumes.
    pub fn frame(&self) -> gain_scale::Frame {
        gain_scale::Frame {
            positions: self.rotors.positions[..self.rotors.used()].to_vec(),
            spin: self.rotors.spin[..self.rotors.used()].to_vec(),
            rotor_max_n: self.rotors.thrust(self.rotors.max_speed),
            k_m: self.rotors.k_m,
            inertia: self.inertia.diagonal(),
        }
    }

    /// The collective thrust of all rotors at full speed, N.
    fn max_collective_n(&self) -> f64 {
        self.rotors.used() as f64 * self.rotors.thrust(self.rotors.max_speed)
    }

    /// The hover thrust as a fraction of the maximum (PX4's `MPC_THR_HOVER`, ArduPilot's
    /// `MOT_THST_HOVER`), for the mass the autopilot assumes: what both projects' hover
    /// estimators converge to when that mass is right.
    fn hover_thrust(&self) -> f64 {
        self.mass * self.gravity / self.max_collective_n()
    }
}

/// What the autopilot's estimator provides (NED, body rates from the gyro).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    pub position: V3,
    pub velocity: V3,
    pub attitude: UnitQuaternion<f64>,
    pub gyro: V3,
    /// Inertial acceleration of the body (NED), m/s²: the estimator's, from the accelerometer.
    pub accel: V3,
}

impl Measurement {
    /// Still at `position` with `attitude`.
    pub fn still(position: V3, attitude: UnitQuaternion<f64>) -> Measurement {
        Measurement {
            position,
            velocity: V3::zeros(),
            attitude,
            gyro: V3::zeros(),
            accel: V3::zeros(),
        }
    }
}

/// Hover setpoint: position (NED) and yaw.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Setpoint {
    pub position: V3,
    pub yaw: f64,
}

/// One control update's result.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Output {
    /// Commanded collective thrust, N.
    pub thrust: f64,
    /// Commanded torque, N·m (body).
    pub torque: V3,
    /// Rotor speed commands after allocation and saturation, rad/s.
    pub rotor_cmd: PerRotor,
    /// Whether allocation had to give up some of the demand.
    pub saturated: bool,
}

/// The cascade that flies, behind one set of calls. The paper's stays unboxed: it is the
/// default and the one the sweeps fly most.
#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)]
pub enum Autopilot {
    Paper(paper::Paper),
    Px4(Box<px4::Px4>),
    ArduPilot(Box<ardupilot::ArduPilot>),
}

impl Autopilot {
    /// The cascade `params.controller` names.
    pub fn new(params: AutopilotParams, setpoint: Setpoint) -> Autopilot {
        match params.controller {
            Controller::Paper => Autopilot::Paper(paper::Paper::new(params, setpoint)),
            Controller::Px4 => Autopilot::Px4(Box::new(px4::Px4::new(params, setpoint))),
            Controller::ArduPilot => {
                Autopilot::ArduPilot(Box::new(ardupilot::ArduPilot::new(params, setpoint)))
            }
        }
    }

    pub fn controller(&self) -> Controller {
        self.params().controller
    }

    pub fn params(&self) -> &AutopilotParams {
        match self {
            Autopilot::Paper(a) => a.params(),
            Autopilot::Px4(a) => a.params(),
            Autopilot::ArduPilot(a) => a.params(),
        }
    }

    pub fn setpoint(&self) -> &Setpoint {
        match self {
            Autopilot::Paper(a) => a.setpoint(),
            Autopilot::Px4(a) => a.setpoint(),
            Autopilot::ArduPilot(a) => a.setpoint(),
        }
    }

    pub fn output(&self) -> &Output {
        match self {
            Autopilot::Paper(a) => a.output(),
            Autopilot::Px4(a) => a.output(),
            Autopilot::ArduPilot(a) => a.output(),
        }
    }

    /// The integrator that holds a static torque on the body: the paper's position integral
    /// (it tilts R_d), PX4's and ArduPilot's rate-loop integrators (normalised torque).
    pub fn integral(&self) -> V3 {
        match self {
            Autopilot::Paper(a) => a.integral(),
            Autopilot::Px4(a) => a.rate_integral(),
            Autopilot::ArduPilot(a) => a.rate_integral(),
        }
    }

    /// One control update at time `t` (s).
    pub fn update(&mut self, t: f64, m: &Measurement) -> &Output {
        match self {
            Autopilot::Paper(a) => a.update(t, m),
            Autopilot::Px4(a) => a.update(t, m),
            Autopilot::ArduPilot(a) => a.update(t, m),
        }
    }

    /// The yaw offset from the setpoint's at which the vehicle hovers for trim unknowns `x`:
    /// the paper's fourth unknown; the others hold the setpoint's yaw with their yaw-rate
    /// integrator.
    pub fn trim_yaw(&self, x: &Vector4<f64>) -> f64 {
        match self {
            Autopilot::Paper(_) => x[3],
            _ => 0.0,
        }
    }

    /// The output in steady state (no rate of change anywhere) for trim unknowns `x`: the
    /// paper's position integral and yaw offset; PX4's vertical velocity integral and rate
    /// integrals; ArduPilot's vertical acceleration integral and rate integrals.
    pub fn steady_output(&self, m: &Measurement, x: &Vector4<f64>) -> Output {
        match self {
            Autopilot::Paper(a) => a.steady_output(m, &x.xyz()),
            Autopilot::Px4(a) => a.steady_output(m, x),
            Autopilot::ArduPilot(a) => a.steady_output(m, x),
        }
    }

    /// Starts in trim: the integrators from `x`, every filter at rest for `m`, the next
    /// update's history at `t`.
    pub fn set_trim(&mut self, t: f64, m: &Measurement, x: &Vector4<f64>) {
        match self {
            Autopilot::Paper(a) => a.set_trim(t, m, x.xyz()),
            Autopilot::Px4(a) => a.set_trim(t, m, x),
            Autopilot::ArduPilot(a) => a.set_trim(t, m, x),
        }
    }
}

/// A personality's parameter table (name, field, project units per SI unit) as names and
/// values in the project's units.
fn named_values(table: Vec<(&'static str, &mut f64, f64)>) -> Vec<(&'static str, f64)> {
    table
        .into_iter()
        .map(|(name, field, unit)| (name, *field * unit))
        .collect()
}

/// Sets the entry `name` of a personality's parameter table (name, field, project units per
/// SI unit) to `value` in the project's units: a finite value, not negative (every gain,
/// limit, rate and cutoff the personalities carry is one).
fn set_named(
    table: Vec<(&'static str, &mut f64, f64)>,
    project: &str,
    name: &str,
    value: f64,
) -> Result<(), String> {
    let Some((_, field, unit)) = table.into_iter().find(|(n, _, _)| *n == name) else {
        return Err(format!(
            "{name} is not a parameter of the SITL's {project} cascade"
        ));
    };
    if !(value.is_finite() && value >= 0.0) {
        return Err(format!("{name} = {value}: expected a finite value >= 0"));
    }
    *field = value / unit;
    Ok(())
}

/// The quaternion of an orthonormal matrix (closed form, no iteration).
fn quaternion_of(r: &M3) -> UnitQuaternion<f64> {
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r))
}

/// Which way allocation fell short of the torque demanded on each axis: what PX4's
/// `saturation_status` and ArduPilot's `limit.roll/pitch/yaw` flags tell the rate loops.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Shortfall {
    /// The axis could not get as much positive torque as asked.
    positive: [bool; 3],
    /// The axis could not get as much negative torque as asked.
    negative: [bool; 3],
}

impl Shortfall {
    fn of(rotors: &RotorParams, out: &Output) -> Shortfall {
        let mut s = Shortfall::default();
        if !out.saturated {
            return s;
        }
        let (_, achieved) = rotors.wrench(&out.rotor_cmd);
        for i in 0..3 {
            let tol = 1e-6 * (1.0 + out.torque[i].abs());
            s.positive[i] = achieved[i] < out.torque[i] - tol;
            s.negative[i] = achieved[i] > out.torque[i] + tol;
        }
        s
    }

    fn any(&self, i: usize) -> bool {
        self.positive[i] || self.negative[i]
    }
}

/// Thrust-and-torque to rotor-speed allocation for a rotor set.
#[derive(Debug, Clone)]
struct Mixer {
    /// Pseudo-inverse of the effectiveness matrix (thrust, τx, τy, τz) ← rotor thrusts.
    pinv: SMatrix<f64, MAX_ROTORS, 4>,
    max_thrust: f64,
    k_f: f64,
    /// Rotors in use (the others are never commanded).
    count: usize,
}

impl Mixer {
    fn new(rotors: &RotorParams) -> Mixer {
        let mut a = SMatrix::<f64, 4, MAX_ROTORS>::zeros();
        for i in 0..rotors.used() {
            let r = &rotors.positions[i];
            a[(0, i)] = 1.0;
            a[(1, i)] = -r.y;
            a[(2, i)] = r.x;
            a[(3, i)] = rotors.spin[i] * rotors.k_m;
        }
        let aat: Matrix4<f64> = a * a.transpose();
        let inv = aat.try_inverse().unwrap_or_else(Matrix4::zeros);
        Mixer {
            pinv: a.transpose() * inv,
            max_thrust: rotors.thrust(rotors.max_speed),
            k_f: rotors.k_f,
            count: rotors.used(),
        }
    }

    /// Keeps roll/pitch first, then collective thrust, then yaw, as PX4's
    /// mixers do when the motors saturate.
    fn allocate(&self, thrust: f64, torque: &V3) -> Output {
        let part = |v: Vector4<f64>| -> PerRotor { (self.pinv * v).into() };
        let thrust_in = if thrust.is_finite() {
            thrust.max(0.0)
        } else {
            0.0
        };
        let tau = if torque.iter().all(|x| x.is_finite()) {
            *torque
        } else {
            V3::zeros()
        };
        let collective = part(Vector4::new(thrust_in, 0.0, 0.0, 0.0));
        let mut rp = part(Vector4::new(0.0, tau.x, tau.y, 0.0));
        let yaw = part(Vector4::new(0.0, 0.0, 0.0, tau.z));
        let fmax = self.max_thrust;
        let mut saturated = false;

        let count = self.count;
        let spread = |v: &PerRotor| {
            let (lo, hi) = v[..count]
                .iter()
                .fold((f64::MAX, f64::MIN), |(lo, hi), &x| (lo.min(x), hi.max(x)));
            (lo, hi)
        };
        let (lo, hi) = spread(&rp);
        if hi - lo > fmax {
            let k = fmax / (hi - lo);
            rp = rp.map(|x| x * k);
            saturated = true;
        }
        let mut base: PerRotor = std::array::from_fn(|i| collective[i] + rp[i]);
        let (lo, hi) = spread(&base);
        let shift = if lo < 0.0 {
            -lo
        } else if hi > fmax {
            fmax - hi
        } else {
            0.0
        };
        if shift != 0.0 {
            saturated = true;
            base = base.map(|x| x + shift);
        }
        let mut k_yaw: f64 = 1.0;
        for i in 0..count {
            let room = if yaw[i] > 0.0 {
                (fmax - base[i]) / yaw[i]
            } else if yaw[i] < 0.0 {
                base[i] / -yaw[i]
            } else {
                f64::INFINITY
            };
            k_yaw = k_yaw.min(room.max(0.0));
        }
        if k_yaw < 1.0 {
            saturated = true;
        }
        let rotor_cmd = std::array::from_fn(|i| {
            if i >= count {
                return 0.0;
            }
            let f = (base[i] + k_yaw * yaw[i]).clamp(0.0, fmax);
            (f / self.k_f).sqrt()
        });
        Output {
            thrust: thrust_in,
            torque: tau,
            rotor_cmd,
            saturated,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn personality_parameters_carry_their_projects_names_and_units() {
        let px4 = Controller::Px4.default_tuning();
        let ap = Controller::ArduPilot.default_tuning();
        assert!(Controller::Paper.default_tuning().is_empty());
        let value = |t: &[(&str, f64)], name: &str| {
            t.iter()
                .find(|(n, _)| *n == name)
                .unwrap_or_else(|| panic!("no {name}"))
                .1
        };
        // The defaults as each project's parameter reference lists them (degrees, cm/s²,
        // centidegrees).
        for (name, expected) in [
            ("MC_ROLLRATE_MAX", 220.0),
            ("MC_YAWRATE_MAX", 200.0),
            ("MPC_TILTMAX_AIR", 45.0),
            ("MC_PR_INT_LIM", 0.3),
            ("MC_PITCHRATE_I", 0.2),
            ("MPC_XY_VEL_P_ACC", 1.8),
            ("IMU_DGYRO_CUTOFF", 20.0),
        ] {
            assert!((value(&px4, name) - expected).abs() < 1e-9, "{name}");
        }
        for (name, expected) in [
            ("ANGLE_MAX", 3000.0),
            ("WPNAV_ACCEL", 250.0),
            ("PSC_VELXY_IMAX", 1000.0),
            ("ATC_ACCEL_R_MAX", 110000.0),
            ("ATC_ACCEL_Y_MAX", 27000.0),
            ("ATC_RAT_PIT_IMAX", 0.5),
            ("ATC_RAT_YAW_FLTE", 2.5),
        ] {
            assert!((value(&ap, name) - expected).abs() < 1e-6, "{name}");
        }
        for (controller, table) in [(Controller::Px4, &px4), (Controller::ArduPilot, &ap)] {
            let mut names: Vec<&str> = table.iter().map(|(n, _)| *n).collect();
            assert!(names.iter().all(|n| n.len() <= 16), "{names:?}");
            names.sort();
            names.dedup();
            assert_eq!(names.len(), table.len(), "a name twice");
            // Every entry is its own field: setting one moves only it.
            for (name, v) in table.iter() {
                let mut p = AutopilotParams::default().with_controller(controller);
                p.set_tuning(name, v * 1.5 + 1.0).unwrap();
                for (other, w) in p.tuning() {
                    let want = if other == *name {
                        v * 1.5 + 1.0
                    } else {
                        value(table, other)
                    };
                    assert!(
                        (w - want).abs() < 1e-9 * (1.0 + want.abs()),
                        "{name}: {other}"
                    );
                }
            }
        }
        let mut p = AutopilotParams::default().with_controller(Controller::Px4);
        p.set_tuning("MC_PR_INT_LIM", 0.15).unwrap();
        assert_eq!(p.px4.mc_rate_int_lim.y, 0.15);
        p.set_tuning("MC_ROLLRATE_MAX", 90.0).unwrap();
        assert!((p.px4.mc_rate_max.x - 0.5 * std::f64::consts::PI).abs() < 1e-12);
        let err = p.set_tuning("ATC_RAT_PIT_IMAX", 0.2).unwrap_err();
        assert!(
            err.contains("ATC_RAT_PIT_IMAX") && err.contains("PX4"),
            "{err}"
        );
        let err = p.set_tuning("MC_PR_INT_LIM", -0.1).unwrap_err();
        assert!(err.contains(">= 0"), "{err}");
        assert!(p.set_tuning("MC_PR_INT_LIM", f64::NAN).is_err());
        let mut paper = AutopilotParams::default();
        assert!(paper.set_tuning("MC_PR_INT_LIM", 0.1).is_err());
    }

    #[test]
    fn allocation_reproduces_thrust_and_torque_when_feasible() {
        let p = AutopilotParams::default();
        let mixer = Mixer::new(&p.rotors);
        let tau = V3::new(0.8, -1.2, 0.1);
        let out = mixer.allocate(36.8, &tau);
        assert!(!out.saturated);
        let (f, t) = p.rotors.wrench(&out.rotor_cmd);
        assert!((-f.z - 36.8).abs() < 1e-9);
        assert!((t - tau).norm() < 1e-9, "{t}");
    }

    #[test]
    fn allocation_saturates_yaw_before_roll_and_pitch() {
        let p = AutopilotParams::default();
        let mixer = Mixer::new(&p.rotors);
        let tau = V3::new(2.0, -1.0, 3.0);
        let out = mixer.allocate(60.0, &tau);
        assert!(out.saturated);
        assert!(
            out.rotor_cmd
                .iter()
                .all(|&w| (0.0..=1100.0 + 1e-9).contains(&w))
        );
        let (_, t) = p.rotors.wrench(&out.rotor_cmd);
        assert!((t.x - 2.0).abs() < 1e-9 && (t.y + 1.0).abs() < 1e-9, "{t}");
        assert!(t.z > 0.0 && t.z < 3.0);
        // Garbage in: motors off rather than NaN commands.
        let out = mixer.allocate(f64::NAN, &V3::new(f64::NAN, 0.0, 0.0));
        assert!(out.rotor_cmd.iter().all(|w| *w == 0.0));
    }
}
