//! The core driven with synthetic messages and times: a simulated autopilot whose motor outputs
//! carry the disturbance, perfect servos that go where they are told, and stand-ins for the arm
//! model and solver (simple enough to check by hand; the real ones are tested in their modules).

use super::*;
use mavlink::dialects::ardupilotmega::{
    ACTUATOR_OUTPUT_STATUS_DATA, ATTITUDE_QUATERNION_DATA, COMMAND_LONG_DATA, HEARTBEAT_DATA,
    HIGHRES_IMU_DATA, HighresImuUpdatedFlags, MavParamType, MavState, PARAM_REQUEST_LIST_DATA,
    SERVO_OUTPUT_RAW_DATA,
};
use nalgebra::{DMatrix, DVector, Matrix3};

use crate::airframe::Airframe;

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
    fn plan(&mut self, r: &SwingRequest) -> Result<SwingPlan, String> {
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
            status: "solved",
            iterations: 400,
            solve_us: 12.5,
        })
    }
}

fn settings(torque_source: TorqueSource) -> CoreSettings {
    CoreSettings {
        system_id: 0,
        component_id: 191,
        attitude_hz: 100.0,
        actuator_hz: 100.0,
        torque_source,
        rate_source: RateSource::AttitudeQuaternion,
        telemetry_hz: 20.0,
        heartbeat_timeout_s: 3.0,
        require_signed: false,
        cycle_hz: 100.0,
        failsafe_timeout_s: 0.5,
        enable_at_start: false,
        inertia: Matrix3::from_diagonal(&Vector3::new(0.067, 0.067, 0.127)),
        gravity_m_s2: 9.81,
        airframe: Airframe::paper_hexarotor(),
        eso_bandwidth: [8.0, 8.0, 2.0],
        w1: 3.0,
        w2: 1.0,
        d_s: 0.0,
        load_kg: 0.0,
        load_held_at_start: false,
        joint_ids: [11, 12, 13, 14],
        gripper_id: 15,
        signs: [1.0, -1.0, 1.0, 1.0],
        zero_offsets_rad: [0.0, 0.1, 0.0, 0.0],
        home_pose: [0.0, 0.0, 0.0, 0.0],
        max_joint_speed_rad_s: 2.0,
        max_joint_accel_rad_s2: 4.0,
        return_speed_rad_s: 0.5,
        gripper_open_rad: 0.8,
        gripper_closed_rad: 0.0,
        servo_miss_limit: 3,
    }
}

/// What the simulated servos do.
#[derive(Clone, Copy, PartialEq)]
enum ServoMode {
    Follow,
    Silent,
    Alert,
}

