//! Step responses of the PX4 and ArduPilot cascades on a rigid body (the autopilot's own
//! mass and inertia, rotors without lag), against what their source implies.

use nalgebra::{UnitQuaternion, Vector4};

use super::ardupilot::{ArduPilot, ArduPilotParams};
use super::px4::{Px4, Px4Params};
use super::{AutopilotParams, Controller, Measurement, Output, Setpoint};
use crate::arm::V3;

/// A rigid body with the autopilot's mass and inertia.
struct Body {
    p: V3,
    v: V3,
    q: UnitQuaternion<f64>,
    w: V3,
    accel: V3,
}

impl Body {
    fn level() -> Body {
        Body {
            p: V3::zeros(),
            v: V3::zeros(),
            q: UnitQuaternion::identity(),
            w: V3::zeros(),
            accel: V3::zeros(),
        }
    }

    fn measurement(&self) -> Measurement {
        Measurement {
            position: self.p,
            velocity: self.v,
            attitude: self.q,
            gyro: self.w,
            accel: self.accel,
        }
    }

    fn step(&mut self, params: &AutopilotParams, out: &Output, disturbance_nm: V3, dt: f64) {
        let (force, torque) = params.rotors.wrench(&out.rotor_cmd);
        let j = &params.inertia;
        self.accel = self.q * force / params.mass + V3::new(0.0, 0.0, params.gravity);
        let w_dot =
            j.try_inverse().unwrap() * (torque + disturbance_nm - self.w.cross(&(j * self.w)));
        self.v += self.accel * dt;
        self.p += self.v * dt;
        self.w += w_dot * dt;
        self.q *= UnitQuaternion::from_scaled_axis(self.w * dt);
    }
}

/// Plant steps per control update.
const SUB: usize = 5;

fn params(controller: Controller) -> AutopilotParams {
    AutopilotParams::default().with_controller(controller)
}

/// The time at which `series` (sampled every `dt`) first reaches `fraction` of `target`.
fn rise_time(series: &[f64], target: f64, fraction: f64, dt: f64) -> f64 {
    series
        .iter()
        .position(|x| x / target >= fraction)
        .map_or(f64::INFINITY, |k| k as f64 * dt)
}

/// Roll of the PX4 cascade after a roll-attitude step of `step_rad` from hover.
fn px4_roll_step(px4: Px4Params, step_rad: f64, seconds: f64) -> (Vec<f64>, f64) {
    let p = params(Controller::Px4);
    let dt = 1.0 / p.rate_hz;
    let mut ap = Px4::with_parameters(p.clone(), px4, Setpoint::default());
    let mut body = Body::level();
    ap.set_trim(-dt, &body.measurement(), &Vector4::zeros());
    let hover = p.hover_thrust();
    let q_sp = UnitQuaternion::from_euler_angles(step_rad, 0.0, 0.0);
    let mut roll = Vec::new();
    for k in 0..(seconds / dt) as usize {
        let out = *ap.update_attitude(k as f64 * dt, &body.measurement(), q_sp, hover);
        for _ in 0..SUB {
            body.step(&p, &out, V3::zeros(), dt / SUB as f64);
        }
        roll.push(body.q.euler_angles().0);
    }
    (roll, dt)
}

#[test]
fn px4_attitude_step_has_the_time_constant_of_mc_roll_p() {
    // With the rate loop much faster than the attitude loop, the attitude error decays as
    // exp(-MC_ROLL_P t): 63 % of a small step at 1 / MC_ROLL_P, plus the rate loop's lag.
    let step = 0.05;
    for roll_p in [6.5, 3.25] {
        let px4 = Px4Params {
            mc_att_p: V3::new(roll_p, 6.5, 2.8),
            ..Px4Params::default()
        };
        let (roll, dt) = px4_roll_step(px4, step, 2.0);
        let t63 = rise_time(&roll, step, 1.0 - (-1.0f64).exp(), dt);
        let tau = 1.0 / roll_p;
        assert!(
            t63 > 0.85 * tau && t63 < tau + 0.05,
            "MC_ROLL_P = {roll_p}: 63 % after {t63:.3} s, 1/P = {tau:.3} s"
        );
        // Settles on the setpoint (the rate integral, charged during the rise, bleeds off
        // over seconds: within 1 % after 2 s).
        let last = *roll.last().unwrap();
        assert!((last - step).abs() < 0.01 * step, "{last}");
        let overshoot = roll.iter().cloned().fold(f64::MIN, f64::max) / step - 1.0;
        assert!(overshoot < 0.1, "overshoot {overshoot}");
    }
}

