//! ArduPilot Copter's cascade with its default parameters, as its source writes it, all at the
//! main loop rate (`SCHED_LOOP_RATE` = 400 Hz):
//! - `AC_PosControl`: horizontal position through the square-root controller
//!   (`sqrt_controller`, `PSC_POSXY_P`, acceleration limit `WPNAV_ACCEL`) to a velocity
//!   target; `AC_PID_2D` on velocity (`PSC_VELXY_P`, `_I`, `_D`, `_IMAX`, error and derivative
//!   filters `_FLTE`, `_FLTD`; the integrator may not grow along a limited direction) to an
//!   acceleration target, limited to the lean angle `ANGLE_MAX` and turned into roll and pitch
//!   targets (`accel_to_lean_angles`); vertical position (`PSC_POSZ_P`, `WPNAV_ACCEL_Z`) to a
//!   climb rate, P on climb rate (`PSC_VELZ_P`) to a vertical acceleration, `AC_PID` on the
//!   measured acceleration (`PSC_ACCZ_P`, `_I`, `_IMAX`, `_FLTE`, in cm/s² in, permille of
//!   throttle out) plus the hover throttle (`MOT_THST_HOVER`), boosted by 1 / cos(tilt) and
//!   low-passed at 2 Hz as the motors' throttle filter does;
//! - `AC_AttitudeControl::input_euler_angle_roll_pitch_yaw` with `ATC_RATE_FF_ENAB` = 1: input
//!   shaping — a target attitude that moves toward the demanded angles at the rate of a
//!   square-root controller with gain 1 / `ATC_INPUT_TC` and acceleration `ATC_ACCEL_{R,P,Y}_MAX`,
//!   its rate fed forward — and `attitude_controller_run_quat`: the error to that target
//!   (`thrust_heading_rotation_angles`) through `sqrt_controller` (`ATC_ANG_{RLL,PIT,YAW}_P`, half the acceleration limit) plus
//!   the target's rate;
//! - `AC_PID` rate loops (`ATC_RAT_{RLL,PIT,YAW}_P`, `_I`, `_D`, `_IMAX`, `_FF`, target, error
//!   and derivative filters `_FLTT`, `_FLTE`, `_FLTD`; D on the filtered error; the integrator
//!   only shrinks while the mixer reports the axis limited) on the gyro low-passed at
//!   `INS_GYRO_FILTER`.
//!
//! Allocation: the shared mixer (roll and pitch first, collective shifted, yaw with what is
//! left), close to `AP_MotorsMatrix::output_armed_stabilizing` except its reserved yaw
//! headroom (`MOT_YAW_HEADROOM`), which a hover never reaches. The normalised torque becomes
//! physical torque through the frame's authority and the rate gains are scaled to the frame
//! (`gain_scale`).

use autopilot_params::ardupilot as table;
use nalgebra::{UnitQuaternion, Vector2, Vector4};

use super::filter::{Butterworth2, LowPass};
use super::gain_scale::{Normalisation, rate_gain_scale, unit_torque_nm};
use super::{AutopilotParams, Measurement, Mixer, Output, Setpoint, Shortfall};
use crate::arm::V3;

/// `SCHED_LOOP_RATE`, Hz.
pub const LOOP_HZ: f64 = 400.0;

