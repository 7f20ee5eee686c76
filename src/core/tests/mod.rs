//! The core driven with synthetic messages and times: a simulated autopilot whose motor outputs
//! carry the disturbance, perfect servos that go where they are told, and stand-ins for the arm
//! model and solver (simple enough to check by hand; the real ones are tested in their modules).
//! This file is the rig; the tests are in one file per topic.

mod inputs;
mod link;
mod supervisor;
mod swing;

use super::*;
use mavlink::dialects::ardupilotmega::{
    ACTUATOR_OUTPUT_STATUS_DATA, ATTITUDE_QUATERNION_DATA, COMMAND_LONG_DATA,
    EXTENDED_SYS_STATE_DATA, HEARTBEAT_DATA, HIGHRES_IMU_DATA, HighresImuUpdatedFlags,
    MavAutopilot, MavLandedState, MavModeFlag, MavParamType, MavState, MavType, MavVtolState,
    PARAM_REQUEST_LIST_DATA, SERVO_OUTPUT_RAW_DATA,
};
use nalgebra::{DMatrix, DVector};

const PI: f64 = std::f64::consts::PI;
const AP_SYS: u8 = 1;
const AP_COMP: u8 = 1;
const GCS_SYS: u8 = 255;
const GCS_COMP: u8 = 190;

/// A point-mass arm: all its mass `M` at `p(q)`, `q1` turning about z, `q2` tilting from
/// straight down, `q3`, `q4` not moving the mass. Torque `M p × g`.
struct PointArm;
const ARM_MASS: f64 = 0.7;
const ARM_R: f64 = 0.25;

impl PointArm {
    fn com(q: &[f64; 4], fraction: f64) -> Vector3<f64> {
        let r = ARM_R * fraction;
        Vector3::new(
            r * q[0].cos() * q[1].sin(),
            r * q[0].sin() * q[1].sin(),
            0.05 + r * q[1].cos(),
        )
    }
}

impl ArmPhysics for PointArm {
    fn torque(&self, q: &[f64; 4], load_kg: f64, g: &Vector3<f64>) -> Vector3<f64> {
        (ARM_MASS + load_kg) * Self::com(q, 1.0).cross(g)
    }
    fn momentum(&self, q: &[f64; 4], qd: &[f64; 4], load_kg: f64) -> Vector3<f64> {
        // The point's velocity by a central difference along the joint motion.
        let h = 1e-6;
        let at = |s: f64| Self::com(&std::array::from_fn(|i| q[i] + s * qd[i]), 1.0);
        let v = (at(h) - at(-h)) / (2.0 * h);
        (ARM_MASS + load_kg) * Self::com(q, 1.0).cross(&v)
    }
    fn locked_inertia(&self, q: &[f64; 4], load_kg: f64) -> nalgebra::Matrix3<f64> {
        let p = Self::com(q, 1.0);
        (ARM_MASS + load_kg)
            * (nalgebra::Matrix3::from_diagonal_element(p.norm_squared()) - p * p.transpose())
    }
    fn link_coms(&self, q: &[f64; 4]) -> [Vector3<f64>; 4] {
        [0.25, 0.5, 0.75, 1.0].map(|f| Self::com(q, f))
    }
    fn limits(&self) -> ([f64; 4], [f64; 4]) {
        ([-PI, -2.05, -2.0, -1.8], [PI, 2.05, 1.53, 2.0])
    }
}

/// Projected gradient descent on the swing objective (finite-difference gradient), with steps
/// that would cross the plane constraint cut back. Slow but plainly right for the tests.
struct GradientPlanner {
    calls: usize,
    /// When set, return this pose whatever is asked (to test the independent pose check).
    forced: Option<[f64; 4]>,
}

