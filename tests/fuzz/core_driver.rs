//! Drives the daemon's [`Core`] with an arbitrary run — decoded MAVLink messages from the
//! autopilot, a ground station or a stranger, servo readings and time steps, in any order —
//! and checks after every step what must hold whatever comes in:
//! - nothing panics;
//! - every goal the core queues is the pose it says it commanded ([`Core::commanded_pose`]),
//!   that pose passes the core's own [`safety::check_pose`] (joint limits, propeller plane
//!   at the `AADC_D_S` in force), and the raw goals are that pose to the tick;
//! - a core in fault before and after a step queued no goal (it holds, commanding nothing);
//! - every MAVLink float the core sends (telemetry, parameter values) is finite.
//!
//! Shared by the cargo-fuzz target (`tests/fuzz/fuzz_targets/core.rs`) and a short seeded run in
//! the normal tests (`tests/core_fuzz.rs`), through `#[path]`.

use aadc::config::{Config, RateSource, TorqueSource};
use aadc::core::{
    ArmPhysics, Core, CoreSettings, ServoFailure, ServoReading, ServoReadings, ServoRequest,
    SolverPlanner, SupervisorState, interface, safety,
};
use aadc::model::ArmModel;
use arbitrary::{Arbitrary, Result, Unstructured};
use mavlink::dialects::ardupilotmega::*;
use mavlink::{MavHeader, MavlinkVersion, Message};

/// A float as a fuzzer should pick it: mostly in a flight's range, sometimes anything.
#[derive(Debug, Clone, Copy)]
pub struct F(pub f32);

impl<'a> Arbitrary<'a> for F {
    fn arbitrary(u: &mut Unstructured<'a>) -> Result<Self> {
        Ok(F(match u.int_in_range(0..=7u8)? {
            0 => f32::from_bits(u.arbitrary()?),
            1 => *u.choose(&[
                0.0,
                -0.0,
                f32::NAN,
                f32::INFINITY,
                f32::NEG_INFINITY,
                f32::MAX,
                f32::MIN_POSITIVE,
            ])?,
            2 | 3 => f32::from(u.arbitrary::<i16>()?) / 1000.0,
            _ => f32::from(u.arbitrary::<i8>()?) / 127.0,
        }))
    }
}

fn floats<const N: usize>(v: [F; N]) -> [f32; N] {
    v.map(|f| f.0)
}

/// Who a message claims to come from.
#[derive(Debug, Arbitrary)]
pub enum From {
    Autopilot,
    GroundStation,
    Other(u8, u8),
}

impl From {
    fn header(&self, sequence: u8) -> MavHeader {
        let (system_id, component_id) = match *self {
            From::Autopilot => (1, 1),
            From::GroundStation => (255, 190),
            From::Other(s, c) => (s, c),
        };
        MavHeader {
            system_id: system_id.into(),
            component_id,
            sequence,
        }
    }
}

/// The messages the core reads, with fields a fuzzer can steer.
#[derive(Debug, Arbitrary)]
pub enum Msg {
    Heartbeat {
        autopilot: bool,
        gcs: bool,
        armed: bool,
    },
    AttitudeQuaternion {
        t_ms: u32,
        q: [F; 4],
        rates: [F; 3],
    },
    HighresImu {
        t_us: u64,
        gyro: [F; 3],
    },
    ActuatorOutputStatus {
        t_us: u64,
        active: u8,
        u: [F; 8],
    },
    ServoOutputRaw {
        port: u8,
        pwm: [u16; 8],
    },
    EscStatus {
        index: u8,
        rpm: [i32; 4],
    },
    ParamSet {
        name: u8,
        value: F,
        target: (u8, u8),
    },
    ParamRequestRead {
        name: u8,
        index: i16,
    },
    ParamRequestList,
    Command {
        long: bool,
        which: u8,
        params: [F; 7],
        target: (u8, u8),
    },
    /// Any message the ardupilotmega dialect knows, decoded from arbitrary payload bytes.
    Raw {
        id: u32,
        payload: Vec<u8>,
    },
}

