//! The simulated vehicle: a hexarotor carrying an OpenMANIPULATOR-X arm, its
//! autopilot, its MAVLink endpoint and its servo bus, all on an injected clock.

pub mod arm;
pub mod autopilot;
pub mod flight;
pub mod joint_path;
pub mod mav;
pub mod plant;
pub mod rotors;
pub mod scenario;
pub mod sensors;
pub mod servos;
pub mod shell;
pub mod truth;
pub mod vehicle;
