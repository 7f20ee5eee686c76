use super::*;
use crate::config::Config;
use crate::model::ArmModel;

const G: f64 = 9.81;

/// The default solver without its wall-clock budget (debug builds are slow; the budget is
/// tested with a simulated clock).
fn solver() -> SwingSolver {
    let mut s = SwingSolver::new(&Config::default()).unwrap();
    s.set_limits(Config::default().solver.max_iterations, None);
    s
}

fn problem(tau_target: [f64; 3], q_now: [f64; 4], load_kg: f64) -> SwingProblem {
    SwingProblem::new(&Config::default().solver, tau_target, q_now, load_kg, G)
}

/// Small deterministic generator (no external randomness in unit tests).
struct Lcg(u64);
impl Lcg {
    fn uniform(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }
    fn pose(&mut self, m: &ArmModel) -> [f64; 4] {
        std::array::from_fn(|j| self.range(m.q_min[j], m.q_max[j]))
    }
}

/// First-order optimality checked independently of the solver's derivatives: gradients by
/// central differences, active rows from the distances to the bounds and the plane, and
/// non-negative multipliers by least squares over the active rows. Returns the stationarity
/// residual relative to the gradient's size.
fn kkt_residual(s: &SwingSolver, p: &SwingProblem, q: &[f64; 4]) -> f64 {
    let m = s.model();
    let h = 1e-6;
    let fd = |f: &dyn Fn(&[f64; 4]) -> f64| -> [f64; 4] {
        std::array::from_fn(|j| {
            let (mut a, mut b) = (*q, *q);
            a[j] += h;
            b[j] -= h;
            (f(&a) - f(&b)) / (2.0 * h)
        })
    };
    let grad = fd(&|x| s.objective(p, x));
    let mut rows: Vec<[f64; 4]> = Vec::new();
    for j in 0..4 {
        let mut e = [0.0; 4];
        if (q[j] - m.q_min[j]).abs() < 1e-9 {
            e[j] = 1.0;
            rows.push(e);
        } else if (m.q_max[j] - q[j]).abs() < 1e-9 {
            e[j] = -1.0;
            rows.push(e);
        }
    }
    for i in 1..4 {
        let c = |x: &[f64; 4]| m.pose(x).points[i].z - p.d_s;
        if c(q).abs() < 1e-8 {
            rows.push(fd(&c));
        }
    }
    // Least squares for λ in grad = Σ λ_i a_i (normal equations, at most 4 rows).
    let k = rows.len();
    let mut residual = grad;
    if k > 0 {
        let gram = nalgebra::DMatrix::from_fn(k, k, |a, b| {
            (0..4).map(|j| rows[a][j] * rows[b][j]).sum::<f64>()
        });
        let rhs =
            nalgebra::DVector::from_fn(k, |a, _| (0..4).map(|j| rows[a][j] * grad[j]).sum::<f64>());
        let lambda = gram.lu().solve(&rhs).expect("independent active rows");
        for (a, l) in lambda.iter().enumerate() {
            assert!(
                *l > -1e-5,
                "negative multiplier {l} on active row {a} at {q:?}"
            );
            for j in 0..4 {
                residual[j] -= l * rows[a][j];
            }
        }
    }
    let scale = 1.0 + grad.iter().fold(0.0_f64, |a, g| a.max(g.abs()));
    residual.iter().fold(0.0_f64, |a, r| a.max(r.abs())) / scale
}

#[test]
fn solution_is_a_kkt_point_and_never_worse_than_the_start() {
    let mut s = solver();
    let mut rng = Lcg(7);
    for _ in 0..200 {
        let q_now = rng.pose(s.model());
        let tau = [rng.range(-1.5, 1.5), rng.range(-1.5, 1.5), 0.0];
        let p = problem(tau, q_now, if rng.uniform() < 0.5 { 0.4 } else { 0.0 });
        let sol = s.solve(&p, None).unwrap();
        assert_eq!(sol.status, SolveStatus::Solved, "{p:?}");
        assert!(s.max_violation(&p, &sol.q) <= 1e-10);
        if s.max_violation(&p, &q_now) == 0.0 {
            assert!(sol.objective <= s.objective(&p, &q_now) + 1e-12);
        }
        assert!(kkt_residual(&s, &p, &sol.q) < 1e-6, "{p:?} -> {sol:?}");
        let model_tau = s.model().torque(&sol.q, p.load_kg, &p.gravity_body);
        assert_eq!(model_tau, sol.tau);
        assert!((s.objective(&p, &sol.q) - sol.objective).abs() < 1e-15);
    }
}

