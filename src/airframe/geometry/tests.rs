use super::*;
use nalgebra::{DMatrix, DVector};

/// The motor diagrams as the autopilots draw them (ArduPilot's "Connect ESCs and motors"
/// pages, PX4's airframe reference): where each motor sits seen from above, nose up, and its
/// spin, motor 1 first. F/B = front/back, L/R = left/right.
fn diagram(layout: Layout, numbering: MotorNumbering) -> Vec<(&'static str, Spin)> {
    use MotorNumbering::*;
    let d: &[(&str, Spin)] = match (layout, numbering) {
        (Layout::QuadX, _) => &[("FR", CCW), ("BL", CCW), ("FL", CW), ("BR", CW)],
        (Layout::QuadPlus, _) => &[("R", CCW), ("L", CCW), ("F", CW), ("B", CW)],
        (Layout::HexX, _) => &[
            ("R", CW),
            ("L", CCW),
            ("FL", CW),
            ("BR", CCW),
            ("FR", CCW),
            ("BL", CW),
        ],
        (Layout::HexPlus, _) => &[
            ("F", CW),
            ("B", CCW),
            ("BL", CW),
            ("FR", CCW),
            ("FL", CCW),
            ("BR", CW),
        ],
        (Layout::OctoX, _) => &[
            ("FR", CW),
            ("BL", CW),
            ("FR", CCW),
            ("BR", CCW),
            ("FL", CCW),
            ("BL", CCW),
            ("FL", CW),
            ("BR", CW),
        ],
        (Layout::OctoPlus, _) => &[
            ("F", CW),
            ("B", CW),
            ("FR", CCW),
            ("BR", CCW),
            ("FL", CCW),
            ("BL", CCW),
            ("L", CW),
            ("R", CW),
        ],
        (Layout::Y6, Px4) => &[
            ("FR", CW),
            ("FR", CCW),
            ("B", CW),
            ("B", CCW),
            ("FL", CW),
            ("FL", CCW),
        ],
        (Layout::Y6, Ardupilot) => &[
            ("FR", CCW),
            ("FL", CW),
            ("FL", CCW),
            ("B", CW),
            ("FR", CW),
            ("B", CCW),
        ],
        (Layout::Custom, _) => unreachable!(),
    };
    d.to_vec()
}

const NAMED: [Layout; 7] = [
    Layout::QuadX,
    Layout::QuadPlus,
    Layout::HexX,
    Layout::HexPlus,
    Layout::OctoX,
    Layout::OctoPlus,
    Layout::Y6,
];
const BOTH: [MotorNumbering; 2] = [MotorNumbering::Px4, MotorNumbering::Ardupilot];
const K_M: f64 = 0.016;

fn place(r: &Rotor) -> String {
    let eps = 1e-9;
    let mut s = String::new();
    if r.x_m > eps {
        s.push('F');
    } else if r.x_m < -eps {
        s.push('B');
    }
    if r.y_m > eps {
        s.push('R');
    } else if r.y_m < -eps {
        s.push('L');
    }
    s
}

#[test]
fn every_named_layout_is_its_autopilot_s_diagram() {
    for layout in NAMED {
        for numbering in BOTH {
            let rotors = super::rotors(layout, numbering, 0.25, &[], K_M).unwrap();
            let got: Vec<_> = rotors.iter().map(|r| (place(r), r.spin)).collect();
            let want: Vec<_> = diagram(layout, numbering)
                .into_iter()
                .map(|(p, s)| (p.to_string(), s))
                .collect();
            assert_eq!(got, want, "{layout:?} {numbering:?}");
            for r in &rotors {
                assert!((r.x_m.hypot(r.y_m) - 0.25).abs() < 1e-12);
            }
        }
    }
}

