use super::*;

const J_PAPER: [f64; 3] = [0.067, 0.067, 0.127];

fn paper_inertia() -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::from(J_PAPER))
}

fn input(t_s: f64, omega: Vector3<f64>, tau_prop: Vector3<f64>) -> ObserverInput {
    ObserverInput {
        t_s,
        omega,
        tau_prop,
        tau_arm: Vector3::zeros(),
        arm_momentum: Vector3::zeros(),
        arm_inertia: Matrix3::zeros(),
    }
}

/// The error map of one axis over one step, probed through the public step (b = 0,
/// constant true disturbance): returns (trace, determinant) of the 2x2 map.
fn probed_error_map(h: f64, w: f64) -> (f64, f64) {
    let d_true = 0.7;
    let column = |e0: [f64; 2]| {
        // Truth: omega = 0 at this sample, disturbance d_true; estimate offset by -e0.
        let mut s = AxisState {
            y_hat: -e0[0],
            d_hat: d_true - e0[1],
        };
        let omega_next = h * d_true;
        s.step(h, w, 0.0, omega_next);
        [omega_next - s.y_hat, d_true - s.d_hat]
    };
    let c0 = column([1.0, 0.0]);
    let c1 = column([0.0, 1.0]);
    (c0[0] + c1[1], c0[0] * c1[1] - c1[0] * c0[1])
}

#[test]
fn error_poles_sit_at_exp_minus_w_h_for_every_rate_and_bandwidth() {
    for hz in [50.0, 100.0, 200.0, 400.0, 1000.0] {
        let h = 1.0 / hz;
        for w in [2.0f64, 8.0, 30.0, 60.0, 100.0] {
            let z: f64 = (-w * h).exp();
            let (trace, det) = probed_error_map(h, w);
            assert!(
                (trace - 2.0 * z).abs() < 1e-9,
                "h={h} w={w}: trace {trace} vs {}",
                2.0 * z
            );
            assert!(
                (det - z * z).abs() < 1e-9,
                "h={h} w={w}: det {det} vs {}",
                z * z
            );
        }
    }
}

/// Exact sampled plant of one axis with zero-order-held known input: the observer's errors
/// obey e[k+2] - 2z e[k+1] + z² e[k] = 0, the double pole at z.
#[test]
fn error_sequence_follows_the_double_pole_recursion() {
    let (h, w, d) = (0.01f64, 20.0f64, 3.0);
    let z: f64 = (-w * h).exp();
    let mut eso = Eso::new(paper_inertia(), [w, w, w], 1.0).unwrap();
    let mut omega = Vector3::new(0.1, -0.2, 0.05);
    let mut errors = Vec::new();
    for k in 0..60 {
        let t = k as f64 * h;
        let tau = Vector3::new((t * 3.0).sin(), 0.2, -0.1) * 0.01;
        eso.update(&input(t, omega, tau)).unwrap();
        errors.push(d - eso.disturbance_accel()[0]);
        // Advance truth exactly: omega' = J^-1 tau + d (omega small enough to neglect gyro? no:
        // use the same gyroscopic term the observer models, evaluated at the sample).
        let jw = paper_inertia() * omega;
        let b = paper_inertia().try_inverse().unwrap() * (tau - omega.cross(&jw));
        omega += h * (b + Vector3::repeat(d));
    }
    assert!(
        errors[1].abs() > 0.1,
        "the test must start from a real error"
    );
    for k in 1..errors.len() - 2 {
        let residual = errors[k + 2] - 2.0 * z * errors[k + 1] + z * z * errors[k];
        assert!(residual.abs() < 1e-9 * d, "k={k}: residual {residual}");
    }
}

#[test]
fn converges_to_a_constant_disturbance_torque_on_a_rigid_body() {
    // Independent truth: Euler's equations with a constant disturbance torque, integrated with
    // fine RK4 steps; the observer sees samples at 100 Hz.
    let j = paper_inertia();
    let j_inv = j.try_inverse().unwrap();
    let tau_dist = Vector3::new(0.3, -0.6, 0.05);
    let mut eso = Eso::new(j, [8.0, 8.0, 2.0], 1.0).unwrap();
    let rate_law = |t: f64, w: &Vector3<f64>| -> Vector3<f64> {
        // The "autopilot": damps rates and adds a known excitation.
        -0.4 * w + Vector3::new(0.05 * (2.0 * t).sin(), 0.03, -0.02)
    };
    let mut omega = Vector3::new(0.2, -0.1, 0.3);
    let (h, sub) = (0.01, 20);
    let mut t = 0.0;
    for _ in 0..1500 {
        let tau_prop = rate_law(t, &omega);
        eso.update(&input(t, omega, tau_prop)).unwrap();
        let f = |w: &Vector3<f64>| j_inv * (tau_prop + tau_dist - w.cross(&(j * w)));
        let dt = h / sub as f64;
        for _ in 0..sub {
            let k1 = f(&omega);
            let k2 = f(&(omega + 0.5 * dt * k1));
            let k3 = f(&(omega + 0.5 * dt * k2));
            let k4 = f(&(omega + dt * k3));
            omega += dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
        }
        t += h;
    }
    let err = eso.tau_lum() - tau_dist;
    assert!(
        err.norm() < 2e-3,
        "tau_lum {:?} vs {:?}",
        eso.tau_lum(),
        tau_dist
    );
}

