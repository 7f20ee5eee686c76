//! The in-process run: the SITL vehicle (plant, autopilot, PX4-like MAVLink endpoint, mock
//! servo bus) and the daemon's core on one virtual clock. Everything between them goes through
//! the real codecs: MAVLink 2 frames (the `mavlink` crate) both ways, Protocol 2.0 packets
//! (`dynamixel`) to the servos and back. Nothing reads the wall clock except the solver's own
//! timing, which is reported but never steers the run, so a run is a pure function of its
//! inputs.

use anyhow::Context as _;
use sitl::mav::{AutopilotKind, Personality};
use std::path::Path;

use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{
    MavCmd, MavMessage, MavParamType, MavResult, PARAM_SET_DATA,
};
use sitl::scenario::Scenario;

use super::Mode;
use super::mav_wire::{MavDecoder, MavEncoder};
use super::metrics::RotorDrag;
use super::output::RunRecord;
use super::progress::ProgressBoard;
use super::recorder::{Recorder, TRACE_HZ};
use super::servo_bus::{DelayLine, ServoWire, TimedBus as _};
use super::vehicle::{self, SimVehicle};
use crate::config::Config;
use crate::core::messages;
use crate::daemon::servo_pipeline::ReadForms;
use crate::daemon::{Daemon, Event};
use crate::servo_setup;

/// The ground station the runner plays: it switches the swing on or off and commands the
/// drop, as an operator would.
const GCS: MavHeader = MavHeader {
    system_id: 255,
    component_id: 190,
    sequence: 0,
};

/// Longest command latency a run takes, ms: far past any servo read timeout, where every
/// read times out.
pub const MAX_COMMAND_LATENCY_MS: f64 = 1000.0;

/// `ms` if it is a command latency a run takes (0 to [`MAX_COMMAND_LATENCY_MS`]).
pub fn check_command_latency_ms(ms: f64) -> anyhow::Result<f64> {
    anyhow::ensure!(
        ms.is_finite() && (0.0..=MAX_COMMAND_LATENCY_MS).contains(&ms),
        "the command latency must be 0 to {MAX_COMMAND_LATENCY_MS} ms, got {ms}"
    );
    Ok(ms)
}

/// Longest flight a run takes, pre-roll and measured time together, s: a run keeps its whole
/// trace in memory and writes it at the end (an hour is about 0.5 GB of memory and a 250 MB
/// `trace.csv` per run, and 40 s per run on one core), so a day-long scenario would exhaust
/// the machine before it said anything. `aadc-sitl` flies longer scenarios in real time.
pub const MAX_FLIGHT_S: f64 = 3600.0;

/// Checks that a run of `settle_s` + `duration_s` fits [`MAX_FLIGHT_S`].
pub fn check_flight_span(settle_s: f64, duration_s: f64) -> anyhow::Result<()> {
    let span_s = settle_s + duration_s;
    anyhow::ensure!(
        span_s <= MAX_FLIGHT_S,
        "settle_s + duration_s = {span_s} s: a simulated flight is at most {MAX_FLIGHT_S} s \
         (its trace is kept in memory); shorten the scenario or split it into several"
    );
    Ok(())
}

/// The `--command-latency-ms` of a repeat command (`aadc sim`, `aadc sweep`), none at 0.
pub fn latency_flag(ms: f64) -> String {
    if ms > 0.0 {
        format!(" --command-latency-ms {ms}")
    } else {
        String::new()
    }
}

/// What every run of one command shares: the scenario, the daemon's configuration and what
/// the operator tells the daemon.
pub struct Setup {
    pub scenario: Scenario,
    pub config: Config,
    /// The simulated vehicle's configuration ([`vehicle::truth_config`]): the daemon's
    /// unless the scenario carries its own `[vehicle]` or `[arm]` keys.
    pub truth: Config,
    pub operator: OperatorView,
    /// The autopilot the simulated vehicle plays (default: the paper vehicle's PX4).
    pub autopilot: Personality,
    /// How long after the daemon hands its servo bytes over they reach the bus, s
    /// ([`DelayLine`]; default 0).
    pub command_latency_s: f64,
}

/// What the operator tells the daemon against what the plant does. A real operator neither
/// knows the payload's mass exactly nor presses the release at the instant the payload leaves
/// (the gripper takes time to open, the payload may slip). The default is the exact operator:
/// the scenario's mass, the command at the plant's release instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct OperatorView {
    /// The gripper release command's time minus the plant's release time, s: positive
    /// after the payload has left, negative while the gripper still holds it.
    pub release_command_delay_s: f64,
    /// The payload mass configured in the daemon (`arm.payload_kg`); `None`: the true mass.
    pub payload_kg: Option<f64>,
    /// The operator calibrates in the pre-roll: the swing stays off until the daemon offers
    /// a hover calibration (`core::calibration`), which the operator applies by setting
    /// AADC_KF_SCALE and AADC_TAU_OFS_R/_P before setting AADC_ENABLE.
    pub hover_calibration: bool,
}