/// ArduPilot Copter 4.x default parameters, SI units (angles in rad, cm → m).
#[derive(Debug, Clone, PartialEq)]
pub struct ArduPilotParams {
    pub psc_posxy_p: f64,
    /// `WPNAV_ACCEL` (250 cm/s²), the horizontal limit of the position loop, m/s².
    pub wpnav_accel: f64,
    pub psc_velxy_p: f64,
    pub psc_velxy_i: f64,
    pub psc_velxy_d: f64,
    /// `PSC_VELXY_IMAX` (1000 cm/s²), m/s².
    pub psc_velxy_imax: f64,
    pub psc_velxy_flte_hz: f64,
    pub psc_velxy_fltd_hz: f64,
    pub psc_posz_p: f64,
    /// `WPNAV_ACCEL_Z` (100 cm/s²), m/s².
    pub wpnav_accel_z: f64,
    pub psc_velz_p: f64,
    pub psc_velz_flte_hz: f64,
    /// `PSC_ACCZ_*`: on cm/s², output in permille of throttle.
    pub psc_accz_p: f64,
    pub psc_accz_i: f64,
    pub psc_accz_imax: f64,
    pub psc_accz_flte_hz: f64,
    /// The throttle filter `AC_PosControl` sets on the motors, Hz.
    pub throttle_cutoff_hz: f64,
    pub angle_max_rad: f64,
    pub atc_input_tc: f64,
    /// `ATC_ACCEL_R_MAX`, `_P_MAX`, `_Y_MAX` (110000, 110000, 27000 cdeg/s²), rad/s².
    pub atc_accel_max: V3,
    /// `ATC_ANG_RLL_P`, `ATC_ANG_PIT_P`, `ATC_ANG_YAW_P`.
    pub atc_ang_p: V3,
    pub atc_rat_p: V3,
    pub atc_rat_i: V3,
    pub atc_rat_d: V3,
    pub atc_rat_ff: V3,
    pub atc_rat_imax: V3,
    pub atc_rat_fltt_hz: V3,
    pub atc_rat_flte_hz: V3,
    pub atc_rat_fltd_hz: V3,
    /// `INS_GYRO_FILTER`, Hz.
    pub ins_gyro_filter_hz: f64,
}

impl Default for ArduPilotParams {
    fn default() -> Self {
        let cdeg = |x: f64| (x / 100.0).to_radians();
        ArduPilotParams {
            psc_posxy_p: table::PSC_POSXY_P.default,
            wpnav_accel: 2.5,
            psc_velxy_p: table::PSC_VELXY_P.default,
            psc_velxy_i: 1.0,
            psc_velxy_d: 0.5,
            psc_velxy_imax: 10.0,
            psc_velxy_flte_hz: 5.0,
            psc_velxy_fltd_hz: 5.0,
            psc_posz_p: 1.0,
            wpnav_accel_z: 1.0,
            psc_velz_p: 5.0,
            psc_velz_flte_hz: 5.0,
            psc_accz_p: 0.5,
            psc_accz_i: 1.0,
            psc_accz_imax: 800.0,
            psc_accz_flte_hz: 20.0,
            throttle_cutoff_hz: 2.0,
            angle_max_rad: cdeg(3000.0),
            atc_input_tc: 0.15,
            atc_accel_max: V3::new(cdeg(110000.0), cdeg(110000.0), cdeg(27000.0)),
            atc_ang_p: V3::new(4.5, 4.5, 4.5),
            atc_rat_p: V3::new(0.135, 0.135, 0.18),
            atc_rat_i: V3::new(
                table::ATC_RAT_RLL_I.default,
                table::ATC_RAT_PIT_I.default,
                table::ATC_RAT_YAW_I.default,
            ),
            atc_rat_d: V3::new(0.0036, 0.0036, 0.0),
            atc_rat_ff: V3::zeros(),
            atc_rat_imax: V3::new(
                table::ATC_RAT_RLL_IMAX.default,
                table::ATC_RAT_PIT_IMAX.default,
                table::ATC_RAT_YAW_IMAX.default,
            ),
            atc_rat_fltt_hz: V3::new(20.0, 20.0, 20.0),
            atc_rat_flte_hz: V3::new(0.0, 0.0, 2.5),
            atc_rat_fltd_hz: V3::new(20.0, 20.0, 0.0),
            ins_gyro_filter_hz: 20.0,
        }
    }
}

/// Centidegrees per radian: ArduPilot stores angles in centidegrees.
const CDEG: f64 = 18000.0 / std::f64::consts::PI;

