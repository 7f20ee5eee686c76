//! The paper's claims on the built-in SITL at its defaults (issue 6), as regression checks:
//! ratios AADC / no-swing over the measured part. A full run takes seconds in a release build
//! and minutes in a debug one: run with `cargo test --release --test sim_regression`.

use aadc::sim::Mode;
use aadc::sim::metrics::{Comparison, Metrics};
use aadc::sim::progress::ProgressBoard;
use aadc::sim::runner::{Setup, run_all};
use aadc::sim::targets;
use sitl::scenario::Scenario;

fn compare(name: &str) -> Comparison {
    let scenario = Scenario::builtin(name).unwrap();
    let setup = Setup::new(&scenario, None).unwrap();
    let runs = run_all(&setup, &[Mode::NoSwing, Mode::Aadc], &ProgressBoard::new()).unwrap();
    let m: Vec<Metrics> = runs
        .iter()
        .map(|r| {
            Metrics::from_trace(
                name,
                r.mode,
                scenario.duration_s,
                &r.rows,
                &r.solve_times,
                setup.rotor_drag(),
            )
            .unwrap()
        })
        .collect();
    Comparison::new(&m[0], &m[1])
}

fn assert_targets(name: &str) {
    let c = compare(name);
    let judged = targets::judge(&c);
    assert!(!judged.is_empty());
    let missed: Vec<String> = judged
        .iter()
        .filter(|j| !j.2)
        .map(|(t, r, _)| format!("{} = {r:?} (target {})", t.field, t.describe()))
        .collect();
    assert!(missed.is_empty(), "{name}: {}", missed.join("; "));
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "minutes in a debug build: cargo test --release --test sim_regression"
)]
fn sim1_payload_release() {
    assert_targets("sim1");
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "minutes in a debug build: cargo test --release --test sim_regression"
)]
fn sim2_lumped_disturbance() {
    assert_targets("sim2");
}
