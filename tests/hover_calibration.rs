//! The hover calibration against a simulated vehicle whose true constants differ from the
//! daemon's configuration: the SITL flies the paper's vehicle, the daemon is configured with a
//! rotor constant 10 % off and arm link masses 20 % off (what is known of a vehicle without
//! a thrust stand and a scale). In the pre-roll the operator hovers with the swing off, applies what the daemon
//! offers (AADC_KF_SCALE, AADC_TAU_OFS_R/_P) and enables the swing; sim2's max-offset ratio
//! must then come within 0.05 of the exact model's. The offered scale is checked against the
//! physics: the true thrust per model thrust times the configured weight over the true one.
//! Seconds in a release build: `cargo test --release --test hover_calibration`.

use aadc::config::Config;
use aadc::core::calibration::HoverEstimate;
use aadc::sim::Mode;
use aadc::sim::metrics::Metrics;
use aadc::sim::progress::ProgressBoard;
use aadc::sim::runner::{OperatorView, Setup, run_all};
use sitl::scenario::Scenario;

/// sim2 flown by the paper's vehicle (the scenario's `[vehicle]`/`[arm]`, the simulated
/// truth) with the daemon configured by `config`: the max-offset ratio AADC / no swing, and
/// the calibration the AADC run applied.
fn fly(config: &Config, hover_calibration: bool) -> (f64, Option<HoverEstimate>) {
    let mut scenario = Scenario::builtin("sim2").unwrap();
    let truth = Config::default();
    scenario.vehicle = Some(toml::Table::try_from(&truth.vehicle).unwrap());
    scenario.arm = Some(toml::Table::try_from(&truth.arm).unwrap());
    let setup = Setup::with_config(&scenario, config)
        .unwrap()
        .with_operator(OperatorView {
            hover_calibration,
            ..OperatorView::default()
        });
    let runs = run_all(&setup, &[Mode::NoSwing, Mode::Aadc], &ProgressBoard::new()).unwrap();
    let offset = |i: usize| {
        Metrics::from_trace(
            &scenario.name,
            runs[i].mode,
            scenario.duration_s,
            &runs[i].rows,
            &runs[i].solve_times,
            setup.rotor_drag(),
        )
        .unwrap()
        .max_horizontal_offset_m
    };
    (
        offset(1) / offset(0),
        runs[1].hover_calibration.map(|(_, e)| e),
    )
}

/// The default configuration with the rotor constant and every arm link's mass scaled.
fn wrong_by(kf_factor: f64, link_mass_factor: f64) -> Config {
    let mut c = Config::default();
    c.vehicle.rotor_thrust_coeff *= kf_factor;
    for link in &mut c.arm.links {
        link.mass_kg *= link_mass_factor;
    }
    c
}

/// The weight the configuration gives while holding sim2's ball, N.
fn weight_n(c: &Config) -> f64 {
    let links: f64 = c.arm.links.iter().map(|l| l.mass_kg).sum();
    (c.vehicle.mass_kg + links + 0.4) * c.vehicle.gravity_m_s2
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "minutes in a debug build: cargo test --release --test hover_calibration"
)]
fn after_the_hover_calibration_sim2_flies_as_with_the_exact_model() {
    let exact = Config::default();
    let (exact_ratio, _) = fly(&exact, false);
    let (exact_calibrated, e) = fly(&exact, true);
    let e = e.expect("a calibration in the pre-roll");
    assert!((e.kf_scale - 1.0).abs() < 0.005, "exact model: {e:?}");
    assert!(e.tau_offset_nm.iter().all(|t| t.abs() < 0.005), "{e:?}");
    assert!((exact_calibrated - exact_ratio).abs() < 0.01);
    for (kf, mass) in [(0.9, 1.2), (1.1, 0.8), (1.1, 1.2), (0.9, 0.8)] {
        let config = wrong_by(kf, mass);
        let (uncalibrated, _) = fly(&config, false);
        let (calibrated, e) = fly(&config, true);
        let e = e.expect("a calibration in the pre-roll");
        // Thrust = true k_f Ω² = true weight; the model makes kf·k_f Ω², the configured
        // weight is weight_n(config): the scale that makes them agree.
        let expected = weight_n(&config) / weight_n(&exact) / kf;
        println!(
            "k_f ×{kf}, link masses ×{mass}: ratio {uncalibrated:.3} uncalibrated, \
             {calibrated:.3} calibrated (exact model {exact_ratio:.3}); {e:?}, expected scale {expected:.4}"
        );
        assert!(
            (e.kf_scale - expected).abs() < 0.01 * expected,
            "scale {} against {expected}",
            e.kf_scale
        );
        // The links' mass error at the home pose is a pitch torque; its sign follows it.
        assert!(
            e.tau_offset_nm[1].abs() > 0.005
                && e.tau_offset_nm[1].signum() == (mass - 1.0_f64).signum()
        );
        assert!(
            (calibrated - exact_ratio).abs() <= 0.05,
            "k_f ×{kf}, masses ×{mass}: calibrated ratio {calibrated:.3}, exact model {exact_ratio:.3}"
        );
    }
}
