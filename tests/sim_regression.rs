//! The paper's claims on the built-in SITL as regression checks, in two layers:
//! - the issue-6 targets (`aadc::sim::targets`: ratios AADC / no-swing), the product's promise;
//! - every figure of merit pinned near its measured value ([`PINS`]), so that a change that
//!   makes a figure clearly worse (or clearly better, which the README's table must then show)
//!   fails. `aadc sim` is deterministic on one machine; the tolerances only cover floating-point
//!   differences between machines (libm, x86 against aarch64) and small numerical changes.
//!
//! A run takes seconds in a release build and minutes in a debug one:
//! `cargo test --release --test sim_regression`. After a deliberate change of the controller,
//! re-pin: `cargo test --release --test sim_regression -- --nocapture` prints each case's
//! figures as `PINS` rows (`measured` is the value of this build); paste them over the old ones
//! and update the README's table.

use std::path::Path;

use aadc::sim::Mode;
use aadc::sim::metrics::{Comparison, Metrics};
use aadc::sim::progress::ProgressBoard;
use aadc::sim::runner::{OperatorView, Setup, run_all};
use aadc::sim::targets;
use sitl::scenario::Scenario;

/// One pinned figure: `case`'s `mode` run's `metrics.json` field must lie within
/// `measured · (1 ± tol_rel)`.
struct Pin {
    case: &'static str,
    mode: Mode,
    field: &'static str,
    measured: f64,
    tol_rel: f64,
}

const fn pin(
    case: &'static str,
    mode: Mode,
    field: &'static str,
    measured: f64,
    tol_rel: f64,
) -> Pin {
    Pin {
        case,
        mode,
        field,
        measured,
        tol_rel,
    }
}

use Mode::{Aadc as A, NoSwing as N};

/// Tolerances: the arm held (`no-swing`) is a smooth linear-ish loop with no solver in it: 5 %.
/// The swinging runs go through the SQP solver's active set, where a last-digit difference can
/// pick another iterate: 15 % on their offsets and torques, still far inside a 2× regression.
/// Rotor energy is dominated by hover thrust: 0.1 % (the swing's whole saving is 0.2 %).
const NO_SWING_TOL: f64 = 0.05;
const SWING_TOL: f64 = 0.15;
const ENERGY_TOL: f64 = 0.001;

