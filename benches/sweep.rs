//! `aadc sweep` throughput: 8 cases of the default `random` family (each a 20 s pre-roll and
//! 30 s measured, flown in both modes) on one worker per core, without writing anything.
//! Target: ≥ 4 compare runs/s on the 2-core team machine; criterion reports it as
//! elements/s (one element = one case = one compare run).

use aadc::config::Config;
use aadc::sim::sweep::family::Family;
use aadc::sim::sweep::{Campaign, Flight, fly};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};

const CASES: usize = 8;

fn sweep(c: &mut Criterion) {
    let config = Config::default();
    let campaign = Campaign::of_family(Family::default(), 1, CASES, &config).unwrap();
    let flight = Flight::on_all_cores(&campaign, &config);
    let jobs = flight.jobs;
    let mut group = c.benchmark_group("sweep");
    group.sample_size(10);
    group.measurement_time(std::time::Duration::from_secs(20));
    group.throughput(Throughput::Elements(CASES as u64));
    group.bench_function(format!("random_family_{CASES}_cases_{jobs}_threads"), |b| {
        b.iter(|| fly(&flight, &|| {}).unwrap())
    });
    group.finish();
}

criterion_group!(benches, sweep);
criterion_main!(benches);