/// The core, a simulated autopilot that holds the vehicle level by putting the whole
/// disturbance (lumped plus arm) into its motor outputs, and perfect servos.
struct Rig {
    core: Core,
    t: f64,
    tau_lum: Vector3<f64>,
    armed: bool,
    autopilot_alive: bool,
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
            autopilot_alive: true,
            servo_mode: ServoMode::Follow,
            servo_raw: [2048, 2048 + 65, 2048, 2048],
            sent: Vec::new(),
            servo_requests: Vec::new(),
            logs: Vec::new(),
            allocation_pinv: b.pseudo_inverse(1e-12).unwrap(),
            sample_ms: 1000,
            highres_imu_with_bad_quaternion_rates: None,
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
            yawspeed: 0.0,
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
            actuator[i] = (w / 1100.0) as f32;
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
            io::raw_to_joint(self.servo_raw[j], s.signs[j], s.zero_offsets_rad[j])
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
                }
                let act = self.actuator_status();
                self.core.handle_mavlink(self.t, &ap, &act, false);
                let att = self.attitude();
                self.core.handle_mavlink(self.t, &ap, &att, false);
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
            self.core.poll(self.t);
            self.collect();
        }
    }

    fn collect(&mut self) {
        let out = self.core.drain();
        for req in &out.servo {
            match req {
                ServoRequest::WriteGoals { goals } => {
                    for (id, raw) in goals {
                        let j = (*id - 11) as usize;
                        if self.servo_mode == ServoMode::Follow {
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
                                ServoMode::Follow => Ok(ServoReading {
                                    position_raw: raw,
                                    hardware_alert: false,
                                }),
                                ServoMode::Alert => Ok(ServoReading {
                                    position_raw: raw,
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
                ServoRequest::WriteGripper { .. } => {}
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

#[test]
fn raw_conversion_follows_the_servo_convention_with_sign_and_offset() {
    assert_eq!(io::joint_to_raw(0.0, 1.0, 0.0), 2048);
    assert_eq!(io::joint_to_raw(PI / 2.0, 1.0, 0.0), 3072);
    assert_eq!(io::joint_to_raw(PI / 2.0, -1.0, 0.0), 1024);
    let q = io::raw_to_joint(io::joint_to_raw(0.7, -1.0, 0.1), -1.0, 0.1);
    assert!((q - 0.7).abs() < PI / 4096.0);
}

#[test]
fn heartbeats_at_1_hz_and_streams_requested_from_the_learned_autopilot() {
    let mut rig = Rig::new(settings(TorqueSource::ServoOutputRaw));
    rig.autopilot_alive = false;
    rig.run(0.5);
    // Before any autopilot: heartbeats, but nobody to request streams from.
    let sent = rig.take_sent();
    assert!(
        sent.iter()
            .all(|m| !matches!(m, MavMessage::COMMAND_LONG(_)))
    );
    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        base_mode: MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED,
        mavtype: MavType::MAV_TYPE_HEXAROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
        ..Default::default()
    });
    rig.core
        .handle_mavlink(rig.t, &Rig::header(7, 1), &hb, false);
    rig.run(4.0);
    let sent = rig.take_sent();
    let heartbeats: Vec<_> = sent
        .iter()
        .filter_map(|m| match m {
            MavMessage::HEARTBEAT(h) => Some(h),
            _ => None,
        })
        .collect();
    assert_eq!(heartbeats.len(), 4, "4 s at 1 Hz");
    assert!(
        heartbeats
            .iter()
            .all(|h| h.mavtype == MavType::MAV_TYPE_ONBOARD_CONTROLLER
                && h.autopilot == MavAutopilot::MAV_AUTOPILOT_INVALID
                && h.system_status == MavState::MAV_STATE_STANDBY)
    );
    assert_eq!(rig.core.mav_header().system_id, 7);
    assert_eq!(rig.core.mav_header().component_id, 191);
    let requests: Vec<(f32, f32, u8)> = sent
        .iter()
        .filter_map(|m| match m {
            MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
                Some((c.param1, c.param2, c.target_system))
            }
            _ => None,
        })
        .collect();
    // The streams never come (autopilot_alive is false): re-requested every 2 s.
    for id in [31.0, 36.0] {
        let n = requests
            .iter()
            .filter(|r| r.0 == id && r.1 == 10_000.0 && r.2 == 7)
            .count();
        assert_eq!(n, 2, "message {id}: {requests:?}");
    }
}

#[test]
fn parameters_list_read_set_and_refuse_out_of_range() {
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    rig.run(0.1);
    rig.take_sent();
    rig.send_from_gcs(
        MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
            target_system: AP_SYS,
            target_component: 191,
        }),
        false,
    );
    let list = param_values(&rig.take_sent());
    let names: Vec<&str> = list.iter().map(|p| p.0.as_str()).collect();
    assert_eq!(
        names,
        [
            "AADC_ENABLE",
            "AADC_ESO_W_R",
            "AADC_ESO_W_P",
            "AADC_ESO_W_Y",
            "AADC_W1",
            "AADC_W2",
            "AADC_D_S",
            "AADC_LOAD_KG"
        ]
    );
    assert!(
        list.iter()
            .enumerate()
            .all(|(i, p)| p.2 as usize == i && p.3 == 8)
    );
    assert_eq!(list[0].1, 0.0, "AADC_ENABLE starts at the configured 0");
    assert_eq!(list[2].1, 8.0);

    rig.send_from_gcs(
        MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
            param_index: -1,
            target_system: AP_SYS,
            target_component: 191,
            param_id: "AADC_W1".into(),
        }),
        false,
    );
    assert_eq!(
        param_values(&rig.take_sent()),
        vec![("AADC_W1".to_string(), 3.0, 4, 8)]
    );

    rig.set_param("AADC_ESO_W_P", 20.0, false);
    assert_eq!(param_values(&rig.take_sent())[0].1, 20.0);
    assert_eq!(rig.core.eso.bandwidth(), [8.0, 20.0, 2.0]);

    rig.set_param("AADC_ESO_W_P", 1000.0, false);
    let texts = rig.status_texts();
    let reply = param_values(&rig.take_sent());
    assert_eq!(
        reply[0].1, 20.0,
        "refused: the reply carries the unchanged value"
    );
    assert!(
        texts
            .iter()
            .any(|t| t.contains("AADC_ESO_W_P") && t.contains("out of range")),
        "{texts:?}"
    );
    assert_eq!(rig.core.eso.bandwidth(), [8.0, 20.0, 2.0]);

    // A huge value's refusal still carries the reason and the range within one STATUSTEXT.
    rig.set_param("AADC_W1", 3.4e12, false);
    let texts = rig.status_texts();
    assert!(
        texts
            .iter()
            .any(|t| t == "AADC_W1 3.4e12 out of range [0.001, 1000]"),
        "{texts:?}"
    );
    rig.take_sent();

    // Addressed to another component: not ours to answer.
    rig.send_from_gcs(
        MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
            target_system: AP_SYS,
            target_component: 1,
        }),
        false,
    );
    assert!(param_values(&rig.take_sent()).is_empty());
}

