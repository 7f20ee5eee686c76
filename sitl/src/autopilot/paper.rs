//! The paper's nominal controller (eqs 18-27 with the gains of §4.1): a position law with an
//! integral that builds the desired thrust vector, and a geometric attitude law on the error
//! quaternion that computes the torque in physical units from the body's inertia. It has no
//! rate-loop integrator: a slow torque on the body is held by a standing attitude error,
//! which the position loop's integral trims out through the tilt of R_d.

use super::{AutopilotParams, Measurement, Mixer, Output, Setpoint, quaternion_of};
use crate::arm::{M3, V3};

/// Diagonal gains of eqs 20-27.
#[derive(Debug, Clone, PartialEq)]
pub struct Gains {
    pub k_p: V3,
    pub k_v: V3,
    pub k_r: V3,
    pub k_w: V3,
    pub k_beta: f64,
}

impl Default for Gains {
    /// The paper's gains (§4.1).
    fn default() -> Self {
        Gains {
            k_p: V3::new(1.0, 1.0, 2.0),
            k_v: V3::new(3.0, 3.0, 5.0),
            k_r: V3::new(4.0, 4.0, 2.0),
            k_w: V3::new(3.0, 3.0, 0.5),
            k_beta: 6.0,
        }
    }
}

/// Controller memory: position integral and the differentiating filters.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Memory {
    integral: V3,
    last_t: Option<f64>,
    last_rd: M3,
    omega_d: V3,
    last_omega_r: V3,
    omega_r_dot: V3,
}

#[derive(Debug, Clone)]
pub struct Paper {
    params: AutopilotParams,
    setpoint: Setpoint,
    mem: Memory,
    mixer: Mixer,
    output: Output,
}

/// The signals of eqs 20-25 at one instant.
struct Law {
    thrust: f64,
    rd: M3,
    /// Error quaternion vector part β̃_v (β̃0 ≥ 0).
    beta_v: V3,
    /// R̃ᵀ = Rᵀ R_d, maps desired-frame vectors to the body.
    r_err_t: M3,
}

impl Paper {
    pub fn new(params: AutopilotParams, setpoint: Setpoint) -> Paper {
        let mixer = Mixer::new(&params.rotors);
        Paper {
            params,
            setpoint,
            mem: Memory {
                integral: V3::zeros(),
                last_t: None,
                last_rd: M3::identity(),
                omega_d: V3::zeros(),
                last_omega_r: V3::zeros(),
                omega_r_dot: V3::zeros(),
            },
            mixer,
            output: Output::default(),
        }
    }

    pub fn params(&self) -> &AutopilotParams {
        &self.params
    }
    pub fn setpoint(&self) -> &Setpoint {
        &self.setpoint
    }
    pub fn output(&self) -> &Output {
        &self.output
    }
    pub fn integral(&self) -> V3 {
        self.mem.integral
    }

    /// The position law (eqs 20-22) and the desired attitude built from it.
    fn law(&self, m: &Measurement, integral: &V3) -> Law {
        let g = &self.params.gains;
        let p_err = m.position - self.setpoint.position;
        let kp2 = g.k_p.component_mul(&g.k_p);
        let v_d = -2.0 * g.k_p.component_mul(&p_err) - kp2.component_mul(integral);
        let v_err = m.velocity - v_d;
        // d/dt v_d with a still setpoint, from the state (no differentiation).
        let v_d_dot = -2.0 * g.k_p.component_mul(&m.velocity) - kp2.component_mul(&p_err);
        let f = self.params.mass
            * (V3::new(0.0, 0.0, self.params.gravity) + g.k_v.component_mul(&v_err) - v_d_dot);
        let rot = m.attitude.to_rotation_matrix().into_inner();
        let thrust = f.dot(&rot.column(2));
        let rd = desired_attitude(&f, self.setpoint.yaw);
        let r_err = rd.transpose() * rot;
        let mut q_err = *quaternion_of(&r_err).quaternion();
        if q_err.w < 0.0 {
            q_err = -q_err;
        }
        Law {
            thrust,
            rd,
            beta_v: q_err.imag(),
            r_err_t: r_err.transpose(),
        }
    }

    /// The attitude law (eqs 25-27).
    fn torque(&self, law: &Law, gyro: &V3, omega_d: &V3, omega_r_dot: &V3) -> (V3, V3) {
        let g = &self.params.gains;
        let j = &self.params.inertia;
        let omega_r = law.r_err_t * omega_d - 2.0 * g.k_r.component_mul(&law.beta_v);
        let tau = j * omega_r_dot + gyro.cross(&(j * gyro))
            - g.k_w.component_mul(&(gyro - omega_r))
            - g.k_beta * law.beta_v;
        (tau, omega_r)
    }