impl ArduPilotParams {
    /// Every parameter under ArduPilot's name: the field, and ArduPilot's units per SI unit.
    fn table(&mut self) -> Vec<(&'static str, &mut f64, f64)> {
        let mut table = vec![
            (table::PSC_POSXY_P.name, &mut self.psc_posxy_p, 1.0),
            ("WPNAV_ACCEL", &mut self.wpnav_accel, 100.0),
            (table::PSC_VELXY_P.name, &mut self.psc_velxy_p, 1.0),
            ("PSC_VELXY_I", &mut self.psc_velxy_i, 1.0),
            ("PSC_VELXY_D", &mut self.psc_velxy_d, 1.0),
            ("PSC_VELXY_IMAX", &mut self.psc_velxy_imax, 100.0),
            ("PSC_VELXY_FLTE", &mut self.psc_velxy_flte_hz, 1.0),
            ("PSC_VELXY_FLTD", &mut self.psc_velxy_fltd_hz, 1.0),
            ("PSC_POSZ_P", &mut self.psc_posz_p, 1.0),
            ("WPNAV_ACCEL_Z", &mut self.wpnav_accel_z, 100.0),
            ("PSC_VELZ_P", &mut self.psc_velz_p, 1.0),
            ("PSC_VELZ_FLTE", &mut self.psc_velz_flte_hz, 1.0),
            ("PSC_ACCZ_P", &mut self.psc_accz_p, 1.0),
            ("PSC_ACCZ_I", &mut self.psc_accz_i, 1.0),
            ("PSC_ACCZ_IMAX", &mut self.psc_accz_imax, 1.0),
            ("PSC_ACCZ_FLTE", &mut self.psc_accz_flte_hz, 1.0),
            ("ANGLE_MAX", &mut self.angle_max_rad, CDEG),
            ("ATC_INPUT_TC", &mut self.atc_input_tc, 1.0),
            ("INS_GYRO_FILTER", &mut self.ins_gyro_filter_hz, 1.0),
        ];
        let accel_names = ["ATC_ACCEL_R_MAX", "ATC_ACCEL_P_MAX", "ATC_ACCEL_Y_MAX"];
        let names: [[&'static str; 3]; 9] = [
            ["ATC_ANG_RLL_P", "ATC_ANG_PIT_P", "ATC_ANG_YAW_P"],
            ["ATC_RAT_RLL_P", "ATC_RAT_PIT_P", "ATC_RAT_YAW_P"],
            [
                table::ATC_RAT_RLL_I.name,
                table::ATC_RAT_PIT_I.name,
                table::ATC_RAT_YAW_I.name,
            ],
            ["ATC_RAT_RLL_D", "ATC_RAT_PIT_D", "ATC_RAT_YAW_D"],
            ["ATC_RAT_RLL_FF", "ATC_RAT_PIT_FF", "ATC_RAT_YAW_FF"],
            [
                table::ATC_RAT_RLL_IMAX.name,
                table::ATC_RAT_PIT_IMAX.name,
                table::ATC_RAT_YAW_IMAX.name,
            ],
            ["ATC_RAT_RLL_FLTT", "ATC_RAT_PIT_FLTT", "ATC_RAT_YAW_FLTT"],
            ["ATC_RAT_RLL_FLTE", "ATC_RAT_PIT_FLTE", "ATC_RAT_YAW_FLTE"],
            ["ATC_RAT_RLL_FLTD", "ATC_RAT_PIT_FLTD", "ATC_RAT_YAW_FLTD"],
        ];
        let vectors = [
            &mut self.atc_ang_p,
            &mut self.atc_rat_p,
            &mut self.atc_rat_i,
            &mut self.atc_rat_d,
            &mut self.atc_rat_ff,
            &mut self.atc_rat_imax,
            &mut self.atc_rat_fltt_hz,
            &mut self.atc_rat_flte_hz,
            &mut self.atc_rat_fltd_hz,
        ];
        for (v, axis_names) in vectors.into_iter().zip(names) {
            for (field, name) in v.iter_mut().zip(axis_names) {
                table.push((name, field, 1.0));
            }
        }
        for (field, name) in self.atc_accel_max.iter_mut().zip(accel_names) {
            table.push((name, field, CDEG));
        }
        table
    }

    /// Every parameter with its value, ArduPilot's names and units.
    pub fn named(&self) -> Vec<(&'static str, f64)> {
        super::named_values(self.clone().table())
    }

    /// Sets the parameter ArduPilot calls `name` to `value` in ArduPilot's units.
    pub fn set(&mut self, name: &str, value: f64) -> Result<(), String> {
        super::set_named(self.table(), "ArduPilot", name, value)
    }
}

/// `sqrt_controller`: P near zero error, square-root (constant deceleration) beyond
/// `second_ord_lim / p²`, and no step past zero within `dt`.
pub fn sqrt_controller(error: f64, p: f64, second_ord_lim: f64, dt: f64) -> f64 {
    let rate = if second_ord_lim <= 0.0 {
        error * p
    } else if p == 0.0 {
        error.signum() * (2.0 * second_ord_lim * error.abs()).sqrt()
    } else {
        let linear = second_ord_lim / (p * p);
        if error.abs() > linear {
            error.signum() * (2.0 * second_ord_lim * (error.abs() - linear / 2.0)).sqrt()
        } else {
            error * p
        }
    };
    if dt > 0.0 {
        rate.clamp(-error.abs() / dt, error.abs() / dt)
    } else {
        rate
    }
}

/// `AC_PID` on three axes (or one): filtered target and error, derivative of the error,
/// an integrator limited to `imax` that only shrinks while `limit` is set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pid {
    pub kp: V3,
    pub ki: V3,
    pub kd: V3,
    pub kff: V3,
    pub imax: V3,
    pub fltt_hz: V3,
    pub flte_hz: V3,
    pub fltd_hz: V3,
    target: V3,
    error: V3,
    derivative: V3,
    pub integrator: V3,
    reset: bool,
}

