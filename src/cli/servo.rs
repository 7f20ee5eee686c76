//! `aadc servo`: tools for a person at a real DYNAMIXEL bus: `scan`, `ping`, `read`,
//! `write`, `reboot`, and `setup`, which applies the configured servo settings and says
//! what it changed.

use anyhow::{Context, bail};
use clap::Subcommand;
use dynamixel::client::Client;
use dynamixel::transaction::Timing;
use dynamixel::xm430::{self, Register};

use crate::servo_setup;
use std::path::PathBuf;
use tokio::io::{AsyncRead, AsyncWrite};

/// Arguments of `aadc servo`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Configuration file (default: the built-in configuration).
    #[arg(long, global = true, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Serial port of the bus (default: the configuration's `servos.path`).
    #[arg(long, global = true, value_name = "PATH")]
    servo: Option<PathBuf>,
    /// Baud rate (default: the configuration's `servos.baud`).
    #[arg(long, global = true, value_name = "N")]
    baud: Option<u32>,
    /// Extra wait for replies beyond the wire time, ms.
    #[arg(long, global = true, value_name = "MS", default_value_t = 20)]
    margin_ms: u64,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Which IDs answer a broadcast Ping, with model and firmware.
    Scan,
    /// Ping one servo.
    Ping { id: u8 },
    /// Read a register by name (`present_position`) or start address; with --len, that
    /// many raw bytes from there (any address).
    Read {
        id: u8,
        register: String,
        /// Read N raw bytes from the register's address instead of the register.
        #[arg(long, value_name = "N")]
        len: Option<u16>,
    },
    /// Write a raw value to a register (by name or address).
    Write {
        id: u8,
        register: String,
        value: i64,
    },
    /// Reboot a servo (clears a hardware error; torque comes back off).
    Reboot { id: u8 },
    /// Apply the configured settings (Return Delay Time 0, operating modes, profile) to the
    /// joint and gripper servos, and report what changed. Turns torque off where an EEPROM
    /// setting must change: run it on the bench, never in flight.
    Setup,
}

/// Runs `aadc servo`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let mut config = crate::config::Config::load_or_default(args.config.as_deref())?;
    if let Some(baud) = args.baud {
        // A rate the servos cannot run at (0 would hang the line up) is refused by the
        // configuration's own rule.
        config.servos.baud = baud;
        let file = args
            .config
            .as_ref()
            .map_or("(built-in)".to_string(), |p| p.display().to_string());
        config.validate(&format!("{file} with --baud"))?;
    }
    let path = args
        .servo
        .clone()
        .unwrap_or_else(|| PathBuf::from(&config.servos.path));
    let baud = config.servos.baud;
    if let Some(warning) = dynamixel::port::check_latency_timer(&path) {
        eprintln!("warning: {warning}");
    }
    let timing = Timing {
        margin_s: args.margin_ms as f64 / 1000.0,
        ..Timing::new(baud)
    };
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    rt.block_on(async {
        let port = dynamixel::port::open(&path, baud)?;
        let mut client = Client::new(port, timing);
        let mut out = String::new();
        let result = execute(&mut client, &args.command, &config.servos, &mut out).await;
        print!("{out}");
        result
    })
}

/// Runs one subcommand on `client`, appending the report to `out`.
async fn execute<T: AsyncRead + AsyncWrite + Unpin>(
    client: &mut Client<T>,
    command: &Command,
    servos: &crate::config::ServoConfig,
    out: &mut String,
) -> anyhow::Result<()> {
    match command {
        Command::Scan => {
            let found = client.scan().await?;
            if found.is_empty() {
                bail!(
                    "no servo answered at {} baud (check power, wiring and baud rate)",
                    client.timing().baud
                );
            }
            for (id, info) in found {
                out.push_str(&format!(
                    "ID {id:3}: model {} ({}), firmware {}{}\n",
                    info.model,
                    model_name(info.model),
                    info.firmware,
                    alert_note(info.alert)
                ));
            }
        }
        Command::Ping { id } => {
            let info = client
                .ping(*id)
                .await
                .with_context(|| format!("ping {id}"))?;
            out.push_str(&format!(
                "ID {id}: model {} ({}), firmware {}{}\n",
                info.model,
                model_name(info.model),
                info.firmware,
                alert_note(info.alert)
            ));
        }
        Command::Read {
            id,
            register,
            len: None,
        } => {
            let r = parse_register(register)?.with_context(|| {
                format!("`{register}` is not the start of a register: give --len to read raw bytes")
            })?;
            let value = client
                .read_register(*id, r)
                .await
                .with_context(|| format!("read {} of ID {id}", r.name))?;
            out.push_str(&format!("ID {id} {} = {}\n", r.name, describe(r, value)));
        }
        Command::Read {
            id,
            register,
            len: Some(len),
        } => {
            let address = match parse_register(register)? {
                Some(r) => r.address,
                None => register.parse()?,
            };
            let reply = client
                .read(*id, address, *len)
                .await
                .with_context(|| format!("read {len} bytes at {address} of ID {id}"))?;
            let hex: Vec<String> = reply.data.iter().map(|b| format!("{b:02X}")).collect();
            out.push_str(&format!(
                "ID {id} [{address}..{}] = {}\n",
                u32::from(address) + u32::from(*len),
                hex.join(" ")
            ));
        }
        Command::Write {
            id,
            register,
            value,
        } => {
            let r = parse_register(register)?.with_context(|| {
                format!("`{register}` is not a register name or the start address of one")
            })?;
            client
                .write_register(*id, r, *value)
                .await
                .with_context(|| format!("write {} = {value} to ID {id}", r.name))?;
            out.push_str(&format!("ID {id} {} <- {}\n", r.name, describe(r, *value)));
        }
        Command::Reboot { id } => {
            client
                .reboot(*id)
                .await
                .with_context(|| format!("reboot {id}"))?;
            out.push_str(&format!("ID {id}: rebooted\n"));
        }
        Command::Setup => setup(client, servos, out).await?,
    }
    Ok(())
}

