//! `dxl-mockbus --link PATH [--ids 11,12,13,14,15] [--baud 1000000] [--record FILE]`:
//! simulated XM430-W350 servos on a pseudo-terminal linked at PATH, until killed.

use clap::Parser;
use dynamixel::mock::MockBus;
use dynamixel::mock::pty::{WallClock, serve_pty_recorded};
use dynamixel::record::Recorder;
use std::io::Write;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

#[derive(Parser)]
#[command(
    name = "dxl-mockbus",
    version,
    about = "Simulated DYNAMIXEL XM430-W350 servos on a pseudo-terminal"
)]
struct Args {
    /// Path of the link to the pty that clients open (replaced if it exists).
    #[arg(long)]
    link: PathBuf,
    /// Servo IDs on the bus.
    #[arg(long, value_delimiter = ',', default_value = "11,12,13,14,15")]
    ids: Vec<u8>,
    /// Bus baud rate (the servos' Baud Rate register is set to match).
    #[arg(long, default_value_t = 1_000_000)]
    baud: u32,
    /// Record the session (both directions, timed) to FILE in the `dxl-bus-recording v1` format.
    #[arg(long)]
    record: Option<PathBuf>,
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    match run(args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("dxl-mockbus: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(args: Args) -> anyhow::Result<()> {
    if let Some(&bad) = args
        .ids
        .iter()
        .find(|&&id| id > dynamixel::protocol::MAX_DEVICE_ID)
    {
        anyhow::bail!("--ids: {bad} is not a servo ID (0-252)");
    }
    if dynamixel::xm430::code_of_baud(args.baud).is_none() {
        anyhow::bail!(
            "--baud {}: an XM430 runs at 9600, 57600, 115200, 1M, 2M, 3M, 4M or 4.5M",
            args.baud
        );
    }
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    rt.block_on(async {
        let bus = Arc::new(Mutex::new(MockBus::new(&args.ids, args.baud)));
        let recorder = match &args.record {
            Some(path) => Some(Arc::new(Mutex::new(Recorder::create(
                path,
                Some(args.baud),
            )?))),
            None => None,
        };
        let mut server = serve_pty_recorded(&args.link, bus, Arc::new(WallClock::new()), recorder)?;
        println!("ready");
        std::io::stdout().flush()?;
        eprintln!(
            "dxl-mockbus: servos {:?} at {} baud on {} -> {}",
            args.ids,
            args.baud,
            args.link.display(),
            server.device().display()
        );
        let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
        tokio::select! {
            r = server.join() => r?,
            _ = tokio::signal::ctrl_c() => {}
            _ = term.recv() => {}
        }
        drop(server); // removes the link
        Ok(())
    })
}
