//! A tlog recorded off the built-in SITL vehicle with no daemon on the link (the arm held at
//! its home pose, as with the swing off): what the companion computer's link carries, each
//! frame stamped with the vehicle's simulated time. For tests and the replay benchmark: a
//! recording of any length, the same every time, with the scenario's disturbance known.

use sitl::scenario::Scenario;

use crate::config::Config;
use crate::sim::vehicle::SimVehicle;
use crate::tlog::{encode_record, frame_len};

/// The UNIX time the synthetic recordings start at, µs (2027-01-01).
pub const START_UNIX_US: u64 = 1_798_761_600_000_000;

/// Records `seconds` of the SITL's onboard link flying `scenario` (from the start of its
/// pre-roll) as a tlog.
pub fn record(scenario: &Scenario, config: &Config, seconds: f64) -> anyhow::Result<Vec<u8>> {
    let truth = crate::sim::vehicle::truth_config(config, scenario)?;
    let autopilot = crate::sim::vehicle::autopilot(
        &truth,
        sitl::mav::AutopilotKind::Px4,
        scenario.controller,
        &[],
    )?;
    let mut vehicle = SimVehicle::new(scenario, config, autopilot)?;
    let steps = (seconds / vehicle.dt()).round() as u64;
    let mut out = Vec::new();
    for _ in 0..steps {
        vehicle.step();
        let (onboard, _) = vehicle.take_link_bytes();
        let unix_us = START_UNIX_US + (vehicle.time_s() * 1e6).round() as u64;
        let mut rest = &onboard[..];
        while let Some(len) = frame_len(rest).filter(|l| *l <= rest.len()) {
            encode_record(&mut out, unix_us, &rest[..len]);
            rest = &rest[len..];
        }
        anyhow::ensure!(rest.is_empty(), "the SITL sent a partial frame");
    }
    Ok(out)
}
