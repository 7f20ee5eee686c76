//! Physics invariants a wrong model cannot pass. Momenta and energy are
//! computed here from the bodies' *positions* only (velocities by central
//! differences along the instantaneous motion), independently of the
//! accelerations the plant integrates.

use super::*;
use nalgebra::Rotation3;

const H: f64 = 1e-3;

/// Large, fast joint motion (peaks near 9 rad/s and 60 rad/s²).
fn swing(t: f64) -> JointState {
    let w = [2.0 * std::f64::consts::PI, 8.0, 5.0, 10.5];
    let amp = [1.5, 1.0, 0.9, 1.2];
    let bias = [0.0, 0.2, -0.5, 0.1];
    let mut j = JointState::default();
    for i in 0..4 {
        let (s, c) = (w[i] * t + 0.3 * i as f64).sin_cos();
        j.q[i] = bias[i] + amp[i] * s;
        j.qd[i] = amp[i] * w[i] * c;
        j.qdd[i] = -amp[i] * w[i] * w[i] * s;
    }
    j
}

/// Linear momentum, angular momentum about the NED origin, CoM, kinetic and
/// potential energy of the whole system.
struct Invariants {
    p: V3,
    h: V3,
    com: V3,
    kinetic: f64,
    potential: f64,
}

fn invariants(plant: &Plant) -> Invariants {
    let eps = 1e-6;
    let b = *plant.body();
    let j = *plant.joints();
    let shifted = |s: f64| {
        let mut bs = b;
        bs.position += b.velocity * s;
        let turn = Rotation3::new(b.rate * s);
        bs.attitude = (UnitQuaternion::new_normalize(b.attitude)
            * UnitQuaternion::from_rotation_matrix(&turn))
        .into_inner();
        let mut js = j;
        for i in 0..4 {
            js.q[i] += j.qd[i] * s;
        }
        plant.mass_elements(&bs, &js)
    };
    let (now, plus, minus) = (shifted(0.0), shifted(eps), shifted(-eps));
    let g = plant.params().gravity;
    let mut inv = Invariants {
        p: V3::zeros(),
        h: V3::zeros(),
        com: V3::zeros(),
        kinetic: 0.0,
        potential: 0.0,
    };
    let mut mass = 0.0;
    for k in 0..ELEMENTS {
        let e = &now[k];
        let v = (plus[k].position - minus[k].position) / (2.0 * eps);
        let dr = (plus[k].rotation - minus[k].rotation) / (2.0 * eps);
        let s = dr * e.rotation.transpose();
        let omega = V3::new(s[(2, 1)], s[(0, 2)], s[(1, 0)]);
        let inertia_world = e.rotation * e.inertia * e.rotation.transpose();
        inv.p += e.mass * v;
        inv.h += e.mass * e.position.cross(&v) + inertia_world * omega;
        inv.com += e.mass * e.position;
        inv.kinetic += 0.5 * e.mass * v.norm_squared() + 0.5 * omega.dot(&(inertia_world * omega));
        inv.potential -= e.mass * g * e.position.z;
        mass += e.mass;
    }
    inv.com /= mass;
    inv
}

fn tumbling_body() -> BodyState {
    BodyState {
        position: V3::new(1.0, -2.0, -10.0),
        velocity: V3::new(0.3, -0.2, 0.1),
        attitude: UnitQuaternion::from_euler_angles(0.2, -0.1, 0.7).into_inner(),
        rate: V3::new(0.4, -0.3, 0.6),
    }
}

