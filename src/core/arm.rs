//! The two things the core needs from the arm's model and the swing solver, as narrow traits,
//! so that the core is tested on its own and the shell and the simulation plug in the real ones.

use nalgebra::{Matrix3, Vector3};

use crate::solver::{SolveError, SolveStatus};

/// The arm's model: coupling torque and link centres of mass, body frame.
pub trait ArmPhysics: Send {
    /// The hover coupling torque `τ_cd(q, m_l)` (method.md eq 11/13), N·m.
    fn torque(&self, q: &[f64; 4], load_kg: f64, g_body: &Vector3<f64>) -> Vector3<f64>;
    /// The arm's angular momentum from its joint motion `qd` (rad/s), N·m·s, body frame.
    fn momentum(&self, q: &[f64; 4], qd: &[f64; 4], load_kg: f64) -> Vector3<f64>;
    /// The arm's share of the whole vehicle's inertia with the joints locked, kg·m².
    fn locked_inertia(&self, q: &[f64; 4], load_kg: f64) -> Matrix3<f64>;
    /// The four links' centres of mass in the body frame, m.
    fn link_coms(&self, q: &[f64; 4]) -> [Vector3<f64>; 4];
    /// Joint limits `(q_lo, q_hi)`, rad.
    fn limits(&self) -> ([f64; 4], [f64; 4]);
}

/// One swing NLP to solve (method.md eqs 12, 14, 15).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SwingRequest {
    pub tau_target: Vector3<f64>,
    /// The present pose `q` the W2 term penalises the step from.
    pub q_now: [f64; 4],
    /// Where the iteration starts (the previous solution).
    pub warm_start: [f64; 4],
    pub load_kg: f64,
    pub g_body: Vector3<f64>,
    /// Scalar weights on the diagonals of W1 and W2.
    pub w1: f64,
    pub w2: f64,
    /// Minimum link CoM depth below the propeller plane, m.
    pub d_s: f64,
}

/// A solver's answer: always a feasible pose, with how it got there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SwingPlan {
    pub q: [f64; 4],
    /// The model torque at `q`.
    pub tau: Vector3<f64>,
    pub objective: f64,
    pub status: SolveStatus,
    pub iterations: u32,
    /// The solver's own time, µs (measured by the solver or its adapter, never by the core).
    pub solve_us: f64,
}

/// The swing solver.
pub trait SwingPlanner: Send {
    fn plan(&mut self, request: &SwingRequest) -> Result<SwingPlan, SolveError>;
}
