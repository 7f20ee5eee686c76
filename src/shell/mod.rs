//! The shell of `aadc run`: owns the MAVLink link, the servo bus, the timers, the signals and
//! the log files (written on their own thread, `log_writer`), and moves bytes and time between
//! them and the core. Nothing here decides anything; the core does. Start-up, the signals, a
//! stream link's reader and the servo bus's reopening run on tokio; the loop runs on a thread
//! of its own and sleeps in one `poll` with the daemon's deadline as its timeout (`wait`).

mod bus_port;
mod datagrams;
pub mod log_writer;
pub mod mavlink_link;
pub mod servo;
mod wait;

use std::os::fd::AsFd as _;
use std::path::PathBuf;
use std::time::{Instant, SystemTime, UNIX_EPOCH};

use anyhow::Context as _;
use mavlink::dialects::ardupilotmega::MavSeverity;
use tokio::signal::unix::{SignalKind, signal};

use crate::config::Config;
use crate::core::{Core, CoreSettings, CycleRecord, SolverPlanner};
use crate::daemon::{Daemon, Event};
use crate::flightlog::FlightLog;
use crate::logfile::{AppendFile, Outage, RecordFile};
use crate::model::ArmModel;
use crate::routing::{AllowList, FrameKind, Router, Verdict};
use bus_port::BusPort;
use log_writer::{FrameBytes, LogKind, LogWriter, Record};

/// What `aadc run` was asked to do.
#[derive(Debug, Clone)]
pub struct RunOptions {
    pub config: Config,
    pub log_dir: PathBuf,
    pub mavlink_url: String,
    pub servo_path: String,
    pub tlog: TlogTarget,
}

/// Where `aadc run` records its MAVLink frames.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TlogTarget {
    Off,
    /// `aadc-<unix seconds>.tlog` in the log directory, beside the flight log.
    BesideFlightLog,
    File(PathBuf),
}

/// Creates the .tlog recording: every frame received (and accepted) and sent, whole, under
/// the same full-disk rules as the flight log.
fn create_tlog(path: &std::path::Path, now_s: f64) -> anyhow::Result<RecordFile<AppendFile>> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let sink = AppendFile::create(path)
        .with_context(|| format!("cannot create the tlog {}", path.display()))?;
    Ok(RecordFile::new(sink, 0, 1.0, now_s))
}

/// The time for a tlog record, Unix microseconds.
fn unix_us() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as u64)
}

/// The loop's side of the log files.
struct Logs {
    writer: LogWriter,
    /// Frames are recorded (a tlog is open).
    tlog: bool,
}

impl Logs {
    /// Queues a control cycle's record.
    fn cycle(&mut self, daemon: &mut Daemon, now_s: f64, record: CycleRecord) {
        self.push(daemon, LogKind::FlightLog, Record::Cycle { now_s, record });
    }

    /// Queues a frame received or sent, if a tlog is open.
    fn frame(&mut self, daemon: &mut Daemon, now_s: f64, frame: FrameBytes) {
        if self.tlog {
            let unix_us = unix_us();
            let record = Record::Frame {
                now_s,
                unix_us,
                frame,
            };
            self.push(daemon, LogKind::Tlog, record);
        }
    }

    /// The first record of a stall that finds the queue full is told to the operator (the
    /// rest are counted); outages the writer found are told too.
    fn push(&mut self, daemon: &mut Daemon, kind: LogKind, record: Record) {
        if self.writer.push(record) {
            let what = kind.name();
            tracing::warn!(
                "{what}: the writer is behind (a stalled disk?); records are dropped and counted"
            );
            daemon.notify(
                MavSeverity::MAV_SEVERITY_WARNING,
                &format!("AADC: {what} writer behind, records dropped"),
            );
        }
        while let Some((kind, outage)) = self.writer.poll_report() {
            report_outage(daemon, kind.name(), Some(outage));
        }
    }