/// The `k`th name of the daemon's parameter table, and past its end a name it does not know.
fn param_name(k: u8) -> &'static str {
    let params = &aadc::core::params::PARAMS;
    params
        .get(usize::from(k) % (params.len() + 1))
        .map_or("AADC_BOGUS", |p| p.name)
}
const COMMANDS: [MavCmd; 4] = [
    MavCmd::MAV_CMD_DO_GRIPPER,
    MavCmd::MAV_CMD_REQUEST_MESSAGE,
    MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
    MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
];
/// Message ids the core or its inputs read; [`Msg::Raw`] mostly picks one of these.
const READ_IDS: [u32; 11] = [0, 20, 21, 23, 31, 36, 75, 76, 105, 291, 375];

impl Msg {
    fn message(&self) -> Option<MavMessage> {
        Some(match self {
            Msg::Heartbeat {
                autopilot,
                gcs,
                armed,
            } => MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                mavtype: if *gcs {
                    MavType::MAV_TYPE_GCS
                } else {
                    MavType::MAV_TYPE_HEXAROTOR
                },
                autopilot: if *autopilot {
                    MavAutopilot::MAV_AUTOPILOT_PX4
                } else {
                    MavAutopilot::MAV_AUTOPILOT_INVALID
                },
                base_mode: if *armed {
                    MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED
                } else {
                    MavModeFlag::empty()
                },
                ..Default::default()
            }),
            Msg::AttitudeQuaternion { t_ms, q, rates } => {
                let [q1, q2, q3, q4] = floats(*q);
                let [rollspeed, pitchspeed, yawspeed] = floats(*rates);
                MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
                    time_boot_ms: *t_ms,
                    q1,
                    q2,
                    q3,
                    q4,
                    rollspeed,
                    pitchspeed,
                    yawspeed,
                    ..Default::default()
                })
            }
            Msg::HighresImu { t_us, gyro } => {
                let [xgyro, ygyro, zgyro] = floats(*gyro);
                MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
                    time_usec: *t_us,
                    xgyro,
                    ygyro,
                    zgyro,
                    ..Default::default()
                })
            }
            Msg::ActuatorOutputStatus { t_us, active, u } => {
                let mut actuator = [0.0f32; 32];
                actuator[..8].copy_from_slice(&floats(*u));
                MavMessage::ACTUATOR_OUTPUT_STATUS(ACTUATOR_OUTPUT_STATUS_DATA {
                    time_usec: *t_us,
                    active: u32::from(*active),
                    actuator,
                })
            }
            Msg::ServoOutputRaw { port, pwm } => {
                MavMessage::SERVO_OUTPUT_RAW(SERVO_OUTPUT_RAW_DATA {
                    port: *port % 2,
                    servo1_raw: pwm[0],
                    servo2_raw: pwm[1],
                    servo3_raw: pwm[2],
                    servo4_raw: pwm[3],
                    servo5_raw: pwm[4],
                    servo6_raw: pwm[5],
                    servo7_raw: pwm[6],
                    servo8_raw: pwm[7],
                    ..Default::default()
                })
            }
            Msg::EscStatus { index, rpm } => MavMessage::ESC_STATUS(ESC_STATUS_DATA {
                index: *index % 8,
                rpm: *rpm,
                ..Default::default()
            }),
            Msg::ParamSet {
                name,
                value,
                target,
            } => MavMessage::PARAM_SET(PARAM_SET_DATA {
                param_value: value.0,
                target_system: target.0 % 3,
                target_component: if target.1 % 2 == 0 { 191 } else { target.1 },
                param_id: param_name(*name).into(),
                param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
            }),
            Msg::ParamRequestRead { name, index } => {
                MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
                    param_index: *index,
                    target_system: 1,
                    target_component: 191,
                    param_id: param_name(*name).into(),
                })
            }
            Msg::ParamRequestList => MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
                target_system: 1,
                target_component: 191,
            }),
            Msg::Command {
                long,
                which,
                params,
                target,
            } => {
                let command = COMMANDS[usize::from(*which) % COMMANDS.len()];
                let [param1, param2, param3, param4, param5, param6, param7] = floats(*params);
                let target_system = target.0 % 3;
                let target_component = if target.1 % 2 == 0 { 191 } else { target.1 };
                if *long {
                    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                        command,
                        param1,
                        param2,
                        param3,
                        param4,
                        param5,
                        param6,
                        param7,
                        target_system,
                        target_component,
                        confirmation: 0,
                    })
                } else {
                    MavMessage::COMMAND_INT(COMMAND_INT_DATA {
                        command,
                        param1,
                        param2,
                        param3,
                        param4,
                        x: param5 as i32,
                        y: param6 as i32,
                        z: param7,
                        target_system,
                        target_component,
                        ..Default::default()
                    })
                }
            }
            Msg::Raw { id, payload } => {
                let id = if id % 4 == 0 {
                    *id >> 2
                } else {
                    READ_IDS[(*id >> 2) as usize % READ_IDS.len()]
                };
                MavMessage::parse(MavlinkVersion::V2, id, payload).ok()?
            }
        })
    }
}

