//! The SQP iteration: Hessian regularisation, QP step, l1-merit line search, best-feasible
//! bookkeeping and the stopping rules.

use super::clarabel_qp::ClarabelQp;
use super::nlp::{NlpPoint, objective_and_constraints, violation};
use super::problem::{SolveError, SolveStatus, SwingProblem, SwingSolution};
use super::qp::{ActiveSet, PLANE, Qp, QpSolution, ROWS};
use crate::config::Config;
use crate::model::{ArmModel, JOINTS};
use nalgebra::{Matrix4, Vector4};
use std::time::{Duration, Instant};

/// A plane constraint counts as met when `c ≥ −FEASIBILITY_TOL` (m).
pub const FEASIBILITY_TOL: f64 = 1e-10;
/// Smallest eigenvalue the regularised Hessian keeps, relative to its scale.
const MIN_CURVATURE: f64 = 1e-6;
/// Weight of the active rows' outer products in the convexified Hessian, relative to its scale.
const CONVEXIFY: f64 = 10.0;
/// Armijo constant of the merit line search.
const ARMIJO: f64 = 1e-4;
const MAX_BACKTRACKS: usize = 30;
/// Dense active-set rounds before falling back to clarabel.
const ACTIVE_SET_ROUNDS: usize = 8;

/// The swing solver, with its persistent QP back end and the last working set (a warm guess).
#[derive(Debug)]
pub struct SwingSolver {
    model: ArmModel,
    max_iterations: u32,
    max_time: Option<Duration>,
    step_tolerance: f64,
    max_step: f64,
    fallback_pose: [f64; JOINTS],
    clarabel: ClarabelQp,
    working_set: ActiveSet,
    plane_lambda: [f64; JOINTS],
}

/// The best feasible iterate so far.
#[derive(Debug, Clone, Copy)]
struct Best {
    q: [f64; JOINTS],
    tau: [f64; 3],
    objective: f64,
}

impl Best {
    fn of(x: &NlpPoint) -> Best {
        Best {
            q: x.q,
            tau: x.tau,
            objective: x.objective,
        }
    }
}

impl SwingSolver {
    /// A solver for the configured arm, limits and fallback (home) pose.
    pub fn new(config: &Config) -> Result<SwingSolver, SolveError> {
        let s = &config.solver;
        Ok(SwingSolver {
            model: ArmModel::new(config),
            max_iterations: s.max_iterations,
            max_time: (s.max_time_us > 0).then(|| Duration::from_micros(s.max_time_us)),
            step_tolerance: s.step_tolerance_rad,
            max_step: s.max_step_rad,
            fallback_pose: config.servos.home_pose_rad,
            clarabel: ClarabelQp::new().map_err(|e| SolveError::Setup(e.to_string()))?,
            working_set: ActiveSet::default(),
            plane_lambda: [0.0; JOINTS],
        })
    }

    /// The arm model the solver uses.
    pub fn model(&self) -> &ArmModel {
        &self.model
    }

    /// Replaces the iteration cap and time budget (`None`: no budget).
    pub fn set_limits(&mut self, max_iterations: u32, max_time: Option<Duration>) {
        self.max_iterations = max_iterations.max(1);
        self.max_time = max_time;
    }

    /// Forgets the working set and multipliers of earlier solves (the next solve is cold).
    pub fn forget_warm_start(&mut self) {
        self.working_set = ActiveSet::default();
        self.plane_lambda = [0.0; JOINTS];
    }

    /// F at `q` for `problem`.
    pub fn objective(&self, problem: &SwingProblem, q: &[f64; JOINTS]) -> f64 {
        objective_and_constraints(&self.model, problem, q).0
    }

