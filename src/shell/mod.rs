//! The tokio shell of `aadc run`: owns the MAVLink link, the servo bus, the timers, the
//! signals and the flight log, and moves bytes and time between them and the core. Nothing
//! here decides anything; the core does.

pub mod mavlink_link;
pub mod servo;

use std::path::PathBuf;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use anyhow::Context as _;
use mavlink::AsyncMavConnection as _;
use tokio::signal::unix::{SignalKind, signal};
use tokio::sync::mpsc;
use tokio::time::Instant;

use crate::config::Config;
use crate::core::{Core, CoreSettings, Outbox, ServoRequest, SolverPlanner};
use crate::flightlog::FlightLog;
use crate::model::ArmModel;

/// What `aadc run` was asked to do.
#[derive(Debug, Clone)]
pub struct RunOptions {
    pub config: Config,
    pub log_dir: PathBuf,
    pub mavlink_url: String,
    pub servo_path: String,
}

/// Requests that may wait for a busy bus before new ones are dropped (they are coalesced).
const SERVO_QUEUE: usize = 16;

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
    let link = mavlink_link::connect(&options.mavlink_url, key).await?;
    tracing::info!("MAVLink on {}", options.mavlink_url);

    let (servo_tx, servo_rx) = mpsc::channel(SERVO_QUEUE);
    let (readings_tx, mut readings_rx) = mpsc::channel(4);
    let servo_task = servo::spawn(client, mode, servo_rx, readings_tx);
    let (mav_tx, mut mav_rx) = mpsc::channel(256);
    let reader = mavlink_link::spawn_reader(link.clone(), mav_tx);

    let epoch = Instant::now();
    let now = || epoch.elapsed().as_secs_f64();
    let arm = Box::new(ArmModel::new(config));
    let planner = Box::new(SolverPlanner::new(config).context("swing solver")?);
    let mut core = Core::new(settings, arm, planner, now())?;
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

    let mut dropped_servo_requests = 0u64;
    tokio::pin!(stop);
    loop {
        let deadline = epoch + Duration::from_secs_f64(core.next_deadline().max(0.0));
        tokio::select! {
            biased;
            _ = &mut stop => break,
            Some(r) = readings_rx.recv() => core.handle_servo_readings(now(), &r),
            Some(m) = mav_rx.recv() => core.handle_mavlink(now(), &m.header, &m.message, m.signed),
            _ = tokio::time::sleep_until(deadline) => {}
            else => break,
        }
        // On every wake-up: a cycle due within its window runs now (see `Core::poll`).
        core.poll(now());
        let Outbox {
            mavlink,
            servo,
            log: records,
        } = core.drain();
        let header = core.mav_header();
        for m in &mavlink {
            if let mavlink::dialects::ardupilotmega::MavMessage::STATUSTEXT(t) = m {
                tracing::info!("{}", t.text.to_str().unwrap_or(""));
            }
            if let Err(e) = link.send(&header, m).await {
                tracing::warn!("MAVLink send: {e}");
            }
        }
        for r in servo {
            if let Err(mpsc::error::TrySendError::Full(r)) = servo_tx.try_send(r) {
                dropped_servo_requests += 1;
                if matches!(r, ServoRequest::WriteGripper { .. }) {
                    tracing::error!("servo bus busy: gripper request dropped");
                }
            }
        }
        let t = now();
        for r in &records {
            if let Err(e) = log.append(r, t) {
                tracing::error!("flight log: {e}");
            }
        }
    }
    // Hold: no further goals go out; the servos keep the last one with torque on.
    drop(servo_tx);
    reader.abort();
    let _ = servo_task.await;
    log.close().context("flushing the flight log")?;
    tracing::info!(
        "stopped: {:?}, {dropped_servo_requests} servo requests dropped while the bus was busy",
        core.counters()
    );
    Ok(())
}
