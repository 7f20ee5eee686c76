//! The paper's claims on the built-in SITL at its defaults (issue 6), as regression checks:
//! ratios AADC / no-swing over the measured part. A full run takes seconds in a release build
//! and minutes in a debug one: run with `cargo test --release --test sim_regression`.

use std::path::Path;

use aadc::sim::Mode;
use aadc::sim::metrics::{Comparison, Metrics};
use aadc::sim::progress::ProgressBoard;
use aadc::sim::runner::{Setup, run_all};
use aadc::sim::targets;
use sitl::scenario::Scenario;

fn compare(name: &str, config: Option<&Path>) -> Comparison {
    let scenario = Scenario::builtin(name).unwrap();
    let setup = Setup::new(&scenario, config).unwrap();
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

fn assert_targets(name: &str, config: Option<&Path>) {
    let c = compare(name, config);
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
    assert_targets("sim1", None);
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "minutes in a debug build: cargo test --release --test sim_regression"
)]
fn sim2_lumped_disturbance() {
    assert_targets("sim2", None);
}

/// The raw gyro (HIGHRES_IMU) as the observer's rate source meets the same targets.
#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "minutes in a debug build: cargo test --release --test sim_regression"
)]
fn sim2_with_highres_imu_rates() {
    let dir = std::env::temp_dir().join(format!("aadc-regression-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("imu.toml");
    std::fs::write(&config, "[mavlink]\nrate_source = \"highres_imu\"\n").unwrap();
    assert_targets("sim2", Some(&config));
    std::fs::remove_dir_all(&dir).unwrap();
}