impl Pid {
    #[allow(clippy::too_many_arguments)]
    fn new(
        kp: V3,
        ki: V3,
        kd: V3,
        kff: V3,
        imax: V3,
        fltt_hz: V3,
        flte_hz: V3,
        fltd_hz: V3,
    ) -> Pid {
        Pid {
            kp,
            ki,
            kd,
            kff,
            imax,
            fltt_hz,
            flte_hz,
            fltd_hz,
            target: V3::zeros(),
            error: V3::zeros(),
            derivative: V3::zeros(),
            integrator: V3::zeros(),
            reset: true,
        }
    }

    /// `update_all`: P + I + D (the feed-forward is added by the caller, `get_ff`).
    fn update(&mut self, target: &V3, measurement: &V3, dt: f64, limit: [bool; 3]) -> V3 {
        if !(target
            .iter()
            .chain(measurement.iter())
            .all(|x| x.is_finite()))
        {
            return V3::zeros();
        }
        if self.reset {
            self.reset = false;
            self.target = *target;
            self.error = target - measurement;
            self.derivative = V3::zeros();
        } else {
            let error_last = self.error;
            for i in 0..3 {
                self.target[i] +=
                    LowPass::alpha(self.fltt_hz[i], dt) * (target[i] - self.target[i]);
                self.error[i] += LowPass::alpha(self.flte_hz[i], dt)
                    * ((self.target[i] - measurement[i]) - self.error[i]);
                if dt > 0.0 {
                    let d = (self.error[i] - error_last[i]) / dt;
                    self.derivative[i] +=
                        LowPass::alpha(self.fltd_hz[i], dt) * (d - self.derivative[i]);
                }
            }
        }
        for (i, limited) in limit.into_iter().enumerate() {
            if self.ki[i] != 0.0 && dt > 0.0 {
                let shrinking = (self.integrator[i] > 0.0 && self.error[i] < 0.0)
                    || (self.integrator[i] < 0.0 && self.error[i] > 0.0);
                if !limited || shrinking {
                    self.integrator[i] = (self.integrator[i] + self.error[i] * self.ki[i] * dt)
                        .clamp(-self.imax[i], self.imax[i]);
                }
            } else {
                self.integrator[i] = 0.0;
            }
        }
        self.error.component_mul(&self.kp)
            + self.integrator
            + self.derivative.component_mul(&self.kd)
    }

    fn ff(&self) -> V3 {
        self.target.component_mul(&self.kff)
    }

    /// At rest on `value` with integrator `integrator`.
    fn settle(&mut self, value: &V3, integrator: V3) {
        self.target = *value;
        self.error = V3::zeros();
        self.derivative = V3::zeros();
        self.integrator = integrator;
        self.reset = false;
    }
}

#[derive(Debug, Clone)]
struct State {
    last_t: Option<f64>,
    /// `AC_PID_2D` of the horizontal velocity (z unused).
    vel_xy: Pid,
    /// Climb-rate P with its error filter (x used).
    vel_z: Pid,
    /// Vertical acceleration PID, cm/s² → permille (x used).
    accel_z: Pid,
    throttle: LowPass,
    /// The shaped attitude target and its Euler-rate target.
    attitude_target: UnitQuaternion<f64>,
    euler_rate_target: V3,
    gyro_lpf: Butterworth2,
    rate: Pid,
    shortfall: Shortfall,
    throttle_limited: bool,
}