/// Applies the set-up plan to every servo, reporting each one's changes; a servo that fails
/// does not stop the others.
async fn setup<T: AsyncRead + AsyncWrite + Unpin>(
    client: &mut Client<T>,
    servos: &crate::config::ServoConfig,
    out: &mut String,
) -> anyhow::Result<()> {
    let mut failures = Vec::new();
    for plan in servo_setup::plan(servos) {
        let id = plan.id;
        let result = match client.ping(id).await {
            Ok(_) => crate::shell::servo::apply(client, &plan).await,
            Err(e) => Err(anyhow::Error::new(e).context(format!("ping {id}"))),
        };
        match result {
            Ok(changes) if changes.is_empty() => {
                out.push_str(&format!("ID {id}: already set up\n"));
            }
            Ok(changes) => out.push_str(&format!("ID {id}: {}\n", changes.join(", "))),
            Err(e) => {
                out.push_str(&format!("ID {id}: FAILED: {e:#}\n"));
                failures.push(id);
            }
        }
    }
    // The servos now answer with no Return Delay Time.
    client.timing_mut().return_delay_s = 0.0;
    if !failures.is_empty() {
        bail!("setup failed for IDs {failures:?}");
    }
    Ok(())
}

/// A register named `text` (`goal_position`, `Goal Position`) or starting at address `text`.
fn parse_register(text: &str) -> anyhow::Result<Option<&'static Register>> {
    if let Some(r) = xm430::register_named(text) {
        return Ok(Some(r));
    }
    match text.parse::<u16>() {
        Ok(address) => Ok(xm430::register_at(address)),
        Err(_) => bail!(
            "unknown register `{text}` (names as in the XM430 control table, e.g. present_position)"
        ),
    }
}

/// A raw value with its physical meaning where it has one.
fn describe(r: &Register, raw: i64) -> String {
    let unit = match r.address {
        116 | 132 | 140 => format!(" ({:.4} rad)", xm430::raw_to_rad(raw as i32)),
        104 | 128 | 136 | 44 => format!(" ({:.4} rad/s)", xm430::velocity_raw_to_rad_s(raw as i32)),
        102 | 126 | 38 => format!(" ({:.3} A)", xm430::current_raw_to_a(raw as i16)),
        144 | 32 | 34 => format!(" ({:.1} V)", raw as f64 / 10.0),
        146 | 31 => " (°C)".to_string(),
        9 => format!(" ({} µs)", raw * 2),
        8 => xm430::baud_of_code(raw as u8).map_or(String::new(), |b| format!(" ({b} baud)")),
        _ => String::new(),
    };
    format!("{raw}{unit}")
}

fn model_name(model: u16) -> &'static str {
    if model == xm430::MODEL_NUMBER {
        "XM430-W350"
    } else {
        "unknown model"
    }
}

