//! The vehicle's MAVLink side: framing and the PX4-like endpoint.

pub mod endpoint;
pub mod frame;

pub use endpoint::{Endpoint, Link, Snapshot};
pub use frame::{LinkStats, decode, encode};
