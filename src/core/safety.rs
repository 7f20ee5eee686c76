//! Checks every commanded pose independently of the solver, and limits joint speed.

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
    let largest = from
        .iter()
        .zip(to)
        .map(|(a, b)| (b - a).abs())
        .fold(0.0, f64::max);
    if largest <= max_step {
        return *to;
    }
    let scale = max_step / largest;
    std::array::from_fn(|i| from[i] + (to[i] - from[i]) * scale)
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
