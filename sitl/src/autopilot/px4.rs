//! PX4's multicopter cascade with its default parameters, as its source writes it:
//! - `mc_pos_control` (`PositionControl.cpp`): P on position (`MPC_XY_P`, `MPC_Z_P`) to a
//!   velocity setpoint, PID on velocity (`MPC_XY_VEL_{P,I,D}_ACC`, `MPC_Z_VEL_{P,I,D}_ACC`,
//!   D on the estimated acceleration) to an acceleration setpoint, which becomes a normalised
//!   thrust vector through the hover thrust (`MPC_THR_HOVER`), tilted at most `MPC_TILTMAX_AIR`,
//!   with vertical priority and a horizontal margin (`MPC_THR_XY_MARG`), the vertical
//!   integrator's anti-windup at `MPC_THR_MIN`/`MPC_THR_MAX` and the horizontal tracking
//!   anti-windup (gain 2 / `MPC_XY_VEL_P_ACC`); the thrust vector becomes the attitude setpoint
//!   (`ControlMath::bodyzToAttitude`);
//! - `mc_att_control` (`AttitudeControl.cpp`): the quaternion error with roll/pitch
//!   prioritised over yaw (`MC_YAW_WEIGHT`), P (`MC_ROLL_P`, `MC_PITCH_P`, `MC_YAW_P`) to a rate
//!   setpoint limited by `MC_ROLLRATE_MAX`, `MC_PITCHRATE_MAX`, `MC_YAWRATE_MAX`;
//! - the gyro pipeline (`VehicleAngularVelocity.cpp`): the rate low-passed by a second-order
//!   Butterworth at `IMU_GYRO_CUTOFF`; the angular acceleration for the D term is the
//!   derivative of that *filtered* rate, low-passed again by a first-order filter at
//!   `IMU_DGYRO_CUTOFF` (`AlphaFilter`; the parameter's text says Butterworth, the code's type
//!   is first order); the static and dynamic notches are off by default. PX4 runs these
//!   filters at the IMU's raw rate (1-8 kHz) and publishes every `IMU_GYRO_RATEMAX`; here they
//!   run at the rate loop's 400 Hz on samples of the same noise density, which below the
//!   cutoffs gives the same response;
//! - `mc_rate_control` (`RateControl.cpp`): `K · (P e + I ∫e − D ω̇) + FF ω_sp` on that rate
//!   and angular acceleration, the integral limited to `MC_*R_INT_LIM`, not grown in a direction
//!   the mixer is saturated in, its gain reduced at large errors (the 400°/s `i_factor`), and
//!   the yaw torque low-passed at `MC_YAW_TQ_CUTOFF`.
//!
//! Loop rates: rate loop at `IMU_GYRO_RATEMAX` = 400 Hz, attitude at `IMU_INTEG_RATE` = 200 Hz,
//! position at 100 Hz. Allocation with `MC_AIRMODE` = 0: roll and pitch first, then the
//! collective shifted to fit, yaw with what is left (the shared mixer). The normalised torque
//! becomes physical torque through the frame's authority and the rate gains are scaled to the
//! frame (`gain_scale`).

use autopilot_params::px4 as table;
use nalgebra::{UnitQuaternion, Vector4};

use super::filter::{Butterworth2, LowPass};
use super::gain_scale::{Normalisation, rate_gain_scale, unit_torque_nm};
use super::{AutopilotParams, Measurement, Mixer, Output, Setpoint, Shortfall};
use crate::arm::{M3, V3};

/// `IMU_GYRO_RATEMAX`, Hz.
pub const RATE_LOOP_HZ: f64 = 400.0;
/// Rate-loop updates per attitude update (`IMU_INTEG_RATE` = 200 Hz).
const ATTITUDE_EVERY: u64 = 2;
/// Rate-loop updates per position update (100 Hz).
const POSITION_EVERY: u64 = 4;

