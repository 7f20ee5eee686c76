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
use autopilot_params::{ardupilot as ap, px4};
use dynamixel::mock::MockBus;
use dynamixel::transaction::Timing;
use sitl::arm::{ArmTruth, DhRow, LinkInertia, M3, V3};
use sitl::autopilot::Controller;
use sitl::mav::{AutopilotKind, Link, Personality};
use sitl::plant::PlantParams;
use sitl::rotors::{MAX_ROTORS, RotorParams};
use sitl::scenario::Scenario;
use sitl::servos::arm_bus_at;
use sitl::vehicle::{Vehicle, VehicleConfig};

use super::metrics::RotorDrag;
use super::recorder::Truth;
use super::servo_bus::TimedBus;
use crate::airframe::geometry;
use crate::config::{Config, ThrustModelKind};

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
        let bus = arm_bus_at(config.servos.home_pose_rad);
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
            motors: flight.plant().params().rotors.used(),
        }
    }
}

/// The true vehicle's rotor constants (`truth` from [`truth_config`], not the daemon's belief).
pub fn rotor_drag(truth: &Config) -> RotorDrag {
    let v = &truth.vehicle;
    RotorDrag {
        thrust_coeff: v.rotor_thrust_coeff,
        torque_per_thrust_m: v.rotor_drag_coeff_m,
    }
}

// Every layout the configuration accepts fits the SITL's rotor slots.
const _: () = assert!(geometry::MAX_ROTORS <= MAX_ROTORS);

/// The rotors a configuration describes, where [`geometry::vehicle_rotors`] puts them (as
/// for the daemon's model).
fn layout(config: &Config) -> anyhow::Result<Vec<crate::airframe::Rotor>> {
    geometry::vehicle_rotors(&config.vehicle)
        .map_err(|e| anyhow::anyhow!("key `vehicle.airframe`: {e}"))
}