#[test]
fn reachable_target_is_reached_by_repeated_solves() {
    // Re-solving from the present pose walks the arm to full cancellation (method.md).
    let mut s = solver();
    let target_pose = [0.4, 0.6, -0.3, 0.5];
    let tau = s.model().torque(&target_pose, 0.4, &[0.0, 0.0, G]);
    let mut q = [0.0, 0.0, 0.0, 0.0];
    for _ in 0..300 {
        let sol = s.solve(&problem(tau, q, 0.4), Some(&q)).unwrap();
        q = sol.q;
    }
    let reached = s.model().torque(&q, 0.4, &[0.0, 0.0, G]);
    for k in 0..3 {
        assert!((reached[k] - tau[k]).abs() < 1e-6, "{reached:?} vs {tau:?}");
    }
}

#[test]
fn reachable_target_is_reached_in_one_solve_with_a_tiny_step_weight() {
    let mut s = solver();
    let mut p = problem([0.0; 3], [0.0; 4], 0.0);
    p.w2 = [1e-6; 4];
    p.tau_target = s
        .model()
        .torque(&[0.3, -0.5, 0.8, 0.2], 0.0, &p.gravity_body);
    // The reachable set is a 2-D family of poses, almost flat in W2: many iterations.
    s.set_limits(300, None);
    let sol = s.solve(&p, None).unwrap();
    assert_eq!(sol.status, SolveStatus::Solved);
    for k in 0..3 {
        assert!((sol.tau[k] - p.tau_target[k]).abs() < 1e-5, "{sol:?}");
    }
}