/// One servo's answer to a position read.
#[derive(Debug, Arbitrary)]
pub enum Answer {
    Position { offset: i16, alert: bool },
    AnyPosition(i32),
    NoReply,
    Corrupt,
    HardwareAlert,
    Missing,
}

/// One step of a run.
#[derive(Debug, Arbitrary)]
pub enum Step {
    /// The clock moves on by `ms` and the driver polls, as the shell does on a wake-up.
    Wait {
        ms: u8,
    },
    /// A long silence (seconds).
    Pause {
        s: u8,
    },
    Mavlink {
        from: From,
        msg: Msg,
        signed: bool,
    },
    /// The outcome of a position read, one answer per joint servo (and a stranger's).
    Servos {
        answers: [Answer; 4],
        stranger: Option<(u8, i32)>,
    },
    /// Many autopilot samples at the rates PX4 sends, so that a run gets airborne.
    Fly {
        ms: u8,
        roll: F,
        pitch: F,
        u: [F; 6],
    },
}

/// How the run's daemon is configured: the choices that change the core's paths.
#[derive(Debug, Arbitrary)]
pub struct Setup {
    pub rate: bool,
    pub torque: u8,
    pub enable_at_start: bool,
    pub payload: bool,
}

/// A failed invariant.
pub fn violation(what: String) -> ! {
    panic!("core invariant violated: {what}")
}

struct Rig {
    core: Core,
    arm: Box<dyn ArmPhysics>,
    config: Config,
    now_s: f64,
    sequence: u8,
    sample_ms: u32,
    goals_seen: u64,
}

impl Rig {
    fn new(setup: &Setup) -> Rig {
        let mut config = Config::default();
        config.solver.max_time_us = 0; // iteration cap only: a run is repeatable
        config.mavlink.rate_source = if setup.rate {
            RateSource::HighresImu
        } else {
            RateSource::AttitudeQuaternion
        };
        config.mavlink.torque_source = match setup.torque % 3 {
            0 => TorqueSource::ActuatorOutputStatus,
            1 => TorqueSource::ServoOutputRaw,
            _ => TorqueSource::EscStatus,
        };
        config.daemon.enable_at_start = setup.enable_at_start;
        config.arm.payload_kg = if setup.payload { 0.4 } else { 0.0 };
        let settings = CoreSettings::from_config(&config).expect("the default configuration");
        let core = Core::new(
            settings,
            Box::new(ArmModel::new(&config)),
            Box::new(SolverPlanner::new(&config).expect("the default solver")),
            0.0,
        )
        .expect("the default core");
        Rig {
            core,
            arm: Box::new(ArmModel::new(&config)),
            config,
            now_s: 0.0,
            sequence: 0,
            sample_ms: 0,
            goals_seen: 0,
        }
    }

    fn mavlink(&mut self, from: &From, msg: &MavMessage, signed: bool) {
        self.sequence = self.sequence.wrapping_add(1);
        let header = from.header(self.sequence);
        self.core.handle_mavlink(self.now_s, &header, msg, signed);
    }