/// Measured on a 2-vCPU Xeon KVM (x86_64), release build, with the command in the module doc.
#[rustfmt::skip]
const PINS: &[Pin] = &[
    pin("sim1", N, "max_horizontal_offset_m", 3.031408e-2, NO_SWING_TOL),
    pin("sim1", N, "rms_horizontal_offset_m", 9.691804e-3, NO_SWING_TOL),
    pin("sim1", N, "max_tilt_deg", 7.458650e-1, NO_SWING_TOL),
    pin("sim1", N, "mean_abs_control_torque_nm", 3.605608e-1, NO_SWING_TOL),
    pin("sim1", N, "rotor_energy_j", 9.218002e3, ENERGY_TOL),
    pin("sim1", A, "max_horizontal_offset_m", 9.695249e-4, SWING_TOL),
    pin("sim1", A, "rms_horizontal_offset_m", 2.736684e-4, SWING_TOL),
    pin("sim1", A, "max_tilt_deg", 2.835796e-1, SWING_TOL),
    pin("sim1", A, "mean_abs_control_torque_nm", 3.348920e-2, SWING_TOL),
    pin("sim1", A, "rotor_energy_j", 9.205644e3, ENERGY_TOL),
    pin("sim1_release_early_light", N, "max_horizontal_offset_m", 3.031408e-2, NO_SWING_TOL),
    pin("sim1_release_early_light", N, "rms_horizontal_offset_m", 9.691804e-3, NO_SWING_TOL),
    pin("sim1_release_early_light", N, "max_tilt_deg", 7.458650e-1, NO_SWING_TOL),
    pin("sim1_release_early_light", N, "mean_abs_control_torque_nm", 3.605608e-1, NO_SWING_TOL),
    pin("sim1_release_early_light", N, "rotor_energy_j", 9.218002e3, ENERGY_TOL),
    pin("sim1_release_early_light", A, "max_horizontal_offset_m", 1.358087e-3, SWING_TOL),
    pin("sim1_release_early_light", A, "rms_horizontal_offset_m", 3.473043e-4, SWING_TOL),
    pin("sim1_release_early_light", A, "max_tilt_deg", 6.350894e-1, SWING_TOL),
    pin("sim1_release_early_light", A, "mean_abs_control_torque_nm", 4.056913e-2, SWING_TOL),
    pin("sim1_release_early_light", A, "rotor_energy_j", 9.205823e3, ENERGY_TOL),
    pin("sim1_release_late_heavy", N, "max_horizontal_offset_m", 3.031408e-2, NO_SWING_TOL),
    pin("sim1_release_late_heavy", N, "rms_horizontal_offset_m", 9.691804e-3, NO_SWING_TOL),
    pin("sim1_release_late_heavy", N, "max_tilt_deg", 7.458650e-1, NO_SWING_TOL),
    pin("sim1_release_late_heavy", N, "mean_abs_control_torque_nm", 3.605608e-1, NO_SWING_TOL),
    pin("sim1_release_late_heavy", N, "rotor_energy_j", 9.218002e3, ENERGY_TOL),
    pin("sim1_release_late_heavy", A, "max_horizontal_offset_m", 1.578883e-3, SWING_TOL),
    pin("sim1_release_late_heavy", A, "rms_horizontal_offset_m", 3.337179e-4, SWING_TOL),
    pin("sim1_release_late_heavy", A, "max_tilt_deg", 3.396359e-1, SWING_TOL),
    pin("sim1_release_late_heavy", A, "mean_abs_control_torque_nm", 3.192672e-2, SWING_TOL),
    pin("sim1_release_late_heavy", A, "rotor_energy_j", 9.205566e3, ENERGY_TOL),
    pin("sim2", N, "max_horizontal_offset_m", 6.321310e-2, NO_SWING_TOL),
    pin("sim2", N, "rms_horizontal_offset_m", 3.551136e-2, NO_SWING_TOL),
    pin("sim2", N, "max_tilt_deg", 2.458942e-1, NO_SWING_TOL),
    pin("sim2", N, "mean_abs_control_torque_nm", 5.530385e-1, NO_SWING_TOL),
    pin("sim2", N, "rotor_energy_j", 1.500919e4, ENERGY_TOL),
    pin("sim2", A, "max_horizontal_offset_m", 1.278755e-2, SWING_TOL),
    pin("sim2", A, "rms_horizontal_offset_m", 6.150924e-3, SWING_TOL),
    pin("sim2", A, "max_tilt_deg", 2.405494e-1, SWING_TOL),
    pin("sim2", A, "mean_abs_control_torque_nm", 7.734667e-2, SWING_TOL),
    pin("sim2", A, "rotor_energy_j", 1.497341e4, ENERGY_TOL),
    pin("sim2_highres_imu", N, "max_horizontal_offset_m", 6.321310e-2, NO_SWING_TOL),
    pin("sim2_highres_imu", N, "rms_horizontal_offset_m", 3.551136e-2, NO_SWING_TOL),
    pin("sim2_highres_imu", N, "max_tilt_deg", 2.458942e-1, NO_SWING_TOL),
    pin("sim2_highres_imu", N, "mean_abs_control_torque_nm", 5.530385e-1, NO_SWING_TOL),
    pin("sim2_highres_imu", N, "rotor_energy_j", 1.500919e4, ENERGY_TOL),
    pin("sim2_highres_imu", A, "max_horizontal_offset_m", 1.289257e-2, SWING_TOL),
    pin("sim2_highres_imu", A, "rms_horizontal_offset_m", 6.187491e-3, SWING_TOL),
    pin("sim2_highres_imu", A, "max_tilt_deg", 2.386858e-1, SWING_TOL),
    pin("sim2_highres_imu", A, "mean_abs_control_torque_nm", 7.773796e-2, SWING_TOL),
    pin("sim2_highres_imu", A, "rotor_energy_j", 1.497346e4, ENERGY_TOL),
];

/// The figures of merit `Pin::field` may name.
const PINNED_FIELDS: [&str; 5] = [
    "max_horizontal_offset_m",
    "rms_horizontal_offset_m",
    "max_tilt_deg",
    "mean_abs_control_torque_nm",
    "rotor_energy_j",
];

/// Both runs of a case, no-swing first.
type Runs = [(Mode, Metrics); 2];

/// Flies `case` (a built-in scenario with a configuration and an operator) both ways.
fn fly(case: &str, scenario: &str, config: Option<&Path>, operator: OperatorView) -> Runs {
    let scenario = Scenario::builtin(scenario).unwrap();
    let setup = Setup::new(&scenario, config)
        .unwrap()
        .with_operator(operator);
    let runs = run_all(&setup, &[Mode::NoSwing, Mode::Aadc], &ProgressBoard::new()).unwrap();
    let m: Vec<(Mode, Metrics)> = runs
        .iter()
        .map(|r| {
            let m = Metrics::from_trace(
                &scenario.name,
                r.mode,
                scenario.duration_s,
                &r.rows,
                &r.solve_times,
                setup.rotor_drag(),
            )
            .unwrap();
            (r.mode, m)
        })
        .collect();
    // The rows to paste when re-pinning.
    for (mode, metrics) in &m {
        let short = if *mode == Mode::NoSwing { "N" } else { "A" };
        for field in PINNED_FIELDS {
            let v = metrics.figure(field).unwrap();
            let tol_name = match (*mode, field) {
                (_, "rotor_energy_j") => "ENERGY_TOL",
                (Mode::NoSwing, _) => "NO_SWING_TOL",
                _ => "SWING_TOL",
            };
            println!("    pin({case:?}, {short}, {field:?}, {v:.6e}, {tol_name}),");
        }
    }
    [m[0].clone(), m[1].clone()]
}

