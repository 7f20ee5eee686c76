//! The integrator load `aadc doctor` judges PX4's and ArduPilot's integrator limits against,
//! checked against the SITL's own hover: for the paper vehicle and the example vehicles of
//! deploy/, the SITL's PX4 and ArduPilot cascades are trimmed (their rate integrators solved
//! for a still hover) with the arm at the daemon's home pose and the configured payload, and
//! the roll and pitch integrators they settle on must be the doctor's load. The two sides
//! share only the configuration: the doctor takes the arm model's torque and the mixers'
//! normalisation, the SITL its multibody arm and its own allocation.

use std::path::Path;

use aadc::cli::doctor::integrator_load;
use aadc::config::Config;
use aadc::sim::vehicle::plant_params;
use sitl::arm::JointState;
use sitl::autopilot::Controller;
use sitl::flight::{Flight, FlightConfig};
use sitl::scenario::Scenario;

/// The roll and pitch rate integrators of `controller`'s trimmed hover for `config`.
fn trimmed_integrators(config: &Config, controller: Controller) -> [f64; 2] {
    let mut scenario = Scenario::builtin("sim1").unwrap();
    scenario.disturbances.clear();
    scenario.load_kg = config.arm.payload_kg;
    scenario.controller = controller;
    let plant = plant_params(config).unwrap();
    let flight_config = FlightConfig::new(plant, &scenario);
    let joints = JointState {
        q: config.servos.home_pose_rad,
        ..JointState::default()
    };
    let flight = Flight::new(flight_config, scenario, joints).unwrap();
    let i = flight.autopilot().integral();
    [i.x.abs(), i.y.abs()]
}

fn check(name: &str, config: &Config) {
    let load = integrator_load(config).unwrap();
    for (controller, doctor) in [
        (Controller::Px4, load.px4),
        (Controller::ArduPilot, load.ardupilot),
    ] {
        let sitl = trimmed_integrators(config, controller);
        for axis in 0..2 {
            let (d, s) = (doctor[axis], sitl[axis]);
            assert!(
                (d - s).abs() <= 1e-3 * s + 1e-6,
                "{name}, {controller:?}, axis {axis}: doctor {d:.4}, SITL trim {s:.4}"
            );
        }
    }
}

#[test]
fn the_doctors_load_is_what_the_sitls_integrators_hold() {
    let paper = Config::default();
    check("paper", &paper);
    // The load is real: the paper arm with its ball at home leans on pitch.
    let load = integrator_load(&paper).unwrap();
    assert!(load.px4[1] > 0.05 && load.ardupilot[1] > 0.05, "{load:?}");

    let mut heavy = Config::default();
    heavy.arm.payload_kg = 0.8;
    check("paper, 0.8 kg", &heavy);

    let deploy = Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy");
    let mut examples = 0;
    for entry in std::fs::read_dir(&deploy).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let config = Config::load(&path).unwrap();
            check(&path.display().to_string(), &config);
            examples += 1;
        }
    }
    assert!(examples >= 3, "the example vehicles of deploy/: {examples}");
}
