//! The in-process run: the SITL vehicle and the daemon's core on one virtual clock.

use std::path::Path;

use sitl::scenario::Scenario;

use super::Mode;
use super::metrics::RotorDrag;
use super::output::RunRecord;

/// What every run of one command shares: the scenario and the daemon's configuration.
pub struct Setup {
    pub scenario: Scenario,
}

impl Setup {
    pub fn new(scenario: &Scenario, _config: Option<&Path>) -> anyhow::Result<Self> {
        Ok(Self {
            scenario: scenario.clone(),
        })
    }

    /// The true vehicle's rotor constants, for the rotor energy.
    pub fn rotor_drag(&self) -> RotorDrag {
        RotorDrag::default()
    }
}

/// Flies one run of the scenario in `mode`, reporting simulated seconds done to `progress`.
pub fn run(
    _setup: &Setup,
    _mode: Mode,
    _progress: &mut dyn FnMut(f64),
) -> anyhow::Result<RunRecord> {
    anyhow::bail!(
        "the in-process runner needs the SITL vehicle and the daemon core, not yet on main"
    )
}
