//! The core's fuzz driver (`tests/fuzz/core_driver.rs`, the cargo-fuzz target's) on seeded random
//! runs, so that `cargo test` keeps its invariants without nightly: no panic, every queued
//! goal the commanded pose and inside the joint limits and below the propeller plane, nothing
//! commanded in fault, no non-finite value sent.

#[path = "fuzz/core_driver.rs"]
mod driver;

use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[test]
fn seeded_random_runs_keep_the_core_invariants() {
    let mut goals = 0;
    for seed in 0..SEEDS {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut data = vec![0u8; 2048];
        rng.fill_bytes(&mut data);
        goals += driver::run(&data);
    }
    // Random runs must reach the swing, not only the parsers.
    assert!(goals > 0, "no seeded run queued a goal");
}

const SEEDS: u64 = 48;
