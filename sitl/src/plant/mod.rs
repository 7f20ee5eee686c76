//! The plant: the UAV body, four arm links and the payload as one floating-base
//! rigid multibody whose joints follow a prescribed motion (the servos').
//!
//! Formulation: Newton-Euler of every body written in the body frame B, which
//! accelerates and rotates with the UAV. With the joint motion known, the
//! only unknowns are B's linear acceleration `a` and angular acceleration `α`:
//!
//! ```text
//! Σ m_k (a + α×r_k + ω×(ω×r_k) + 2ω×ṙ_k + r̈_k)                      = F
//! Σ r_k × m_k(...) + I_k(α + ẇ_k + ω×w_k) + (ω+w_k)×I_k(ω+w_k)       = τ   (about B's origin)
//! ```
//!
//! which is the composite-rigid-body system `[M, -[s]×; [s]×, I_O] (a, α) = rhs`,
//! solved through its 3×3 Schur complement (the inertia about the system CoM).
//! This keeps every coupling term of eq 2: the moving CoM and inertia, joint
//! accelerations, Coriolis and gyroscopic terms. RK4 integrates the body;
//! the motor lag is integrated exactly.

#[cfg(test)]
mod tests;

use nalgebra::{Quaternion, UnitQuaternion};

use crate::arm::{ArmMotion, ArmTruth, Chain, JOINTS, JointState, M3, V3};
use crate::joint_path::JointPath;
use crate::rotors::{MAX_ROTORS, PerRotor, RotorParams};

/// The true vehicle (paper §4.1, method.md defaults).
#[derive(Debug, Clone, PartialEq)]
pub struct PlantParams {
    /// UAV body mass without the arm, kg.
    pub body_mass: f64,
    /// UAV body inertia about its CoM (the B origin), kg·m².
    pub body_inertia: M3,
    pub arm: ArmTruth,
    pub rotors: RotorParams,
    /// m/s², along +z of NED.
    pub gravity: f64,
}

impl Default for PlantParams {
    fn default() -> Self {
        PlantParams {
            body_mass: 2.65,
            body_inertia: M3::from_diagonal(&V3::new(0.067, 0.067, 0.127)),
            arm: ArmTruth::default(),
            rotors: RotorParams::default(),
            gravity: 9.81,
        }
    }
}

/// Rigid state of the body frame B.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyState {
    /// Position of B's origin in NED, m.
    pub position: V3,
    /// Velocity of B's origin in NED, m/s.
    pub velocity: V3,
    /// Rotation from B to NED (kept unit by renormalising each step).
    pub attitude: Quaternion<f64>,
    /// Angular velocity of B in B, rad/s.
    pub rate: V3,
}

impl Default for BodyState {
    fn default() -> Self {
        BodyState {
            position: V3::zeros(),
            velocity: V3::zeros(),
            attitude: Quaternion::identity(),
            rate: V3::zeros(),
        }
    }
}

impl BodyState {
    pub fn rotation(&self) -> M3 {
        UnitQuaternion::new_normalize(self.attitude)
            .to_rotation_matrix()
            .into_inner()
    }

    fn derivative(&self, lin_acc: V3, ang_acc: V3) -> BodyState {
        BodyState {
            position: self.velocity,
            velocity: lin_acc,
            attitude: self.attitude * Quaternion::from_parts(0.0, self.rate) * 0.5,
            rate: ang_acc,
        }
    }

    fn plus(&self, d: &BodyState, h: f64) -> BodyState {
        BodyState {
            position: self.position + d.position * h,
            velocity: self.velocity + d.velocity * h,
            attitude: self.attitude + d.attitude * h,
            rate: self.rate + d.rate * h,
        }
    }
}

/// One body of the system as the world sees it: used for diagnostics and by
/// tests that check conservation laws independently of the dynamics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MassElement {
    pub mass: f64,
    /// CoM in NED.
    pub position: V3,
    /// Rotation from the element's frame to NED.
    pub rotation: M3,
    /// Inertia about the CoM in the element's own frame.
    pub inertia: M3,
}

/// Number of mass elements: body, four links, payload.
pub const ELEMENTS: usize = 6;

