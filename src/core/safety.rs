//! Checks every commanded pose independently of the solver, limits joint speed and the
//! rate at which the arm's static torque changes, and watches that the servos go where they
//! are sent.

use nalgebra::Vector3;

use super::arm::ArmPhysics;

/// Why a pose may not be commanded.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PoseError {
    #[error("joint {joint} is not finite")]
    NonFinite { joint: usize },
    #[error("joint {joint} at {value:.3} rad outside [{lo:.3}, {hi:.3}]")]
    OutsideLimits {
        joint: usize,
        value: f64,
        lo: f64,
        hi: f64,
    },
    #[error("link {link} CoM {depth:.3} m above the plane limit {d_s:.3} m")]
    AbovePlane { link: usize, depth: f64, d_s: f64 },
}

/// Tolerance for round-off in the solver's own constraint handling.
const TOLERANCE: f64 = 1e-9;

/// The joint limits and the propeller-plane constraint (method.md eq 15).
pub fn check_pose(arm: &dyn ArmPhysics, q: &[f64; 4], d_s: f64) -> Result<(), PoseError> {
    let (lo, hi) = arm.limits();
    for (joint, &value) in q.iter().enumerate() {
        if !value.is_finite() {
            return Err(PoseError::NonFinite { joint });
        }
        if value < lo[joint] - TOLERANCE || value > hi[joint] + TOLERANCE {
            return Err(PoseError::OutsideLimits {
                joint,
                value,
                lo: lo[joint],
                hi: hi[joint],
            });
        }
    }
    for (link, com) in arm.link_coms(q).iter().enumerate() {
        if com.z < d_s - TOLERANCE {
            return Err(PoseError::AbovePlane {
                link,
                depth: com.z,
                d_s,
            });
        }
    }
    Ok(())
}

/// How far inside the plane a projected pose is put, m.
const PROJECTION_MARGIN_M: f64 = 1e-6;
/// Only poses this close above the plane are projected (a chord's dip); anything further is
/// a wrong pose and is refused.
pub const PROJECTION_MAX_M: f64 = 1e-3;

/// The straight joint-space step between two poses on the plane constraint's curved boundary
/// can dip a fraction of a millimetre above it. Pulls such a pose back below the plane by a
/// few Gauss-Newton steps on the violated links' depths (finite-difference gradients), within
/// the joint limits. The result still goes through [`check_pose`].
pub fn project_below_plane(arm: &dyn ArmPhysics, q: &[f64; 4], d_s: f64) -> [f64; 4] {
    let (lo, hi) = arm.limits();
    let mut q = *q;
    for _ in 0..3 {
        let coms = arm.link_coms(&q);
        let Some((link, com)) = coms
            .iter()
            .enumerate()
            .filter(|(_, c)| c.z < d_s + PROJECTION_MARGIN_M)
            .min_by(|a, b| a.1.z.total_cmp(&b.1.z))
        else {
            break;
        };
        let shortfall = d_s + PROJECTION_MARGIN_M - com.z;
        let h = 1e-7;
        let grad: [f64; 4] = std::array::from_fn(|j| {
            let mut qp = q;
            qp[j] += h;
            (arm.link_coms(&qp)[link].z - com.z) / h
        });
        let norm2: f64 = grad.iter().map(|g| g * g).sum();
        if norm2 < 1e-12 {
            break;
        }
        for j in 0..4 {
            q[j] = (q[j] + grad[j] * shortfall / norm2).clamp(lo[j], hi[j]);
        }
    }
    q
}

/// Moves from `from` towards `to`, no joint faster than `max_speed` over `dt`; the whole step
/// is scaled by the slowest joint so the path stays the straight line in joint space.
pub fn limit_step(from: &[f64; 4], to: &[f64; 4], max_speed: f64, dt: f64) -> [f64; 4] {
    let max_step = max_speed * dt;
    let largest = max_joint_gap(from, to);
    if largest <= max_step {
        return *to;
    }
    let scale = max_step / largest;
    std::array::from_fn(|i| from[i] + (to[i] - from[i]) * scale)
}

/// The roll/pitch part of a torque's change, N·m: the arm's gravity torque has no yaw part to
/// speak of, and the autopilot's yaw loop is not what a moving arm disturbs.
pub fn tilt_torque_change_nm(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    (a.x - b.x).hypot(a.y - b.y)
}

/// Bisection steps that place a torque-limited step within 1/256 of its longest allowed part.
const TORQUE_STEP_BISECTIONS: u32 = 8;

/// Joint speeds for [`limit_torque_step`], rad/s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepSpeeds {
    /// No joint moves faster.
    pub max: f64,
    /// The path moves at least this fast, whatever the torque bound (0: the bound alone),
    /// so that it ends in bounded time.
    pub min: f64,
}

