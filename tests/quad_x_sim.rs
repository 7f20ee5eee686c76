//! The example quad-X (deploy/quad-x.toml) as `aadc sim --config` flies it: the configuration
//! loads, the vehicle can lift the arm and the ball with margin, and a short flight with a
//! pitch disturbance runs end to end (SITL quadrotor, daemon with the quad's propeller model),
//! the swing taking torque off the rotors.

use std::path::Path;

use aadc::airframe::Airframe;
use aadc::config::Config;
use aadc::sim::Mode;
use aadc::sim::metrics::Metrics;
use aadc::sim::progress::ProgressBoard;
use aadc::sim::runner::{Setup, run_all};
use sitl::scenario::Scenario;

fn quad() -> Config {
    Config::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/quad-x.toml")).unwrap()
}

#[test]
fn the_example_quad_lifts_the_arm_and_the_ball_with_margin() {
    let c = quad();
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

#[test]
fn the_example_quad_flies_a_disturbance_end_to_end() {
    let scenario = Scenario::from_toml(
        r#"
name = "quad-short"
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
    let setup = Setup::with_config(&scenario, &quad()).unwrap();
    assert_eq!(setup.rotor_drag().count, 4);
    let runs = run_all(&setup, &[Mode::NoSwing, Mode::Aadc], &ProgressBoard::new()).unwrap();
    let m: Vec<Metrics> = runs
        .iter()
        .map(|r| {
            Metrics::from_trace(
                "quad-short",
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
    // The quad hovers on its four rotors: mean speed near the hover speed of 3.40 kg on four
    // rotors of 1.6e-5 N/(rad/s)² (722 rad/s), well under full speed.
    for r in [no_swing, aadc] {
        assert!(
            (650.0..800.0).contains(&r.mean_motor_speed_rad_s),
            "{}",
            r.mean_motor_speed_rad_s
        );
        assert!(
            r.max_motor_speed_rad_s < 1000.0,
            "{}",
            r.max_motor_speed_rad_s
        );
        assert!(r.max_tilt_deg < 5.0, "{}", r.max_tilt_deg);
    }
    // The disturbance moves the vehicle without the swing; the swing solved during the
    // flight and took control torque off the rotors.
    assert!(no_swing.max_horizontal_offset_m > 1e-3);
    assert!(runs[1].solve_times.iter().any(|(t, _)| *t >= 0.0));
    assert!(
        aadc.mean_abs_control_torque_nm < no_swing.mean_abs_control_torque_nm,
        "{} vs {}",
        aadc.mean_abs_control_torque_nm,
        no_swing.mean_abs_control_torque_nm
    );
}
