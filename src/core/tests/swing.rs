//! The swing: cancelling a lumped torque, the independent pose check, branch escape, the
//! trajectory limits, the real model and solver.

use super::*;

#[test]
fn active_swing_cancels_a_constant_lumped_torque() {
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    rig.tau_lum = Vector3::new(0.3, -0.5, 0.0);
    rig.run(1.0);
    assert_eq!(
        rig.core.state(),
        SupervisorState::Idle,
        "AADC_ENABLE starts at 0"
    );
    rig.set_param("AADC_ENABLE", 1.0, false);
    rig.run(8.0);
    assert_eq!(rig.core.state(), SupervisorState::Active);
    let texts = rig.status_texts();
    assert!(
        texts.iter().any(|t| t.contains("idle -> active")),
        "{texts:?}"
    );
    let lum = rig.core.tau_lum();
    assert!((lum - rig.tau_lum).norm() < 0.02, "estimate {lum:?}");
    let q = rig.core.commanded_pose().unwrap();
    let arm = PointArm.torque(&q, 0.0, &Vector3::new(0.0, 0.0, 9.81));
    assert!(
        (arm + rig.tau_lum).norm() < 0.03,
        "arm torque {arm:?} vs -{:?}",
        rig.tau_lum
    );
    // The joint speed limit held on every cycle.
    assert!(rig.max_step(usize::MAX) <= 2.0 * 0.01 + 1e-12);
    let last = rig.logs.last().unwrap();
    assert_eq!(last.solve_us, 12.5);
    assert!((last.tau_target + rig.tau_lum).norm() < 0.02);
}

#[test]
fn a_pose_the_solver_gets_wrong_is_refused_by_the_independent_check() {
    // A brisk trajectory, so the arm meets the plane before the residual has stayed large
    // long enough for a branch search.
    let mut s = settings(TorqueSource::ActuatorOutputStatus);
    s.max_joint_accel_rad_s2 = [40.0; 4];
    let mut rig = Rig::new(s);
    rig.core.control.planner = Box::new(GradientPlanner {
        calls: 0,
        forced: Some([0.0, 2.0, 0.0, 0.0]),
    });
    rig.tau_lum = Vector3::new(0.0, -0.6, 0.0);
    rig.set_param("AADC_ENABLE", 1.0, false);
    rig.run(3.0);
    // q2 = 2.0 lifts the mass above the propeller plane (z < 0): the rate-limited path gets
    // there and every pose beyond the plane is refused, so the arm stops at the plane.
    assert!(rig.core.counters().refused_poses > 0);
    let q = rig.core.commanded_pose().unwrap();
    assert!(PointArm::com(&q, 1.0).z >= 0.0);
    assert!(
        rig.status_texts()
            .iter()
            .any(|t| t.contains("pose refused"))
    );
}