    /// Writes everything queued and closes the files.
    fn close(self) {
        let dropped = [LogKind::FlightLog, LogKind::Tlog].map(|k| self.writer.dropped(k));
        let log_writer::Shutdown { reports, closed } = self.writer.close();
        for (kind, outage) in reports {
            if let Outage::Started(e) = outage {
                tracing::warn!("{}: {e}", kind.name());
            }
        }
        for (kind, ended) in closed {
            report_close(kind.name(), ended, dropped[kind as usize]);
        }
    }
}

/// Tells the operator (log and STATUSTEXT) that a log file stopped or resumed being written.
fn report_outage(daemon: &mut Daemon, what: &str, outage: Option<Outage>) {
    match outage {
        None => {}
        Some(Outage::Started(e)) => {
            tracing::warn!("{what}: {e}; records are dropped until a write succeeds");
            daemon.notify(
                MavSeverity::MAV_SEVERITY_WARNING,
                &format!("AADC: {what} not written: {}", e.kind()),
            );
        }
        Some(Outage::Ended { lost_records }) => {
            tracing::warn!("{what}: writing again, {lost_records} records lost");
            daemon.notify(
                MavSeverity::MAV_SEVERITY_NOTICE,
                &format!("AADC: {what} resumed, {lost_records} lost"),
            );
        }
    }
}

/// The outcome of closing a log at shutdown: a warning, never an error.
fn report_close(what: &str, (outage, lost): log_writer::Closed, dropped: u64) {
    if let Some(Outage::Started(e)) = outage {
        tracing::warn!("{what}: the last records could not be written: {e}");
    }
    if lost > 0 {
        tracing::warn!("{what}: {lost} records lost to write failures");
    }
    if dropped > 0 {
        tracing::warn!("{what}: {dropped} records dropped while its writer was behind");
    }
}

/// Runs the daemon until SIGINT or SIGTERM, then holds the arm (torque stays on, nothing more
/// is commanded), flushes the log and returns.
pub async fn run(options: RunOptions) -> anyhow::Result<()> {
    let mut sigterm = signal(SignalKind::terminate())?;
    let mut sigint = signal(SignalKind::interrupt())?;
    let stop = async move {
        tokio::select! {
            _ = sigterm.recv() => {}
            _ = sigint.recv() => {}
        }
    };
    run_until(options, stop).await
}

