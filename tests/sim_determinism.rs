//! Same scenario, same mode → the same trace bytes and the same numbers (apart from the
//! solver's wall-clock times, which are measurements of this machine, not simulation output).

use aadc::sim::Mode;
use aadc::sim::metrics::Metrics;
use aadc::sim::progress::ProgressBoard;
use aadc::sim::runner::{Setup, run_all};
use aadc::sim::trace;
use sitl::scenario::Scenario;

/// A short scenario with a drop and both kinds of disturbance, quick even in a debug build.
fn short_scenario() -> Scenario {
    Scenario::from_toml(
        r#"
name = "short"
duration_s = 3.0
settle_s = 1.0
load_kg = 0.4
drop_load_at_s = 2.0
[[disturbance]]
axis = "pitch"
kind = "sine"
amplitude_nm = 0.8
period_s = 4.0
start_s = 0.2
end_s = 3.0
[[disturbance]]
axis = "roll"
kind = "step"
amplitude_nm = -0.4
start_s = 0.5
end_s = 1.5
"#,
    )
    .unwrap()
}

fn without_wall_clock(mut m: Metrics) -> Metrics {
    m.solver_median_us = None;
    m.solver_p99_us = None;
    m.solver_max_us = None;
    m
}

#[test]
fn two_runs_give_identical_traces_and_metrics() {
    let scenario = short_scenario();
    let setup = Setup::new(&scenario, None).unwrap();
    let modes = [Mode::Aadc, Mode::NoSwing, Mode::Aadc];
    let runs = run_all(&setup, &modes, &ProgressBoard::new()).unwrap();
    let csv: Vec<String> = runs.iter().map(|r| trace::to_csv(&r.rows)).collect();
    assert_eq!(csv[0], csv[2], "two aadc runs differ");
    assert_ne!(
        csv[0], csv[1],
        "the swing changed nothing: the modes are not what they say"
    );
    let metrics: Vec<Metrics> = runs
        .iter()
        .map(|r| {
            let m = Metrics::from_trace(
                "short",
                r.mode,
                3.0,
                &r.rows,
                &r.solve_times,
                setup.rotor_drag(),
            );
            without_wall_clock(m.unwrap())
        })
        .collect();
    assert_eq!(metrics[0], metrics[2]);
    // The swing actually solved during the measured part.
    assert!(runs[0].solve_times.iter().any(|(t, _)| *t >= 0.0));
    assert!(runs[1].solve_times.is_empty(), "no-swing runs do not swing");
}
