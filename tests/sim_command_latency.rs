//! `aadc sim --command-latency-ms`: the daemon's servo bytes reach the simulated bus that
//! much later. What a longer path to the bus must do to the daemon: nothing to a held arm,
//! a changed swing, and, past the servo read timeout, reads that time out.

use aadc::config::Config;
use aadc::sim::Mode;
use aadc::sim::output::RunRecord;
use aadc::sim::runner::{Setup, run};
use sitl::scenario::Scenario;

/// A short pitch disturbance the swing answers.
fn scenario() -> Scenario {
    Scenario::from_toml(
        r#"
name = "latency"
duration_s = 2.0
settle_s = 1.0
load_kg = 0.0
[[disturbance]]
axis = "pitch"
kind = "step"
amplitude_nm = -0.4
start_s = 0.2
end_s = 2.0
"#,
    )
    .unwrap()
}

fn flown(latency_ms: f64, mode: Mode) -> RunRecord {
    let setup = Setup::with_config(&scenario(), &Config::default())
        .unwrap()
        .with_command_latency_ms(latency_ms)
        .unwrap();
    run(&setup, mode, &mut |_| {}).unwrap()
}

/// The largest difference between two runs' positions at the same instants, m.
fn largest_position_gap_m(a: &RunRecord, b: &RunRecord) -> f64 {
    assert_eq!(a.rows.len(), b.rows.len());
    a.rows
        .iter()
        .zip(&b.rows)
        .flat_map(|(x, y)| (0..3).map(move |k| (x.position_m[k] - y.position_m[k]).abs()))
        .fold(0.0, f64::max)
}

#[test]
fn a_held_arm_flies_the_same_whatever_the_latency() {
    // Only the home goal's rounding to the servo's ticks arrives later: micrometres.
    let gap_m = largest_position_gap_m(&flown(0.0, Mode::NoSwing), &flown(5.0, Mode::NoSwing));
    assert!(gap_m < 1e-5, "{gap_m} m");
}

#[test]
fn the_swing_feels_a_latency_within_the_read_timeout_without_missing_a_read() {
    let at_once = flown(0.0, Mode::Aadc);
    let late = flown(5.0, Mode::Aadc);
    let gap_m = largest_position_gap_m(&at_once, &late);
    assert!(
        gap_m > 1e-4,
        "5 ms between the daemon and the bus moved the vehicle by only {gap_m} m"
    );
    assert_eq!(late.counters.servo_misses, 0);
    assert!(!late.solve_times.is_empty());
}

#[test]
fn a_latency_past_the_read_timeout_costs_the_reads() {
    let timeout_ms = Config::default().servos.read_timeout_ms as f64;
    let late = flown(3.0 * timeout_ms, Mode::Aadc);
    assert!(
        late.counters.servo_misses > 0,
        "replies {} ms late were all on time",
        3.0 * timeout_ms
    );
}

#[test]
fn a_latency_out_of_range_is_refused() {
    for ms in [-1.0, f64::NAN, 5000.0] {
        let e = Setup::with_config(&scenario(), &Config::default())
            .unwrap()
            .with_command_latency_ms(ms)
            .err()
            .unwrap_or_else(|| panic!("{ms} ms taken"));
        assert!(e.to_string().contains("command latency"), "{e}");
    }
}
