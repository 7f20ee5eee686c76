//! How PX4's and ArduPilot's rate gains carry over to this airframe.
//!
//! Both projects' rate controllers output *normalised* torque: a command of 1 on an axis is
//! what their mixers turn into a fixed pattern of motor outputs, so the physical torque is
//! `command × T_u` with `T_u` (N·m per unit command) set by the frame's geometry, its motors'
//! maximum thrust and the project's normalisation rule. A rate gain `K` then gives an angular
//! acceleration per rate error of `K · T_u / J`: the same gain flies a heavier or smaller-armed
//! frame more softly. Both projects' tuning guides say as much (PX4: "the rate controller
//! gains depend on the vehicle's inertia and motor authority, tune them per airframe";
//! ArduPilot: start from the defaults, then AutoTune / manual tuning per frame), and the
//! defaults are tuned for a 500 mm-class quad. To fly this vehicle the way the defaults fly
//! their reference, each rate gain (P, I, D, FF; not the output and integrator limits, which
//! are fractions of the mixer's range) is multiplied by
//!
//! ```text
//! s_axis = (T_u / J)_reference / (T_u / J)_this frame
//! ```
//!
//! per axis, which keeps the loop's crossover where the defaults put it on the reference.
//! The reference is PX4's Gazebo x500 (PX4-gazebo-models `x500_base`/`x500`: 2.0 kg,
//! Ixx = Iyy = 0.02167, Izz = 0.04 kg·m², rotors at (±0.174, ±0.174) m, motor constant
//! 8.54858e-6 N/(rad/s)² at up to 1000 rad/s, i.e. 8.55 N each, moment constant 0.016 m):
//! the airframe PX4's SITL flies with the default gains, and a Holybro X500, the frame both
//! projects document a default-parameter setup for.
//!
//! The normalisations, from the mixers' source:
//! - PX4 (`ControlAllocationPseudoInverse::updateControlAllocationMatrixScale`, with
//!   `normalize_rpy`): the pseudo-inverse's roll and pitch columns are divided by
//!   `max(√(Σ m_i² / (n/2)))` over both, the yaw column by its largest entry; so
//!   `T_u = 1 / scale`.
//! - ArduPilot (`AP_MotorsMatrix::normalise_rpy_factors`): each axis's motor factors are
//!   scaled to a largest magnitude of 0.5; roll factor ∝ -y, pitch ∝ x (equal-radius frames),
//!   yaw factor ±1; so `T_u = 0.5 · F_max · Σ y_i² / max|y_i|` (roll) and so on.

use nalgebra::{DMatrix, Vector3};

/// A vector in the body frame (FRD).
pub type V3 = Vector3<f64>;

/// A multirotor as its mixer sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Rotor positions in the body frame (FRD), m.
    pub positions: Vec<V3>,
    /// +1 counter-clockwise seen from above, -1 clockwise.
    pub spin: Vec<f64>,
    /// Thrust of one rotor at full output, N.
    pub rotor_max_n: f64,
    /// Drag torque per thrust, m.
    pub k_m: f64,
    /// Principal moments of inertia, kg·m².
    pub inertia: V3,
}

impl Frame {
    /// PX4's Gazebo x500 (see the module doc).
    pub fn x500() -> Frame {
        let a = 0.174;
        Frame {
            positions: vec![
                V3::new(a, -a, 0.0),
                V3::new(-a, a, 0.0),
                V3::new(a, a, 0.0),
                V3::new(-a, -a, 0.0),
            ],
            spin: vec![1.0, 1.0, -1.0, -1.0],
            rotor_max_n: 8.54858e-6 * 1000.0 * 1000.0,
            k_m: 0.016,
            inertia: V3::new(0.021_666_666_666_666_67, 0.021_666_666_666_666_67, 0.04),
        }
    }
}

/// Whose mixer normalises the torque command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Normalisation {
    Px4,
    ArduPilot,
}

