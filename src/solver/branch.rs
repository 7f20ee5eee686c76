//! Branch escape (method.md, "Known limitation"): the W2 term keeps each solve near the present
//! branch, so a joint parked at a bound can leave a torque unreachable that another branch
//! reaches. When the residual stays large, search from a few starts spread over the joint range
//! for a pose whose residual is clearly smaller and that a straight joint-space move reaches
//! without leaving the bounds or crossing the plane. Moving there at a limited speed is the
//! caller's job.

use super::{SwingProblem, SwingSolver};
use crate::model::ArmModel;

/// Base-joint angles of the starts, as fractions of π.
const BASE_FRACTIONS: [f64; 7] = [-0.95, -0.6, -0.25, 0.0, 0.25, 0.6, 0.95];
/// Shapes of joints 2-4 for each base angle.
const SHAPES: [[f64; 3]; 3] = [[0.0, 0.0, 0.0], [0.8, -0.6, 0.3], [-0.8, 0.6, -0.3]];
/// Joint-space spacing of the feasibility samples along a move, rad.
const PATH_STEP: f64 = 0.01;

/// A better branch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BranchPose {
    /// The pose to move to (feasible, and so is the straight move to it).
    pub q: [f64; 4],
    /// `‖τ(q) − τ_t‖` there, N·m.
    pub residual_nm: f64,
    /// `‖τ − τ_t‖` at the present branch's solution, N·m.
    pub present_residual_nm: f64,
}

/// When the search is worth its cost and when its answer is worth the move.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BranchCriteria {
    /// Search only when the present residual exceeds this, N·m.
    pub min_residual_nm: f64,
    /// Accept a branch only when its residual is below this fraction of the present one.
    pub improvement: f64,
}

impl Default for BranchCriteria {
    fn default() -> Self {
        BranchCriteria {
            min_residual_nm: 0.05,
            improvement: 0.5,
        }
    }
}

