//! Swing-solver benchmark: our SQP and the `slsqp` crate, side by side, on fixed seeded
//! instances the benchmark generates itself:
//! - `trajectory`: 200 Hz, targets moving smoothly (partly beyond reach), each instance's
//!   present pose the previous solution (warm start), with and without the 0.4 kg payload;
//! - `random`: cold instances, random pose, target and tilt.
//!
//! Prints median / p99 solve times and quality counts, and writes every instance with both
//! answers to `$AADC_BENCH_OUT` (default `target/solver-bench/instances.jsonl`) for
//! `benches/solver_reference.py` (SciPy SLSQP and CasADi/IPOPT on the same instances).
//!
//! `cargo bench --bench solver` (optional argument: trajectory passes, default 3).

#[path = "slsqp_reference.rs"]
mod slsqp_reference;

use aadc::config::Config;
use aadc::model::ArmModel;
use aadc::solver::{SolveStatus, SwingProblem, SwingSolver};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::io::Write;
use std::time::Instant;

const RATE_HZ: f64 = 200.0;
const TRAJECTORY_STEPS: usize = 2000;
const RANDOM_INSTANCES: usize = 1000;

struct Instance {
    set: &'static str,
    problem: SwingProblem,
}

/// A smooth target: slow sines per axis, amplitude beyond what the arm can make at times.
fn trajectory(config: &Config, load_kg: f64, seed: u64, solver: &mut SwingSolver) -> Vec<Instance> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let base = solver.model().torque(&[0.0; 4], load_kg, &[0.0, 0.0, 9.81]);
    let amp: [f64; 2] = [rng.random_range(0.9..1.3), rng.random_range(1.4..1.8)];
    let period: [f64; 2] = [rng.random_range(3.0..8.0), rng.random_range(4.0..10.0)];
    let phase: [f64; 2] = [rng.random_range(0.0..6.3), rng.random_range(0.0..6.3)];
    let mut q_now = [0.0, -0.3, 0.6, 0.2];
    let mut out = Vec::with_capacity(TRAJECTORY_STEPS);
    for k in 0..TRAJECTORY_STEPS {
        let t = k as f64 / RATE_HZ;
        let wave = |i: usize| amp[i] * (std::f64::consts::TAU * t / period[i] + phase[i]).sin();
        // The arm's own static torque plus a moving disturbance: the target stays near what
        // hover at q = 0 needs and sweeps beyond reach at the peaks.
        let tau = [base[0] + wave(0), base[1] + wave(1), 0.0];
        let tilt = 0.05 * (std::f64::consts::TAU * t / 7.0).sin();
        let g = [9.81 * tilt.sin(), 0.0, 9.81 * tilt.cos()];
        let mut problem = SwingProblem::new(&config.solver, tau, q_now, load_kg, 9.81);
        problem.gravity_body = g;
        let sol = solver
            .solve(&problem, Some(&q_now))
            .expect("generated instance solves");
        out.push(Instance {
            set: "trajectory",
            problem,
        });
        q_now = sol.q;
    }
    out
}

/// Largest torque magnitude the arm can make in level hover (grid over joints 2-4; joint 1
/// only turns the torque about the vertical).
fn max_torque(model: &ArmModel, load_kg: f64) -> f64 {
    let n = 40;
    let mut best = 0.0_f64;
    for a in 0..=n {
        for b in 0..=n {
            for c in 0..=n {
                let at = |j: usize, k: usize| {
                    model.q_min[j] + (model.q_max[j] - model.q_min[j]) * k as f64 / n as f64
                };
                let tau = model.torque(
                    &[0.0, at(1, a), at(2, b), at(3, c)],
                    load_kg,
                    &[0.0, 0.0, 9.81],
                );
                best = best.max(tau[0].hypot(tau[1]));
            }
        }
    }
    best
}