/// As [`run`], stopping when `stop` completes (tests run the daemon in-process with this).
pub async fn run_until(
    options: RunOptions,
    stop: impl std::future::Future<Output = ()>,
) -> anyhow::Result<()> {
    let config = &options.config;
    let settings = CoreSettings::from_config(config)?;
    let key = config.signing_key()?;
    let setup = servo::BusSetup {
        servos: config.servos.clone(),
        reply_margin_s: config.servos.read_timeout_s(),
    };
    // The control loop polls the bus itself (see `servo_pipeline`): `open_bus` reopens it
    // for that after the start-up checks.
    let opened = bus_port::open_bus(&options.servo_path, config.servos.baud, &setup).await?;
    tracing::info!(
        "servos {:?} ready ({})",
        setup.servos.joint_ids,
        opened.reads
    );
    let allow = AllowList::parse(&config.mavlink.allow_from)
        .map_err(|e| anyhow::anyhow!("mavlink.allow_from: {e}"))?;
    let mut link = mavlink_link::connect(&options.mavlink_url, key).await?;
    let mut router = link.router(allow.clone(), config.mavlink.heartbeat_timeout_s);
    tracing::info!("MAVLink on {}", options.mavlink_url);

    let mut port = BusPort::Open(opened.port);
    let mut received = Vec::new();
    let mut destinations = Vec::new();

    let epoch = Instant::now();
    let now = || epoch.elapsed().as_secs_f64();
    let arm = Box::new(ArmModel::new(config));
    let planner = Box::new(SolverPlanner::new(config).context("swing solver")?);
    let core = Core::new(settings, arm, planner, now())?;
    let mut daemon = Daemon::new(core, opened.timing, opened.reads);
    let unix_s = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let flight_log = FlightLog::create(&options.log_dir, unix_s, now()).with_context(|| {
        format!(
            "cannot create the flight log in {}",
            options.log_dir.display()
        )
    })?;
    tracing::info!("flight log {}", flight_log.path().display());
    let tlog_path = match &options.tlog {
        TlogTarget::Off => None,
        TlogTarget::BesideFlightLog => Some(flight_log.path().with_extension("tlog")),
        TlogTarget::File(path) => Some(path.clone()),
    };
    let tlog = match &tlog_path {
        Some(path) => {
            tracing::info!("tlog {}", path.display());
            Some(create_tlog(path, now())?)
        }
        None => None,
    };
    let tlog_on = tlog.is_some();
    let files = log_writer::Files { flight_log, tlog };
    let mut logs = Logs {
        writer: LogWriter::spawn(files, log_writer::QUEUE_RECORDS)
            .context("cannot start the log writer thread")?,
        tlog: tlog_on,
    };
    eprintln!("aadc run: ready");

    let (ringer, stop_bell) = wait::bell().context("cannot create the loop's stop bell")?;
    let (ended_tx, mut ended) = tokio::sync::oneshot::channel();
    let runtime = tokio::runtime::Handle::current();
    let turns = move || {
        // The reopening's tasks and a stream link's sends go to the runtime.
        let _runtime = runtime.enter();
        let config = &options.config;
        let now = || epoch.elapsed().as_secs_f64();
        let mut servo_bytes = [0u8; 512];
        let mut to_servos = Vec::with_capacity(128);
        loop {
            let woken = wait::wait(
                link.wait_fd(),
                stop_bell.as_fd(),
                daemon.poll_timeout() - now(),
            )
            .context("the loop's wait")?;
            if woken.stop {
                break;
            }
            // Every wake-up follows the daemon's calling contract: every message that has
            // come, the servos' replies so far, the time, then what it has to send. The time
            // is the wake-up's, taken before the messages: a host that holds the daemon off
            // the CPU between taking them and the cycle must not make the cycle judge the
            // streams at a later instant than what it has been handed. All messages of a
            // wake-up are taken in it (`Link::receive_waiting`), so a burst of datagrams costs
            // one wake-up and the cycle runs on the one its sample came in.
            let wake_s = now();
            link.receive_waiting(&allow, &mut received);
            for mut m in received.drain(..) {
                if let Some(to) =
                    take_message(&mut daemon, router.as_mut(), &mut logs, wake_s, &mut m)
                {
                    send_queued(&mut daemon, &mut link, &mut logs, &[to], now());
                }
            }
            // The core faults on the silence while the port is gone. Read only what can be
            // of use (a read is a system call; most wake-ups come before the replies can
            // have).
            while let Some(p) = port.port().filter(|_| daemon.awaits_servo_bytes(now())) {
                match p.read_now(&mut servo_bytes) {
                    Ok(0) => break,
                    Ok(n) => daemon.handle_servo_bytes(&servo_bytes[..n]),
                    Err(e) => port.lose(now(), &options.servo_path, &e),
                }
            }
            if let Some((timing, reads)) =
                port.poll_reopen(wake_s, &options.servo_path, config.servos.baud, &setup)
            {
                tracing::info!("servo bus {} reopened ({reads})", options.servo_path);
                daemon.reset_servo_bus(timing, reads);
                daemon.notify(MavSeverity::MAV_SEVERITY_NOTICE, "AADC: servo bus reopened");
            }
            daemon.handle_timeout(wake_s);
            to_servos.clear();
            while daemon.poll_servo_transmit(&mut to_servos) {}
            if !to_servos.is_empty()
                && let Some(p) = port.port()
                && let Err(e) = p.write_now(&to_servos)
            {
                port.lose(now(), &options.servo_path, &e);
            }
            while let Some(Event::GripperFailed { id, error }) = daemon.poll_event() {
                tracing::error!("gripper servo {id}: {error}");
            }
            // One reading of the clock for what goes out (a clock read per use was 2 % of the
            // loop's time).
            let t = now();
            if let Some(router) = &router {
                router.destinations(t, daemon.core().autopilot_id(), &mut destinations);
            }
            send_queued(&mut daemon, &mut link, &mut logs, &destinations, t);
            while let Some(r) = daemon.poll_log() {
                logs.cycle(&mut daemon, t, r);
            }
        }
        // Hold: no further goals go out; the servos keep the last one with torque on.
        logs.close();
        if let Some(router) = router.as_ref().filter(|r| r.spoofed_frames() > 0) {
            tracing::warn!(
                "{} MAVLink frames dropped: their ids belong to another address",
                router.spoofed_frames()
            );
        }
        tracing::info!(
            "stopped: {:?}, {} goal sets superseded while the bus was busy",
            daemon.core().counters(),
            daemon.superseded_goals()
        );
        anyhow::Ok(())
    };
    std::thread::Builder::new()
        .name("aadc-loop".into())
        .spawn(move || {
            let _ = ended_tx.send(turns());
        })
        .context("cannot start the loop's thread")?;
    let loop_ended = || anyhow::anyhow!("the loop's thread ended without a result");
    tokio::pin!(stop);
    tokio::select! {
        result = &mut ended => return result.map_err(|_| loop_ended())?,
        _ = &mut stop => ringer.ring(),
    }
    ended.await.map_err(|_| loop_ended())?
}

