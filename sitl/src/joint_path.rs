//! Joint motion between two servo samples.
//!
//! The plant integrates the body with RK4 and needs the joints at the
//! intermediate stages. A quintic Hermite segment matches the servos'
//! position, velocity and acceleration at both ends of every step, so the
//! prescribed motion is C² across steps and the coupled dynamics see no
//! artificial jumps (momentum is then conserved to integration accuracy).

use crate::arm::{JOINTS, JointState};

#[derive(Debug, Clone, Copy)]
pub struct JointPath {
    coeffs: [[f64; 6]; JOINTS],
}

impl JointPath {
    pub fn new(start: &JointState, end: &JointState, h: f64) -> JointPath {
        let mut coeffs = [[0.0; 6]; JOINTS];
        for (i, c) in coeffs.iter_mut().enumerate() {
            let (q0, v0, a0) = (start.q[i], start.qd[i], start.qdd[i]);
            let dq = end.q[i] - (q0 + v0 * h + 0.5 * a0 * h * h);
            let dv = end.qd[i] - (v0 + a0 * h);
            let da = end.qdd[i] - a0;
            let (h2, h3) = (h * h, h * h * h);
            *c = [
                q0,
                v0,
                0.5 * a0,
                (10.0 * dq - 4.0 * dv * h + 0.5 * da * h2) / h3,
                (-15.0 * dq + 7.0 * dv * h - da * h2) / (h3 * h),
                (6.0 * dq - 3.0 * dv * h + 0.5 * da * h2) / (h3 * h2),
            ];
        }
        JointPath { coeffs }
    }

    /// The joints `s` seconds after the start of the segment.
    pub fn at(&self, s: f64) -> JointState {
        let mut j = JointState::default();
        for (i, c) in self.coeffs.iter().enumerate() {
            j.q[i] = c[0] + s * (c[1] + s * (c[2] + s * (c[3] + s * (c[4] + s * c[5]))));
            j.qd[i] =
                c[1] + s * (2.0 * c[2] + s * (3.0 * c[3] + s * (4.0 * c[4] + s * 5.0 * c[5])));
            j.qdd[i] = 2.0 * c[2] + s * (6.0 * c[3] + s * (12.0 * c[4] + s * 20.0 * c[5]));
        }
        j
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_both_ends() {
        let a = JointState {
            q: [0.1, -0.2, 0.3, 0.4],
            qd: [1.0, -2.0, 0.5, 0.0],
            qdd: [3.0, 0.0, -4.0, 10.0],
        };
        let b = JointState {
            q: [0.102, -0.201, 0.3004, 0.40001],
            qd: [1.1, -2.05, 0.45, 0.01],
            qdd: [-3.0, 1.0, -4.5, 9.0],
        };
        let h = 1e-3;
        let p = JointPath::new(&a, &b, h);
        let (s, e) = (p.at(0.0), p.at(h));
        for i in 0..JOINTS {
            assert_eq!(s.q[i], a.q[i]);
            assert!((e.q[i] - b.q[i]).abs() < 1e-12);
            assert!((e.qd[i] - b.qd[i]).abs() < 1e-9);
            assert!((e.qdd[i] - b.qdd[i]).abs() < 1e-6);
        }
    }
}
