//! The daemon's core: a state machine without I/O (like quinn-proto). It takes decoded MAVLink
//! messages and servo outcomes with the time now, and leaves what to send in an outbox: MAVLink
//! messages, servo requests and log records. It never reads a clock: every entry point takes
//! `now_s` (seconds on the driver's monotonic clock), and the observer runs on the autopilot's
//! sample timestamps. The tokio shell (`aadc run`) and the in-process simulation drive it.

pub mod adapters;
pub mod arm;
mod branch;
mod inputs;
pub mod io;
mod messages;
pub mod params;
pub mod safety;
pub mod settings;
mod supervisor;
mod trajectory;

use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{
    MavAutopilot, MavCmd, MavMessage, MavModeFlag, MavResult, MavSeverity, MavType,
    PARAM_REQUEST_READ_DATA, PARAM_SET_DATA,
};
use nalgebra::{UnitQuaternion, Vector3};

pub use adapters::SolverPlanner;
pub use arm::{ArmPhysics, SwingPlan, SwingPlanner, SwingRequest};
pub use io::{
    Counters, CycleRecord, ServoFailure, ServoReading, ServoReadings, ServoRequest, SupervisorState,
};
pub use settings::{CoreSettings, RateSource, SettingsError, TorqueSource};

use crate::observer::{Eso, ObserverInput};
use branch::BranchEscape;
use inputs::{AttitudeSample, MotorAssembler};
use params::{PARAMS, ParamValues};
use supervisor::Conditions;
use trajectory::JointShaper;

