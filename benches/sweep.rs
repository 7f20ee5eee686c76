//! `aadc sweep` throughput: 8 cases of the default `random` family (each a 20 s pre-roll and
//! 30 s measured, flown in both modes) on one worker per core, without writing anything.
//! Target: ≥ 4 compare runs/s on the 2-core team machine; criterion reports it as
//! elements/s (one element = one case = one compare run).

use aadc::config::Config;
use aadc::sim::sweep::family::Family;
use aadc::sim::sweep::{Campaign, Flight, Source, fly};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};

const CASES: usize = 8;

fn sweep(c: &mut Criterion) {
    let config = Config::default();
    let campaign = Campaign {
        source: Source::Family {
            family: Family::default(),
            seed: 1,
            count: CASES,
        },
        config: toml::to_string(&config).unwrap(),
        min_no_swing_offset_m: Family::default().min_no_swing_offset_m,
        controller: None,
    };
    let jobs = std::thread::available_parallelism().map_or(1, |n| n.get());
    let flight = Flight {
        campaign: &campaign,
        config: &config,
        shard: None,
        jobs,
        case_dir: None,
    };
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
