//! Up to eight rotors (by default PX4's hex-X layout, reference/vehicle.md) and
//! their motor model: thrust `k_f Ω²` along -z_B, drag torque `k_m · thrust`
//! against the spin, first-order speed lag and a speed limit.
//!
//! The rotors live in fixed-capacity arrays of [`MAX_ROTORS`] slots, so a step of
//! the plant never allocates; a vehicle of `count` rotors uses the first `count`
//! slots. The others sit at the centre with no spin, are never commanded and are
//! left out of every sum, so they make neither force nor torque.

use crate::arm::V3;

/// Rotor slots: an octorotor's eight, the most of any named airframe.
pub const MAX_ROTORS: usize = 8;

/// One value per rotor slot (speeds, commands, powers); slots `count..` are 0.
pub type PerRotor = [f64; MAX_ROTORS];

/// Rotor geometry and motor model (method.md defaults).
#[derive(Debug, Clone, PartialEq)]
pub struct RotorParams {
    /// Rotor positions in B (FRD), metres.
    pub positions: [V3; MAX_ROTORS],
    /// +1 for a rotor spinning counter-clockwise seen from above, -1 for clockwise.
    pub spin: PerRotor,
    /// Thrust coefficient, N/(rad/s)².
    pub k_f: f64,
    /// Drag torque per thrust, m.
    pub k_m: f64,
    /// First-order motor time constant, s.
    pub tau_s: f64,
    /// Speed limit, rad/s.
    pub max_speed: f64,
    /// Rotors in use: slots `count..` are empty (zero position and spin).
    pub count: usize,
}

impl RotorParams {
    /// PX4 `hex_x` numbering and spin directions on an arm of `arm_m`.
    pub fn hex_x(arm_m: f64) -> RotorParams {
        let c = 3f64.sqrt() / 2.0;
        let unit = [
            (0.0, 1.0),
            (0.0, -1.0),
            (c, -0.5),
            (-c, 0.5),
            (c, 0.5),
            (-c, -0.5),
        ];
        // 1 CW, 2 CCW, 3 CW, 4 CCW, 5 CCW, 6 CW.
        let spin = [-1.0, 1.0, -1.0, 1.0, 1.0, -1.0];
        RotorParams {
            positions: std::array::from_fn(|i| {
                unit.get(i)
                    .map_or(V3::zeros(), |(x, y)| V3::new(x * arm_m, y * arm_m, 0.0))
            }),
            spin: std::array::from_fn(|i| spin.get(i).copied().unwrap_or(0.0)),
            k_f: 8.54858e-6,
            k_m: 0.016,
            tau_s: 0.02,
            max_speed: 1100.0,
            count: unit.len(),
        }
    }

    /// The rotors in use: `count`, at most [`MAX_ROTORS`].
    pub fn used(&self) -> usize {
        self.count.min(MAX_ROTORS)
    }

    /// Total force and torque about the B origin (body frame) from rotor speeds.
    pub fn wrench(&self, speeds: &PerRotor) -> (V3, V3) {
        let mut force_z = 0.0;
        let mut torque = V3::zeros();
        let used = self.used();
        for ((omega, r), spin) in speeds[..used].iter().zip(&self.positions).zip(&self.spin) {
            let thrust = self.k_f * omega * omega;
            force_z -= thrust;
            // r × (0, 0, -T), plus the reaction to the spin about z.
            torque += V3::new(-r.y * thrust, r.x * thrust, spin * self.k_m * thrust);
        }
        (V3::new(0.0, 0.0, force_z), torque)
    }

    /// Thrust of one rotor at speed `omega`.
    pub fn thrust(&self, omega: f64) -> f64 {
        self.k_f * omega * omega
    }

    /// The commands the motors can follow: each used slot [`limit`](Self::limit)ed, the
    /// empty slots 0.
    pub fn commands(&self, cmd: &PerRotor) -> PerRotor {
        let used = self.used();
        std::array::from_fn(|i| if i < used { self.limit(cmd[i]) } else { 0.0 })
    }

    /// The command a motor can follow: within `[0, max_speed]`, NaN treated as 0.
    pub fn limit(&self, cmd: f64) -> f64 {
        if cmd.is_nan() {
            0.0
        } else {
            cmd.clamp(0.0, self.max_speed)
        }
    }
}

impl Default for RotorParams {
    /// The paper's 0.55 m wheelbase: 0.275 m rotor arms.
    fn default() -> Self {
        RotorParams::hex_x(0.275)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hex_x_rows_match_reference_mixer() {
        let p = RotorParams::default();
        // Reference rows (vehicle.md): τx ∝ [-1, 1, 0.5, -0.5, -0.5, 0.5], τy ∝ 0.866[0, 0, 1, -1, 1, -1],
        // τz ∝ [-1, 1, -1, 1, 1, -1].
        let roll = [-1.0, 1.0, 0.5, -0.5, -0.5, 0.5];
        let pitch = [0.0, 0.0, 1.0, -1.0, 1.0, -1.0];
        let yaw = [-1.0, 1.0, -1.0, 1.0, 1.0, -1.0];
        let omega = 700.0;
        let t = p.thrust(omega);
        assert_eq!(p.used(), 6);
        for i in 0..MAX_ROTORS {
            let mut s = [0.0; MAX_ROTORS];
            s[i] = omega;
            let (f, tau) = p.wrench(&s);
            if i >= 6 {
                // An empty slot makes nothing, whatever it is given.
                assert_eq!((f.z, tau.norm()), (0.0, 0.0), "slot {i}");
                continue;
            }
            assert!((f.z + t).abs() < 1e-12);
            assert!((tau.x - 0.275 * roll[i] * t).abs() < 1e-12, "roll {i}");
            assert!(
                (tau.y - 0.275 * 0.8660254037844386 * pitch[i] * t).abs() < 1e-12,
                "pitch {i}"
            );
            assert!((tau.z - 0.016 * yaw[i] * t).abs() < 1e-12, "yaw {i}");
        }
        // Equal speeds: pure thrust.
        let (_, tau) = p.wrench(&[omega; MAX_ROTORS]);
        assert!(tau.norm() < 1e-12);
    }
}
