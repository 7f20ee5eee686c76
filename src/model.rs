//! The arm's kinematics and hover coupling torque (method.md eqs 6-9, 11, 13).
//!
//! Modified DH after Craig, with the corrected eq 8. Every point the torque needs (the link
//! centres of mass and the payload) is a point fixed in some link, so its first and second
//! derivatives follow from the joint axes alone: `∂p/∂q_j = z_j × (p − o_j)` and
//! `∂²p/∂q_j∂q_k = z_a × (z_b × (p − o_b))` with `a = min(j,k)`, `b = max(j,k)`.

use crate::config::{ArmConfig, Config, DhRow};
use nalgebra::{Matrix3, Matrix3x4, Matrix4, Vector3};

/// Number of joints.
pub const JOINTS: usize = 4;
/// Points whose positions enter the torque: four link CoMs, then the payload.
pub const POINTS: usize = JOINTS + 1;

/// The arm model, built once from the configuration.
#[derive(Debug, Clone)]
pub struct ArmModel {
    dh: [DhRow; JOINTS],
    masses: [f64; JOINTS],
    coms_local: [Vector3<f64>; JOINTS],
    payload_local: Vector3<f64>,
    mount: Vector3<f64>,
    vehicle_mass: f64,
    /// Lower joint limits, rad.
    pub q_min: [f64; JOINTS],
    /// Upper joint limits, rad.
    pub q_max: [f64; JOINTS],
}

/// Frames and points of the arm at one pose, all in the body frame.
#[derive(Debug, Clone, Copy)]
pub struct ArmPose {
    /// Joint axis of joint i (z of DH frame i).
    pub axes: [Vector3<f64>; JOINTS],
    /// Origin of DH frame i (a point on joint i's axis).
    pub origins: [Vector3<f64>; JOINTS],
    /// Points: link CoMs 1..4, then the payload point (fixed in link 4).
    pub points: [Vector3<f64>; POINTS],
}

/// The last joint that moves point `k` (points 0..3 are links 1..4; the payload is on link 4).
fn last_joint(k: usize) -> usize {
    k.min(JOINTS - 1)
}

/// Homogeneous transform of one modified-DH row (corrected eq 8: last entry `+cos α`).
fn dh_transform(row: &DhRow, q: f64) -> (Matrix3<f64>, Vector3<f64>) {
    let (st, ct) = (q + row.theta_offset_rad).sin_cos();
    let (sa, ca) = row.alpha_rad.sin_cos();
    let r = Matrix3::new(ct, -st, 0.0, st * ca, ct * ca, -sa, st * sa, ct * sa, ca);
    let p = Vector3::new(row.a_m, -row.d_m * sa, row.d_m * ca);
    (r, p)
}

impl ArmModel {
    /// The model of the configured arm on the configured vehicle.
    pub fn new(config: &Config) -> ArmModel {
        ArmModel::from_arm(&config.arm, config.vehicle.mass_kg)
    }

    /// The model from the arm section and the vehicle's own mass (for the whole-vehicle CoM).
    pub fn from_arm(arm: &ArmConfig, vehicle_mass_kg: f64) -> ArmModel {
        ArmModel {
            dh: arm.dh,
            masses: arm.links.map(|l| l.mass_kg),
            coms_local: arm.links.map(|l| Vector3::from(l.com_m)),
            payload_local: Vector3::from(arm.payload_point_m),
            mount: Vector3::from(arm.mount_m),
            vehicle_mass: vehicle_mass_kg,
            q_min: arm.q_min_rad,
            q_max: arm.q_max_rad,
        }
    }

    /// Link masses, kg.
    pub fn masses(&self) -> [f64; JOINTS] {
        self.masses
    }

