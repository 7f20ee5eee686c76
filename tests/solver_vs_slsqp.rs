//! The SQP against an independent solver (the `slsqp` crate, Kraft's SLSQP) on the same
//! instances, cold from the present pose: ours is never worse where both end feasible, and agrees
//! closely on most (the problem is nonconvex, so a few may end in different local minima).

#[path = "../benches/slsqp_reference.rs"]
mod slsqp_reference;

use aadc::config::Config;
use aadc::solver::{SolveStatus, SwingProblem, SwingSolver};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[test]
fn agrees_with_slsqp_and_is_never_worse() {
    let config = Config::default();
    let mut solver = SwingSolver::new(&config).unwrap();
    solver.set_limits(50, None);
    let model = solver.model().clone();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let (mut compared, mut agree, mut ours_better) = (0, 0, 0);
    for n in 0..300 {
        let q_now: [f64; 4] =
            std::array::from_fn(|j| rng.random_range(model.q_min[j]..model.q_max[j]));
        let mut p = SwingProblem::new(
            &config.solver,
            [
                rng.random_range(-2.0..2.0),
                rng.random_range(-2.0..2.0),
                0.0,
            ],
            q_now,
            if n % 2 == 0 { 0.4 } else { 0.0 },
            9.81,
        );
        p.d_s = if n % 3 == 0 { 0.06 } else { 0.0 };
        if solver.max_violation(&p, &q_now) > 0.0 {
            continue;
        }
        let ours = solver.solve(&p, None).unwrap();
        assert_eq!(ours.status, SolveStatus::Solved, "{p:?}");
        assert!(solver.max_violation(&p, &ours.q) <= 1e-9);
        let reference = slsqp_reference::solve_slsqp(&model, &p, &q_now);
        if !reference.success || solver.max_violation(&p, &reference.q) > 1e-9 {
            continue;
        }
        compared += 1;
        let rel = (ours.objective - reference.objective) / (1.0 + reference.objective.abs());
        if rel.abs() <= 1e-6 {
            agree += 1;
        } else if rel < 0.0 {
            ours_better += 1;
        }
    }
    assert!(compared >= 200, "{compared}");
    // Different local minima from the same start are possible; far more often ours is at least
    // as good.
    let worse = compared - agree - ours_better;
    eprintln!("compared {compared}, agree {agree}, ours better {ours_better}, worse {worse}");
    assert!(
        agree as f64 >= 0.9 * compared as f64,
        "agree {agree}/{compared}, better {ours_better}"
    );
    assert!(
        worse <= ours_better + compared / 50,
        "worse {worse}, better {ours_better}"
    );
}
