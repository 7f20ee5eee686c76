//! The example configurations in deploy/ load as `aadc run --config` loads them, and give the
//! daemon valid settings.

use std::path::{Path, PathBuf};

use aadc::config::{Config, ThrustModelKind, TorqueSource};
use aadc::core::CoreSettings;

fn deploy_tomls() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    files
}

#[test]
fn every_deploy_configuration_loads_and_gives_daemon_settings() {
    let files = deploy_tomls();
    assert!(files.len() >= 2, "{files:?}");
    for file in &files {
        let config = Config::load(file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
        CoreSettings::from_config(&config).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
        assert_eq!(config.servos.path, "/dev/u2d2", "{}", file.display());
        assert_eq!(config.daemon.log_dir, "/var/log/aadc", "{}", file.display());
        assert!(
            !config.daemon.enable_at_start,
            "{}: the arm must not swing before someone enables it",
            file.display()
        );
        assert!(
            config.mavlink.url.starts_with("serial:") && config.mavlink.url.ends_with(":921600")
        );
    }
}

#[test]
fn each_autopilot_gets_the_torque_source_it_can_send() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy");
    let px4 = Config::load(&dir.join("px4.toml")).unwrap();
    assert_eq!(
        px4.mavlink.torque_source,
        TorqueSource::ActuatorOutputStatus
    );
    // ArduPilot has no ACTUATOR_OUTPUT_STATUS or ESC_STATUS stream.
    let ardupilot = Config::load(&dir.join("ardupilot.toml")).unwrap();
    assert_eq!(
        ardupilot.mavlink.torque_source,
        TorqueSource::ServoOutputRaw
    );
    // Each reads the pulses through its autopilot's own thrust curve at that autopilot's
    // defaults (PX4 THR_MDL_FAC 0; ArduPilot MOT_SPIN_MIN/MAX 0.15/0.95, MOT_THST_EXPO 0.65).
    assert_eq!(px4.vehicle.thrust_model, ThrustModelKind::Px4);
    assert_eq!(px4.vehicle.thr_mdl_fac, 0.0);
    assert_eq!(ardupilot.vehicle.thrust_model, ThrustModelKind::Ardupilot);
    assert_eq!(
        (
            ardupilot.vehicle.spin_min,
            ardupilot.vehicle.spin_max,
            ardupilot.vehicle.thrust_expo
        ),
        (0.15, 0.95, 0.65)
    );
}
