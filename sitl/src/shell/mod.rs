//! The tokio shell of `aadc-sitl`: UDP links, the servo pty, real-time
//! pacing and signals around the pure [`Vehicle`].

pub mod udp;

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use dynamixel::mock::pty::{BusClock, ScaledClock, serve_pty_recorded};
use dynamixel::record::Recorder;
use tokio::signal::unix::{SignalKind, signal};
use tokio::time::MissedTickBehavior;

use crate::mav::Link;
use crate::plant::PlantParams;
use crate::scenario::Scenario;
use crate::servos::{SharedBus, arm_bus_at};
use crate::truth;
use crate::vehicle::{Vehicle, VehicleConfig};
use udp::UdpLink;

/// The real-time factors `--speed` takes. Slower than 0.01, sim2's 50 s of flight take more
/// than an hour and a half; faster than 100, one 1 ms tick of the loop is more than 0.1 s of
/// flight (ten of the daemon's 100 Hz cycles, whose samples and servo replies then come in
/// bursts), and the plant and autopilot alone run only about 1340 times real time.
pub const SPEED_RANGE: std::ops::RangeInclusive<f64> = 0.01..=100.0;

/// What `aadc-sitl` was asked to do.
#[derive(Debug, Clone)]
pub struct Options {
    pub scenario: Scenario,
    /// The simulated vehicle.
    pub plant: PlantParams,
    pub autopilot_url: String,
    pub gcs_url: String,
    pub servo_link: Option<PathBuf>,
    pub servo_record: Option<PathBuf>,
    pub speed: f64,
    pub truth_out: Option<PathBuf>,
    pub gyro_noise: bool,
    pub seed: u64,
    /// The autopilot the vehicle plays.
    pub personality: crate::mav::Personality,
    /// Where joints 1-4 stand at boot, rad ([`crate::servos::arm_bus_at`]).
    pub arm_pose_rad: [f64; crate::arm::JOINTS],
}

/// [`run`] on a runtime of its own with two workers. Built here, not in the binary, so the
/// runtime's code for the SITL's futures is compiled with this crate's optimisation even in
/// a debug build (unoptimised, the servo replies go out milliseconds late).
pub fn run_blocking(opts: Options) -> anyhow::Result<()> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?
        .block_on(run(opts))
}