#[test]
fn px4_rate_integrator_cancels_a_constant_torque_within_its_limit() {
    for (rate_i, holds) in [(Px4Params::default().mc_rate_i, true), (V3::zeros(), false)] {
        let px4 = Px4Params {
            mc_rate_i: rate_i,
            ..Px4Params::default()
        };
        let p = params(Controller::Px4);
        let dt = 1.0 / p.rate_hz;
        let mut ap = Px4::with_parameters(p.clone(), px4, Setpoint::default());
        let mut body = Body::level();
        ap.set_trim(-dt, &body.measurement(), &Vector4::zeros());
        let (hover, level) = (p.hover_thrust(), UnitQuaternion::identity());
        let disturbance = V3::new(0.8, 0.0, 0.0);
        for k in 0..(20.0 / dt) as usize {
            let out = *ap.update_attitude(k as f64 * dt, &body.measurement(), level, hover);
            for _ in 0..SUB {
                body.step(&p, &out, disturbance, dt / SUB as f64);
            }
        }
        let roll = body.q.euler_angles().0;
        if holds {
            // Zero steady-state rate and attitude error: the integral holds the torque.
            assert!(
                roll.abs() < 1e-5 && body.w.norm() < 1e-6,
                "roll {roll}, rate {}",
                body.w
            );
            let held = ap.rate_integral().x * ap.unit_torque().x;
            assert!(
                (held + disturbance.x).abs() < 1e-3,
                "integral holds {held} N·m"
            );
        } else {
            // P alone leaves a standing error: torque / (P gain · MC_ROLL_P), in normalised units.
            let (gain_p, _, _) = ap.rate_gains();
            let expected = disturbance.x / (ap.unit_torque().x * gain_p.x * 6.5);
            assert!(
                (roll - expected).abs() < 0.05 * expected.abs(),
                "roll {roll}, expected {expected}"
            );
        }
    }
    // Beyond MC_RR_INT_LIM the integral stops at its limit.
    let p = params(Controller::Px4);
    let dt = 1.0 / p.rate_hz;
    let mut ap = Px4::new(p.clone(), Setpoint::default());
    let mut body = Body::level();
    ap.set_trim(-dt, &body.measurement(), &Vector4::zeros());
    let big = V3::new(0.5 * ap.unit_torque().x, 0.0, 0.0);
    for k in 0..(10.0 / dt) as usize {
        let out = *ap.update_attitude(
            k as f64 * dt,
            &body.measurement(),
            UnitQuaternion::identity(),
            p.hover_thrust(),
        );
        for _ in 0..SUB {
            body.step(&p, &out, big, dt / SUB as f64);
        }
    }
    assert!(
        (ap.rate_integral().x + Px4Params::default().mc_rate_int_lim.x).abs() < 1e-12,
        "{}",
        ap.rate_integral()
    );
}

#[test]
fn px4_position_step_follows_the_linear_cascade_of_its_gains() {
    // Position P to velocity, velocity PID (D on acceleration) to acceleration: along x,
    // (1 + D) x''' + P_v x'' + (P_v P_x + I) x' + I P_x x = (P_v s + I) P_x x_sp.
    let d = Px4Params::default();
    let (px, pv, iv, dv) = (
        d.mpc_xy_p,
        d.mpc_xy_vel_p_acc,
        d.mpc_xy_vel_i_acc,
        d.mpc_xy_vel_d_acc,
    );
    let p = params(Controller::Px4);
    let dt = 1.0 / p.rate_hz;
    let step = 0.2;
    let sp = Setpoint {
        position: V3::new(step, 0.0, 0.0),
        yaw: 0.0,
    };
    let mut ap = Px4::new(p.clone(), sp);
    let mut body = Body::level();
    ap.set_trim(-dt, &body.measurement(), &Vector4::zeros());
    // The linear model, integrated alongside.
    let (mut x, mut v, mut int) = (0.0f64, 0.0f64, 0.0f64);
    let mut worst = 0.0f64;
    for k in 0..(8.0 / dt) as usize {
        let out = *ap.update(k as f64 * dt, &body.measurement());
        for _ in 0..SUB {
            body.step(&p, &out, V3::zeros(), dt / SUB as f64);
            let h = dt / SUB as f64;
            let vel_err = px * (step - x) - v;
            let a = (pv * vel_err + int) / (1.0 + dv);
            int += iv * vel_err * h;
            v += a * h;
            x += v * h;
        }
        worst = worst.max((body.p.x - x).abs());
    }
    assert!(
        worst < 0.1 * step,
        "worst difference from the linear cascade {worst} m"
    );
    assert!((body.p.x - step).abs() < 0.01 * step, "{}", body.p.x);
    assert!(body.p.yz().norm() < 1e-3 * step);
}