    /// Largest violation of the bounds and plane constraints at `q` (0 when feasible).
    pub fn max_violation(&self, problem: &SwingProblem, q: &[f64; JOINTS]) -> f64 {
        let (_, c, _) = objective_and_constraints(&self.model, problem, q);
        let plane = c.iter().map(|v| (-v).max(0.0)).fold(0.0, f64::max);
        (0..JOINTS)
            .map(|j| {
                (self.model.q_min[j] - q[j])
                    .max(q[j] - self.model.q_max[j])
                    .max(0.0)
            })
            .fold(plane, f64::max)
    }

    /// Solves `problem` from `warm_start` (default: the present pose), timed by the wall clock.
    pub fn solve(
        &mut self,
        problem: &SwingProblem,
        warm_start: Option<&[f64; JOINTS]>,
    ) -> Result<SwingSolution, SolveError> {
        let t0 = Instant::now();
        self.solve_with_clock(problem, warm_start, &mut || t0.elapsed())
    }

    fn project(&self, q: &[f64; JOINTS]) -> [f64; JOINTS] {
        std::array::from_fn(|j| q[j].clamp(self.model.q_min[j], self.model.q_max[j]))
    }

    /// As [`SwingSolver::solve`], with `elapsed` giving the time since the solve began (the
    /// budget and the reported solve time use it; a simulation passes its own clock).
    pub fn solve_with_clock(
        &mut self,
        problem: &SwingProblem,
        warm_start: Option<&[f64; JOINTS]>,
        elapsed: &mut dyn FnMut() -> Duration,
    ) -> Result<SwingSolution, SolveError> {
        problem.validate()?;
        if let Some(w) = warm_start
            && let Some(index) = w.iter().position(|v| !v.is_finite())
        {
            return Err(SolveError::NonFiniteWarmStart { index });
        }
        let start = self.project(warm_start.unwrap_or(&problem.q_now));
        let mut lambda = if warm_start.is_some() {
            self.plane_lambda
        } else {
            [0.0; JOINTS]
        };
        let mut x = NlpPoint::new(&self.model, problem, start);
        let mut best = x.is_feasible(FEASIBILITY_TOL).then(|| Best::of(&x));
        let mut penalty = 1.0_f64;
        let mut status = SolveStatus::IterationLimit;
        let mut iterations = 0;
        let mut clarabel_solves = 0;
        while iterations < self.max_iterations {
            iterations += 1;
            let qp = self.subproblem(problem, &x, &lambda);
            let Some((step, slack, certified)) = self.step(&qp, &x, &mut clarabel_solves) else {
                status = SolveStatus::Stalled;
                break;
            };
            lambda = std::array::from_fn(|i| step.lambda[PLANE + i]);
            if certified {
                self.working_set = step.active;
            }
            let feasible = x.is_feasible(FEASIBILITY_TOL);
            // Converged when the step is tiny, or when the decrease the QP predicts is below
            // what f can resolve (the gradient's round-off then bounds the step).
            let predicted = -(x.gradient.dot(&step.d) + 0.5 * step.d.dot(&(qp.h * step.d)));
            let unresolvable = predicted.abs() <= 1e-15 * (1.0 + x.objective.abs());
            if step.d.amax() <= self.step_tolerance || (unresolvable && step.d.amax() < 1e-6) {
                status = if feasible {
                    SolveStatus::Solved
                } else {
                    SolveStatus::Stalled
                };
                break;
            }
            penalty = penalty.max(2.0 * lambda.iter().fold(0.0, |m: f64, l| m.max(*l)));
            match self.line_search(problem, &x, &qp, &step, slack, penalty) {
                Some(q) => x = NlpPoint::new(&self.model, problem, q),
                None => {
                    // No merit decrease along a step this short: round-off level, converged.
                    status = if feasible && step.d.amax() < 1e-7 {
                        SolveStatus::Solved
                    } else {
                        SolveStatus::Stalled
                    };
                    break;
                }
            }
            if x.is_feasible(FEASIBILITY_TOL) && best.is_none_or(|b| x.objective <= b.objective) {
                best = Some(Best::of(&x));
            }
            if self.max_time.is_some_and(|t| elapsed() > t) {
                status = SolveStatus::TimeLimit;
                break;
            }
        }
        self.plane_lambda = lambda;
        // A converged iterate is the answer (a slightly infeasible earlier one may have a lower F).
        if status == SolveStatus::Solved && x.is_feasible(FEASIBILITY_TOL) {
            best = Some(Best::of(&x));
        }
        let best = match best {
            Some(b) => b,
            None => {
                status = SolveStatus::FallbackPose;
                let fallback = NlpPoint::new(&self.model, problem, self.fallback_pose);
                if !fallback.is_feasible(0.0) {
                    return Err(SolveError::NoFeasiblePose { d_s: problem.d_s });
                }
                Best::of(&fallback)
            }
        };
        Ok(SwingSolution {
            q: best.q,
            tau: best.tau,
            objective: best.objective,
            status,
            iterations,
            clarabel_solves,
            solve_time: elapsed(),
        })
    }