#[test]
fn gripper_command_is_acked_moves_the_gripper_and_changes_the_model_load() {
    let mut s = settings(TorqueSource::ActuatorOutputStatus);
    s.load_kg = 0.4;
    s.load_held_at_start = true;
    let mut rig = Rig::new(s);
    assert_eq!(rig.core.load_kg() as f32, 0.4);
    rig.command(MavCmd::MAV_CMD_DO_GRIPPER, 0.0, 191, false);
    assert_eq!(
        acks(&rig.take_sent()),
        vec![(
            MavCmd::MAV_CMD_DO_GRIPPER,
            MavResult::MAV_RESULT_ACCEPTED,
            GCS_SYS,
            GCS_COMP
        )]
    );
    assert_eq!(rig.core.load_kg(), 0.0);
    let raw_open = io::joint_to_raw(0.8, 1.0, 0.0);
    assert!(rig.servo_requests.contains(&ServoRequest::WriteGripper {
        id: 15,
        raw: raw_open
    }));
    rig.command(MavCmd::MAV_CMD_DO_GRIPPER, 1.0, 191, false);
    assert_eq!(acks(&rig.take_sent())[0].1, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(rig.core.load_kg() as f32, 0.4);
    rig.command(MavCmd::MAV_CMD_DO_GRIPPER, 7.0, 191, false);
    assert_eq!(acks(&rig.take_sent())[0].1, MavResult::MAV_RESULT_DENIED);
}

#[test]
fn unknown_commands_get_unsupported_and_broadcast_ones_no_answer() {
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    rig.command(MavCmd::MAV_CMD_DO_SET_SERVO, 0.0, 191, false);
    assert_eq!(
        acks(&rig.take_sent())[0].1,
        MavResult::MAV_RESULT_UNSUPPORTED
    );
    rig.command(MavCmd::MAV_CMD_DO_SET_SERVO, 0.0, 0, false);
    assert!(acks(&rig.take_sent()).is_empty());
    rig.command(MavCmd::MAV_CMD_DO_GRIPPER, 0.0, 0, false);
    assert_eq!(acks(&rig.take_sent())[0].1, MavResult::MAV_RESULT_ACCEPTED);
}

#[test]
fn with_signing_required_unsigned_sets_and_commands_are_refused() {
    let mut s = settings(TorqueSource::ActuatorOutputStatus);
    s.require_signed = true;
    let mut rig = Rig::new(s);
    rig.set_param("AADC_ENABLE", 1.0, false);
    assert_eq!(param_values(&rig.take_sent())[0].1, 0.0);
    assert!(!rig.core.params().enabled());
    rig.command(MavCmd::MAV_CMD_DO_GRIPPER, 0.0, 191, false);
    assert_eq!(acks(&rig.take_sent())[0].1, MavResult::MAV_RESULT_DENIED);
    assert_eq!(rig.core.counters().refused_unsigned, 2);
    rig.set_param("AADC_ENABLE", 1.0, true);
    assert_eq!(param_values(&rig.take_sent())[0].1, 1.0);
    assert!(rig.core.params().enabled());
}

#[test]
fn idle_goes_home_slowly_from_the_start_pose() {
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    rig.servo_raw = [2048 + 400, 2048, 2048, 2048]; // joint 1 at ~0.61 rad
    rig.run(0.5);
    assert_eq!(rig.core.state(), SupervisorState::Idle);
    let q = rig.core.commanded_pose().unwrap();
    // 0.5 rad/s for about 0.5 s from 0.614 rad.
    assert!(q[0] > 0.614 - 0.26 && q[0] < 0.614 - 0.23, "q1 = {}", q[0]);
    rig.run(2.0);
    assert!(rig.at_home());
}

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

/// With `rate_source = highres_imu` the observer takes the gyro from HIGHRES_IMU, which the
/// daemon requests; rates in ATTITUDE_QUATERNION that would bias the estimate are not used.
#[test]
fn highres_imu_as_rate_source_is_requested_and_feeds_the_observer() {
    let mut s = settings(TorqueSource::ActuatorOutputStatus);
    s.rate_source = RateSource::HighresImu;
    let mut rig = Rig::new(s);
    // Rates ramping at 0.5 rad/s² would read as J·0.5 ≈ 0.03 N·m of lumped torque.
    rig.highres_imu_with_bad_quaternion_rates = Some(0.5);
    rig.tau_lum = Vector3::new(0.3, -0.5, 0.0);
    rig.set_param("AADC_ENABLE", 1.0, false);
    rig.run(6.0);
    assert_eq!(rig.core.state(), SupervisorState::Active);
    let lum = rig.core.tau_lum();
    assert!((lum - rig.tau_lum).norm() < 0.005, "estimate {lum:?}");
    let requested: Vec<f32> = rig
        .sent
        .iter()
        .filter_map(|m| match m {
            MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
                Some(c.param1)
            }
            _ => None,
        })
        .collect();
    for id in [31.0, 105.0, 375.0] {
        assert!(
            requested.contains(&id),
            "message {id} not requested: {requested:?}"
        );
    }

    // The same rig on the quaternion's rates is off by the ramp: the test can fail.
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    rig.highres_imu_with_bad_quaternion_rates = Some(0.5);
    rig.tau_lum = Vector3::new(0.3, -0.5, 0.0);
    rig.set_param("AADC_ENABLE", 1.0, false);
    rig.run(6.0);
    let lum = rig.core.tau_lum();
    assert!((lum - rig.tau_lum).norm() > 0.02, "estimate {lum:?}");
}