/// Every pin of `case` holds, and `case` has a pin for every figure of both runs.
fn assert_pinned(case: &str, runs: &Runs) {
    let mut problems = Vec::new();
    for (mode, metrics) in runs {
        let mode = *mode;
        for field in PINNED_FIELDS {
            let got = metrics.figure(field).unwrap();
            let pins: Vec<&Pin> = PINS
                .iter()
                .filter(|p| p.case == case && p.mode == mode && p.field == field)
                .collect();
            let [p] = pins[..] else {
                problems.push(format!(
                    "{case} {} {field}: {} pins, want 1",
                    metrics.mode,
                    pins.len()
                ));
                continue;
            };
            let band = p.measured.abs() * p.tol_rel;
            // NaN fails too.
            let within = (got - p.measured).abs() <= band;
            if !within {
                problems.push(format!(
                    "{case} {} {field} = {got:.6e}, pinned {:.6e} ± {:.1} %",
                    metrics.mode,
                    p.measured,
                    100.0 * p.tol_rel
                ));
            }
        }
    }
    assert!(
        problems.is_empty(),
        "{}\n(a deliberate change? re-pin as the module doc says)",
        problems.join("\n")
    );
}

fn assert_targets(runs: &Runs) {
    let c = Comparison::new(&runs[0].1, &runs[1].1);
    let judged = targets::judge(&c);
    assert!(!judged.is_empty());
    let missed: Vec<String> = judged
        .iter()
        .filter(|j| !j.2)
        .map(|(t, r, _)| format!("{} = {r:?} (target {})", t.field, t.describe()))
        .collect();
    assert!(missed.is_empty(), "{}: {}", c.scenario, missed.join("; "));
}

#[test]
fn every_pin_names_a_case_field_and_a_tight_tolerance() {
    let cases = [
        "sim1",
        "sim2",
        "sim2_highres_imu",
        "sim1_release_late_heavy",
        "sim1_release_early_light",
    ];
    for p in PINS {
        assert!(cases.contains(&p.case), "{}", p.case);
        assert!(PINNED_FIELDS.contains(&p.field), "{}", p.field);
        assert!(p.measured.is_finite() && p.measured > 0.0);
        // Tight enough that a figure twice as bad fails.
        assert!(p.tol_rel > 0.0 && p.tol_rel < 0.5);
    }
    assert_eq!(PINS.len(), cases.len() * 2 * PINNED_FIELDS.len());
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "minutes in a debug build: cargo test --release --test sim_regression"
)]
fn sim1_payload_release() {
    let runs = fly("sim1", "sim1", None, OperatorView::default());
    assert_targets(&runs);
    assert_pinned("sim1", &runs);
}

#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "minutes in a debug build: cargo test --release --test sim_regression"
)]
fn sim2_lumped_disturbance() {
    let runs = fly("sim2", "sim2", None, OperatorView::default());
    assert_targets(&runs);
    assert_pinned("sim2", &runs);
}

/// The raw gyro (HIGHRES_IMU) as the observer's rate source meets the same targets.
#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "minutes in a debug build: cargo test --release --test sim_regression"
)]
fn sim2_with_highres_imu_rates() {
    let dir = std::env::temp_dir().join(format!("aadc-regression-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("imu.toml");
    std::fs::write(&config, "[mavlink]\nrate_source = \"highres_imu\"\n").unwrap();
    let runs = fly(
        "sim2_highres_imu",
        "sim2",
        Some(&config),
        OperatorView::default(),
    );
    std::fs::remove_dir_all(&dir).unwrap();
    assert_targets(&runs);
    assert_pinned("sim2_highres_imu", &runs);
}

/// The operator's view of sim1's release: the command 0.1 s after the ball has gone (the
/// operator saw it fall), and a payload configured 10 % heavier than it is. The observer has
/// to carry both errors as lumped disturbance.
#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "minutes in a debug build: cargo test --release --test sim_regression"
)]
fn sim1_release_commanded_late_with_a_heavy_payload_guess() {
    let operator = OperatorView {
        release_command_delay_s: 0.1,
        payload_kg: Some(0.44),
        ..OperatorView::default()
    };
    let runs = fly("sim1_release_late_heavy", "sim1", None, operator);
    assert_targets(&runs);
    assert_pinned("sim1_release_late_heavy", &runs);
}

/// The command 0.2 s before the ball leaves (the gripper takes that long to open), and a
/// payload configured 12.5 % lighter than it is.
#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "minutes in a debug build: cargo test --release --test sim_regression"
)]
fn sim1_release_commanded_early_with_a_light_payload_guess() {
    let operator = OperatorView {
        release_command_delay_s: -0.2,
        payload_kg: Some(0.35),
        ..OperatorView::default()
    };
    let runs = fly("sim1_release_early_light", "sim1", None, operator);
    assert_targets(&runs);
    assert_pinned("sim1_release_early_light", &runs);
}
