//! The SITL vehicle as the runner drives it: `sitl::vehicle::Vehicle` with the arm's five
//! XM430-W350 servos on `dynamixel`'s mock bus (`sitl::servos`), stepped one plant step at a
//! time.
//!
//! The simulated vehicle is built from a configuration's `[vehicle]` and `[arm]` tables
//! ([`plant_params`]), the same tables the daemon's model reads, so a configuration describes
//! one vehicle to both. A scenario's own `[vehicle]` and `[arm]` keys replace the
//! configuration's for the simulated vehicle only ([`truth_config`]): the daemon keeps the
//! configuration's values, which is how a model error is flown.

use anyhow::Context as _;
use dynamixel::mock::MockBus;
use dynamixel::transaction::Timing;
use sitl::arm::{ArmTruth, DhRow, LinkInertia, M3, V3};
use sitl::mav::{Link, Personality};
use sitl::plant::PlantParams;
use sitl::rotors::{ROTORS, RotorParams};
use sitl::scenario::Scenario;
use sitl::servos::{ARM_IDS, arm_bus};
use sitl::vehicle::{Vehicle, VehicleConfig};

use super::metrics::RotorDrag;
use super::recorder::Truth;
use super::servo_bus::TimedBus;
use crate::airframe::geometry;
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
        let plant = plant_params(&truth_config(config, scenario)?)?;
        let mut vehicle_config = VehicleConfig::new(plant, scenario);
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

/// The true vehicle's rotor constants (`truth` from [`truth_config`], not the daemon's belief).
pub fn rotor_drag(truth: &Config) -> RotorDrag {
    let v = &truth.vehicle;
    RotorDrag {
        thrust_coeff: v.rotor_thrust_coeff,
        torque_per_thrust_m: v.rotor_drag_coeff_m,
        count: crate::airframe::Airframe::from_config(v).map_or(ROTORS, |a| a.rotor_count()),
    }
}

/// The simulated vehicle's configuration: `config` with the keys of the scenario's
/// `[vehicle]` and `[arm]` tables put in their place, checked as a configuration file is
/// (an unknown key or a value out of range names the key).
pub fn truth_config(config: &Config, scenario: &Scenario) -> anyhow::Result<Config> {
    if scenario.vehicle.is_none() && scenario.arm.is_none() {
        return Ok(config.clone());
    }
    let mut doc = toml::Table::try_from(config).context("the configuration as TOML")?;
    for (name, keys) in [("vehicle", &scenario.vehicle), ("arm", &scenario.arm)] {
        let Some(keys) = keys else { continue };
        let table = doc
            .get_mut(name)
            .and_then(toml::Value::as_table_mut)
            .with_context(|| format!("the configuration has no [{name}] table"))?;
        table.extend(keys.iter().map(|(k, v)| (k.clone(), v.clone())));
    }
    let text = toml::to_string(&doc).context("the simulated vehicle as TOML")?;
    let origin = format!(
        "scenario `{}` ([vehicle] and [arm] over the configuration's)",
        scenario.name
    );
    Ok(Config::from_toml_str(&text, &origin)?)
}

