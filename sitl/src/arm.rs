//! The true arm: OpenMANIPULATOR-X links (paper Table 1), the modified-DH
//! chain (Table 2, Craig's convention, method.md's corrected eq 8) and its
//! mount under the body. This is the plant's own description of the truth,
//! kept apart from the daemon's configured model on purpose.
//!
//! Everything here is expressed in the body frame B and is *relative* to B:
//! velocities and accelerations are B-frame derivatives with the body held
//! still. The plant adds the body's own motion.

use nalgebra::{Matrix3, Vector3};

pub type V3 = Vector3<f64>;
pub type M3 = Matrix3<f64>;

/// Number of arm joints (the gripper is not a joint of the chain).
pub const JOINTS: usize = 4;

/// One row of the modified-DH table: `RotX(alpha) TransX(a) RotZ(q + theta_offset) TransZ(d)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DhRow {
    pub alpha: f64,
    pub a: f64,
    pub d: f64,
    pub theta_offset: f64,
}

/// Mass, centre of mass (in the link's own frame) and inertia about the CoM
/// (in the link's own frame) of one rigid link.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkInertia {
    pub mass: f64,
    pub com: V3,
    pub inertia: M3,
}

/// The arm's true geometry and mass properties.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmTruth {
    /// Origin of the arm base frame Σ0 in B (Σ0 has B's orientation).
    pub mount: V3,
    pub dh: [DhRow; JOINTS],
    pub links: [LinkInertia; JOINTS],
    /// Where the payload sits, in link 4's frame (default: link 4's CoM).
    pub payload_point: V3,
}

fn sym(xx: f64, xy: f64, xz: f64, yy: f64, yz: f64, zz: f64) -> M3 {
    M3::new(xx, xy, xz, xy, yy, yz, xz, yz, zz)
}

impl Default for ArmTruth {
    fn default() -> Self {
        let e4 = 1e-4;
        let links = [
            LinkInertia {
                mass: 0.238,
                com: V3::new(-0.006794, 0.000253, -0.048813),
                inertia: sym(2.90202, 0.00335, 0.32543, 3.24158, 0.02059, 1.41275) * e4,
            },
            LinkInertia {
                mass: 0.123,
                com: V3::new(0.107084, -0.010616, 0.000467),
                inertia: sym(0.33028, -0.06189, 0.01212, 1.84812, -0.0002, 1.89169) * e4,
            },
            LinkInertia {
                mass: 0.118,
                com: V3::new(0.094329, 0.0, 0.000489),
                inertia: sym(0.20796, 0.00002, 0.01064, 1.45545, 0.0, 1.38574) * e4,
            },
            LinkInertia {
                mass: 0.224,
                com: V3::new(0.060527, -0.006058, -0.000021),
                inertia: sym(1.43765, 0.21123, 0.00001, 2.12697, 0.00485, 1.80588) * e4,
            },
        ];
        let half_pi = std::f64::consts::FRAC_PI_2;
        ArmTruth {
            mount: V3::new(0.0, 0.0, 0.05),
            dh: [
                DhRow {
                    alpha: 0.0,
                    a: 0.012,
                    d: 0.0935,
                    theta_offset: 0.0,
                },
                DhRow {
                    alpha: -half_pi,
                    a: 0.0,
                    d: 0.0,
                    theta_offset: -1.3855,
                },
                DhRow {
                    alpha: 0.0,
                    a: 0.13023,
                    d: 0.0,
                    theta_offset: 1.3855,
                },
                DhRow {
                    alpha: 0.0,
                    a: 0.124,
                    d: 0.0,
                    theta_offset: 0.0,
                },
            ],
            payload_point: links[3].com,
            links,
        }
    }
}

/// Position, velocity and acceleration of a point, relative to B, in B.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PointMotion {
    pub p: V3,
    pub v: V3,
    pub a: V3,
}

/// A link's CoM motion plus its orientation and relative angular motion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkMotion {
    pub com: PointMotion,
    /// Rotation from the link frame to B.
    pub rot: M3,
    /// Angular velocity relative to B.
    pub w: V3,
    /// B-frame derivative of `w`.
    pub dw: V3,
}

/// The whole arm's motion relative to B at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmMotion {
    pub links: [LinkMotion; JOINTS],
    pub payload: PointMotion,
}

/// Joint angles, rates and accelerations (rad, rad/s, rad/s²).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct JointState {
    pub q: [f64; JOINTS],
    pub qd: [f64; JOINTS],
    pub qdd: [f64; JOINTS],
}

impl ArmTruth {
    /// The chain with its constant trigonometry worked out once.
    pub fn chain(&self) -> Chain {
        Chain {
            rows: self.dh.map(|row| {
                let (sa, ca) = row.alpha.sin_cos();
                ChainRow {
                    offset: V3::new(row.a, -row.d * sa, row.d * ca),
                    sin_alpha: sa,
                    cos_alpha: ca,
                    theta_offset: row.theta_offset,
                }
            }),
            mount: self.mount,
            coms: self.links.map(|l| l.com),
            payload_point: self.payload_point,
        }
    }

    /// The arm's motion relative to B (see [`Chain::motion`]).
    pub fn motion(&self, j: &JointState) -> ArmMotion {
        self.chain().motion(j)
    }