/// PX4's default parameters (v1.14 `*_params.c`/`*.yaml`), SI units (angles in rad).
#[derive(Debug, Clone, PartialEq)]
pub struct Px4Params {
    pub mpc_xy_p: f64,
    pub mpc_z_p: f64,
    pub mpc_xy_vel_p_acc: f64,
    pub mpc_xy_vel_i_acc: f64,
    pub mpc_xy_vel_d_acc: f64,
    pub mpc_z_vel_p_acc: f64,
    pub mpc_z_vel_i_acc: f64,
    pub mpc_z_vel_d_acc: f64,
    pub mpc_xy_vel_max: f64,
    pub mpc_z_vel_max_up: f64,
    pub mpc_z_vel_max_dn: f64,
    pub mpc_tiltmax_air_rad: f64,
    pub mpc_thr_min: f64,
    pub mpc_thr_max: f64,
    pub mpc_thr_xy_marg: f64,
    /// `MC_ROLL_P`, `MC_PITCH_P`, `MC_YAW_P`, 1/s.
    pub mc_att_p: V3,
    pub mc_yaw_weight: f64,
    /// `MC_ROLLRATE_MAX`, `MC_PITCHRATE_MAX`, `MC_YAWRATE_MAX`, rad/s.
    pub mc_rate_max: V3,
    /// `MC_*RATE_P`, `_I`, `_D`, `_FF`, `_K` (normalised torque per rad/s).
    pub mc_rate_p: V3,
    pub mc_rate_i: V3,
    pub mc_rate_d: V3,
    pub mc_rate_ff: V3,
    pub mc_rate_k: V3,
    /// `MC_RR_INT_LIM`, `MC_PR_INT_LIM`, `MC_YR_INT_LIM`.
    pub mc_rate_int_lim: V3,
    pub mc_yaw_tq_cutoff_hz: f64,
    pub imu_gyro_cutoff_hz: f64,
    pub imu_dgyro_cutoff_hz: f64,
}

impl Default for Px4Params {
    fn default() -> Self {
        Px4Params {
            mpc_xy_p: table::MPC_XY_P.default,
            mpc_z_p: 1.0,
            mpc_xy_vel_p_acc: table::MPC_XY_VEL_P_ACC.default,
            mpc_xy_vel_i_acc: 0.4,
            mpc_xy_vel_d_acc: 0.2,
            mpc_z_vel_p_acc: 4.0,
            mpc_z_vel_i_acc: 2.0,
            mpc_z_vel_d_acc: 0.0,
            mpc_xy_vel_max: 12.0,
            mpc_z_vel_max_up: 3.0,
            mpc_z_vel_max_dn: 1.5,
            mpc_tiltmax_air_rad: 45f64.to_radians(),
            mpc_thr_min: 0.12,
            mpc_thr_max: 1.0,
            mpc_thr_xy_marg: 0.3,
            mc_att_p: V3::new(6.5, 6.5, 2.8),
            mc_yaw_weight: 0.4,
            mc_rate_max: V3::new(220f64, 220.0, 200.0).map(f64::to_radians),
            mc_rate_p: V3::new(0.15, 0.15, 0.2),
            mc_rate_i: V3::new(
                table::MC_ROLLRATE_I.default,
                table::MC_PITCHRATE_I.default,
                table::MC_YAWRATE_I.default,
            ),
            mc_rate_d: V3::new(0.003, 0.003, 0.0),
            mc_rate_ff: V3::zeros(),
            mc_rate_k: V3::new(1.0, 1.0, 1.0),
            mc_rate_int_lim: V3::new(
                table::MC_RR_INT_LIM.default,
                table::MC_PR_INT_LIM.default,
                table::MC_YR_INT_LIM.default,
            ),
            mc_yaw_tq_cutoff_hz: 2.0,
            imu_gyro_cutoff_hz: 40.0,
            imu_dgyro_cutoff_hz: 20.0,
        }
    }
}

/// Degrees per radian: PX4 stores angles and rates in degrees.
const DEG: f64 = 180.0 / std::f64::consts::PI;