/// A poll within half a period of the cycle's tick runs the cycle (the shell polls on every
/// wake-up, so a cycle runs right after a sample arrives); the timer is only needed half a
/// period after the tick, and the cadence holds.
#[test]
fn a_cycle_runs_on_any_poll_within_half_a_period_of_its_tick() {
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    let cycles = |rig: &mut Rig| {
        rig.collect();
        rig.logs.len()
    };
    rig.core.poll(0.0);
    assert_eq!(cycles(&mut rig), 1);
    assert!((rig.core.next_deadline() - 0.015).abs() < 1e-12);
    rig.core.poll(0.0049);
    assert_eq!(cycles(&mut rig), 1, "too early for the next cycle");
    rig.core.poll(0.0051);
    assert_eq!(
        cycles(&mut rig),
        2,
        "within the window before the tick at 0.01"
    );
    rig.core.poll(0.0149);
    assert_eq!(cycles(&mut rig), 2, "too early for the tick at 0.02");
    rig.core.poll(0.0249);
    assert_eq!(
        cycles(&mut rig),
        3,
        "within the window after the tick at 0.02"
    );
    rig.core.poll(0.0249);
    assert_eq!(cycles(&mut rig), 3, "the tick at 0.03 is still too far off");
    assert!((rig.core.next_deadline() - 0.035).abs() < 1e-12);
}

