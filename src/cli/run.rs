//! `aadc run`: the companion daemon.

use std::path::PathBuf;

use crate::config::Config;
use crate::shell::{self, RunOptions};

/// Arguments of `aadc run`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Configuration file (TOML, as `aadc config` prints); the built-in default without it.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Directory for the flight log CSV (default: the configuration's `daemon.log_dir`).
    #[arg(long, value_name = "DIR")]
    pub log_dir: Option<PathBuf>,
    /// Autopilot link, overriding the configuration (udpin:, udpout:, tcpout:, serial:PORT:BAUD).
    #[arg(long, value_name = "URL")]
    pub mavlink: Option<String>,
    /// Servo bus device, overriding the configuration.
    #[arg(long, value_name = "PATH")]
    pub servo: Option<String>,
    /// Record every MAVLink frame received and sent to this .tlog file (default: beside the
    /// flight log as aadc-<unix seconds>.tlog, unless the configuration's `daemon.tlog` is false).
    #[arg(long, value_name = "FILE")]
    pub tlog: Option<PathBuf>,
}

/// Runs `aadc run` until SIGINT/SIGTERM.
pub fn run(args: Args) -> anyhow::Result<()> {
    let _ = tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .try_init();
    let config = Config::load_or_default(args.config.as_deref())?;
    let options = RunOptions {
        log_dir: args
            .log_dir
            .unwrap_or_else(|| PathBuf::from(&config.daemon.log_dir)),
        mavlink_url: args.mavlink.unwrap_or_else(|| config.mavlink.url.clone()),
        servo_path: args.servo.unwrap_or_else(|| config.servos.path.clone()),
        tlog: match args.tlog {
            Some(path) => shell::TlogTarget::File(path),
            None if config.daemon.tlog => shell::TlogTarget::BesideFlightLog,
            None => shell::TlogTarget::Off,
        },
        config,
    };
    // One runtime thread, for start-up, the signals, a stream link's reader and the servo
    // bus's reopening; the loop itself runs on a thread of its own (`shell::run`) and sleeps
    // in `poll`, not on this runtime's timer.
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    runtime.block_on(async { tokio::spawn(shell::run(options)).await? })
}
