//! The core's control part: the observer fed with the autopilot's samples, the measured and
//! commanded arm poses, the supervisor, and the control cycle (target torque, warm-started
//! solve, branch escape, trajectory limits, independent pose check, Sync Write request).
//! It sends nothing itself: what it wants said or done goes into the [`Env`] it is given.

use dynamixel::xm430;
use mavlink::MessageData;
use mavlink::dialects::ardupilotmega::{
    ATTITUDE_QUATERNION_DATA, HIGHRES_IMU_DATA, MavMessage, MavSeverity,
};
use nalgebra::{Matrix3, UnitQuaternion, Vector3};

use super::arm::{ArmPhysics, SwingPlan, SwingPlanner, SwingRequest};
use super::authority::{SpinGuard, SpinLimits, Stance, TorqueSlew};
use super::branch::BranchEscape;
use super::calibration::{HoverCalibration, HoverEstimate, HoverSample};
use super::effectiveness::{Authority, arm_tilt_torque};
use super::inputs::{self, AttitudeSample, MotorReader};
use super::interface::{
    self, Counters, CycleRecord, ServoFailure, ServoHealthReadings, ServoReading, ServoReadings,
    ServoRequest, SupervisorState,
};
use super::link::Autopilot;
use super::params::ParamValues;
use super::servo_health::{self, HEALTH_READ_PERIOD_S, Verdict};
use super::settings::{CoreSettings, RateSource};
use super::supervisor::{self, Conditions};
use super::trajectory::JointShaper;
use super::{Outbox, messages, safety};
use crate::observer::{Eso, ObserverError, ObserverInput};

/// Longest gap between observer samples that is still integrated over.
pub const OBSERVER_MAX_GAP_S: f64 = 0.25;
/// Reject rates beyond this (rad/s): no multirotor turns that fast; it is a bad sample.
const MAX_RATE_RAD_S: f64 = 35.0;
/// Joint velocities beyond this (rad/s) are no reading: twice the XM430-W350's no-load speed.
const MAX_JOINT_RATE_RAD_S: f64 = 10.0;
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

/// The arm has caught up with the solver's goal when the command is this close to it and the
/// servos this close to the command, on every joint (rad): then a large residual is the
/// solver's, not the arm's lag.
const CAUGHT_UP_RAD: f64 = 0.05;

/// A health read put off this many of its periods (no gap between cycles long enough for it)
/// goes out whatever it delays.
const HEALTH_OVERDUE_PERIODS: f64 = 2.0;

/// In failsafe the way home keeps at least this fraction of the return speed.
const FAILSAFE_MIN_SPEED_FRACTION: f64 = 0.5;

/// When the control cycle may run within its window ([`super::timers`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CycleTrigger {
    /// No sample stream to follow (none yet, or it stopped): the first poll in the window.
    AnyPoll,
    /// The sample the cycle will use has come: as soon as the window opens.
    SampleIn,
    /// The stream runs but this cycle's sample has not come: when it does, or at the end of
    /// the window without it.
    AwaitSample,
}

/// What the control part works with but does not own: the settings, the live parameters,
/// where its messages and requests go, and the counters.
pub struct Env<'a> {
    pub settings: &'a CoreSettings,
    pub params: &'a ParamValues,
    pub outbox: &'a mut Outbox,
    pub counters: &'a mut Counters,
}

impl Env<'_> {
    pub fn status(&mut self, severity: MavSeverity, text: &str) {
        self.outbox
            .mavlink
            .push(messages::status_text(severity, text));
    }
}