/// Roll of the ArduPilot cascade after a roll step.
fn ardupilot_roll_step(
    ap_params: ArduPilotParams,
    step_rad: f64,
    seconds: f64,
) -> (Vec<f64>, Vec<f64>, f64) {
    let p = params(Controller::ArduPilot);
    let dt = 1.0 / p.rate_hz;
    let mut ap = ArduPilot::with_parameters(p.clone(), ap_params, Setpoint::default());
    let mut body = Body::level();
    ap.set_trim(-dt, &body.measurement(), &Vector4::zeros());
    let (mut roll, mut target) = (Vec::new(), Vec::new());
    for k in 0..(seconds / dt) as usize {
        let out = *ap.update_attitude(
            k as f64 * dt,
            &body.measurement(),
            step_rad,
            0.0,
            p.hover_thrust(),
        );
        for _ in 0..SUB {
            body.step(&p, &out, V3::zeros(), dt / SUB as f64);
        }
        roll.push(body.q.euler_angles().0);
        target.push(ap.attitude_target().euler_angles().0);
    }
    (roll, target, dt)
}

#[test]
fn ardupilot_attitude_step_is_shaped_by_atc_input_tc() {
    // A small step stays in the square-root controller's linear zone: the target attitude
    // moves as a first-order lag of time constant ATC_INPUT_TC (its start smoothed by the
    // acceleration limit), and the body follows the target closely (rate feed-forward).
    let step = 0.05;
    for tc in [0.15, 0.3] {
        let ap = ArduPilotParams {
            atc_input_tc: tc,
            ..ArduPilotParams::default()
        };
        let (roll, target, dt) = ardupilot_roll_step(ap, step, 3.0);
        let t63_target = rise_time(&target, step, 1.0 - (-1.0f64).exp(), dt);
        assert!(
            t63_target >= tc && t63_target < tc + 0.03,
            "ATC_INPUT_TC = {tc}: target 63 % after {t63_target:.3} s"
        );
        let t63 = rise_time(&roll, step, 1.0 - (-1.0f64).exp(), dt);
        assert!(
            (t63 - t63_target).abs() < 0.05,
            "body 63 % after {t63:.3} s, target after {t63_target:.3} s"
        );
        let last = *roll.last().unwrap();
        assert!((last - step).abs() < 0.01 * step, "{last}");
    }
}

#[test]
fn ardupilot_rate_integrator_cancels_a_constant_torque() {
    let p = params(Controller::ArduPilot);
    let dt = 1.0 / p.rate_hz;
    for (rate_i, holds) in [
        (ArduPilotParams::default().atc_rat_i, true),
        (V3::zeros(), false),
    ] {
        let params_ap = ArduPilotParams {
            atc_rat_i: rate_i,
            ..ArduPilotParams::default()
        };
        let mut ap = ArduPilot::with_parameters(p.clone(), params_ap, Setpoint::default());
        let mut body = Body::level();
        ap.set_trim(-dt, &body.measurement(), &Vector4::zeros());
        let disturbance = V3::new(0.0, 0.8, 0.0);
        for k in 0..(30.0 / dt) as usize {
            let out = *ap.update_attitude(
                k as f64 * dt,
                &body.measurement(),
                0.0,
                0.0,
                p.hover_thrust(),
            );
            for _ in 0..SUB {
                body.step(&p, &out, disturbance, dt / SUB as f64);
            }
        }
        let pitch = body.q.euler_angles().1;
        if holds {
            assert!(
                pitch.abs() < 1e-4 && body.w.norm() < 1e-5,
                "pitch {pitch}, rate {}",
                body.w
            );
            let held = ap.rate_integral().y * ap.unit_torque().y;
            assert!(
                (held + disturbance.y).abs() < 1e-3,
                "integral holds {held} N·m"
            );
        } else {
            assert!(pitch.abs() > 1e-3, "pitch {pitch}");
        }
    }
}
