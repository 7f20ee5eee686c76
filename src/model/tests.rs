use super::*;

const G: [f64; 3] = [0.0, 0.0, 9.81];

fn model() -> ArmModel {
    ArmModel::new(&Config::default())
}

/// Deterministic poses spread over the joint range (a small LCG, no external randomness).
fn poses(n: usize) -> Vec<[f64; 4]> {
    let m = model();
    let mut state: u64 = 0x2545_f491_4f6c_dd1d;
    let mut next = || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..n)
        .map(|_| std::array::from_fn(|j| m.q_min[j] + (m.q_max[j] - m.q_min[j]) * next()))
        .collect()
}

fn close(a: &[f64], b: &[f64], tol: f64) -> bool {
    a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol)
}

#[test]
fn method_md_check_values_at_zero() {
    let m = model();
    let coms = m.link_coms(&[0.0; 4]);
    let expected = [
        [0.00521, 0.00025, 0.09469],
        [0.02129, 0.00047, 0.25071],
        [0.13032, 0.00049, 0.27150],
        [0.22052, -0.00002, 0.27756],
    ];
    for (c, e) in coms.iter().zip(expected) {
        assert!(close(c, &e, 6e-6), "{c:?} vs {e:?}");
    }
    assert!(close(
        &m.torque(&[0.0; 4], 0.0, &G),
        &[0.00167, -0.67329, 0.0],
        6e-6
    ));
    assert!(close(
        &m.torque(&[0.0; 4], 0.4, &G),
        &[0.00159, -1.53861, 0.0],
        6e-6
    ));
}

#[test]
fn torque_is_perpendicular_to_gravity() {
    let m = model();
    let g = [1.3, -2.0, 9.5];
    for q in poses(50) {
        let t = Vector3::from(m.torque(&q, 0.4, &g));
        assert!(t.dot(&Vector3::from(g)).abs() < 1e-12);
    }
}

#[test]
fn base_joint_rotates_the_arm_about_its_axis() {
    // Joint 1's axis is body-vertical through o_1 (offset a_0 = 0.012 m from the mount), so
    // turning q1 by φ rotates the mass moment about o_1 by φ.
    let m = model();
    let q = [0.0, -0.4, 0.7, 0.3];
    let q_rot = [0.9, -0.4, 0.7, 0.3];
    let (pa, pb) = (m.pose(&q), m.pose(&q_rot));
    let total: f64 = m.point_masses(0.2).iter().sum();
    let o1 = pa.origins[0];
    assert!((pa.axes[0] - Vector3::z()).norm() < 1e-15);
    let rz = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), 0.9);
    let a = m.mass_moment(&pa, 0.2) - o1 * total;
    let b = m.mass_moment(&pb, 0.2) - o1 * total;
    assert!((rz * a - b).norm() < 1e-12);
}

fn fd_jacobian<const R: usize>(f: impl Fn(&[f64; 4]) -> [f64; R], q: &[f64; 4]) -> [[f64; 4]; R] {
    let h = 1e-6;
    let mut jac = [[0.0; 4]; R];
    for j in 0..4 {
        let (mut qp, mut qm) = (*q, *q);
        qp[j] += h;
        qm[j] -= h;
        let (fp, fm) = (f(&qp), f(&qm));
        for r in 0..R {
            jac[r][j] = (fp[r] - fm[r]) / (2.0 * h);
        }
    }
    jac
}

#[test]
fn torque_jacobian_matches_finite_differences() {
    let m = model();
    let g = [0.8, -1.1, 9.7];
    for q in poses(40) {
        let analytic = m.torque_jacobian(&q, 0.4, &g);
        let numeric = fd_jacobian(|q| m.torque(q, 0.4, &g), &q);
        for r in 0..3 {
            for j in 0..4 {
                assert!(
                    (analytic[(r, j)] - numeric[r][j]).abs() < 1e-7,
                    "{q:?} {r} {j}"
                );
            }
        }
    }
}

#[test]
fn plane_jacobian_matches_finite_differences() {
    let m = model();
    for q in poses(40) {
        let analytic = ArmModel::plane_jacobian(&m.pose(&q));
        let numeric = fd_jacobian(|q| ArmModel::plane_constraints(&m.pose(q), 0.01), &q);
        for r in 0..4 {
            for j in 0..4 {
                assert!(
                    (analytic[(r, j)] - numeric[r][j]).abs() < 1e-8,
                    "{q:?} {r} {j}"
                );
            }
        }
    }
}

#[test]
fn point_jacobians_match_finite_differences_including_payload() {
    let m = model();
    for q in poses(20) {
        let pose = m.pose(&q);
        for k in 0..POINTS {
            let analytic = ArmModel::point_jacobian(&pose, k);
            let numeric = fd_jacobian(|q| m.pose(q).points[k].into(), &q);
            for r in 0..3 {
                for j in 0..4 {
                    assert!((analytic[(r, j)] - numeric[r][j]).abs() < 1e-8);
                }
            }
        }
    }
}

