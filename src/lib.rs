//! `aadc`: active anti-disturbance control for an unmanned aerial manipulator.
//!
//! Pure cores (model, solver, observer, airframe, core) take time and inputs as arguments;
//! the tokio shell (`shell`) and the in-process simulation drive the same core.

pub mod airframe;
pub mod cli;
pub mod config;
pub mod core;
pub mod flightlog;
pub mod logfile;
pub mod model;
pub mod numfmt;
pub mod observer;
#[cfg(feature = "plot")]
pub mod plot;
#[cfg(feature = "plot")]
pub mod postflight;
pub mod routing;
pub mod servo_cli;
pub mod shell;
#[cfg(feature = "sim")]
pub mod sim;
pub mod solver;
pub mod tlog;