impl SwingPlanner for GradientPlanner {
    fn plan(&mut self, r: &SwingRequest) -> Result<SwingPlan, crate::solver::SolveError> {
        self.calls += 1;
        let arm = PointArm;
        let (lo, hi) = arm.limits();
        let f = |q: &[f64; 4]| {
            let e = arm.torque(q, r.load_kg, &r.g_body) - r.tau_target;
            let s: f64 = (0..4).map(|i| (q[i] - r.q_now[i]).powi(2)).sum();
            0.5 * r.w1 * e.norm_squared() + 0.5 * r.w2 * s
        };
        let mut q = r.warm_start;
        for _ in 0..150 {
            let grad: [f64; 4] = std::array::from_fn(|i| {
                let mut a = q;
                let mut b = q;
                a[i] += 1e-6;
                b[i] -= 1e-6;
                (f(&a) - f(&b)) / 2e-6
            });
            let mut step = 0.5;
            loop {
                let trial: [f64; 4] =
                    std::array::from_fn(|i| (q[i] - step * grad[i]).clamp(lo[i], hi[i]));
                let ok = safety::check_pose(&arm, &trial, r.d_s).is_ok();
                if ok && f(&trial) <= f(&q) {
                    q = trial;
                    break;
                }
                step *= 0.5;
                if step < 1e-9 {
                    break;
                }
            }
        }
        let q = self.forced.unwrap_or(q);
        Ok(SwingPlan {
            q,
            tau: arm.torque(&q, r.load_kg, &r.g_body),
            objective: f(&q),
            status: crate::solver::SolveStatus::Solved,
            iterations: 400,
            solve_us: 12.5,
        })
    }
}

/// The default configuration's settings with a joint sign, a zero offset, a home pose and an
/// acceleration limit the tests can tell from the defaults, and no payload.
fn settings(torque_source: TorqueSource) -> CoreSettings {
    let mut c = crate::config::Config::default();
    c.mavlink.torque_source = torque_source;
    c.arm.payload_kg = 0.0;
    c.servos.signs = [1.0, -1.0, 1.0, 1.0];
    c.servos.zero_offsets_rad = [0.0, 0.1, 0.0, 0.0];
    c.servos.home_pose_rad = [0.0; 4];
    c.servos.max_joint_accel_rad_s2 = 4.0;
    c.servos.base_joint_accel_rad_s2 = 6.0;
    CoreSettings::from_config(&c).expect("a valid test configuration")
}

/// What the simulated servos do.
#[derive(Clone, Copy, PartialEq)]
enum ServoMode {
    Follow,
    Silent,
    /// Servo 12 overloaded: the Alert bit in its replies, its torque off; the rest follow.
    Alert,
    /// Servo 12 answers but ignores its goals, its torque off after a reboot (no error left);
    /// the rest follow. Torqued on again (a restore) it follows.
    Limp,
    /// Servo 12 answers with its torque on but stays where it is (its goals never reach it);
    /// the rest follow.
    Stuck,
    /// Servo 12 has an input-voltage alarm: the Alert bit in its replies, its torque on; it
    /// follows, as the rest do.
    LowVoltage,
    /// Servo 12 refuses the health read (Access): it follows, as the rest do.
    RefusesHealth,
}

impl ServoMode {
    /// What servo `id`'s registers hold in this mode.
    fn health(self, id: u8) -> Result<ServoHealth, ServoFailure> {
        use dynamixel::xm430::hardware_error::{INPUT_VOLTAGE, OVERLOAD};
        let well = ServoHealth::WELL;
        Ok(match self {
            ServoMode::Silent => return Err(ServoFailure::NoReply),
            _ if id != 12 => well,
            ServoMode::Follow | ServoMode::Stuck => well,
            ServoMode::RefusesHealth => return Err(ServoFailure::Refused { error_number: 7 }),
            ServoMode::Alert => ServoHealth {
                torque_enabled: false,
                hardware_error: OVERLOAD,
                ..well
            },
            ServoMode::Limp => ServoHealth {
                torque_enabled: false,
                ..well
            },
            ServoMode::LowVoltage => ServoHealth {
                hardware_error: INPUT_VOLTAGE,
                ..well
            },
        })
    }
}