impl Px4Params {
    /// Every parameter under PX4's name: the field, and PX4's units per SI unit.
    fn table(&mut self) -> Vec<(&'static str, &mut f64, f64)> {
        let mut table = vec![
            (table::MPC_XY_P.name, &mut self.mpc_xy_p, 1.0),
            ("MPC_Z_P", &mut self.mpc_z_p, 1.0),
            (
                table::MPC_XY_VEL_P_ACC.name,
                &mut self.mpc_xy_vel_p_acc,
                1.0,
            ),
            ("MPC_XY_VEL_I_ACC", &mut self.mpc_xy_vel_i_acc, 1.0),
            ("MPC_XY_VEL_D_ACC", &mut self.mpc_xy_vel_d_acc, 1.0),
            ("MPC_Z_VEL_P_ACC", &mut self.mpc_z_vel_p_acc, 1.0),
            ("MPC_Z_VEL_I_ACC", &mut self.mpc_z_vel_i_acc, 1.0),
            ("MPC_Z_VEL_D_ACC", &mut self.mpc_z_vel_d_acc, 1.0),
            ("MPC_XY_VEL_MAX", &mut self.mpc_xy_vel_max, 1.0),
            ("MPC_Z_VEL_MAX_UP", &mut self.mpc_z_vel_max_up, 1.0),
            ("MPC_Z_VEL_MAX_DN", &mut self.mpc_z_vel_max_dn, 1.0),
            ("MPC_TILTMAX_AIR", &mut self.mpc_tiltmax_air_rad, DEG),
            ("MPC_THR_MIN", &mut self.mpc_thr_min, 1.0),
            ("MPC_THR_MAX", &mut self.mpc_thr_max, 1.0),
            ("MPC_THR_XY_MARG", &mut self.mpc_thr_xy_marg, 1.0),
            ("MC_YAW_WEIGHT", &mut self.mc_yaw_weight, 1.0),
            ("MC_YAW_TQ_CUTOFF", &mut self.mc_yaw_tq_cutoff_hz, 1.0),
            ("IMU_GYRO_CUTOFF", &mut self.imu_gyro_cutoff_hz, 1.0),
            ("IMU_DGYRO_CUTOFF", &mut self.imu_dgyro_cutoff_hz, 1.0),
        ];
        let per_axis: [(&mut V3, [&'static str; 3], f64); 8] = [
            (
                &mut self.mc_att_p,
                ["MC_ROLL_P", "MC_PITCH_P", "MC_YAW_P"],
                1.0,
            ),
            (
                &mut self.mc_rate_max,
                ["MC_ROLLRATE_MAX", "MC_PITCHRATE_MAX", "MC_YAWRATE_MAX"],
                DEG,
            ),
            (
                &mut self.mc_rate_p,
                ["MC_ROLLRATE_P", "MC_PITCHRATE_P", "MC_YAWRATE_P"],
                1.0,
            ),
            (
                &mut self.mc_rate_i,
                [
                    table::MC_ROLLRATE_I.name,
                    table::MC_PITCHRATE_I.name,
                    table::MC_YAWRATE_I.name,
                ],
                1.0,
            ),
            (
                &mut self.mc_rate_d,
                ["MC_ROLLRATE_D", "MC_PITCHRATE_D", "MC_YAWRATE_D"],
                1.0,
            ),
            (
                &mut self.mc_rate_ff,
                ["MC_ROLLRATE_FF", "MC_PITCHRATE_FF", "MC_YAWRATE_FF"],
                1.0,
            ),
            (
                &mut self.mc_rate_k,
                ["MC_ROLLRATE_K", "MC_PITCHRATE_K", "MC_YAWRATE_K"],
                1.0,
            ),
            (
                &mut self.mc_rate_int_lim,
                [
                    table::MC_RR_INT_LIM.name,
                    table::MC_PR_INT_LIM.name,
                    table::MC_YR_INT_LIM.name,
                ],
                1.0,
            ),
        ];
        for (v, names, unit) in per_axis {
            for (field, name) in v.iter_mut().zip(names) {
                table.push((name, field, unit));
            }
        }
        table
    }

    /// Every parameter with its value, PX4's names and units.
    pub fn named(&self) -> Vec<(&'static str, f64)> {
        super::named_values(self.clone().table())
    }

    /// Sets the parameter PX4 calls `name` to `value` in PX4's units.
    pub fn set(&mut self, name: &str, value: f64) -> Result<(), String> {
        super::set_named(self.table(), "PX4", name, value)
    }
}

/// `VehicleAngularVelocity`'s filters between the gyro and the rate loop: the rate through
/// the `IMU_GYRO_CUTOFF` Butterworth, and the angular acceleration as the derivative of that
/// filtered rate through the first-order `IMU_DGYRO_CUTOFF` filter.
#[derive(Debug, Clone)]
struct GyroPipeline {
    rate_lpf: Butterworth2,
    accel_lpf: LowPass,
    /// The previous filtered rate, rad/s.
    last_rate: V3,
}

impl GyroPipeline {
    fn new(px4: &Px4Params) -> GyroPipeline {
        GyroPipeline {
            rate_lpf: Butterworth2::new(RATE_LOOP_HZ, px4.imu_gyro_cutoff_hz),
            accel_lpf: LowPass::new(px4.imu_dgyro_cutoff_hz),
            last_rate: V3::zeros(),
        }
    }

    /// At rest at `rate`.
    fn reset(&mut self, rate: V3) {
        self.rate_lpf.reset(rate);
        self.accel_lpf.value = V3::zeros();
        self.last_rate = rate;
    }

    /// One gyro sample `dt_s` after the last: the filtered rate (rad/s) and angular
    /// acceleration (rad/s²).
    fn apply(&mut self, gyro: V3, dt_s: f64) -> (V3, V3) {
        let rate = self.rate_lpf.apply(gyro);
        let raw_accel = if dt_s > 0.0 {
            (rate - self.last_rate) / dt_s
        } else {
            V3::zeros()
        };
        self.last_rate = rate;
        (rate, self.accel_lpf.apply(raw_accel, dt_s))
    }
}

/// The cascade's memory.
#[derive(Debug, Clone)]
struct State {
    ticks: u64,
    last_t: Option<f64>,
    last_position_t: f64,
    last_attitude_t: f64,
    /// Velocity integral, m/s² (NED).
    vel_int: V3,
    /// Normalised thrust vector setpoint (NED).
    thr_sp: V3,
    q_sp: UnitQuaternion<f64>,
    rate_sp: V3,
    gyro: GyroPipeline,
    rate_int: V3,
    yaw_torque: LowPass,
    shortfall: Shortfall,
}

#[derive(Debug, Clone)]
pub struct Px4 {
    params: AutopilotParams,
    px4: Px4Params,
    setpoint: Setpoint,
    /// Physical torque per unit normalised torque, N·m.
    unit_torque: V3,
    /// Rate gains after scaling to the frame: P, I, D, FF (K folded in).
    gain_p: V3,
    gain_i: V3,
    gain_d: V3,
    gain_ff: V3,
    mixer: Mixer,
    state: State,
    output: Output,
}

impl Px4 {
    /// The cascade with the parameters `params.px4`.
    pub fn new(params: AutopilotParams, setpoint: Setpoint) -> Px4 {
        let px4 = params.px4.clone();
        Px4::with_parameters(params, px4, setpoint)
    }

    pub fn with_parameters(params: AutopilotParams, px4: Px4Params, setpoint: Setpoint) -> Px4 {
        let frame = params.frame();
        let scale = rate_gain_scale(&frame, Normalisation::Px4);
        let k = px4.mc_rate_k.component_mul(&scale);
        let mixer = Mixer::new(&params.rotors);
        let state = State {
            ticks: 0,
            last_t: None,
            last_position_t: 0.0,
            last_attitude_t: 0.0,
            vel_int: V3::zeros(),
            thr_sp: V3::new(0.0, 0.0, -params.hover_thrust()),
            q_sp: UnitQuaternion::from_euler_angles(0.0, 0.0, setpoint.yaw),
            rate_sp: V3::zeros(),
            gyro: GyroPipeline::new(&px4),
            rate_int: V3::zeros(),
            yaw_torque: LowPass::new(px4.mc_yaw_tq_cutoff_hz),
            shortfall: Shortfall::default(),
        };
        Px4 {
            unit_torque: unit_torque_nm(&frame, Normalisation::Px4),
            gain_p: px4.mc_rate_p.component_mul(&k),
            gain_i: px4.mc_rate_i.component_mul(&k),
            gain_d: px4.mc_rate_d.component_mul(&k),
            gain_ff: px4.mc_rate_ff.component_mul(&scale),
            params,
            px4,
            setpoint,
            mixer,
            state,
            output: Output::default(),
        }
    }

    pub fn params(&self) -> &AutopilotParams {
        &self.params
    }
    pub fn px4_params(&self) -> &Px4Params {
        &self.px4
    }
    pub fn setpoint(&self) -> &Setpoint {
        &self.setpoint
    }
    pub fn output(&self) -> &Output {
        &self.output
    }
    /// The rate integrators, normalised torque.
    pub fn rate_integral(&self) -> V3 {
        self.state.rate_int
    }
    /// The rate setpoint of the last attitude update, rad/s.
    pub fn rate_setpoint(&self) -> V3 {
        self.state.rate_sp
    }
    /// Physical torque per unit normalised torque on this frame, N·m.
    pub fn unit_torque(&self) -> V3 {
        self.unit_torque
    }
    /// The rate gains flown: `(P, I, D)` after scaling to the frame.
    pub fn rate_gains(&self) -> (V3, V3, V3) {
        (self.gain_p, self.gain_i, self.gain_d)
    }

    /// `PositionControl::_positionControl`, `_velocityControl` and `_accelerationControl`:
    /// the thrust vector for the state, and the velocity integral's increment over `dt`.
    fn position_control(&self, m: &Measurement, vel_int: &V3, dt: f64) -> (V3, V3) {
        let p = &self.px4;
        let g = self.params.gravity;
        let hover = self.params.hover_thrust();
        let gain_pos = V3::new(p.mpc_xy_p, p.mpc_xy_p, p.mpc_z_p);
        let gain_vel_p = V3::new(p.mpc_xy_vel_p_acc, p.mpc_xy_vel_p_acc, p.mpc_z_vel_p_acc);
        let gain_vel_i = V3::new(p.mpc_xy_vel_i_acc, p.mpc_xy_vel_i_acc, p.mpc_z_vel_i_acc);
        let gain_vel_d = V3::new(p.mpc_xy_vel_d_acc, p.mpc_xy_vel_d_acc, p.mpc_z_vel_d_acc);

        let mut vel_sp = (self.setpoint.position - m.position).component_mul(&gain_pos);
        let xy = vel_sp.xy();
        if xy.norm() > p.mpc_xy_vel_max {
            let c = xy.normalize() * p.mpc_xy_vel_max;
            vel_sp.x = c.x;
            vel_sp.y = c.y;
        }
        vel_sp.z = vel_sp.z.clamp(-p.mpc_z_vel_max_up, p.mpc_z_vel_max_dn);

        let mut vel_int = *vel_int;
        vel_int.z = vel_int.z.clamp(-g, g);
        let mut vel_err = vel_sp - m.velocity;
        let acc_sp =
            vel_err.component_mul(&gain_vel_p) + vel_int - m.accel.component_mul(&gain_vel_d);

        // _accelerationControl (MPC_ACC_DECOUPLE = 1: attitude from gravity alone).
        let mut body_z = V3::new(-acc_sp.x, -acc_sp.y, g).normalize();
        limit_tilt(&mut body_z, p.mpc_tiltmax_air_rad);
        let thrust_ned_z = acc_sp.z * (hover / g) - hover;
        let collective = (thrust_ned_z / body_z.z).min(-p.mpc_thr_min);
        let mut thr_sp = body_z * collective;

        // Vertical anti-windup.
        if (thr_sp.z >= -p.mpc_thr_min && vel_err.z >= 0.0)
            || (thr_sp.z <= -p.mpc_thr_max && vel_err.z <= 0.0)
        {
            vel_err.z = 0.0;
        }
        // Vertical priority with a horizontal margin.
        let xy_norm = thr_sp.xy().norm();
        let thr_max_sq = p.mpc_thr_max * p.mpc_thr_max;
        let allocated_xy = xy_norm.min(p.mpc_thr_xy_marg);
        thr_sp.z = thr_sp
            .z
            .max(-(thr_max_sq - allocated_xy * allocated_xy).sqrt());
        let xy_room_sq = thr_max_sq - thr_sp.z * thr_sp.z;
        let xy_max = if xy_room_sq > 0.0 {
            xy_room_sq.sqrt()
        } else {
            0.0
        };
        if xy_norm > xy_max {
            let k = xy_max / xy_norm;
            thr_sp.x *= k;
            thr_sp.y *= k;
        }
        // Horizontal tracking anti-windup.
        let produced_xy = thr_sp.xy() * (g / hover);
        let arw_gain = 2.0 / gain_vel_p.x;
        let limited_xy = if acc_sp.xy().norm_squared() > produced_xy.norm_squared() {
            produced_xy
        } else {
            acc_sp.xy()
        };
        let arw = (acc_sp.xy() - limited_xy) * arw_gain;
        vel_err.x -= arw.x;
        vel_err.y -= arw.y;
        if !vel_err.iter().all(|e| e.is_finite()) {
            vel_err = V3::zeros();
        }
        (thr_sp, vel_err.component_mul(&gain_vel_i) * dt)
    }

    /// `ControlMath::thrustToAttitude`: the attitude whose body z is along `-thr_sp`.
    fn attitude_setpoint(&self, thr_sp: &V3) -> UnitQuaternion<f64> {
        let yaw = self.setpoint.yaw;
        let mut body_z = -thr_sp;
        if body_z.norm_squared() < f64::EPSILON {
            body_z = V3::new(0.0, 0.0, 1.0);
        }
        let body_z = body_z.normalize();
        let y_c = V3::new(-yaw.sin(), yaw.cos(), 0.0);
        let mut body_x = y_c.cross(&body_z);
        if body_z.z < 0.0 {
            body_x = -body_x;
        }
        if body_z.z.abs() < 1e-6 {
            body_x = V3::new(0.0, 0.0, 1.0);
        }
        let body_x = body_x.normalize();
        let body_y = body_z.cross(&body_x);
        super::quaternion_of(&M3::from_columns(&[body_x, body_y, body_z]))
    }

    /// `AttitudeControl::update`: the rate setpoint for attitude `q` and setpoint `qd`.
    fn attitude_control(&self, q: &UnitQuaternion<f64>, qd: &UnitQuaternion<f64>) -> V3 {
        let p = &self.px4;
        let yaw_w = p.mc_yaw_weight.clamp(0.0, 1.0);
        let mut gain = p.mc_att_p;
        if yaw_w > 1e-4 {
            gain.z /= yaw_w;
        }
        let e_z = q * V3::z();
        let e_z_d = qd * V3::z();
        let qd_red = match UnitQuaternion::rotation_between(&e_z, &e_z_d) {
            Some(tilt) => tilt * q,
            None => *qd,
        };
        let mut qd_dyaw = (qd_red.inverse() * qd).into_inner();
        if qd_dyaw.w < 0.0 {
            qd_dyaw = -qd_dyaw;
        }
        let w = qd_dyaw.w.clamp(-1.0, 1.0);
        let z = qd_dyaw.k.clamp(-1.0, 1.0);
        let dyaw =
            nalgebra::Quaternion::new((yaw_w * w.acos()).cos(), 0.0, 0.0, (yaw_w * z.asin()).sin());
        let qd = qd_red * UnitQuaternion::new_normalize(dyaw);
        let mut qe = (q.inverse() * qd).into_inner();
        if qe.w < 0.0 {
            qe = -qe;
        }
        let eq = 2.0 * qe.imag();
        let rate_sp = eq.component_mul(&gain);
        V3::from_fn(|i, _| rate_sp[i].clamp(-p.mc_rate_max[i], p.mc_rate_max[i]))
    }

    /// `RateControl::update` with the integral's update: normalised torque and the new integral.
    fn rate_control(
        &self,
        rate: &V3,
        rate_sp: &V3,
        angular_accel: &V3,
        int: &V3,
        dt: f64,
    ) -> (V3, V3) {
        let mut e = rate_sp - rate;
        let torque = self.gain_p.component_mul(&e) + int - self.gain_d.component_mul(angular_accel)
            + self.gain_ff.component_mul(rate_sp);
        let mut new_int = *int;
        for i in 0..3 {
            if self.state.shortfall.positive[i] {
                e[i] = e[i].min(0.0);
            }
            if self.state.shortfall.negative[i] {
                e[i] = e[i].max(0.0);
            }
            let f = e[i] / 400f64.to_radians();
            let i_factor = (1.0 - f * f).max(0.0);
            let next = new_int[i] + i_factor * self.gain_i[i] * e[i] * dt;
            if next.is_finite() {
                let lim = self.px4.mc_rate_int_lim[i];
                new_int[i] = next.clamp(-lim, lim);
            }
        }
        (torque, new_int)
    }

    /// Normalised thrust vector and torque to rotor commands.
    fn allocate(&self, thr_sp: &V3, torque: &V3) -> Output {
        let thrust = thr_sp.norm() * self.params.max_collective_n();
        self.mixer
            .allocate(thrust, &torque.component_mul(&self.unit_torque))
    }

    /// One rate-loop update at `t`; every second one runs the attitude loop first, every
    /// fourth the position loop before it.
    pub fn update(&mut self, t: f64, m: &Measurement) -> &Output {
        if self.state.ticks.is_multiple_of(POSITION_EVERY) {
            let dt_pos = t - self.state.last_position_t;
            let (thr_sp, d_int) = self.position_control(m, &self.state.vel_int, dt_pos);
            self.state.thr_sp = thr_sp;
            self.state.vel_int += d_int;
            self.state.q_sp = self.attitude_setpoint(&thr_sp);
            self.state.last_position_t = t;
        }
        self.inner(t, m)
    }

    /// The attitude loop (when due) and the rate loop.
    fn inner(&mut self, t: f64, m: &Measurement) -> &Output {
        let dt = self.state.last_t.map_or(0.0, |last| t - last).max(0.0);
        if self.state.ticks.is_multiple_of(ATTITUDE_EVERY) {
            self.state.rate_sp = self.attitude_control(&m.attitude, &self.state.q_sp);
            self.state.last_attitude_t = t;
        }
        let (rate, angular_accel) = self.state.gyro.apply(m.gyro, dt);
        let (mut torque, int) = self.rate_control(
            &rate,
            &self.state.rate_sp,
            &angular_accel,
            &self.state.rate_int,
            dt,
        );
        self.state.rate_int = int;
        let yaw = self
            .state
            .yaw_torque
            .apply(V3::new(torque.z, 0.0, 0.0), dt)
            .x;
        torque.z = if yaw.is_finite() { yaw } else { 0.0 };
        self.output = self.allocate(&self.state.thr_sp, &torque);
        self.state.shortfall = Shortfall::of(&self.params.rotors, &self.output);
        self.state.last_t = Some(t);
        self.state.ticks += 1;
        &self.output
    }

    /// Runs the attitude and rate loops only, toward attitude `q_sp` with normalised
    /// collective `thrust`: `mc_att_control` with the position loop off (stabilised flight).
    pub fn update_attitude(
        &mut self,
        t: f64,
        m: &Measurement,
        q_sp: UnitQuaternion<f64>,
        thrust: f64,
    ) -> &Output {
        self.state.thr_sp = q_sp * V3::new(0.0, 0.0, -thrust);
        self.state.q_sp = q_sp;
        self.inner(t, m)
    }

    /// The integrators of the trim unknowns: `x[0]` the vertical velocity integral (m/s²),
    /// `x[1..4]` the rate integrals.
    fn trim_integrators(x: &Vector4<f64>) -> (V3, V3) {
        (V3::new(0.0, 0.0, x[0]), V3::new(x[1], x[2], x[3]))
    }

    /// The output at rest (no rate of change, no velocity) for trim unknowns `x`.
    pub fn steady_output(&self, m: &Measurement, x: &Vector4<f64>) -> Output {
        let (vel_int, rate_int) = Px4::trim_integrators(x);
        let (thr_sp, _) = self.position_control(m, &vel_int, 0.0);
        let q_sp = self.attitude_setpoint(&thr_sp);
        let rate_sp = self.attitude_control(&m.attitude, &q_sp);
        let torque = self.gain_p.component_mul(&(rate_sp - m.gyro))
            + rate_int
            + self.gain_ff.component_mul(&rate_sp);
        self.allocate(&thr_sp, &torque)
    }

    /// Starts in trim at `t` for trim unknowns `x`.
    pub fn set_trim(&mut self, t: f64, m: &Measurement, x: &Vector4<f64>) {
        let (vel_int, rate_int) = Px4::trim_integrators(x);
        let (thr_sp, _) = self.position_control(m, &vel_int, 0.0);
        let q_sp = self.attitude_setpoint(&thr_sp);
        let s = &mut self.state;
        s.ticks = 0;
        s.last_t = Some(t);
        s.last_position_t = t;
        s.last_attitude_t = t;
        s.vel_int = vel_int;
        s.thr_sp = thr_sp;
        s.q_sp = q_sp;
        s.rate_int = rate_int;
        s.gyro.reset(m.gyro);
        s.shortfall = Shortfall::default();
        self.state.rate_sp = self.attitude_control(&m.attitude, &q_sp);
        self.output = self.steady_output(m, x);
        self.state.yaw_torque.value = V3::new(
            self.gain_p.z * (self.state.rate_sp.z - m.gyro.z) + rate_int.z,
            0.0,
            0.0,
        );
    }
}

/// `ControlMath::limitTilt`: at most `max_angle` between `body_unit` and the vertical.
fn limit_tilt(body_unit: &mut V3, max_angle: f64) {
    let world = V3::new(0.0, 0.0, 1.0);
    let dot = body_unit.dot(&world).clamp(-1.0, 1.0);
    let angle = dot.acos().min(max_angle);
    let mut rejection = *body_unit - dot * world;
    if rejection.norm_squared() < f64::EPSILON {
        rejection.x = 1.0;
    }
    *body_unit = angle.cos() * world + angle.sin() * rejection.normalize();
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Complex;
    use std::f64::consts::PI;

    /// The D term's input for a gyro sine has the amplitude of the discrete chain's transfer
    /// function at that frequency, evaluated on the unit circle from the filters' designs:
    /// Butterworth (bilinear, `IMU_GYRO_CUTOFF`), backward difference, first-order
    /// (`IMU_DGYRO_CUTOFF`). A derivative of the unfiltered gyro, or a second-order D filter,
    /// has another gain.
    #[test]
    fn the_d_term_differentiates_the_filtered_rate() {
        let px4 = Px4Params::default();
        let fs = RATE_LOOP_HZ;
        let dt = 1.0 / fs;
        for f in [5.0, 30.0, 80.0] {
            let z = Complex::from_polar(1.0, 2.0 * PI * f / fs);
            let zi = z.inv();
            let bilinear = |fc: f64| {
                let ohm = (PI * fc / fs).tan();
                let s = (Complex::new(1.0, 0.0) - zi) / (Complex::new(1.0, 0.0) + zi) / ohm;
                (s * s + s * 2f64.sqrt() + 1.0).inv()
            };
            let alpha = LowPass::alpha(px4.imu_dgyro_cutoff_hz, dt);
            let first = (Complex::new(1.0, 0.0) - zi * (1.0 - alpha)).inv() * alpha;
            let diff = (Complex::new(1.0, 0.0) - zi) / dt;
            let expected = (bilinear(px4.imu_gyro_cutoff_hz) * diff * first).norm();

            let mut pipe = GyroPipeline::new(&px4);
            pipe.reset(V3::zeros());
            // The response's amplitude over whole periods after the transient (2 s each).
            let (amplitude, settle, n) = (0.01, 2 * fs as usize, 2 * fs as usize);
            let mut sum = Complex::new(0.0, 0.0);
            for k in 0..settle + n {
                let phase = 2.0 * PI * f * k as f64 * dt;
                let w = amplitude * phase.sin();
                let (_, accel) = pipe.apply(V3::new(w, 0.0, -w), dt);
                assert!((accel.x + accel.z).abs() < 1e-12 && accel.y == 0.0);
                if k >= settle {
                    sum += Complex::from_polar(accel.x, -phase);
                }
            }
            let gain = 2.0 * sum.norm() / n as f64 / amplitude;
            assert!(
                (gain / expected - 1.0).abs() < 0.02,
                "{f} Hz: gain {gain:.3} rad/s² per rad/s, expected {expected:.3}"
            );
        }
    }

    #[test]
    fn the_rate_integral_does_not_grow_into_a_saturated_mixer() {
        let mut ap = Px4::new(AutopilotParams::default(), Setpoint::default());
        let (rate, accel, int) = (V3::zeros(), V3::zeros(), V3::new(0.1, 0.1, 0.1));
        let sp = V3::new(0.5, -0.5, 0.0);
        let dt = 1.0 / RATE_LOOP_HZ;
        // Free: the integral follows the error.
        let (_, free) = ap.rate_control(&rate, &sp, &accel, &int, dt);
        assert!(free.x > int.x && free.y < int.y, "{free}");
        // Saturated positive on roll, negative on pitch: neither grows further that way.
        ap.state.shortfall.positive[0] = true;
        ap.state.shortfall.negative[1] = true;
        let (_, held) = ap.rate_control(&rate, &sp, &accel, &int, dt);
        assert_eq!((held.x, held.y), (int.x, int.y));
        // But an error the other way still winds it back.
        let (_, back) = ap.rate_control(&rate, &-sp, &accel, &int, dt);
        assert!(back.x < int.x && back.y > int.y, "{back}");
        // And it never passes MC_RR_INT_LIM.
        ap.state.shortfall = Shortfall::default();
        let (_, capped) = ap.rate_control(
            &rate,
            &V3::new(1.0, 0.0, 0.0),
            &accel,
            &V3::new(0.2999, 0.0, 0.0),
            1.0,
        );
        assert_eq!(capped.x, ap.px4.mc_rate_int_lim.x);
    }
}
