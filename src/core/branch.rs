//! Branch escape (method.md, "Known limitation"). Each solve only looks near the present pose,
//! so a joint at its bound can leave a torque unreachable from this branch though another
//! branch reaches it. When the residual stays large with the arm where the solver asked (a
//! residual while the arm still lags behind a moving goal is the lag, and passes), try a few
//! starts spread over the base joint's range; if one cancels clearly more, move there at a
//! limited speed along a path that stays inside the constraints all the way.
//!
//! The path is judged by the torque the arm makes on it, not only by the constraints: the
//! straight joint-space line from one branch to another can sweep the extended arm through a
//! turn of the base, and that sweep disturbs the vehicle more than the residual it escapes.
//! A path counts only if its torque error stays within the larger of the target and the
//! present residual (plus a margin) at every checked point: the straight line when it does,
//! else fold the arm (joints 2..4 to the home pose's, its centre of mass within 1.5 cm of the
//! yaw axis, so turning the base moves it little; it still makes a pitch torque, 0.56 N·m with
//! the paper's payload, which the path check counts like any other), turn the base folded, and
//! unfold. The move stops as soon as the
//! local solve reaches the target again from where the arm is (the target moved, or the arm
//! got past the bound) or the new branch no longer beats it: the escape never outlives the
//! torque it was for.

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
/// Besides the present solution's, the other joints start from these postures (joints 2..4,
/// rad): the arm reaching out in the base's plane, either way. A branch that has curled
/// joints 3 and 4 onto their bounds to reach behind itself would otherwise only be tried with
/// the same curl at every base angle.
const REACHES: [[f64; 3]; 2] = [[0.0, 0.0, 0.0], [-1.5, -1.5, 0.0]];
/// Points checked along each leg of the path to a new branch.
const PATH_CHECKS: usize = 40;
/// Arrived when every joint is this close, rad.
const ARRIVED_RAD: f64 = 1e-3;

#[derive(Debug)]
pub struct BranchEscape {
    /// Joints 2..4 of the folded arm the base turns with (the home pose's).
    fold: [f64; 3],
    large_since: Option<f64>,
    last_search: Option<f64>,
    /// The poses still to pass, in order; the last is the new branch.
    waypoints: Vec<[f64; 4]>,
}

/// What the cycle should do.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// A move to a new branch started this cycle.
    pub started: bool,
    /// Go here (at the limited speed) instead of the local solution.
    pub target: Option<[f64; 4]>,
}

impl Decision {
    const TRACK: Decision = Decision {
        started: false,
        target: None,
    };
}

impl BranchEscape {
    /// An escape that folds the arm's joints 2..4 to `home_pose`'s before turning the base.
    pub fn new(home_pose: &[f64; 4]) -> Self {
        Self {
            fold: [home_pose[1], home_pose[2], home_pose[3]],
            large_since: None,
            last_search: None,
            waypoints: Vec::new(),
        }
    }

    pub fn cancel(&mut self) {
        self.large_since = None;
        self.waypoints.clear();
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
        let residual = (plan.tau - request.tau_target).norm();
        let large = residual > large_above(request);
        if let Some(&goal) = self.waypoints.first() {
            let last = *self.waypoints.last().unwrap_or(&goal);
            // Tracking reaches the target from here, or the new branch no longer beats it.
            let obsolete = !large || residual_of(arm, &last, request) >= residual;
            if obsolete {
                self.cancel();
                return Decision::TRACK;
            }
            let arrived = goal
                .iter()
                .zip(&request.q_now)
                .all(|(a, b)| (a - b).abs() < ARRIVED_RAD);
            if arrived {
                self.waypoints.remove(0);
                if self.waypoints.is_empty() {
                    self.large_since = None;
                }
            }
            return Decision {
                started: false,
                target: self.waypoints.first().copied(),
            };
        }
        if !(large && caught_up) {
            self.large_since = None;
            return Decision::TRACK;
        }
        let since = *self.large_since.get_or_insert(now_s);
        let cooled = self.last_search.is_none_or(|t| now_s - t >= COOLDOWN_S);
        if now_s - since < HOLD_S || !cooled {
            return Decision::TRACK;
        }
        self.last_search = Some(now_s);
        let bound = request.tau_target.norm().max(residual) + RESIDUAL_MIN_NM;
        self.waypoints = branches(request, plan, planner, arm, residual * IMPROVEMENT)
            .iter()
            .find_map(|to| path_to(arm, request, to, self.fold, bound))
            .unwrap_or_default();
        let target = self.waypoints.first().copied();
        Decision {
            started: target.is_some(),
            target,
        }
    }
}

/// The residual above which a solution leaves too much of the target, N·m.
fn large_above(request: &SwingRequest) -> f64 {
    RESIDUAL_MIN_NM.max(RESIDUAL_FRACTION * request.tau_target.norm())
}