    fn step(&mut self, step: &Step) {
        let before = self.core.state();
        match step {
            Step::Wait { ms } => {
                self.now_s += f64::from(*ms) * 1e-3;
                self.core.handle_timeout(self.now_s);
            }
            Step::Pause { s } => {
                self.now_s += f64::from(*s);
                self.core.handle_timeout(self.now_s);
            }
            Step::Mavlink { from, msg, signed } => {
                if let Some(m) = msg.message() {
                    self.mavlink(from, &m, *signed);
                }
            }
            Step::Servos { answers, stranger } => {
                let s = &self.config.servos;
                let mut outcomes: Vec<(u8, std::result::Result<ServoReading, ServoFailure>)> =
                    Vec::new();
                for (id, a) in s.joint_ids.iter().zip(answers) {
                    let r = match a {
                        Answer::Position { offset, alert } => Ok(ServoReading {
                            position_raw: 2048 + i32::from(*offset) / 8,
                            velocity_raw: Some(i32::from(*offset)),
                            hardware_alert: *alert,
                        }),
                        Answer::AnyPosition(raw) => Ok(ServoReading {
                            position_raw: *raw,
                            velocity_raw: Some(*raw),
                            hardware_alert: false,
                        }),
                        Answer::NoReply => Err(ServoFailure::NoReply),
                        Answer::Corrupt => Err(ServoFailure::Corrupt),
                        Answer::HardwareAlert => Err(ServoFailure::HardwareAlert),
                        Answer::Missing => continue,
                    };
                    outcomes.push((*id, r));
                }
                if let Some((id, raw)) = stranger {
                    outcomes.push((
                        *id,
                        Ok(ServoReading {
                            position_raw: *raw,
                            velocity_raw: None,
                            hardware_alert: false,
                        }),
                    ));
                }
                self.core
                    .handle_servo_readings(self.now_s, &ServoReadings { outcomes });
            }
            Step::Fly { ms, roll, pitch, u } => {
                // 4 ms apart: attitude and rates as the autopilot's estimator gives them, the
                // motor outputs, a heartbeat now and then; the core polled after each.
                for k in 0..(u32::from(*ms) / 4).max(1) {
                    self.now_s += 0.004;
                    self.sample_ms = self.sample_ms.wrapping_add(4);
                    let (r, p) = (
                        f64::from(roll.0).clamp(-1.0, 1.0) * 0.2,
                        f64::from(pitch.0).clamp(-1.0, 1.0) * 0.2,
                    );
                    let q = nalgebra::UnitQuaternion::from_euler_angles(r, p, 0.0);
                    let att = MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
                        time_boot_ms: self.sample_ms,
                        q1: q.w as f32,
                        q2: q.i as f32,
                        q3: q.j as f32,
                        q4: q.k as f32,
                        rollspeed: 0.01 * roll.0,
                        pitchspeed: 0.01 * pitch.0,
                        yawspeed: 0.0,
                        ..Default::default()
                    });
                    self.mavlink(&From::Autopilot, &att, false);
                    let imu = MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
                        time_usec: u64::from(self.sample_ms) * 1000,
                        xgyro: 0.01 * roll.0,
                        ygyro: 0.01 * pitch.0,
                        ..Default::default()
                    });
                    self.mavlink(&From::Autopilot, &imu, false);
                    // Each output's pulse in µs, as PX4 sends it (the paper vehicle's pulse is
                    // linear in rotor speed: 1000 + 1000·u).
                    let mut speed = [0.0f32; 32];
                    for (a, v) in speed.iter_mut().zip(u) {
                        *a = 0.6 + 0.05 * v.0.clamp(-1.0, 1.0);
                    }
                    let actuator = speed.map(|u| 1000.0 + 1000.0 * u);
                    let out = MavMessage::ACTUATOR_OUTPUT_STATUS(ACTUATOR_OUTPUT_STATUS_DATA {
                        time_usec: u64::from(self.sample_ms) * 1000,
                        active: 6,
                        actuator,
                    });
                    self.mavlink(&From::Autopilot, &out, false);
                    let pwm = |i: usize| actuator[i] as u16;
                    let raw = MavMessage::SERVO_OUTPUT_RAW(SERVO_OUTPUT_RAW_DATA {
                        servo1_raw: pwm(0),
                        servo2_raw: pwm(1),
                        servo3_raw: pwm(2),
                        servo4_raw: pwm(3),
                        servo5_raw: pwm(4),
                        servo6_raw: pwm(5),
                        ..Default::default()
                    });
                    self.mavlink(&From::Autopilot, &raw, false);
                    for index in [0u8, 4] {
                        let rpm = std::array::from_fn(|i| {
                            (8000.0 * actuator[(usize::from(index) + i) % 6]) as i32
                        });
                        let esc = MavMessage::ESC_STATUS(ESC_STATUS_DATA {
                            index,
                            rpm,
                            ..Default::default()
                        });
                        self.mavlink(&From::Autopilot, &esc, false);
                    }
                    if k % 64 == 0 {
                        let hb = Msg::Heartbeat {
                            autopilot: true,
                            gcs: false,
                            armed: true,
                        }
                        .message()
                        .unwrap();
                        self.mavlink(&From::Autopilot, &hb, false);
                    }
                    self.core.handle_timeout(self.now_s);
                    self.check(before);
                }
                return;
            }
        }
        self.check(before);
    }

    /// The invariants of the module doc, on what the last step queued.
    fn check(&mut self, before: SupervisorState) {
        let out = self.core.poll_outbox();
        let after = self.core.state();
        let s = &self.config.servos;
        for request in &out.servo {
            let ServoRequest::WriteGoals { goals } = request else {
                continue;
            };
            self.goals_seen += 1;
            if before == SupervisorState::Fault && after == SupervisorState::Fault {
                violation(format!("goals {goals:?} queued in fault"));
            }
            let Some(q) = self.core.commanded_pose() else {
                violation(format!("goals {goals:?} queued with no commanded pose"));
            };
            let d_s = self.core.params().d_s();
            if let Err(e) = safety::check_pose(self.arm.as_ref(), &q, d_s) {
                violation(format!("queued pose {q:?} fails the safety check: {e}"));
            }
            let want: Vec<(u8, i32)> = (0..4)
                .map(|j| {
                    (
                        s.joint_ids[j],
                        interface::joint_to_raw(q[j], s.signs[j], s.zero_offsets_rad[j]),
                    )
                })
                .collect();
            if *goals != want {
                violation(format!(
                    "raw goals {goals:?} are not the commanded pose {q:?} ({want:?})"
                ));
            }
        }
        for m in &out.mavlink {
            let bad = match m {
                MavMessage::PARAM_VALUE(p) => !p.param_value.is_finite(),
                MavMessage::DEBUG_VECT(d) => ![d.x, d.y, d.z].iter().all(|v| v.is_finite()),
                MavMessage::NAMED_VALUE_FLOAT(v) => !v.value.is_finite(),
                _ => false,
            };
            if bad {
                violation(format!("non-finite value sent: {m:?}"));
            }
        }
    }
}