#[test]
fn momenta_and_com_conserved_while_the_arm_swings_fast() {
    let params = PlantParams {
        gravity: 0.0,
        ..PlantParams::default()
    };
    let mut plant = Plant::new(params, swing(0.0), 0.4);
    plant.set_body(tumbling_body());
    let start = invariants(&plant);
    let mass = plant.mass();
    let steps = 5000;
    let (mut worst_p, mut worst_h, mut worst_com) = (0.0f64, 0.0f64, 0.0f64);
    let mut arm_com_travel = 0.0f64;
    let offset0 = plant.body().position - start.com;
    for k in 1..=steps {
        let t = k as f64 * H;
        plant.step(H, &[0.0; MAX_ROTORS], &swing(t), ExternalLoad::default());
        if k % 50 == 0 {
            let now = invariants(&plant);
            worst_p = worst_p.max((now.p - start.p).norm() / start.p.norm());
            worst_h = worst_h.max((now.h - start.h).norm() / start.h.norm());
            let expected_com = start.com + start.p / mass * t;
            worst_com = worst_com.max((now.com - expected_com).norm());
            arm_com_travel =
                arm_com_travel.max((plant.body().position - expected_com - offset0).norm());
        }
    }
    // The body really is pushed around by the arm: centimetres, against a CoM
    // that must stay on its straight line to well under a micrometre.
    assert!(
        arm_com_travel > 0.05,
        "body moved only {arm_com_travel} m from the CoM"
    );
    assert!(worst_p <= 1e-6, "linear momentum drift {worst_p:e}");
    assert!(worst_h <= 1e-6, "angular momentum drift {worst_h:e}");
    assert!(
        worst_com <= 1e-6 * arm_com_travel,
        "CoM left its line by {worst_com:e} m"
    );
}

/// The momentum theorem for an external force: a constant world-frame force at a point off
/// the body's origin, the arm swinging and the body tumbling, no gravity, rotors off. The
/// linear momentum must grow by F·T and the angular momentum about the NED origin by the
/// integral of the point's world position × F (the point tracked from the body's state).
#[test]
fn an_external_force_changes_the_momenta_as_newton_says() {
    let params = PlantParams {
        gravity: 0.0,
        ..PlantParams::default()
    };
    let mut plant = Plant::new(params, swing(0.0), 0.4);
    plant.set_body(tumbling_body());
    let load = ExternalLoad {
        torque_body_nm: V3::zeros(),
        force_world_n: V3::new(3.0, -2.0, 1.0),
        force_at_body_m: V3::new(0.05, -0.1, 0.2),
    };
    let start = invariants(&plant);
    let point = |plant: &Plant| {
        let b = plant.body();
        b.position + UnitQuaternion::new_normalize(b.attitude) * load.force_at_body_m
    };
    let mut impulse_moment = V3::zeros();
    let steps = 3000;
    for k in 1..=steps {
        let before = point(&plant).cross(&load.force_world_n);
        plant.step(H, &[0.0; MAX_ROTORS], &swing(k as f64 * H), load);
        impulse_moment += 0.5 * H * (before + point(&plant).cross(&load.force_world_n));
    }
    let end = invariants(&plant);
    let t = steps as f64 * H;
    let dp = end.p - start.p;
    let dh = end.h - start.h;
    assert!(
        (dp - load.force_world_n * t).norm() <= 1e-6 * dp.norm(),
        "linear momentum changed by {dp}, F·T = {}",
        load.force_world_n * t
    );
    assert!(
        (dh - impulse_moment).norm() <= 1e-4 * impulse_moment.norm(),
        "angular momentum changed by {dh}, the force's moment gave {impulse_moment}"
    );
    // The point of application matters: at the origin the moment would differ.
    let at_origin = V3::new(1.0, -2.0, -10.0).cross(&load.force_world_n) * t;
    assert!((dh - at_origin).norm() > 1e-2, "{dh} vs {at_origin}");
}

#[test]
fn energy_conserved_with_rotors_off_and_joints_locked() {
    let pose = JointState {
        q: [0.7, -0.4, 0.9, -1.1],
        ..JointState::default()
    };
    let mut plant = Plant::new(PlantParams::default(), pose, 0.4);
    let mut body = tumbling_body();
    body.rate = V3::new(1.0, -2.0, 0.5);
    plant.set_body(body);
    let start = invariants(&plant);
    let mut worst = 0.0f64;
    let mut max_kinetic = start.kinetic;
    for k in 1..=5000 {
        plant.step(H, &[0.0; MAX_ROTORS], &pose, ExternalLoad::default());
        if k % 50 == 0 {
            let now = invariants(&plant);
            max_kinetic = max_kinetic.max(now.kinetic);
            let drift = (now.kinetic + now.potential) - (start.kinetic + start.potential);
            worst = worst.max(drift.abs());
        }
    }
    // Free fall turns ~4.6 kJ of potential energy into kinetic energy.
    assert!(max_kinetic > 1000.0);
    assert!(
        worst / max_kinetic <= 1e-6,
        "energy drift {worst:e} J of {max_kinetic} J"
    );
}