/// Why the core could not start.
#[derive(Debug, thiserror::Error)]
pub enum CoreError {
    #[error(transparent)]
    Settings(#[from] SettingsError),
    #[error("observer: {0}")]
    Observer(#[from] crate::observer::ObserverError),
    #[error("initial parameters: {0}")]
    Params(#[from] params::ParamError),
}

/// What the core wants sent, drained by the driver after each call.
#[derive(Debug, Default)]
pub struct Outbox {
    /// To the autopilot link, with the header from [`Core::mav_header`].
    pub mavlink: Vec<MavMessage>,
    pub servo: Vec<ServoRequest>,
    pub log: Vec<CycleRecord>,
}

/// Who sent a message.
#[derive(Debug, Clone, Copy)]
struct Sender {
    system_id: u8,
    component_id: u8,
}

/// The autopilot we follow, learned from its heartbeat.
#[derive(Debug, Clone, Copy)]
struct Autopilot {
    system_id: u8,
    component_id: u8,
    armed: bool,
    last_heartbeat_s: f64,
}

/// One requested input stream and when it last came.
#[derive(Debug, Clone)]
struct Stream {
    message_id: u32,
    name: &'static str,
    rate_hz: f64,
    last_seen_s: Option<f64>,
    last_request_s: Option<f64>,
    /// Reported as stopped (so the notice goes out once per stop).
    reported_stopped: bool,
}

/// Interval between re-requests of a stream that does not come.
const STREAM_REREQUEST_S: f64 = 2.0;
/// Longest gap between observer samples that is still integrated over.
const OBSERVER_MAX_GAP_S: f64 = 0.25;
/// Reject rates beyond this (rad/s): no multirotor turns that fast; it is a bad sample.
const MAX_RATE_RAD_S: f64 = 35.0;
/// A servo counts as no longer answering after this long without a reply (and
/// `servo_miss_limit` missed reads in a row): one late reply on a busy bus is not a fault.
const SERVO_SILENCE_S: f64 = 0.1;
/// The time a PX4/ArduPilot sample clock may jump back (or ahead) before it counts as a
/// reboot (or a new clock).
const CLOCK_RESTART_AFTER: u32 = 50;
/// How much further a sample's timestamp may advance than the driver's clock since the last
/// accepted sample. Samples queued in a stalled link arrive together, each a period ahead of
/// the last; a timestamp seconds ahead is a corrupt sample, and taking it would make every
/// honest sample after it look old.
const MAX_SAMPLE_LEAD_S: f64 = 0.25;
/// A cycle runs when the driver polls within this fraction of a period of its tick, before
/// or after: a driver that polls on every event (the shell does) then runs the cycle right
/// after a sample arrives, with the freshest data and without a timer wake-up of its own
/// (at 200 Hz, wake-ups are most of the daemon's CPU time). The cadence is kept on average;
/// without samples the cycle runs half a period late.
const CYCLE_WINDOW: f64 = 0.5;

/// The daemon's state machine.
pub struct Core {
    settings: CoreSettings,
    arm: Box<dyn ArmPhysics>,
    planner: Box<dyn SwingPlanner>,
    eso: Eso,
    params: ParamValues,
    state: SupervisorState,
    autopilot: Option<Autopilot>,
    streams: Vec<Stream>,
    motors: MotorAssembler,
    /// Latest propeller torque and when it arrived.
    tau_prop: Option<(Vector3<f64>, f64)>,
    /// Latest attitude (for gravity) and rates.
    attitude: Option<UnitQuaternion<f64>>,
    rates: Vector3<f64>,
    /// Last accepted sample time of the rate source, and how many samples in a row went back
    /// or leapt ahead of it.
    last_sample_t: Option<f64>,
    backwards_in_row: u32,
    /// When the rate source last delivered an accepted sample (driver clock).
    last_data_s: Option<f64>,
    load_held: bool,
    q_meas: Option<[f64; 4]>,
    q_cmd: Option<[f64; 4]>,
    /// The swing's speed- and acceleration-limited trajectory (only while active).
    shaper: Option<JointShaper>,
    last_plan: Option<SwingPlan>,
    tau_target: Vector3<f64>,
    misses: [u32; 4],
    /// When each joint servo last answered (driver clock).
    last_answer_s: [Option<f64>; 4],
    servo_fault: Option<String>,
    /// The last reading had every joint servo answering without a hardware alert.
    servos_clean: bool,
    branch: BranchEscape,
    next_cycle_s: f64,
    next_heartbeat_s: f64,
    next_telemetry_s: f64,
    start_s: f64,
    counters: Counters,
    outbox: Outbox,
}

impl Core {
    pub fn new(
        settings: CoreSettings,
        arm: Box<dyn ArmPhysics>,
        planner: Box<dyn SwingPlanner>,
        now_s: f64,
    ) -> Result<Self, CoreError> {
        settings.validate()?;
        let eso = Eso::new(settings.inertia, settings.eso_bandwidth, OBSERVER_MAX_GAP_S)?;
        let b = settings.eso_bandwidth;
        let params = ParamValues::new([
            if settings.enable_at_start { 1.0 } else { 0.0 },
            b[0] as f32,
            b[1] as f32,
            b[2] as f32,
            settings.w1 as f32,
            settings.w2 as f32,
            settings.d_s as f32,
            settings.load_kg as f32,
        ])?;
        let rate_stream = match settings.rate_source {
            RateSource::AttitudeQuaternion => None,
            RateSource::HighresImu => Some(Stream::new(105, "HIGHRES_IMU", settings.attitude_hz)),
        };
        let mut streams = vec![Stream::new(31, "ATTITUDE_QUATERNION", settings.attitude_hz)];
        streams.extend(rate_stream);
        let (torque_id, torque_name) = settings::torque_source_message(settings.torque_source);
        streams.push(Stream::new(torque_id, torque_name, settings.actuator_hz));
        let motors = MotorAssembler::new(settings.airframe.rotor_count());
        Ok(Self {
            load_held: settings.load_held_at_start,
            arm,
            planner,
            eso,
            params,
            state: SupervisorState::Idle,
            autopilot: None,
            streams,
            motors,
            tau_prop: None,
            attitude: None,
            rates: Vector3::zeros(),
            last_sample_t: None,
            backwards_in_row: 0,
            last_data_s: None,
            q_meas: None,
            q_cmd: None,
            shaper: None,
            last_plan: None,
            tau_target: Vector3::zeros(),
            misses: [0; 4],
            last_answer_s: [None; 4],
            servo_fault: None,
            servos_clean: false,
            branch: BranchEscape::default(),
            next_cycle_s: now_s,
            next_heartbeat_s: now_s,
            next_telemetry_s: now_s,
            start_s: now_s,
            counters: Counters::default(),
            outbox: Outbox::default(),
            settings,
        })
    }

    /// The header to send our messages with: the autopilot's system id (once known), our
    /// component id.
    pub fn mav_header(&self) -> MavHeader {
        let system_id = match (self.settings.system_id, self.autopilot) {
            (0, Some(ap)) => ap.system_id,
            (0, None) => 1,
            (id, _) => id,
        };
        MavHeader {
            system_id: u32::from(system_id),
            component_id: self.settings.component_id,
            sequence: 0,
        }
    }

    /// The (system, component) of the autopilot being followed, once its heartbeat came.
    pub fn autopilot_id(&self) -> Option<(u8, u8)> {
        self.autopilot.map(|ap| (ap.system_id, ap.component_id))
    }

    pub fn state(&self) -> SupervisorState {
        self.state
    }
    pub fn counters(&self) -> &Counters {
        &self.counters
    }
    pub fn params(&self) -> &ParamValues {
        &self.params
    }
    pub fn tau_lum(&self) -> Vector3<f64> {
        self.eso.tau_lum()
    }
    pub fn commanded_pose(&self) -> Option<[f64; 4]> {
        self.q_cmd
    }
    pub fn measured_pose(&self) -> Option<[f64; 4]> {
        self.q_meas
    }
    pub fn load_kg(&self) -> f64 {
        if self.load_held {
            self.params.load_kg()
        } else {
            0.0
        }
    }
    pub fn last_plan(&self) -> Option<&SwingPlan> {
        self.last_plan.as_ref()
    }

    fn cycle_window_s(&self) -> f64 {
        CYCLE_WINDOW / self.settings.cycle_hz
    }

    /// When [`Core::poll`] next has something to do (if nothing wakes the driver before).
    pub fn next_deadline(&self) -> f64 {
        (self.next_cycle_s + self.cycle_window_s())
            .min(self.next_heartbeat_s)
            .min(self.next_telemetry_s)
    }

    /// Takes everything the core wants sent.
    pub fn drain(&mut self) -> Outbox {
        std::mem::take(&mut self.outbox)
    }

    /// A decoded MAVLink message. `signed` says whether its frame carried a valid signature.
    pub fn handle_mavlink(
        &mut self,
        now_s: f64,
        header: &MavHeader,
        msg: &MavMessage,
        signed: bool,
    ) {
        // 32-bit system ids are a non-standard extension; no autopilot or GCS of ours uses them.
        let Ok(system_id) = u8::try_from(header.system_id) else {
            return;
        };
        let header = &Sender {
            system_id,
            component_id: header.component_id,
        };
        match msg {
            MavMessage::HEARTBEAT(hb) => self.on_heartbeat(now_s, header, hb),
            MavMessage::PARAM_REQUEST_LIST(r)
                if self.addressed_to_us(r.target_system, r.target_component) =>
            {
                for i in 0..PARAMS.len() {
                    self.send_param(i);
                }
            }
            MavMessage::PARAM_REQUEST_READ(r) => self.on_param_read(r),
            MavMessage::PARAM_SET(s) => self.on_param_set(s, signed),
            MavMessage::COMMAND_LONG(c) => {
                let p = [c.param1, c.param2, c.param3, c.param4];
                let target = (c.target_system, c.target_component);
                self.on_command(header, c.command, p, target, signed);
            }
            MavMessage::COMMAND_INT(c) => {
                let p = [c.param1, c.param2, c.param3, c.param4];
                let target = (c.target_system, c.target_component);
                self.on_command(header, c.command, p, target, signed);
            }
            _ if self.is_from_autopilot(header) => self.on_autopilot_data(now_s, msg),
            _ => {}
        }
    }

    /// The outcome of a [`ServoRequest::ReadPositions`].
    pub fn handle_servo_readings(&mut self, now_s: f64, readings: &ServoReadings) {
        let s = &self.settings;
        let mut q = self.q_meas.unwrap_or([f64::NAN; 4]);
        let mut complete = true;
        for (joint, id) in s.joint_ids.iter().enumerate() {
            match readings
                .outcomes
                .iter()
                .find(|(i, _)| i == id)
                .map(|(_, r)| r)
            {
                Some(Ok(ServoReading {
                    hardware_alert: true,
                    ..
                }))
                | Some(Err(ServoFailure::HardwareAlert)) => {
                    self.servo_fault
                        .get_or_insert_with(|| format!("servo {id} hardware error"));
                    complete = false;
                }
                Some(Ok(r)) => {
                    self.misses[joint] = 0;
                    self.last_answer_s[joint] = Some(now_s);
                    q[joint] =
                        io::raw_to_joint(r.position_raw, s.signs[joint], s.zero_offsets_rad[joint]);
                }
                Some(Err(_)) | None => {
                    self.counters.servo_misses += 1;
                    self.misses[joint] += 1;
                    complete = false;
                    let silent_s = self.last_answer_s[joint].map_or(f64::INFINITY, |t| now_s - t);
                    if self.misses[joint] >= s.servo_miss_limit && silent_s >= SERVO_SILENCE_S {
                        self.servo_fault
                            .get_or_insert_with(|| format!("servo {id} stopped answering"));
                    }
                }
            }
        }
        self.servos_clean = complete;
        if complete || self.q_meas.is_some() && q.iter().all(|v| v.is_finite()) {
            self.q_meas = Some(q);
        }
    }

    /// Runs whatever is due: the control cycle, heartbeat, telemetry, stream requests.
    pub fn poll(&mut self, now_s: f64) {
        self.request_streams(now_s);
        if now_s >= self.next_cycle_s - self.cycle_window_s() {
            let dt = 1.0 / self.settings.cycle_hz;
            self.cycle(now_s, dt);
            self.next_cycle_s = advance(self.next_cycle_s, dt, now_s);
        }
        if now_s >= self.next_heartbeat_s {
            self.outbox.mavlink.push(messages::heartbeat(self.state));
            self.next_heartbeat_s = advance(self.next_heartbeat_s, 1.0, now_s);
        }
        if now_s >= self.next_telemetry_s {
            self.send_telemetry(now_s);
            self.next_telemetry_s = advance(
                self.next_telemetry_s,
                1.0 / self.settings.telemetry_hz,
                now_s,
            );
        }
    }

    // ---- inputs ----

    fn on_heartbeat(
        &mut self,
        now_s: f64,
        header: &Sender,
        hb: &mavlink::dialects::ardupilotmega::HEARTBEAT_DATA,
    ) {
        let is_autopilot = hb.autopilot != MavAutopilot::MAV_AUTOPILOT_INVALID
            && hb.mavtype != MavType::MAV_TYPE_GCS
            && hb.mavtype != MavType::MAV_TYPE_ONBOARD_CONTROLLER;
        let wanted = self.settings.system_id;
        if !is_autopilot || (wanted != 0 && header.system_id != wanted) {
            return;
        }
        let same = self.autopilot.is_some_and(|ap| {
            ap.system_id == header.system_id && ap.component_id == header.component_id
        });
        if self.autopilot.is_some() && !same {
            return; // follow the first autopilot seen
        }
        let armed = hb
            .base_mode
            .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
        if self.autopilot.is_none() {
            self.status(
                MavSeverity::MAV_SEVERITY_INFO,
                &format!("AADC: autopilot {} found", header.system_id),
            );
        }
        self.autopilot = Some(Autopilot {
            system_id: header.system_id,
            component_id: header.component_id,
            armed,
            last_heartbeat_s: now_s,
        });
    }

    fn is_from_autopilot(&self, header: &Sender) -> bool {
        self.autopilot.is_some_and(|ap| {
            ap.system_id == header.system_id && ap.component_id == header.component_id
        })
    }

    fn on_autopilot_data(&mut self, now_s: f64, msg: &MavMessage) {
        let id = match msg {
            MavMessage::ATTITUDE_QUATERNION(a) => {
                match inputs::attitude_quaternion(a, MAX_RATE_RAD_S) {
                    Ok(sample) => {
                        self.attitude = Some(sample.attitude);
                        if self.settings.rate_source == RateSource::AttitudeQuaternion {
                            self.take_rate_sample(now_s, sample);
                        }
                    }
                    Err(e) => self.count_rejection(e),
                }
                31
            }
            MavMessage::HIGHRES_IMU(imu) => {
                if self.settings.rate_source == RateSource::HighresImu {
                    match inputs::highres_imu(imu, MAX_RATE_RAD_S) {
                        Ok((t_s, rates)) => {
                            let sample = AttitudeSample {
                                t_s,
                                attitude: self.attitude.unwrap_or_default(),
                                rates,
                            };
                            self.take_rate_sample(now_s, sample);
                        }
                        Err(e) => self.count_rejection(e),
                    }
                }
                105
            }
            _ => {
                let result =
                    self.motors
                        .take(self.settings.torque_source, msg, &self.settings.airframe);
                match result {
                    Some(Ok(wrench)) => self.tau_prop = Some((wrench.torque, now_s)),
                    Some(Err(_)) => self.counters.rejected_motor_reports += 1,
                    None => {}
                }
                if result.is_none() {
                    return;
                }
                settings::torque_source_message(self.settings.torque_source).0
            }
        };
        if let Some(stream) = self.streams.iter_mut().find(|s| s.message_id == id) {
            stream.last_seen_s = Some(now_s);
            if stream.reported_stopped {
                stream.reported_stopped = false;
                let text = format!("AADC: {} resumed", stream.name);
                self.status(MavSeverity::MAV_SEVERITY_INFO, &text);
            }
        }
    }

    fn count_rejection(&mut self, e: inputs::InputError) {
        match e {
            inputs::InputError::NonFinite => self.counters.rejected_non_finite += 1,
            inputs::InputError::NotUnitQuaternion => self.counters.rejected_quaternion += 1,
            inputs::InputError::RateTooHigh => self.counters.rejected_rates += 1,
        }
    }

    /// One observer sample, at the autopilot's timestamp.
    fn take_rate_sample(&mut self, now_s: f64, sample: AttitudeSample) {
        if let (Some(t_prev), Some(data_s)) = (self.last_sample_t, self.last_data_s) {
            let back = sample.t_s <= t_prev;
            let ahead = sample.t_s - t_prev > (now_s - data_s) + MAX_SAMPLE_LEAD_S;
            if back || ahead {
                self.counters.rejected_time += 1;
                self.backwards_in_row += 1;
                if self.backwards_in_row < CLOCK_RESTART_AFTER {
                    return;
                }
                // The autopilot's clock restarted (a reboot) or moved for good: start the
                // observer afresh on the new clock.
                self.eso.reset();
                let text = if back {
                    "AADC: autopilot clock restarted"
                } else {
                    "AADC: autopilot clock jumped ahead"
                };
                self.status(MavSeverity::MAV_SEVERITY_WARNING, text);
            }
        }
        self.backwards_in_row = 0;
        let tau_prop = self.tau_prop.map(|(t, _)| t).unwrap_or_default();
        let tau_arm = match self.q_meas {
            Some(q) => self
                .arm
                .torque(&q, self.load_kg(), &self.gravity_body(&sample.attitude)),
            None => Vector3::zeros(),
        };
        let input = ObserverInput {
            t_s: sample.t_s,
            omega: sample.rates,
            tau_prop,
            tau_arm,
        };
        match self.eso.update(&input) {
            Ok(()) => {
                self.last_sample_t = Some(sample.t_s);
                self.rates = sample.rates;
                self.last_data_s = Some(now_s);
            }
            Err(crate::observer::ObserverError::TimeNotIncreasing { .. }) => {
                self.counters.rejected_time += 1
            }
            Err(_) => self.counters.rejected_non_finite += 1,
        }
    }

    fn gravity_body(&self, attitude: &UnitQuaternion<f64>) -> Vector3<f64> {
        gravity_in_body(attitude, self.settings.gravity_m_s2)
    }

    // ---- parameters and commands ----

    fn addressed_to_us(&self, target_system: u8, target_component: u8) -> bool {
        let ours = self.mav_header();
        (target_system == 0 || u32::from(target_system) == ours.system_id)
            && (target_component == 0 || target_component == ours.component_id)
    }

    fn send_param(&mut self, index: usize) {
        if let Some(v) = self.params.get(index) {
            self.outbox.mavlink.push(messages::param_value(index, v));
        }
    }

    fn on_param_read(&mut self, r: &PARAM_REQUEST_READ_DATA) {
        if !self.addressed_to_us(r.target_system, r.target_component) {
            return;
        }
        let index = if r.param_index >= 0 {
            Some(r.param_index as usize).filter(|i| *i < PARAMS.len())
        } else {
            params::index_of(&messages::name_of(&r.param_id))
        };
        if let Some(i) = index {
            self.send_param(i);
        }
    }

    fn on_param_set(&mut self, s: &PARAM_SET_DATA, signed: bool) {
        if !self.addressed_to_us(s.target_system, s.target_component) {
            return;
        }
        let name = messages::name_of(&s.param_id);
        let Some(index) = params::index_of(&name) else {
            if s.target_component == self.settings.component_id {
                self.status(
                    MavSeverity::MAV_SEVERITY_WARNING,
                    &format!("AADC: unknown parameter {name}"),
                );
            }
            return;
        };
        if self.settings.require_signed && !signed {
            self.counters.refused_unsigned += 1;
            self.status(
                MavSeverity::MAV_SEVERITY_WARNING,
                &format!("AADC: unsigned set of {name} refused"),
            );
        } else {
            match self.params.set(&name, s.param_value) {
                Ok(_) => self.apply_param(index),
                // The text names the parameter (AADC_...) and fits one STATUSTEXT.
                Err(e) => self.status(MavSeverity::MAV_SEVERITY_WARNING, &e.to_string()),
            }
        }
        self.send_param(index);
    }

    /// Carries a changed parameter into the parts that use it.
    fn apply_param(&mut self, index: usize) {
        if (1..=3).contains(&index) {
            let w = self.params.eso_bandwidth()[index - 1];
            // In range by the parameter check, so the observer accepts it.
            let _ = self.eso.set_bandwidth(index - 1, w);
        }
    }

    fn on_command(
        &mut self,
        header: &Sender,
        command: MavCmd,
        params: [f32; 4],
        (target_system, target_component): (u8, u8),
        signed: bool,
    ) {
        if !self.addressed_to_us(target_system, target_component) {
            return;
        }
        let supported = command == MavCmd::MAV_CMD_DO_GRIPPER;
        // Broadcast commands we do not handle belong to someone else: no answer.
        if target_component == 0 && !supported {
            return;
        }
        let result = if self.settings.require_signed && !signed {
            self.counters.refused_unsigned += 1;
            self.status(
                MavSeverity::MAV_SEVERITY_WARNING,
                "AADC: unsigned command refused",
            );
            MavResult::MAV_RESULT_DENIED
        } else if supported {
            self.gripper(params[1])
        } else {
            MavResult::MAV_RESULT_UNSUPPORTED
        };
        self.outbox.mavlink.push(messages::command_ack(
            command,
            result,
            header.system_id,
            header.component_id,
        ));
    }

    /// MAV_CMD_DO_GRIPPER: param2 0 = release, 1 = grab.
    fn gripper(&mut self, action: f32) -> MavResult {
        let (held, angle) = match action {
            0.0 => (false, self.settings.gripper_open_rad),
            1.0 => (true, self.settings.gripper_closed_rad),
            _ => return MavResult::MAV_RESULT_DENIED,
        };
        self.load_held = held;
        self.outbox.servo.push(ServoRequest::WriteGripper {
            id: self.settings.gripper_id,
            raw: io::joint_to_raw(angle, 1.0, 0.0),
        });
        let text = if held {
            "AADC: gripper grab"
        } else {
            "AADC: gripper release, load 0 kg"
        };
        self.status(MavSeverity::MAV_SEVERITY_INFO, text);
        MavResult::MAV_RESULT_ACCEPTED
    }

    // ---- outputs ----

    /// Queues a STATUSTEXT from the driver (a log outage, say), formatted as the core's own.
    pub fn notify(&mut self, severity: MavSeverity, text: &str) {
        self.status(severity, text);
    }

    fn status(&mut self, severity: MavSeverity, text: &str) {
        self.outbox
            .mavlink
            .push(messages::status_text(severity, text));
    }

    fn request_streams(&mut self, now_s: f64) {
        let Some(ap) = self.autopilot else { return };
        let mut notices = Vec::new();
        for s in &mut self.streams {
            let stale_after = (5.0 / s.rate_hz).max(self.settings.failsafe_timeout_s);
            let fresh = s.last_seen_s.is_some_and(|t| now_s - t <= stale_after);
            if !fresh && s.last_seen_s.is_some() && !s.reported_stopped {
                s.reported_stopped = true;
                notices.push(format!("AADC: {} stopped", s.name));
            }
            // Always once (the autopilot's own rate may be lower than ours), then while missing.
            let due = match s.last_request_s {
                None => true,
                Some(t) => !fresh && now_s - t >= STREAM_REREQUEST_S,
            };
            if due {
                s.last_request_s = Some(now_s);
                self.outbox.mavlink.push(messages::set_message_interval(
                    s.message_id,
                    s.rate_hz,
                    ap.system_id,
                    ap.component_id,
                ));
            }
        }
        for text in notices {
            self.status(MavSeverity::MAV_SEVERITY_WARNING, &text);
        }
    }

    fn send_telemetry(&mut self, now_s: f64) {
        let t = now_s - self.start_s;
        let usec = (t * 1e6) as u64;
        let ms = (t * 1e3) as u32;
        let tau_cmd = match (self.q_cmd, self.attitude) {
            (Some(q), Some(att)) => self
                .arm
                .torque(&q, self.load_kg(), &self.gravity_body(&att)),
            _ => Vector3::zeros(),
        };
        let solve_us = self.last_plan.map_or(0.0, |p| p.solve_us) as f32;
        let out = &mut self.outbox.mavlink;
        out.push(messages::debug_vect("TAU_LUM", usec, &self.eso.tau_lum()));
        out.push(messages::debug_vect("TAU_CMD", usec, &tau_cmd));
        out.push(messages::named_value_float("AADC_US", ms, solve_us));
        out.push(messages::named_value_float(
            "AADC_STATE",
            ms,
            f32::from(self.state.code()),
        ));
    }

    // ---- the control cycle ----

    fn conditions(&self, now_s: f64) -> Conditions {
        let fresh =
            |t: Option<f64>| t.is_some_and(|t| now_s - t <= self.settings.failsafe_timeout_s);
        let heartbeat_fresh = self
            .autopilot
            .is_some_and(|ap| now_s - ap.last_heartbeat_s <= self.settings.heartbeat_timeout_s);
        let data_fresh =
            fresh(self.last_data_s) && fresh(self.tau_prop.map(|(_, t)| t)) && heartbeat_fresh;
        Conditions {
            enabled: self.params.enabled(),
            armed: self.autopilot.is_some_and(|ap| ap.armed),
            data_seen: self.last_data_s.is_some(),
            data_fresh,
            servo_fault: self.servo_fault.is_some(),
            pose_known: self.q_meas.is_some(),
        }
    }

    fn cycle(&mut self, now_s: f64, dt: f64) {
        // A latched servo fault clears only when someone has disabled swinging and every joint
        // servo has answered cleanly since.
        if self.state == SupervisorState::Fault && !self.params.enabled() && self.servos_clean {
            self.servo_fault = None;
        }
        let conditions = self.conditions(now_s);
        let next = supervisor::next_state(self.state, &conditions);
        if next != self.state {
            self.on_state_change(next);
        }
        let mut solve_us = 0.0;
        let mut solver_status = "";
        let goal = match (self.state, self.q_meas) {
            (SupervisorState::Fault, _) | (_, None) => None,
            (SupervisorState::Active, Some(q_meas)) => {
                let (goal, plan) = self.swing_goal(now_s, q_meas, dt);
                if let Some(p) = plan {
                    solve_us = p.solve_us;
                    solver_status = p.status;
                }
                goal
            }
            (SupervisorState::Idle | SupervisorState::Failsafe, Some(q_meas)) => {
                self.tau_target = Vector3::zeros();
                self.branch.cancel();
                self.shaper = None;
                let from = self.q_cmd.unwrap_or(q_meas);
                Some(safety::limit_step(
                    &from,
                    &self.settings.home_pose,
                    self.settings.return_speed_rad_s,
                    dt,
                ))
            }
        };
        let commanded = goal.and_then(|q| self.command(q));
        self.outbox.servo.push(ServoRequest::ReadPositions {
            ids: self.settings.joint_ids.to_vec(),
        });
        self.outbox.log.push(CycleRecord {
            t_s: now_s - self.start_s,
            state: self.state,
            attitude: self.attitude.map_or([f64::NAN; 4], |a| {
                let q = a.quaternion();
                [q.w, q.i, q.j, q.k]
            }),
            rates: self.rates,
            tau_lum: self.eso.tau_lum(),
            tau_target: self.tau_target,
            q_cmd: commanded,
            q_meas: self.q_meas,
            solve_us,
            solver_status,
        });
    }

    /// Target torque, warm-started solve, branch escape, joint speed limit.
    fn swing_goal(
        &mut self,
        now_s: f64,
        q_meas: [f64; 4],
        dt: f64,
    ) -> (Option<[f64; 4]>, Option<SwingPlan>) {
        let g_body = self.gravity_body(&self.attitude.unwrap_or_default());
        self.tau_target = -self.eso.tau_lum();
        let from = self.q_cmd.unwrap_or(q_meas);
        let request = SwingRequest {
            tau_target: self.tau_target,
            q_now: from,
            warm_start: self.last_plan.map_or(from, |p| p.q),
            load_kg: self.load_kg(),
            g_body,
            w1: self.params.w1(),
            w2: self.params.w2(),
            d_s: self.params.d_s(),
        };
        let plan = match self.planner.plan(&request) {
            Ok(p) => p,
            Err(e) => {
                self.counters.solver_failures += 1;
                if self.counters.solver_failures.is_power_of_two() {
                    self.status(
                        MavSeverity::MAV_SEVERITY_ERROR,
                        &format!("AADC: solver: {e}"),
                    );
                }
                // Hold the present command: never guess a pose.
                return (Some(from), None);
            }
        };
        self.last_plan = Some(plan);
        let escape = self.branch.update(
            now_s,
            &request,
            &plan,
            self.planner.as_mut(),
            self.arm.as_ref(),
        );
        if escape.started {
            self.counters.branch_escapes += 1;
            self.status(MavSeverity::MAV_SEVERITY_INFO, "AADC: changing arm branch");
        }
        let s = &self.settings;
        let goal = match escape.target {
            // A branch change follows the straight path the escape checked.
            Some(q) => {
                let goal = safety::limit_step(&from, &q, s.return_speed_rad_s, dt);
                self.shaper = Some(JointShaper::at_rest(goal));
                goal
            }
            None => {
                // A refused or outside command leaves the trajectory: restart it from there.
                let shaper = match &mut self.shaper {
                    Some(sh) if sh.pose() == from => sh,
                    slot => slot.insert(JointShaper::at_rest(from)),
                };
                shaper.step_within(
                    &plan.q,
                    self.arm.limits(),
                    s.max_joint_speed_rad_s,
                    s.max_joint_accel_rad_s2,
                    dt,
                )
            }
        };
        (Some(goal), Some(plan))
    }

    /// Checks a pose independently of the solver and queues its Sync Write.
    fn command(&mut self, q: [f64; 4]) -> Option<[f64; 4]> {
        let d_s = self.params.d_s();
        let q = match safety::check_pose(self.arm.as_ref(), &q, d_s) {
            Err(safety::PoseError::AbovePlane { depth, .. })
                if d_s - depth <= safety::PROJECTION_MAX_M =>
            {
                safety::project_below_plane(self.arm.as_ref(), &q, d_s)
            }
            _ => q,
        };
        if let Err(e) = safety::check_pose(self.arm.as_ref(), &q, d_s) {
            self.counters.refused_poses += 1;
            if self.counters.refused_poses == 1 || self.counters.refused_poses.is_power_of_two() {
                self.status(
                    MavSeverity::MAV_SEVERITY_ERROR,
                    &format!("AADC: pose refused: {e}"),
                );
            }
            return None;
        }
        let s = &self.settings;
        let goals = (0..4)
            .map(|j| {
                (
                    s.joint_ids[j],
                    io::joint_to_raw(q[j], s.signs[j], s.zero_offsets_rad[j]),
                )
            })
            .collect();
        self.outbox.servo.push(ServoRequest::WriteGoals { goals });
        self.q_cmd = Some(q);
        Some(q)
    }

    fn on_state_change(&mut self, next: SupervisorState) {
        let (severity, why) = match next {
            SupervisorState::Fault => (
                MavSeverity::MAV_SEVERITY_CRITICAL,
                self.servo_fault.clone().unwrap_or_default(),
            ),
            SupervisorState::Failsafe => (
                MavSeverity::MAV_SEVERITY_CRITICAL,
                "autopilot data lost".to_string(),
            ),
            SupervisorState::Active => (MavSeverity::MAV_SEVERITY_NOTICE, "swinging".to_string()),
            SupervisorState::Idle => (MavSeverity::MAV_SEVERITY_NOTICE, "arm home".to_string()),
        };
        let text = format!("AADC: {} -> {}: {}", self.state.name(), next.name(), why);
        if self.state == SupervisorState::Fault {
            // Leaving fault: the held pose is the measured one, start from there.
            self.q_cmd = None;
        }
        if next == SupervisorState::Active {
            self.last_plan = None;
        }
        self.state = next;
        self.status(severity, &text);
    }
}

impl Stream {
    fn new(message_id: u32, name: &'static str, rate_hz: f64) -> Self {
        Self {
            message_id,
            name,
            rate_hz,
            last_seen_s: None,
            last_request_s: None,
            reported_stopped: false,
        }
    }
}

/// Gravity (`g_m_s2` along NED down) in the body frame of `attitude` (body to NED): what the
/// arm model's torque is computed with.
pub fn gravity_in_body(attitude: &UnitQuaternion<f64>, g_m_s2: f64) -> Vector3<f64> {
    attitude.inverse_transform_vector(&Vector3::new(0.0, 0.0, g_m_s2))
}

/// The next tick of a periodic timer, skipping ticks missed while the driver was late.
fn advance(due: f64, period: f64, now_s: f64) -> f64 {
    let next = due + period;
    if next > now_s { next } else { now_s + period }
}

#[cfg(test)]
mod tests;
