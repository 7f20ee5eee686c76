use super::*;
use nalgebra::{DMatrix, DVector};

const L: f64 = 0.275;
const KF: f64 = 8.54858e-6;
const KM: f64 = 0.016;

/// The allocation rows written out by hand from PX4's hex_x.toml (reference/vehicle.md),
/// in units of rotor thrust: rows roll, pitch, yaw, thrust.
fn hand_allocation() -> DMatrix<f64> {
    let c = 3f64.sqrt() / 2.0;
    DMatrix::from_row_slice(
        4,
        6,
        &[
            -L,
            L,
            0.5 * L,
            -0.5 * L,
            -0.5 * L,
            0.5 * L, //
            0.0,
            0.0,
            c * L,
            -c * L,
            c * L,
            -c * L, //
            -KM,
            KM,
            -KM,
            KM,
            KM,
            -KM, //
            1.0,
            1.0,
            1.0,
            1.0,
            1.0,
            1.0,
        ],
    )
}

#[test]
fn each_rotor_alone_makes_its_hand_computed_allocation_column() {
    let af = Airframe::paper_hexarotor();
    let b = hand_allocation();
    for i in 0..6 {
        let mut omega = [0.0; 6];
        omega[i] = 700.0;
        let f = KF * 700.0 * 700.0;
        let w = af.wrench_from_speeds(&omega).unwrap();
        for axis in 0..3 {
            assert!(
                (w.torque[axis] - b[(axis, i)] * f).abs() < 1e-12,
                "rotor {i} axis {axis}"
            );
        }
        assert!((w.thrust - f).abs() < 1e-12);
    }
}

/// An independent forward path: wanted (torque, thrust) → rotor thrusts by the pseudo-inverse
/// of the hand-written allocation → speeds → the airframe's wrench.
#[test]
fn round_trip_through_the_hand_allocation() {
    let af = Airframe::paper_hexarotor();
    let b = hand_allocation();
    let pinv = b.clone().pseudo_inverse(1e-12).unwrap();
    for wanted in [
        [0.0, 0.0, 0.0, 31.0],
        [0.3, -0.5, 0.02, 30.0],
        [-0.8, 0.4, -0.05, 35.0],
    ] {
        let thrusts = &pinv * DVector::from_row_slice(&wanted);
        let omega: Vec<f64> = thrusts.iter().map(|f| (f / KF).sqrt()).collect();
        assert!(omega.iter().all(|w| w.is_finite() && *w < 1100.0));
        let check = |w: PropellerWrench, tol_torque: f64, what: &str| {
            for axis in 0..3 {
                assert!(
                    (w.torque[axis] - wanted[axis]).abs() < tol_torque,
                    "{what} {wanted:?}: torque {:?}",
                    w.torque
                );
            }
            assert!(
                (w.thrust - wanted[3]).abs() < 200.0 * tol_torque,
                "{what}: thrust {}",
                w.thrust
            );
        };
        check(af.wrench_from_speeds(&omega).unwrap(), 1e-9, "speeds");
    }
}

#[test]
fn hover_thrust_matches_the_rotor_model() {
    // All rotors at 757 rad/s: 6 * k_f * 757² ≈ 29.4 N, no torque by symmetry.
    let w = Airframe::paper_hexarotor()
        .wrench_from_speeds(&[757.0; 6])
        .unwrap();
    assert!((w.thrust - 6.0 * KF * 757.0 * 757.0).abs() < 1e-9);
    assert!(w.torque.norm() < 1e-12);
}

#[test]
fn bad_reports_are_typed_errors() {
    let af = Airframe::paper_hexarotor();
    assert_eq!(
        af.wrench_from_speeds(&[500.0; 4]),
        Err(AirframeError::WrongCount { got: 4, want: 6 })
    );
    assert!(matches!(
        af.wrench_from_speeds(&[500.0, 500.0, f64::NAN, 500.0, 500.0, 500.0]),
        Err(AirframeError::BadOutput { index: 2, .. })
    ));
    assert!(matches!(
        af.wrench_from_speeds(&[500.0, -1.0, 500.0, 500.0, 500.0, 500.0]),
        Err(AirframeError::BadOutput { index: 1, .. })
    ));
    assert!(matches!(
        Airframe::hex_x(0.275, -1.0, 0.016, 1100.0),
        Err(AirframeError::BadParameter { field: "k_f", .. })
    ));
}
