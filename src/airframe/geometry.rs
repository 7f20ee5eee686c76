//! Where the rotors are and which way they turn: the one rule both the daemon's propeller
//! model ([`super::Airframe`]) and the simulated vehicle (`sim::vehicle::plant_params`) take
//! their rotors from, so the two can never disagree about a layout.
//!
//! A named layout is listed in the autopilot's own motor order (`vehicle.motor_numbering`):
//! motor N of the list is the autopilot's MotorN. Each entry is the rotor's angle from
//! forward, positive towards the right (clockwise seen from above, as ArduPilot's
//! `add_motor(n, angle, yaw)` takes it, `x = cos`, `y = sin` in FRD) and its spin seen from
//! above. Sources (README, "Airframes"): ArduPilot's `AP_MotorsMatrix.cpp` (`setup_quad_matrix`
//! and the hexa, octa and Y6 set-ups) and PX4's mixer geometries
//! (`src/lib/mixer/MultirotorMixer/geometries/*.toml`); the two agree motor for motor on every
//! layout but the Y6, where PX4's `hex_cox` (ArduPilot's Y6B) and ArduPilot's default Y6
//! number the same six positions differently.

use serde::{Deserialize, Serialize};

use super::{Rotor, Spin};

/// The layouts `vehicle.airframe` names.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Layout {
    QuadX,
    QuadPlus,
    HexX,
    HexPlus,
    OctoX,
    OctoPlus,
    /// Three arms with two coaxial rotors each (one spinning each way).
    Y6,
    /// The rotors of `[[vehicle.rotors]]`, in motor order.
    Custom,
}

/// Whose motor numbering a named layout follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MotorNumbering {
    Px4,
    Ardupilot,
}

/// Why a layout cannot fly.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GeometryError {
    #[error("must be positive and finite, got {0}")]
    BadArm(f64),
    #[error("airframe = \"custom\" needs at least four [[vehicle.rotors]], got {0}")]
    TooFewRotors(usize),
    #[error("at most {MAX_ROTORS} rotors, got {0}")]
    TooManyRotors(usize),
    #[error("rotor {index}: position ({x_m}, {y_m}) m must be finite and within 5 m")]
    BadPosition { index: usize, x_m: f64, y_m: f64 },
    #[error("only with airframe = \"custom\" (a named layout places its own rotors)")]
    RotorsWithNamedLayout,
    #[error(
        "these rotors cannot make {missing}: the allocation from rotor thrusts to (thrust, roll, pitch, yaw) has rank {rank} < 4"
    )]
    Rank { rank: usize, missing: String },
}

/// The most rotors a vehicle may have (an octorotor's eight, the SITL's outputs).
pub const MAX_ROTORS: usize = 8;

/// (angle from forward towards the right in degrees, spin) per motor, motor 1 first.
type Table = &'static [(f64, Spin)];

use Spin::{Ccw as CCW, Cw as CW};

const QUAD_X: Table = &[(45.0, CCW), (-135.0, CCW), (-45.0, CW), (135.0, CW)];
const QUAD_PLUS: Table = &[(90.0, CCW), (-90.0, CCW), (0.0, CW), (180.0, CW)];
const HEX_X: Table = &[
    (90.0, CW),
    (-90.0, CCW),
    (-30.0, CW),
    (150.0, CCW),
    (30.0, CCW),
    (-150.0, CW),
];
const HEX_PLUS: Table = &[
    (0.0, CW),
    (180.0, CCW),
    (-120.0, CW),
    (60.0, CCW),
    (-60.0, CCW),
    (120.0, CW),
];
const OCTO_X: Table = &[
    (22.5, CW),
    (-157.5, CW),
    (67.5, CCW),
    (157.5, CCW),
    (-22.5, CCW),
    (-112.5, CCW),
    (-67.5, CW),
    (112.5, CW),
];
const OCTO_PLUS: Table = &[
    (0.0, CW),
    (180.0, CW),
    (45.0, CCW),
    (135.0, CCW),
    (-45.0, CCW),
    (-135.0, CCW),
    (-90.0, CW),
    (90.0, CW),
];
/// PX4 `hex_cox` (ArduPilot's Y6B): odd motors on top CW, even below CCW.
const Y6_PX4: Table = &[
    (60.0, CW),
    (60.0, CCW),
    (180.0, CW),
    (180.0, CCW),
    (-60.0, CW),
    (-60.0, CCW),
];
/// ArduPilot's default Y6 (FRAME_CLASS 5 with a FRAME_TYPE other than Y6B).
const Y6_ARDUPILOT: Table = &[
    (60.0, CCW),
    (-60.0, CW),
    (-60.0, CCW),
    (180.0, CW),
    (60.0, CW),
    (180.0, CCW),
];

fn table(layout: Layout, numbering: MotorNumbering) -> Option<Table> {
    Some(match layout {
        Layout::QuadX => QUAD_X,
        Layout::QuadPlus => QUAD_PLUS,
        Layout::HexX => HEX_X,
        Layout::HexPlus => HEX_PLUS,
        Layout::OctoX => OCTO_X,
        Layout::OctoPlus => OCTO_PLUS,
        Layout::Y6 => match numbering {
            MotorNumbering::Px4 => Y6_PX4,
            MotorNumbering::Ardupilot => Y6_ARDUPILOT,
        },
        Layout::Custom => return None,
    })
}