    /// Forward kinematics at `q`.
    pub fn pose(&self, q: &[f64; JOINTS]) -> ArmPose {
        let mut rot = Matrix3::identity();
        let mut pos = self.mount;
        let mut axes = [Vector3::zeros(); JOINTS];
        let mut origins = [Vector3::zeros(); JOINTS];
        let mut points = [Vector3::zeros(); POINTS];
        for i in 0..JOINTS {
            let (r, p) = dh_transform(&self.dh[i], q[i]);
            pos += rot * p;
            rot *= r;
            axes[i] = rot.column(2).into_owned();
            origins[i] = pos;
            points[i] = pos + rot * self.coms_local[i];
        }
        points[JOINTS] = origins[JOINTS - 1] + rot * self.payload_local;
        ArmPose {
            axes,
            origins,
            points,
        }
    }

    /// Link centres of mass in the body frame at `q`, m.
    pub fn link_coms(&self, q: &[f64; JOINTS]) -> [[f64; 3]; JOINTS] {
        let pose = self.pose(q);
        std::array::from_fn(|i| pose.points[i].into())
    }

    /// Point masses: the four links, then the payload.
    pub fn point_masses(&self, load_kg: f64) -> [f64; POINTS] {
        let m = self.masses;
        [m[0], m[1], m[2], m[3], load_kg]
    }

    /// First moment of the arm's mass about the body origin, `Σ m_k p_k`, kg·m.
    pub fn mass_moment(&self, pose: &ArmPose, load_kg: f64) -> Vector3<f64> {
        let m = self.point_masses(load_kg);
        (0..POINTS).map(|k| pose.points[k] * m[k]).sum()
    }

    /// Hover coupling torque `τ_cd = (Σ m_k p_k) × g_B`, N·m (eq 13).
    pub fn torque(&self, q: &[f64; JOINTS], load_kg: f64, g_body: &[f64; 3]) -> [f64; 3] {
        let pose = self.pose(q);
        self.mass_moment(&pose, load_kg)
            .cross(&Vector3::from(*g_body))
            .into()
    }

    /// Jacobian `∂p_k/∂q` of point `k` (3×4).
    pub fn point_jacobian(pose: &ArmPose, k: usize) -> Matrix3x4<f64> {
        let mut jac = Matrix3x4::zeros();
        for j in 0..=last_joint(k) {
            let col = pose.axes[j].cross(&(pose.points[k] - pose.origins[j]));
            jac.set_column(j, &col);
        }
        jac
    }

    /// Jacobian of the mass moment `Σ m_k p_k` (3×4).
    pub fn mass_moment_jacobian(&self, pose: &ArmPose, load_kg: f64) -> Matrix3x4<f64> {
        let m = self.point_masses(load_kg);
        (0..POINTS)
            .map(|k| ArmModel::point_jacobian(pose, k) * m[k])
            .sum()
    }

    /// Jacobian of the coupling torque `∂τ_cd/∂q` (3×4).
    pub fn torque_jacobian(
        &self,
        q: &[f64; JOINTS],
        load_kg: f64,
        g_body: &[f64; 3],
    ) -> Matrix3x4<f64> {
        let pose = self.pose(q);
        torque_jacobian_from_moment(&self.mass_moment_jacobian(&pose, load_kg), g_body)
    }

    /// Plane constraints `c_i = p_ci.z − d_s ≥ 0`, i = links 1..4.
    pub fn plane_constraints(pose: &ArmPose, d_s: f64) -> [f64; JOINTS] {
        std::array::from_fn(|i| pose.points[i].z - d_s)
    }

    /// Jacobian of the plane constraints: row i is `∂p_ci.z/∂q`.
    pub fn plane_jacobian(pose: &ArmPose) -> Matrix4<f64> {
        let mut jac = Matrix4::zeros();
        for i in 0..JOINTS {
            jac.set_row(i, &ArmModel::point_jacobian(pose, i).row(2));
        }
        jac
    }

