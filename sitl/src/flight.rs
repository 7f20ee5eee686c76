//! Plant + autopilot + scenario on a virtual clock: the flying part of the
//! vehicle, without the buses. Time advances only through `step`.

use nalgebra::{Matrix4, UnitQuaternion, Vector4};

use crate::arm::{JointState, V3};
use crate::autopilot::{Autopilot, AutopilotParams, Controller, Measurement, Output, Setpoint};
use crate::plant::{BodyState, ExternalLoad, Plant, PlantParams};
use crate::scenario::Scenario;
use crate::sensors::Gyro;
use crate::truth::TruthRow;

#[derive(Debug, Clone, PartialEq)]
pub struct FlightConfig {
    pub plant: PlantParams,
    pub autopilot: AutopilotParams,
    /// Plant integration rate, Hz (≥ 1000 recommended).
    pub plant_rate_hz: f64,
    pub gyro_noise: bool,
    pub seed: u64,
    pub setpoint: Setpoint,
}

impl FlightConfig {
    /// The paper vehicle (the plant's defaults) flying `scenario`.
    pub fn for_scenario(scenario: &Scenario) -> FlightConfig {
        FlightConfig::new(PlantParams::default(), scenario)
    }

    /// `plant` flying `scenario`, with the scenario's controller. The autopilot knows its own
    /// vehicle: its mass is the plant's at the start, payload included (after a drop its
    /// integrators re-trim), its inertia and rotors the plant's.
    pub fn new(plant: PlantParams, scenario: &Scenario) -> FlightConfig {
        let autopilot = AutopilotParams {
            mass: plant.body_mass + plant.arm.mass() + scenario.load_kg,
            inertia: plant.body_inertia,
            gravity: plant.gravity,
            rotors: plant.rotors.clone(),
            ..AutopilotParams::default()
        }
        .with_controller(scenario.controller);
        FlightConfig {
            plant,
            autopilot,
            plant_rate_hz: 1000.0,
            gyro_noise: true,
            seed: 1,
            setpoint: Setpoint::default(),
        }
    }
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum FlightError {
    #[error("{field} must be a positive finite rate, got {value}")]
    BadRate { field: &'static str, value: f64 },
    #[error(
        "no trimmed hover for this pose and payload (residual {residual:e}): the rotors cannot hold it"
    )]
    NoTrim { residual: f64 },
    #[error("autopilot parameters: {0}")]
    Personality(String),
}

#[derive(Debug, Clone)]
pub struct Flight {
    plant: Plant,
    autopilot: Autopilot,
    scenario: Scenario,
    gyro: Gyro,
    dt: f64,
    control_period: f64,
    steps: u64,
    next_control_s: f64,
    last_gyro: V3,
}