#[derive(Debug, Clone)]
pub struct ArduPilot {
    params: AutopilotParams,
    ap: ArduPilotParams,
    setpoint: Setpoint,
    unit_torque: V3,
    mixer: Mixer,
    state: State,
    output: Output,
}

impl ArduPilot {
    /// The cascade with the parameters `params.ardupilot`.
    pub fn new(params: AutopilotParams, setpoint: Setpoint) -> ArduPilot {
        let ap = params.ardupilot.clone();
        ArduPilot::with_parameters(params, ap, setpoint)
    }

    pub fn with_parameters(
        params: AutopilotParams,
        ap: ArduPilotParams,
        setpoint: Setpoint,
    ) -> ArduPilot {
        let frame = params.frame();
        let scale = rate_gain_scale(&frame, Normalisation::ArduPilot);
        let one = |x: f64| V3::new(x, x, 0.0);
        let z = |x: f64| V3::new(x, 0.0, 0.0);
        let state = State {
            last_t: None,
            vel_xy: Pid::new(
                one(ap.psc_velxy_p),
                one(ap.psc_velxy_i),
                one(ap.psc_velxy_d),
                V3::zeros(),
                one(ap.psc_velxy_imax),
                V3::zeros(),
                one(ap.psc_velxy_flte_hz),
                one(ap.psc_velxy_fltd_hz),
            ),
            vel_z: Pid::new(
                z(ap.psc_velz_p),
                V3::zeros(),
                V3::zeros(),
                V3::zeros(),
                V3::zeros(),
                V3::zeros(),
                z(ap.psc_velz_flte_hz),
                V3::zeros(),
            ),
            accel_z: Pid::new(
                z(ap.psc_accz_p),
                z(ap.psc_accz_i),
                V3::zeros(),
                V3::zeros(),
                z(ap.psc_accz_imax),
                V3::zeros(),
                z(ap.psc_accz_flte_hz),
                V3::zeros(),
            ),
            throttle: LowPass::new(ap.throttle_cutoff_hz),
            attitude_target: UnitQuaternion::from_euler_angles(0.0, 0.0, setpoint.yaw),
            euler_rate_target: V3::zeros(),
            gyro_lpf: Butterworth2::new(LOOP_HZ, ap.ins_gyro_filter_hz),
            rate: Pid::new(
                ap.atc_rat_p.component_mul(&scale),
                ap.atc_rat_i.component_mul(&scale),
                ap.atc_rat_d.component_mul(&scale),
                ap.atc_rat_ff.component_mul(&scale),
                ap.atc_rat_imax,
                ap.atc_rat_fltt_hz,
                ap.atc_rat_flte_hz,
                ap.atc_rat_fltd_hz,
            ),
            shortfall: Shortfall::default(),
            throttle_limited: false,
        };
        ArduPilot {
            unit_torque: unit_torque_nm(&frame, Normalisation::ArduPilot),
            mixer: Mixer::new(&params.rotors),
            params,
            ap,
            setpoint,
            state,
            output: Output::default(),
        }
    }

    pub fn params(&self) -> &AutopilotParams {
        &self.params
    }
    pub fn ardupilot_params(&self) -> &ArduPilotParams {
        &self.ap
    }
    pub fn setpoint(&self) -> &Setpoint {
        &self.setpoint
    }
    pub fn output(&self) -> &Output {
        &self.output
    }
    /// The rate integrators, normalised torque.
    pub fn rate_integral(&self) -> V3 {
        self.state.rate.integrator
    }
    /// The shaped attitude target.
    pub fn attitude_target(&self) -> UnitQuaternion<f64> {
        self.state.attitude_target
    }
    /// Physical torque per unit normalised torque on this frame, N·m.
    pub fn unit_torque(&self) -> V3 {
        self.unit_torque
    }
    /// The rate gains flown `(P, I, D)`, after scaling to the frame.
    pub fn rate_gains(&self) -> (V3, V3, V3) {
        (self.state.rate.kp, self.state.rate.ki, self.state.rate.kd)
    }