fn residual(model: &ArmModel, p: &SwingProblem, q: &[f64; 4]) -> f64 {
    let tau = model.torque(q, p.load_kg, &p.gravity_body);
    (0..3)
        .map(|k| (tau[k] - p.tau_target[k]).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// Whether every sample of the straight move `from → to` (spacing [`PATH_STEP`]) is within the
/// bounds and has every link CoM at least `d_s` below the propeller plane.
pub fn straight_move_is_feasible(
    model: &ArmModel,
    d_s: f64,
    from: &[f64; 4],
    to: &[f64; 4],
) -> bool {
    let span = (0..4).map(|j| (to[j] - from[j]).abs()).fold(0.0, f64::max);
    let steps = (span / PATH_STEP).ceil().max(1.0) as usize;
    (0..=steps).all(|k| {
        let s = k as f64 / steps as f64;
        let q: [f64; 4] = std::array::from_fn(|j| from[j] + s * (to[j] - from[j]));
        let in_bounds = (0..4).all(|j| model.q_min[j] <= q[j] && q[j] <= model.q_max[j]);
        in_bounds
            && ArmModel::plane_constraints(&model.pose(&q), d_s)
                .iter()
                .all(|c| *c >= 0.0)
    })
}

impl SwingSolver {
    /// Looks for a better branch for `problem` (whose `q_now` is the present pose), given the
    /// present branch's solution `present`. `None` when the present residual is small, or no
    /// start gives a clearly better pose reachable by a straight feasible move.
    pub fn find_better_branch(
        &mut self,
        problem: &SwingProblem,
        present: &[f64; 4],
        criteria: &BranchCriteria,
    ) -> Option<BranchPose> {
        let model = self.model().clone();
        let present_residual = residual(&model, problem, present);
        if present_residual <= criteria.min_residual_nm {
            return None;
        }
        let mut best: Option<BranchPose> = None;
        for base in BASE_FRACTIONS {
            for shape in SHAPES {
                let start: [f64; 4] = std::array::from_fn(|j| {
                    let v = if j == 0 {
                        base * std::f64::consts::PI
                    } else {
                        shape[j - 1]
                    };
                    v.clamp(model.q_min[j], model.q_max[j])
                });
                // Solve near this start: the step penalty is measured from it, not from the
                // present pose, so the solve settles in the start's branch.
                let mut local = *problem;
                local.q_now = start;
                if self.max_violation(&local, &start) > 0.0 {
                    continue;
                }
                self.forget_warm_start();
                let Ok(sol) = self.solve(&local, None) else {
                    continue;
                };
                let r = residual(&model, problem, &sol.q);
                let better = r < criteria.improvement * present_residual
                    && best.is_none_or(|b| r < b.residual_nm)
                    && straight_move_is_feasible(&model, problem.d_s, &problem.q_now, &sol.q);
                if better {
                    best = Some(BranchPose {
                        q: sol.q,
                        residual_nm: r,
                        present_residual_nm: present_residual,
                    });
                }
            }
        }
        self.forget_warm_start();
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    fn solver() -> SwingSolver {
        let mut s = SwingSolver::new(&Config::default()).unwrap();
        s.set_limits(50, None);
        s
    }

    #[test]
    fn base_joint_parked_at_its_bound_escapes_to_another_branch() {
        let mut s = solver();
        let config = Config::default();
        // The arm points backwards with q1 at -π; the target is the torque of a pose on the
        // other side of the ±π seam, reachable from there.
        let goal_pose = [2.6, 1.2, -0.6, 0.4];
        let tau = s.model().torque(&goal_pose, 0.4, &[0.0, 0.0, 9.81]);
        let mut q = [-std::f64::consts::PI, 0.3, 0.2, 0.1];
        // Repeated solves from the present pose, as the daemon runs them: stuck on this branch.
        for _ in 0..200 {
            let p = SwingProblem::new(&config.solver, tau, q, 0.4, 9.81);
            q = s.solve(&p, Some(&q)).unwrap().q;
        }
        let p = SwingProblem::new(&config.solver, tau, q, 0.4, 9.81);
        let stuck = residual(s.model(), &p, &q);
        assert!(
            stuck > 0.1,
            "the present branch should not reach the target: {stuck}"
        );

        let found = s
            .find_better_branch(&p, &q, &BranchCriteria::default())
            .expect("a better branch");
        assert!(found.residual_nm < 0.5 * stuck, "{found:?}");
        assert_eq!(found.present_residual_nm, stuck);
        assert!(s.max_violation(&p, &found.q) == 0.0);
        assert!(straight_move_is_feasible(s.model(), p.d_s, &q, &found.q));
        // From the new branch, the ordinary repeated solves finish the job.
        let mut q = found.q;
        for _ in 0..300 {
            let p = SwingProblem::new(&config.solver, tau, q, 0.4, 9.81);
            q = s.solve(&p, Some(&q)).unwrap().q;
        }
        assert!(residual(s.model(), &p, &q) < 1e-3);
    }

    #[test]
    fn small_residual_needs_no_search() {
        let mut s = solver();
        let config = Config::default();
        let q = [0.2, 0.3, -0.2, 0.1];
        let tau = s.model().torque(&q, 0.0, &[0.0, 0.0, 9.81]);
        let p = SwingProblem::new(&config.solver, tau, q, 0.0, 9.81);
        assert_eq!(
            s.find_better_branch(&p, &q, &BranchCriteria::default()),
            None
        );
    }

    #[test]
    fn moves_through_the_plane_are_rejected() {
        let s = solver();
        let model = s.model();
        let d_s = 0.06;
        let feasible = |q: &[f64; 4]| {
            ArmModel::plane_constraints(&model.pose(q), d_s)
                .iter()
                .all(|c| *c >= 0.0)
        };
        // Base fixed; joints 2-4 swept from one folded pose to another: find a move whose ends
        // are both below the plane while its middle goes above it, and one that stays below.
        let (mut crossing, mut clear) = (None, None);
        for a in 0..12 {
            for b in 0..12 {
                let from = [0.0, -2.0 + 0.35 * a as f64, -1.9, -1.7];
                let to = [0.0, -2.0 + 0.35 * b as f64, 1.5, 1.9];
                if !(feasible(&from) && feasible(&to)) {
                    continue;
                }
                let middle_ok = (0..=200).all(|k| {
                    let t = k as f64 / 200.0;
                    feasible(&std::array::from_fn(|j| from[j] + t * (to[j] - from[j])))
                });
                if middle_ok {
                    clear = Some((from, to))
                } else {
                    crossing = Some((from, to))
                }
            }
        }
        let (from, to) = crossing.expect("a move crossing the plane");
        assert!(!straight_move_is_feasible(model, d_s, &from, &to));
        let (from, to) = clear.expect("a move staying below the plane");
        assert!(straight_move_is_feasible(model, d_s, &from, &to));
        // Bounds count too.
        assert!(!straight_move_is_feasible(
            model,
            -1.0,
            &[0.0; 4],
            &[0.0, 2.1, 0.0, 0.0]
        ));
    }
}