#[test]
fn stays_stable_and_converges_with_jittered_sample_times_from_50_hz_to_1_khz() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    for (lo, hi) in [(0.001, 0.0012), (0.004, 0.006), (0.01, 0.02), (0.001, 0.02)] {
        for w in [2.0, 8.0, 50.0, 100.0] {
            let d = Vector3::new(1.0, -2.0, 0.5);
            // Isotropic inertia: no gyroscopic term, so the truth below is exact.
            let mut eso = Eso::new(Matrix3::identity() * 0.1, [w, w, w], 1.0).unwrap();
            let (mut t, mut omega) = (0.0, Vector3::zeros());
            let mut peak: f64 = 0.0;
            while t < 12.0 / w + 0.5 {
                eso.update(&input(t, omega, Vector3::zeros())).unwrap();
                peak = peak.max((eso.disturbance_accel() - d).norm());
                let h = rng.random_range(lo..hi);
                omega += h * d;
                t += h;
            }
            let err = (eso.disturbance_accel() - d).norm();
            assert!(
                err < 1e-3 * d.norm(),
                "h in [{lo},{hi}] w={w}: final error {err}"
            );
            // Well damped: no overshoot beyond a modest multiple of the initial error.
            assert!(
                peak < 2.0 * d.norm(),
                "h in [{lo},{hi}] w={w}: peak error {peak}"
            );
        }
    }
}

/// One pitch axis in closed loop: a PD autopilot, a lumped step disturbance, and an arm whose
/// torque moves part of the way to the target every cycle (as re-solving from the present
/// pose does). Returns (final arm torque, peak |arm torque| over the last second).
fn swing_loop(arm_as_observer_input: bool) -> (f64, f64) {
    let (jy, h, w, alpha) = (0.067, 0.01, 8.0, 0.5);
    let tau_lum = 0.8;
    let mut eso = Eso::new(paper_inertia(), [8.0, w, 2.0], 1.0).unwrap();
    let (mut theta, mut omega, mut tau_arm) = (0.0f64, 0.0f64, 0.0f64);
    let mut tail_peak: f64 = 0.0;
    let steps = 2000;
    for k in 0..steps {
        let t = k as f64 * h;
        let tau_prop = -2.0 * theta - 0.6 * omega;
        let known_arm = if arm_as_observer_input { tau_arm } else { 0.0 };
        eso.update(&ObserverInput {
            t_s: t,
            omega: Vector3::new(0.0, omega, 0.0),
            tau_prop: Vector3::new(0.0, tau_prop, 0.0),
            tau_arm: Vector3::new(0.0, known_arm, 0.0),
            ..input(t, Vector3::zeros(), Vector3::zeros())
        })
        .unwrap();
        let lum_estimate = if arm_as_observer_input {
            eso.tau_lum()[1]
        } else {
            eso.tau_lum()[1] - tau_arm
        };
        let target = -lum_estimate;
        let arm_next = tau_arm + alpha * (target - tau_arm);
        // Exact ZOH step of theta'' = (tau_prop + tau_arm + tau_lum) / J over h.
        let acc = (tau_prop + tau_arm + tau_lum) / jy;
        theta += omega * h + 0.5 * acc * h * h;
        omega += acc * h;
        tau_arm = arm_next.clamp(-5.0, 5.0);
        if k >= steps - 100 {
            tail_peak = tail_peak.max((tau_arm + tau_lum).abs());
        }
    }
    (tau_arm, tail_peak)
}

#[test]
fn swing_loop_with_the_arm_torque_as_observer_input_cancels_the_disturbance() {
    let (tau_arm, tail) = swing_loop(true);
    assert!((tau_arm + 0.8).abs() < 1e-3, "arm torque {tau_arm}");
    assert!(tail < 1e-3, "residual still moving: {tail}");
}

