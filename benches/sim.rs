//! `aadc sim --scenario sim2 --mode compare`: both 50 s runs (20 s pre-roll + 30 s measured)
//! on the two threads the command uses, then everything it writes (metrics, traces, seven
//! PNG figures, report) into a scratch directory. Target: ≤ 3 s wall on the team machine.

use std::time::Instant;

use aadc::sim::Mode;
use aadc::sim::output::{self, ScenarioSummary};
use aadc::sim::progress::ProgressBoard;
use aadc::sim::runner::{Setup, run_all};
use criterion::{Criterion, criterion_group, criterion_main};
use sitl::scenario::Scenario;

fn sim2_compare(c: &mut Criterion) {
    let scenario = Scenario::builtin("sim2").unwrap();
    let setup = Setup::new(&scenario, None).unwrap();
    let out = std::env::temp_dir().join(format!("aadc-bench-sim-{}", std::process::id()));
    let summary = ScenarioSummary::of(&scenario);
    let limits = (setup.config.arm.q_min_rad, setup.config.arm.q_max_rad);
    let mut group = c.benchmark_group("sim");
    group.sample_size(10);
    group.measurement_time(std::time::Duration::from_secs(8));
    group.bench_function("sim2_compare_runs", |b| {
        b.iter(|| run_all(&setup, &[Mode::NoSwing, Mode::Aadc], &ProgressBoard::new()).unwrap())
    });
    group.bench_function("sim2_compare_whole_command", |b| {
        b.iter(|| {
            let started = Instant::now();
            let runs =
                run_all(&setup, &[Mode::NoSwing, Mode::Aadc], &ProgressBoard::new()).unwrap();
            output::write(
                output::begin(&out, true).unwrap(),
                &summary,
                &runs,
                setup.rotor_drag(),
                limits,
                "bench",
                started,
            )
            .unwrap()
        })
    });
    group.finish();
    let _ = std::fs::remove_dir_all(&out);
}

criterion_group!(benches, sim2_compare);
criterion_main!(benches);
