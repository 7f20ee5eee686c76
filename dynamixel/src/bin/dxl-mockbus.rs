//! `dxl-mockbus --link PATH [--ids 11,12,13,14,15] [--baud 1000000] [--record FILE]
//! [--faults FILE]`: simulated XM430-W350 servos on a pseudo-terminal linked at PATH, until
//! killed, optionally misbehaving on cue as a timed fault script says
//! ([`dynamixel::mock::script`]; times count from the `ready` line).

use anyhow::Context as _;
use clap::Parser;
use dynamixel::mock::MockBus;
use dynamixel::mock::cli::Args;
use dynamixel::mock::pty::{BusClock, WallClock, serve_pty_recorded};
use dynamixel::mock::script::FaultScript;
use dynamixel::record::Recorder;
use std::io::Write;
use std::sync::{Arc, Mutex};
use std::time::Duration;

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
    if let Some((i, &id)) =
        (args.ids.iter().enumerate()).find(|(i, id)| args.ids[..*i].contains(id))
    {
        anyhow::bail!(
            "--ids: {id} is given twice (entries {} and {}): two servos of one ID answer at once",
            args.ids
                .iter()
                .position(|&x| x == id)
                .expect("found before")
                + 1,
            i + 1
        );
    }
    if dynamixel::xm430::code_of_baud(args.baud).is_none() {
        anyhow::bail!(
            "--baud {}: an XM430 runs at {} baud",
            args.baud,
            dynamixel::xm430::baud_rates_text()
        );
    }
    let script = match &args.faults {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("--faults: cannot read {}", path.display()))?;
            let script = FaultScript::parse(&text)
                .with_context(|| format!("--faults {}", path.display()))?;
            if let Some(id) = script.unknown_id(&args.ids) {
                anyhow::bail!(
                    "--faults {}: servo {id} is not on the bus (--ids {:?})",
                    path.display(),
                    args.ids
                );
            }
            script
        }
        None => FaultScript::default(),
    };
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
        let clock = Arc::new(WallClock::new());
        let mut server = serve_pty_recorded(&args.link, bus.clone(), clock.clone(), recorder)?;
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
        let lines = args.faults_stdin.then(stdin_lines);
        let faults = play(script, lines, &bus, clock.as_ref(), &args.ids);
        tokio::select! {
            r = server.join() => r?,
            () = faults => {}
            _ = tokio::signal::ctrl_c() => {}
            _ = term.recv() => {}
        }
        drop(server); // removes the link
        Ok(())
    })
}

/// Standard input's lines, read on a thread of their own (the channel closes at its end).
fn stdin_lines() -> tokio::sync::mpsc::UnboundedReceiver<String> {
    let (tx, rx) = tokio::sync::mpsc::unbounded_channel();
    std::thread::spawn(move || {
        for line in std::io::stdin().lines() {
            let Ok(line) = line else { break };
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    rx
}

/// Plays `script` on `bus`, adding the faults `lines` bring as they come; never returns.
async fn play(
    mut script: FaultScript,
    mut lines: Option<tokio::sync::mpsc::UnboundedReceiver<String>>,
    bus: &Mutex<MockBus>,
    clock: &dyn BusClock,
    ids: &[u8],
) {
    loop {
        let (applied, next) = script.apply_due(&mut bus.lock().unwrap(), clock.now_s());
        for change in applied {
            eprintln!("dxl-mockbus: t = {:.3} s: {change}", change.t_s);
        }
        let wait = match next {
            Some(t_s) => Duration::from_secs_f64(clock.real_delay_s(t_s)),
            None => Duration::from_secs(3600),
        };
        let line = async {
            match lines.as_mut() {
                Some(rx) => rx.recv().await,
                None => std::future::pending().await,
            }
        };
        tokio::select! {
            () = tokio::time::sleep(wait) => {}
            line = line => match line {
                None => lines = None,
                Some(line) if line.trim().is_empty() || line.trim_start().starts_with('#') => {}
                Some(line) => match FaultScript::parse_line(&line) {
                    Ok(more) => match more.unknown_id(ids) {
                        Some(id) => eprintln!("dxl-mockbus: stdin: servo {id} is not on the bus: {line}"),
                        None => script.extend(more, clock.now_s()),
                    },
                    Err(e) => eprintln!("dxl-mockbus: stdin: {e}: {line}"),
                },
            },
        }
    }
}
