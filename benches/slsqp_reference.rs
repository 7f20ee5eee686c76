//! The swing NLP solved by the `slsqp` crate (Kraft's SLSQP, as SciPy uses), with analytic
//! gradients from the arm model: the reference our SQP is compared with in tests and benchmarks.

use aadc::model::ArmModel;
use aadc::solver::SwingProblem;

/// SLSQP's answer: pose, objective, and whether it reported success.
pub struct SlsqpResult {
    pub q: [f64; 4],
    pub objective: f64,
    pub success: bool,
}

/// Minimises the swing NLP from `start` with SLSQP.
pub fn solve_slsqp(model: &ArmModel, p: &SwingProblem, start: &[f64; 4]) -> SlsqpResult {
    let objective = |x: &[f64], grad: Option<&mut [f64]>, _: &mut ()| -> f64 {
        let q = [x[0], x[1], x[2], x[3]];
        let tau = model.torque(&q, p.load_kg, &p.gravity_body);
        let e: [f64; 3] = std::array::from_fn(|k| tau[k] - p.tau_target[k]);
        if let Some(g) = grad {
            let jac = model.torque_jacobian(&q, p.load_kg, &p.gravity_body);
            for j in 0..4 {
                g[j] = (0..3).map(|k| jac[(k, j)] * p.w1[k] * e[k]).sum::<f64>()
                    + p.w2[j] * (q[j] - p.q_now[j]);
            }
        }
        0.5 * ((0..3).map(|k| p.w1[k] * e[k] * e[k]).sum::<f64>()
            + (0..4)
                .map(|j| p.w2[j] * (q[j] - p.q_now[j]).powi(2))
                .sum::<f64>())
    };
    // fc(x) ≤ 0 form: d_s − p_ci.z ≤ 0 for the links whose height depends on q (2..4).
    let plane = |link: usize| {
        move |x: &[f64], grad: Option<&mut [f64]>, _: &mut ()| -> f64 {
            let q = [x[0], x[1], x[2], x[3]];
            let pose = model.pose(&q);
            if let Some(g) = grad {
                let jac = ArmModel::plane_jacobian(&pose);
                for j in 0..4 {
                    g[j] = -jac[(link, j)];
                }
            }
            p.d_s - pose.points[link].z
        }
    };
    let (c1, c2, c3) = (plane(1), plane(2), plane(3));
    let cons: [&dyn slsqp::Func<()>; 3] = [&c1, &c2, &c3];
    let bounds: Vec<(f64, f64)> = (0..4).map(|j| (model.q_min[j], model.q_max[j])).collect();
    let x0: Vec<f64> = (0..4)
        .map(|j| start[j].clamp(model.q_min[j], model.q_max[j]))
        .collect();
    let tols = slsqp::StopTols {
        ftol_rel: 1e-12,
        xtol_abs: vec![1e-10; 4],
        ..Default::default()
    };
    let (success, x) = match slsqp::minimize(objective, &x0, &bounds, &cons, (), 400, Some(tols)) {
        Ok((_, x, _)) => (true, x),
        Err((_, x, _)) => (false, x),
    };
    let q = [x[0], x[1], x[2], x[3]];
    let objective_value = {
        let tau = model.torque(&q, p.load_kg, &p.gravity_body);
        0.5 * ((0..3)
            .map(|k| p.w1[k] * (tau[k] - p.tau_target[k]).powi(2))
            .sum::<f64>()
            + (0..4)
                .map(|j| p.w2[j] * (q[j] - p.q_now[j]).powi(2))
                .sum::<f64>())
    };
    SlsqpResult {
        q,
        objective: objective_value,
        success,
    }
}