/// method.md's hover torque, from the links' CoM positions.
fn hover_torque(plant: &Plant, joints: &JointState, load: f64) -> V3 {
    let arm = &plant.params().arm;
    let m = arm.motion(joints);
    let mut moment = load * m.payload.p;
    for (l, lm) in arm.links.iter().zip(&m.links) {
        moment += l.mass * lm.com.p;
    }
    moment.cross(&V3::new(0.0, 0.0, plant.params().gravity))
}

#[test]
fn steady_gravity_torque_is_the_hover_torque() {
    let poses = [
        JointState::default(),
        JointState {
            q: [0.5, -0.8, 1.0, 0.3],
            ..JointState::default()
        },
        JointState {
            q: [-2.5, 1.2, -1.4, 1.7],
            ..JointState::default()
        },
    ];
    for (pose, load) in poses.iter().flat_map(|p| [(p, 0.0), (p, 0.4)]) {
        let mut plant = Plant::new(PlantParams::default(), *pose, load);
        let hover =
            (plant.mass() * plant.params().gravity / (6.0 * plant.params().rotors.k_f)).sqrt();
        plant.set_rotor_speeds([hover; MAX_ROTORS]);
        // The disturbance torque cancels method.md's hover torque exactly:
        // the vehicle must then stay at rest.
        let tau = hover_torque(&plant, pose, load);
        plant.step(H, &[hover; MAX_ROTORS], pose, ExternalLoad::torque(-tau));
        let (lin, ang) = plant.current_accelerations();
        assert!(
            lin.norm() < 1e-9,
            "linear acceleration {lin} at {pose:?}, {load} kg"
        );
        assert!(
            ang.norm() < 1e-9,
            "angular acceleration {ang} at {pose:?}, {load} kg"
        );
        assert!(plant.body().rate.norm() < 1e-12);
        // Without that torque the vehicle does tip: the check is not vacuous.
        plant.step(H, &[hover; MAX_ROTORS], pose, ExternalLoad::default());
        let (_, ang) = plant.current_accelerations();
        assert!(ang.norm() > 1e-3);
    }
    // method.md's check values at q = 0.
    let plant = Plant::new(PlantParams::default(), JointState::default(), 0.0);
    let q0 = JointState::default();
    let unloaded = hover_torque(&plant, &q0, 0.0);
    let loaded = hover_torque(&plant, &q0, 0.4);
    assert!(
        (unloaded - V3::new(0.00167, -0.67329, 0.0)).norm() < 1e-5,
        "{unloaded}"
    );
    assert!(
        (loaded - V3::new(0.00159, -1.53861, 0.0)).norm() < 1e-5,
        "{loaded}"
    );
}

#[test]
fn rotors_follow_a_first_order_lag_and_the_speed_limit() {
    let mut plant = Plant::new(PlantParams::default(), JointState::default(), 0.0);
    let cmd = [2000.0, 500.0, 500.0, 500.0, 500.0, f64::NAN, 700.0, 700.0];
    for _ in 0..20 {
        plant.step(H, &cmd, &JointState::default(), ExternalLoad::default());
    }
    let s = plant.rotor_speeds();
    // After one time constant (20 ms): 1 - e^-1 of the way.
    let frac = 1.0 - (-1.0f64).exp();
    assert!((s[0] - 1100.0 * frac).abs() < 1e-9, "{}", s[0]);
    assert!((s[1] - 500.0 * frac).abs() < 1e-9);
    assert_eq!(s[5], 0.0);
    // The hexarotor has no seventh and eighth rotor: commands there do nothing.
    assert_eq!((s[6], s[7]), (0.0, 0.0));
}

#[test]
fn releasing_the_payload_keeps_the_body_velocity() {
    let mut plant = Plant::new(PlantParams::default(), JointState::default(), 0.4);
    plant.set_body(tumbling_body());
    let before = *plant.body();
    let m0 = plant.mass();
    plant.release_load();
    assert!((m0 - plant.mass() - 0.4).abs() < 1e-12);
    assert_eq!(*plant.body(), before);
    // The CoM jumps towards the body when the ball leaves.
    let com = plant.com();
    assert!((com - before.position).norm() < 0.2);
}