#[test]
fn not_armed_means_no_swing() {
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    rig.armed = false;
    rig.tau_lum = Vector3::new(0.3, 0.0, 0.0);
    rig.set_param("AADC_ENABLE", 1.0, false);
    rig.run(3.0);
    assert_eq!(rig.core.state(), SupervisorState::Idle);
    assert!(rig.at_home());
}

#[test]
fn link_cut_gives_failsafe_statustext_and_a_slow_return_home() {
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    rig.tau_lum = Vector3::new(0.0, -0.6, 0.0);
    rig.set_param("AADC_ENABLE", 1.0, false);
    rig.run(6.0);
    assert_eq!(rig.core.state(), SupervisorState::Active);
    let swung = rig.core.commanded_pose().unwrap();
    assert!(swung.iter().any(|v| v.abs() > 0.2), "{swung:?}");
    rig.take_sent();
    rig.autopilot_alive = false;
    rig.run(0.45);
    assert_eq!(
        rig.core.state(),
        SupervisorState::Active,
        "within the 0.5 s timeout"
    );
    rig.run(0.1);
    assert_eq!(rig.core.state(), SupervisorState::Failsafe);
    let texts = rig.status_texts();
    assert!(
        texts.iter().any(|t| t.contains("active -> failsafe")),
        "{texts:?}"
    );
    let hb_critical = rig.sent.iter().any(|m| matches!(m, MavMessage::HEARTBEAT(h) if h.system_status == MavState::MAV_STATE_CRITICAL));
    rig.run(1.0);
    let hb_critical = hb_critical || rig.sent.iter().any(|m| matches!(m, MavMessage::HEARTBEAT(h) if h.system_status == MavState::MAV_STATE_CRITICAL));
    assert!(hb_critical);
    let step = rig.max_step(100);
    assert!(
        step <= 0.5 * 0.01 + 1e-12,
        "return faster than 0.5 rad/s: {step}"
    );
    rig.run(10.0);
    assert!(rig.at_home());
    // The link comes back: swinging resumes.
    rig.autopilot_alive = true;
    rig.run(2.0);
    assert_eq!(rig.core.state(), SupervisorState::Active);
}

#[test]
fn a_servo_hardware_error_is_a_fault_that_holds_and_clears_only_when_disabled() {
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    rig.tau_lum = Vector3::new(0.0, -0.6, 0.0);
    rig.set_param("AADC_ENABLE", 1.0, false);
    rig.run(3.0);
    rig.servo_mode = ServoMode::Alert;
    rig.run(0.05);
    assert_eq!(rig.core.state(), SupervisorState::Fault);
    assert!(
        rig.status_texts()
            .iter()
            .any(|t| t.contains("-> fault") && t.contains("servo 12"))
    );
    let writes_before = rig.goal_writes().len();
    rig.run(1.0);
    assert_eq!(
        rig.goal_writes().len(),
        writes_before,
        "nothing commanded in fault"
    );
    rig.servo_mode = ServoMode::Follow;
    rig.run(0.5);
    assert_eq!(
        rig.core.state(),
        SupervisorState::Fault,
        "latched while enabled"
    );
    rig.set_param("AADC_ENABLE", 0.0, false);
    rig.run(0.05);
    assert_eq!(rig.core.state(), SupervisorState::Idle);
}

#[test]
fn a_servo_that_stops_answering_is_a_fault_after_a_tenth_of_a_second() {
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    rig.run(1.0);
    rig.servo_mode = ServoMode::Silent;
    rig.run(0.08);
    assert_eq!(
        rig.core.state(),
        SupervisorState::Idle,
        "late replies tolerated"
    );
    rig.run(0.04);
    assert_eq!(rig.core.state(), SupervisorState::Fault);
    assert!(
        rig.status_texts()
            .iter()
            .any(|t| t.contains("stopped answering"))
    );
}