/// The base joint parked at its bound while the torque needed lies just across it: the local
/// solve cannot get there, the escape finds the other branch and moves there slowly.
#[test]
fn branch_escape_leaves_a_base_joint_stuck_at_its_bound() {
    let mut s = settings(TorqueSource::ActuatorOutputStatus);
    s.home_pose = [-PI, 0.0, 0.0, 0.0];
    let mut rig = Rig::new(s);
    rig.servo_raw = [
        interface::joint_to_raw(-PI, 1.0, 0.0),
        2048 + 65,
        2048,
        2048,
    ];
    rig.run(1.0);
    // Needed: the mass towards azimuth -π - 0.9 (≡ π - 0.9), i.e. torque M g r sin(q2) in the
    // direction (sin a, -cos a) of the horizontal CoM offset crossed with g.
    let a = PI - 0.9;
    let mag = 0.5;
    rig.tau_lum = -mag * Vector3::new(a.sin(), -a.cos(), 0.0);
    rig.set_param("AADC_ENABLE", 1.0, false);
    rig.run(4.0);
    let q_stuck = rig.core.commanded_pose().unwrap();
    assert!(
        rig.core.counters().branch_escapes >= 1,
        "escape should have started; q = {q_stuck:?}"
    );
    rig.run(20.0);
    let q = rig.core.commanded_pose().unwrap();
    let arm = PointArm.torque(&q, 0.0, &Vector3::new(0.0, 0.0, 9.81));
    assert!(
        (arm + rig.tau_lum).norm() < 0.05,
        "q {q:?}, arm {arm:?}, needed {:?}",
        -rig.tau_lum
    );
    assert!(q[0] > -PI + 0.5, "off the bound: q1 = {}", q[0]);
    // Always inside the constraints on the way, and the torque error never beyond the larger
    // of the target and what the stuck pose left (plus the escape's margin): the straight
    // line would sweep the reaching arm through every direction, twice the target's error.
    let g = Vector3::new(0.0, 0.0, 9.81);
    let needed = -rig.tau_lum;
    let stuck_error = (PointArm.torque(&q_stuck, 0.0, &g) - needed).norm();
    let bound = needed.norm().max(stuck_error) + 0.1;
    let mut worst = 0.0_f64;
    for r in &rig.logs {
        if let Some(q) = r.q_cmd {
            assert!(safety::check_pose(&PointArm, &q, 0.0).is_ok());
            if r.state == SupervisorState::Active {
                worst = worst.max((PointArm.torque(&q, 0.0, &g) - needed).norm());
            }
        }
    }
    assert!(
        worst <= bound + 1e-6,
        "torque error {worst} on the way, bound {bound}"
    );
}

/// The same loop with the real OpenMANIPULATOR-X model and the SQP solver, the default
/// configuration and the 0.4 kg ball held: the swing cancels a lumped torque it can reach.
#[test]
fn with_the_real_model_and_solver_the_swing_cancels_a_reachable_torque() {
    let config = crate::config::Config::default();
    let s = CoreSettings::from_config(&config).unwrap();
    let planner = Box::new(SolverPlanner::new(&config).unwrap());
    let model = || Box::new(crate::model::ArmModel::new(&config));
    let mut rig = Rig::with(s, model(), planner, model());
    rig.servo_raw =
        std::array::from_fn(|j| interface::joint_to_raw(config.servos.home_pose_rad[j], 1.0, 0.0));
    rig.run(1.0);
    // Hover at home with the ball already makes a torque; the lumped part adds to it.
    rig.tau_lum = Vector3::new(-0.3, 0.6, 0.0);
    rig.set_param("AADC_ENABLE", 1.0, false);
    rig.run(8.0);
    assert_eq!(rig.core.state(), SupervisorState::Active);
    let q = rig.core.commanded_pose().unwrap();
    let arm = rig.truth.torque(&q, 0.4, &Vector3::new(0.0, 0.0, 9.81));
    assert!(
        (rig.core.tau_lum() - rig.tau_lum).norm() < 0.03,
        "estimate {:?}",
        rig.core.tau_lum()
    );
    assert!(
        (arm + rig.tau_lum).norm() < 0.05,
        "arm {arm:?} vs needed {:?}",
        -rig.tau_lum
    );
    let plan = rig.core.last_plan().unwrap();
    assert!(plan.solve_us > 0.0);
    assert!(rig.max_step(usize::MAX) <= 2.0 * 0.01 + 1e-12);
}

#[test]
fn a_pose_a_fraction_of_a_millimetre_above_the_plane_is_pulled_back_below_it() {
    // Link 4 of the point arm sits at z = 0.05 + 0.25 cos q2: on the plane at cos q2 = -0.2.
    let q2 = (-0.2f64).acos() + 0.002; // 0.5 mm above
    let q = [0.3, q2, 0.0, 0.0];
    assert!(matches!(
        safety::check_pose(&PointArm, &q, 0.0),
        Err(safety::PoseError::AbovePlane { link: 3, .. })
    ));
    let p = safety::project_below_plane(&PointArm, &q, 0.0);
    assert!(safety::check_pose(&PointArm, &p, 0.0).is_ok());
    assert!(
        (0..4).all(|j| (p[j] - q[j]).abs() < 0.003),
        "{p:?} vs {q:?}"
    );
    assert!(
        PointArm::com(&p, 1.0).z < 1e-5,
        "pulled back to the plane, not further"
    );
}