    /// The QP at `x`: regularised Lagrangian Hessian, gradient, step box (bounds ∩ trust region).
    fn subproblem(&self, p: &SwingProblem, x: &NlpPoint, lambda: &[f64; JOINTS]) -> Qp {
        let lo = std::array::from_fn(|j| (self.model.q_min[j] - x.q[j]).max(-self.max_step));
        let hi = std::array::from_fn(|j| (self.model.q_max[j] - x.q[j]).min(self.max_step));
        let hessian = x.lagrangian_hessian(&self.model, p, lambda);
        let mut qp = Qp::new(
            hessian,
            x.gradient,
            lo,
            hi,
            &x.constraint_jacobian,
            &x.constraints,
        );
        qp.h = regularise(hessian, &qp.a, self.working_set);
        qp
    }

    /// The QP step: certified dense solve from the last working set plus the rows active at
    /// `x`; else clarabel (elastic when `x` is infeasible, or when the plain QP fails), its
    /// answer polished by a dense solve on the active set it found. Returns the step, the
    /// elastic slack and whether the step is certified.
    fn step(
        &mut self,
        qp: &Qp,
        x: &NlpPoint,
        clarabel_solves: &mut u32,
    ) -> Option<(QpSolution, f64, bool)> {
        let mut guess = self.working_set;
        for i in 0..ROWS {
            // Bounds the iterate sits on, and plane rows it (nearly) touches.
            let touching = if i < PLANE { 1e-12 } else { 1e-9 };
            if qp.b[i].abs() < touching {
                guess.insert(i);
            }
        }
        if let Some(s) = qp.solve_from(guess, ACTIVE_SET_ROUNDS) {
            return Some((s, 0.0, true));
        }
        let elastic_first = !x.is_feasible(0.0);
        *clarabel_solves += 1;
        let result = match self.clarabel.solve(qp, elastic_first) {
            Ok(r) => r,
            Err(_) if !elastic_first => {
                *clarabel_solves += 1;
                self.clarabel.solve(qp, true).ok()?
            }
            Err(_) => return None,
        };
        // The interior-point answer names the active rows (large multipliers); a dense solve on
        // them polishes it to an exact, certified vertex of the active set.
        let threshold = 1e-6 * (1.0 + result.lambda.iter().fold(0.0_f64, |m, l| m.max(*l)));
        let mut ranked: [usize; ROWS] = std::array::from_fn(|i| i);
        ranked.sort_unstable_by(|&i, &j| result.lambda[j].total_cmp(&result.lambda[i]));
        let mut active = ActiveSet::default();
        for &i in ranked
            .iter()
            .take(4)
            .filter(|&&i| result.lambda[i] > threshold)
        {
            active.insert(i);
        }
        if result.slack <= 1e-12
            && let Some(s) = qp.solve_from(active, ACTIVE_SET_ROUNDS)
        {
            return Some((s, 0.0, true));
        }
        let s = QpSolution {
            d: result.d,
            lambda: result.lambda,
            active,
        };
        Some((s, result.slack, false))
    }