/// The autopilot a simulated vehicle of `truth` plays: `kind`, with motor i on the output
/// channel `vehicle.output_channels` gives it (output i when empty), so its motor messages
/// list exactly the outputs the airframe uses; its thrust-curve parameters those the
/// configuration names when `vehicle.thrust_model` is this autopilot's (PX4: each motor's
/// output's PWM_MAIN_MINn/MAXn and THR_MDL_FAC, `speed_linear` being THR_MDL_FAC = 1;
/// ArduPilot: MOT_PWM_MIN/MAX, MOT_SPIN_MIN/MAX, MOT_THST_EXPO), else its own defaults; the
/// parameters of the cascade `controller` at their defaults; then `settings` (`NAME=VALUE`, as
/// `aadc-sitl --param`) over them.
pub fn autopilot(
    truth: &Config,
    kind: AutopilotKind,
    controller: Controller,
    settings: &[String],
) -> anyhow::Result<Personality> {
    let motors = layout(truth)?.len();
    let channels = crate::thrust_model::output_channels(&truth.vehicle.output_channels, motors)
        .iter()
        .map(|&c| {
            usize::from(c)
                .checked_sub(1)
                .with_context(|| format!("key `vehicle.output_channels`: channel {c}"))
        })
        .collect::<anyhow::Result<Vec<usize>>>()?;
    let v = &truth.vehicle;
    let curve: Vec<(String, f64)> = match (kind, v.thrust_model) {
        (AutopilotKind::Px4, ThrustModelKind::Px4 | ThrustModelKind::SpeedLinear) => {
            let fac = match v.thrust_model {
                ThrustModelKind::Px4 => v.thr_mdl_fac,
                _ => px4::SPEED_LINEAR_THR_MDL_FAC,
            };
            channels
                .iter()
                .enumerate()
                .flat_map(|(motor, ch)| {
                    [
                        (px4::output_min(ch + 1), v.pwm_min_us.motor(motor)),
                        (px4::output_max(ch + 1), v.pwm_max_us.motor(motor)),
                    ]
                })
                .chain([(px4::THR_MDL_FAC.name.to_string(), fac)])
                .collect()
        }
        (AutopilotKind::ArduPilot, ThrustModelKind::Ardupilot) => [
            (ap::MOT_PWM_MIN, v.pwm_min_us.motor(0)),
            (ap::MOT_PWM_MAX, v.pwm_max_us.motor(0)),
            (ap::MOT_SPIN_MIN, v.spin_min),
            (ap::MOT_SPIN_MAX, v.spin_max),
            (ap::MOT_THST_EXPO, v.thrust_expo),
        ]
        .map(|(p, value)| (p.name.to_string(), value))
        .to_vec(),
        _ => vec![],
    };
    let mut p = Personality::for_outputs(kind, &channels)
        .map_err(|e| anyhow::anyhow!("the simulated autopilot: {e}"))?;
    for (name, value) in curve {
        p.set(&name, value)
            .map_err(|e| anyhow::anyhow!("the simulated autopilot: {e}"))?;
    }
    p.serve_cascade(controller);
    p.apply(settings)
        .map_err(|e| anyhow::anyhow!("the simulated autopilot: {e}"))?;
    Ok(p)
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

/// The simulated vehicle a configuration describes: body, rotors ([`layout`]) and arm.
pub fn plant_params(config: &Config) -> anyhow::Result<PlantParams> {
    let v = &config.vehicle;
    let a = &config.arm;
    let v3 = |p: [f64; 3]| V3::new(p[0], p[1], p[2]);
    let layout = layout(config)?;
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
        margin_s: config.servos.read_timeout_s(),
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
            let v = SimVehicle::new(s, &config, Personality::new(AutopilotKind::Px4, 6)).unwrap();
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
            geometry::Layout::OctoX,
            geometry::Layout::OctoPlus,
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
            let autopilot = autopilot(&config, AutopilotKind::Px4, Controller::Paper, &[]).unwrap();
            assert_eq!(autopilot.motors(), rotors.len());
            let v = SimVehicle::new(&s, &config, autopilot).unwrap();
            let speeds = v.inner.rotor_speeds();
            let (used, empty) = speeds.split_at(rotors.len());
            assert!(
                used.iter().all(|w| *w > 300.0 && *w < 1100.0),
                "{layout:?} {speeds:?}"
            );
            assert!(empty.iter().all(|w| *w == 0.0), "{layout:?} {speeds:?}");
            // An autopilot of another motor count is refused at boot, naming both.
            let e = SimVehicle::new(&s, &config, Personality::new(AutopilotKind::Px4, 5))
                .err()
                .unwrap()
                .to_string();
            assert!(
                e.contains("drives 5 motors")
                    && e.contains(&format!("has {} rotors", rotors.len())),
                "{e}"
            );
        }
    }

    #[test]
    fn the_autopilot_drives_the_configured_output_channels() {
        let mut config = Config::default();
        config.vehicle.airframe = geometry::Layout::QuadX;
        config.vehicle.output_channels = vec![5, 6, 7, 8];
        let px4 = autopilot(&config, AutopilotKind::Px4, Controller::Paper, &[]).unwrap();
        assert_eq!(px4.motor_channels().unwrap(), [4, 5, 6, 7]);
        assert_eq!(px4.param("PWM_MAIN_FUNC5"), Some(101.0));
        assert_eq!(px4.param("PWM_MAIN_FUNC1"), Some(0.0));
        // Settings go over the configured map, and a broken result is refused.
        let swapped = [
            "PWM_MAIN_FUNC5=102".to_string(),
            "PWM_MAIN_FUNC6=101".to_string(),
        ];
        let p = autopilot(&config, AutopilotKind::Px4, Controller::Paper, &swapped).unwrap();
        assert_eq!(p.motor_channels().unwrap(), [5, 4, 6, 7]);
        let e = autopilot(
            &config,
            AutopilotKind::Px4,
            Controller::Paper,
            &swapped[..1],
        )
        .unwrap_err();
        assert!(
            format!("{e:#}").contains("no output has motor 1's function"),
            "{e:#}"
        );
        // Outputs past PX4's eight PWM_MAIN: ArduPilot has them, PX4 does not.
        config.vehicle.output_channels = vec![1, 2, 3, 12];
        let ap = autopilot(&config, AutopilotKind::ArduPilot, Controller::Paper, &[]).unwrap();
        assert_eq!(ap.param("SERVO12_FUNCTION"), Some(36.0));
        let e = autopilot(&config, AutopilotKind::Px4, Controller::Paper, &[]).unwrap_err();
        assert!(format!("{e:#}").contains("output 12"), "{e:#}");
    }

    #[test]
    fn the_autopilot_has_the_configured_curve_and_each_motor_s_pulse_range() {
        let mut config = Config::default();
        config.vehicle.airframe = geometry::Layout::QuadX;
        config.vehicle.output_channels = vec![3, 4, 1, 2];
        config.vehicle.thrust_model = ThrustModelKind::Px4;
        config.vehicle.thr_mdl_fac = 0.3;
        config.vehicle.pwm_min_us =
            crate::config::PulseUs::PerMotor(vec![1100.0, 1075.0, 1000.0, 1125.0]);
        config.validate("test").unwrap();
        let px4 = autopilot(&config, AutopilotKind::Px4, Controller::Paper, &[]).unwrap();
        // Motor 1 is on output 3, motor 3 on output 1.
        assert_eq!(px4.param("PWM_MAIN_MIN3"), Some(1100.0));
        assert_eq!(px4.param("PWM_MAIN_MIN4"), Some(1075.0));
        assert_eq!(px4.param("PWM_MAIN_MIN1"), Some(1000.0));
        assert_eq!(px4.param("PWM_MAIN_MIN2"), Some(1125.0));
        assert_eq!(px4.param("PWM_MAIN_MAX2"), Some(2000.0));
        assert_eq!(px4.param("THR_MDL_FAC"), Some(0.3));
        // The default vehicle's PX4 is the paper convention: THR_MDL_FAC = 1, 1000-2000 µs.
        let paper = autopilot(
            &Config::default(),
            AutopilotKind::Px4,
            Controller::Paper,
            &[],
        )
        .unwrap();
        assert_eq!(paper, Personality::new(AutopilotKind::Px4, 6));
        // ArduPilot takes the configured curve only when the configuration says ArduPilot's.
        let mut c = Config::default();
        let defaults = autopilot(&c, AutopilotKind::ArduPilot, Controller::Paper, &[]).unwrap();
        assert_eq!(defaults, Personality::new(AutopilotKind::ArduPilot, 6));
        c.vehicle.thrust_model = ThrustModelKind::Ardupilot;
        c.vehicle.thrust_expo = 0.3;
        c.vehicle.pwm_min_us = 1100.0.into();
        let ap = autopilot(&c, AutopilotKind::ArduPilot, Controller::Paper, &[]).unwrap();
        assert_eq!(ap.param("MOT_THST_EXPO"), Some(0.3));
        assert_eq!(ap.param("MOT_PWM_MIN"), Some(1100.0));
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