/// Physical torque per unit normalised command on each axis, N·m.
pub fn unit_torque_nm(frame: &Frame, rule: Normalisation) -> V3 {
    let n = frame.positions.len();
    let f = frame.rotor_max_n;
    match rule {
        Normalisation::Px4 => {
            // Effectiveness per unit motor output: roll, pitch, yaw torque and thrust.
            let mut a = DMatrix::<f64>::zeros(4, n);
            for (i, (r, s)) in frame.positions.iter().zip(&frame.spin).enumerate() {
                a[(0, i)] = -r.y * f;
                a[(1, i)] = r.x * f;
                a[(2, i)] = s * frame.k_m * f;
                a[(3, i)] = f;
            }
            let Ok(mix) = a.pseudo_inverse(1e-12) else {
                return V3::zeros();
            };
            let rp_scale = |col: usize| {
                let nonzero = (0..n).filter(|&i| mix[(i, col)].abs() > 1e-3 / f).count();
                let sq: f64 = (0..n).map(|i| mix[(i, col)].powi(2)).sum();
                if nonzero == 0 {
                    0.0
                } else {
                    (sq / (nonzero as f64 / 2.0)).sqrt()
                }
            };
            let rp = rp_scale(0).max(rp_scale(1));
            let yaw = (0..n).map(|i| mix[(i, 2)]).fold(f64::MIN, f64::max);
            let inv = |s: f64| if s > 0.0 { 1.0 / s } else { 0.0 };
            V3::new(inv(rp), inv(rp), inv(yaw))
        }
        Normalisation::ArduPilot => {
            let axis = |coord: &dyn Fn(&V3) -> f64| {
                let max = frame
                    .positions
                    .iter()
                    .map(|r| coord(r).abs())
                    .fold(0.0, f64::max);
                if max == 0.0 {
                    return 0.0;
                }
                0.5 * f
                    * frame
                        .positions
                        .iter()
                        .map(|r| coord(r).powi(2))
                        .sum::<f64>()
                    / max
            };
            let yaw = 0.5 * f * frame.k_m * frame.spin.iter().map(|s| s.abs()).sum::<f64>();
            V3::new(axis(&|r| r.y), axis(&|r| r.x), yaw)
        }
    }
}

/// The factor each rate gain is multiplied by on `frame` (see the module doc).
pub fn rate_gain_scale(frame: &Frame, rule: Normalisation) -> V3 {
    let reference = Frame::x500();
    let authority =
        |fr: &Frame| -> Vector3<f64> { unit_torque_nm(fr, rule).component_div(&fr.inertia) };
    authority(&reference).component_div(&authority(frame))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_quad_x_unit_command_is_the_textbook_torque() {
        // Quad X: PX4's normalised roll column is ±1/√2 per motor, so a unit command
        // differs the motors by ±0.707 F: torque 4 · 0.707 F · a = 2√2 F a.
        let x = Frame::x500();
        let a = 0.174;
        let f = x.rotor_max_n;
        let px4 = unit_torque_nm(&x, Normalisation::Px4);
        assert!((px4.x - 2.0 * 2f64.sqrt() * f * a).abs() < 1e-9, "{px4}");
        assert!((px4.y - px4.x).abs() < 1e-9);
        // Yaw: the largest entry goes to 1, all four equal: 4 k_m F.
        assert!((px4.z - 4.0 * x.k_m * f).abs() < 1e-9);
        // ArduPilot: factors ±0.5, so 4 · 0.5 F a.
        let ap = unit_torque_nm(&x, Normalisation::ArduPilot);
        assert!((ap.x - 2.0 * f * a).abs() < 1e-9, "{ap}");
        assert!((ap.z - 2.0 * x.k_m * f).abs() < 1e-9);
        // The reference scales to itself.
        let s = rate_gain_scale(&x, Normalisation::Px4);
        assert!((s - V3::new(1.0, 1.0, 1.0)).norm() < 1e-9);
    }

    #[test]
    fn twice_the_inertia_needs_twice_the_gain() {
        let mut heavy = Frame::x500();
        heavy.inertia *= 2.0;
        for rule in [Normalisation::Px4, Normalisation::ArduPilot] {
            let s = rate_gain_scale(&heavy, rule);
            assert!((s - V3::new(2.0, 2.0, 2.0)).norm() < 1e-9, "{s}");
        }
    }
}
