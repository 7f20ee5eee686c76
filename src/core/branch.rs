//! Branch escape (method.md, "Known limitation"). Each solve only looks near the present pose,
//! so a joint at its bound can leave a torque unreachable from this branch though another
//! branch reaches it. When the residual stays large with the arm where the solver asked (a
//! residual while the arm still lags behind a moving goal is the lag, and passes), try a few starts spread over the base
//! joint's range; if one cancels clearly more and the straight joint-space path there stays
//! inside the constraints all the way, move there at a limited speed.

use nalgebra::Vector3;

use super::arm::{ArmPhysics, SwingPlan, SwingPlanner, SwingRequest};
use super::safety::check_pose;

/// A residual counts as large above this fraction of the target torque...
const RESIDUAL_FRACTION: f64 = 0.3;
/// ...and above this absolute value, N·m (small targets are not worth moving the arm for).
const RESIDUAL_MIN_NM: f64 = 0.1;
/// How long the residual must stay large before a search.
const HOLD_S: f64 = 1.0;
/// Minimum time between searches.
const COOLDOWN_S: f64 = 3.0;
/// A new branch must leave at most this fraction of the present residual.
const IMPROVEMENT: f64 = 0.5;
/// Start poses for the base joint, as fractions of its range.
const STARTS: [f64; 6] = [0.08, 0.25, 0.42, 0.58, 0.75, 0.92];
/// Points checked along the path to a new branch.
const PATH_CHECKS: usize = 40;
/// Arrived when every joint is this close, rad.
const ARRIVED_RAD: f64 = 1e-3;

#[derive(Debug, Default)]
pub struct BranchEscape {
    large_since: Option<f64>,
    last_search: Option<f64>,
    target: Option<[f64; 4]>,
}

/// What the cycle should do.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// A move to a new branch started this cycle.
    pub started: bool,
    /// Go here (at the limited speed) instead of the local solution.
    pub target: Option<[f64; 4]>,
}

impl BranchEscape {
    pub fn cancel(&mut self) {
        self.large_since = None;
        self.target = None;
    }

    pub fn update(
        &mut self,
        now_s: f64,
        caught_up: bool,
        request: &SwingRequest,
        plan: &SwingPlan,
        planner: &mut dyn SwingPlanner,
        arm: &dyn ArmPhysics,
    ) -> Decision {
        if let Some(t) = self.target {
            let arrived = t
                .iter()
                .zip(&request.q_now)
                .all(|(a, b)| (a - b).abs() < ARRIVED_RAD);
            if arrived {
                self.target = None;
                self.large_since = None;
            }
            return Decision {
                started: false,
                target: self.target,
            };
        }
        let residual = (plan.tau - request.tau_target).norm();
        let large = residual > RESIDUAL_MIN_NM.max(RESIDUAL_FRACTION * request.tau_target.norm());
        if !(large && caught_up) {
            self.large_since = None;
            return Decision {
                started: false,
                target: None,
            };
        }
        let since = *self.large_since.get_or_insert(now_s);
        let cooled = self.last_search.is_none_or(|t| now_s - t >= COOLDOWN_S);
        if now_s - since < HOLD_S || !cooled {
            return Decision {
                started: false,
                target: None,
            };
        }
        self.last_search = Some(now_s);
        let found = best_branch(request, plan, planner, arm, residual * IMPROVEMENT);
        self.target = found;
        Decision {
            started: found.is_some(),
            target: found,
        }
    }
}

/// The start whose local solution leaves the smallest residual below `better_than`, if the
/// straight path from the present pose to it is feasible throughout.
fn best_branch(
    request: &SwingRequest,
    plan: &SwingPlan,
    planner: &mut dyn SwingPlanner,
    arm: &dyn ArmPhysics,
    better_than: f64,
) -> Option<[f64; 4]> {
    let (lo, hi) = arm.limits();
    let mut best: Option<([f64; 4], f64)> = None;
    for fraction in STARTS {
        let mut start = plan.q;
        start[0] = lo[0] + fraction * (hi[0] - lo[0]);
        if check_pose(arm, &start, request.d_s).is_err() {
            continue;
        }
        let trial = SwingRequest {
            q_now: start,
            warm_start: start,
            ..*request
        };
        let Ok(candidate) = planner.plan(&trial) else {
            continue;
        };
        let residual = residual_of(arm, &candidate.q, request);
        if residual < better_than
            && best.is_none_or(|(_, r)| residual < r)
            && path_is_feasible(arm, &request.q_now, &candidate.q, request.d_s)
        {
            best = Some((candidate.q, residual));
        }
    }
    best.map(|(q, _)| q)
}

fn residual_of(arm: &dyn ArmPhysics, q: &[f64; 4], request: &SwingRequest) -> f64 {
    let tau: Vector3<f64> = arm.torque(q, request.load_kg, &request.g_body);
    (tau - request.tau_target).norm()
}

fn path_is_feasible(arm: &dyn ArmPhysics, from: &[f64; 4], to: &[f64; 4], d_s: f64) -> bool {
    (0..=PATH_CHECKS).all(|k| {
        let s = k as f64 / PATH_CHECKS as f64;
        let q = std::array::from_fn(|i| from[i] + s * (to[i] - from[i]));
        check_pose(arm, &q, d_s).is_ok()
    })
}