/// The waypoints from the present pose to `to` whose legs stay inside the constraints and
/// within `bound_nm` of the target torque: the straight line, else fold, turn, unfold.
fn path_to(
    arm: &dyn ArmPhysics,
    request: &SwingRequest,
    to: &[f64; 4],
    [f2, f3, f4]: [f64; 3],
    bound_nm: f64,
) -> Option<Vec<[f64; 4]>> {
    let from = request.q_now;
    let direct = vec![*to];
    let folded = vec![[from[0], f2, f3, f4], [to[0], f2, f3, f4], *to];
    [direct, folded].into_iter().find(|waypoints| {
        std::iter::once(&from)
            .chain(waypoints.iter())
            .zip(waypoints.iter())
            .all(|(a, b)| leg_is_acceptable(arm, request, a, b, bound_nm))
    })
}

/// The starts' local solutions that leave a residual below `better_than`, the best first.
fn branches(
    request: &SwingRequest,
    plan: &SwingPlan,
    planner: &mut dyn SwingPlanner,
    arm: &dyn ArmPhysics,
    better_than: f64,
) -> Vec<[f64; 4]> {
    let (lo, hi) = arm.limits();
    let present = [plan.q[1], plan.q[2], plan.q[3]];
    let starts = STARTS.iter().flat_map(|fraction| {
        std::iter::once(present)
            .chain(REACHES)
            .map(move |[q2, q3, q4]| [lo[0] + fraction * (hi[0] - lo[0]), q2, q3, q4])
    });
    let mut found: Vec<([f64; 4], f64)> = starts
        .filter(|start| check_pose(arm, start, request.d_s).is_ok())
        .filter_map(|start| {
            let trial = SwingRequest {
                q_now: start,
                warm_start: start,
                ..*request
            };
            let candidate = planner.plan(&trial).ok()?;
            let residual = residual_of(arm, &candidate.q, request);
            (residual < better_than).then_some((candidate.q, residual))
        })
        .collect();
    found.sort_by(|a, b| a.1.total_cmp(&b.1));
    found.into_iter().map(|(q, _)| q).collect()
}

fn residual_of(arm: &dyn ArmPhysics, q: &[f64; 4], request: &SwingRequest) -> f64 {
    let tau: Vector3<f64> = arm.torque(q, request.load_kg, &request.g_body);
    (tau - request.tau_target).norm()
}

