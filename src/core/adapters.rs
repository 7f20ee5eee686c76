//! The real arm model and swing solver behind the core's traits.

use nalgebra::{Matrix3, Vector3};

use super::arm::{ArmPhysics, SwingPlan, SwingPlanner, SwingRequest};
use crate::config::Config;
use crate::model::ArmModel;
use crate::solver::{SolveError, SwingProblem, SwingSolver};

impl ArmPhysics for ArmModel {
    fn torque(&self, q: &[f64; 4], load_kg: f64, g_body: &Vector3<f64>) -> Vector3<f64> {
        Vector3::from(ArmModel::torque(self, q, load_kg, &(*g_body).into()))
    }
    fn momentum(&self, q: &[f64; 4], qd: &[f64; 4], load_kg: f64) -> Vector3<f64> {
        Vector3::from(ArmModel::momentum(self, q, qd, load_kg))
    }
    fn locked_inertia(&self, q: &[f64; 4], load_kg: f64) -> Matrix3<f64> {
        ArmModel::locked_inertia(self, q, load_kg)
    }
    fn link_coms(&self, q: &[f64; 4]) -> [Vector3<f64>; 4] {
        ArmModel::link_coms(self, q).map(Vector3::from)
    }
    fn limits(&self) -> ([f64; 4], [f64; 4]) {
        (self.q_min, self.q_max)
    }
}

/// The SQP solver of `crate::solver`, timed by itself.
pub struct SolverPlanner {
    solver: SwingSolver,
}

impl SolverPlanner {
    pub fn new(config: &Config) -> Result<Self, SolveError> {
        Ok(Self {
            solver: SwingSolver::new(config)?,
        })
    }
}

impl SwingPlanner for SolverPlanner {
    fn plan(&mut self, r: &SwingRequest) -> Result<SwingPlan, SolveError> {
        let problem = SwingProblem {
            tau_target: r.tau_target.into(),
            q_now: r.q_now,
            load_kg: r.load_kg,
            gravity_body: r.g_body.into(),
            w1: [r.w1; 3],
            w2: [r.w2; 4],
            d_s: r.d_s,
        };
        let s = self.solver.solve(&problem, Some(&r.warm_start))?;
        Ok(SwingPlan {
            q: s.q,
            tau: Vector3::from(s.tau),
            objective: s.objective,
            status: s.status,
            iterations: s.iterations,
            solve_us: s.solve_time.as_secs_f64() * 1e6,
        })
    }
}