/// The rotors `[vehicle]` describes (`airframe`, `motor_numbering`, `rotor_arm_m`, `rotors`,
/// `rotor_drag_coeff_m`): what the configuration's check, the daemon's airframe and the
/// simulated vehicle are all built from.
pub fn vehicle_rotors(v: &crate::config::VehicleConfig) -> Result<Vec<Rotor>, GeometryError> {
    rotors(
        v.airframe,
        v.motor_numbering,
        v.rotor_arm_m,
        &v.rotors,
        v.rotor_drag_coeff_m,
    )
}

/// The rotors of a vehicle, motor 1 first: a named layout on arms of `rotor_arm_m` in
/// `numbering`'s order, or `custom` as given. Checked: positions finite, 4 to
/// [`MAX_ROTORS`] rotors, and thrust, roll, pitch and yaw each reachable (the allocation's
/// rank, [`check_allocation`], with drag torque `k_m` per thrust).
pub fn rotors(
    layout: Layout,
    numbering: MotorNumbering,
    rotor_arm_m: f64,
    custom: &[Rotor],
    k_m: f64,
) -> Result<Vec<Rotor>, GeometryError> {
    let rotors: Vec<Rotor> = match table(layout, numbering) {
        Some(t) => {
            if !custom.is_empty() {
                return Err(GeometryError::RotorsWithNamedLayout);
            }
            if !(rotor_arm_m.is_finite() && rotor_arm_m > 0.0) {
                return Err(GeometryError::BadArm(rotor_arm_m));
            }
            t.iter()
                .map(|&(deg, spin)| {
                    let (s, c) = f64::to_radians(deg).sin_cos();
                    Rotor {
                        x_m: rotor_arm_m * c,
                        y_m: rotor_arm_m * s,
                        spin,
                    }
                })
                .collect()
        }
        None => {
            if custom.len() < 4 {
                return Err(GeometryError::TooFewRotors(custom.len()));
            }
            if custom.len() > MAX_ROTORS {
                return Err(GeometryError::TooManyRotors(custom.len()));
            }
            for (index, r) in custom.iter().enumerate() {
                let ok = |v: f64| v.is_finite() && v.abs() <= 5.0;
                if !(ok(r.x_m) && ok(r.y_m)) {
                    return Err(GeometryError::BadPosition {
                        index,
                        x_m: r.x_m,
                        y_m: r.y_m,
                    });
                }
            }
            custom.to_vec()
        }
    };
    check_allocation(&rotors, k_m)?;
    Ok(rotors)
}

/// The effectiveness of each rotor's thrust: column i is (thrust, τx, τy, τz) per newton of
/// rotor i, `(1, -y_i, x_i, s_i k_m)` with `s_i = +1` for a counter-clockwise rotor.
pub fn effectiveness(rotors: &[Rotor], k_m: f64) -> nalgebra::DMatrix<f64> {
    nalgebra::DMatrix::from_fn(4, rotors.len(), |row, i| {
        let r = &rotors[i];
        match row {
            0 => 1.0,
            1 => -r.y_m,
            2 => r.x_m,
            _ => r.spin.sign() * k_m,
        }
    })
}

/// Whether thrust, roll, pitch and yaw torque are independent combinations of the rotors'
/// thrusts: the effectiveness matrix, each row scaled to unit length (so metres and the drag
/// ratio weigh alike), has rank 4. The error names the first axes that are out of reach.
pub fn check_allocation(rotors: &[Rotor], k_m: f64) -> Result<(), GeometryError> {
    let mut a = effectiveness(rotors, k_m);
    for mut row in a.row_iter_mut() {
        let n = row.norm();
        if n > 0.0 {
            row /= n;
        }
    }
    // Ranks from the tall transposes (rotors × axes), the shape the SVD is most at home in.
    let svd = a.transpose().svd(false, false);
    let tol = 1e-9 * svd.singular_values.max().max(1.0);
    let rank = svd.rank(tol);
    if rank == 4 {
        return Ok(());
    }
    // The axes tied to each other: those whose row the others already span (dropping it
    // keeps the rank), or that no rotor moves at all.
    let names = ["thrust", "roll torque", "pitch torque", "yaw torque"];
    let tied: Vec<&str> = (0..4)
        .filter(|&axis| {
            let mut others = nalgebra::DMatrix::<f64>::zeros(3, a.ncols());
            for (k, o) in (0..4).filter(|&o| o != axis).enumerate() {
                others.set_row(k, &a.row(o));
            }
            a.row(axis).norm() == 0.0 || others.transpose().rank(tol) == rank
        })
        .map(|axis| names[axis])
        .collect();
    Err(GeometryError::Rank {
        rank,
        missing: format!("{} independently of each other", tied.join(", ")),
    })
}

#[cfg(test)]
mod tests;