/// [`limit_step`], and on top the arm's roll/pitch hover torque changes by at most
/// `max_torque_rate_nm_s · dt` over the step (`torque`: the arm's model torque at a pose): an
/// integrating rate loop (PX4's, ArduPilot's) holds the arm's static torque in its
/// integrator, and a faster change of it is a step the integrator re-learns over seconds
/// while the vehicle drifts. The step stays on the straight
/// joint-space line towards `to`; its length is bisected on the torque bound, and is at least
/// the step at `speeds.min`.
pub fn limit_torque_step(
    torque: impl Fn(&[f64; 4]) -> Vector3<f64>,
    from: &[f64; 4],
    to: &[f64; 4],
    speeds: StepSpeeds,
    max_torque_rate_nm_s: f64,
    dt: f64,
) -> [f64; 4] {
    let floor = limit_step(from, to, speeds.min.min(speeds.max), dt);
    let full = limit_step(from, to, speeds.max, dt);
    let tau_from = torque(from);
    let budget_nm = max_torque_rate_nm_s * dt;
    let along = |s: f64| -> [f64; 4] { std::array::from_fn(|i| from[i] + (full[i] - from[i]) * s) };
    let within = |s: f64| tilt_torque_change_nm(&torque(&along(s)), &tau_from) <= budget_nm;
    if within(1.0) {
        return full;
    }
    let (mut lo, mut hi) = (0.0, 1.0);
    for _ in 0..TORQUE_STEP_BISECTIONS {
        let mid = 0.5 * (lo + hi);
        if within(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let bounded = along(lo);
    if max_joint_gap(from, &bounded) < max_joint_gap(from, &floor) {
        floor
    } else {
        bounded
    }
}

/// The largest per-joint difference between two poses, rad.
pub fn max_joint_gap(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// How far from its commanded goal (rad) a joint may be for [`FOLLOW_TIMEOUT_S`] before it
/// counts as not following ([`FollowWatch`]): a servo with its torque off (one that rebooted
/// on a supply dip: torque off, registers at their defaults), a slipped horn or goals lost on
/// the bus (a Sync Write has no reply) leaves the goal behind for good. A servo that follows
/// lags a moving goal (it plans each goal to a stop on its own profile, so the lag grows with
/// the square of the speed: up to v²/2a, about 1 rad for the base at 4 rad/s and 7.9 rad/s²),
/// but only while the goal moves.
pub const FOLLOW_GAP_RAD: f64 = 0.25;
/// How long a joint may stay more than [`FOLLOW_GAP_RAD`] from its goal: longer than any
/// swing move keeps going (a whole turn of the base at 4 rad/s, about 1.6 s; in `aadc sweep`
/// cases the longest lag over 0.2 rad lasted 0.37 s).
pub const FOLLOW_TIMEOUT_S: f64 = 2.0;

/// Watches that each joint follows its commanded goal: a joint further than
/// [`FOLLOW_GAP_RAD`] from it for [`FOLLOW_TIMEOUT_S`] does not.
#[derive(Debug, Clone, Default)]
pub struct FollowWatch {
    /// Since when each joint has been too far from its goal.
    gap_since_s: [Option<f64>; 4],
}

impl FollowWatch {
    /// A reading `q_meas` at `now_s` of the servos last sent `q_cmd`; returns the first joint
    /// (0-based) that does not follow.
    pub fn update(&mut self, now_s: f64, q_cmd: &[f64; 4], q_meas: &[f64; 4]) -> Option<usize> {
        let mut lost = None;
        for (j, since) in self.gap_since_s.iter_mut().enumerate() {
            if (q_meas[j] - q_cmd[j]).abs() > FOLLOW_GAP_RAD {
                let t0 = *since.get_or_insert(now_s);
                if now_s - t0 >= FOLLOW_TIMEOUT_S && lost.is_none() {
                    lost = Some(j);
                }
            } else {
                *since = None;
            }
        }
        lost
    }

    /// Forgets the gaps: nothing is commanded (a fault), or the command restarts from the
    /// measured pose.
    pub fn reset(&mut self) {
        self.gap_since_s = [None; 4];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_joint_left_behind_for_the_timeout_does_not_follow() {
        let mut w = FollowWatch::default();
        let cmd = [0.0, 1.0, 0.0, 0.0];
        // A lag under the gap is following, however long it lasts.
        for k in 0..200 {
            let lag = [0.0, 1.0 - 0.9 * FOLLOW_GAP_RAD, 0.0, 0.0];
            assert_eq!(w.update(0.01 * f64::from(k), &cmd, &lag), None);
        }
        // Beyond it for less than the timeout, then back: following.
        let off = [0.0, 1.0 - 1.5 * FOLLOW_GAP_RAD, 0.0, 0.0];
        assert_eq!(w.update(2.0, &cmd, &off), None);
        assert_eq!(w.update(2.0 + 0.9 * FOLLOW_TIMEOUT_S, &cmd, &off), None);
        assert_eq!(w.update(2.0 + FOLLOW_TIMEOUT_S, &cmd, &cmd), None);
        assert_eq!(w.update(3.0, &cmd, &off), None);
        // Beyond it for the timeout: joint 1 (0-based) does not follow.
        assert_eq!(w.update(3.0 + FOLLOW_TIMEOUT_S, &cmd, &off), Some(1));
        w.reset();
        assert_eq!(w.update(4.0, &cmd, &off), None);
    }

    #[test]
    fn limited_step_keeps_direction_and_speed() {
        let from = [0.0, 0.0, 0.0, 0.0];
        let to = [1.0, -0.5, 0.0, 0.25];
        let q = limit_step(&from, &to, 2.0, 0.01);
        assert!((q[0] - 0.02).abs() < 1e-15);
        assert!((q[1] + 0.01).abs() < 1e-15);
        assert!((q[3] - 0.005).abs() < 1e-15);
        assert_eq!(limit_step(&from, &[0.001; 4], 2.0, 0.01), [0.001; 4]);
    }

    /// A point mass 0.2 m out on a base turn q0 and a tilt q1 from straight down, 0.5 kg.
    fn point_torque(q: &[f64; 4]) -> Vector3<f64> {
        let r = 0.2 * q[1].sin();
        let p = Vector3::new(r * q[0].cos(), r * q[0].sin(), 0.2 * q[1].cos());
        0.5 * p.cross(&Vector3::new(0.0, 0.0, 9.81))
    }

    #[test]
    fn a_torque_limited_step_changes_the_torque_at_the_rate_along_the_straight_path() {
        let home = [0.0, -1.0, 1.0, 0.0];
        let mut q = [2.5, 0.6, -0.3, 0.4];
        let (speed, rate, dt) = (0.5, 0.1, 0.01);
        let mut steps = 0;
        while q != home {
            let speeds = StepSpeeds {
                max: speed,
                min: 0.0,
            };
            let next = limit_torque_step(point_torque, &q, &home, speeds, rate, dt);
            let change = tilt_torque_change_nm(&point_torque(&next), &point_torque(&q));
            assert!(change <= rate * dt + 1e-12, "{change} N·m in one step");
            assert!(
                next.iter()
                    .zip(&q)
                    .all(|(a, b)| (a - b).abs() <= speed * dt + 1e-12)
            );
            // Still on the straight line to home: the remaining gap shrinks in proportion.
            let k = (home[0] - next[0]) / (home[0] - q[0]);
            for j in 0..4 {
                assert!((home[j] - next[j] - k * (home[j] - q[j])).abs() < 1e-9);
            }
            q = next;
            steps += 1;
            assert!(steps < 100_000, "stuck at {q:?}");
        }
        // Far from home the torque bound, not the speed, set the pace somewhere on the way.
        let speed_only = (2.5_f64 / (speed * dt)).ceil() as usize;
        assert!(
            steps > speed_only,
            "{steps} steps, {speed_only} at speed alone"
        );
    }

    #[test]
    fn a_torque_limited_step_within_the_budget_is_the_plain_step() {
        let from = [0.0, -1.0, 1.0, 0.0];
        let to = [0.0, -1.0, 1.0, 0.3];
        // Joint 4 does not move the point mass: the torque does not change.
        let speeds = StepSpeeds { max: 0.5, min: 0.0 };
        assert_eq!(
            limit_torque_step(point_torque, &from, &to, speeds, 0.1, 0.01),
            limit_step(&from, &to, 0.5, 0.01)
        );
    }

    #[test]
    fn a_torque_limited_step_moves_at_least_at_its_floor_speed() {
        let home = [0.0, -1.0, 1.0, 0.0];
        let from = [2.5, 0.6, -0.3, 0.4];
        let dt = 0.01;
        let bound_only = StepSpeeds { max: 0.5, min: 0.0 };
        let slow = limit_torque_step(point_torque, &from, &home, bound_only, 0.01, dt);
        assert!(max_joint_gap(&from, &slow) < 0.1 * dt, "{slow:?}");
        let floored = StepSpeeds {
            max: 0.5,
            min: 0.25,
        };
        let q = limit_torque_step(point_torque, &from, &home, floored, 0.01, dt);
        assert_eq!(q, limit_step(&from, &home, 0.25, dt));
        // Home within the longest joint gap at the floor speed.
        let mut q = from;
        let mut steps = 0;
        while q != home {
            q = limit_torque_step(point_torque, &q, &home, floored, 0.01, dt);
            steps += 1;
        }
        assert!(
            steps <= (2.5 / (0.25 * dt)).ceil() as usize + 1,
            "{steps} steps"
        );
    }
}