/// Runs `data` (a [`Setup`], then [`Step`]s to the end) through the core; panics (with the reason) on a broken invariant. Returns how
/// many goal sets the run queued, for the seeded test's coverage check.
pub fn run(data: &[u8]) -> u64 {
    let mut u = Unstructured::new(data);
    let Ok(setup) = Setup::arbitrary(&mut u) else {
        return 0;
    };
    let mut rig = Rig::new(&setup);
    // Every run starts from a flying vehicle with the servos answering at home, so that the
    // steps reach the swing rather than only the parsers.
    let prologue = [
        Step::Mavlink {
            from: From::Autopilot,
            msg: Msg::Heartbeat {
                autopilot: true,
                gcs: false,
                armed: true,
            },
            signed: false,
        },
        Step::Servos {
            answers: [0, 1, 2, 3].map(|_| Answer::Position {
                offset: 0,
                alert: false,
            }),
            stranger: None,
        },
        Step::Fly {
            ms: 200,
            roll: F(0.3),
            pitch: F(-0.2),
            u: [F(0.5), F(-0.5), F(0.2), F(0.0), F(0.1), F(-0.3)],
        },
    ];
    for step in &prologue {
        rig.step(step);
    }
    while !u.is_empty() {
        let Ok(step) = Step::arbitrary(&mut u) else {
            break;
        };
        rig.step(&step);
    }
    rig.goals_seen
}
