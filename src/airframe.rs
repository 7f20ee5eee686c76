//! The airframe: rotor geometry and rotor model.
//!
//! Turns rotor speeds into the torque and thrust the propellers make, for the observer's known
//! input. What an autopilot's motor reports mean (pulses, rpm, which channel is which motor)
//! and how they become rotor speeds is `core::inputs` with `thrust_model`.
//!
//! Rotor i at `(x_i, y_i)` (FRD) makes thrust `F_i = k_f Ω_i²` along -z and a drag reaction
//! `s_i k_m F_i` about z, with `s_i = +1` for a rotor spinning counter-clockwise seen from
//! above (its reaction turns the body clockwise seen from above: positive yaw in FRD).
//! So `τ_x = -Σ y_i F_i`, `τ_y = Σ x_i F_i`, `τ_z = k_m Σ s_i F_i`.

pub mod geometry;

use autopilot_params::gain_scale;
use nalgebra::Vector3;

/// Spin direction of a rotor seen from above.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Spin {
    /// Clockwise seen from above.
    Cw,
    /// Counter-clockwise seen from above.
    Ccw,
}

impl Spin {
    /// +1 for counter-clockwise (its drag turns the body clockwise seen from above: positive
    /// yaw in FRD), -1 for clockwise.
    pub fn sign(self) -> f64 {
        match self {
            Spin::Ccw => 1.0,
            Spin::Cw => -1.0,
        }
    }
}

/// One rotor: position in the body frame (FRD, in the plane of the rotors) and spin; also a
/// custom layout's entry in the configuration (`vehicle.rotors`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rotor {
    /// Forward of the body origin, m.
    pub x_m: f64,
    /// Right of the body origin, m.
    pub y_m: f64,
    /// Seen from above.
    pub spin: Spin,
}

/// Where the airframe's parameters are wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AirframeError {
    #[error("airframe parameter `{field}` must be positive and finite, got {value}")]
    BadParameter { field: &'static str, value: f64 },
    #[error("airframe needs at least one rotor")]
    NoRotors,
    #[error("{0}")]
    Geometry(geometry::GeometryError),
    #[error("motor report has {got} outputs, the airframe has {want} rotors")]
    WrongCount { got: usize, want: usize },
    #[error("motor {index} ({source_kind}) is not a usable value: {value}")]
    BadOutput {
        index: usize,
        source_kind: &'static str,
        value: f64,
    },
}

/// Rotor geometry and model.
#[derive(Debug, Clone, PartialEq)]
pub struct Airframe {
    rotors: Vec<Rotor>,
    /// Thrust coefficient, N/(rad/s)².
    k_f: f64,
    /// Drag torque per thrust, m.
    k_m: f64,
    /// The speed a normalised output of 1 commands, rad/s.
    omega_max: f64,
}

/// What the propellers make.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PropellerWrench {
    /// Torque about the body origin, N·m, FRD.
    pub torque: Vector3<f64>,
    /// Total thrust (along -z), N.
    pub thrust: f64,
}

impl Airframe {
    /// An airframe from explicit rotors.
    pub fn new(
        rotors: Vec<Rotor>,
        k_f: f64,
        k_m: f64,
        omega_max: f64,
    ) -> Result<Self, AirframeError> {
        if rotors.is_empty() {
            return Err(AirframeError::NoRotors);
        }
        for (field, value) in [("k_f", k_f), ("k_m", k_m), ("omega_max", omega_max)] {
            if !(value.is_finite() && value > 0.0) {
                return Err(AirframeError::BadParameter { field, value });
            }
        }
        for r in &rotors {
            for v in [r.x_m, r.y_m] {
                if !v.is_finite() {
                    return Err(AirframeError::BadParameter {
                        field: "rotor position",
                        value: v,
                    });
                }
            }
        }
        Ok(Self {
            rotors,
            k_f,
            k_m,
            omega_max,
        })
    }

    /// PX4's hex-X with rotor arms of `arm_length_m` (half the wheelbase).
    pub fn hex_x(
        arm_length_m: f64,
        k_f: f64,
        k_m: f64,
        omega_max: f64,
    ) -> Result<Self, AirframeError> {
        let rotors = geometry::rotors(
            geometry::Layout::HexX,
            geometry::MotorNumbering::Px4,
            arm_length_m,
            &[],
            k_m,
        )
        .map_err(|_| AirframeError::BadParameter {
            field: "arm_length_m",
            value: arm_length_m,
        })?;
        Self::new(rotors, k_f, k_m, omega_max)
    }

    /// The vehicle `[vehicle]` describes: its layout ([`geometry::rotors`]) and rotor model.
    pub fn from_config(v: &crate::config::VehicleConfig) -> Result<Self, AirframeError> {
        let rotors = geometry::vehicle_rotors(v).map_err(AirframeError::Geometry)?;
        Self::new(
            rotors,
            v.rotor_thrust_coeff,
            v.rotor_drag_coeff_m,
            v.motor_speed_max_rad_s,
        )
    }

    /// The paper's hexarotor: 0.55 m wheelbase, `k_f = 8.54858e-6`, `k_m = 0.016`, 1100 rad/s.
    pub fn paper_hexarotor() -> Self {
        Self::hex_x(0.275, 8.54858e-6, 0.016, 1100.0).expect("the built-in airframe is valid")
    }

    pub fn rotor_count(&self) -> usize {
        self.rotors.len()
    }

    pub fn rotors(&self) -> &[Rotor] {
        &self.rotors
    }

    pub fn omega_max(&self) -> f64 {
        self.omega_max
    }

    /// The frame as PX4's and ArduPilot's mixers see it (their torque normalisation,
    /// [`autopilot_params::gain_scale`]), with the principal inertia the autopilot assumes.
    pub fn mixer_frame(&self, inertia_kg_m2: [f64; 3]) -> gain_scale::Frame {
        gain_scale::Frame {
            positions: self
                .rotors
                .iter()
                .map(|r| Vector3::new(r.x_m, r.y_m, 0.0))
                .collect(),
            spin: self.rotors.iter().map(|r| r.spin.sign()).collect(),
            rotor_max_n: self.k_f * self.omega_max * self.omega_max,
            k_m: self.k_m,
            inertia: inertia_kg_m2.into(),
        }
    }

    /// The wrench from rotor speeds (rad/s).
    pub fn wrench_from_speeds(&self, omega: &[f64]) -> Result<PropellerWrench, AirframeError> {
        self.check_count(omega.len())?;
        let mut torque = Vector3::zeros();
        let mut thrust = 0.0;
        for (i, (r, &w)) in self.rotors.iter().zip(omega).enumerate() {
            if !(w.is_finite() && w >= 0.0) {
                return Err(AirframeError::BadOutput {
                    index: i,
                    source_kind: "rotor speed",
                    value: w,
                });
            }
            let f = self.k_f * w * w;
            torque += Vector3::new(-r.y_m * f, r.x_m * f, self.k_m * r.spin.sign() * f);
            thrust += f;
        }
        Ok(PropellerWrench { torque, thrust })
    }

    fn check_count(&self, got: usize) -> Result<(), AirframeError> {
        if got == self.rotors.len() {
            Ok(())
        } else {
            Err(AirframeError::WrongCount {
                got,
                want: self.rotors.len(),
            })
        }
    }
}

#[cfg(test)]
mod tests;