#[test]
fn unreachable_target_ends_at_the_constrained_best() {
    let mut s = solver();
    // Far more pitch torque than the arm can make: the arm stretches out and a bound is active.
    for (tau, q_now) in [
        ([0.0, -5.0, 0.0], [0.0, 0.0, 0.0, 0.0]),
        ([3.0, 2.0, 0.0], [0.2, -0.5, 0.4, 0.1]),
        ([-4.0, 0.5, 0.0], [-0.3, 0.5, -0.5, 0.3]),
    ] {
        let p = problem(tau, q_now, 0.4);
        let sol = s.solve(&p, None).unwrap();
        assert_eq!(sol.status, SolveStatus::Solved);
        let err: f64 = (0..3)
            .map(|k| (sol.tau[k] - tau[k]).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(err > 0.5, "target should be unreachable: {sol:?}");
        assert!(kkt_residual(&s, &p, &sol.q) < 1e-6, "{sol:?}");
    }
}

#[test]
fn active_plane_constraints_are_respected() {
    let mut s = solver();
    let mut rng = Lcg(99);
    let mut active_cases = 0;
    for _ in 0..400 {
        let mut p = problem(
            [rng.range(-2.0, 2.0), rng.range(-2.0, 2.0), 0.0],
            [0.0; 4],
            0.4,
        );
        p.d_s = 0.06;
        p.q_now = rng.pose(s.model());
        if s.max_violation(&p, &p.q_now) > 0.0 {
            continue;
        }
        let sol = s.solve(&p, None).unwrap();
        assert!(s.max_violation(&p, &sol.q) <= 1e-10, "{sol:?}");
        let pose = s.model().pose(&sol.q);
        if (1..4).any(|i| (pose.points[i].z - p.d_s).abs() < 1e-8) {
            active_cases += 1;
            assert!(kkt_residual(&s, &p, &sol.q) < 1e-6, "{p:?} {sol:?}");
            // Without the plane the same start goes through it: the constraint binds.
            let mut free = p;
            free.d_s = -10.0;
            let unconstrained = s.solve(&free, Some(&sol.q)).unwrap();
            assert!(unconstrained.objective < sol.objective - 1e-12);
            assert!(s.max_violation(&p, &unconstrained.q) > 1e-6);
        }
    }
    assert!(
        active_cases >= 10,
        "only {active_cases} instances with an active plane row"
    );
}

#[test]
fn start_outside_the_bounds_is_projected() {
    let mut s = solver();
    let p = problem([0.0, -0.5, 0.0], [4.0, -3.0, 2.5, 0.0], 0.0);
    let sol = s.solve(&p, None).unwrap();
    assert!(s.max_violation(&p, &sol.q) == 0.0, "{sol:?}");
    let sol = s
        .solve(
            &problem([0.2, 0.1, 0.0], [0.0; 4], 0.0),
            Some(&[-9.0, 9.0, -9.0, 9.0]),
        )
        .unwrap();
    assert!(s.max_violation(&problem([0.2, 0.1, 0.0], [0.0; 4], 0.0), &sol.q) == 0.0);
}

#[test]
fn infeasible_start_reaches_the_feasible_side() {
    let mut s = solver();
    let mut p = problem([0.3, -0.4, 0.0], [0.0, -2.0, -1.6, 0.0], 0.0);
    p.d_s = 0.06;
    assert!(
        s.max_violation(&p, &p.q_now) > 0.0,
        "start must violate the plane"
    );
    let sol = s.solve(&p, None).unwrap();
    assert!(s.max_violation(&p, &sol.q) <= 1e-10, "{sol:?}");
    assert_ne!(sol.status, SolveStatus::FallbackPose);
}

#[test]
fn iteration_cap_still_gives_a_feasible_pose() {
    let mut s = solver();
    s.set_limits(1, None);
    let mut rng = Lcg(3);
    for _ in 0..100 {
        let mut p = problem(
            [rng.range(-3.0, 3.0), rng.range(-3.0, 3.0), 0.0],
            [0.0; 4],
            0.4,
        );
        p.d_s = 0.06;
        p.q_now = rng.pose(s.model());
        let sol = s.solve(&p, None).unwrap();
        assert!(s.max_violation(&p, &sol.q) <= 1e-10, "{sol:?}");
    }
}

#[test]
fn non_finite_inputs_are_errors() {
    let mut s = solver();
    let good = problem([0.1, 0.2, 0.0], [0.0; 4], 0.0);
    let mut bad = good;
    bad.tau_target[1] = f64::NAN;
    assert_eq!(
        s.solve(&bad, None),
        Err(SolveError::NonFinite {
            field: "tau_target",
            index: 1
        })
    );
    let mut bad = good;
    bad.q_now[3] = f64::INFINITY;
    assert_eq!(
        s.solve(&bad, None),
        Err(SolveError::NonFinite {
            field: "q_now",
            index: 3
        })
    );
    let mut bad = good;
    bad.gravity_body[0] = f64::NEG_INFINITY;
    assert!(matches!(
        s.solve(&bad, None),
        Err(SolveError::NonFinite {
            field: "gravity_body",
            ..
        })
    ));
    let mut bad = good;
    bad.load_kg = -1.0;
    assert!(matches!(
        s.solve(&bad, None),
        Err(SolveError::Negative {
            field: "load_kg",
            ..
        })
    ));
    let mut bad = good;
    bad.w2[2] = 0.0;
    assert!(matches!(
        s.solve(&bad, None),
        Err(SolveError::NotPositive {
            field: "w2",
            index: 2
        })
    ));
    assert_eq!(
        s.solve(&good, Some(&[0.0, f64::NAN, 0.0, 0.0])),
        Err(SolveError::NonFiniteWarmStart { index: 1 })
    );
    // The solver still works after the errors.
    assert_eq!(s.solve(&good, None).unwrap().status, SolveStatus::Solved);
}

#[test]
fn impossible_plane_is_an_error_not_a_pose() {
    // Link 1's CoM is fixed at z ≈ 0.0947 m: no pose satisfies d_s = 0.2.
    let mut s = solver();
    let mut p = problem([0.1, 0.2, 0.0], [0.0; 4], 0.0);
    p.d_s = 0.2;
    assert_eq!(
        s.solve(&p, None),
        Err(SolveError::NoFeasiblePose { d_s: 0.2 })
    );
}

#[test]
fn time_budget_stops_early_with_a_feasible_pose() {
    let mut s = SwingSolver::new(&Config::default()).unwrap();
    s.set_limits(100, Some(std::time::Duration::from_micros(50)));
    let p = problem([2.0, -2.5, 0.0], [0.0, 1.5, -1.0, 0.5], 0.4);
    // A simulated clock that advances 40 µs per reading: the budget ends after two iterations.
    let mut t = std::time::Duration::ZERO;
    let mut clock = || {
        t += std::time::Duration::from_micros(40);
        t
    };
    let sol = s.solve_with_clock(&p, None, &mut clock).unwrap();
    assert_eq!(sol.status, SolveStatus::TimeLimit);
    assert_eq!(sol.iterations, 2);
    assert!(s.max_violation(&p, &sol.q) == 0.0);
    assert!(sol.objective <= s.objective(&p, &p.q_now));
}

#[test]
fn lagrangian_hessian_matches_finite_differences_of_the_gradient() {
    let s = solver();
    let m = s.model();
    let mut rng = Lcg(5);
    for _ in 0..30 {
        let mut p = problem(
            [rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), 0.0],
            rng.pose(m),
            0.3,
        );
        p.gravity_body = [rng.range(-2.0, 2.0), rng.range(-2.0, 2.0), 9.5];
        p.d_s = 0.05;
        let q = rng.pose(m);
        let lambda = [
            0.0,
            rng.range(0.0, 3.0),
            rng.range(0.0, 3.0),
            rng.range(0.0, 3.0),
        ];
        let grad_l = |q: [f64; 4]| {
            let x = nlp::NlpPoint::new(m, &p, q);
            x.gradient - x.constraint_jacobian.transpose() * nalgebra::Vector4::from(lambda)
        };
        let analytic = nlp::NlpPoint::new(m, &p, q).lagrangian_hessian(m, &p, &lambda);
        let h = 1e-6;
        for j in 0..4 {
            let (mut a, mut b) = (q, q);
            a[j] += h;
            b[j] -= h;
            let col = (grad_l(a) - grad_l(b)) / (2.0 * h);
            for r in 0..4 {
                assert!(
                    (analytic[(r, j)] - col[r]).abs() < 1e-6,
                    "{r} {j}: {} vs {}",
                    analytic[(r, j)],
                    col[r]
                );
            }
        }
        // And the gradient itself against differences of the objective.
        let x = nlp::NlpPoint::new(m, &p, q);
        for j in 0..4 {
            let (mut a, mut b) = (q, q);
            a[j] += h;
            b[j] -= h;
            let fd = (s.objective(&p, &a) - s.objective(&p, &b)) / (2.0 * h);
            assert!((x.gradient[j] - fd).abs() < 1e-7);
        }
    }
}

