//! The swing problem, its solution, and the ways a solve can end.

use crate::config::SolverConfig;
use std::time::Duration;

/// One instance of the swing NLP.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SwingProblem {
    /// Torque the swing should make, body frame, N·m.
    pub tau_target: [f64; 3],
    /// Present joint vector, rad (the W2 term penalises the step from it).
    pub q_now: [f64; 4],
    /// Payload held, kg.
    pub load_kg: f64,
    /// Gravity in the body frame, m/s².
    pub gravity_body: [f64; 3],
    /// Diagonal of W1.
    pub w1: [f64; 3],
    /// Diagonal of W2.
    pub w2: [f64; 4],
    /// Every link CoM must satisfy `p.z ≥ d_s`, m.
    pub d_s: f64,
}

impl SwingProblem {
    /// A problem with the configured weights and plane in level hover (`g_B = (0, 0, g)`).
    pub fn new(
        config: &SolverConfig,
        tau_target: [f64; 3],
        q_now: [f64; 4],
        load_kg: f64,
        gravity: f64,
    ) -> Self {
        SwingProblem {
            tau_target,
            q_now,
            load_kg,
            gravity_body: [0.0, 0.0, gravity],
            w1: config.w1,
            w2: config.w2,
            d_s: config.d_s_m,
        }
    }

    /// Checks that every input is finite and in range.
    pub fn validate(&self) -> Result<(), SolveError> {
        let finite = |field: &'static str, values: &[f64]| {
            values
                .iter()
                .position(|v| !v.is_finite())
                .map_or(Ok(()), |index| Err(SolveError::NonFinite { field, index }))
        };
        finite("tau_target", &self.tau_target)?;
        finite("q_now", &self.q_now)?;
        finite("load_kg", &[self.load_kg])?;
        finite("gravity_body", &self.gravity_body)?;
        finite("w1", &self.w1)?;
        finite("w2", &self.w2)?;
        finite("d_s", &[self.d_s])?;
        let negative = |field: &'static str, values: &[f64]| {
            values
                .iter()
                .position(|v| *v < 0.0)
                .map_or(Ok(()), |index| Err(SolveError::Negative { field, index }))
        };
        negative("load_kg", &[self.load_kg])?;
        negative("w1", &self.w1)?;
        if let Some(index) = self.w2.iter().position(|v| *v <= 0.0) {
            return Err(SolveError::NotPositive { field: "w2", index });
        }
        Ok(())
    }
}

/// How a solve ended. Every status comes with a feasible pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SolveStatus {
    /// Converged to a KKT point.
    Solved,
    /// The iteration cap was hit; the best feasible iterate is returned.
    IterationLimit,
    /// The time budget ran out; the best feasible iterate is returned.
    TimeLimit,
    /// The line search could not make progress; the best feasible iterate is returned.
    Stalled,
    /// No feasible iterate was found from the start; the configured fallback pose is returned.
    FallbackPose,
}

impl SolveStatus {
    /// The word `aadc solve` prints.
    pub fn as_str(self) -> &'static str {
        match self {
            SolveStatus::Solved => "solved",
            SolveStatus::IterationLimit => "iteration_limit",
            SolveStatus::TimeLimit => "time_limit",
            SolveStatus::Stalled => "stalled",
            SolveStatus::FallbackPose => "fallback_pose",
        }
    }
}

impl std::fmt::Display for SolveStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A solve's result: always within the joint bounds and above the plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SwingSolution {
    pub q: [f64; 4],
    /// Model torque at `q`, N·m.
    pub tau: [f64; 3],
    /// F at `q`.
    pub objective: f64,
    pub status: SolveStatus,
    pub iterations: u32,
    /// QPs that needed clarabel (the rest were certified dense solves).
    pub clarabel_solves: u32,
    pub solve_time: Duration,
}

/// Why no pose could be given.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SolveError {
    #[error("input `{field}`[{index}] is not a finite number")]
    NonFinite { field: &'static str, index: usize },
    #[error("input `{field}`[{index}] is negative")]
    Negative { field: &'static str, index: usize },
    #[error("input `{field}`[{index}] must be positive")]
    NotPositive { field: &'static str, index: usize },
    #[error("warm start [{index}] is not a finite number")]
    NonFiniteWarmStart { index: usize },
    #[error(
        "no pose satisfies the plane constraint d_s = {d_s} m from this start, and the fallback pose does not either"
    )]
    NoFeasiblePose { d_s: f64 },
    #[error("QP solver could not be set up: {0}")]
    Setup(String),
}