fn alert_note(alert: bool) -> &'static str {
    if alert {
        " [ALERT: hardware error, read hardware_error_status; reboot clears it]"
    } else {
        ""
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dynamixel::mock::MockBus;
    use dynamixel::mock::pty::{WallClock, serve_pty};
    use std::sync::{Arc, Mutex};

    /// The commands against mock servos on a real pty, opened as a serial port.
    async fn on_pty(
        bus: MockBus,
        commands: &[Command],
    ) -> (Vec<anyhow::Result<String>>, Arc<Mutex<MockBus>>) {
        let link = std::env::temp_dir().join(format!(
            "aadc-servo-cli-{}-{}",
            std::process::id(),
            rand_suffix()
        ));
        let bus = Arc::new(Mutex::new(bus));
        let server = serve_pty(&link, bus.clone(), Arc::new(WallClock::new())).unwrap();
        let port = dynamixel::port::open(std::path::Path::new(&link), 1_000_000).unwrap();
        let mut client = Client::new(
            port,
            Timing {
                margin_s: 0.15,
                ..Timing::new(1_000_000)
            },
        );
        let servos = crate::config::ServoConfig {
            profile_velocity_raw: 20,
            profile_acceleration_raw: 10,
            base_profile_acceleration_raw: 10,
            ..Default::default()
        };
        let mut results = Vec::new();
        for c in commands {
            let mut out = String::new();
            let r = execute(&mut client, c, &servos, &mut out).await;
            results.push(r.map(|()| out));
        }
        drop(server);
        (results, bus)
    }

    fn rand_suffix() -> u64 {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64)
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn scan_ping_read_write_reboot() {
        let (r, bus) = on_pty(
            MockBus::new(&[11, 12, 15], 1_000_000),
            &[
                Command::Scan,
                Command::Ping { id: 12 },
                Command::Read {
                    id: 12,
                    register: "present_position".into(),
                    len: None,
                },
                Command::Write {
                    id: 12,
                    register: "return_delay_time".into(),
                    value: 0,
                },
                Command::Read {
                    id: 12,
                    register: "0".into(),
                    len: Some(7),
                },
                Command::Write {
                    id: 12,
                    register: "torque_enable".into(),
                    value: 1,
                },
                Command::Write {
                    id: 12,
                    register: "operating_mode".into(),
                    value: 1,
                },
                Command::Reboot { id: 12 },
                Command::Ping { id: 13 },
            ],
        )
        .await;
        let text: Vec<String> = r
            .iter()
            .map(|x| {
                x.as_ref()
                    .map_or_else(|e| format!("error: {e:#}"), Clone::clone)
            })
            .collect();
        assert_eq!(
            text[0],
            "ID  11: model 1020 (XM430-W350), firmware 52\nID  12: model 1020 (XM430-W350), firmware 52\nID  15: model 1020 (XM430-W350), firmware 52\n"
        );
        assert_eq!(text[2], "ID 12 Present Position = 2048 (0.0000 rad)\n");
        assert_eq!(text[3], "ID 12 Return Delay Time <- 0 (0 µs)\n");
        assert_eq!(
            text[4], "ID 12 [0..7] = FC 03 00 00 00 00 34\n",
            "model 1020, firmware 52"
        );
        assert!(text[6].contains("access error (7)"), "{}", text[6]);
        assert_eq!(text[7], "ID 12: rebooted\n");
        assert!(text[8].contains("no reply"), "{}", text[8]);
        assert!(
            !bus.lock().unwrap().servo(12).unwrap().torque_enabled(),
            "reboot turned torque off"
        );
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn setup_reports_what_it_changed_and_then_nothing() {
        let mut bus = MockBus::new(&[11, 12, 13, 14, 15], 1_000_000);
        bus.servo_mut(13).unwrap().write(64, &[1], 0.0).unwrap(); // torque on: EEPROM locked
        let (r, bus) = on_pty(bus, &[Command::Setup, Command::Setup]).await;
        let first = r[0].as_ref().unwrap();
        assert!(first.contains("ID 11: Return Delay Time 250 -> 0, Profile Velocity 0 -> 20, Profile Acceleration 0 -> 10\n"), "{first}");
        assert!(
            first.contains(
                "ID 13: Torque Enable 1 -> 0 (to change EEPROM), Return Delay Time 250 -> 0"
            ),
            "{first}"
        );
        assert!(
            first.contains("ID 15: Return Delay Time 250 -> 0, Operating Mode 3 -> 5"),
            "{first}"
        );
        let second = r[1].as_ref().unwrap();
        assert_eq!(second.matches("already set up").count(), 5, "{second}");
        let bus = bus.lock().unwrap();
        assert_eq!(bus.servo(15).unwrap().get(&xm430::OPERATING_MODE), 5);
        assert_eq!(bus.servo(11).unwrap().get(&xm430::RETURN_DELAY_TIME), 0);
    }

    #[test]
    fn register_names_and_addresses() {
        assert_eq!(
            parse_register("Goal Position").unwrap(),
            Some(&xm430::GOAL_POSITION)
        );
        assert_eq!(parse_register("116").unwrap(), Some(&xm430::GOAL_POSITION));
        assert_eq!(parse_register("117").unwrap(), None);
        assert!(parse_register("flux_capacitor").is_err());
        assert_eq!(describe(&xm430::PRESENT_CURRENT, 200), "200 (0.538 A)");
    }
}