    /// `Σ_k w_k · ∂²p_k/∂q²` for one weight vector per point (symmetric 4×4).
    ///
    /// The Hessians of the torque (weights `m_k (g × r)` for `rᵀτ`) and of the plane
    /// constraints (weights `λ_i e_z`) are both of this form, so the solver gets the whole
    /// Lagrangian curvature from one call.
    pub fn weighted_point_hessian(
        pose: &ArmPose,
        weights: &[Vector3<f64>; POINTS],
    ) -> Matrix4<f64> {
        let mut h = Matrix4::zeros();
        for (k, w) in weights.iter().enumerate() {
            if *w == Vector3::zeros() {
                continue;
            }
            for b in 0..=last_joint(k) {
                let inner = pose.axes[b].cross(&(pose.points[k] - pose.origins[b]));
                for a in 0..=b {
                    let v = w.dot(&pose.axes[a].cross(&inner));
                    h[(a, b)] += v;
                    if a != b {
                        h[(b, a)] += v;
                    }
                }
            }
        }
        h
    }

    /// The arm's angular momentum about the body origin from its joint motion, N·m·s:
    /// `L = Σ m_k p_k × ṗ_k − S × Ṡ / M` with `S = Σ m_k p_k` and `M` the whole vehicle's
    /// mass. The second term is the floating base: the body moves against the arm's CoM,
    /// so the torque about the body's own CoM is smaller than on a fixed base. The arm's
    /// reaction torque on the body is `−dL/dt` (link rotational inertias, ~1e-4 kg·m²,
    /// are left out).
    pub fn momentum(&self, q: &[f64; JOINTS], qdot: &[f64; JOINTS], load_kg: f64) -> [f64; 3] {
        let pose = self.pose(q);
        let qd = nalgebra::Vector4::from(*qdot);
        let m = self.point_masses(load_kg);
        let own: Vector3<f64> = (0..POINTS)
            .map(|k| m[k] * pose.points[k].cross(&(ArmModel::point_jacobian(&pose, k) * qd)))
            .sum();
        let total = self.vehicle_mass + m.iter().sum::<f64>();
        let moment = self.mass_moment(&pose, load_kg);
        let moment_rate = self.mass_moment_jacobian(&pose, load_kg) * qd;
        (own - moment.cross(&moment_rate) / total).into()
    }

    /// The arm's share of the whole vehicle's inertia about the whole vehicle's CoM with the
    /// joints locked, kg·m²: `Σ m_k (|p_k|² 1 − p_k p_kᵀ) − (|S|² 1 − S Sᵀ) / M` (the body's own
    /// inertia about its CoM completes it; link rotational inertias are left out, as in
    /// [`ArmModel::momentum`]).
    pub fn locked_inertia(&self, q: &[f64; JOINTS], load_kg: f64) -> Matrix3<f64> {
        let pose = self.pose(q);
        let m = self.point_masses(load_kg);
        let about =
            |p: &Vector3<f64>| Matrix3::from_diagonal_element(p.norm_squared()) - p * p.transpose();
        let own: Matrix3<f64> = (0..POINTS).map(|k| m[k] * about(&pose.points[k])).sum();
        let total = self.vehicle_mass + m.iter().sum::<f64>();
        own - about(&self.mass_moment(&pose, load_kg)) / total
    }

    /// Whole-vehicle centre of mass offset from the body origin (the UAV's own CoM), m.
    pub fn vehicle_com(&self, q: &[f64; JOINTS], load_kg: f64) -> [f64; 3] {
        let pose = self.pose(q);
        let total = self.vehicle_mass + self.masses.iter().sum::<f64>() + load_kg;
        (self.mass_moment(&pose, load_kg) / total).into()
    }
}

/// `∂τ/∂q` from the mass-moment Jacobian: `τ = M × g`, so each column is `∂M/∂q_j × g`.
pub fn torque_jacobian_from_moment(
    moment_jac: &Matrix3x4<f64>,
    g_body: &[f64; 3],
) -> Matrix3x4<f64> {
    let g = Vector3::from(*g_body);
    let mut jac = Matrix3x4::zeros();
    for j in 0..JOINTS {
        jac.set_column(j, &moment_jac.column(j).cross(&g));
    }
    jac
}

#[cfg(test)]
mod tests;