/// The control part's state.
pub struct Control {
    arm: Box<dyn ArmPhysics>,
    pub(super) planner: Box<dyn SwingPlanner>,
    pub(super) eso: Eso,
    state: SupervisorState,
    motors: MotorReader,
    /// Latest propeller torque (at the thrust-constant scale in force) and when it arrived.
    pub(super) tau_prop: Option<(Vector3<f64>, f64)>,
    /// The total thrust of the same report, N.
    thrust_n: f64,
    hover: HoverCalibration,
    /// Latest attitude (for gravity) and rates.
    attitude: Option<UnitQuaternion<f64>>,
    /// When the latest attitude arrived (driver clock): with the gyro from HIGHRES_IMU the
    /// rate samples keep coming when ATTITUDE_QUATERNION stops, and a stale attitude is a
    /// wrong gravity direction for the arm's model torque.
    attitude_s: Option<f64>,
    rates: Vector3<f64>,
    /// Last accepted sample time of the rate source, and how many samples in a row went back
    /// or leapt ahead of it.
    last_sample_t: Option<f64>,
    backwards_in_row: u32,
    /// When the rate source last delivered an accepted sample (driver clock).
    last_data_s: Option<f64>,
    /// Every input the cycle needs (attitude, rates, motor outputs, heartbeat) has been fresh
    /// at once: from then on, inputs that stop are a failsafe.
    inputs_were_complete: bool,
    /// An accepted sample of the rate source has come since the last cycle.
    sample_since_cycle: bool,
    load_held: bool,
    q_meas: Option<[f64; 4]>,
    /// Joint velocities of the last reading, rad/s, when every joint reported a plausible one.
    qd_meas: Option<[f64; 4]>,
    q_cmd: Option<[f64; 4]>,
    /// The swing's speed- and acceleration-limited trajectory (only while active).
    shaper: Option<JointShaper>,
    last_plan: Option<SwingPlan>,
    tau_target: Vector3<f64>,
    misses: [u32; 4],
    /// When each joint servo last answered (driver clock).
    last_answer_s: [Option<f64>; 4],
    servo_fault: Option<String>,
    /// Hardware causes found by the health read after the fault latched on another (a servo
    /// that stopped following before its overload was read), each said once.
    later_fault_causes: Vec<String>,
    /// Whether the servos go where they are sent (`None`: not judged, see
    /// [`Control::without_follow_watch`]).
    follow: Option<safety::FollowWatch>,
    /// The last position reading had every joint servo answering.
    positions_clean: bool,
    /// The last health reading had every joint servo answering, none of them a fault.
    health_clean: bool,
    /// Each joint servo's Alert bit in the last position reading.
    alerted: [bool; 4],
    /// A health read is wanted at the next cycle (an Alert bit newly set), and when the
    /// periodic one is next due (a period after the last answer).
    health_now: bool,
    health_due_s: Option<f64>,
    /// The error bits each joint servo is warned of (kept its torque for), 0 for none.
    warned: [u8; 4],
    /// Each joint servo has refused a health read (said once: its registers go unjudged).
    health_refused: [bool; 4],
    branch: BranchEscape,
    /// Whether the vehicle spins (or has only just stopped) faster than the swing's hover
    /// model holds.
    spin: SpinGuard,
    /// The swing's target torque on its way back after a stand-down.
    slew: TorqueSlew,
    /// How much of the observer's disturbance the swing cancels.
    authority: Authority,
}

impl Control {
    pub fn new(
        settings: &CoreSettings,
        arm: Box<dyn ArmPhysics>,
        planner: Box<dyn SwingPlanner>,
        eso: Eso,
    ) -> Self {
        Self {
            arm,
            planner,
            eso,
            state: SupervisorState::Idle,
            motors: MotorReader::new(settings.motor_map()),
            tau_prop: None,
            thrust_n: 0.0,
            hover: HoverCalibration::default(),
            attitude: None,
            attitude_s: None,
            rates: Vector3::zeros(),
            last_sample_t: None,
            backwards_in_row: 0,
            last_data_s: None,
            inputs_were_complete: false,
            sample_since_cycle: false,
            load_held: settings.load_held_at_start,
            q_meas: None,
            qd_meas: None,
            q_cmd: None,
            shaper: None,
            last_plan: None,
            tau_target: Vector3::zeros(),
            misses: [0; 4],
            last_answer_s: [None; 4],
            servo_fault: None,
            later_fault_causes: Vec::new(),
            follow: Some(safety::FollowWatch::default()),
            positions_clean: false,
            health_clean: false,
            alerted: [false; 4],
            health_now: false,
            health_due_s: None,
            warned: [0; 4],
            health_refused: [false; 4],
            branch: BranchEscape::new(&settings.home_pose),
            spin: SpinGuard::default(),
            slew: TorqueSlew::default(),
            authority: Authority::default(),
        }
    }

