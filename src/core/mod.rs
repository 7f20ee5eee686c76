//! The daemon's core: a state machine without I/O (like quinn-proto). It takes decoded MAVLink
//! messages and servo outcomes with the time now, and leaves what to send in an outbox: MAVLink
//! messages, servo requests and log records. It never reads a clock: every entry point takes
//! `now_s` (seconds on the driver's monotonic clock), and the observer runs on the autopilot's
//! sample timestamps. [`crate::daemon::Daemon`] puts it together with the servo bus schedule
//! for its drivers (the tokio shell of `aadc run`, the simulation, the tests).
//!
//! Two parts: [`link`], the MAVLink endpoint (the autopilot it follows, its streams, the
//! header it sends with), and [`control`], the observer, supervisor and control cycle. This
//! module dispatches messages between them, answers the parameter protocol and commands, and
//! runs the [`timers`].

pub mod adapters;
pub mod arm;
mod authority;
mod branch;
pub mod calibration;
mod control;
pub mod effectiveness;
pub mod inputs;
pub mod interface;
mod link;
pub(crate) mod messages;
pub mod params;
pub mod safety;
pub mod servo_health;
pub mod settings;
mod supervisor;
mod timers;
mod trajectory;

use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{
    MavCmd, MavMessage, MavResult, MavSeverity, PARAM_REQUEST_READ_DATA, PARAM_SET_DATA,
};
use nalgebra::{UnitQuaternion, Vector3};

pub use adapters::SolverPlanner;
pub use arm::{ArmPhysics, SwingPlan, SwingPlanner, SwingRequest};
pub use interface::{
    Counters, CycleRecord, RegisterWrite, ServoFailure, ServoHealthReadings, ServoReading,
    ServoReadings, ServoRequest, SupervisorState,
};
pub use link::{LANDED_STATE_HZ, landed_state_in_air};
pub use messages::name_of;
pub use servo_health::ServoHealth;
pub use settings::{CoreSettings, RateSource, TorqueSource};

use crate::observer::Eso;
use control::{Control, Env};
use link::{Link, Sender};
use params::{PARAMS, ParamValues};
use timers::{Timer, Timers};