#[test]
fn swing_loop_subtracting_the_arm_torque_afterwards_does_not_settle() {
    // The contrast that makes the previous test meaningful (method.md: that loop is unstable).
    let (_, tail) = swing_loop(false);
    assert!(
        tail > 0.5,
        "expected a sustained oscillation, tail residual {tail}"
    );
}

#[test]
fn rejects_time_going_backwards_and_non_finite_values_without_changing_state() {
    let mut eso = Eso::new(paper_inertia(), [8.0, 8.0, 2.0], 1.0).unwrap();
    eso.update(&input(1.0, Vector3::new(0.1, 0.0, 0.0), Vector3::zeros()))
        .unwrap();
    eso.update(&input(1.01, Vector3::new(0.2, 0.0, 0.0), Vector3::zeros()))
        .unwrap();
    let before = (eso.omega_hat(), eso.disturbance_accel());
    assert!(matches!(
        eso.update(&input(1.0, Vector3::zeros(), Vector3::zeros())),
        Err(ObserverError::TimeNotIncreasing { .. })
    ));
    assert!(matches!(
        eso.update(&input(1.01, Vector3::zeros(), Vector3::zeros())),
        Err(ObserverError::TimeNotIncreasing { .. })
    ));
    assert_eq!(
        eso.update(&input(
            1.02,
            Vector3::new(f64::NAN, 0.0, 0.0),
            Vector3::zeros()
        )),
        Err(ObserverError::NonFinite { field: "omega" })
    );
    assert_eq!((eso.omega_hat(), eso.disturbance_accel()), before);
}

#[test]
fn a_long_gap_restarts_the_rate_estimate_but_keeps_the_disturbance() {
    let mut eso = Eso::new(paper_inertia(), [8.0, 8.0, 2.0], 0.5).unwrap();
    let d = 2.0;
    let mut omega = 0.0;
    for k in 0..300 {
        eso.update(&input(
            k as f64 * 0.01,
            Vector3::new(omega, 0.0, 0.0),
            Vector3::zeros(),
        ))
        .unwrap();
        omega += 0.01 * d;
    }
    let d_before = eso.disturbance_accel()[0];
    eso.update(&input(10.0, Vector3::new(-4.0, 0.0, 0.0), Vector3::zeros()))
        .unwrap();
    assert_eq!(eso.omega_hat()[0], -4.0);
    assert_eq!(eso.disturbance_accel()[0], d_before);
}

#[test]
fn refuses_bad_bandwidths_and_singular_inertia() {
    assert!(matches!(
        Eso::new(paper_inertia(), [8.0, 0.0, 2.0], 1.0),
        Err(ObserverError::BadBandwidth { axis: 1, .. })
    ));
    assert!(matches!(
        Eso::new(Matrix3::zeros(), [8.0, 8.0, 2.0], 1.0),
        Err(ObserverError::SingularInertia)
    ));
    let mut eso = Eso::new(paper_inertia(), [8.0, 8.0, 2.0], 1.0).unwrap();
    assert!(eso.set_bandwidth(2, f64::NAN).is_err());
    assert_eq!(eso.bandwidth(), [8.0, 8.0, 2.0]);
}

/// An arm swinging inside a vehicle with no outside torque: the total momentum `J ω + h` stays
/// zero, so the body turns against the arm. Told the arm's momentum and locked inertia, the
/// observer sees no disturbance; told neither, it reports the arm's reaction torque `−h'` (the
/// fast lumped torque the swing would chase).
#[test]
fn the_arms_measured_momentum_keeps_its_reaction_out_of_the_lumped_torque() {
    let arm_inertia = Matrix3::from_diagonal(&Vector3::new(0.02, 0.03, 0.01));
    let j = paper_inertia() + arm_inertia;
    let (h_amp, w_arm) = (0.02, 6.0);
    let run = |told: bool| {
        let mut eso = Eso::new(paper_inertia(), [8.0, 8.0, 2.0], 0.25).unwrap();
        let mut peak: f64 = 0.0;
        for k in 0..500 {
            let t = k as f64 * 0.01;
            let h = Vector3::new(h_amp * (w_arm * t).sin(), 0.0, 0.0);
            let omega = -j.try_inverse().unwrap() * h;
            let mut sample = input(t, omega, Vector3::zeros());
            if told {
                sample.arm_momentum = h;
                sample.arm_inertia = arm_inertia;
            }
            eso.update(&sample).unwrap();
            if t > 1.0 {
                peak = peak.max(eso.tau_lum().norm());
            }
        }
        peak
    };
    let reaction_peak = h_amp * w_arm;
    assert!(run(true) < 0.02 * reaction_peak, "told: {}", run(true));
    assert!(run(false) > 0.3 * reaction_peak, "not told: {}", run(false));
}