#[test]
fn only_the_y6_is_numbered_differently() {
    for layout in NAMED {
        let px4 = super::rotors(layout, MotorNumbering::Px4, 0.3, &[], K_M).unwrap();
        let ap = super::rotors(layout, MotorNumbering::Ardupilot, 0.3, &[], K_M).unwrap();
        assert_eq!(px4 == ap, layout != Layout::Y6, "{layout:?}");
    }
}

/// The wrench per rotor thrusts, from the airframe's own torque model.
fn wrench(rotors: &[Rotor], thrusts: &[f64]) -> [f64; 4] {
    let k_f = 1e-5;
    let af = super::super::Airframe::new(rotors.to_vec(), k_f, K_M, 2000.0).unwrap();
    let speeds: Vec<f64> = thrusts.iter().map(|t| (t / k_f).sqrt()).collect();
    let w = af.wrench_from_speeds(&speeds).unwrap();
    [w.thrust, w.torque.x, w.torque.y, w.torque.z]
}

#[test]
fn equal_thrust_makes_no_torque() {
    for layout in NAMED {
        for numbering in BOTH {
            let rotors = super::rotors(layout, numbering, 0.25, &[], K_M).unwrap();
            let w = wrench(&rotors, &vec![5.0; rotors.len()]);
            assert!((w[0] - 5.0 * rotors.len() as f64).abs() < 1e-9);
            for (axis, t) in w[1..].iter().enumerate() {
                assert!(t.abs() < 1e-9, "{layout:?} {numbering:?} axis {axis}: {t}");
            }
        }
    }
}

#[test]
fn roll_pitch_and_yaw_commands_move_the_motors_the_diagrams_say() {
    for layout in NAMED {
        for numbering in BOTH {
            let rotors = super::rotors(layout, numbering, 0.25, &[], K_M).unwrap();
            let a = effectiveness(&rotors, K_M);
            // Least-norm thrusts for a command: Aᵀ (A Aᵀ)⁻¹ (A has full row rank).
            let pinv = a.transpose() * (&a * a.transpose()).try_inverse().unwrap();
            let places = diagram(layout, numbering);
            for (axis, name) in [(1, "roll"), (2, "pitch"), (3, "yaw")] {
                let mut cmd = DVector::zeros(4);
                cmd[axis] = 1.0;
                let thrusts: DVector<f64> = &pinv * cmd;
                // The thrust change makes exactly the command, nothing else.
                let made: DVector<f64> = &a * &thrusts;
                for k in 0..4 {
                    let want = if k == axis { 1.0 } else { 0.0 };
                    assert!(
                        (made[k] - want).abs() < 1e-9,
                        "{layout:?} {name} {k}: {}",
                        made[k]
                    );
                }
                for (i, (place, spin)) in places.iter().enumerate() {
                    let t = thrusts[i];
                    // Right side down (+roll) lifts the left motors; nose up (+pitch) the
                    // front ones; nose right (+yaw, clockwise seen from above) speeds up the
                    // counter-clockwise motors, whose drag turns the body clockwise.
                    let up = match axis {
                        1 => place.contains('L'),
                        2 => place.contains('F'),
                        _ => *spin == CCW,
                    };
                    let down = match axis {
                        1 => place.contains('R'),
                        2 => place.contains('B'),
                        _ => *spin == CW,
                    };
                    if up {
                        assert!(t > 1e-9, "{layout:?} {numbering:?} {name}: motor {}", i + 1);
                    }
                    if down {
                        assert!(
                            t < -1e-9,
                            "{layout:?} {numbering:?} {name}: motor {}",
                            i + 1
                        );
                    }
                }
            }
        }
    }
}

fn custom(spec: &[(f64, f64, Spin)]) -> Vec<Rotor> {
    spec.iter()
        .map(|&(x_m, y_m, spin)| Rotor { x_m, y_m, spin })
        .collect()
}

