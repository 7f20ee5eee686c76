//! The replay itself: the daemon's core, built as `aadc sim` builds it, fed a recording's
//! frames at their arrival times and polled at its own deadlines in between, as the shell
//! polls it on every event and timer. The core reads the autopilot's sample times
//! (`time_boot_ms`, `time_usec`) from the messages, as in flight, so the observer integrates
//! the recording's own time.
//!
//! A recording holds no servo replies, so the replay answers the core's position reads
//! itself, by one of two assumptions ([`ArmAssumption`]): the arm stayed at the home pose (it
//! did in a flight with `AADC_ENABLE = 0`: the daemon holds it there), or the servos reached
//! every goal the replayed daemon commanded, as its shaped trajectory says. Either way the
//! commanded trajectory goes on from the core's last command, and the recorded vehicle did not
//! answer the replayed swing: its attitude, rates and motor outputs are the flight's.
//!
//! The replay drives the [`Core`] itself, not the `daemon::Daemon` layer around it: what that
//! layer adds is the servo bus schedule (instructions, replies and their timing on the wire),
//! and a recording has no bus to schedule; the core's own calling contract (`handle_*`,
//! `handle_timeout`, `poll_outbox`, `poll_timeout`) is the same one the layer drives.

use std::borrow::Cow;

use mavlink::MessageData as _;
use mavlink::dialects::ardupilotmega::{
    ATTITUDE_DATA, ATTITUDE_QUATERNION_DATA, MavMessage, MavType,
};
use nalgebra::UnitQuaternion;

use super::census::{self, Source};
use super::clock::{self, Clock};
use super::input::Frame;
use crate::config::Config;
use crate::core::interface::joint_to_raw;
use crate::core::{
    Core, CoreSettings, Counters, CycleRecord, ServoHealth, ServoHealthReadings, ServoReading,
    ServoReadings, ServoRequest, name_of, params,
};

/// Where the replay says the arm was when the core reads the servos.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ArmAssumption {
    /// At the home pose throughout: right for a flight with AADC_ENABLE = 0, where the
    /// daemon held it there, so the observer sees the arm the vehicle really carried.
    Held,
    /// At each goal the replayed daemon commanded: right when the recorded flight swung with
    /// the same commands (a replay of a flight with its own parameters).
    Follows,
}

impl ArmAssumption {
    /// What the report says the replay assumed.
    pub fn describe(self) -> &'static str {
        match self {
            ArmAssumption::Held => {
                "the arm stood still throughout (`--arm held`, at the home pose unless `--arm-pose` says \
                 otherwise: as in a flight with AADC_ENABLE = 0, where the daemon holds it at home), so the \
                 observer sees the torque of the arm the vehicle really carried; the commanded trajectory \
                 goes on as if each shaped goal were reached, and the daemon's check that each servo follows \
                 its goal is off (the gap between goal and reading is this assumption's, not a fault)"
            }
            ArmAssumption::Follows => {
                "the servos reached every goal the replayed daemon commanded, as its shaped trajectory \
                 says (`--arm follows`: right when the recorded flight swung with these commands)"
            }
        }
    }
}

/// How to replay.
#[derive(Debug, Clone)]
pub struct Options {
    /// Parameters fixed for the whole replay, applied by the rules of PARAM_SET, in order.
    /// AADC_ENABLE is 1 unless set here.
    pub sets: Vec<(String, f32)>,
    pub arm: ArmAssumption,
    /// Where the arm stood for [`ArmAssumption::Held`], rad (default: the home pose).
    pub held_pose: Option<[f64; 4]>,
}

/// One cycle of the replayed daemon.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    pub record: CycleRecord,
    /// The solver's pose this cycle, before shaping, if it solved.
    pub q_plan: Option<[f64; 4]>,
    pub iterations: Option<u32>,
    /// The recording daemon's own TAU_LUM telemetry, held from its last report, if the tlog
    /// has it.
    pub recorded_tau_lum: Option<[f64; 3]>,
}