/// The core, a simulated autopilot that holds the vehicle level by putting the whole
/// disturbance (lumped plus arm) into its motor outputs, and perfect servos.
struct Rig {
    core: Core,
    t: f64,
    tau_lum: Vector3<f64>,
    armed: bool,
    /// The landed state the autopilot sends with each heartbeat (none: it sends none).
    landed: Option<MavLandedState>,
    autopilot_alive: bool,
    /// Whether the autopilot sends ATTITUDE_QUATERNION (its other streams go on regardless).
    attitude_alive: bool,
    servo_mode: ServoMode,
    /// Raw goal position per joint ID.
    servo_raw: [i32; 4],
    sent: Vec<MavMessage>,
    servo_requests: Vec<ServoRequest>,
    logs: Vec<CycleRecord>,
    allocation_pinv: DMatrix<f64>,
    sample_ms: u32,
    /// When set, the gyro comes in HIGHRES_IMU and ATTITUDE_QUATERNION carries rates that
    /// ramp at this many rad/s² (wrong: the vehicle stays level), to show which one is used.
    highres_imu_with_bad_quaternion_rates: Option<f32>,
    /// The yaw rate the autopilot reports (the vehicle spins at it, level).
    yaw_rate_rad_s: f32,
    /// The arm's true torque (the same model the core uses: perfect knowledge).
    truth: Box<dyn ArmPhysics>,
}

impl Rig {
    fn new(s: CoreSettings) -> Self {
        let planner = Box::new(GradientPlanner {
            calls: 0,
            forced: None,
        });
        Self::with(s, Box::new(PointArm), planner, Box::new(PointArm))
    }

    fn with(
        s: CoreSettings,
        arm: Box<dyn ArmPhysics>,
        planner: Box<dyn SwingPlanner>,
        truth: Box<dyn ArmPhysics>,
    ) -> Self {
        let af = s.airframe.clone();
        let columns: Vec<DVector<f64>> = (0..6)
            .map(|i| {
                let mut f = [0.0; 6];
                f[i] = (1.0 / 8.54858e-6f64).sqrt(); // 1 N
                let w = af.wrench_from_speeds(&f).unwrap();
                DVector::from_row_slice(&[w.torque.x, w.torque.y, w.torque.z, w.thrust])
            })
            .collect();
        let b = DMatrix::from_columns(&columns);
        let core = Core::new(s, arm, planner, 0.0).unwrap();
        Self {
            core,
            t: 0.0,
            tau_lum: Vector3::zeros(),
            armed: true,
            landed: None,
            autopilot_alive: true,
            attitude_alive: true,
            servo_mode: ServoMode::Follow,
            servo_raw: [2048, 2048 + 65, 2048, 2048],
            sent: Vec::new(),
            servo_requests: Vec::new(),
            logs: Vec::new(),
            allocation_pinv: b.pseudo_inverse(1e-12).unwrap(),
            sample_ms: 1000,
            highres_imu_with_bad_quaternion_rates: None,
            yaw_rate_rad_s: 0.0,
            truth,
        }
    }

    fn header(sys: u8, comp: u8) -> MavHeader {
        MavHeader {
            system_id: u32::from(sys),
            component_id: comp,
            sequence: 0,
        }
    }

    fn send_from_gcs(&mut self, msg: MavMessage, signed: bool) {
        self.core
            .handle_mavlink(self.t, &Self::header(GCS_SYS, GCS_COMP), &msg, signed);
        self.collect();
    }