#[test]
fn weighted_hessian_matches_finite_differences_of_jacobians() {
    let m = model();
    let weights: [Vector3<f64>; POINTS] = std::array::from_fn(|k| {
        Vector3::new(0.3 + k as f64, -0.7 * k as f64, 1.1 - 0.2 * k as f64)
    });
    // Gradient of Σ w_k·p_k, analytic from the point Jacobians.
    let grad = |q: &[f64; 4]| -> [f64; 4] {
        let pose = m.pose(q);
        let mut g = [0.0; 4];
        for (k, w) in weights.iter().enumerate() {
            let jt = ArmModel::point_jacobian(&pose, k).transpose() * w;
            for j in 0..4 {
                g[j] += jt[j];
            }
        }
        g
    };
    for q in poses(30) {
        let analytic = ArmModel::weighted_point_hessian(&m.pose(&q), &weights);
        let numeric = fd_jacobian(grad, &q);
        for r in 0..4 {
            for j in 0..4 {
                assert!(
                    (analytic[(r, j)] - numeric[r][j]).abs() < 1e-7,
                    "{q:?} {r} {j}"
                );
            }
        }
    }
}

#[test]
fn vehicle_com_is_mass_weighted() {
    let m = model();
    let q = [0.2, -0.3, 0.4, 0.1];
    let com = m.vehicle_com(&q, 0.4);
    let total = 2.65 + 0.703 + 0.4;
    let tau = m.torque(&q, 0.4, &G);
    // τ = (M_total·com) × g with g = (0,0,9.81): τx = 9.81·M·com_y, τy = −9.81·M·com_x.
    assert!((tau[0] - 9.81 * total * com[1]).abs() < 1e-12);
    assert!((tau[1] + 9.81 * total * com[0]).abs() < 1e-12);
}

/// The arm's reaction, checked against the SITL's floating-base multibody (an independent
/// implementation of the full eq 2): with gravity and rotors off the total angular momentum
/// stays zero, so halfway through a move from rest the body turns at `−J_sys⁻¹ L`, `J_sys`
/// the whole vehicle's inertia about its CoM (to within the links' own rotational inertia).
#[test]
fn momentum_matches_the_sitl_plant_reaction() {
    use sitl::arm::JointState;
    use sitl::plant::{Plant, PlantParams};
    let params = PlantParams {
        gravity: 0.0,
        ..PlantParams::default()
    };
    let load = 0.4;
    let q0 = [0.3, -0.4, 0.5, 0.2];
    let mut plant = Plant::new(
        params,
        JointState {
            q: q0,
            qd: [0.0; 4],
            qdd: [0.0; 4],
        },
        load,
    );
    // Joint 2 and 3 follow q = q0 + A (1 − cos(π t / T)) / 2 over T; stop at the middle.
    let (amp, period, h): ([f64; 4], f64, f64) = ([0.0, 0.6, -0.4, 0.0], 0.4, 1e-4);
    let steps = (0.5 * period / h).round() as usize;
    let state_at = |t: f64| {
        let w = std::f64::consts::PI / period;
        JointState {
            q: std::array::from_fn(|j| q0[j] + amp[j] * (1.0 - (w * t).cos()) / 2.0),
            qd: std::array::from_fn(|j| amp[j] * w * (w * t).sin() / 2.0),
            qdd: std::array::from_fn(|j| amp[j] * w * w * (w * t).cos() / 2.0),
        }
    };
    for k in 1..=steps {
        plant.step(
            h,
            &[0.0; sitl::rotors::MAX_ROTORS],
            &state_at(k as f64 * h),
            sitl::plant::ExternalLoad::default(),
        );
    }
    let mid = state_at(steps as f64 * h);
    let m = model();
    let l = Vector3::from(m.momentum(&mid.q, &mid.qd, load));
    // The body turned a little over the half move; the system inertia at mid pose is close.
    let body_rate = plant.body().rate;
    let j_sys = system_inertia(&m, &mid.q, load);
    let predicted = -(j_sys.try_inverse().unwrap() * l);
    let err = (body_rate - predicted).norm();
    assert!(
        err <= 0.05 * predicted.norm(),
        "body rate {body_rate:?}, predicted {predicted:?} (L = {l:?})"
    );
}

/// The whole vehicle's inertia about its CoM (body J, the arm's point masses, floating base).
fn system_inertia(m: &ArmModel, q: &[f64; 4], load: f64) -> Matrix3<f64> {
    let pose = m.pose(q);
    let masses = m.point_masses(load);
    let mut i = Matrix3::from_diagonal(&Vector3::new(0.067, 0.067, 0.127));
    let mut total = 2.65;
    for (r, mass) in pose.points.iter().zip(masses) {
        i += mass * (Matrix3::identity() * r.dot(r) - r * r.transpose());
        total += mass;
    }
    let c = m.mass_moment(&pose, load) / total;
    i - total * (Matrix3::identity() * c.dot(&c) - c * c.transpose())
}