mod properties {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]

        /// Whatever the inputs (starts outside the bounds or above the plane, tilted gravity,
        /// any weights, tight caps), the answer is a finite pose within the bounds and below
        /// the plane, or a typed error; never a NaN.
        #[test]
        fn answer_is_always_feasible_and_finite(
            tau in prop::array::uniform3(-4.0..4.0f64),
            q_now in prop::array::uniform4(-4.0..4.0f64),
            warm in prop::option::of(prop::array::uniform4(-4.0..4.0f64)),
            load in 0.0..1.0f64,
            tilt in prop::array::uniform2(-0.6..0.6f64),
            w1 in 0.0..50.0f64,
            w2 in 1e-3..10.0f64,
            d_s in -0.1..0.09f64,
            max_iterations in 1u32..40,
        ) {
            let mut s = solver();
            s.set_limits(max_iterations, None);
            let mut p = problem(tau, q_now, load);
            p.gravity_body = [-G * tilt[1].sin(), G * tilt[0].sin() * tilt[1].cos(), G * tilt[0].cos() * tilt[1].cos()];
            p.w1 = [w1; 3];
            p.w2 = [w2; 4];
            p.d_s = d_s;
            let sol = s.solve(&p, warm.as_ref()).unwrap();
            prop_assert!(sol.q.iter().chain(&sol.tau).all(|v| v.is_finite()));
            prop_assert!(sol.objective.is_finite());
            prop_assert!(s.max_violation(&p, &sol.q) <= 1e-10, "{:?}", sol);
            // Never worse than a feasible start.
            let projected: [f64; 4] = std::array::from_fn(|j| {
                warm.unwrap_or(q_now)[j].clamp(s.model().q_min[j], s.model().q_max[j])
            });
            if s.max_violation(&p, &projected) == 0.0 {
                prop_assert!(sol.objective <= s.objective(&p, &projected) + 1e-12);
            }
        }
    }
}
