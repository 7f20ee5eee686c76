//! `aadc`: active anti-disturbance control for an unmanned aerial manipulator.
//!
//! Pure cores (model, solver, observer, airframe, core, the servo set-up plan) take time and inputs as arguments;
//! `daemon` puts the core and its servo bus schedule behind one sans-IO calling contract,
//! which the tokio shell (`shell`, `aadc run`) and the in-process simulation (`sim`) drive.

pub mod airframe;
pub mod cli;
pub mod config;
pub mod core;
pub mod daemon;
pub mod flightlog;
pub mod logfile;
pub mod model;
pub mod numfmt;
pub mod observer;
pub mod outdir;
#[cfg(feature = "plot")]
pub mod plot;
#[cfg(feature = "plot")]
pub mod postflight;
#[cfg(feature = "sim")]
pub mod replay;
pub mod routing;
pub mod servo_setup;
pub mod shell;
#[cfg(feature = "sim")]
pub mod sim;
pub mod solver;
pub mod thrust_model;
pub mod tlog;
pub mod toml_arrays;
