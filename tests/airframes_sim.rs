//! The example vehicles of deploy/ (quad-X, octo-X, Y6) as `aadc sim --config` flies them, and
//! the octo-X frame numbered as an octo-+: each configuration loads, the quad can lift the arm
//! and the ball with margin, and a short flight with a pitch disturbance runs end to end (the
//! SITL flying the configured rotors, the daemon with the same propeller model), hovering near
//! the speed the vehicle's weight asks for, the swing taking torque off the rotors.

use std::path::Path;

use aadc::airframe::Airframe;
use aadc::airframe::geometry::Layout;
use aadc::config::Config;
use aadc::sim::Mode;
use aadc::sim::metrics::Metrics;
use aadc::sim::progress::ProgressBoard;
use aadc::sim::runner::{Setup, run_all};
use sitl::scenario::Scenario;

fn example(file: &str) -> Config {
    Config::load(
        &Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("deploy")
            .join(file),
    )
    .unwrap()
}

#[test]
fn the_example_quad_lifts_the_arm_and_the_ball_with_margin() {
    let c = example("quad-x.toml");
    let af = Airframe::from_config(&c.vehicle).unwrap();
    assert_eq!(af.rotor_count(), 4);
    let arm_kg: f64 = c.arm.links.iter().map(|l| l.mass_kg).sum();
    let weight_n = (c.vehicle.mass_kg + arm_kg + 0.4) * c.vehicle.gravity_m_s2;
    let full = af
        .wrench_from_speeds(&[c.vehicle.motor_speed_max_rad_s; 4])
        .unwrap();
    let t_w = full.thrust / weight_n;
    assert!((2.0..3.0).contains(&t_w), "thrust-to-weight {t_w}");
    assert!(full.torque.norm() < 1e-9);
}

/// Flies a 4 s pitch sine with and without the swing on `config`'s vehicle of `rotors` rotors.
fn flies_a_disturbance_end_to_end(config: &Config, rotors: usize) {
    let scenario = Scenario::from_toml(
        r#"
name = "airframe-short"
duration_s = 4.0
settle_s = 1.0
load_kg = 0.4
[[disturbance]]
axis = "pitch"
kind = "sine"
amplitude_nm = 0.8
period_s = 8.0
start_s = 0.0
end_s = 4.0
"#,
    )
    .unwrap();
    let setup = Setup::with_config(&scenario, config).unwrap();
    let layout = config.vehicle.airframe;
    // The SITL's autopilot drives exactly the vehicle's motors.
    assert_eq!(setup.autopilot.motors(), rotors, "{layout:?}");
    assert_eq!(setup.autopilot.motor_channels().unwrap().len(), rotors);
    let runs = run_all(&setup, &[Mode::NoSwing, Mode::Aadc], &ProgressBoard::new()).unwrap();
    assert_eq!(runs[0].rows[0].motor_speeds().len(), rotors);
    let m: Vec<Metrics> = runs
        .iter()
        .map(|r| {
            Metrics::from_trace(
                "airframe-short",
                r.mode,
                4.0,
                &r.rows,
                &r.solve_times,
                setup.rotor_drag(),
            )
            .unwrap()
        })
        .collect();
    let (no_swing, aadc) = (&m[0], &m[1]);
    // The hover speed the weight asks for: Ω² = m g / (n k_f).
    let v = &config.vehicle;
    let arm_kg: f64 = config.arm.links.iter().map(|l| l.mass_kg).sum();
    let weight_n = (v.mass_kg + arm_kg + 0.4) * v.gravity_m_s2;
    let hover = (weight_n / (rotors as f64 * v.rotor_thrust_coeff)).sqrt();
    for r in [no_swing, aadc] {
        assert!(
            (r.mean_motor_speed_rad_s / hover - 1.0).abs() < 0.03,
            "{layout:?}: mean {} against hover {hover}",
            r.mean_motor_speed_rad_s
        );
        assert!(
            r.max_motor_speed_rad_s < 0.95 * v.motor_speed_max_rad_s,
            "{layout:?}: {}",
            r.max_motor_speed_rad_s
        );
        assert!(r.max_tilt_deg < 5.0, "{layout:?}: {}", r.max_tilt_deg);
    }
    // Every rotor carries its share: none idle, none saturated.
    for row in runs[0].rows.iter().filter(|r| r.t_s >= 0.0) {
        assert!(
            row.motor_speeds()
                .iter()
                .all(|w| (0.5 * hover..1.5 * hover).contains(w)),
            "{layout:?}: {:?}",
            row.motor_speeds()
        );
    }
    // The disturbance moves the vehicle without the swing; the swing solved during the
    // flight and took control torque off the rotors.
    assert!(no_swing.max_horizontal_offset_m > 1e-3, "{layout:?}");
    assert!(runs[1].solve_times.iter().any(|(t, _)| *t >= 0.0));
    assert!(
        aadc.mean_abs_control_torque_nm < no_swing.mean_abs_control_torque_nm,
        "{layout:?}: {} vs {}",
        aadc.mean_abs_control_torque_nm,
        no_swing.mean_abs_control_torque_nm
    );
}

#[test]
fn the_example_quad_flies_a_disturbance_end_to_end() {
    flies_a_disturbance_end_to_end(&example("quad-x.toml"), 4);
}

#[test]
fn the_example_octorotor_flies_a_disturbance_end_to_end_numbered_x_and_plus() {
    let mut octo = example("octo-x.toml");
    flies_a_disturbance_end_to_end(&octo, 8);
    octo.vehicle.airframe = Layout::OctoPlus;
    flies_a_disturbance_end_to_end(&octo, 8);
}

#[test]
fn the_example_y6_flies_a_disturbance_end_to_end() {
    flies_a_disturbance_end_to_end(&example("y6.toml"), 6);
}
