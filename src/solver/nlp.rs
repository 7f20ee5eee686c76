//! The swing NLP at one point: objective, gradient, plane constraints and their Jacobian, and the
//! exact Hessian of the Lagrangian (method.md eqs 12, 14, 15).

use super::SwingProblem;
use crate::model::{ArmModel, ArmPose, JOINTS, POINTS, torque_jacobian_from_moment};
use nalgebra::{Matrix3x4, Matrix4, Vector3, Vector4};

/// Everything the SQP needs at one iterate.
#[derive(Debug, Clone, Copy)]
pub struct NlpPoint {
    pub q: [f64; JOINTS],
    pub pose: ArmPose,
    pub tau: [f64; 3],
    pub objective: f64,
    pub gradient: Vector4<f64>,
    /// `c_i = p_ci.z − d_s` (feasible when all ≥ 0).
    pub constraints: [f64; JOINTS],
    /// Row i is `∇c_i`.
    pub constraint_jacobian: Matrix4<f64>,
    torque_jacobian: Matrix3x4<f64>,
    /// `W1 (τ − τ_t)`.
    weighted_error: Vector3<f64>,
}

/// Objective value and constraints only (for line searches).
pub fn objective_and_constraints(
    model: &ArmModel,
    p: &SwingProblem,
    q: &[f64; JOINTS],
) -> (f64, [f64; JOINTS], [f64; 3]) {
    let pose = model.pose(q);
    let tau = model
        .mass_moment(&pose, p.load_kg)
        .cross(&Vector3::from(p.gravity_body));
    (
        objective(p, q, &tau),
        ArmModel::plane_constraints(&pose, p.d_s),
        tau.into(),
    )
}

/// `F(q̂) = ½ eᵀW1e + ½ (q̂ − q)ᵀW2(q̂ − q)` with `e = τ − τ_t`.
fn objective(p: &SwingProblem, q: &[f64; JOINTS], tau: &Vector3<f64>) -> f64 {
    let torque_term: f64 = (0..3)
        .map(|k| p.w1[k] * (tau[k] - p.tau_target[k]).powi(2))
        .sum();
    let step_term: f64 = (0..JOINTS)
        .map(|j| p.w2[j] * (q[j] - p.q_now[j]).powi(2))
        .sum();
    0.5 * (torque_term + step_term)
}

/// Total violation `Σ max(0, −c_i)` of the plane constraints.
pub fn violation(constraints: &[f64; JOINTS]) -> f64 {
    constraints.iter().map(|c| (-c).max(0.0)).sum()
}

impl NlpPoint {
    /// Evaluates the NLP and its first derivatives at `q`.
    pub fn new(model: &ArmModel, p: &SwingProblem, q: [f64; JOINTS]) -> NlpPoint {
        let pose = model.pose(&q);
        let g = Vector3::from(p.gravity_body);
        let tau = model.mass_moment(&pose, p.load_kg).cross(&g);
        let torque_jacobian = torque_jacobian_from_moment(
            &model.mass_moment_jacobian(&pose, p.load_kg),
            &p.gravity_body,
        );
        let weighted_error = Vector3::from_fn(|k, _| p.w1[k] * (tau[k] - p.tau_target[k]));
        let step = Vector4::from_fn(|j, _| p.w2[j] * (q[j] - p.q_now[j]));
        NlpPoint {
            q,
            pose,
            tau: tau.into(),
            objective: objective(p, &q, &tau),
            gradient: torque_jacobian.transpose() * weighted_error + step,
            constraints: ArmModel::plane_constraints(&pose, p.d_s),
            constraint_jacobian: ArmModel::plane_jacobian(&pose),
            torque_jacobian,
            weighted_error,
        }
    }

    /// Exact Hessian of the Lagrangian `F − Σ λ_i c_i` for plane multipliers `lambda`.
    pub fn lagrangian_hessian(
        &self,
        model: &ArmModel,
        p: &SwingProblem,
        lambda: &[f64; JOINTS],
    ) -> Matrix4<f64> {
        let w1 = Vector3::from(p.w1);
        let jt = self.torque_jacobian;
        let gauss_newton = jt.transpose() * Matrix3x4::from_fn(|r, c| w1[r] * jt[(r, c)]);
        // rᵀτ = rᵀ(M × g) = M·(g × r): the torque curvature weights each point by m_k (g × r).
        let g_cross_r = Vector3::from(p.gravity_body).cross(&self.weighted_error);
        let masses = model.point_masses(p.load_kg);
        let weights: [Vector3<f64>; POINTS] = std::array::from_fn(|k| {
            let plane = if k < JOINTS { lambda[k] } else { 0.0 };
            g_cross_r * masses[k] - Vector3::z() * plane
        });
        let mut h = gauss_newton + ArmModel::weighted_point_hessian(&self.pose, &weights);
        for j in 0..JOINTS {
            h[(j, j)] += p.w2[j];
        }
        h
    }

    /// Whether every plane constraint holds to `tol`.
    pub fn is_feasible(&self, tol: f64) -> bool {
        self.constraints.iter().all(|&c| c >= -tol)
    }
}
