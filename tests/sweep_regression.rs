//! The swing's targets on random disturbances, as a regression check: a fixed-seed campaign of
//! the built-in `random` family at the default configuration must keep median max-offset
//! ratio ≤ 0.45, p90 ≤ 0.65, no case worse than no swing and median max-tilt ratio ≤ 1
//! (`sweep::stats::TARGETS`, the same the report judges). Seconds in a release build, minutes
//! in a debug one: `cargo test --release --test sweep_regression`.

use aadc::config::Config;
use aadc::sim::sweep::family::Family;
use aadc::sim::sweep::stats::{self, Summary};
use aadc::sim::sweep::{Campaign, Flight, fly};

/// The controller does not meet the targets yet (`aadc sweep --count 100 --seed 1` gives a
/// max-offset ratio median 0.454 and p90 0.681, README): this check is marked expected-to-fail and fails
/// both ways, so the day the targets are met it fails until the mark is taken off.
const EXPECTED_TO_MISS: bool = true;

/// A few dozen cases: the campaign's seed is arbitrary and fixed. About a third of the
/// family's flights lose yaw control without the swing and are counted apart, so half the
/// cases scored is the floor.
const CASES: usize = 48;
const SEED: u64 = 2026;

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "minutes in a debug build: cargo test --release --test sweep_regression"
)]
fn random_family_keeps_the_sweep_targets() {
    let config = Config::default();
    let campaign = Campaign::of_family(Family::default(), SEED, CASES, &config).unwrap();
    let flight = Flight::on_all_cores(&campaign, &config);
    let file = fly(&flight, &|| {}).unwrap();
    let summary = Summary::of(&file.cases);
    assert!(
        summary.scored >= CASES / 2,
        "only {} of {CASES} cases scored",
        summary.scored
    );
    let judged = stats::judge(&summary);
    let table: Vec<String> = judged
        .iter()
        .map(|j| {
            format!(
                "{}: {} {}",
                j.target.describe(),
                j.value_text(),
                if j.met { "met" } else { "MISSED" }
            )
        })
        .collect();
    println!(
        "aadc sweep --count {CASES} --seed {SEED}: {}",
        table.join("; ")
    );
    let all_met = judged.iter().all(|j| j.met);
    if EXPECTED_TO_MISS {
        assert!(
            !all_met,
            "the sweep targets are met now: set EXPECTED_TO_MISS = false in tests/sweep_regression.rs ({})",
            table.join("; ")
        );
    } else {
        assert!(all_met, "sweep targets missed: {}", table.join("; "));
    }
}