/// While swinging, the commanded joints follow a trajectory within the speed and acceleration
/// limits (second differences of the logged commands), however abruptly the target changes.
#[test]
fn swing_commands_respect_the_joint_speed_and_acceleration_limits() {
    let s = settings(TorqueSource::ActuatorOutputStatus);
    let (vmax, amax) = (s.max_joint_speed_rad_s, s.max_joint_accel_rad_s2);
    let mut rig = Rig::new(s);
    rig.set_param("AADC_ENABLE", 1.0, false);
    rig.run(1.0);
    rig.logs.clear();
    for tau in [Vector3::new(0.4, -0.6, 0.0), Vector3::new(-0.4, 0.5, 0.0)] {
        rig.tau_lum = tau;
        rig.run(2.0);
    }
    let cmds: Vec<[f64; 4]> = rig
        .logs
        .iter()
        .filter(|r| r.state == SupervisorState::Active)
        .filter_map(|r| r.q_cmd)
        .collect();
    assert!(cmds.len() > 300);
    let dt = 0.01;
    let mut moved: f64 = 0.0;
    for w in cmds.windows(3) {
        for (j, ((a, b), c)) in w[0].iter().zip(&w[1]).zip(&w[2]).enumerate() {
            let (v1, v2) = ((b - a) / dt, (c - b) / dt);
            moved = moved.max(v2.abs());
            assert!(v2.abs() <= vmax[j] + 1e-9, "joint {j} speed {v2}");
            assert!(
                ((v2 - v1) / dt).abs() <= amax[j] + 1e-6,
                "joint {j} accel {}",
                (v2 - v1) / dt
            );
        }
    }
    assert!(moved > 0.1, "the arm should have swung");
}

/// The reaction-torque bound by finite differences on the real arm model: at each joint's
/// bounded acceleration, the roll/pitch part of the arm's momentum change over a short
/// time is the budget (where the bound binds) or less; a folded arm turns its base faster
/// than an extended one; a budget of 0 leaves the configured limits.
#[test]
fn the_reaction_bound_keeps_each_joints_roll_pitch_reaction_within_the_budget() {
    let config = crate::config::Config::default();
    let arm = crate::model::ArmModel::new(&config);
    let max = [20.0, 5.0, 5.0, 5.0];
    let budget = 0.1;
    let folded = [0.0, -1.0, 1.4, 1.0];
    let extended = [0.0, 1.2, -0.6, 0.0];
    let limits =
        |q: &[f64; 4]| super::super::control::reaction_limited_accel(&arm, q, 0.4, max, budget);
    for q in [folded, extended, config.servos.home_pose_rad] {
        let a = limits(&q);
        for j in 0..4 {
            assert!(a[j] > 0.0 && a[j] <= max[j], "joint {j} at {q:?}: {}", a[j]);
            // From rest, dt later the rate is a·dt: the momentum is then h(q, a·dt·e_j).
            let dt = 1e-4;
            let qd: [f64; 4] = std::array::from_fn(|i| if i == j { a[j] * dt } else { 0.0 });
            let h = ArmPhysics::momentum(&arm, &q, &qd, 0.4);
            let reaction = h.x.hypot(h.y) / dt;
            let binds = a[j] < max[j];
            assert!(
                reaction <= budget * (1.0 + 1e-9),
                "joint {j} at {q:?}: {reaction}"
            );
            if binds {
                assert!(
                    (reaction - budget).abs() < 1e-6 * budget,
                    "joint {j}: {reaction}"
                );
            }
        }
    }
    assert!(
        limits(&folded)[0] > limits(&extended)[0],
        "folded {:?}, extended {:?}",
        limits(&folded),
        limits(&extended)
    );
    assert!(
        limits(&extended)[0] < max[0],
        "the bound never binds on the base"
    );
    assert_eq!(
        super::super::control::reaction_limited_accel(&arm, &extended, 0.4, max, 0.0),
        max
    );
}