    /// One control update at time `t` (s). The first call has no history:
    /// its derivative terms are zero.
    pub fn update(&mut self, t: f64, m: &Measurement) -> &Output {
        let h = self.mem.last_t.map_or(0.0, |last| t - last);
        let p_err = m.position - self.setpoint.position;
        let mut mem = self.mem;
        if h > 0.0 {
            mem.integral += p_err * h;
        }
        let law = self.law(m, &mem.integral);
        if h > 0.0 {
            let alpha = h / (self.params.filter_tau_s + h);
            let step = vee_log(&(mem.last_rd.transpose() * law.rd)) / h;
            mem.omega_d += (step - mem.omega_d) * alpha;
        }
        let (_, omega_r) = self.torque(&law, &m.gyro, &mem.omega_d, &mem.omega_r_dot);
        if h > 0.0 {
            let alpha = h / (self.params.filter_tau_s + h);
            mem.omega_r_dot += ((omega_r - mem.last_omega_r) / h - mem.omega_r_dot) * alpha;
        } else {
            mem.omega_r_dot = V3::zeros();
        }
        let (tau, omega_r) = self.torque(&law, &m.gyro, &mem.omega_d, &mem.omega_r_dot);
        mem.last_t = Some(t);
        mem.last_rd = law.rd;
        mem.last_omega_r = omega_r;
        self.mem = mem;
        self.output = self.mixer.allocate(law.thrust, &tau);
        &self.output
    }

    /// The output in steady state (no rate of change anywhere) for a given
    /// integral: what trimming solves with.
    pub fn steady_output(&self, m: &Measurement, integral: &V3) -> Output {
        let law = self.law(m, integral);
        let (tau, _) = self.torque(&law, &m.gyro, &V3::zeros(), &V3::zeros());
        self.mixer.allocate(law.thrust, &tau)
    }

    /// Starts in trim: the integral as given, the filters at rest for `m`,
    /// and the next update's history at `t`.
    pub fn set_trim(&mut self, t: f64, m: &Measurement, integral: V3) {
        let law = self.law(m, &integral);
        let (_, omega_r) = self.torque(&law, &m.gyro, &V3::zeros(), &V3::zeros());
        self.mem = Memory {
            integral,
            last_t: Some(t),
            last_rd: law.rd,
            omega_d: V3::zeros(),
            last_omega_r: omega_r,
            omega_r_dot: V3::zeros(),
        };
        self.output = self.steady_output(m, &integral);
    }
}

/// R_d from the thrust direction (body z along f) and the desired yaw.
fn desired_attitude(f: &V3, yaw: f64) -> M3 {
    let z = f
        .try_normalize(1e-9)
        .unwrap_or_else(|| V3::new(0.0, 0.0, 1.0));
    let x_c = V3::new(yaw.cos(), yaw.sin(), 0.0);
    let y = z
        .cross(&x_c)
        .try_normalize(1e-9)
        .unwrap_or_else(|| V3::new(0.0, 1.0, 0.0));
    let x = y.cross(&z);
    M3::from_columns(&[x, y, z])
}

/// The rotation vector of a rotation matrix (log map).
fn vee_log(r: &M3) -> V3 {
    quaternion_of(r).scaled_axis()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    #[test]
    fn level_hover_at_the_setpoint_needs_weight_and_no_torque() {
        let p = AutopilotParams::default();
        let weight = p.mass * p.gravity;
        let ap = Paper::new(p, Setpoint::default());
        let m = Measurement {
            position: V3::zeros(),
            velocity: V3::zeros(),
            attitude: UnitQuaternion::identity(),
            gyro: V3::zeros(),
            accel: V3::zeros(),
        };
        let out = ap.steady_output(&m, &V3::zeros());
        assert!((out.thrust - weight).abs() < 1e-9);
        assert!(out.torque.norm() < 1e-12);
        // Displaced 10 cm north: to fly back south the thrust must lean
        // aft, so the desired attitude is nose-up (positive pitch torque).
        let north = Measurement {
            position: V3::new(0.1, 0.0, 0.0),
            ..m
        };
        let out = ap.steady_output(&north, &V3::zeros());
        assert!(out.torque.y > 0.0, "{}", out.torque);
    }
}