/// The simulated vehicle a configuration describes: body, rotors (where
/// [`geometry::rotors`] puts them, as for the daemon's model) and arm. The SITL has six rotor
/// slots (`sitl::rotors`), so a layout of more rotors is refused here, naming the key.
pub fn plant_params(config: &Config) -> anyhow::Result<PlantParams> {
    let v = &config.vehicle;
    let a = &config.arm;
    let v3 = |p: [f64; 3]| V3::new(p[0], p[1], p[2]);
    let layout = geometry::rotors(
        v.airframe,
        v.motor_numbering,
        v.rotor_arm_m,
        &v.rotors,
        v.rotor_drag_coeff_m,
    )
    .map_err(|e| anyhow::anyhow!("key `vehicle.airframe`: {e}"))?;
    anyhow::ensure!(
        layout.len() <= ROTORS,
        "key `vehicle.airframe`: the SITL flies up to {ROTORS} rotors, this vehicle has {}",
        layout.len()
    );
    let slot = |i: usize| layout.get(i);
    let positions =
        std::array::from_fn(|i| slot(i).map_or(V3::zeros(), |r| V3::new(r.x_m, r.y_m, 0.0)));
    let spin = std::array::from_fn(|i| slot(i).map_or(0.0, |r| r.spin.sign()));
    Ok(PlantParams {
        body_mass: v.mass_kg,
        body_inertia: M3::from_diagonal(&v3(v.inertia_kg_m2)),
        arm: ArmTruth {
            mount: v3(a.mount_m),
            dh: a.dh.map(|r| DhRow {
                alpha: r.alpha_rad,
                a: r.a_m,
                d: r.d_m,
                theta_offset: r.theta_offset_rad,
            }),
            links: a.links.map(|l| LinkInertia {
                mass: l.mass_kg,
                com: v3(l.com_m),
                inertia: M3::from_fn(|r, c| l.inertia_kg_m2[r][c]),
            }),
            payload_point: v3(a.payload_point_m),
        },
        rotors: RotorParams {
            positions,
            spin,
            count: layout.len(),
            k_f: v.rotor_thrust_coeff,
            k_m: v.rotor_drag_coeff_m,
            tau_s: v.motor_lag_s,
            max_speed: v.motor_speed_max_rad_s,
        },
        gravity: v.gravity_m_s2,
    })
}