    pub fn state(&self) -> SupervisorState {
        self.state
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
    pub fn last_plan(&self) -> Option<&SwingPlan> {
        self.last_plan.as_ref()
    }

    /// Stops judging whether the servos follow their goals; see [`Core::without_follow_watch`].
    ///
    /// [`Core::without_follow_watch`]: super::Core::without_follow_watch
    pub fn without_follow_watch(&mut self) {
        self.follow = None;
    }

    pub fn hover_estimate(&self) -> Option<HoverEstimate> {
        self.hover.latest()
    }

    /// The payload the model counts: the configured one while the gripper holds it.
    pub fn load_kg(&self, params: &ParamValues) -> f64 {
        if self.load_held {
            params.load_kg()
        } else {
            0.0
        }
    }

    /// What the next cycle waits for: while the rate source streams, each cycle follows the
    /// sample it uses, as soon as that sample has come.
    pub fn cycle_trigger(&self, now_s: f64, failsafe_timeout_s: f64) -> CycleTrigger {
        let streaming = self
            .last_data_s
            .is_some_and(|t| now_s - t <= failsafe_timeout_s);
        match (streaming, self.sample_since_cycle) {
            (false, _) => CycleTrigger::AnyPoll,
            (true, true) => CycleTrigger::SampleIn,
            (true, false) => CycleTrigger::AwaitSample,
        }
    }

    /// Carries a changed observer bandwidth (`axis` 0..3) into the observer.
    pub fn set_bandwidth(&mut self, axis: usize, w: f64) {
        // In range by the parameter check, so the observer accepts it.
        let _ = self.eso.set_bandwidth(axis, w);
    }

    /// MAV_CMD_DO_GRIPPER's action (param2): 0 = release, 1 = grab; false if neither.
    pub fn gripper(&mut self, action: f32, env: &mut Env) -> bool {
        let s = env.settings;
        let (held, angle) = match action {
            0.0 => (false, s.gripper_open_rad),
            1.0 => (true, s.gripper_closed_rad),
            _ => return false,
        };
        self.load_held = held;
        env.outbox.servo.push(ServoRequest::WriteGripper {
            id: s.gripper_id,
            raw: interface::joint_to_raw(angle, 1.0, 0.0),
        });
        let text = if held {
            "AADC: gripper grab"
        } else {
            "AADC: gripper release, load 0 kg"
        };
        env.status(MavSeverity::MAV_SEVERITY_INFO, text);
        true
    }

    /// A message from the autopilot; returns the id of the stream it counts for, if any.
    pub fn on_autopilot_data(
        &mut self,
        now_s: f64,
        msg: &MavMessage,
        env: &mut Env,
    ) -> Option<u32> {
        let rate_source = env.settings.rate_source;
        match msg {
            MavMessage::ATTITUDE_QUATERNION(a) => {
                match inputs::attitude_quaternion(a, MAX_RATE_RAD_S) {
                    Ok(sample) => {
                        self.attitude = Some(sample.attitude);
                        self.attitude_s = Some(now_s);
                        if rate_source == RateSource::AttitudeQuaternion {
                            self.take_rate_sample(now_s, sample, env);
                        }
                    }
                    Err(e) => count_rejection(env.counters, e),
                }
                Some(ATTITUDE_QUATERNION_DATA::ID)
            }
            MavMessage::HIGHRES_IMU(imu) => {
                if rate_source == RateSource::HighresImu {
                    match inputs::highres_imu(imu, MAX_RATE_RAD_S) {
                        Ok((t_s, rates)) => {
                            let sample = AttitudeSample {
                                t_s,
                                attitude: self.attitude.unwrap_or_default(),
                                rates,
                            };
                            self.take_rate_sample(now_s, sample, env);
                        }
                        Err(e) => count_rejection(env.counters, e),
                    }
                }
                Some(HIGHRES_IMU_DATA::ID)
            }
            _ => {
                let speeds = self.motors.take(msg)?;
                match speeds.map(|w| env.settings.airframe.wrench_from_speeds(&w)) {
                    Ok(Ok(wrench)) => {
                        let scale = env.params.kf_scale();
                        self.tau_prop = Some((wrench.torque * scale, now_s));
                        self.thrust_n = wrench.thrust * scale;
                    }
                    _ => env.counters.rejected_motor_reports += 1,
                }
                Some(inputs::torque_source_message(env.settings.torque_source).0)
            }
        }
    }

    /// One observer sample, at the autopilot's timestamp.
    fn take_rate_sample(&mut self, now_s: f64, sample: AttitudeSample, env: &mut Env) {
        if let (Some(t_prev), Some(data_s)) = (self.last_sample_t, self.last_data_s) {
            let back = sample.t_s <= t_prev;
            let ahead = sample.t_s - t_prev > (now_s - data_s) + MAX_SAMPLE_LEAD_S;
            if back || ahead {
                env.counters.rejected_time += 1;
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
                env.status(MavSeverity::MAV_SEVERITY_WARNING, text);
            }
        }
        self.backwards_in_row = 0;
        let tau_prop = self.tau_prop.map(|(t, _)| t).unwrap_or_default();
        let load_kg = self.load_kg(env.params);
        let g_body = gravity_body(env.settings, &sample.attitude);
        let mut input = ObserverInput {
            t_s: sample.t_s,
            omega: sample.rates,
            tau_prop,
            tau_arm: Vector3::zeros(),
            arm_momentum: Vector3::zeros(),
            arm_inertia: Matrix3::zeros(),
        };
        if let Some(q) = self.q_meas {
            input.tau_arm = self.arm_torque_known(&q, load_kg, &g_body, env.params);
            if env.settings.observer_arm_motion {
                input.arm_inertia = self.arm.locked_inertia(&q, load_kg);
                if let Some(qd) = self.qd_meas {
                    input.arm_momentum = self.arm.momentum(&q, &qd, load_kg);
                }
            }
        }
        match self.eso.update(&input) {
            Ok(()) => {
                self.last_sample_t = Some(sample.t_s);
                self.rates = sample.rates;
                self.last_data_s = Some(now_s);
                self.sample_since_cycle = true;
                self.calibrate(sample.t_s, tau_prop, &g_body, env);
            }
            Err(ObserverError::TimeNotIncreasing { .. }) => env.counters.rejected_time += 1,
            Err(_) => env.counters.rejected_non_finite += 1,
        }
    }

    /// The arm's torque the observer takes as known at pose `q`: its model torque and the
    /// static offset the hover calibration found.
    fn arm_torque_known(
        &self,
        q: &[f64; 4],
        load_kg: f64,
        g_body: &Vector3<f64>,
        params: &ParamValues,
    ) -> Vector3<f64> {
        let [ofs_r, ofs_p] = params.tau_offset_nm();
        self.arm.torque(q, load_kg, g_body) + Vector3::new(ofs_r, ofs_p, 0.0)
    }

    /// The hover calibration's sample after an observer update; says so when an estimate is
    /// ready.
    fn calibrate(
        &mut self,
        t_s: f64,
        tau_prop: Vector3<f64>,
        g_body: &Vector3<f64>,
        env: &mut Env,
    ) {
        let g = env.settings.gravity_m_s2;
        let sample = HoverSample {
            t_s,
            rates_rad_s: self.rates,
            residual_rad_s: self.rates - self.eso.omega_hat(),
            tau_lum_nm: self.eso.tau_lum(),
            tau_prop_nm: tau_prop,
            thrust_n: if self.tau_prop.is_some() {
                self.thrust_n
            } else {
                0.0
            },
            cos_tilt: g_body.z / g,
            weight_n: (env.settings.mass_kg + self.load_kg(env.params)) * g,
            swinging: self.state == SupervisorState::Active || self.q_meas.is_none(),
        };
        let p = env.params;
        if self.hover.update(&sample, p.kf_scale(), p.tau_offset_nm())
            && let Some(e) = self.hover.latest()
        {
            env.status(
                MavSeverity::MAV_SEVERITY_INFO,
                &format!(
                    "AADC: hover cal KF_SCALE {:.3} OFS {:.3} {:.3}",
                    e.kf_scale, e.tau_offset_nm[0], e.tau_offset_nm[1]
                ),
            );
        }
    }

    /// The outcome of a [`ServoRequest::ReadPositions`].
    pub fn handle_servo_readings(
        &mut self,
        now_s: f64,
        readings: &ServoReadings,
        s: &CoreSettings,
        counters: &mut Counters,
    ) {
        let mut q = self.q_meas.unwrap_or([f64::NAN; 4]);
        let mut qd = [f64::NAN; 4];
        let mut complete = true;
        for (joint, id) in s.joint_ids.iter().enumerate() {
            let outcome = readings.of(*id);
            // The Alert bit says a hardware error stands, not which nor whether the torque is
            // off: a newly set one brings the health read forward, which judges it.
            let alert = matches!(
                outcome,
                Some(Ok(ServoReading {
                    hardware_alert: true,
                    ..
                })) | Some(Err(ServoFailure::HardwareAlert))
            );
            self.health_now |= alert && !self.alerted[joint];
            self.alerted[joint] = alert;
            match outcome {
                Some(Ok(r)) => {
                    self.misses[joint] = 0;
                    self.last_answer_s[joint] = Some(now_s);
                    q[joint] = interface::raw_to_joint(
                        r.position_raw,
                        s.signs[joint],
                        s.zero_offsets_rad[joint],
                    );
                    if let Some(v) = r.velocity_raw {
                        let v_rad_s = s.signs[joint] * xm430::velocity_raw_to_rad_s(v);
                        if v_rad_s.abs() <= MAX_JOINT_RATE_RAD_S {
                            qd[joint] = v_rad_s;
                        }
                    }
                }
                Some(Err(_)) | None => {
                    counters.servo_misses += 1;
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
        self.positions_clean = complete;
        if complete || self.q_meas.is_some() && q.iter().all(|v| v.is_finite()) {
            self.q_meas = Some(q);
        }
        // A servo that answers but does not go where it is sent (goals lost; a reboot's torque
        // off is read from its registers) is a fault too; in fault nothing is sent, so nothing
        // is judged.
        // A reading with a joint missing leaves the watch as it was (silence has its rule).
        match self.q_cmd {
            Some(cmd) if self.state != SupervisorState::Fault => {
                if let Some(j) = complete
                    .then(|| self.follow.as_mut()?.update(now_s, &cmd, &q))
                    .flatten()
                {
                    let id = s.joint_ids[j];
                    self.servo_fault
                        .get_or_insert_with(|| format!("servo {id} not following"));
                }
            }
            _ => self.follow.iter_mut().for_each(safety::FollowWatch::reset),
        }
        // The arm's momentum needs every joint's velocity of this reading: otherwise it is
        // unknown, and the observer goes without it.
        self.qd_meas = qd.iter().all(|v| v.is_finite()).then_some(qd);
    }

    /// The outcome of a [`ServoRequest::ReadHealth`]: each joint servo judged by
    /// [`servo_health::judge`]. A fault latches as a silent servo's does; a warning is said
    /// once when it starts (and counted), and again when it ends, the swing going on.
    pub fn handle_servo_health(
        &mut self,
        now_s: f64,
        readings: &ServoHealthReadings,
        env: &mut Env,
    ) {
        self.health_due_s = Some(now_s + HEALTH_READ_PERIOD_S);
        let mut clean = true;
        for (joint, id) in env.settings.joint_ids.iter().enumerate() {
            let outcome = readings.of(*id);
            // A refusal is said once, loudly: the torque-off check is blind for that servo
            // (a servo that refuses the daemon's form; start-up probes it, so this is new).
            if let Some(Err(ServoFailure::Refused { error_number })) = outcome
                && !std::mem::replace(&mut self.health_refused[joint], true)
            {
                env.status(
                    MavSeverity::MAV_SEVERITY_ERROR,
                    &format!("AADC: servo {id} refuses health read (error {error_number})"),
                );
            }
            // No answer says nothing of the registers: the position reads judge silence.
            let Some(Ok(health)) = outcome else {
                clean = false;
                continue;
            };
            match servo_health::judge(health) {
                Verdict::Fault(cause) => {
                    clean = false;
                    let text = format!("servo {id} {}", cause.describe());
                    match &self.servo_fault {
                        None => self.servo_fault = Some(text),
                        Some(latched)
                            if *latched != text && !self.later_fault_causes.contains(&text) =>
                        {
                            env.status(
                                MavSeverity::MAV_SEVERITY_CRITICAL,
                                &format!("AADC: {text}"),
                            );
                            self.later_fault_causes.push(text);
                        }
                        Some(_) => {}
                    }
                }
                Verdict::Warning { bits } => {
                    if bits & !self.warned[joint] != 0 {
                        env.counters.servo_warnings += 1;
                        env.status(
                            MavSeverity::MAV_SEVERITY_WARNING,
                            &format!(
                                "AADC: servo {id} {} warning: swinging on",
                                xm430::hardware_error::short(bits)
                            ),
                        );
                    }
                    self.warned[joint] = bits;
                }
                Verdict::Healthy => {
                    if self.warned[joint] != 0 {
                        env.status(
                            MavSeverity::MAV_SEVERITY_INFO,
                            &format!("AADC: servo {id} warning cleared"),
                        );
                    }
                    self.warned[joint] = 0;
                }
            }
        }
        self.health_clean = clean;
    }

    /// Joint servos warning now ([`Control::handle_servo_health`]).
    pub fn servos_warning(&self) -> usize {
        self.warned.iter().filter(|&&b| b != 0).count()
    }

    /// DEBUG_VECT and NAMED_VALUE_FLOAT telemetry, `t_s` after start.
    pub fn send_telemetry(&self, t_s: f64, env: &mut Env) {
        let usec = (t_s * 1e6) as u64;
        let ms = (t_s * 1e3) as u32;
        let tau_cmd = match (self.q_cmd, self.attitude) {
            (Some(q), Some(att)) => self.arm.torque(
                &q,
                self.load_kg(env.params),
                &gravity_body(env.settings, &att),
            ),
            _ => Vector3::zeros(),
        };
        let solve_us = self.last_plan.map_or(0.0, |p| p.solve_us) as f32;
        let out = &mut env.outbox.mavlink;
        out.push(messages::debug_vect("TAU_LUM", usec, &self.eso.tau_lum()));
        out.push(messages::debug_vect("TAU_CMD", usec, &tau_cmd));
        let auth = self.authority.authority();
        out.push(messages::debug_vect(
            "AADC_AUTH",
            usec,
            &Vector3::new(auth.x, auth.y, 0.0),
        ));
        out.push(messages::named_value_float("AADC_US", ms, solve_us));
        out.push(messages::named_value_float(
            "AADC_STATE",
            ms,
            f32::from(self.state.code()),
        ));
        out.push(messages::named_value_float(
            "AADC_SWARN",
            ms,
            self.servos_warning() as f32,
        ));
        if let Some(e) = self.hover.latest() {
            out.push(messages::named_value_float(
                "AADC_KF",
                ms,
                e.kf_scale as f32,
            ));
            let [r, p] = e.tau_offset_nm;
            out.push(messages::debug_vect(
                "TAU_OFS",
                usec,
                &Vector3::new(r, p, 0.0),
            ));
        }
    }

    fn conditions(&self, now_s: f64, autopilot: Option<&Autopilot>, env: &Env) -> Conditions {
        let s = env.settings;
        let fresh = |t: Option<f64>| t.is_some_and(|t| now_s - t <= s.failsafe_timeout_s);
        let heartbeat_fresh =
            autopilot.is_some_and(|ap| now_s - ap.last_heartbeat_s <= s.heartbeat_timeout_s);
        let data_fresh = fresh(self.last_data_s)
            && fresh(self.attitude_s)
            && fresh(self.tau_prop.map(|(_, t)| t))
            && heartbeat_fresh;
        Conditions {
            enabled: env.params.enabled(),
            armed: autopilot.is_some_and(|ap| ap.armed),
            in_air: !s.swing_only_in_air || autopilot.is_none_or(|ap| ap.in_air().unwrap_or(true)),
            data_seen: self.inputs_were_complete || data_fresh,
            data_fresh,
            servo_fault: self.servo_fault.is_some(),
            pose_known: self.q_meas.is_some(),
        }
    }

    /// One control cycle at `now_s` (`t_s` after start), `dt` after the last.
    pub fn cycle(
        &mut self,
        now_s: f64,
        t_s: f64,
        dt: f64,
        autopilot: Option<&Autopilot>,
        env: &mut Env,
    ) {
        self.sample_since_cycle = false;
        // A latched servo fault clears only when someone has disabled swinging and every joint
        // servo has answered cleanly since, its torque on and no fault in its registers.
        if self.state == SupervisorState::Fault
            && !env.params.enabled()
            && self.positions_clean
            && self.health_clean
        {
            self.servo_fault = None;
            self.later_fault_causes.clear();
        }
        let conditions = self.conditions(now_s, autopilot, env);
        self.inputs_were_complete |= conditions.data_fresh;
        let next = supervisor::next_state(self.state, &conditions);
        if next != self.state {
            self.on_state_change(next, env);
        }
        let mut solve_us = 0.0;
        let mut solver_status = None;
        let goal = match (self.state, self.q_meas) {
            (SupervisorState::Fault, _) | (_, None) => None,
            (SupervisorState::Active, Some(q_meas)) => {
                let (goal, plan) = self.swing_goal(now_s, q_meas, dt, env);
                if let Some(p) = plan {
                    solve_us = p.solve_us;
                    solver_status = Some(p.status);
                }
                goal
            }
            (SupervisorState::Idle | SupervisorState::Failsafe, Some(q_meas)) => {
                let from = self.q_cmd.unwrap_or(q_meas);
                Some(self.go_home(&from, conditions.armed, dt, env))
            }
        };
        let commanded = goal.and_then(|q| self.command(q, env));
        env.outbox.servo.push(ServoRequest::ReadPositions {
            ids: env.settings.joint_ids.to_vec(),
        });
        // The health read, when due (asked again each cycle until answered): in the gap
        // before the next cycle's read, by three quarters of a period; overdue by two periods
        // (a bus too slow for the gap), whenever it can.
        let period_s = 1.0 / env.settings.cycle_hz;
        let due_s = self.health_due_s.unwrap_or(now_s);
        if self.health_now || now_s + 0.5 * period_s >= due_s {
            self.health_now = false;
            let overdue = now_s > due_s + HEALTH_OVERDUE_PERIODS * HEALTH_READ_PERIOD_S;
            env.outbox.servo.push(ServoRequest::ReadHealth {
                ids: env.settings.joint_ids.to_vec(),
                by_s: if overdue {
                    f64::INFINITY
                } else {
                    now_s + 0.75 * period_s
                },
            });
        }
        env.outbox.log.push(CycleRecord {
            t_s,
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
            authority: self.authority.authority().into(),
            tau_prop: self
                .tau_prop
                .map_or(Vector3::repeat(f64::NAN), |(tau, _)| tau),
            thrust_n: if self.tau_prop.is_some() {
                self.thrust_n
            } else {
                f64::NAN
            },
        });
    }

    /// Target torque, warm-started solve, branch escape, joint speed limit.
    fn swing_goal(
        &mut self,
        now_s: f64,
        q_meas: [f64; 4],
        dt: f64,
        env: &mut Env,
    ) -> (Option<[f64; 4]>, Option<SwingPlan>) {
        let g_body = gravity_body(env.settings, &self.attitude.unwrap_or_default());
        let s = env.settings;
        let from = self.q_cmd.unwrap_or(q_meas);
        let limits = SpinLimits {
            stand_down_rad_s: s.swing_max_yaw_rate_rad_s,
            home_rad_s: s.spin_home_yaw_rate_rad_s,
        };
        match self.spin.update(self.rates.z, &limits) {
            Stance::Swing => {}
            stance => return (Some(self.stand_down(stance, &from, &g_body, dt, env)), None),
        }
        let wanted = self.judged_target(&q_meas, &g_body, dt, env);
        self.tau_target = self.slew.target(wanted, s.stand_down_torque_rate_nm_s, dt);
        let request = SwingRequest {
            tau_target: self.tau_target,
            q_now: from,
            warm_start: self.last_plan.map_or(from, |p| p.q),
            load_kg: self.load_kg(env.params),
            g_body,
            w1: env.params.w1(),
            w2: env.params.w2(),
            d_s: env.params.d_s(),
        };
        let plan = match self.planner.plan(&request) {
            Ok(p) => p,
            Err(e) => {
                env.counters.solver_failures += 1;
                if env.counters.solver_failures.is_power_of_two() {
                    env.status(
                        MavSeverity::MAV_SEVERITY_ERROR,
                        &format!("AADC: solver: {e}"),
                    );
                }
                // Hold the present command: never guess a pose.
                return (Some(from), None);
            }
        };
        self.last_plan = Some(plan);
        // A large residual means a real bound only once the arm is where the solver last
        // asked: while the command or the servos still lag, it is the lag.
        let caught_up = safety::max_joint_gap(&from, &plan.q) <= CAUGHT_UP_RAD
            && safety::max_joint_gap(&q_meas, &from) <= CAUGHT_UP_RAD;
        let escape = self.branch.update(
            now_s,
            caught_up,
            &request,
            &plan,
            self.planner.as_mut(),
            self.arm.as_ref(),
        );
        if escape.started {
            env.counters.branch_escapes += 1;
            env.status(MavSeverity::MAV_SEVERITY_INFO, "AADC: changing arm branch");
        }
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
                let accel = reaction_limited_accel(
                    self.arm.as_ref(),
                    &shaper.pose(),
                    request.load_kg,
                    s.max_joint_accel_rad_s2,
                    s.max_reaction_torque_nm,
                );
                shaper.step_within(
                    &plan.q,
                    self.arm.limits(),
                    s.max_joint_speed_rad_s,
                    accel,
                    dt,
                )
            }
        };
        (Some(goal), Some(plan))
    }

    /// The swing's wanted torque: the observer's disturbance cancelled at the authority the
    /// arm's measured torque earns ([`Authority`]), plus the arm's tilt torque
    /// ([`arm_tilt_torque`]) unless `daemon.keep_arm_tilt_torque` is off. While the target
    /// comes back after a stand-down the arm makes the slew's torque, not the swing's, and is
    /// not judged.
    fn judged_target(
        &mut self,
        q_meas: &[f64; 4],
        g_body: &Vector3<f64>,
        dt: f64,
        env: &Env,
    ) -> Vector3<f64> {
        let d_hat = self.eso.tau_lum();
        let load_kg = self.load_kg(env.params);
        let level = env
            .settings
            .keep_arm_tilt_torque
            .then(|| gravity_body(env.settings, &UnitQuaternion::identity()));
        let tilt = level.map_or_else(Vector3::zeros, |level| {
            arm_tilt_torque(self.arm.as_ref(), q_meas, load_kg, g_body, &level)
        });
        if env.settings.authority.min >= 1.0 {
            // Judging off: the authority is pinned at 1, so the arm's torque need not be
            // computed and filtered every cycle.
            return tilt - d_hat;
        }
        // Judged is the torque the swing aims: the arm's as if level when the tilt's is left.
        let g_aimed = level.as_ref().unwrap_or(g_body);
        let tau_arm = self.arm_torque_known(q_meas, load_kg, g_aimed, env.params);
        let [w_r, w_p, _] = self.eso.bandwidth();
        if !self.slew.catching_up() {
            self.authority
                .update(&d_hat, &tau_arm, [w_r, w_p], &env.settings.authority, dt);
        }
        self.authority.target(&d_hat) + tilt
    }

    /// The swing standing down in a spin ([`SpinGuard`] says why and how), from the
    /// commanded pose `from`; returns the goal. Held, the arm's torque stays; going home, the
    /// arm moves at the return speed, since in that spin the centrifugal load of an arm off the
    /// yaw axis outweighs the gravity torque an integrating rate loop would want eased. The
    /// resume starts from the torque the arm then makes.
    fn stand_down(
        &mut self,
        stance: Stance,
        from: &[f64; 4],
        g_body: &Vector3<f64>,
        dt: f64,
        env: &Env,
    ) -> [f64; 4] {
        self.branch.cancel();
        self.shaper = None;
        let goal = match stance {
            Stance::Home => safety::limit_step(
                from,
                &env.settings.home_pose,
                env.settings.return_speed_rad_s,
                dt,
            ),
            Stance::Hold | Stance::Swing => *from,
        };
        self.tau_target = self.arm.torque(&goal, self.load_kg(env.params), g_body);
        self.slew.stand_down(self.tau_target);
        goal
    }

    /// One step home from `from` along [`safety::limit_torque_step`]: the arm's roll/pitch
    /// torque changes at most at the stand-down rate, each joint no faster than the return
    /// speed and, while the torque allows, no slower than `min_speed_rad_s`.
    fn home_step_at_torque_rate(
        &self,
        from: &[f64; 4],
        g_body: &Vector3<f64>,
        min_speed_rad_s: f64,
        dt: f64,
        env: &Env,
    ) -> [f64; 4] {
        let s = env.settings;
        let load_kg = self.load_kg(env.params);
        let arm = self.arm.as_ref();
        safety::limit_torque_step(
            |q: &[f64; 4]| arm.torque(q, load_kg, g_body),
            from,
            &s.home_pose,
            safety::StepSpeeds {
                max: s.return_speed_rad_s,
                min: min_speed_rad_s,
            },
            s.stand_down_torque_rate_nm_s,
            dt,
        )
    }

    /// Idle or failsafe: this cycle's step home from the commanded pose `from`. While the
    /// vehicle flies (armed) the arm's torque changes at the stand-down rate, which an
    /// integrating rate loop follows, rather than stepping onto it at the return speed. Idle,
    /// the swing is off by choice and the autopilot flies on: the torque rate alone sets the
    /// pace. In failsafe the daemon has lost the autopilot's data and can judge nothing, so
    /// the way home keeps at least half the return speed: home within twice the plain
    /// return's time. Disarmed (on the ground, at start-up) there is nothing to disturb.
    fn go_home(&mut self, from: &[f64; 4], armed: bool, dt: f64, env: &Env) -> [f64; 4] {
        let s = env.settings;
        self.tau_target = Vector3::zeros();
        self.branch.cancel();
        self.shaper = None;
        if !armed {
            return safety::limit_step(from, &s.home_pose, s.return_speed_rad_s, dt);
        }
        let min_speed_rad_s = match self.state {
            SupervisorState::Failsafe => FAILSAFE_MIN_SPEED_FRACTION * s.return_speed_rad_s,
            _ => 0.0,
        };
        let g_body = gravity_body(s, &self.attitude.unwrap_or_default());
        self.home_step_at_torque_rate(from, &g_body, min_speed_rad_s, dt, env)
    }

    /// Checks a pose independently of the solver and queues its Sync Write.
    fn command(&mut self, q: [f64; 4], env: &mut Env) -> Option<[f64; 4]> {
        let d_s = env.params.d_s();
        let q = match safety::check_pose(self.arm.as_ref(), &q, d_s) {
            Err(safety::PoseError::AbovePlane { depth, .. })
                if d_s - depth <= safety::PROJECTION_MAX_M =>
            {
                safety::project_below_plane(self.arm.as_ref(), &q, d_s)
            }
            _ => q,
        };
        if let Err(e) = safety::check_pose(self.arm.as_ref(), &q, d_s) {
            env.counters.refused_poses += 1;
            let refused = env.counters.refused_poses;
            if refused == 1 || refused.is_power_of_two() {
                env.status(
                    MavSeverity::MAV_SEVERITY_ERROR,
                    &format!("AADC: pose refused: {e}"),
                );
            }
            return None;
        }
        let s = env.settings;
        let goals = (0..4)
            .map(|j| {
                (
                    s.joint_ids[j],
                    interface::joint_to_raw(q[j], s.signs[j], s.zero_offsets_rad[j]),
                )
            })
            .collect();
        env.outbox.servo.push(ServoRequest::WriteGoals { goals });
        self.q_cmd = Some(q);
        Some(q)
    }

    fn on_state_change(&mut self, next: SupervisorState, env: &mut Env) {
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
            self.authority.reset();
        }
        if next == SupervisorState::Fault {
            // Hold: a servo that rebooted has its torque off and its profile gone; torqued
            // on again it holds where it is (one with a hardware error stays off).
            env.outbox.servo.push(ServoRequest::Restore {
                writes: env.settings.servo_restore.clone(),
            });
        }
        self.state = next;
        env.status(severity, &text);
    }
}

fn count_rejection(counters: &mut Counters, e: inputs::InputError) {
    match e {
        inputs::InputError::NonFinite => counters.rejected_non_finite += 1,
        inputs::InputError::NotUnitQuaternion => counters.rejected_quaternion += 1,
        inputs::InputError::RateTooHigh => counters.rejected_rates += 1,
    }
}

/// Each joint's acceleration limit at pose `q`: the configured `max_accel`, and at most what
/// keeps the joint's roll/pitch reaction torque under `budget_nm`. The arm's momentum is
/// linear in the joint rates, so joint j's column of it (the momentum per unit rate of j
/// alone) times its acceleration is the reaction torque that joint's acceleration makes
/// (the velocity terms aside). A `budget_nm` of 0 leaves the configured limits.
pub(super) fn reaction_limited_accel(
    arm: &dyn ArmPhysics,
    q: &[f64; 4],
    load_kg: f64,
    max_accel: [f64; 4],
    budget_nm: f64,
) -> [f64; 4] {
    if budget_nm <= 0.0 {
        return max_accel;
    }
    std::array::from_fn(|j| {
        let unit: [f64; 4] = std::array::from_fn(|i| f64::from(u8::from(i == j)));
        let h = arm.momentum(q, &unit, load_kg);
        let lever = h.x.hypot(h.y);
        if lever > 0.0 {
            max_accel[j].min(budget_nm / lever)
        } else {
            max_accel[j]
        }
    })
}

fn gravity_body(settings: &CoreSettings, attitude: &UnitQuaternion<f64>) -> Vector3<f64> {
    super::gravity_in_body(attitude, settings.gravity_m_s2)
}