    /// `update_xy_controller` and `accel_to_lean_angles`: roll and pitch targets.
    fn lean_angles(&mut self, m: &Measurement, dt: f64) -> (f64, f64) {
        let ap = &self.ap;
        let g = self.params.gravity;
        let err = (self.setpoint.position - m.position).xy();
        let len = err.norm();
        let vel_target = if len > 0.0 {
            err * (sqrt_controller(len, ap.psc_posxy_p, ap.wpnav_accel, dt) / len)
        } else {
            Vector2::zeros()
        };
        let accel_max = g * ap.angle_max_rad.tan();
        let target = V3::new(vel_target.x, vel_target.y, 0.0);
        let meas = V3::new(m.velocity.x, m.velocity.y, 0.0);
        let mut accel = self
            .state
            .vel_xy
            .update(&target, &meas, dt, [false; 3])
            .xy();
        if accel.norm() > accel_max {
            accel *= accel_max / accel.norm();
        }
        let yaw = m.attitude.euler_angles().2;
        let forward = accel.x * yaw.cos() + accel.y * yaw.sin();
        let right = -accel.x * yaw.sin() + accel.y * yaw.cos();
        let pitch = (-forward / g).atan();
        let roll = (right * pitch.cos() / g).atan();
        (roll, pitch)
    }

    /// `update_z_controller`: the throttle (before boost and filter).
    fn throttle_in(&mut self, m: &Measurement, dt: f64) -> f64 {
        let ap = &self.ap;
        let alt_err = -(self.setpoint.position.z - m.position.z);
        let climb_target = sqrt_controller(alt_err, ap.psc_posz_p, ap.wpnav_accel_z, dt);
        let climb = -m.velocity.z;
        let accel_target = self
            .state
            .vel_z
            .update(
                &V3::new(climb_target, 0.0, 0.0),
                &V3::new(climb, 0.0, 0.0),
                dt,
                [false; 3],
            )
            .x;
        let accel_up = -m.accel.z;
        let limited = self.state.throttle_limited;
        let out = self.state.accel_z.update(
            &V3::new(100.0 * accel_target, 0.0, 0.0),
            &V3::new(100.0 * accel_up, 0.0, 0.0),
            dt,
            [limited; 3],
        );
        out.x * 0.001 + self.params.hover_thrust()
    }

    /// `input_euler_angle_roll_pitch_yaw` with rate feed-forward: advances the shaped target
    /// and returns the body rate target.
    fn attitude(&mut self, m: &Measurement, roll: f64, pitch: f64, dt: f64) -> V3 {
        let ap = &self.ap;
        let (tr, tp, ty) = self.state.attitude_target.euler_angles();
        let demanded = V3::new(roll, pitch, self.setpoint.yaw);
        let current = V3::new(tr, tp, ty);
        let tc = ap.atc_input_tc.max(0.01);
        let mut euler_rate = self.state.euler_rate_target;
        for i in 0..3 {
            let err = wrap_pi(demanded[i] - current[i]);
            let desired = sqrt_controller(err, 1.0 / tc, ap.atc_accel_max[i], dt);
            let step = ap.atc_accel_max[i] * dt;
            euler_rate[i] = desired.clamp(euler_rate[i] - step, euler_rate[i] + step);
        }
        self.state.euler_rate_target = euler_rate;
        let ang_vel_target = euler_rate_to_ang_vel(tr, tp, &euler_rate);
        // attitude_controller_run_quat
        let q = m.attitude;
        let (error, target) = thrust_heading_rotation_angles(
            &self.state.attitude_target,
            &q,
            120f64.to_radians() / ap.atc_ang_p.z,
        );
        self.state.attitude_target = target;
        let rp_min = 40f64.to_radians();
        let rp_max = 720f64.to_radians();
        let accel_limit = V3::new(
            (ap.atc_accel_max.x / 2.0).clamp(rp_min, rp_max),
            (ap.atc_accel_max.y / 2.0).clamp(rp_min, rp_max),
            (ap.atc_accel_max.z / 2.0).clamp(10f64.to_radians(), 120f64.to_radians()),
        );
        let correction =
            V3::from_fn(|i, _| sqrt_controller(error[i], ap.atc_ang_p[i], accel_limit[i], dt));
        let feed_forward = (q.inverse() * target) * ang_vel_target;
        let rate_target = correction + feed_forward;
        let step = UnitQuaternion::from_scaled_axis(ang_vel_target * dt);
        self.state.attitude_target = UnitQuaternion::new_normalize((target * step).into_inner());
        rate_target
    }

    fn allocate(&self, throttle: f64, torque: &V3) -> Output {
        let thrust = throttle.max(0.0) * self.params.max_collective_n();
        self.mixer
            .allocate(thrust, &torque.component_mul(&self.unit_torque))
    }