impl Setup {
    /// `config`: the daemon's configuration file, or the built-in default; adjusted for the
    /// flight by [`super::daemon::flight_config`].
    pub fn new(scenario: &Scenario, config: Option<&Path>) -> anyhow::Result<Self> {
        let config = Config::load_or_default(config)?;
        Self::with_config(scenario, &config)
    }

    /// The same with the configuration given.
    pub fn with_config(scenario: &Scenario, config: &Config) -> anyhow::Result<Self> {
        check_flight_span(scenario.settle_s, scenario.duration_s)
            .with_context(|| format!("scenario `{}`", scenario.name))?;
        let truth = vehicle::truth_config(config, scenario)?;
        Ok(Self {
            scenario: scenario.clone(),
            config: super::daemon::flight_config(config, scenario),
            operator: OperatorView::default(),
            autopilot: vehicle::autopilot(&truth, AutopilotKind::Px4, scenario.controller, &[])?,
            truth,
            command_latency_s: 0.0,
        })
    }

    /// The same flight with the daemon's servo bytes reaching the bus `ms` milliseconds
    /// after it sends them (the companion computer's cycle time and its USB adapter's write
    /// latency); taken on the plant's step, 1 ms by default.
    pub fn with_command_latency_ms(mut self, ms: f64) -> anyhow::Result<Self> {
        self.command_latency_s = check_command_latency_ms(ms)? * 1e-3;
        Ok(self)
    }

    /// The same flight with the vehicle playing `kind`, its parameters `settings` (`NAME=VALUE`)
    /// over those of [`vehicle::autopilot`].
    /// The daemon's torque source must be a stream `kind` sends: without it the swing never
    /// starts and the two runs are one.
    pub fn with_autopilot_kind(
        self,
        kind: AutopilotKind,
        settings: &[String],
    ) -> anyhow::Result<Self> {
        use crate::core::inputs::{
            TORQUE_SOURCES, torque_source_key, torque_source_message, torque_source_messages,
        };
        let sends = |source| {
            torque_source_messages(source)
                .iter()
                .any(|&id| sitl::mav::endpoint::streams(kind, id))
        };
        let source = self.config.mavlink.torque_source;
        if !sends(source) {
            let offered: Vec<String> = TORQUE_SOURCES
                .into_iter()
                .filter(|&s| sends(s))
                .map(|s| {
                    format!(
                        "{} (mavlink.torque_source = \"{}\")",
                        torque_source_message(s).1,
                        torque_source_key(s)
                    )
                })
                .collect();
            anyhow::bail!(
                "the simulated autopilot (--autopilot-kind {kind}) sends no {}, which the \
                 configuration reads (mavlink.torque_source = \"{}\"): the swing would never \
                 start. Fly it with a configuration that reads what it sends: {}{}",
                torque_source_message(source).1,
                torque_source_key(source),
                offered.join(", "),
                match kind {
                    AutopilotKind::ArduPilot => ", e.g. --config deploy/ardupilot.toml",
                    AutopilotKind::Px4 => ", e.g. --config deploy/px4.toml",
                }
            );
        }
        let autopilot = vehicle::autopilot(&self.truth, kind, self.scenario.controller, settings)?;
        Ok(self.with_autopilot(autopilot))
    }

    /// The same flight with the vehicle playing `autopilot`.
    pub fn with_autopilot(mut self, autopilot: Personality) -> Self {
        self.autopilot = autopilot;
        self
    }

    /// The same flight with `operator` telling the daemon the payload and the release.
    pub fn with_operator(mut self, operator: OperatorView) -> Self {
        self.config.arm.payload_kg = operator.payload_kg.unwrap_or(self.scenario.load_kg);
        self.operator = operator;
        self
    }

    /// Scenario time at which the operator commands the gripper release, if the scenario
    /// releases the payload.
    fn release_command_at_s(&self) -> Option<f64> {
        self.scenario
            .drop_load_at_s
            .map(|t| t + self.operator.release_command_delay_s)
    }

    /// The true vehicle's rotor constants, for the rotor energy.
    pub fn rotor_drag(&self) -> RotorDrag {
        vehicle::rotor_drag(&self.truth)
    }
}

/// The GCS's messages to the daemon.
fn param_set(target_system: u8, target_component: u8, name: &str, value: f32) -> MavMessage {
    MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: value,
        target_system,
        target_component,
        param_id: name.into(),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    })
}