fn random(config: &Config, model: &ArmModel, solver: &SwingSolver, seed: u64) -> Vec<Instance> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::with_capacity(RANDOM_INSTANCES);
    while out.len() < RANDOM_INSTANCES {
        let q_now: [f64; 4] =
            std::array::from_fn(|j| rng.random_range(model.q_min[j]..model.q_max[j]));
        let (roll, pitch) = (
            rng.random_range(-0.35..0.35_f64),
            rng.random_range(-0.35..0.35_f64),
        );
        let g = [
            -9.81 * pitch.sin(),
            9.81 * roll.sin() * pitch.cos(),
            9.81 * roll.cos() * pitch.cos(),
        ];
        let tau = [
            rng.random_range(-2.0..2.0),
            rng.random_range(-2.0..2.0),
            0.0,
        ];
        let load = if rng.random_bool(0.5) { 0.4 } else { 0.0 };
        let mut problem = SwingProblem::new(&config.solver, tau, q_now, load, 9.81);
        problem.gravity_body = g;
        if solver.max_violation(&problem, &q_now) > 0.0 {
            continue; // a start above the propeller plane is not a pose the arm can be in
        }
        out.push(Instance {
            set: "random",
            problem,
        });
    }
    out
}

#[derive(Default)]
struct Outcome {
    times_us: Vec<f64>,
    objective: Vec<f64>,
    violation: Vec<f64>,
    solved: usize,
    clarabel: u64,
    /// Answers with a higher F than the start (the present pose).
    worse_than_start: usize,
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn ours(solver: &mut SwingSolver, instances: &[Instance], warm: bool, passes: usize) -> Outcome {
    let mut o = Outcome::default();
    for pass in 0..passes {
        for inst in instances {
            if !warm {
                solver.forget_warm_start();
            }
            let p = &inst.problem;
            let t0 = Instant::now();
            let sol = solver
                .solve(p, Some(&p.q_now))
                .expect("benchmark instance solves");
            o.times_us.push(t0.elapsed().as_secs_f64() * 1e6);
            if pass == 0 {
                o.objective.push(sol.objective);
                o.violation.push(solver.max_violation(p, &sol.q));
                o.solved += usize::from(sol.status == SolveStatus::Solved);
                o.clarabel += u64::from(sol.clarabel_solves);
                o.worse_than_start += usize::from(sol.objective > solver.objective(p, &p.q_now));
            }
        }
    }
    o
}

fn slsqp(model: &ArmModel, solver: &SwingSolver, instances: &[Instance], passes: usize) -> Outcome {
    let mut o = Outcome::default();
    for pass in 0..passes {
        for inst in instances {
            let p = &inst.problem;
            let t0 = Instant::now();
            let r = slsqp_reference::solve_slsqp(model, p, &p.q_now);
            o.times_us.push(t0.elapsed().as_secs_f64() * 1e6);
            if pass == 0 {
                o.objective.push(r.objective);
                o.violation.push(solver.max_violation(p, &r.q));
                o.solved += usize::from(r.success);
                o.worse_than_start += usize::from(r.objective > solver.objective(p, &p.q_now));
            }
        }
    }
    o
}

fn row(name: &str, set: &str, o: &Outcome) {
    let mut t = o.times_us.clone();
    t.sort_by(f64::total_cmp);
    let max_violation = o.violation.iter().fold(0.0_f64, |a, v| a.max(*v));
    println!(
        "| {name:<14} | {set:<24} | {:>5} | {:>9.1} | {:>9.1} | {:>9.1} | {:>7} | {:>9.1e} |",
        o.objective.len(),
        percentile(&t, 0.5),
        percentile(&t, 0.99),
        t[t.len() - 1],
        o.solved,
        max_violation
    );
}

fn main() {
    let passes: usize = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(3);
    let config = Config::default();
    let mut solver = SwingSolver::new(&config).unwrap();
    let model = solver.model().clone();

    let mut sets: Vec<(&str, Vec<Instance>)> = vec![
        (
            "trajectory, 0.4 kg",
            trajectory(&config, 0.4, 11, &mut solver),
        ),
        (
            "trajectory, no payload",
            trajectory(&config, 0.0, 12, &mut solver),
        ),
    ];
    sets.push(("random (cold)", random(&config, &model, &solver, 13)));

    println!(
        "\nswing solver: {passes} timing passes; times in µs; 'ok' = solver reports success; viol = max bound/plane violation"
    );
    println!(
        "| solver         | instances                | n     | median µs | p99 µs    | max µs    | ok      | viol      |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    let mut results = Vec::new();
    for (name, instances) in &sets {
        let warm = instances[0].set == "trajectory";
        solver.forget_warm_start();
        let a = ours(&mut solver, instances, warm, passes);
        let b = slsqp(&model, &solver, instances, passes);
        row("aadc SQP", name, &a);
        row("slsqp crate", name, &b);
        results.push((a, b));
    }
    println!();
    let reach = [max_torque(&model, 0.0), max_torque(&model, 0.4)];
    for ((name, instances), (a, b)) in sets.iter().zip(&results) {
        let n = instances.len();
        let beyond = instances
            .iter()
            .filter(|i| {
                let t = i.problem.tau_target;
                t[0].hypot(t[1]) > reach[usize::from(i.problem.load_kg > 0.0)]
            })
            .count();
        println!(
            "{name}: target beyond the arm's reach (|τ_t| > {:.2} / {:.2} N·m without / with payload) on {beyond}/{n}",
            reach[0], reach[1]
        );
        let agree = (0..n)
            .filter(|&i| {
                (a.objective[i] - b.objective[i]).abs() <= 1e-6 * (1.0 + b.objective[i].abs())
            })
            .count();
        let better = (0..n)
            .filter(|&i| a.objective[i] < b.objective[i] - 1e-6 * (1.0 + b.objective[i].abs()))
            .count();
        println!(
            "{name}: objective within 1e-6 of slsqp on {agree}/{n}, lower on {better}, higher on {}; {} QPs went to clarabel; worse than the start: aadc {}, slsqp {}",
            n - agree - better,
            a.clarabel,
            a.worse_than_start,
            b.worse_than_start
        );
    }

    let path = std::env::var("AADC_BENCH_OUT").unwrap_or_else(|_| {
        let target = std::env::var("CARGO_TARGET_DIR").unwrap_or_else(|_| "target".to_string());
        format!("{target}/solver-bench/instances.jsonl")
    });
    write_instances(&path, &model, &config, &sets, &results).expect("write the instance file");
    println!("instances and answers written to {path}");
}

fn write_instances(
    path: &str,
    model: &ArmModel,
    config: &Config,
    sets: &[(&str, Vec<Instance>)],
    results: &[(Outcome, Outcome)],
) -> std::io::Result<()> {
    if let Some(dir) = std::path::Path::new(path).parent() {
        std::fs::create_dir_all(dir)?;
    }
    let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
    // First line: the arm, so the reference script builds the same model from data.
    let arm = &config.arm;
    let header = serde_json::json!({
        "model": {
            "mount_m": arm.mount_m,
            "dh": arm.dh.iter().map(|r| [r.alpha_rad, r.a_m, r.d_m, r.theta_offset_rad]).collect::<Vec<_>>(),
            "masses_kg": model.masses(),
            "coms_m": arm.links.iter().map(|l| l.com_m).collect::<Vec<_>>(),
            "payload_point_m": arm.payload_point_m,
            "q_min": model.q_min,
            "q_max": model.q_max,
        }
    });
    writeln!(f, "{header}")?;
    for ((name, instances), (a, b)) in sets.iter().zip(results) {
        for (i, inst) in instances.iter().enumerate() {
            let p = &inst.problem;
            let line = serde_json::json!({
                "set": name,
                "tau_target": p.tau_target, "q_now": p.q_now, "load_kg": p.load_kg,
                "gravity_body": p.gravity_body, "w1": p.w1, "w2": p.w2, "d_s": p.d_s,
                "aadc_objective": a.objective[i], "slsqp_objective": b.objective[i],
            });
            writeln!(f, "{line}")?;
        }
    }
    f.flush()
}