/// Why the core could not start.
#[derive(Debug, thiserror::Error)]
pub enum CoreError {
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

/// The daemon's state machine.
pub struct Core {
    settings: CoreSettings,
    params: ParamValues,
    link: Link,
    control: Control,
    timers: Timers,
    /// The time of the last [`Core::handle_timeout`], for [`Core::poll_timeout`].
    last_poll_s: f64,
    start_s: f64,
    counters: Counters,
    outbox: Outbox,
}

/// Splits the core into its control part and the environment that part works in.
macro_rules! control_env {
    ($core:expr) => {{
        let Core {
            control,
            settings,
            params,
            outbox,
            counters,
            ..
        } = $core;
        (
            control,
            Env {
                settings,
                params,
                outbox,
                counters,
            },
        )
    }};
}

impl Core {
    pub fn new(
        settings: CoreSettings,
        arm: Box<dyn ArmPhysics>,
        planner: Box<dyn SwingPlanner>,
        now_s: f64,
    ) -> Result<Self, CoreError> {
        let eso = Eso::new(
            settings.inertia,
            settings.eso_bandwidth,
            control::OBSERVER_MAX_GAP_S,
        )?;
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
            1.0,
            0.0,
            0.0,
        ])?;
        Ok(Self {
            params,
            link: Link::new(&settings),
            control: Control::new(&settings, arm, planner, eso),
            timers: Timers::new(now_s, settings.cycle_hz, settings.telemetry_hz),
            last_poll_s: now_s,
            start_s: now_s,
            counters: Counters::default(),
            outbox: Outbox::default(),
            settings,
        })
    }

    /// The header to send our messages with: the autopilot's system id (once known), our
    /// component id.
    pub fn mav_header(&self) -> MavHeader {
        self.link.mav_header()
    }

    /// The (system, component) of the autopilot being followed, once its heartbeat came.
    pub fn autopilot_id(&self) -> Option<(u8, u8)> {
        self.link
            .autopilot()
            .map(|ap| (ap.system_id, ap.component_id))
    }

    pub fn state(&self) -> SupervisorState {
        self.control.state()
    }
    pub fn counters(&self) -> &Counters {
        &self.counters
    }
    pub fn params(&self) -> &ParamValues {
        &self.params
    }
    pub fn tau_lum(&self) -> Vector3<f64> {
        self.control.tau_lum()
    }
    /// The latest hover calibration, if a settled hover has given one ([`calibration`]).
    pub fn hover_estimate(&self) -> Option<calibration::HoverEstimate> {
        self.control.hover_estimate()
    }
    pub fn commanded_pose(&self) -> Option<[f64; 4]> {
        self.control.commanded_pose()
    }
    pub fn measured_pose(&self) -> Option<[f64; 4]> {
        self.control.measured_pose()
    }
    pub fn load_kg(&self) -> f64 {
        self.control.load_kg(&self.params)
    }
    pub fn last_plan(&self) -> Option<&SwingPlan> {
        self.control.last_plan()
    }
    /// Stops the check that each servo follows its goal, for a driver whose servo readings are
    /// an assumption, not hardware: `aadc replay --arm held` answers that the arm stood still
    /// while the replayed daemon commands it, and that gap is the assumption's, not a fault.
    pub fn without_follow_watch(&mut self) {
        self.control.without_follow_watch();
    }

    /// When [`Core::handle_timeout`] next has something to do (if nothing wakes the driver
    /// before).
    pub fn poll_timeout(&self) -> f64 {
        self.timers.deadline_s(self.cycle_trigger(self.last_poll_s))
    }

    /// Takes everything the core wants sent.
    pub fn poll_outbox(&mut self) -> Outbox {
        std::mem::take(&mut self.outbox)
    }

    /// Takes only the MAVLink messages the core wants sent (the rest stays queued).
    pub fn poll_outbox_mavlink(&mut self) -> Vec<MavMessage> {
        std::mem::take(&mut self.outbox.mavlink)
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
        let sender = &Sender {
            system_id,
            component_id: header.component_id,
        };
        match msg {
            MavMessage::HEARTBEAT(hb) if self.link.on_heartbeat(now_s, sender, hb) => {
                self.status(
                    MavSeverity::MAV_SEVERITY_INFO,
                    &format!("AADC: autopilot {} found", sender.system_id),
                );
            }
            MavMessage::HEARTBEAT(_) => {}
            MavMessage::EXTENDED_SYS_STATE(s) => {
                if let Some(in_air) = self.link.on_extended_sys_state(now_s, sender, s)
                    && self.settings.swing_only_in_air
                {
                    let text = messages::landed_state_text(in_air, s.landed_state);
                    self.status(MavSeverity::MAV_SEVERITY_INFO, text);
                }
            }
            MavMessage::PARAM_REQUEST_LIST(r)
                if self
                    .link
                    .addressed_to_us(r.target_system, r.target_component) =>
            {
                for i in 0..PARAMS.len() {
                    self.send_param(i);
                }
            }
            MavMessage::PARAM_REQUEST_READ(r) => self.on_param_read(r),
            MavMessage::FILE_TRANSFER_PROTOCOL(f)
                if self
                    .link
                    .addressed_to_us(f.target_system, f.target_component) =>
            {
                let reply =
                    messages::ftp_reply(&f.payload, (sender.system_id, sender.component_id));
                self.outbox.mavlink.push(reply);
            }
            MavMessage::PARAM_SET(s) => self.on_param_set(s, signed),
            MavMessage::COMMAND_LONG(c) => {
                let p = [c.param1, c.param2, c.param3, c.param4];
                let target = (c.target_system, c.target_component);
                self.on_command(sender, c.command, p, target, signed);
            }
            MavMessage::COMMAND_INT(c) => {
                let p = [c.param1, c.param2, c.param3, c.param4];
                let target = (c.target_system, c.target_component);
                self.on_command(sender, c.command, p, target, signed);
            }
            _ if self.link.is_from_autopilot(sender) => {
                let (control, mut env) = control_env!(self);
                if let Some(id) = control.on_autopilot_data(now_s, msg, &mut env)
                    && let Some(name) = self.link.stream_seen(id, now_s)
                {
                    self.status(
                        MavSeverity::MAV_SEVERITY_INFO,
                        &format!("AADC: {name} resumed"),
                    );
                }
            }
            _ => {}
        }
    }

    /// The outcome of a [`ServoRequest::ReadPositions`].
    pub fn handle_servo_readings(&mut self, now_s: f64, readings: &ServoReadings) {
        self.control
            .handle_servo_readings(now_s, readings, &self.settings, &mut self.counters);
    }

    /// The outcome of a [`ServoRequest::ReadHealth`].
    pub fn handle_servo_health(&mut self, now_s: f64, readings: &ServoHealthReadings) {
        let (control, mut env) = control_env!(self);
        control.handle_servo_health(now_s, readings, &mut env);
    }

    /// Runs whatever is due: the control cycle, heartbeat, telemetry, stream requests.
    pub fn handle_timeout(&mut self, now_s: f64) {
        let mut stopped = Vec::new();
        self.link.request_streams(
            now_s,
            self.settings.failsafe_timeout_s,
            &mut self.outbox.mavlink,
            &mut stopped,
        );
        for name in stopped {
            self.status(
                MavSeverity::MAV_SEVERITY_WARNING,
                &format!("AADC: {name} stopped"),
            );
        }
        self.last_poll_s = now_s;
        if let Some(dt) = self.timers.fire_cycle(now_s, self.cycle_trigger(now_s)) {
            let t_s = now_s - self.start_s;
            let (control, mut env) = control_env!(self);
            control.cycle(now_s, t_s, dt, self.link.autopilot(), &mut env);
        }
        if self.timers.fire(Timer::Heartbeat, now_s) {
            self.outbox
                .mavlink
                .push(messages::heartbeat(self.control.state()));
        }
        if self.timers.fire(Timer::Telemetry, now_s) {
            let t_s = now_s - self.start_s;
            let (control, mut env) = control_env!(self);
            control.send_telemetry(t_s, &mut env);
        }
    }

    fn cycle_trigger(&self, now_s: f64) -> control::CycleTrigger {
        self.control
            .cycle_trigger(now_s, self.settings.failsafe_timeout_s)
    }

    /// Queues a STATUSTEXT from the driver (a log outage, say), formatted as the core's own.
    pub fn notify(&mut self, severity: MavSeverity, text: &str) {
        self.status(severity, text);
    }

    // ---- parameters and commands ----

    fn status(&mut self, severity: MavSeverity, text: &str) {
        self.outbox
            .mavlink
            .push(messages::status_text(severity, text));
    }

    fn send_param(&mut self, index: usize) {
        if let Some(v) = self.params.get(index) {
            self.outbox.mavlink.push(messages::param_value(index, v));
        }
    }

    fn on_param_read(&mut self, r: &PARAM_REQUEST_READ_DATA) {
        if !self
            .link
            .addressed_to_us(r.target_system, r.target_component)
        {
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
        if !self
            .link
            .addressed_to_us(s.target_system, s.target_component)
        {
            return;
        }
        let name = messages::name_of(&s.param_id);
        let Some(index) = params::index_of(&name) else {
            if s.target_component == self.link.component_id() {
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
            if let Err(e) = self.set_param(&name, s.param_value) {
                // The text names the parameter (AADC_...) and fits one STATUSTEXT.
                self.status(MavSeverity::MAV_SEVERITY_WARNING, &e.to_string());
            }
        }
        self.send_param(index);
    }

    /// Sets a parameter by the rules of PARAM_SET (the same range check; on refusal nothing
    /// changes), without a reply: what a PARAM_SET does once accepted.
    pub fn set_param(&mut self, name: &str, value: f32) -> Result<(), params::ParamError> {
        let index = self.params.set(name, value)?;
        self.apply_param(index);
        Ok(())
    }

    /// Carries a changed parameter into the parts that use it.
    fn apply_param(&mut self, index: usize) {
        if (1..=3).contains(&index) {
            let w = self.params.eso_bandwidth()[index - 1];
            self.control.set_bandwidth(index - 1, w);
        }
    }

    fn on_command(
        &mut self,
        sender: &Sender,
        command: MavCmd,
        params: [f32; 4],
        (target_system, target_component): (u8, u8),
        signed: bool,
    ) {
        if !self.link.addressed_to_us(target_system, target_component) {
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
            // MAV_CMD_DO_GRIPPER: param2 0 = release, 1 = grab.
            let (control, mut env) = control_env!(self);
            if control.gripper(params[1], &mut env) {
                MavResult::MAV_RESULT_ACCEPTED
            } else {
                MavResult::MAV_RESULT_DENIED
            }
        } else {
            MavResult::MAV_RESULT_UNSUPPORTED
        };
        self.outbox.mavlink.push(messages::command_ack(
            command,
            result,
            sender.system_id,
            sender.component_id,
        ));
    }
}

/// Gravity (`g_m_s2` along NED down) in the body frame of `attitude` (body to NED): what the
/// arm model's torque is computed with.
pub fn gravity_in_body(attitude: &UnitQuaternion<f64>, g_m_s2: f64) -> Vector3<f64> {
    attitude.inverse_transform_vector(&Vector3::new(0.0, 0.0, g_m_s2))
}

#[cfg(test)]
mod tests;
