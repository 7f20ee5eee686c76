//! The vehicle's MAVLink side: framing, the endpoint and the autopilot it plays.

pub mod endpoint;
pub mod frame;
pub mod personality;

pub use endpoint::{Endpoint, Link, Snapshot};
pub use frame::{LinkStats, decode, encode};
pub use personality::{AutopilotKind, Personality};
