//! The simulated vehicle: a hexarotor carrying an OpenMANIPULATOR-X arm, its
//! autopilot, its MAVLink endpoint and its servo bus, all on an injected clock.

pub mod scenario;
