//! The SITL vehicle as the runner drives it: `sitl::vehicle::Vehicle` with the arm's five
//! XM430-W350 servos on `dynamixel`'s mock bus (`sitl::servos`), stepped one plant step at a
//! time.

use dynamixel::mock::MockBus;
use dynamixel::transaction::Timing;
use sitl::mav::{Link, Personality};
use sitl::scenario::Scenario;
use sitl::servos::{ARM_IDS, arm_bus};
use sitl::vehicle::{Vehicle, VehicleConfig};

use super::metrics::RotorDrag;
use super::recorder::Truth;
use super::servo_bus::TimedBus;
use crate::config::Config;

/// The vehicle and its bus.
pub struct SimVehicle {
    inner: Vehicle<MockBus>,
    dt: f64,
}

/// The bus as the daemon's side reaches it: through the vehicle, at the vehicle's time.
struct BusPort<'a>(&'a mut Vehicle<MockBus>);

impl TimedBus for BusPort<'_> {
    fn exchange(&mut self, bytes: &[u8], _now_s: f64) -> Vec<(f64, Vec<u8>)> {
        // The mock queues a request behind one still on the line, so sending at the
        // vehicle's time is sending as soon as the line is free.
        self.0.servo_in(bytes)
    }
}

impl SimVehicle {
    /// Boots the vehicle in trimmed hover with the arm at the daemon's home pose (where the
    /// daemon holds it while idle, so the start is still).
    pub fn new(
        scenario: &Scenario,
        config: &Config,
        autopilot: Personality,
    ) -> anyhow::Result<Self> {
        let mut bus = arm_bus();
        for (id, q) in ARM_IDS.iter().zip(config.servos.home_pose_rad) {
            if let Some(s) = bus.servo_mut(*id) {
                s.place_at_rad(q);
            }
        }
        let mut vehicle_config = VehicleConfig::for_scenario(scenario);
        vehicle_config.personality = autopilot;
        let inner = Vehicle::new(vehicle_config, scenario.clone(), bus)?;
        let dt = inner.flight().dt();
        Ok(Self { inner, dt })
    }

    /// Seconds since boot (the start of the pre-roll).
    pub fn time_s(&self) -> f64 {
        self.inner.time()
    }

    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// One plant step.
    pub fn step(&mut self) {
        let t = self.inner.time() + self.dt;
        self.inner.step_to(t);
    }

    /// What the autopilot sent since the last call: (to the companion computer, to the
    /// ground station).
    pub fn take_link_bytes(&mut self) -> (Vec<u8>, Vec<u8>) {
        let (mut onboard, mut gcs) = (Vec::new(), Vec::new());
        for (link, bytes) in self.inner.mavlink_out() {
            match link {
                Link::Onboard => onboard.extend(bytes),
                Link::Gcs => gcs.extend(bytes),
            }
        }
        (onboard, gcs)
    }

    /// What the companion computer sent the autopilot now.
    pub fn give_onboard_bytes(&mut self, bytes: &[u8]) {
        if !bytes.is_empty() {
            self.inner.mavlink_in(Link::Onboard, bytes);
        }
    }

    pub fn servo_bus(&mut self) -> impl TimedBus + '_ {
        BusPort(&mut self.inner)
    }

    /// The true state now.
    pub fn truth(&self) -> Truth {
        let flight = self.inner.flight();
        let (_, torque) = flight.plant().rotor_wrench();
        Truth {
            row: flight.truth(),
            propeller_torque_nm: torque.into(),
        }
    }
}

/// The true vehicle's rotor constants (the plant's, not the daemon's belief).
pub fn rotor_drag() -> RotorDrag {
    let rotors = sitl::plant::PlantParams::default().rotors;
    RotorDrag {
        thrust_coeff: rotors.k_f,
        torque_per_thrust_m: rotors.k_m,
    }
}

/// How the daemon's side waits for the servos: the configured baud and read timeout.
pub fn servo_timing(config: &Config) -> Timing {
    Timing {
        margin_s: config.servos.read_timeout_ms as f64 * 1e-3,
        ..Timing::new(config.servos.baud)
    }
}