/// What the replay produced.
#[derive(Debug, Clone)]
pub struct Replay {
    pub rows: Vec<Row>,
    /// The core's STATUSTEXTs: `(t s, text)`.
    pub statustexts: Vec<(f64, String)>,
    pub counters: Counters,
    /// The autopilot followed, `(system, component)`.
    pub autopilot: (u8, u8),
    /// Frames given to the core, and the recording's span, s.
    pub frames_fed: usize,
    pub span_s: f64,
    /// Recorded PARAM_SETs of parameters the replay fixes, not applied: `(t s, name, value)`.
    pub ignored_sets: Vec<(f64, String, f32)>,
    /// Recorded PARAM_SETs passed to the core: `(t s, name, value)`.
    pub recorded_sets: Vec<(f64, String, f32)>,
    /// The replay's clock: the recorder's clock steps taken out, the silences kept.
    pub clock: Clock,
    /// The parameters the replay started with, after `--set`: `(name, value)`.
    pub params: Vec<(&'static str, f32)>,
    /// The recording daemon's own frames (not fed to the core).
    pub own_frames: usize,
    /// Who sent what in the recording.
    pub sources: Vec<Source>,
    /// Senders whose ATTITUDE (Euler angles) the replay turned into ATTITUDE_QUATERNION, as
    /// they sent none.
    pub attitude_from_euler: EulerSenders,
}

/// Senders whose ATTITUDE the replay feeds as ATTITUDE_QUATERNION: `(system, component,
/// frames)`.
pub type EulerSenders = Vec<(u8, u8, usize)>;

/// ATTITUDE's Euler angles (roll about x, pitch about y, yaw about z, applied yaw first: the
/// MAVLink convention) as the quaternion ATTITUDE_QUATERNION carries, same time and rates.
pub fn attitude_as_quaternion(a: &ATTITUDE_DATA) -> ATTITUDE_QUATERNION_DATA {
    let q =
        UnitQuaternion::from_euler_angles(f64::from(a.roll), f64::from(a.pitch), f64::from(a.yaw));
    ATTITUDE_QUATERNION_DATA {
        time_boot_ms: a.time_boot_ms,
        q1: q.w as f32,
        q2: q.i as f32,
        q3: q.j as f32,
        q4: q.k as f32,
        rollspeed: a.rollspeed,
        pitchspeed: a.pitchspeed,
        yawspeed: a.yawspeed,
        repr_offset_q: [0.0; 4],
    }
}

/// The frames the core is fed: as recorded, except that a sender that sent ATTITUDE and no
/// ATTITUDE_QUATERNION has each ATTITUDE fed as ATTITUDE_QUATERNION. ArduPilot streams only
/// ATTITUDE unless a link asks for the quaternion, so a ground station's log of it has no
/// other attitude; the angles are the same estimate. Returns the senders so converted.
fn with_quaternions<'a>(
    frames: &'a [Frame],
    sources: &[Source],
) -> (Cow<'a, [Frame]>, EulerSenders) {
    let converted: EulerSenders = sources
        .iter()
        .filter(|s| {
            s.count_of(&[ATTITUDE_QUATERNION_DATA::ID]) == 0 && s.count_of(&[ATTITUDE_DATA::ID]) > 0
        })
        .map(|s| {
            (
                s.system,
                s.component,
                s.count_of(&[ATTITUDE_DATA::ID]) as usize,
            )
        })
        .collect();
    if converted.is_empty() {
        return (Cow::Borrowed(frames), converted);
    }
    let fed = frames
        .iter()
        .map(|f| match &f.message {
            MavMessage::ATTITUDE(a)
                if converted.iter().any(|c| {
                    (u32::from(c.0), c.1) == (f.header.system_id, f.header.component_id)
                }) =>
            {
                Frame {
                    message: MavMessage::ATTITUDE_QUATERNION(attitude_as_quaternion(a)),
                    ..f.clone()
                }
            }
            _ => f.clone(),
        })
        .collect();
    (Cow::Owned(fed), converted)
}

/// The configuration the daemon is replayed with: as `aadc sim`'s, the solver without its
/// wall-clock budget, so that the replay does not depend on how busy the machine is.
pub fn replay_config(config: &Config) -> Config {
    let mut c = config.clone();
    c.solver.max_time_us = 0;
    c
}