/// The two ends of the daemon's links, and the bus.
struct Links {
    /// Autopilot → daemon.
    from_autopilot: MavDecoder,
    /// Daemon → autopilot.
    to_autopilot: MavEncoder,
    /// Autopilot → GCS: what the operator hears (the daemon's replies, forwarded).
    at_gcs: MavDecoder,
    /// GCS → daemon: encoded by the GCS, parsed by the daemon's side.
    gcs: MavEncoder,
    gcs_bytes: MavDecoder,
    /// Servo replies on their way, with when their last byte arrives.
    servo_replies: Vec<(f64, Vec<u8>)>,
    /// Daemon → bus, through the rig's command latency.
    to_bus: DelayLine,
}

/// Flies one run of the scenario in `mode`, reporting simulated seconds done to `progress`.
pub fn run(setup: &Setup, mode: Mode, progress: &mut dyn FnMut(f64)) -> anyhow::Result<RunRecord> {
    let scenario = &setup.scenario;
    let mut vehicle = SimVehicle::new(scenario, &setup.config, setup.autopilot.clone())?;
    let dt: f64 = vehicle.dt();
    let steps = ((scenario.settle_s + scenario.duration_s) / dt).round() as u64;
    let steps_per_sample = (1.0 / (TRACE_HZ * dt)).round().max(1.0) as u64;
    let steps_per_progress = (0.5 / dt).round().max(1.0) as u64;
    let core = super::daemon::build(&setup.config, vehicle.time_s())?;
    let boot_s = vehicle.time_s();
    let mut start_up = ServoWire::new(vehicle::servo_timing(&setup.config));
    start_up.prepare(
        &mut vehicle.servo_bus(),
        &servo_setup::plan(&setup.config.servos),
        boot_s,
    )?;
    let mut links = Links {
        from_autopilot: MavDecoder::default(),
        at_gcs: MavDecoder::default(),
        to_autopilot: MavEncoder::default(),
        gcs: MavEncoder::default(),
        gcs_bytes: MavDecoder::default(),
        servo_replies: Vec::new(),
        to_bus: DelayLine::new(setup.command_latency_s),
    };
    let mut daemon = Daemon::new(core, start_up.timing(), ReadForms::FAST_BLOCK);
    let mut gripper_failures = Vec::new();
    let mut recorder = Recorder::default();
    let mut operator = Operator::default();
    let mut vehicle_system: Option<u8> = None;
    let mut enable_sent = false;
    let mut drop_sent = false;
    let daemon_component = setup.config.mavlink.component_id;
    for k in 0..=steps {
        let now = vehicle.time_s();
        let t_scenario = now - scenario.settle_s;
        let (onboard, to_gcs) = vehicle.take_link_bytes();
        links.from_autopilot.push(&onboard);
        links.at_gcs.push(&to_gcs);
        for (header, msg) in links.at_gcs.receive() {
            operator.hears(daemon_component, &header, &msg, mode);
        }
        for (header, msg) in links.from_autopilot.receive() {
            if let MavMessage::HEARTBEAT(_) = msg {
                vehicle_system.get_or_insert(header.system_id as u8);
            }
            daemon.handle_mavlink(now, &header, &msg, false);
        }
        // The operator: the swing on or off once the vehicle is up (addressed to its system,
        // which the daemon takes as its own), the drop when the scenario says.
        let target = vehicle_system.unwrap_or(1);
        let mut gcs_frames = Vec::new();
        let calibration = daemon.core().hover_estimate();
        let calibrated = !setup.operator.hover_calibration || calibration.is_some();
        if !enable_sent && vehicle_system.is_some() && calibrated {
            if let Some(e) = calibration.filter(|_| setup.operator.hover_calibration) {
                for (name, value) in [
                    ("AADC_KF_SCALE", e.kf_scale),
                    ("AADC_TAU_OFS_R", e.tau_offset_nm[0]),
                    ("AADC_TAU_OFS_P", e.tau_offset_nm[1]),
                ] {
                    let set = param_set(target, daemon_component, name, value as f32);
                    links.gcs.encode(GCS, &set, &mut gcs_frames);
                }
                operator.calibrated = Some((t_scenario, e));
            }
            let on = if mode == Mode::Aadc { 1.0 } else { 0.0 };
            links.gcs.encode(
                GCS,
                &param_set(target, daemon_component, "AADC_ENABLE", on),
                &mut gcs_frames,
            );
            enable_sent = true;
        }
        if !drop_sent
            && setup
                .release_command_at_s()
                .is_some_and(|t| t_scenario >= t)
        {
            links.gcs.encode(
                GCS,
                &messages::gripper_release(target, daemon_component),
                &mut gcs_frames,
            );
            drop_sent = true;
        }
        links.gcs_bytes.push(&gcs_frames);
        for (header, msg) in links.gcs_bytes.receive() {
            daemon.handle_mavlink(now, &header, &msg, false);
        }
        // The servo replies that have arrived by now, then the daemon's turn.
        let (due, later): (Vec<_>, Vec<_>) = links
            .servo_replies
            .drain(..)
            .partition(|(at, _)| *at <= now);
        links.servo_replies = later;
        for (_, bytes) in due {
            daemon.handle_servo_bytes(&bytes);
        }
        daemon.handle_timeout(now);
        // Each chunk reaches the bus as its own write, as the bus schedule made it.
        loop {
            let mut chunk = Vec::new();
            if !daemon.poll_servo_transmit(&mut chunk) {
                break;
            }
            links.to_bus.push(chunk, now);
        }
        while let Some(bytes) = links.to_bus.pop_due(now) {
            let replies = vehicle.servo_bus().exchange(&bytes, now);
            links.servo_replies.extend(replies);
        }
        let mut to_autopilot = Vec::new();
        let header = daemon.mav_header();
        while let Some(msg) = daemon.poll_mavlink() {
            recorder.on_daemon_message(&msg);
            links.to_autopilot.encode(header, &msg, &mut to_autopilot);
        }
        vehicle.give_onboard_bytes(&to_autopilot);
        while let Some(record) = daemon.poll_log() {
            recorder.on_cycle(record.t_s - scenario.settle_s, &record);
        }
        while let Some(Event::GripperFailed { id, error }) = daemon.poll_event() {
            gripper_failures.push(format!("{:.3} s: servo {id}: {error}", t_scenario));
        }
        if let Some(plan) = daemon.core().last_plan() {
            recorder.on_objective(plan.objective);
        }
        if k % steps_per_sample == 0 {
            recorder.sample(&vehicle.truth());
        }
        if k % steps_per_progress == 0 {
            progress(now);
        }
        if k < steps {
            vehicle.step();
        }
    }
    operator.check(mode, drop_sent)?;
    if setup.operator.hover_calibration {
        match operator.calibrated {
            Some((t, _)) if t < 0.0 => {}
            _ => anyhow::bail!(
                "the {} run found no settled hover to calibrate in the {} s pre-roll",
                mode.as_str(),
                scenario.settle_s
            ),
        }
    }
    let (rows, solve_times) = recorder.finish();
    Ok(RunRecord {
        mode,
        rows,
        solve_times,
        counters: daemon.core().counters().clone(),
        gripper_failures,
        hover_calibration: operator.calibrated,
    })
}

