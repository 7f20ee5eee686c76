//! The tokio shell of `aadc run`: owns the MAVLink link, the servo bus, the timers, the
//! signals and the flight log, and moves bytes and time between them and the core. Nothing
//! here decides anything; the core does.

pub mod mavlink_link;
pub mod servo;

use std::path::PathBuf;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use anyhow::Context as _;
use mavlink::Message as _;
use tokio::signal::unix::{SignalKind, signal};
use tokio::sync::mpsc;
use tokio::time::Instant;

use crate::config::Config;
use crate::core::{Core, CoreSettings, SolverPlanner};
use crate::daemon::{Daemon, Event};
use crate::flightlog::FlightLog;
use crate::model::ArmModel;
use crate::routing::{AllowList, FrameKind, Router, Verdict};

/// What `aadc run` was asked to do.
#[derive(Debug, Clone)]
pub struct RunOptions {
    pub config: Config,
    pub log_dir: PathBuf,
    pub mavlink_url: String,
    pub servo_path: String,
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
    let key = match config.mavlink.signing_key_file.as_str() {
        "" => None,
        path => Some(mavlink_link::read_signing_key(path.as_ref())?),
    };
    let mut client = servo::open(&options.servo_path, config.servos.baud)?;
    let setup = servo::BusSetup {
        joint_ids: config.servos.joint_ids,
        gripper_id: config.servos.gripper_id,
        profile_velocity_raw: config.servos.profile_velocity_raw,
        profile_acceleration_raw: config.servos.profile_acceleration_raw,
        reply_margin_s: config.servos.read_timeout_ms as f64 * 1e-3,
    };
    let mode = servo::start_up(&mut client, &setup)
        .await
        .with_context(|| format!("servo bus {}", options.servo_path))?;
    tracing::info!("servos {:?} ready ({mode:?} Sync Read)", setup.joint_ids);
    let allow = AllowList::parse(&config.mavlink.allow_from)
        .map_err(|e| anyhow::anyhow!("mavlink.allow_from: {e}"))?;
    let mut link = mavlink_link::connect(&options.mavlink_url, key).await?;
    let mut router = link.router(allow.clone(), config.mavlink.heartbeat_timeout_s);
    tracing::info!("MAVLink on {}", options.mavlink_url);

    // The control loop polls the bus itself (see `servo_pipeline`): reopen it without a
    // reactor watching it.
    let timing = *client.timing();
    drop(client);
    let mut port = dynamixel::port::open_polled(options.servo_path.as_ref(), config.servos.baud)
        .with_context(|| format!("servo bus {}", options.servo_path))?;
    let (mav_tx, mut mav_rx) = mpsc::channel(256);
    let reader = link.spawn_reader(mav_tx, allow);
    let mut destinations = Vec::new();

    let epoch = Instant::now();
    let now = || epoch.elapsed().as_secs_f64();
    let arm = Box::new(ArmModel::new(config));
    let planner = Box::new(SolverPlanner::new(config).context("swing solver")?);
    let mut daemon = Daemon::new(Core::new(settings, arm, planner, now())?, timing, mode);
    let unix_s = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let mut log = FlightLog::create(&options.log_dir, unix_s, now()).with_context(|| {
        format!(
            "cannot create the flight log in {}",
            options.log_dir.display()
        )
    })?;
    tracing::info!("flight log {}", log.path().display());
    eprintln!("aadc run: ready");

    let mut servo_bytes = [0u8; 512];
    let mut bus_failing = false;
    let mut to_servos = Vec::with_capacity(128);
    tokio::pin!(stop);
    loop {
        let deadline = epoch + Duration::from_secs_f64(daemon.poll_timeout().max(0.0));
        tokio::select! {
            biased;
            _ = &mut stop => break,
            Some(m) = mav_rx.recv() => take_message(&mut daemon, router.as_mut(), now(), &m),
            _ = tokio::time::sleep_until(deadline) => {}
            else => break,
        }
        // Every wake-up follows the daemon's calling contract: every message that has come,
        // the servos' replies so far, the time, then what it has to send.
        while let Ok(m) = mav_rx.try_recv() {
            take_message(&mut daemon, router.as_mut(), now(), &m);
        }
        loop {
            match port.read_now(&mut servo_bytes) {
                Ok(0) => break,
                Ok(n) => {
                    bus_failing = false;
                    daemon.handle_servo_bytes(&servo_bytes[..n]);
                }
                Err(e) => {
                    // Once per outage: the core faults on the silence that follows.
                    if !bus_failing {
                        tracing::error!("servo bus: {e}");
                    }
                    bus_failing = true;
                    break;
                }
            }
        }
        daemon.handle_timeout(now());
        to_servos.clear();
        while daemon.poll_servo_transmit(&mut to_servos) {}
        if !to_servos.is_empty()
            && let Err(e) = port.write_now(&to_servos)
        {
            if !bus_failing {
                tracing::error!("servo bus: {e}");
            }
            bus_failing = true;
        }
        while let Some(Event::GripperFailed { id, error }) = daemon.poll_event() {
            tracing::error!("gripper servo {id}: {error}");
        }
        let header = daemon.mav_header();
        if let Some(router) = &router {
            router.destinations(now(), daemon.core().autopilot_id(), &mut destinations);
        }
        while let Some(m) = daemon.poll_mavlink() {
            if let mavlink::dialects::ardupilotmega::MavMessage::STATUSTEXT(t) = &m {
                tracing::info!("{}", t.text.to_str().unwrap_or(""));
            }
            let frame = link.encode(&header, &m);
            if let Err(e) = link.send(&frame, &destinations).await {
                tracing::warn!("MAVLink send: {e}");
            }
        }
        let t = now();
        while let Some(r) = daemon.poll_log() {
            if let Err(e) = log.append(&r, t) {
                tracing::error!("flight log: {e}");
            }
        }
    }
    // Hold: no further goals go out; the servos keep the last one with torque on.
    reader.abort();
    log.close().context("flushing the flight log")?;
    tracing::info!(
        "stopped: {:?}, {} goal sets superseded while the bus was busy",
        daemon.core().counters(),
        daemon.superseded_goals()
    );
    Ok(())
}

/// One received message: through the routing table on a datagram link (which drops refused
/// and spoofed senders), then to the core.
fn take_message(
    daemon: &mut Daemon,
    router: Option<&mut Router>,
    now_s: f64,
    m: &mavlink_link::Received,
) {
    if let (Some(router), Some(from)) = (router, m.from) {
        let Ok(system_id) = u8::try_from(m.header.system_id) else {
            return;
        };
        let kind = FrameKind::of_message_id(m.message.message_id());
        match router.on_frame(now_s, from, system_id, m.header.component_id, kind) {
            Verdict::Accept => {}
            Verdict::NotAllowed => return,
            Verdict::Spoofed { bound_to } => {
                tracing::debug!(
                    "MAVLink from {from} dropped: system {system_id} component {} is at {bound_to}",
                    m.header.component_id
                );
                return;
            }
        }
    }
    daemon.handle_mavlink(now_s, &m.header, &m.message, m.signed);
}