/// The servos as the replay answers for them.
struct Servos {
    ids: [u8; 4],
    home_raw: [i32; 4],
    goal_raw: [i32; 4],
    arm: ArmAssumption,
}

impl Servos {
    fn new(s: &CoreSettings, arm: ArmAssumption, held_pose: Option<[f64; 4]>) -> Self {
        let pose = held_pose.unwrap_or(s.home_pose);
        let home_raw: [i32; 4] =
            std::array::from_fn(|j| joint_to_raw(pose[j], s.signs[j], s.zero_offsets_rad[j]));
        Self {
            ids: s.joint_ids,
            home_raw,
            goal_raw: home_raw,
            arm,
        }
    }

    fn read(&self, ids: &[u8]) -> ServoReadings {
        let outcomes = ids
            .iter()
            .map(|id| {
                let j = self.ids.iter().position(|i| i == id);
                let raw = match (self.arm, j) {
                    (ArmAssumption::Held, Some(j)) => self.home_raw[j],
                    (ArmAssumption::Follows, Some(j)) => self.goal_raw[j],
                    (_, None) => 2048,
                };
                (
                    *id,
                    Ok(ServoReading {
                        position_raw: raw,
                        // The flight log holds poses, not velocities.
                        velocity_raw: None,
                        hardware_alert: false,
                    }),
                )
            })
            .collect();
        ServoReadings { outcomes }
    }
}

struct Run {
    core: Core,
    servos: Servos,
    rows: Vec<Row>,
    statustexts: Vec<(f64, String)>,
    recorded_tau_lum: Option<[f64; 3]>,
}

impl Run {
    /// Polls the core at `now_s` and carries out what it asked for.
    fn step(&mut self, now_s: f64) {
        self.core.handle_timeout(now_s);
        let out = self.core.poll_outbox();
        for request in out.servo {
            match request {
                ServoRequest::WriteGoals { goals } => {
                    for (id, raw) in goals {
                        if let Some(j) = self.servos.ids.iter().position(|i| *i == id) {
                            self.servos.goal_raw[j] = raw;
                        }
                    }
                }
                ServoRequest::ReadPositions { ids } => {
                    let readings = self.servos.read(&ids);
                    self.core.handle_servo_readings(now_s, &readings);
                }
                // The flight log holds no servo registers: the servos are taken as well.
                ServoRequest::ReadHealth { ids, .. } => {
                    let outcomes = ids.into_iter().map(|id| (id, Ok(ServoHealth::WELL)));
                    let health = ServoHealthReadings {
                        outcomes: outcomes.collect(),
                    };
                    self.core.handle_servo_health(now_s, &health);
                }
                ServoRequest::WriteGripper { .. } | ServoRequest::Restore { .. } => {}
            }
        }
        for msg in out.mavlink {
            if let MavMessage::STATUSTEXT(s) = msg {
                self.statustexts.push((now_s, name_of(&s.text)));
            }
        }
        let plan = self.core.last_plan().copied();
        for record in out.log {
            let solved = record.solve_us > 0.0;
            self.rows.push(Row {
                q_plan: plan.filter(|_| solved).map(|p| p.q),
                iterations: plan.filter(|_| solved).map(|p| p.iterations),
                recorded_tau_lum: self.recorded_tau_lum,
                record,
            });
        }
    }
}

