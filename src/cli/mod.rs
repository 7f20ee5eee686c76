//! Subcommands of the `aadc` binary, one module each.

pub mod config;
pub mod doctor;
#[cfg(feature = "plot")]
pub mod log;
pub mod model;
#[cfg(feature = "sim")]
pub mod replay;
pub mod run;
pub mod servo;
#[cfg(feature = "sim")]
pub mod sim;
pub mod solve;
#[cfg(feature = "sim")]
pub mod sweep;
