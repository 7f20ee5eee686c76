//! Fuzzes the daemon's core with arbitrary runs of MAVLink messages, servo readings and time
//! steps; the invariants are the driver's (`core_driver.rs`). Any panic is a bug.
#![no_main]

#[path = "../core_driver.rs"]
mod driver;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    driver::run(data);
});
