//! The daemon's core as `aadc sim` builds it: the same `Core`, settings, arm model and SQP
//! solver as `aadc run` (`core::CoreSettings::from_config`, `core::SolverPlanner`).
//!
//! Two things differ from a flight, both in the configuration, not in the code:
//! - the solver runs without its wall-clock budget (`solver.max_time_us = 0`), on its
//!   iteration cap alone, so that a run does not depend on how busy the machine is. Its solve
//!   times are still measured and reported (`solver_max_us` shows whether the budget would
//!   have cut a solve short);
//! - the payload the daemon is told it carries (`arm.payload_kg`) is the scenario's, as the
//!   operator would configure it for that flight (`runner::OperatorView` tells it another).

use sitl::scenario::Scenario;

use crate::config::Config;
use crate::core::{Core, CoreSettings, SolverPlanner};
use crate::model::ArmModel;

/// The configuration the daemon flies the scenario with.
pub fn flight_config(config: &Config, scenario: &Scenario) -> Config {
    let mut c = config.clone();
    c.solver.max_time_us = 0;
    c.arm.payload_kg = scenario.load_kg;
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