    fn heartbeat(&self) -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_HEXAROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode: if self.armed {
                MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED
            } else {
                MavModeFlag::empty()
            },
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        })
    }

    fn attitude(&self) -> MavMessage {
        let bad = self
            .highres_imu_with_bad_quaternion_rates
            .map_or(0.0, |ramp| ramp * (self.sample_ms % 10_000) as f32 * 1e-3);
        MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
            time_boot_ms: self.sample_ms,
            q1: 1.0,
            q2: 0.0,
            q3: 0.0,
            q4: 0.0,
            rollspeed: bad,
            pitchspeed: bad,
            yawspeed: self.yaw_rate_rad_s,
            repr_offset_q: [0.0; 4],
        })
    }

    /// Motor outputs making `-(τ_lum + τ_arm)` (the vehicle stays level) and hover thrust.
    fn motor_outputs(&self) -> [f64; 6] {
        let q = self.measured_q();
        let tau_arm = self
            .truth
            .torque(&q, self.core.load_kg(), &Vector3::new(0.0, 0.0, 9.81));
        let tau = -(self.tau_lum + tau_arm);
        let thrusts = &self.allocation_pinv * DVector::from_row_slice(&[tau.x, tau.y, tau.z, 33.8]);
        std::array::from_fn(|i| (thrusts[i].max(0.0) / 8.54858e-6).sqrt())
    }

    fn actuator_status(&self) -> MavMessage {
        let mut actuator = [0.0f32; 32];
        for (i, w) in self.motor_outputs().iter().enumerate() {
            // The paper vehicle's pulse, linear in rotor speed over 1000-2000 µs.
            actuator[i] = (1000.0 + 1000.0 * w / 1100.0) as f32;
        }
        MavMessage::ACTUATOR_OUTPUT_STATUS(ACTUATOR_OUTPUT_STATUS_DATA {
            time_usec: u64::from(self.sample_ms) * 1000,
            active: 8,
            actuator,
        })
    }

    fn measured_q(&self) -> [f64; 4] {
        let s = &self.core.settings;
        std::array::from_fn(|j| {
            interface::raw_to_joint(self.servo_raw[j], s.signs[j], s.zero_offsets_rad[j])
        })
    }

    /// Runs for `duration` seconds in 10 ms steps.
    fn run(&mut self, duration: f64) {
        let steps = (duration / 0.01).round() as usize;
        for _ in 0..steps {
            self.t += 0.01;
            self.sample_ms += 10;
            if self.autopilot_alive {
                let ap = Self::header(AP_SYS, AP_COMP);
                if self.sample_ms.is_multiple_of(1000) {
                    let hb = self.heartbeat();
                    self.core.handle_mavlink(self.t, &ap, &hb, false);
                    if let Some(landed_state) = self.landed {
                        let state = MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                            vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
                            landed_state,
                        });
                        self.core.handle_mavlink(self.t, &ap, &state, false);
                    }
                }
                let act = self.actuator_status();
                self.core.handle_mavlink(self.t, &ap, &act, false);
                if self.attitude_alive {
                    let att = self.attitude();
                    self.core.handle_mavlink(self.t, &ap, &att, false);
                }
                if self.highres_imu_with_bad_quaternion_rates.is_some() {
                    let imu = MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
                        time_usec: u64::from(self.sample_ms) * 1000,
                        zacc: -9.81,
                        fields_updated: HighresImuUpdatedFlags::all(),
                        ..Default::default()
                    });
                    self.core.handle_mavlink(self.t, &ap, &imu, false);
                }
            }
            self.core.handle_timeout(self.t);
            self.collect();
        }
    }

    fn collect(&mut self) {
        let out = self.core.poll_outbox();
        for req in &out.servo {
            match req {
                ServoRequest::WriteGoals { goals } => {
                    for (id, raw) in goals {
                        let j = (*id - 11) as usize;
                        let held = matches!(self.servo_mode, ServoMode::Limp | ServoMode::Stuck)
                            && *id == 12;
                        let moves =
                            !matches!(self.servo_mode, ServoMode::Silent | ServoMode::Alert);
                        if moves && !held {
                            self.servo_raw[j] = *raw;
                        }
                    }
                }
                ServoRequest::ReadPositions { ids } => {
                    let outcomes = ids
                        .iter()
                        .map(|id| {
                            let raw = self.servo_raw[(*id - 11) as usize];
                            let r = match self.servo_mode {
                                ServoMode::Follow
                                | ServoMode::Limp
                                | ServoMode::Stuck
                                | ServoMode::RefusesHealth => Ok(ServoReading {
                                    position_raw: raw,
                                    velocity_raw: Some(0),
                                    hardware_alert: false,
                                }),
                                ServoMode::Alert | ServoMode::LowVoltage => Ok(ServoReading {
                                    position_raw: raw,
                                    velocity_raw: Some(0),
                                    hardware_alert: *id == 12,
                                }),
                                ServoMode::Silent => Err(ServoFailure::NoReply),
                            };
                            (*id, r)
                        })
                        .collect();
                    self.core
                        .handle_servo_readings(self.t, &ServoReadings { outcomes });
                }
                ServoRequest::ReadHealth { ids, .. } => {
                    let outcomes = ids
                        .iter()
                        .map(|id| (*id, self.servo_mode.health(*id)))
                        .collect();
                    self.core
                        .handle_servo_health(self.t, &ServoHealthReadings { outcomes });
                }
                // Torque on again: a limp servo follows from then on.
                ServoRequest::Restore { .. } if self.servo_mode == ServoMode::Limp => {
                    self.servo_mode = ServoMode::Follow;
                }
                ServoRequest::WriteGripper { .. } | ServoRequest::Restore { .. } => {}
            }
        }
        self.servo_requests.extend(out.servo);
        self.sent.extend(out.mavlink);
        self.logs.extend(out.log);
    }

    fn take_sent(&mut self) -> Vec<MavMessage> {
        std::mem::take(&mut self.sent)
    }

    fn status_texts(&self) -> Vec<String> {
        self.sent
            .iter()
            .filter_map(|m| match m {
                MavMessage::STATUSTEXT(s) => Some(messages::name_of(&s.text)),
                _ => None,
            })
            .collect()
    }

    fn set_param(&mut self, name: &str, value: f32, signed: bool) {
        self.send_from_gcs(
            MavMessage::PARAM_SET(PARAM_SET_DATA {
                param_value: value,
                target_system: AP_SYS,
                target_component: 191,
                param_id: name.into(),
                param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
            }),
            signed,
        );
    }

    fn command(&mut self, command: MavCmd, param2: f32, target_component: u8, signed: bool) {
        self.send_from_gcs(
            MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                param1: 1.0,
                param2,
                param3: 0.0,
                param4: 0.0,
                param5: 0.0,
                param6: 0.0,
                param7: 0.0,
                command,
                target_system: AP_SYS,
                target_component,
                confirmation: 0,
            }),
            signed,
        );
    }

    fn at_home(&self) -> bool {
        let home = self.core.settings.home_pose;
        let q = self.core.commanded_pose().unwrap();
        q.iter().zip(&home).all(|(a, b)| (a - b).abs() < 1e-9)
    }

    /// The largest joint step between consecutive commanded poses of the last `cycles` cycles.
    fn max_step(&self, cycles: usize) -> f64 {
        let poses: Vec<[f64; 4]> = self
            .logs
            .iter()
            .rev()
            .take(cycles)
            .filter_map(|r| r.q_cmd)
            .collect();
        poses
            .windows(2)
            .map(|w| {
                (0..4)
                    .map(|i| (w[1][i] - w[0][i]).abs())
                    .fold(0.0, f64::max)
            })
            .fold(0.0, f64::max)
    }

    fn goal_writes(&self) -> Vec<&Vec<(u8, i32)>> {
        self.servo_requests
            .iter()
            .filter_map(|r| match r {
                ServoRequest::WriteGoals { goals } => Some(goals),
                _ => None,
            })
            .collect()
    }
}

fn acks(sent: &[MavMessage]) -> Vec<(MavCmd, MavResult, u8, u8)> {
    sent.iter()
        .filter_map(|m| match m {
            MavMessage::COMMAND_ACK(a) => {
                Some((a.command, a.result, a.target_system, a.target_component))
            }
            _ => None,
        })
        .collect()
}

fn param_values(sent: &[MavMessage]) -> Vec<(String, f32, u16, u16)> {
    sent.iter()
        .filter_map(|m| match m {
            MavMessage::PARAM_VALUE(p) => Some((
                messages::name_of(&p.param_id),
                p.param_value,
                p.param_index,
                p.param_count,
            )),
            _ => None,
        })
        .collect()
}
