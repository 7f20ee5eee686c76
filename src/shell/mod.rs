//! The tokio shell of `aadc run`: owns the MAVLink link, the servo bus, the timers, the
//! signals and the flight log, and moves bytes and time between them and the core. Nothing
//! here decides anything; the core does.

pub mod mavlink_link;
pub mod servo;
pub mod servo_pipeline;

use std::path::PathBuf;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use anyhow::Context as _;
use mavlink::AsyncMavConnection as _;
use tokio::signal::unix::{SignalKind, signal};
use tokio::sync::mpsc;
use tokio::time::Instant;

use crate::config::Config;
use crate::core::{Core, CoreSettings, Outbox, SolverPlanner};
use crate::flightlog::FlightLog;
use crate::model::ArmModel;
use servo_pipeline::{BusEvent, ServoPipeline};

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
    let key = config.signing_key()?;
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

    // The control loop polls the bus itself (see `servo_pipeline`): reopen it without a
    // reactor watching it.
    let timing = *client.timing();
    drop(client);
    let mut port = dynamixel::port::open_polled(options.servo_path.as_ref(), config.servos.baud)
        .with_context(|| format!("servo bus {}", options.servo_path))?;
    let mut bus = ServoPipeline::new(timing, mode);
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

    let mut servo_bytes = [0u8; 512];
    let mut bus_failing = false;
    let mut to_servos = Vec::with_capacity(128);
    tokio::pin!(stop);
    loop {
        let deadline = epoch + Duration::from_secs_f64(core.next_deadline().max(0.0));
        tokio::select! {
            biased;
            _ = &mut stop => break,
            Some(m) = mav_rx.recv() => core.handle_mavlink(now(), &m.header, &m.message, m.signed),
            _ = tokio::time::sleep_until(deadline) => {}
            else => break,
        }
        // On every wake-up: every message that has come, the servos' replies so far, then
        // whatever is due (a cycle within its window runs now, see `Core::poll`), then the
        // bus's next instructions.
        while let Ok(m) = mav_rx.try_recv() {
            core.handle_mavlink(now(), &m.header, &m.message, m.signed);
        }
        loop {
            match port.read_now(&mut servo_bytes) {
                Ok(0) => break,
                Ok(n) => {
                    bus_failing = false;
                    bus.on_bytes(&servo_bytes[..n]);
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
        to_servos.clear();
        let ended = bus.poll(now(), &mut to_servos);
        take_bus_event(&mut core, ended, now());
        core.poll(now());
        let Outbox {
            mavlink,
            servo,
            log: records,
        } = core.drain();
        for r in servo {
            bus.submit(r);
        }
        let ended = bus.poll(now(), &mut to_servos);
        take_bus_event(&mut core, ended, now());
        if !to_servos.is_empty()
            && let Err(e) = port.write_now(&to_servos)
        {
            if !bus_failing {
                tracing::error!("servo bus: {e}");
            }
            bus_failing = true;
        }
        let header = core.mav_header();
        for m in &mavlink {
            if let mavlink::dialects::ardupilotmega::MavMessage::STATUSTEXT(t) = m {
                tracing::info!("{}", t.text.to_str().unwrap_or(""));
            }
            if let Err(e) = link.send(&header, m).await {
                tracing::warn!("MAVLink send: {e}");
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
    reader.abort();
    log.close().context("flushing the flight log")?;
    tracing::info!(
        "stopped: {:?}, {} goal sets superseded while the bus was busy",
        core.counters(),
        bus.superseded_goals()
    );
    Ok(())
}

fn take_bus_event(core: &mut Core, event: Option<BusEvent>, now_s: f64) {
    match event {
        Some(BusEvent::Readings(r)) => core.handle_servo_readings(now_s, &r),
        Some(BusEvent::GripperFailed { id, error }) => {
            tracing::error!("gripper servo {id}: {error}")
        }
        None => {}
    }
}
