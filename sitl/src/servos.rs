//! The arm's servo bus: five XM430-W350 on the `dynamixel` mock (IDs 11-15,
//! 1 Mbps). Joints 1-4 are IDs 11-14; their present position, velocity and
//! acceleration are the plant's joint motion. ID 15 is the gripper.

use std::sync::{Arc, Mutex, MutexGuard};

use dynamixel::mock::MockBus;

use crate::arm::{JOINTS, JointState};
use crate::vehicle::ServoBus;

pub const ARM_IDS: [u8; JOINTS] = [11, 12, 13, 14];
pub const GRIPPER_ID: u8 = 15;
pub const BUS_IDS: [u8; 5] = [11, 12, 13, 14, 15];
pub const BAUD: u32 = 1_000_000;

/// The OpenMANIPULATOR-X bus with factory-default servos at raw 2048 (0 rad).
pub fn arm_bus() -> MockBus {
    MockBus::new(&BUS_IDS, BAUD)
}

fn joints_of(bus: &MockBus) -> JointState {
    let mut j = JointState::default();
    for (i, id) in ARM_IDS.iter().enumerate() {
        // A servo that left the bus (its ID changed) leaves its joint where
        // the plant last knew nothing better: at rest at 0.
        if let Some(s) = bus.servo(*id) {
            j.q[i] = s.present_position_rad();
            j.qd[i] = s.present_velocity_rad_s();
            j.qdd[i] = s.present_acceleration_rad_s2();
        }
    }
    j
}

impl ServoBus for MockBus {
    fn receive(&mut self, bytes: &[u8], now_s: f64) -> Vec<(f64, Vec<u8>)> {
        MockBus::receive(self, bytes, now_s)
    }
    fn advance(&mut self, now_s: f64) {
        MockBus::advance(self, now_s);
    }
    fn joints(&self) -> JointState {
        joints_of(self)
    }
}

/// The bus shared with a pty server (`aadc-sitl`).
#[derive(Debug, Clone)]
pub struct SharedBus(pub Arc<Mutex<MockBus>>);

impl SharedBus {
    fn lock(&self) -> MutexGuard<'_, MockBus> {
        // A panic elsewhere while holding the lock leaves a usable bus state.
        self.0.lock().unwrap_or_else(|p| p.into_inner())
    }
}

impl ServoBus for SharedBus {
    fn receive(&mut self, bytes: &[u8], now_s: f64) -> Vec<(f64, Vec<u8>)> {
        self.lock().receive(bytes, now_s)
    }
    fn advance(&mut self, now_s: f64) {
        self.lock().advance(now_s);
    }
    fn joints(&self) -> JointState {
        joints_of(&self.lock())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;
    use crate::vehicle::{Vehicle, VehicleConfig};
    use dynamixel::protocol::Instruction;

    fn write(id: u8, address: u16, data: &[u8]) -> Vec<u8> {
        Instruction::Write {
            id,
            address,
            data: data.to_vec(),
        }
        .encode()
        .unwrap()
    }

    /// A goal position written over the wire moves the plant's joint.
    #[test]
    fn commanded_goal_positions_move_the_plant() {
        let scenario = Scenario::builtin("sim1").unwrap();
        let mut v =
            Vehicle::new(VehicleConfig::for_scenario(&scenario), scenario, arm_bus()).unwrap();
        let replies = v.servo_in(&write(12, 64, &[1])); // Torque Enable
        assert_eq!(replies.len(), 1);
        let goal: u32 = 2048 + 300; // ≈ 0.46 rad
        let replies = v.servo_in(&write(12, 116, &goal.to_le_bytes()));
        // Status packet with no error byte set.
        assert_eq!(replies[0].1[8], 0, "{replies:?}");
        v.step_to(3.0);
        let q = v.flight().plant().joints().q;
        let want = 300.0 * std::f64::consts::TAU / 4096.0;
        assert!((q[1] - want).abs() < 2e-3, "{q:?}");
        assert_eq!(q[0], 0.0);
    }
}