impl Flight {
    /// Starts in trimmed hover at the setpoint for the joints and payload given.
    pub fn new(
        config: FlightConfig,
        scenario: Scenario,
        joints: JointState,
    ) -> Result<Flight, FlightError> {
        for (field, value) in [
            ("plant_rate_hz", config.plant_rate_hz),
            ("autopilot.rate_hz", config.autopilot.rate_hz),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(FlightError::BadRate { field, value });
            }
        }
        let still = JointState {
            q: joints.q,
            ..JointState::default()
        };
        let plant = Plant::new(config.plant, still, scenario.load_kg);
        let gyro = Gyro::new(config.gyro_noise, config.autopilot.rate_hz, config.seed);
        let control_period = 1.0 / config.autopilot.rate_hz;
        let autopilot = Autopilot::new(config.autopilot, config.setpoint);
        let mut flight = Flight {
            plant,
            autopilot,
            scenario,
            gyro,
            dt: 1.0 / config.plant_rate_hz,
            control_period,
            steps: 0,
            next_control_s: 0.0,
            last_gyro: V3::zeros(),
        };
        flight.trim()?;
        Ok(flight)
    }

    /// Finds the hover equilibrium: the controller's four trim unknowns (its integrators,
    /// and for the paper the yaw) for which its rotor commands hold the still vehicle
    /// exactly (Newton).
    fn trim(&mut self) -> Result<(), FlightError> {
        let sp = *self.autopilot.setpoint();
        let autopilot = &self.autopilot;
        let hold = |x: &Vector4<f64>| -> (BodyState, Measurement) {
            let yaw = sp.yaw + autopilot.trim_yaw(x);
            let attitude = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw);
            let body = BodyState {
                position: sp.position,
                attitude: attitude.into_inner(),
                ..BodyState::default()
            };
            (body, Measurement::still(sp.position, attitude))
        };
        let residual = |plant: &mut Plant, x: &Vector4<f64>| -> Vector4<f64> {
            let (body, m) = hold(x);
            let out = autopilot.steady_output(&m, x);
            plant.set_body(body);
            plant.set_rotor_speeds(out.rotor_cmd);
            let (lin, ang) = plant.current_accelerations();
            Vector4::new(lin.z, ang.x, ang.y, ang.z)
        };
        let mut plant = self.plant.clone();
        let mut x = Vector4::zeros();
        let mut r = residual(&mut plant, &x);
        for _ in 0..30 {
            if r.norm() < 1e-12 {
                break;
            }
            let mut jac = Matrix4::zeros();
            for k in 0..4 {
                let mut xk = x;
                xk[k] += 1e-6;
                jac.set_column(k, &((residual(&mut plant, &xk) - r) / 1e-6));
            }
            let Some(dx) = jac.lu().solve(&-r) else { break };
            x += dx;
            r = residual(&mut plant, &x);
        }
        let (body, m) = hold(&x);
        let out = self.autopilot.steady_output(&m, &x);
        let converged = r.norm() < 1e-9;
        if !converged || out.saturated {
            return Err(FlightError::NoTrim { residual: r.norm() });
        }
        self.plant.set_body(body);
        self.plant.set_rotor_speeds(out.rotor_cmd);
        self.autopilot.set_trim(-self.control_period, &m, &x);
        Ok(())
    }

    /// One plant step; the joints end it at `joints_end` (the servos' state).
    pub fn step(&mut self, joints_end: &JointState) {
        let t = self.time();
        if t + 1e-9 >= self.next_control_s {
            self.control(t);
            self.next_control_s += self.control_period;
        }
        self.release_if_due();
        let ts = self.scenario_time();
        let mid_s = ts + 0.5 * self.dt;
        let load = ExternalLoad {
            torque_body_nm: self.scenario.disturbance(mid_s),
            force_world_n: self.scenario.force(mid_s),
            force_at_body_m: self.scenario.force_at_m.into(),
        };
        let cmd = self.autopilot.output().rotor_cmd;
        self.plant.step(self.dt, &cmd, joints_end, load);
        self.steps += 1;
        self.release_if_due();
    }

    /// The gripper opens at the scenario's drop time: from that instant on
    /// the plant flies without the payload.
    fn release_if_due(&mut self) {
        if self.plant.load_kg() > 0.0 && !self.scenario.load_held(self.scenario_time()) {
            self.plant.release_load();
        }
    }

    fn control(&mut self, t: f64) {
        let body = self.plant.body();
        self.last_gyro = self.gyro.sample(&body.rate);
        let attitude = UnitQuaternion::new_normalize(body.attitude);
        // The paper's controller does not read the acceleration: skip the extra evaluation.
        let accel = if self.autopilot.controller() == Controller::Paper {
            V3::zeros()
        } else {
            attitude * self.plant.current_accelerations().0
        };
        let m = Measurement {
            position: body.position,
            velocity: body.velocity,
            attitude,
            gyro: self.last_gyro,
            accel,
        };
        self.autopilot.update(t, &m);
    }

    /// Seconds since the start of the pre-roll.
    pub fn time(&self) -> f64 {
        self.steps as f64 * self.dt
    }
    /// Scenario time: negative during the pre-roll.
    pub fn scenario_time(&self) -> f64 {
        self.time() - self.scenario.settle_s
    }
    pub fn dt(&self) -> f64 {
        self.dt
    }
    pub fn plant(&self) -> &Plant {
        &self.plant
    }
    pub fn autopilot(&self) -> &Autopilot {
        &self.autopilot
    }
    pub fn autopilot_output(&self) -> &Output {
        self.autopilot.output()
    }
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }
    /// The last gyro reading the autopilot used (noisy), rad/s.
    pub fn gyro(&self) -> V3 {
        self.last_gyro
    }

    pub fn truth(&self) -> TruthRow {
        let b = self.plant.body();
        let (roll, pitch, yaw) = self.plant.euler();
        let ts = self.scenario_time();
        TruthRow {
            t_s: ts,
            position: b.position.into(),
            euler: [roll, pitch, yaw],
            rate: b.rate.into(),
            motors: *self.plant.rotor_speeds(),
            joints: self.plant.joints().q,
            disturbance: self.scenario.disturbance(ts).into(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fly(flight: &mut Flight, seconds: f64, mut each: impl FnMut(&Flight)) {
        let joints = *flight.plant().joints();
        let n = (seconds / flight.dt()).round() as usize;
        for _ in 0..n {
            flight.step(&joints);
            each(flight);
        }
    }

    fn horizontal(f: &Flight) -> f64 {
        f.plant().body().position.xy().norm()
    }

    /// The closed loop's figures without swing (seed 1), pinned near their measured values so
    /// that a change of the plant or the autopilot that moves them shows: `(figure, measured,
    /// relative tolerance)`. Measured on x86_64 with `cargo test -p sitl --lib flight --
    /// --nocapture` (each test prints its figures); the 2 % covers floating-point differences
    /// between machines. A deliberate change re-pins them from that output.
    const BASELINES: [(&str, f64, f64); 6] = [
        ("sim2 max offset m", 0.0633, 0.02),
        ("sim2 rms offset m", 0.0356, 0.02),
        ("sim2 max tilt deg", 0.246, 0.02),
        ("sim1 max offset m", 0.0688, 0.02),
        ("sim1 max climb m", 0.0351, 0.02),
        ("sim1 max pitch deg", 1.76, 0.02),
    ];

    fn assert_baseline(figure: &str, got: f64) {
        let (_, measured, tol) = BASELINES
            .iter()
            .find(|b| b.0 == figure)
            .unwrap_or_else(|| panic!("no baseline named {figure}"));
        assert!(
            (got - measured).abs() <= tol * measured,
            "{figure} = {got:.5}, pinned {measured} ± {:.0} % (re-pin if deliberate)",
            100.0 * tol
        );
    }

    /// Hovers `controller` for 30 s without disturbance, the gyro's noise drawn from `seed`;
    /// the farthest it got, m.
    fn hover_wander(controller: Controller, gyro_noise: bool, seed: u64) -> f64 {
        let scenario = Scenario {
            disturbances: vec![],
            controller,
            ..Scenario::builtin("sim2").unwrap()
        };
        let mut config = FlightConfig::for_scenario(&scenario);
        assert_eq!(config.autopilot.rate_hz, controller.rate_hz());
        config.gyro_noise = gyro_noise;
        config.seed = seed;
        let mut flight = Flight::new(config, scenario, JointState::default()).unwrap();
        // The arm's static torque (1.54 N·m with the ball) is trimmed: by tilting R_d
        // (paper), by the rate integrators (PX4, ArduPilot).
        assert!(flight.autopilot().integral().norm() > 1e-3, "{controller}");
        let mut worst = 0.0f64;
        fly(&mut flight, 30.0, |f| {
            worst = worst.max(f.plant().body().position.norm())
        });
        if gyro_noise {
            assert!(flight.gyro() != flight.plant().body().rate);
        }
        worst
    }

    #[test]
    fn trimmed_hover_stays_within_a_millimetre() {
        // The trim is exact for every cascade: without noise nothing moves.
        for controller in Controller::ALL {
            let still = hover_wander(controller, false, 1);
            assert!(
                still < 1e-6,
                "{controller}: noiseless hover wandered {still} m"
            );
        }
        // With the gyro's noise (on by default), on four noise draws: the paper's stiff
        // position loop wanders 0.17-0.26 mm, ArduPilot's 0.60-0.87 mm, PX4's 0.52-0.81 mm
        // (its D term on the derivative of the filtered rate, as PX4 computes it).
        for controller in Controller::ALL {
            for seed in 1..=4 {
                let worst = hover_wander(controller, true, seed);
                eprintln!("{controller} seed {seed}: hover wandered {worst:.6} m with gyro noise");
                assert!(
                    worst < 1e-3,
                    "{controller} seed {seed}: hover wandered {worst} m"
                );
            }
        }
    }

    /// A steady wind: a force north at the body's origin (the bare vehicle's centre of mass).
    /// Once the loop has settled the vehicle is at rest, so the rotors' thrust must balance
    /// gravity and the force: its
    /// horizontal part is the force reversed, whatever the cascade (Newton, not the
    /// controller's tuning), and with the arm's mass hanging below that centre the force also
    /// turns the vehicle, which the autopilot must answer with the rotors' torque.
    #[test]
    fn in_a_steady_wind_the_thrust_leans_against_the_force() {
        let force_n = 2.0;
        let wind = Scenario::from_toml(&format!(
            "name = \"wind\"\nduration_s = 40.0\nload_kg = 0.4\n[[disturbance]]\naxis = \"north\"\n\
             kind = \"step\"\namplitude_n = {force_n}\nstart_s = 0.0\nend_s = 40.0\n"
        ))
        .unwrap();
        for controller in Controller::ALL {
            let scenario = Scenario {
                controller,
                ..wind.clone()
            };
            let mut config = FlightConfig::for_scenario(&scenario);
            config.gyro_noise = false;
            let mut flight = Flight::new(config, scenario, JointState::default()).unwrap();
            let calm = flight.plant().rotor_wrench().1;
            let settle = flight.scenario().settle_s + 40.0;
            fly(&mut flight, settle, |_| {});
            let plant = flight.plant();
            let body = plant.body();
            let rot = UnitQuaternion::new_normalize(body.attitude);
            let (thrust_b, torque_b) = plant.rotor_wrench();
            let thrust_w = rot * thrust_b;
            assert!(
                body.velocity.norm() < 1e-3,
                "{controller}: {}",
                body.velocity
            );
            assert!(
                (thrust_w.x + force_n).abs() < 0.01 * force_n && thrust_w.y.abs() < 0.01 * force_n,
                "{controller}: horizontal thrust {thrust_w} against {force_n} N north"
            );
            // Nose up (positive pitch) to lean the thrust south.
            let (_, pitch, _) = plant.euler();
            let expected = (force_n / thrust_w.z.abs()).atan();
            assert!(
                (pitch - expected).abs() < 0.02 * expected,
                "{controller}: pitch {pitch} rad, expected {expected}"
            );
            assert!(
                (torque_b - calm).norm() > 0.05,
                "{controller}: the rotors' torque did not change ({calm} -> {torque_b})"
            );
        }
    }

    /// The personalities' sim2 and sim1 figures without swing, for the README (`--nocapture`).
    #[test]
    fn personalities_recover_from_sim1_and_sim2() {
        for controller in [Controller::Px4, Controller::ArduPilot] {
            let scenario = Scenario {
                controller,
                ..Scenario::builtin("sim2").unwrap()
            };
            let config = FlightConfig::for_scenario(&scenario);
            let mut flight = Flight::new(config, scenario, JointState::default()).unwrap();
            let (mut max_off, mut max_tilt) = (0.0f64, 0.0f64);
            let start_integral = flight.autopilot().integral();
            let mut max_integral = V3::zeros();
            fly(&mut flight, 50.0, |f| {
                if f.scenario_time() >= 0.0 {
                    let (r, p, _) = f.plant().euler();
                    max_off = max_off.max(horizontal(f));
                    max_tilt = max_tilt.max((r.cos() * p.cos()).acos());
                    max_integral = max_integral.sup(&f.autopilot().integral().abs());
                }
            });
            eprintln!(
                "{controller} sim2 no swing: max offset {max_off:.4} m, max tilt {:.2} deg, final {:.4} m, rate integral at trim {start_integral:?}, largest {max_integral:?}",
                max_tilt.to_degrees(),
                horizontal(&flight)
            );
            assert!(max_off > 1e-3 && max_off < 0.5, "{controller}: {max_off}");
            assert!(horizontal(&flight) < 0.5 * max_off);
            let scenario = Scenario {
                controller,
                ..Scenario::builtin("sim1").unwrap()
            };
            let config = FlightConfig::for_scenario(&scenario);
            let mut flight = Flight::new(config, scenario, JointState::default()).unwrap();
            let mut max_off = 0.0f64;
            fly(&mut flight, 40.0, |f| {
                if f.scenario_time() >= 10.0 {
                    max_off = max_off.max(horizontal(f));
                }
            });
            eprintln!(
                "{controller} sim1 no swing: max offset {max_off:.4} m, final {:.4} m",
                horizontal(&flight)
            );
            assert!(max_off < 0.5, "{controller}: {max_off}");
            assert!(horizontal(&flight) < 0.5 * max_off.max(1e-3));
        }
    }

    #[test]
    fn sim2_disturbance_pushes_the_vehicle_off_and_it_recovers() {
        let scenario = Scenario::builtin("sim2").unwrap();
        let config = FlightConfig::for_scenario(&scenario);
        let mut flight = Flight::new(config, scenario, JointState::default()).unwrap();
        let (mut max_off, mut max_tilt, mut sum_sq, mut n) = (0.0f64, 0.0f64, 0.0, 0usize);
        let mut worst_pre = 0.0f64;
        fly(&mut flight, 50.0, |f| {
            let off = horizontal(f);
            if f.scenario_time() < 0.0 {
                worst_pre = worst_pre.max(off);
                return;
            }
            let (r, p, _) = f.plant().euler();
            max_off = max_off.max(off);
            max_tilt = max_tilt.max((r.cos() * p.cos()).acos());
            sum_sq += off * off;
            n += 1;
        });
        let rms = (sum_sq / n as f64).sqrt();
        eprintln!(
            "sim2 no swing: max offset {max_off:.4} m, rms {rms:.4} m, max tilt {:.2} deg, final {:.4} m",
            max_tilt.to_degrees(),
            horizontal(&flight)
        );
        assert!(worst_pre < 1e-3);
        // Up to 1.2 N·m against a vehicle whose only defence is its position loop.
        assert_baseline("sim2 max offset m", max_off);
        assert_baseline("sim2 rms offset m", rms);
        assert_baseline("sim2 max tilt deg", max_tilt.to_degrees());
        assert!(horizontal(&flight) < 0.5 * max_off);
    }

    #[test]
    fn sim1_payload_drop_kicks_the_vehicle_and_it_recovers() {
        let scenario = Scenario::builtin("sim1").unwrap();
        let config = FlightConfig::for_scenario(&scenario);
        let mut flight = Flight::new(config, scenario, JointState::default()).unwrap();
        let (mut before, mut max_off, mut max_climb, mut max_pitch) =
            (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        let mut late = 0.0f64;
        fly(&mut flight, 40.0, |f| {
            let ts = f.scenario_time();
            let off = horizontal(f);
            if ts < 10.0 {
                before = before.max(f.plant().body().position.norm());
                assert!(f.plant().load_kg() == 0.4);
                return;
            }
            assert!(f.plant().load_kg() == 0.0);
            max_off = max_off.max(off);
            max_climb = max_climb.max(-f.plant().body().position.z);
            max_pitch = max_pitch.max(f.plant().euler().1.abs());
            if ts > 17.0 {
                late = late.max(off);
            }
        });
        eprintln!(
            "sim1 no swing: max offset {max_off:.4} m, max climb {max_climb:.4} m, max pitch {:.2} deg, offset over the last 3 s <= {late:.4} m",
            max_pitch.to_degrees()
        );
        assert!(before < 1e-3);
        // The ball leaves: 3.9 N of surplus thrust and +0.87 N·m of pitch torque.
        assert_baseline("sim1 max offset m", max_off);
        assert_baseline("sim1 max climb m", max_climb);
        assert_baseline("sim1 max pitch deg", max_pitch.to_degrees());
        assert!(late < 0.5 * max_off);
    }
}