/// Replays `frames` (in file order) through the daemon's core configured by `config`.
/// `file` names the recording in errors.
pub fn replay(
    frames: &[Frame],
    config: &Config,
    options: &Options,
    file: &str,
) -> anyhow::Result<Replay> {
    let config = replay_config(config);
    let settings = CoreSettings::from_config(&config)?;
    if let Some(q) = &options.held_pose {
        // A pose the arm stood at is within its joints' reach. (The propeller plane is the
        // swing's rule, not the arm's: no plane here.)
        let arm = crate::model::ArmModel::new(&config);
        crate::core::safety::check_pose(&arm, q, f64::NEG_INFINITY).map_err(|e| {
            anyhow::anyhow!(
                "--arm-pose: {e} (joints counted from 0; the limits are arm.q_min_rad and arm.q_max_rad)"
            )
        })?;
    }
    let servos = Servos::new(&settings, options.arm, options.held_pose);
    let mut core = crate::sim::daemon::build(&config, 0.0)?;
    if options.arm == ArmAssumption::Held {
        core.without_follow_watch();
    }
    let mut run = Run {
        core,
        servos,
        rows: Vec::new(),
        statustexts: Vec::new(),
        recorded_tau_lum: None,
    };
    let mut fixed = vec!["AADC_ENABLE".to_string()];
    run.core.set_param("AADC_ENABLE", 1.0)?;
    for (name, value) in &options.sets {
        run.core
            .set_param(name, *value)
            .map_err(|e| anyhow::anyhow!("--set {name}={value}: {e}"))?;
        fixed.push(name.clone());
    }
    if frames.is_empty() {
        anyhow::bail!("{file}: no MAVLink frames to replay");
    }
    let sources = census::of(frames);
    let (fed, attitude_from_euler) = with_quaternions(frames, &sources);
    let clock = clock::of(&fed);
    let mut now = 0.0;
    let mut result = Replay {
        rows: Vec::new(),
        statustexts: Vec::new(),
        counters: Counters::default(),
        autopilot: (0, 0),
        frames_fed: 0,
        span_s: 0.0,
        ignored_sets: Vec::new(),
        recorded_sets: Vec::new(),
        clock: Clock::default(),
        own_frames: 0,
        sources,
        attitude_from_euler,
        params: params::PARAMS
            .iter()
            .enumerate()
            .map(|(i, p)| (p.name, run.core.params().get(i).unwrap_or(f32::NAN)))
            .collect(),
    };
    let mut heartbeats: Vec<(u32, u8, MavType)> = Vec::new();
    for (f, &t) in fed.iter().zip(&clock.times_s) {
        now = t;
        while run.core.poll_timeout() <= now {
            let due = run.core.poll_timeout();
            run.step(due);
        }
        let ours = run.core.mav_header();
        if f.header.component_id == ours.component_id && f.header.system_id == ours.system_id {
            result.own_frames += 1;
            if let MavMessage::DEBUG_VECT(v) = &f.message
                && name_of(&v.name) == "TAU_LUM"
            {
                run.recorded_tau_lum = Some([v.x, v.y, v.z].map(f64::from));
            }
            continue;
        }
        match &f.message {
            MavMessage::PARAM_SET(p) if params::index_of(&name_of(&p.param_id)).is_some() => {
                let entry = (now, name_of(&p.param_id), p.param_value);
                if fixed.contains(&entry.1) {
                    result.ignored_sets.push(entry);
                    continue;
                }
                result.recorded_sets.push(entry);
            }
            MavMessage::HEARTBEAT(hb)
                if !heartbeats
                    .iter()
                    .any(|h| h.0 == f.header.system_id && h.1 == f.header.component_id) =>
            {
                heartbeats.push((f.header.system_id, f.header.component_id, hb.mavtype));
            }
            _ => {}
        }
        run.core
            .handle_mavlink(now, &f.header, &f.message, f.signed);
        result.frames_fed += 1;
        run.step(now);
    }
    let Some(autopilot) = run.core.autopilot_id() else {
        let seen: Vec<String> = heartbeats
            .iter()
            .map(|(s, c, t)| format!("{s}/{c} ({t:?})"))
            .collect();
        anyhow::bail!(
            "{file}: no autopilot in the recording: {} frames, heartbeats from {} — none from an autopilot \
             (a heartbeat with an autopilot type, not a ground station or onboard controller{}). Heard:{}",
            frames.len(),
            if seen.is_empty() {
                "nobody".to_string()
            } else {
                seen.join(", ")
            },
            if settings.system_id != 0 {
                format!(", of system {} as configured", settings.system_id)
            } else {
                String::new()
            },
            census::heard(&result.sources, 8)
        );
    };
    if let Some(why) = census::missing_inputs(&census::of(&fed), autopilot, &settings, file) {
        anyhow::bail!(why);
    }
    result.autopilot = autopilot;
    result.clock = clock;
    result.span_s = now;
    result.counters = run.core.counters().clone();
    result.rows = run.rows;
    result.statustexts = run.statustexts;
    Ok(result)
}
