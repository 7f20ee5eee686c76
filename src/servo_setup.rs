//! The servo set-up plan: which register settings each servo of the arm should have, from the
//! configuration. One plan, three executors: `aadc run`'s start-up and `aadc servo setup` with
//! the DYNAMIXEL client (`shell::servo::apply`), the simulation on its virtual-time wire
//! (`sim::servo_bus`). So the gripper gets the same operating mode whoever sets it up. Its RAM
//! part, which a servo loses when it reboots, is also what the core writes again when a servo
//! fault stands ([`restore`]).

use dynamixel::xm430::{self, Area, Register, operating_mode};

use crate::config::ServoConfig;
use crate::core::RegisterWrite;

/// One register and the value it should hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Setting {
    pub register: &'static Register,
    pub value: i64,
}

impl Setting {
    /// EEPROM settings can only be written with torque off.
    pub fn is_eeprom(&self) -> bool {
        self.register.area == Area::Eeprom
    }
}

/// Torque on: what every executor writes after a servo's settings.
pub const TORQUE_ON: Setting = Setting {
    register: &xm430::TORQUE_ENABLE,
    value: 1,
};

/// What a servo does on the arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Joint,
    Gripper,
}

/// One servo's settings, EEPROM first.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServoPlan {
    pub id: u8,
    pub role: Role,
    pub settings: Vec<Setting>,
}

/// The arm's servos and their settings: Return Delay Time 0 (replies without delay), position
/// control for the joints and current-based position control for the gripper (it squeezes
/// the payload with a bounded current), the configured profile.
pub fn plan(servos: &ServoConfig) -> Vec<ServoPlan> {
    let one = |id: u8, role: Role| {
        // The base turns the arm about the yaw axis and has its own acceleration.
        let profile_acceleration_raw = if id == servos.joint_ids[0] {
            servos.base_profile_acceleration_raw
        } else {
            servos.profile_acceleration_raw
        };
        let mode = match role {
            Role::Joint => operating_mode::POSITION,
            Role::Gripper => operating_mode::CURRENT_BASED_POSITION,
        };
        let setting = |register, value| Setting { register, value };
        ServoPlan {
            id,
            role,
            settings: vec![
                setting(&xm430::RETURN_DELAY_TIME, 0),
                setting(&xm430::OPERATING_MODE, i64::from(mode)),
                setting(
                    &xm430::PROFILE_VELOCITY,
                    i64::from(servos.profile_velocity_raw),
                ),
                setting(
                    &xm430::PROFILE_ACCELERATION,
                    i64::from(profile_acceleration_raw),
                ),
            ],
        }
    };
    servos
        .joint_ids
        .iter()
        .map(|&id| one(id, Role::Joint))
        .chain([one(servos.gripper_id, Role::Gripper)])
        .collect()
}

/// What a servo loses when it reboots (a dip of the servo supply): the plan's RAM settings
/// (the profile) and its torque, register by register, torque last. Written to servos that
/// did not reboot it changes nothing; one that did holds where it is once its torque is on.
pub fn restore(servos: &ServoConfig) -> Vec<RegisterWrite> {
    let plans = plan(servos);
    let mut writes: Vec<RegisterWrite> = Vec::new();
    for p in &plans {
        let ram = p.settings.iter().copied().filter(|x| !x.is_eeprom());
        for setting in ram.chain([TORQUE_ON]) {
            match writes.iter_mut().find(|w| w.register == setting.register) {
                Some(w) => w.values.push((p.id, setting.value)),
                None => writes.push(RegisterWrite {
                    register: setting.register,
                    values: vec![(p.id, setting.value)],
                }),
            }
        }
    }
    writes
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Servos whose base has its own profile acceleration (21) apart from the others' (10).
    fn profiled_servos() -> ServoConfig {
        ServoConfig {
            profile_velocity_raw: 20,
            profile_acceleration_raw: 10,
            base_profile_acceleration_raw: 21,
            ..Default::default()
        }
    }

    #[test]
    fn a_restore_writes_the_profile_then_torque_on_to_every_servo() {
        let servos = profiled_servos();
        let w = restore(&servos);
        let names: Vec<&str> = w.iter().map(|x| x.register.name).collect();
        assert_eq!(
            names,
            [
                xm430::PROFILE_VELOCITY.name,
                xm430::PROFILE_ACCELERATION.name,
                xm430::TORQUE_ENABLE.name
            ]
        );
        assert_eq!(
            w[1].values,
            [(11, 21), (12, 10), (13, 10), (14, 10), (15, 10)]
        );
        assert!(w[2].values.iter().all(|&(_, v)| v == 1) && w[2].values.len() == 5);
    }

    #[test]
    fn joints_in_position_mode_the_gripper_in_current_based_position_eeprom_first() {
        let servos = profiled_servos();
        let p = plan(&servos);
        let value = |s: &ServoPlan, register| {
            s.settings
                .iter()
                .find(|x| x.register == register)
                .unwrap()
                .value
        };
        // The base (joint 1) has its own profile acceleration; the rest share one.
        let accel: Vec<i64> = p
            .iter()
            .map(|s| value(s, &xm430::PROFILE_ACCELERATION))
            .collect();
        assert_eq!(accel, [21, 10, 10, 10, 10]);
        let ids: Vec<u8> = p.iter().map(|s| s.id).collect();
        assert_eq!(ids, vec![11, 12, 13, 14, 15]);
        let mode = |s: &ServoPlan| value(s, &xm430::OPERATING_MODE);
        assert!(p[..4].iter().all(|s| mode(s) == 3 && s.role == Role::Joint));
        assert_eq!((mode(&p[4]), p[4].role), (5, Role::Gripper));
        for s in &p {
            let first_ram = s.settings.iter().position(|x| !x.is_eeprom()).unwrap();
            assert!(s.settings[first_ram..].iter().all(|x| !x.is_eeprom()));
        }
    }
}
