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

/// The same bus with joints 1-4 standing at `pose_rad`: the vehicle boots with its arm where
/// the companion computer holds it while idle (its home pose), so a flight starts still
/// instead of with the arm's move from 0 rad to home in the pre-roll. `aadc sim` and
/// `aadc-sitl` both boot this way, so the same scenario starts from the same state in both.
pub fn arm_bus_at(pose_rad: [f64; JOINTS]) -> MockBus {
    let mut bus = arm_bus();
    for (id, q) in ARM_IDS.iter().zip(pose_rad) {
        if let Some(s) = bus.servo_mut(*id) {
            s.place_at_rad(q);
        }
    }
    bus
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

/// The bus shared with a pty server (`aadc-sitl`). The server moves the bus on to its own
/// (wall) clock whenever bytes come, which runs up to a tick (or a stall) ahead of the
/// plant's; the plant reads the joints at its own time, under one lock, so that it sees the
/// servos as they were at that instant ([`dynamixel::mock::profile::Timeline`]) and never
/// a state from the server's later instant between its `advance` and `joints`.
#[derive(Debug, Clone)]
pub struct SharedBus {
    bus: Arc<Mutex<MockBus>>,
    /// The plant's time at its last `advance`.
    plant_s: f64,
}

impl SharedBus {
    pub fn new(bus: Arc<Mutex<MockBus>>) -> SharedBus {
        SharedBus { bus, plant_s: 0.0 }
    }

    fn lock(&self) -> MutexGuard<'_, MockBus> {
        // A panic elsewhere while holding the lock leaves a usable bus state.
        self.bus.lock().unwrap_or_else(|p| p.into_inner())
    }
}

impl ServoBus for SharedBus {
    fn receive(&mut self, bytes: &[u8], now_s: f64) -> Vec<(f64, Vec<u8>)> {
        self.lock().receive(bytes, now_s)
    }
    fn advance(&mut self, now_s: f64) {
        self.plant_s = now_s;
        self.lock().advance(now_s);
    }
    fn joints(&self) -> JointState {
        let mut bus = self.lock();
        bus.advance(self.plant_s);
        joints_of(&bus)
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

    /// The body's pitch rate over 2 s while joints 2-4 follow goals streamed at 100 Hz (the
    /// daemon's way), each received `lead_s` after the plant's instant, as `aadc-sitl`'s pty
    /// server receives them on its wall clock while the plant is up to a tick behind; the
    /// plant steps at 1 kHz and reads the joints at its own time.
    fn pitch_rates_with_goals_ahead_of_the_plant(lead_s: f64) -> Vec<f64> {
        let scenario = Scenario {
            disturbances: vec![],
            ..Scenario::builtin("sim2").unwrap()
        };
        let home = [0.0, -1.0, 1.0, 0.0];
        let bus = SharedBus::new(Arc::new(Mutex::new(arm_bus_at(home))));
        let mut config = VehicleConfig::for_scenario(&scenario);
        config.flight.gyro_noise = false;
        let mut v = Vehicle::new(config, scenario, bus).unwrap();
        for id in ARM_IDS {
            v.servo_in(&write(id, 9, &[0])); // Return Delay Time: the bus is free at once
            v.servo_in(&write(id, 108, &13u32.to_le_bytes())); // Profile Acceleration
            v.servo_in(&write(id, 112, &200u32.to_le_bytes())); // Profile Velocity
            v.servo_in(&write(id, 64, &[1])); // Torque Enable
        }
        let raw = |rad: f64| (2048.0 + rad * 4096.0 / std::f64::consts::TAU).round() as u32;
        let mut rates = Vec::new();
        for cycle in 0..200 {
            let t = 0.01 * f64::from(cycle);
            for (i, id) in ARM_IDS.iter().enumerate().skip(1) {
                let goal = home[i] + 0.4 * (3.0 * t + i as f64).sin();
                v.bus_mut()
                    .receive(&write(*id, 116, &raw(goal).to_le_bytes()), t + lead_s);
            }
            for step in 1..=10 {
                v.step_to(t + 0.001 * f64::from(step));
                rates.push(v.flight().plant().body().rate.y);
            }
        }
        rates
    }

    /// Goals that reach the bus up to a tick before the plant's clock does move the arm as
    /// goals received in step do, a fraction of a millisecond later: the plant never sees a
    /// goal before it has arrived (it would jump the joints, and their reaction kicks the
    /// body by a tenth of a radian per second and more).
    #[test]
    fn goals_ahead_of_the_plant_s_clock_move_the_arm_without_kicks() {
        let in_step = pitch_rates_with_goals_ahead_of_the_plant(0.0);
        let swing = in_step.iter().fold(0.0f64, |m, r| m.max(r.abs()));
        assert!(
            swing > 1e-3,
            "the streamed swing should move the body: {swing}"
        );
        eprintln!("in step: largest pitch rate {swing:.2e} rad/s");
        for lead_s in [0.0003, 0.0007, 0.0015, 0.02] {
            let ahead = pitch_rates_with_goals_ahead_of_the_plant(lead_s);
            let worst = in_step
                .iter()
                .zip(&ahead)
                .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
            let jump = ahead
                .windows(2)
                .fold(0.0f64, |m, w| m.max((w[1] - w[0]).abs()));
            eprintln!(
                "goals {lead_s} s ahead: pitch rate within {worst:.2e} rad/s of in step, largest step change {jump:.2e}"
            );
            // A goal 20 ms late is a different flight; a fraction of a tick is nearly the same.
            if lead_s < 0.002 {
                assert!(
                    worst < 0.2 * swing,
                    "lead {lead_s}: {worst} against a swing of {swing}"
                );
            }
            assert!(
                jump < 0.01,
                "lead {lead_s}: the body rate jumped {jump} rad/s in 1 ms"
            );
        }
    }
}
