//! `aadc sim --scenario sim2 --mode compare` minus the file writing: both 50 s runs (20 s
//! pre-roll + 30 s measured) on the two threads the command uses. Target: ≤ 3 s wall on the
//! team machine, figures included (see the README for the whole command's time).

use aadc::sim::Mode;
use aadc::sim::progress::ProgressBoard;
use aadc::sim::runner::{Setup, run_all};
use criterion::{Criterion, criterion_group, criterion_main};
use sitl::scenario::Scenario;

fn sim2_compare(c: &mut Criterion) {
    let scenario = Scenario::builtin("sim2").unwrap();
    let setup = Setup::new(&scenario, None).unwrap();
    let mut group = c.benchmark_group("sim");
    group.sample_size(10);
    group.measurement_time(std::time::Duration::from_secs(20));
    group.bench_function("sim2_compare", |b| {
        b.iter(|| run_all(&setup, &[Mode::NoSwing, Mode::Aadc], &ProgressBoard::new()).unwrap())
    });
    group.finish();
}

criterion_group!(benches, sim2_compare);
criterion_main!(benches);