/// Whether the straight joint-space leg from `a` to `b` stays inside the constraints and its
/// torque within `bound_nm` of the target at every checked point.
fn leg_is_acceptable(
    arm: &dyn ArmPhysics,
    request: &SwingRequest,
    a: &[f64; 4],
    b: &[f64; 4],
    bound_nm: f64,
) -> bool {
    (0..=PATH_CHECKS).all(|k| {
        let s = k as f64 / PATH_CHECKS as f64;
        let q = std::array::from_fn(|i| a[i] + s * (b[i] - a[i]));
        check_pose(arm, &q, request.d_s).is_ok() && residual_of(arm, &q, request) <= bound_nm
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solver::SolveStatus;
    use nalgebra::Matrix3;
    use std::f64::consts::PI;

    /// A point mass on a rod: joint 1 turns it about z, joint 2 tilts it from hanging straight
    /// down (0) towards the reach; joints 3 and 4 do nothing.
    struct Rod;
    const MASS_KG: f64 = 1.0;
    const ROD_M: f64 = 0.2;

    impl ArmPhysics for Rod {
        fn torque(&self, q: &[f64; 4], load_kg: f64, g: &Vector3<f64>) -> Vector3<f64> {
            (MASS_KG + load_kg) * self.link_coms(q)[3].cross(g)
        }
        fn momentum(&self, _: &[f64; 4], _: &[f64; 4], _: f64) -> Vector3<f64> {
            Vector3::zeros()
        }
        fn locked_inertia(&self, _: &[f64; 4], _: f64) -> Matrix3<f64> {
            Matrix3::zeros()
        }
        fn link_coms(&self, q: &[f64; 4]) -> [Vector3<f64>; 4] {
            let p = Vector3::new(
                ROD_M * q[0].cos() * q[1].sin(),
                ROD_M * q[0].sin() * q[1].sin(),
                0.05 + ROD_M * q[1].cos(),
            );
            [p; 4]
        }
        fn limits(&self) -> ([f64; 4], [f64; 4]) {
            ([-PI, -2.0, -2.0, -2.0], [PI, 2.0, 2.0, 2.0])
        }
    }

    fn request(q_now: [f64; 4], tau_target: Vector3<f64>) -> SwingRequest {
        SwingRequest {
            tau_target,
            q_now,
            warm_start: q_now,
            load_kg: 0.0,
            g_body: Vector3::new(0.0, 0.0, 9.81),
            w1: 3.0,
            w2: 1.0,
            d_s: 0.0,
        }
    }

    fn max_error(r: &SwingRequest, from: &[f64; 4], waypoints: &[[f64; 4]]) -> f64 {
        let mut worst = 0.0_f64;
        let mut a = *from;
        for b in waypoints {
            for k in 0..=400 {
                let s = f64::from(k) / 400.0;
                let q = std::array::from_fn(|i| a[i] + s * (b[i] - a[i]));
                worst = worst.max(residual_of(&Rod, &q, r));
            }
            a = *b;
        }
        worst
    }

    /// The reaching arm stuck at the base's bound, the torque needed just across it: the
    /// straight line to the new branch turns the extended arm through most of a turn (its
    /// torque error up to about twice the target), so the path folds the arm first, turns
    /// the base folded and unfolds, its error never beyond the bound.
    #[test]
    fn a_turn_of_the_extended_arm_goes_folded() {
        let reach = 1.2;
        let now = [-PI + 0.05, reach, 0.0, 0.0];
        let to = [PI - 0.9, reach, 0.0, 0.0];
        let tau_to = Rod.torque(&to, 0.0, &Vector3::new(0.0, 0.0, 9.81));
        let r = request(now, tau_to);
        let stuck = residual_of(&Rod, &now, &r);
        let bound = tau_to.norm().max(stuck) + RESIDUAL_MIN_NM;
        assert!(
            max_error(&r, &now, &[to]) > bound,
            "the straight line stays within the bound: the test shows nothing"
        );
        let path = path_to(&Rod, &r, &to, [0.0, 0.0, 0.0], bound).expect("a path");
        assert_eq!(path.len(), 3, "{path:?}");
        assert_eq!(path[0], [now[0], 0.0, 0.0, 0.0]);
        assert_eq!(path[2], to);
        let worst = max_error(&r, &now, &path);
        assert!(
            worst <= bound + 1e-3,
            "error {worst} on the way, bound {bound}"
        );
    }

    /// A short turn whose straight line stays within the bound is taken as it is.
    #[test]
    fn a_short_turn_goes_straight() {
        let now = [0.0, 1.0, 0.0, 0.0];
        let to = [0.4, 1.0, 0.0, 0.0];
        let r = request(now, Rod.torque(&to, 0.0, &Vector3::new(0.0, 0.0, 9.81)));
        let bound = r.tau_target.norm().max(residual_of(&Rod, &now, &r)) + RESIDUAL_MIN_NM;
        assert_eq!(path_to(&Rod, &r, &to, [0.0; 3], bound), Some(vec![to]));
    }

    /// A planner that answers every request with one fixed pose.
    struct Fixed([f64; 4]);
    impl SwingPlanner for Fixed {
        fn plan(&mut self, r: &SwingRequest) -> Result<SwingPlan, crate::solver::SolveError> {
            let tau = Rod.torque(&self.0, r.load_kg, &r.g_body);
            Ok(SwingPlan {
                q: self.0,
                tau,
                objective: 0.0,
                status: SolveStatus::Solved,
                iterations: 1,
                solve_us: 0.0,
            })
        }
    }

    /// A move under way stops as soon as the local solve reaches the target from where the
    /// arm is: the target it was for has gone.
    #[test]
    fn a_move_stops_once_tracking_reaches_the_target() {
        let g = Vector3::new(0.0, 0.0, 9.81);
        let now = [-PI + 0.05, 1.2, 0.0, 0.0];
        let far = [PI - 0.9, 1.2, 0.0, 0.0];
        let mut escape = BranchEscape::new(&[0.0; 4]);
        let mut planner = Fixed(now);
        let r = request(now, Rod.torque(&far, 0.0, &g));
        let stuck = SwingPlan {
            q: now,
            tau: Rod.torque(&now, 0.0, &g),
            objective: 0.0,
            status: SolveStatus::Solved,
            iterations: 1,
            solve_us: 0.0,
        };
        // Large and caught up for longer than the hold: the search starts a move.
        assert_eq!(
            escape
                .update(0.0, true, &r, &stuck, &mut planner, &Rod)
                .target,
            None
        );
        planner.0 = far;
        let d = escape.update(HOLD_S + 0.1, true, &r, &stuck, &mut planner, &Rod);
        assert!(d.started && d.target.is_some(), "{d:?}");
        // The target moves to what the present pose makes: the local solve reaches it.
        let reached = request(now, stuck.tau);
        let d = escape.update(HOLD_S + 0.2, true, &reached, &stuck, &mut planner, &Rod);
        assert_eq!(d.target, None);
    }
}
