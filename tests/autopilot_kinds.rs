//! The daemon against both of the SITL's autopilot personalities, in process (the same vehicle
//! and daemon `aadc sim` flies): each sends its own messages in its own units, with motors on
//! other output channels and another thrust curve than the paper vehicle's, and the daemon,
//! configured as that autopilot is, must rebuild the propellers' torque well enough that its
//! disturbance estimate follows the scenario's true disturbance. The same flight read with the
//! wrong channel map must not. A wrong thrust curve is a gain error on the torque differences
//! (measured: about 10 % for ArduPilot's default curve read as the paper vehicle's), so its
//! estimate is measurably worse, not useless; the hover thrust the doctor checks shows it
//! better.

use aadc::config::{Config, ThrustModelKind, TorqueSource};
use aadc::sim::Mode;
use aadc::sim::progress::ProgressBoard;
use aadc::sim::runner::{Setup, run_all};
use sitl::mav::{AutopilotKind, Personality};
use sitl::scenario::Scenario;

/// sim2's shape, short enough for a debug build: a pitch sine and a roll step.
fn scenario() -> Scenario {
    Scenario::from_toml(
        r#"
name = "kinds"
duration_s = 5.0
settle_s = 2.0
load_kg = 0.4
[[disturbance]]
axis = "pitch"
kind = "sine"
amplitude_nm = 1.2
period_s = 8.0
start_s = 0.5
end_s = 5.0
[[disturbance]]
axis = "roll"
kind = "step"
amplitude_nm = -0.6
start_s = 1.5
end_s = 5.0
"#,
    )
    .unwrap()
}

/// RMS error of the lumped estimate (roll, pitch) against the true disturbance over the
/// disturbed part, and the disturbance's own RMS.
fn tracking(autopilot: Personality, config: Config) -> (f64, f64) {
    let scenario = scenario();
    let setup = Setup::with_config(&scenario, &config)
        .unwrap()
        .with_autopilot(autopilot);
    let runs = run_all(&setup, &[Mode::NoSwing], &ProgressBoard::new()).unwrap();
    let (mut err, mut dist, mut n) = (0.0, 0.0, 0);
    // After the observer's settling on each change (8 rad/s bandwidth: ~0.5 s).
    for r in runs[0].rows.iter().filter(|r| r.t_s >= 2.2) {
        for k in 0..2 {
            err += (r.lumped_estimate_nm[k] - r.disturbance_nm[k]).powi(2);
            dist += r.disturbance_nm[k].powi(2);
        }
        n += 1;
    }
    assert!(n > 100, "{n} rows");
    ((err / n as f64).sqrt(), (dist / n as f64).sqrt())
}

/// The paper hexarotor's motors on outputs 1-6, before the settings move them.
const HEX: [usize; 6] = [0, 1, 2, 3, 4, 5];

fn px4_remapped() -> Personality {
    let settings = [
        "PWM_MAIN_FUNC1=102",
        "PWM_MAIN_FUNC2=101",
        "THR_MDL_FAC=0.5",
    ];
    let settings: Vec<String> = settings.iter().map(|s| s.to_string()).collect();
    Personality::with_settings(AutopilotKind::Px4, &HEX, &settings).unwrap()
}

/// ArduPilot's defaults with motors 1-6 on outputs 3-8.
fn ardupilot_remapped() -> Personality {
    let settings: Vec<String> = (1..=8)
        .map(|n| {
            let f = if n >= 3 { 30 + n } else { 0 };
            format!("SERVO{n}_FUNCTION={f}")
        })
        .collect();
    Personality::with_settings(AutopilotKind::ArduPilot, &HEX, &settings).unwrap()
}

fn config(source: TorqueSource, model: ThrustModelKind, channels: &[u8]) -> Config {
    let mut c = Config::default();
    c.mavlink.torque_source = source;
    c.vehicle.thrust_model = model;
    c.vehicle.thr_mdl_fac = 0.5;
    c.vehicle.output_channels = channels.to_vec();
    c.validate("test").unwrap();
    c
}

/// The estimate lags the disturbance by the observer's bandwidth; a torque rebuilt from the
/// wrong curve or the wrong motors is off by the hover thrust's torque share, many times more.
const GOOD: f64 = 0.25;

#[test]
fn px4_actuator_output_status_in_us_with_its_curve_and_channel_map() {
    let (err, dist) = tracking(
        px4_remapped(),
        config(
            TorqueSource::ActuatorOutputStatus,
            ThrustModelKind::Px4,
            &[2, 1, 3, 4, 5, 6],
        ),
    );
    println!("px4 ACTUATOR_OUTPUT_STATUS: τ̂ error RMS {err:.3} of {dist:.3} N·m");
    assert!(err < GOOD * dist, "{err} {dist}");
    let (wrong_map, _) = tracking(
        px4_remapped(),
        config(
            TorqueSource::ActuatorOutputStatus,
            ThrustModelKind::Px4,
            &[1, 2, 3, 4, 5, 6],
        ),
    );
    println!("  read with the motors swapped: {wrong_map:.3}");
    assert!(wrong_map > 2.0 * GOOD * dist, "{wrong_map}");
}

#[test]
fn ardupilot_servo_output_raw_with_its_curve_and_channel_map() {
    let channels = [3, 4, 5, 6, 7, 8];
    let (err, dist) = tracking(
        ardupilot_remapped(),
        config(
            TorqueSource::ServoOutputRaw,
            ThrustModelKind::Ardupilot,
            &channels,
        ),
    );
    println!("ardupilot SERVO_OUTPUT_RAW: τ̂ error RMS {err:.3} of {dist:.3} N·m");
    assert!(err < GOOD * dist, "{err} {dist}");
    let (wrong_curve, _) = tracking(
        ardupilot_remapped(),
        config(
            TorqueSource::ServoOutputRaw,
            ThrustModelKind::SpeedLinear,
            &channels,
        ),
    );
    println!("  read with the paper vehicle's curve: {wrong_curve:.3}");
    assert!(wrong_curve > 1.1 * err, "{wrong_curve} {err}");
}

#[test]
fn ardupilot_esc_telemetry_by_output_channel() {
    let (err, dist) = tracking(
        ardupilot_remapped(),
        config(
            TorqueSource::EscTelemetry,
            ThrustModelKind::Ardupilot,
            &[3, 4, 5, 6, 7, 8],
        ),
    );
    println!("ardupilot ESC_TELEMETRY: τ̂ error RMS {err:.3} of {dist:.3} N·m");
    assert!(err < GOOD * dist, "{err} {dist}");
}