#[test]
fn a_custom_layout_is_taken_as_given_and_its_rank_checked() {
    let quad = custom(&[
        (0.3, 0.2, CCW),
        (-0.3, -0.2, CCW),
        (0.3, -0.2, CW),
        (-0.3, 0.2, CW),
    ]);
    let rotors = super::rotors(Layout::Custom, MotorNumbering::Px4, 0.0, &quad, K_M).unwrap();
    assert_eq!(rotors.len(), 4);
    assert_eq!(
        (rotors[3].x_m, rotors[3].y_m, rotors[3].spin),
        (-0.3, 0.2, CW)
    );
    let rank = |spec: &[(f64, f64, Spin)]| {
        super::rotors(Layout::Custom, MotorNumbering::Px4, 0.0, &custom(spec), K_M)
            .unwrap_err()
            .to_string()
    };
    // All on the fore-aft line: no roll torque.
    let e = rank(&[
        (0.3, 0.0, CCW),
        (-0.3, 0.0, CCW),
        (0.1, 0.0, CW),
        (-0.1, 0.0, CW),
    ]);
    assert!(e.contains("rank 3") && e.contains("roll torque"), "{e}");
    // All turning the same way: yaw only with thrust.
    let e = rank(&[
        (0.3, 0.2, CCW),
        (-0.3, -0.2, CCW),
        (0.3, -0.2, CCW),
        (-0.3, 0.2, CCW),
    ]);
    assert!(e.contains("rank 3") && e.contains("yaw torque"), "{e}");
    // Spins that pair up with the arms: yaw tied to pitch.
    let e = rank(&[
        (0.3, 0.2, CCW),
        (-0.3, -0.2, CW),
        (0.3, -0.2, CCW),
        (-0.3, 0.2, CW),
    ]);
    assert!(e.contains("rank 3") && e.contains("pitch torque"), "{e}");
    let three = custom(&[(0.3, 0.0, CCW), (-0.2, 0.2, CW), (-0.2, -0.2, CCW)]);
    assert_eq!(
        super::rotors(Layout::Custom, MotorNumbering::Px4, 0.0, &three, K_M),
        Err(GeometryError::TooFewRotors(3))
    );
    let nan = custom(&[
        (0.3, 0.2, CCW),
        (-0.3, f64::NAN, CCW),
        (0.3, -0.2, CW),
        (-0.3, 0.2, CW),
    ]);
    assert!(matches!(
        super::rotors(Layout::Custom, MotorNumbering::Px4, 0.0, &nan, K_M),
        Err(GeometryError::BadPosition { index: 1, .. })
    ));
    // Rotors belong to custom layouts only; a named one needs its arm.
    assert_eq!(
        super::rotors(Layout::QuadX, MotorNumbering::Px4, 0.25, &quad, K_M),
        Err(GeometryError::RotorsWithNamedLayout)
    );
    assert_eq!(
        super::rotors(Layout::QuadX, MotorNumbering::Px4, 0.0, &[], K_M),
        Err(GeometryError::BadArm(0.0))
    );
    // Without drag torque no layout can yaw.
    assert!(matches!(
        super::rotors(Layout::HexX, MotorNumbering::Px4, 0.25, &[], 0.0),
        Err(GeometryError::Rank { rank: 3, .. })
    ));
}

#[test]
fn the_effectiveness_is_the_airframe_s_torque_model() {
    // Column i of the effectiveness is the wrench per newton of rotor i alone, as the
    // airframe's wrench computes it.
    for layout in NAMED {
        let rotors = super::rotors(layout, MotorNumbering::Ardupilot, 0.2, &[], K_M).unwrap();
        let a: DMatrix<f64> = effectiveness(&rotors, K_M);
        for i in 0..rotors.len() {
            let mut t = vec![0.0; rotors.len()];
            t[i] = 2.0;
            let w = wrench(&rotors, &t);
            for k in 0..4 {
                assert!((w[k] - 2.0 * a[(k, i)]).abs() < 1e-9, "{layout:?} {i} {k}");
            }
        }
    }
}