    /// Backtracking on the l1 merit `F + ν Σ max(0, −c_i)`, with one second-order correction
    /// of the full step when a plane row is active (against the Maratos effect).
    fn line_search(
        &self,
        p: &SwingProblem,
        x: &NlpPoint,
        qp: &Qp,
        step: &QpSolution,
        slack: f64,
        penalty: f64,
    ) -> Option<[f64; JOINTS]> {
        let v0 = violation(&x.constraints);
        let merit0 = x.objective + penalty * v0;
        let slope = (x.gradient.dot(&step.d) - penalty * (v0 - slack)).min(-1e-300);
        let mut alpha = 1.0;
        for k in 0..MAX_BACKTRACKS {
            let q = self.advance(&x.q, &step.d, alpha);
            let (f, c, _) = objective_and_constraints(&self.model, p, &q);
            if f + penalty * violation(&c) <= merit0 + ARMIJO * alpha * slope {
                return Some(q);
            }
            if k == 0
                && step.active.has_plane()
                && let Some(corrected) = self.second_order_correction(qp, step, &c)
            {
                let q2 = self.advance(&q, &corrected, 1.0);
                let (f2, c2, _) = objective_and_constraints(&self.model, p, &q2);
                if f2 + penalty * violation(&c2) <= merit0 + ARMIJO * slope {
                    return Some(q2);
                }
            }
            alpha *= 0.5;
        }
        None
    }

    /// The least-norm correction `d̂` with `∇c_iᵀ d̂ = −c_i(q + d)` on the active plane rows and
    /// `d̂_j = 0` on the active bounds.
    fn second_order_correction(
        &self,
        qp: &Qp,
        step: &QpSolution,
        c_trial: &[f64; JOINTS],
    ) -> Option<Vector4<f64>> {
        let mut b = [0.0; ROWS];
        for i in step.active.iter().filter(|&i| i >= PLANE) {
            b[i] = -c_trial[i - PLANE];
        }
        let correction = Qp {
            h: Matrix4::identity(),
            g: Vector4::zeros(),
            a: qp.a,
            b,
        };
        correction.solve_equality(step.active).map(|s| s.d)
    }

    fn advance(&self, q: &[f64; JOINTS], d: &Vector4<f64>, alpha: f64) -> [f64; JOINTS] {
        std::array::from_fn(|j| {
            (q[j] + alpha * d[j]).clamp(self.model.q_min[j], self.model.q_max[j])
        })
    }
}

/// A positive definite model Hessian that equals `h` on the null space of the rows `active`
/// (the predicted active set), so that SQP steps stay Newton steps on the active face.
///
/// `h` itself when its eigenvalues are all above the floor; else `h + σ Σ a_i a_iᵀ` over the
/// active rows (which leaves the step on the face unchanged), if that is positive definite; else
/// the eigen-decomposition with the small eigenvalues raised to the floor.
fn regularise(h: Matrix4<f64>, rows: &[Vector4<f64>; ROWS], active: ActiveSet) -> Matrix4<f64> {
    let h = (h + h.transpose()) * 0.5;
    let scale = 1.0 + h.abs().max();
    let floor = MIN_CURVATURE * scale;
    let positive = |m: &Matrix4<f64>| (m - Matrix4::identity() * floor).cholesky().is_some();
    if positive(&h) {
        return h;
    }
    if !active.is_empty() {
        let mut convexified = h;
        for i in active.iter() {
            let a = rows[i];
            convexified += a * a.transpose() * (CONVEXIFY * scale / a.norm_squared().max(1e-300));
        }
        if positive(&convexified) {
            return convexified;
        }
    }
    let mut eig = h.symmetric_eigen();
    for v in eig.eigenvalues.iter_mut() {
        *v = v.max(floor);
    }
    eig.recompose()
}