/// What the operator has heard back from the daemon over the ground-station link.
#[derive(Default)]
struct Operator {
    /// PARAM_VALUE of AADC_ENABLE with the value asked for.
    enable_confirmed: bool,
    /// COMMAND_ACK (accepted) of the gripper release.
    release_accepted: bool,
    /// The hover calibration applied, and when (scenario time).
    calibrated: Option<(f64, crate::core::calibration::HoverEstimate)>,
}

impl Operator {
    /// A message on the ground station's link; only the daemon's (`daemon_component`) count.
    fn hears(&mut self, daemon_component: u8, header: &MavHeader, msg: &MavMessage, mode: Mode) {
        if header.component_id != daemon_component {
            return;
        }
        match msg {
            MavMessage::PARAM_VALUE(p) if p.param_id.to_str().is_ok_and(|n| n == "AADC_ENABLE") => {
                let wanted = if mode == Mode::Aadc { 1.0 } else { 0.0 };
                self.enable_confirmed = p.param_value == wanted;
            }
            MavMessage::COMMAND_ACK(a) if a.command == MavCmd::MAV_CMD_DO_GRIPPER => {
                self.release_accepted = a.result == MavResult::MAV_RESULT_ACCEPTED;
            }
            _ => {}
        }
    }

    /// A run whose daemon did not take the operator's word is not the run it claims to be.
    fn check(&self, mode: Mode, release_sent: bool) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.enable_confirmed,
            "the daemon never confirmed AADC_ENABLE for the {} run",
            mode.as_str()
        );
        anyhow::ensure!(
            !release_sent || self.release_accepted,
            "the daemon did not accept the gripper release in the {} run",
            mode.as_str()
        );
        Ok(())
    }
}

/// Flies `modes` on parallel threads (the runs are independent and deterministic), each with
/// a bar on `board`; the records come back in `modes` order.
pub fn run_all(
    setup: &Setup,
    modes: &[Mode],
    board: &ProgressBoard,
) -> anyhow::Result<Vec<RunRecord>> {
    let total_s = setup.scenario.settle_s + setup.scenario.duration_s;
    std::thread::scope(|scope| {
        let handles: Vec<_> = modes
            .iter()
            .map(|&mode| {
                let bar = board.bar(mode.as_str(), total_s);
                scope.spawn(move || {
                    let record = run(setup, mode, &mut |t| bar.set(t));
                    bar.finish();
                    record
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().expect("a simulation thread panicked"))
            .collect()
    })
}