#[derive(Debug, Clone)]
pub struct Plant {
    params: PlantParams,
    chain: Chain,
    /// Pose-dependent mass properties for `joints` and `load_kg`.
    frame: ArmFrame,
    body: BodyState,
    rotor_speeds: PerRotor,
    joints: JointState,
    load_kg: f64,
    /// Inputs of the last step, held for sensor evaluation.
    rotor_cmd: PerRotor,
    disturbance: ExternalLoad,
}

/// What acts on the vehicle from outside besides gravity: the scenario's disturbance torque
/// (body frame) and force (world frame, at a point of the body: the wind's drag).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ExternalLoad {
    pub torque_body_nm: V3,
    pub force_world_n: V3,
    /// Where the force acts, from B's origin in B, m.
    pub force_at_body_m: V3,
}

impl ExternalLoad {
    /// A torque alone.
    pub fn torque(torque_body_nm: V3) -> Self {
        Self {
            torque_body_nm,
            ..Self::default()
        }
    }

    /// The force (in B) and the moment about B's origin, for a body at attitude `rot`.
    fn wrench_body(&self, rot: &M3) -> (V3, V3) {
        let force_b = rot.tr_mul(&self.force_world_n);
        let moment = self.torque_body_nm + self.force_at_body_m.cross(&force_b);
        (force_b, moment)
    }
}

impl Plant {
    /// At rest at the origin, level, rotors stopped, joints at `joints`.
    pub fn new(params: PlantParams, joints: JointState, load_kg: f64) -> Plant {
        let chain = params.arm.chain();
        let load_kg = load_kg.max(0.0);
        let frame = ArmFrame::new(&params, &chain, &joints, load_kg);
        Plant {
            params,
            chain,
            frame,
            body: BodyState::default(),
            rotor_speeds: [0.0; MAX_ROTORS],
            joints,
            load_kg,
            rotor_cmd: [0.0; MAX_ROTORS],
            disturbance: ExternalLoad::default(),
        }
    }

    pub fn params(&self) -> &PlantParams {
        &self.params
    }
    pub fn body(&self) -> &BodyState {
        &self.body
    }
    pub fn set_body(&mut self, body: BodyState) {
        self.body = body;
    }
    pub fn rotor_speeds(&self) -> &PerRotor {
        &self.rotor_speeds
    }
    /// Sets the actual rotor speeds (and holds them as the command).
    pub fn set_rotor_speeds(&mut self, speeds: PerRotor) {
        self.rotor_speeds = self.params.rotors.commands(&speeds);
        self.rotor_cmd = self.rotor_speeds;
    }
    pub fn joints(&self) -> &JointState {
        &self.joints
    }
    pub fn set_joints(&mut self, joints: JointState) {
        self.joints = joints;
        self.refresh_frame();
    }
    pub fn load_kg(&self) -> f64 {
        self.load_kg
    }
    /// The gripper opens: the payload leaves the system with its own momentum.
    pub fn release_load(&mut self) {
        self.load_kg = 0.0;
        self.refresh_frame();
    }
    pub fn set_load(&mut self, load_kg: f64) {
        self.load_kg = load_kg.max(0.0);
        self.refresh_frame();
    }
    fn refresh_frame(&mut self) {
        self.frame = ArmFrame::new(&self.params, &self.chain, &self.joints, self.load_kg);
    }
    /// Total mass of the flying system now, kg.
    pub fn mass(&self) -> f64 {
        self.params.body_mass + self.params.arm.mass() + self.load_kg
    }