    /// One main-loop update at `t`.
    pub fn update(&mut self, t: f64, m: &Measurement) -> &Output {
        let dt = self.state.last_t.map_or(0.0, |last| t - last).max(0.0);
        let (roll, pitch) = self.lean_angles(m, dt);
        let throttle = self.throttle_in(m, dt);
        let rate_target = self.attitude(m, roll, pitch, dt);
        self.finish(t, m, rate_target, throttle, dt)
    }

    /// The throttle boost and filter, the rate loop, the mixer.
    fn finish(
        &mut self,
        t: f64,
        m: &Measurement,
        rate_target: V3,
        throttle: f64,
        dt: f64,
    ) -> &Output {
        let (r, p, _) = m.attitude.euler_angles();
        let boosted = throttle / (r.cos() * p.cos()).clamp(0.1, 1.0);
        let throttle = self.state.throttle.apply(V3::new(boosted, 0.0, 0.0), dt).x;
        let gyro = self.state.gyro_lpf.apply(m.gyro);
        let limit = [0, 1, 2].map(|i| self.state.shortfall.any(i));
        let torque = self.state.rate.update(&rate_target, &gyro, dt, limit) + self.state.rate.ff();
        self.output = self.allocate(throttle, &torque);
        self.state.shortfall = Shortfall::of(&self.params.rotors, &self.output);
        self.state.throttle_limited = self.output.saturated;
        self.state.last_t = Some(t);
        &self.output
    }

    /// The attitude and rate loops only, toward Euler angles `(roll, pitch)` at the setpoint's
    /// yaw with `throttle`: Copter's stabilised flight.
    pub fn update_attitude(
        &mut self,
        t: f64,
        m: &Measurement,
        roll: f64,
        pitch: f64,
        throttle: f64,
    ) -> &Output {
        let dt = self.state.last_t.map_or(0.0, |last| t - last).max(0.0);
        let rate_target = self.attitude(m, roll, pitch, dt);
        self.finish(t, m, rate_target, throttle, dt)
    }

    /// `x[0]` the vertical acceleration integrator (permille), `x[1..4]` the rate integrators.
    pub fn steady_output(&self, m: &Measurement, x: &Vector4<f64>) -> Output {
        let throttle = x[0] * 0.001 + self.params.hover_thrust();
        let (r, p, _) = m.attitude.euler_angles();
        let throttle = throttle / (r.cos() * p.cos()).clamp(0.1, 1.0);
        let target = UnitQuaternion::from_euler_angles(0.0, 0.0, self.setpoint.yaw);
        let error = (m.attitude.inverse() * target).scaled_axis();
        let rate_target = error.component_mul(&self.ap.atc_ang_p);
        let torque =
            (rate_target - m.gyro).component_mul(&self.state.rate.kp) + V3::new(x[1], x[2], x[3]);
        self.allocate(throttle, &torque)
    }

    pub fn set_trim(&mut self, t: f64, m: &Measurement, x: &Vector4<f64>) {
        let s = &mut self.state;
        s.last_t = Some(t);
        s.vel_xy.settle(&V3::zeros(), V3::zeros());
        s.vel_z.settle(&V3::zeros(), V3::zeros());
        s.accel_z.settle(&V3::zeros(), V3::new(x[0], 0.0, 0.0));
        s.attitude_target = UnitQuaternion::from_euler_angles(0.0, 0.0, self.setpoint.yaw);
        s.euler_rate_target = V3::zeros();
        s.gyro_lpf.reset(m.gyro);
        s.rate.settle(&V3::zeros(), V3::new(x[1], x[2], x[3]));
        s.shortfall = Shortfall::default();
        s.throttle_limited = false;
        self.output = self.steady_output(m, x);
        let (r, p, _) = m.attitude.euler_angles();
        self.state.throttle.value = V3::new(
            (x[0] * 0.001 + self.params.hover_thrust()) / (r.cos() * p.cos()).clamp(0.1, 1.0),
            0.0,
            0.0,
        );
    }
}