/// How the daemon's side waits for the servos: the configured baud and read timeout.
pub fn servo_timing(config: &Config) -> Timing {
    Timing {
        margin_s: config.servos.read_timeout_ms as f64 * 1e-3,
        ..Timing::new(config.servos.baud)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_configuration_is_the_default_plant() {
        let plant = plant_params(&Config::default()).unwrap();
        let paper = PlantParams::default();
        // The same vehicle, the rotor positions to rounding (angles against √3/2).
        for (a, b) in plant.rotors.positions.iter().zip(&paper.rotors.positions) {
            assert!((a - b).norm() < 1e-15, "{a} {b}");
        }
        assert_eq!(plant.rotors.spin, paper.rotors.spin);
        let exact = PlantParams {
            rotors: RotorParams {
                positions: paper.rotors.positions,
                ..plant.rotors.clone()
            },
            ..plant
        };
        assert_eq!(exact, paper);
    }

    fn with_tables(vehicle: &str, arm: &str) -> Scenario {
        let text = format!(
            "name = \"err\"\nduration_s = 1.0\nload_kg = 0.0\n[vehicle]\n{vehicle}\n[arm]\n{arm}\n"
        );
        Scenario::from_toml(&text).unwrap()
    }

    #[test]
    fn a_scenario_s_tables_replace_the_configuration_s_keys() {
        let config = Config::default();
        let s = with_tables(
            "rotor_thrust_coeff = 9.0e-6\nmass_kg = 2.9",
            "mount_m = [0.01, 0.0, 0.05]",
        );
        let truth = truth_config(&config, &s).unwrap();
        assert_eq!(truth.vehicle.rotor_thrust_coeff, 9.0e-6);
        assert_eq!(truth.vehicle.mass_kg, 2.9);
        assert_eq!(truth.arm.mount_m, [0.01, 0.0, 0.05]);
        // Everything else is the configuration's.
        assert_eq!(truth.vehicle.inertia_kg_m2, config.vehicle.inertia_kg_m2);
        assert_eq!(truth.arm.links, config.arm.links);
        let plant = plant_params(&truth).unwrap();
        assert_eq!(plant.rotors.k_f, 9.0e-6);
        assert_eq!(plant.body_mass, 2.9);
        assert_eq!(rotor_drag(&truth).thrust_coeff, 9.0e-6);
        // Without tables the truth is the configuration.
        let plain = Scenario::builtin("sim2").unwrap();
        assert_eq!(truth_config(&config, &plain).unwrap(), config);
    }

    #[test]
    fn the_simulated_vehicle_is_the_scenario_s_and_the_daemon_keeps_its_own() {
        let config = Config::default();
        let hover = |s: &Scenario| {
            let v = SimVehicle::new(
                s,
                &config,
                Personality::new(sitl::mav::AutopilotKind::Px4, sitl::rotors::ROTORS),
            )
            .unwrap();
            v.inner.rotor_speeds().iter().sum::<f64>() / 6.0
        };
        let exact = Scenario {
            duration_s: 1.0,
            ..Scenario::builtin("sim2").unwrap()
        };
        let k: f64 = 1.1;
        let stronger = Scenario {
            vehicle: with_tables(&format!("rotor_thrust_coeff = {}", 8.54858e-6 * k), "").vehicle,
            ..exact.clone()
        };
        // The same weight on stronger rotors: hover speed down by √1.1.
        let ratio = hover(&stronger) / hover(&exact);
        assert!((ratio - k.powf(-0.5)).abs() < 1e-3, "{ratio}");
        let setup = super::super::runner::Setup::with_config(&stronger, &config).unwrap();
        assert_eq!(setup.config.vehicle, config.vehicle);
        assert_eq!(setup.truth.vehicle.rotor_thrust_coeff, 8.54858e-6 * k);
    }

    fn rotors_of(layout: geometry::Layout) -> usize {
        geometry::rotors(layout, geometry::MotorNumbering::Px4, 0.25, &[], 0.016)
            .unwrap()
            .len()
    }

    #[test]
    fn the_simulated_rotors_are_the_configured_layout() {
        let mut config = Config::default();
        for layout in [
            geometry::Layout::QuadX,
            geometry::Layout::QuadPlus,
            geometry::Layout::HexPlus,
            geometry::Layout::Y6,
        ] {
            config.vehicle.airframe = layout;
            // Four rotors need propellers stronger than the hexarotor's six.
            config.vehicle.rotor_thrust_coeff = 8.54858e-6 * 6.0 / rotors_of(layout) as f64;
            let plant = plant_params(&config).unwrap();
            let rotors = geometry::rotors(
                layout,
                config.vehicle.motor_numbering,
                config.vehicle.rotor_arm_m,
                &[],
                config.vehicle.rotor_drag_coeff_m,
            )
            .unwrap();
            for (p, r) in plant.rotors.positions.iter().zip(&rotors) {
                assert_eq!((p.x, p.y), (r.x_m, r.y_m));
            }
            assert_eq!(plant.rotors.count, rotors.len());
            // It trims in hover with every rotor inside its speed range.
            let s = Scenario {
                duration_s: 1.0,
                ..Scenario::builtin("sim1").unwrap()
            };
            let v = SimVehicle::new(
                &s,
                &config,
                Personality::new(sitl::mav::AutopilotKind::Px4, sitl::rotors::ROTORS),
            )
            .unwrap();
            let speeds = v.inner.rotor_speeds();
            let (used, empty) = speeds.split_at(rotors.len());
            assert!(
                used.iter().all(|w| *w > 300.0 && *w < 1100.0),
                "{layout:?} {speeds:?}"
            );
            assert!(empty.iter().all(|w| *w == 0.0), "{layout:?} {speeds:?}");
        }
        config.vehicle.airframe = geometry::Layout::OctoX;
        let e = plant_params(&config).unwrap_err().to_string();
        assert!(
            e.contains("vehicle.airframe") && e.contains("this vehicle has 8"),
            "{e}"
        );
    }

    #[test]
    fn bad_tables_name_the_key() {
        let config = Config::default();
        let err = |v: &str, a: &str| {
            format!(
                "{:#}",
                truth_config(&config, &with_tables(v, a)).unwrap_err()
            )
        };
        let e = err("rotor_thrust_cof = 1.0", "");
        assert!(
            e.contains("rotor_thrust_cof") && e.contains("scenario `err`"),
            "{e}"
        );
        let e = err("mass_kg = -1.0", "");
        assert!(e.contains("vehicle.mass_kg"), "{e}");
        let e = err("", "payload_kg = \"heavy\"");
        assert!(e.contains("payload_kg"), "{e}");
    }
}