#[test]
fn nothing_is_commanded_before_the_servos_have_been_read() {
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    rig.servo_mode = ServoMode::Silent;
    rig.run(0.02);
    assert!(rig.goal_writes().is_empty());
    assert!(rig.core.commanded_pose().is_none());
}

#[test]
fn invalid_samples_are_rejected_and_counted() {
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    rig.run(1.0);
    let ap = Rig::header(AP_SYS, AP_COMP);
    let mut bad = |f: &dyn Fn(&mut ATTITUDE_QUATERNION_DATA)| {
        let MavMessage::ATTITUDE_QUATERNION(mut a) = rig.attitude() else {
            unreachable!()
        };
        f(&mut a);
        rig.core
            .handle_mavlink(rig.t, &ap, &MavMessage::ATTITUDE_QUATERNION(a), false);
    };
    bad(&|a| a.rollspeed = f32::NAN);
    bad(&|a| a.q1 = 0.8);
    bad(&|a| a.yawspeed = 40.0);
    bad(&|a| a.time_boot_ms -= 50);
    let c = rig.core.counters();
    assert_eq!(
        (
            c.rejected_non_finite,
            c.rejected_quaternion,
            c.rejected_rates,
            c.rejected_time
        ),
        (1, 1, 1, 1)
    );
    assert!(rig.core.tau_lum().iter().all(|v| v.is_finite()));
    let pwm_zero = MavMessage::SERVO_OUTPUT_RAW(SERVO_OUTPUT_RAW_DATA::default());
    let mut rig2 = Rig::new(settings(TorqueSource::ServoOutputRaw));
    rig2.run(1.0);
    rig2.core.handle_mavlink(rig2.t, &ap, &pwm_zero, false);
    assert_eq!(rig2.core.counters().rejected_motor_reports, 1);
}

#[test]
fn one_sample_from_far_in_the_future_is_rejected_without_a_failsafe() {
    for rate_source in [RateSource::AttitudeQuaternion, RateSource::HighresImu] {
        let mut s = settings(TorqueSource::ActuatorOutputStatus);
        s.rate_source = rate_source;
        // Shorter than the 50 samples a clock restart takes, so waiting for one would show.
        s.failsafe_timeout_s = 0.3;
        let mut rig = Rig::new(s);
        if rate_source == RateSource::HighresImu {
            rig.highres_imu_with_bad_quaternion_rates = Some(0.0);
        }
        rig.tau_lum = Vector3::new(0.0, -0.6, 0.0);
        rig.set_param("AADC_ENABLE", 1.0, false);
        rig.run(3.0);
        assert_eq!(rig.core.state(), SupervisorState::Active);
        let ap = Rig::header(AP_SYS, AP_COMP);
        let hour_ahead_ms = 3_600_000;
        let outlier = match rate_source {
            RateSource::AttitudeQuaternion => {
                let MavMessage::ATTITUDE_QUATERNION(mut a) = rig.attitude() else {
                    unreachable!()
                };
                a.time_boot_ms += hour_ahead_ms;
                MavMessage::ATTITUDE_QUATERNION(a)
            }
            RateSource::HighresImu => MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
                time_usec: u64::from(rig.sample_ms + hour_ahead_ms) * 1000,
                zacc: -9.81,
                fields_updated: HighresImuUpdatedFlags::all(),
                ..Default::default()
            }),
        };
        rig.core.handle_mavlink(rig.t, &ap, &outlier, false);
        rig.logs.clear();
        rig.run(1.0);
        assert!(
            rig.logs.iter().all(|r| r.state == SupervisorState::Active),
            "{rate_source:?}: the arm left the swing for one bad timestamp"
        );
        assert_eq!(rig.core.counters().rejected_time, 1, "{rate_source:?}");
    }
}

