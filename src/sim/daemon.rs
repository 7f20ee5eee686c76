//! The daemon's core as `aadc sim` builds it: the same `Core`, settings, arm model and SQP
//! solver as `aadc run` (`core::CoreSettings::from_config`, `core::SolverPlanner`).
//!
//! Two things differ from a flight, both in the configuration, not in the code:
//! - the solver runs without its wall-clock budget (`solver.max_time_us = 0`), on its
//!   iteration cap alone, so that a run does not depend on how busy the machine is. Its solve
//!   times are still measured and reported (`solver_max_us` shows whether the budget would
//!   have cut a solve short);
//! - the payload the daemon is told it carries (`arm.payload_kg`) is the scenario's, as the
//!   operator would configure it for that flight;
//! - a servo profile of 0 (unlimited, the configuration's default) becomes the XM430-W350's
//!   own limits. A real servo given profile 0 still moves at most at its no-load speed with
//!   finite acceleration; the mock servos would step to each goal within one plant step, and
//!   the arm's reaction torque (its inertia about joint 2 is about that of the whole body
//!   about its pitch axis) would then kick the vehicle at every goal.

use sitl::scenario::Scenario;

use crate::config::Config;
use crate::core::{Core, CoreSettings, SolverPlanner};
use crate::model::ArmModel;

/// The XM430-W350's no-load speed, 46 rpm at 12 V, in Profile Velocity units (0.229 rpm).
const XM430_NO_LOAD_SPEED_RAW: u32 = 200;
/// 40 rad/s² in Profile Acceleration units (214.577 rev/min²): what its 4.1 N·m stall torque
/// gives on the arm's inertia about joint 2 with the payload (~0.06 kg·m²), with margin.
const XM430_ACCELERATION_RAW: u32 = 107;

/// The configuration the daemon flies the scenario with.
pub fn flight_config(config: &Config, scenario: &Scenario) -> Config {
    let mut c = config.clone();
    c.solver.max_time_us = 0;
    c.arm.payload_kg = scenario.load_kg;
    if c.servos.profile_velocity_raw == 0 {
        c.servos.profile_velocity_raw = XM430_NO_LOAD_SPEED_RAW;
    }
    if c.servos.profile_acceleration_raw == 0 {
        c.servos.profile_acceleration_raw = XM430_ACCELERATION_RAW;
    }
    c
}

/// The daemon's core for `config` (from [`flight_config`]), started at `now_s`.
pub fn build(config: &Config, now_s: f64) -> anyhow::Result<Core> {
    let core = Core::new(
        CoreSettings::from_config(config)?,
        Box::new(ArmModel::new(config)),
        Box::new(SolverPlanner::new(config)?),
        now_s,
    )?;
    Ok(core)
}