    /// Total arm mass (links only).
    pub fn mass(&self) -> f64 {
        self.links.iter().map(|l| l.mass).sum()
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct ChainRow {
    /// Origin of frame i in frame i-1: (a, -d sα, d cα).
    offset: V3,
    sin_alpha: f64,
    cos_alpha: f64,
    theta_offset: f64,
}

/// The kinematic chain ready for fast evaluation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Chain {
    rows: [ChainRow; JOINTS],
    mount: V3,
    coms: [V3; JOINTS],
    payload_point: V3,
}

impl Chain {
    /// Forward recursion down the chain: each frame's orientation, origin and
    /// their first and second B-frame derivatives, then each link's CoM.
    pub fn motion(&self, j: &JointState) -> ArmMotion {
        let mut rot = M3::identity();
        let mut origin = self.mount;
        let mut v_o = V3::zeros();
        let mut a_o = V3::zeros();
        let mut w = V3::zeros();
        let mut dw = V3::zeros();
        let mut links = [LinkMotion {
            com: PointMotion::default(),
            rot,
            w,
            dw,
        }; JOINTS];
        for (i, (row, com)) in self.rows.iter().zip(&self.coms).enumerate() {
            let (sa, ca) = (row.sin_alpha, row.cos_alpha);
            let (st, ct) = (j.q[i] + row.theta_offset).sin_cos();
            // R_{i-1,i} (method.md's corrected eq 8).
            let r_rel = M3::new(ct, -st, 0.0, st * ca, ct * ca, -sa, st * sa, ct * sa, ca);
            let d = rot * row.offset;
            // The new origin is fixed in frame i-1, which moves with (w, dw).
            a_o += dw.cross(&d) + w.cross(&w.cross(&d));
            v_o += w.cross(&d);
            origin += d;
            rot *= r_rel;
            let z = rot.column(2).into_owned();
            let spin = z * j.qd[i];
            dw += z * j.qdd[i] + w.cross(&spin);
            w += spin;
            links[i] = LinkMotion {
                com: point_on(&rot, &origin, &v_o, &a_o, &w, &dw, com),
                rot,
                w,
                dw,
            };
        }
        ArmMotion {
            payload: point_on(&rot, &origin, &v_o, &a_o, &w, &dw, &self.payload_point),
            links,
        }
    }
}

/// Motion of a point fixed in a moving frame.
fn point_on(rot: &M3, origin: &V3, v_o: &V3, a_o: &V3, w: &V3, dw: &V3, local: &V3) -> PointMotion {
    let e = rot * local;
    PointMotion {
        p: origin + e,
        v: v_o + w.cross(&e),
        a: a_o + dw.cross(&e) + w.cross(&w.cross(&e)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn link_coms_match_method_check_values_at_zero() {
        let m = ArmTruth::default().motion(&JointState::default());
        let expected = [
            [0.00521, 0.00025, 0.09469],
            [0.02129, 0.00047, 0.25071],
            [0.13032, 0.00049, 0.27150],
            [0.22052, -0.00002, 0.27756],
        ];
        for (link, e) in m.links.iter().zip(expected) {
            for k in 0..3 {
                assert!(
                    (link.com.p[k] - e[k]).abs() < 6e-6,
                    "{:?} vs {e:?}",
                    link.com.p
                );
            }
        }
    }

    /// Velocities and accelerations from the recursion equal finite
    /// differences of the positions along a joint trajectory.
    #[test]
    fn recursion_derivatives_match_finite_differences() {
        let arm = ArmTruth::default();
        let traj = |t: f64| JointState {
            q: [
                1.1 * (2.0 * t).sin(),
                0.7 * (3.0 * t).cos(),
                -0.5 + 0.8 * (1.5 * t).sin(),
                0.9 * (2.5 * t).sin(),
            ],
            qd: [
                2.2 * (2.0 * t).cos(),
                -2.1 * (3.0 * t).sin(),
                1.2 * (1.5 * t).cos(),
                2.25 * (2.5 * t).cos(),
            ],
            qdd: [
                -4.4 * (2.0 * t).sin(),
                -6.3 * (3.0 * t).cos(),
                -1.8 * (1.5 * t).sin(),
                -5.625 * (2.5 * t).sin(),
            ],
        };
        let t = 0.37;
        let h = 1e-5;
        let (m0, mp, mm) = (
            arm.motion(&traj(t)),
            arm.motion(&traj(t + h)),
            arm.motion(&traj(t - h)),
        );
        for i in 0..JOINTS {
            let v_fd = (mp.links[i].com.p - mm.links[i].com.p) / (2.0 * h);
            let a_fd = (mp.links[i].com.v - mm.links[i].com.v) / (2.0 * h);
            assert!((v_fd - m0.links[i].com.v).norm() < 1e-8, "v of link {i}");
            assert!((a_fd - m0.links[i].com.a).norm() < 1e-6, "a of link {i}");
            // Angular velocity: skew part of dR/dt · Rᵀ.
            let dr = (mp.links[i].rot - mm.links[i].rot) / (2.0 * h);
            let s = dr * m0.links[i].rot.transpose();
            let w_fd = V3::new(s[(2, 1)], s[(0, 2)], s[(1, 0)]);
            assert!((w_fd - m0.links[i].w).norm() < 1e-8, "w of link {i}");
            let dw_fd = (mp.links[i].w - mm.links[i].w) / (2.0 * h);
            assert!((dw_fd - m0.links[i].dw).norm() < 1e-6, "dw of link {i}");
        }
        let pv = (mp.payload.p - mm.payload.p) / (2.0 * h);
        assert!((pv - m0.payload.v).norm() < 1e-8);
    }
}