#[test]
fn in_a_spin_the_arm_holds_its_pose_and_its_torque_comes_back_at_the_configured_rate() {
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    let rate_nm_s = rig.core.settings.stand_down_torque_rate_nm_s;
    let g = Vector3::new(0.0, 0.0, 9.81);
    rig.tau_lum = Vector3::new(0.3, -0.2, 0.0);
    rig.set_param("AADC_ENABLE", 1.0, false);
    rig.run(8.0);
    let held = rig.core.commanded_pose().unwrap();
    let tau_held = PointArm.torque(&held, 0.0, &g);
    assert!((tau_held + rig.tau_lum).norm() < 0.03, "{tau_held:?}");
    // Spinning faster than the guard's limit (and slower than the one that sends the arm
    // home), the disturbance changes: the arm holds still.
    rig.yaw_rate_rad_s = 4.0;
    rig.tau_lum = Vector3::new(-0.2, 0.1, 0.0);
    let spin_start = rig.logs.len();
    rig.run(3.0);
    assert!(rig.logs[spin_start..].iter().all(|r| r.q_cmd == Some(held)));
    // The spin is over: the arm's torque comes back no faster than the rate allows (the
    // trajectory shaper adds a little lag, never a step), and arrives.
    rig.yaw_rate_rad_s = 0.0;
    let resume = rig.logs.len();
    rig.run(12.0);
    let torques: Vec<Vector3<f64>> = rig.logs[resume..]
        .iter()
        .map(|r| PointArm.torque(&r.q_cmd.unwrap(), 0.0, &g))
        .collect();
    for (i, w) in torques.windows(100).enumerate() {
        let change = safety::tilt_torque_change_nm(&w[99], &w[0]);
        assert!(
            change <= rate_nm_s * 0.99 + 0.02,
            "{change:.3} N·m within 1 s from {:.2} s after the spin",
            i as f64 * 0.01
        );
    }
    // 0.58 N·m to go at 0.1 N·m/s: after 3 s it is not there yet, after 12 s it is.
    let gap = |t: &Vector3<f64>| safety::tilt_torque_change_nm(t, &-rig.tau_lum);
    assert!(gap(&torques[300]) > 0.2, "{:?}", torques[300]);
    let last = torques.last().unwrap();
    assert!(gap(last) < 0.03, "{last:?}");
}

#[test]
fn a_fast_spin_sends_the_arm_home_at_the_return_speed() {
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    let s = rig.core.settings.clone();
    rig.tau_lum = Vector3::new(0.3, -0.2, 0.0);
    rig.set_param("AADC_ENABLE", 1.0, false);
    rig.run(8.0);
    let held = rig.core.commanded_pose().unwrap();
    rig.yaw_rate_rad_s = (s.spin_home_yaw_rate_rad_s + 1.0) as f32;
    let spin_start = rig.logs.len();
    rig.run(15.0);
    let poses: Vec<[f64; 4]> = rig.logs[spin_start - 1..]
        .iter()
        .map(|r| r.q_cmd.unwrap())
        .collect();
    // Every cycle a step of the return speed on the straight line home, until it is there:
    // the centrifugal load of the displaced arm is not eased in at the torque rate.
    let gap_rad = safety::max_joint_gap(&held, &s.home_pose);
    let cycles = (gap_rad / (s.return_speed_rad_s * 0.01)).ceil() as usize;
    for w in poses.windows(2) {
        let step = safety::max_joint_gap(&w[0], &w[1]);
        assert!(step <= s.return_speed_rad_s * 0.01 + 1e-9, "{step} rad");
    }
    assert_eq!(poses[cycles + 1], s.home_pose, "home after {cycles} cycles");
    assert_ne!(poses[cycles - 1], s.home_pose);
    assert_eq!(rig.core.commanded_pose(), Some(s.home_pose));
}