    /// Advances by `h` seconds. Rotor commands are held over the step (the
    /// motors lag behind them); the joints move from their present state to
    /// `joints_end` along a quintic; the external load is held (its force keeps its world
    /// direction as the body turns).
    pub fn step(
        &mut self,
        h: f64,
        rotor_cmd: &PerRotor,
        joints_end: &JointState,
        disturbance: ExternalLoad,
    ) {
        let cmd = self.params.rotors.commands(rotor_cmd);
        let path = JointPath::new(&self.joints, joints_end, h);
        let decay_half = (-0.5 * h / self.params.rotors.tau_s).exp();
        let decay_full = decay_half * decay_half;
        let speeds_at = |decay: f64| -> PerRotor {
            let mut w = cmd;
            for (wi, now) in w.iter_mut().zip(&self.rotor_speeds) {
                *wi += (now - *wi) * decay;
            }
            w
        };
        let (w_mid, w_end) = (speeds_at(decay_half), speeds_at(decay_full));
        // A held arm keeps its mass properties over the step: evaluate them once.
        let held = *joints_end == self.joints
            && (0..JOINTS).all(|i| self.joints.qd[i] == 0.0 && self.joints.qdd[i] == 0.0);
        let fresh = (!held).then(|| {
            let mid = path.at(0.5 * h);
            (
                ArmFrame::new(&self.params, &self.chain, &mid, self.load_kg),
                ArmFrame::new(&self.params, &self.chain, joints_end, self.load_kg),
            )
        });
        let (f_mid, f_end) = match &fresh {
            Some((mid, end)) => (mid, end),
            None => (&self.frame, &self.frame),
        };

        let y0 = self.body;
        let k1 = self.derivative(&y0, &self.rotor_speeds, &self.frame, &disturbance);
        let y1 = y0.plus(&k1, 0.5 * h);
        let k2 = self.derivative(&y1, &w_mid, f_mid, &disturbance);
        let y2 = y0.plus(&k2, 0.5 * h);
        let k3 = self.derivative(&y2, &w_mid, f_mid, &disturbance);
        let y3 = y0.plus(&k3, h);
        let k4 = self.derivative(&y3, &w_end, f_end, &disturbance);
        let mut y = y0
            .plus(&k1, h / 6.0)
            .plus(&k2, h / 3.0)
            .plus(&k3, h / 3.0)
            .plus(&k4, h / 6.0);
        y.attitude = y.attitude.normalize();

        self.body = y;
        self.rotor_speeds = w_end;
        self.joints = *joints_end;
        if let Some((_, end)) = fresh {
            self.frame = end;
        }
        self.rotor_cmd = cmd;
        self.disturbance = disturbance;
    }

    fn derivative(
        &self,
        y: &BodyState,
        speeds: &PerRotor,
        frame: &ArmFrame,
        dist: &ExternalLoad,
    ) -> BodyState {
        let rot = y.rotation();
        let (lin_body, ang) = self.accelerations(y, &rot, speeds, frame, dist);
        y.derivative(rot * lin_body, ang)
    }

    /// B's inertial linear acceleration (in B) and angular acceleration.
    fn accelerations(
        &self,
        y: &BodyState,
        rot: &M3,
        speeds: &PerRotor,
        frame: &ArmFrame,
        dist: &ExternalLoad,
    ) -> (V3, V3) {
        let p = &self.params;
        let w = y.rate;
        let g_b = rot.tr_mul(&V3::new(0.0, 0.0, p.gravity));
        let arm = &frame.motion;

        // The parts of every CoM's inertial acceleration not due to (a, α),
        // and their moments; then the rotational bias of each rigid body.
        let mut f_bias = V3::zeros();
        let mut t_bias = w.cross(&(p.body_inertia * w));
        let mut add_point = |m: f64, r: &V3, v: &V3, a: &V3| {
            let acc = m * (w.cross(&w.cross(r)) + 2.0 * w.cross(v) + a);
            f_bias += acc;
            t_bias += r.cross(&acc);
        };
        for (link, lm) in p.arm.links.iter().zip(&arm.links) {
            add_point(link.mass, &lm.com.p, &lm.com.v, &lm.com.a);
        }
        if self.load_kg > 0.0 {
            add_point(self.load_kg, &arm.payload.p, &arm.payload.v, &arm.payload.a);
        }
        for (inertia_b, lm) in frame.inertia_b.iter().zip(&arm.links) {
            let spin = w + lm.w;
            t_bias += inertia_b * (lm.dw + w.cross(&lm.w)) + spin.cross(&(inertia_b * spin));
        }

        let (f_rot, t_rot) = p.rotors.wrench(speeds);
        let (f_ext, t_ext) = dist.wrench_body(rot);
        let (mass, s) = (frame.mass, &frame.first_moment);
        let rhs_f = f_rot + f_ext + mass * g_b - f_bias;
        let rhs_t = t_rot + s.cross(&g_b) + t_ext - t_bias;
        let ang = frame.inertia_com_inv * (rhs_t - s.cross(&rhs_f) / mass);
        let lin = (rhs_f + s.cross(&ang)) / mass;
        (lin, ang)
    }