/// Runs the vehicle until the scenario ends or a signal arrives; writes the
/// truth file last.
pub async fn run(opts: Options) -> anyhow::Result<()> {
    anyhow::ensure!(
        SPEED_RANGE.contains(&opts.speed),
        "--speed {}: expected a real-time factor in {}..={} (1 = wall clock)",
        opts.speed,
        SPEED_RANGE.start(),
        SPEED_RANGE.end()
    );
    let mut config = VehicleConfig::new(opts.plant.clone(), &opts.scenario);
    config.flight.gyro_noise = opts.gyro_noise;
    config.flight.seed = opts.seed;
    config.personality = opts.personality.clone();

    let bus = Arc::new(Mutex::new(arm_bus_at(opts.arm_pose_rad)));
    let mut vehicle = Vehicle::new(config, opts.scenario.clone(), SharedBus::new(bus.clone()))?;
    let mut onboard = UdpLink::open(&opts.autopilot_url).await?;
    let mut gcs = UdpLink::open(&opts.gcs_url).await?;

    let link_path = match &opts.servo_link {
        Some(p) => p.clone(),
        None => std::env::temp_dir().join(format!("aadc-sitl-servos-{}", std::process::id())),
    };
    // The bus clock is the vehicle's: it starts at 0 now and runs at --speed.
    let clock = ScaledClock::new(0.0, opts.speed);
    let recorder = match &opts.servo_record {
        Some(path) => Some(Arc::new(Mutex::new(
            Recorder::create(path, Some(crate::servos::BAUD))
                .map_err(|e| anyhow::anyhow!("servo record {}: {e}", path.display()))?,
        ))),
        None => None,
    };
    // The truth file is opened now, so a path that cannot be written is said before the
    // flight rather than after it.
    let truth_file = match &opts.truth_out {
        Some(path) => Some((
            path,
            std::fs::File::create(path)
                .map_err(|e| anyhow::anyhow!("truth file {}: {e}", path.display()))?,
        )),
        None => None,
    };
    let _pty = serve_pty_recorded(&link_path, bus, Arc::new(clock), recorder.clone())
        .map_err(|e| anyhow::anyhow!("servo link {}: {e}", link_path.display()))?;
    eprintln!(
        "aadc-sitl: scenario {} ({} s after a {} s pre-roll), onboard {}, gcs {}, servos on {}",
        opts.scenario.name,
        opts.scenario.duration_s,
        opts.scenario.settle_s,
        onboard.url(),
        gcs.url(),
        link_path.display()
    );
    {
        let mut out = std::io::stdout().lock();
        writeln!(out, "ready")?;
        out.flush()?;
    }

    let mut sigint = signal(SignalKind::interrupt())?;
    let mut sigterm = signal(SignalKind::terminate())?;
    let mut tick = tokio::time::interval(Duration::from_millis(1));
    tick.set_missed_tick_behavior(MissedTickBehavior::Skip);
    let end_s = opts.scenario.settle_s + opts.scenario.duration_s;
    let mut buf_onboard = vec![0u8; 65536];
    let mut buf_gcs = vec![0u8; 65536];
    let mut last_step_s = clock.now_s();
    loop {
        tokio::select! {
            _ = tick.tick() => {
                let now = clock.now_s().min(end_s);
                note_stall(recorder.as_deref(), now, now - last_step_s);
                last_step_s = now;
                vehicle.catch_up_to(now);
            }
            r = onboard.recv(&mut buf_onboard) => {
                let n = r?;
                vehicle.mavlink_in(Link::Onboard, &buf_onboard[..n]);
            }
            r = gcs.recv(&mut buf_gcs) => {
                let n = r?;
                vehicle.mavlink_in(Link::Gcs, &buf_gcs[..n]);
            }
            _ = sigint.recv() => break,
            _ = sigterm.recv() => break,
        }
        for (link, bytes) in vehicle.mavlink_out() {
            match link {
                Link::Onboard => onboard.send(&bytes).await,
                Link::Gcs => gcs.send(&bytes).await,
            }
        }
        if vehicle.finished() {
            break;
        }
    }
    for link in Link::ALL {
        let s = vehicle.mavlink().stats(link);
        eprintln!(
            "aadc-sitl: {link:?} link: {} frames, {} malformed, {} bytes discarded",
            s.frames, s.malformed, s.discarded_bytes
        );
    }
    if let Some((path, file)) = truth_file {
        write_truth(path, file, &vehicle)?;
    }
    Ok(())
}

/// Gaps of the 1 ms simulation loop longer than this are noted in the servo record, s.
const STALL_NOTE_S: f64 = 0.01;
/// ... and said on stderr, s: a daemon with a short reply margin may time out behind them.
const STALL_WARN_S: f64 = 0.05;

/// Notes that the simulation loop last ran `gap_s` before bus time `now_s`, if that is long:
/// the machine did not run the SITL in time, so its replies and telemetry were late too.
fn note_stall(recorder: Option<&Mutex<Recorder>>, now_s: f64, gap_s: f64) {
    if gap_s > STALL_WARN_S {
        eprintln!(
            "aadc-sitl: the simulation loop stalled {:.0} ms before bus time {now_s:.3} s (an overloaded machine?)",
            gap_s * 1e3
        );
    }
    if gap_s > STALL_NOTE_S
        && let Some(r) = recorder
    {
        let _ = r
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .note("stall", now_s, gap_s);
    }
}

fn write_truth<B: crate::vehicle::ServoBus>(
    path: &Path,
    mut file: std::fs::File,
    vehicle: &Vehicle<B>,
) -> anyhow::Result<()> {
    let motors = vehicle.flight().plant().params().rotors.used();
    file.write_all(truth::to_csv(vehicle.truth(), motors).as_bytes())
        .map_err(|e| anyhow::anyhow!("writing truth file {}: {e}", path.display()))
}
