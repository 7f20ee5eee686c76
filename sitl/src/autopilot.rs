//! The autopilot: the paper's nominal controller (eqs 18-27) holding a hover
//! setpoint, and the allocation of thrust and torque to six rotor speeds.
//! It knows the body's mass and inertia, not the arm: the arm is a
//! disturbance to it, as on a real vehicle.

use nalgebra::{Matrix4, Rotation3, SMatrix, UnitQuaternion, Vector4};

use crate::arm::{M3, V3};
use crate::rotors::{ROTORS, RotorParams};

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

#[derive(Debug, Clone, PartialEq)]
pub struct AutopilotParams {
    pub gains: Gains,
    /// Vehicle mass the controller assumes (`m_s`), kg.
    pub mass: f64,
    /// Body inertia the controller assumes (`I_b`), kg·m².
    pub inertia: M3,
    pub gravity: f64,
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Time constant of the filters on the differentiated ω_d and ω_r, s.
    pub filter_tau_s: f64,
    pub rotors: RotorParams,
}

impl Default for AutopilotParams {
    fn default() -> Self {
        AutopilotParams {
            gains: Gains::default(),
            mass: 2.65 + 0.702 + 0.4,
            inertia: M3::from_diagonal(&V3::new(0.067, 0.067, 0.127)),
            gravity: 9.81,
            rate_hz: 250.0,
            filter_tau_s: 0.01,
            rotors: RotorParams::default(),
        }
    }
}

/// What the autopilot's estimator provides (NED, body rates from the gyro).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    pub position: V3,
    pub velocity: V3,
    pub attitude: UnitQuaternion<f64>,
    pub gyro: V3,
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
    pub rotor_cmd: [f64; ROTORS],
    /// Whether allocation had to give up some of the demand.
    pub saturated: bool,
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
pub struct Autopilot {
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

impl Autopilot {
    pub fn new(params: AutopilotParams, setpoint: Setpoint) -> Autopilot {
        let mixer = Mixer::new(&params.rotors);
        Autopilot {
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

/// The quaternion of an orthonormal matrix (closed form, no iteration).
fn quaternion_of(r: &M3) -> UnitQuaternion<f64> {
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r))
}

/// The rotation vector of a rotation matrix (log map).
fn vee_log(r: &M3) -> V3 {
    quaternion_of(r).scaled_axis()
}

/// Thrust-and-torque to rotor-speed allocation for a rotor set.
#[derive(Debug, Clone)]
struct Mixer {
    /// Pseudo-inverse of the effectiveness matrix (thrust, τx, τy, τz) ← rotor thrusts.
    pinv: SMatrix<f64, ROTORS, 4>,
    max_thrust: f64,
    k_f: f64,
    /// Rotors in use (the others are never commanded).
    count: usize,
}

impl Mixer {
    fn new(rotors: &RotorParams) -> Mixer {
        let mut a = SMatrix::<f64, 4, ROTORS>::zeros();
        for i in 0..ROTORS {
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
            count: rotors.count.min(ROTORS),
        }
    }

    /// Keeps roll/pitch first, then collective thrust, then yaw, as PX4's
    /// mixers do when the motors saturate.
    fn allocate(&self, thrust: f64, torque: &V3) -> Output {
        let part = |v: Vector4<f64>| -> [f64; ROTORS] { (self.pinv * v).into() };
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
        let spread = |v: &[f64; ROTORS]| {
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
        let mut base: [f64; ROTORS] = std::array::from_fn(|i| collective[i] + rp[i]);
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
        for i in 0..ROTORS {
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

    #[test]
    fn level_hover_at_the_setpoint_needs_weight_and_no_torque() {
        let p = AutopilotParams::default();
        let weight = p.mass * p.gravity;
        let ap = Autopilot::new(p, Setpoint::default());
        let m = Measurement {
            position: V3::zeros(),
            velocity: V3::zeros(),
            attitude: UnitQuaternion::identity(),
            gyro: V3::zeros(),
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