#[test]
fn an_autopilot_clock_that_jumps_ahead_for_good_is_followed() {
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    rig.run(1.0);
    // Every sample from now on is an hour ahead: after the same count as a restart, the
    // core takes the new clock rather than going to failsafe for ever.
    rig.sample_ms += 3_600_000;
    rig.run(1.0);
    assert_eq!(rig.core.state(), SupervisorState::Idle);
    assert!(
        rig.status_texts()
            .iter()
            .any(|t| t.contains("autopilot clock jumped")),
        "{:?}",
        rig.status_texts()
    );
}

#[test]
fn a_pose_the_solver_gets_wrong_is_refused_by_the_independent_check() {
    // A brisk trajectory, so the arm meets the plane before the residual has stayed large
    // long enough for a branch search.
    let mut s = settings(TorqueSource::ActuatorOutputStatus);
    s.max_joint_accel_rad_s2 = 40.0;
    let mut rig = Rig::new(s);
    rig.core.planner = Box::new(GradientPlanner {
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

#[test]
fn telemetry_at_20_hz_with_the_interface_names() {
    let mut rig = Rig::new(settings(TorqueSource::ActuatorOutputStatus));
    rig.run(1.0);
    rig.take_sent();
    rig.run(2.0);
    let sent = rig.take_sent();
    let count = |name: &str| {
        sent.iter()
            .filter(|m| match m {
                MavMessage::DEBUG_VECT(d) => messages::name_of(&d.name) == name,
                MavMessage::NAMED_VALUE_FLOAT(n) => messages::name_of(&n.name) == name,
                _ => false,
            })
            .count()
    };
    for name in ["TAU_LUM", "TAU_CMD", "AADC_US", "AADC_STATE"] {
        assert!((39..=41).contains(&count(name)), "{name}: {}", count(name));
    }
}

#[test]
fn esc_status_needs_both_halves_of_a_hexarotor() {
    use mavlink::dialects::ardupilotmega::ESC_STATUS_DATA;
    let mut rig = Rig::new(settings(TorqueSource::EscStatus));
    rig.autopilot_alive = false;
    let ap = Rig::header(AP_SYS, AP_COMP);
    let hb = rig.heartbeat();
    rig.core.handle_mavlink(0.0, &ap, &hb, false);
    let esc = |index: u8| {
        MavMessage::ESC_STATUS(ESC_STATUS_DATA {
            time_usec: 1,
            rpm: [7000; 4],
            voltage: [0.0; 4],
            current: [0.0; 4],
            index,
        })
    };
    rig.core.handle_mavlink(0.0, &ap, &esc(0), false);
    assert!(rig.core.tau_prop.is_none());
    rig.core.handle_mavlink(0.0, &ap, &esc(4), false);
    let (tau, _) = rig.core.tau_prop.unwrap();
    assert!(tau.norm() < 1e-9, "equal speeds make no torque: {tau:?}");
}

/// The base joint parked at its bound while the torque needed lies just across it: the local
/// solve cannot get there, the escape finds the other branch and moves there slowly.
#[test]
fn branch_escape_leaves_a_base_joint_stuck_at_its_bound() {
    let mut s = settings(TorqueSource::ActuatorOutputStatus);
    s.home_pose = [-PI, 0.0, 0.0, 0.0];
    let mut rig = Rig::new(s);
    rig.servo_raw = [io::joint_to_raw(-PI, 1.0, 0.0), 2048 + 65, 2048, 2048];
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
    assert!(q[0] > 0.0, "on the other branch: q1 = {}", q[0]);
    // Always inside the constraints on the way.
    for r in &rig.logs {
        if let Some(q) = r.q_cmd {
            assert!(safety::check_pose(&PointArm, &q, 0.0).is_ok());
        }
    }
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
        std::array::from_fn(|j| io::joint_to_raw(config.servos.home_pose_rad[j], 1.0, 0.0));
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
            assert!(v2.abs() <= vmax + 1e-9, "joint {j} speed {v2}");
            assert!(
                ((v2 - v1) / dt).abs() <= amax + 1e-6,
                "joint {j} accel {}",
                (v2 - v1) / dt
            );
        }
    }
    assert!(moved > 0.1, "the arm should have swung");
}
