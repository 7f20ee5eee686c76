//! The daemon's core as `aadc sim` builds it from the configuration: the same `Core`, the
//! same arm model and the same SQP solver as `aadc run`.
//!
//! One difference, for reproducibility: the solver runs without its wall-clock budget
//! (`solver.max_time_us`), on its iteration cap alone, so that a run does not depend on how
//! busy the machine is. Its solve times are still measured and reported (`solver_max_us`
//! shows whether the budget would have cut a solve short).

use nalgebra::{Matrix3, Vector3};

use crate::airframe::Airframe;
use crate::config::{self, Config};
use crate::core::{
    self, ArmModel, Core, CoreSettings, RateSource, SwingPlan, SwingPlanner, SwingRequest,
};
use crate::model;
use crate::solver::{SwingProblem, SwingSolver};

/// The configured arm model behind the core's narrow trait.
struct ModelArm(model::ArmModel);

impl ArmModel for ModelArm {
    fn torque(&self, q: &[f64; 4], load_kg: f64, g_body: &Vector3<f64>) -> Vector3<f64> {
        Vector3::from(self.0.torque(q, load_kg, &(*g_body).into()))
    }

    fn link_coms(&self, q: &[f64; 4]) -> [Vector3<f64>; 4] {
        self.0.link_coms(q).map(Vector3::from)
    }

    fn limits(&self) -> ([f64; 4], [f64; 4]) {
        (self.0.q_min, self.0.q_max)
    }
}

/// The SQP solver behind the core's planner trait.
struct SolverPlanner(SwingSolver);

impl SwingPlanner for SolverPlanner {
    fn plan(&mut self, r: &SwingRequest) -> Result<SwingPlan, String> {
        let problem = SwingProblem {
            tau_target: r.tau_target.into(),
            q_now: r.q_now,
            load_kg: r.load_kg,
            gravity_body: r.g_body.into(),
            w1: [r.w1; 3],
            w2: [r.w2; 4],
            d_s: r.d_s,
        };
        let s = self
            .0
            .solve(&problem, Some(&r.warm_start))
            .map_err(|e| e.to_string())?;
        Ok(SwingPlan {
            q: s.q,
            tau: Vector3::from(s.tau),
            objective: s.objective,
            status: s.status.as_str(),
            iterations: s.iterations,
            solve_us: s.solve_time.as_secs_f64() * 1e6,
        })
    }
}

/// Joint speed when the core goes home or changes branch (not configurable yet), rad/s.
const RETURN_SPEED_RAD_S: f64 = 0.5;
/// Consecutive failed reads of one servo that make a fault.
const SERVO_MISS_LIMIT: u32 = 3;

fn torque_source(t: config::TorqueSource) -> core::TorqueSource {
    match t {
        config::TorqueSource::ActuatorOutputStatus => core::TorqueSource::ActuatorOutputStatus,
        config::TorqueSource::ServoOutputRaw => core::TorqueSource::ServoOutputRaw,
        config::TorqueSource::EscStatus => core::TorqueSource::EscStatus,
    }
}

/// The core's settings from the configuration; `load_held` says whether the gripper holds
/// the payload at start.
pub fn settings(config: &Config, load_held: bool) -> anyhow::Result<CoreSettings> {
    let v = &config.vehicle;
    let s = &config.servos;
    let w = |d: &[f64]| d.iter().sum::<f64>() / d.len() as f64;
    Ok(CoreSettings {
        system_id: config.mavlink.system_id,
        component_id: config.mavlink.component_id,
        attitude_hz: config.mavlink.attitude_hz,
        actuator_hz: config.mavlink.actuator_hz,
        torque_source: torque_source(config.mavlink.torque_source),
        rate_source: RateSource::AttitudeQuaternion,
        telemetry_hz: config.mavlink.telemetry_hz,
        heartbeat_timeout_s: config.mavlink.heartbeat_timeout_s,
        require_signed: !config.mavlink.signing_key_file.is_empty(),
        cycle_hz: config.daemon.cycle_hz,
        failsafe_timeout_s: config.daemon.failsafe_timeout_s,
        enable_at_start: config.daemon.enable_at_start,
        inertia: Matrix3::from_diagonal(&Vector3::from(v.inertia_kg_m2)),
        gravity_m_s2: v.gravity_m_s2,
        airframe: Airframe::hex_x(
            v.rotor_arm_m,
            v.rotor_thrust_coeff,
            v.rotor_drag_coeff_m,
            v.motor_speed_max_rad_s,
        )?,
        eso_bandwidth: config.observer.bandwidth_rad_s,
        w1: w(&config.solver.w1),
        w2: w(&config.solver.w2),
        d_s: config.solver.d_s_m,
        load_kg: config.arm.payload_kg,
        load_held_at_start: load_held,
        joint_ids: s.joint_ids,
        gripper_id: s.gripper_id,
        signs: s.signs,
        zero_offsets_rad: s.zero_offsets_rad,
        home_pose: s.home_pose_rad,
        max_joint_speed_rad_s: s.max_joint_speed_rad_s,
        return_speed_rad_s: RETURN_SPEED_RAD_S,
        gripper_open_rad: s.gripper_open_rad,
        gripper_closed_rad: s.gripper_closed_rad,
        servo_miss_limit: SERVO_MISS_LIMIT,
    })
}

/// The daemon's core, started at `now_s`.
pub fn build(config: &Config, load_held: bool, now_s: f64) -> anyhow::Result<Core> {
    let mut solver = SwingSolver::new(config)?;
    solver.set_limits(config.solver.max_iterations, None);
    let core = Core::new(
        settings(config, load_held)?,
        Box::new(ModelArm(model::ArmModel::new(config))),
        Box::new(SolverPlanner(solver)),
        now_s,
    )?;
    Ok(core)
}