/// Sends everything the daemon has queued to `destinations` (ignored on a stream link) and
/// records it in the tlog.
fn send_queued(
    daemon: &mut Daemon,
    link: &mut mavlink_link::Link,
    logs: &mut Logs,
    destinations: &[std::net::SocketAddr],
    now_s: f64,
) {
    let header = daemon.mav_header();
    while let Some(m) = daemon.poll_mavlink() {
        if let mavlink::dialects::ardupilotmega::MavMessage::STATUSTEXT(t) = &m {
            tracing::info!("{}", t.text.to_str().unwrap_or(""));
        }
        let frame = link.encode(&header, &m);
        let sent = match link.send(&frame, destinations) {
            Ok(sent) => sent,
            Err(e) => {
                tracing::warn!("MAVLink send: {e}");
                true // to some destination, perhaps
            }
        };
        // Every encoded frame fits (the link's frames are at most a MAVLink frame long).
        if sent && let Some(frame) = FrameBytes::new(frame.raw_bytes()) {
            logs.frame(daemon, now_s, frame);
        }
    }
}

/// One received message: through the routing table on a datagram link (which drops refused
/// and spoofed senders), then to the core. Returns the sender's address when the message
/// was a request on a datagram link: the caller sends what the daemon queued in answer
/// there, and only there (the loop drains the queue every turn and the daemon queues a
/// message's answers at once, so at this point the queue holds only them), so that nobody's
/// requests load the autopilot's link.
fn take_message(
    daemon: &mut Daemon,
    router: Option<&mut Router>,
    logs: &mut Logs,
    now_s: f64,
    m: &mut mavlink_link::Received,
) -> Option<std::net::SocketAddr> {
    let mut reply_to = None;
    if let (Some(router), Some(from)) = (router, m.from) {
        let Ok(system_id) = u8::try_from(m.header.system_id) else {
            return None;
        };
        let kind = FrameKind::of_message_id(m.message_id);
        match router.on_frame(now_s, from, system_id, m.header.component_id, kind) {
            Verdict::Accept => reply_to = (kind == FrameKind::Request).then_some(from),
            Verdict::NotAllowed => return None,
            Verdict::Spoofed { bound_to } => {
                let text = format!(
                    "MAVLink from {from} dropped: system {system_id} component {} is at {bound_to}",
                    m.header.component_id
                );
                if router.spoofed_frames() == 1 {
                    tracing::warn!("{text} (further such frames are counted, not logged)");
                } else {
                    tracing::debug!("{text}");
                }
                return None;
            }
        }
    }
    logs.frame(daemon, now_s, m.frame);
    if let Some(message) = &m.message {
        daemon.handle_mavlink(now_s, &m.header, message, m.signed);
    }
    reply_to
}