/// `thrust_heading_rotation_angles`: the error as the rotation that brings the body's thrust
/// vector onto the target's (x, y) and the heading rotation left after it (z). A heading error
/// beyond `yaw_error_max` (`AC_ATTITUDE_ACCEL_Y_CONTROLLER_MAX_RADSS / ATC_ANG_YAW_P`) is
/// limited and the target moved to the body's heading plus that limit, so a yaw the rotors
/// cannot hold drags the target along instead of tilting the thrust.
fn thrust_heading_rotation_angles(
    target: &UnitQuaternion<f64>,
    body: &UnitQuaternion<f64>,
    yaw_error_max: f64,
) -> (V3, UnitQuaternion<f64>) {
    let up = V3::new(0.0, 0.0, -1.0);
    let target_thrust = target * up;
    let body_thrust = body * up;
    let cross = body_thrust.cross(&target_thrust);
    let angle = body_thrust.dot(&target_thrust).clamp(-1.0, 1.0).acos();
    let axis_ned = if cross.norm() == 0.0 || angle == 0.0 {
        up
    } else {
        cross.normalize()
    };
    let axis_body = body.inverse() * axis_ned;
    let thrust_correction =
        UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(axis_body), angle);
    let rotation = thrust_correction.scaled_axis();
    let heading = thrust_correction.inverse() * body.inverse() * target;
    let mut error = V3::new(rotation.x, rotation.y, heading.scaled_axis().z);
    let mut target = *target;
    if error.z.abs() > yaw_error_max {
        error.z = wrap_pi(error.z).clamp(-yaw_error_max, yaw_error_max);
        let yaw = UnitQuaternion::from_axis_angle(&V3::z_axis(), error.z);
        target = body * thrust_correction * yaw;
    }
    (error, target)
}

/// `euler_rate_to_ang_vel`: body angular velocity for Euler-angle rates at (roll, pitch).
fn euler_rate_to_ang_vel(roll: f64, pitch: f64, euler_rate: &V3) -> V3 {
    let (sr, cr) = roll.sin_cos();
    let (sp, cp) = pitch.sin_cos();
    V3::new(
        euler_rate.x - sp * euler_rate.z,
        cr * euler_rate.y + sr * cp * euler_rate.z,
        -sr * euler_rate.y + cp * cr * euler_rate.z,
    )
}

fn wrap_pi(a: f64) -> f64 {
    let w = (a + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI);
    w - std::f64::consts::PI
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sqrt_controller_is_linear_then_square_root() {
        // Linear inside second_ord_lim / p², the constant-deceleration curve beyond it.
        assert_eq!(sqrt_controller(0.1, 2.0, 4.0, 0.0), 0.2);
        let e = 3.0;
        assert!((sqrt_controller(e, 2.0, 4.0, 0.0) - (2.0 * 4.0 * (e - 0.5)).sqrt()).abs() < 1e-12);
        assert_eq!(
            sqrt_controller(-e, 2.0, 4.0, 0.0),
            -sqrt_controller(e, 2.0, 4.0, 0.0)
        );
        // No overshoot of zero within one step.
        assert_eq!(sqrt_controller(0.001, 1000.0, 0.0, 0.0025), 0.001 / 0.0025);
    }

    #[test]
    fn the_rate_integrator_only_shrinks_while_the_axis_is_limited() {
        let d = ArduPilotParams::default();
        let mut pid = Pid::new(
            d.atc_rat_p,
            d.atc_rat_i,
            d.atc_rat_d,
            d.atc_rat_ff,
            d.atc_rat_imax,
            d.atc_rat_fltt_hz,
            d.atc_rat_flte_hz,
            d.atc_rat_fltd_hz,
        );
        pid.settle(&V3::zeros(), V3::new(0.1, 0.1, 0.0));
        let dt = 1.0 / LOOP_HZ;
        let target = V3::new(0.5, 0.5, 0.0);
        pid.update(&target, &V3::zeros(), dt, [true, false, false]);
        assert_eq!(pid.integrator.x, 0.1, "limited: no growth");
        assert!(pid.integrator.y > 0.1, "free: grows");
        pid.update(&-target, &V3::zeros(), dt, [true, false, false]);
        pid.update(&-target, &V3::zeros(), dt, [true, false, false]);
        assert!(pid.integrator.x < 0.1, "limited but shrinking: allowed");
        for _ in 0..100_000 {
            pid.update(&target, &V3::zeros(), dt, [false; 3]);
        }
        assert_eq!(pid.integrator.x, d.atc_rat_imax.x, "IMAX");
    }
}