    /// B's linear (in B, inertial) and angular acceleration now, with the
    /// inputs of the last step.
    pub fn current_accelerations(&self) -> (V3, V3) {
        let rot = self.body.rotation();
        self.accelerations(
            &self.body,
            &rot,
            &self.rotor_speeds,
            &self.frame,
            &self.disturbance,
        )
    }

    /// What an accelerometer at B's origin measures: specific force in B, m/s².
    pub fn specific_force(&self) -> V3 {
        let rot = self.body.rotation();
        let (lin, _) = self.accelerations(
            &self.body,
            &rot,
            &self.rotor_speeds,
            &self.frame,
            &self.disturbance,
        );
        lin - rot.tr_mul(&V3::new(0.0, 0.0, self.params.gravity))
    }

    /// The bodies of the system in the world for a given body state and joint pose.
    pub fn mass_elements(&self, body: &BodyState, joints: &JointState) -> [MassElement; ELEMENTS] {
        let p = &self.params;
        let rot = body.rotation();
        let arm = p.arm.motion(joints);
        let mut out = [MassElement {
            mass: p.body_mass,
            position: body.position,
            rotation: rot,
            inertia: p.body_inertia,
        }; ELEMENTS];
        for (i, (link, lm)) in p.arm.links.iter().zip(&arm.links).enumerate() {
            out[i + 1] = MassElement {
                mass: link.mass,
                position: body.position + rot * lm.com.p,
                rotation: rot * lm.rot,
                inertia: link.inertia,
            };
        }
        out[5] = MassElement {
            mass: self.load_kg,
            position: body.position + rot * arm.payload.p,
            rotation: rot,
            inertia: M3::zeros(),
        };
        out
    }

    /// The system CoM in NED.
    pub fn com(&self) -> V3 {
        let el = self.mass_elements(&self.body, &self.joints);
        el.iter().map(|e| e.mass * e.position).sum::<V3>() / el.iter().map(|e| e.mass).sum::<f64>()
    }

    /// Roll, pitch, yaw (ZYX) of the body, rad.
    pub fn euler(&self) -> (f64, f64, f64) {
        UnitQuaternion::new_normalize(self.body.attitude).euler_angles()
    }

    /// Force (B) and torque about B's origin that the rotors make now.
    pub fn rotor_wrench(&self) -> (V3, V3) {
        self.params.rotors.wrench(&self.rotor_speeds)
    }
}

/// What depends on the pose and payload only: the arm's relative motion,
/// the links' inertias in B and the composite mass properties about B.
#[derive(Debug, Clone, Copy)]
struct ArmFrame {
    motion: ArmMotion,
    inertia_b: [M3; JOINTS],
    mass: f64,
    first_moment: V3,
    /// Inverse of the system's inertia about its CoM (the Schur complement).
    inertia_com_inv: M3,
}

impl ArmFrame {
    fn new(p: &PlantParams, chain: &Chain, joints: &JointState, load_kg: f64) -> ArmFrame {
        let motion = chain.motion(joints);
        let mut inertia_b = [M3::zeros(); JOINTS];
        for ((ib, lm), link) in inertia_b.iter_mut().zip(&motion.links).zip(&p.arm.links) {
            *ib = lm.rot * link.inertia * lm.rot.transpose();
        }
        let mut mass = p.body_mass;
        let mut first_moment = V3::zeros();
        let mut inertia_o = p.body_inertia + inertia_b.iter().sum::<M3>();
        let mut add_point = |m: f64, r: &V3| {
            mass += m;
            first_moment += m * r;
            inertia_o += m * (M3::from_diagonal_element(r.norm_squared()) - r * r.transpose());
        };
        for (link, lm) in p.arm.links.iter().zip(&motion.links) {
            add_point(link.mass, &lm.com.p);
        }
        if load_kg > 0.0 {
            add_point(load_kg, &motion.payload.p);
        }
        let s_skew = first_moment.cross_matrix();
        let inertia_com = inertia_o + s_skew * s_skew / mass;
        // Positive definite for any pose; a singular one would mean a broken model.
        let inertia_com_inv = inertia_com.try_inverse().unwrap_or_else(M3::zeros);
        ArmFrame {
            motion,
            inertia_b,
            mass,
            first_moment,
            inertia_com_inv,
        }
    }
}
