//! The servo bus side of the shell: start-up (find the servos, check their model, apply the
//! settings, torque on) with the DYNAMIXEL client, and the client's outcomes in the core's
//! terms. The control loop's own bus traffic is in [`crate::daemon::servo_pipeline`].

use anyhow::{Context as _, bail};
use dynamixel::client::Client;
use dynamixel::transaction::Timing;
use dynamixel::xm430::{self, Register};
use tokio::io::{AsyncRead, AsyncWrite};

use crate::core::ServoReadings;
use crate::daemon::servo_pipeline::{ReadMode, to_readings};

/// What start-up applies.
#[derive(Debug, Clone)]
pub struct BusSetup {
    pub joint_ids: [u8; 4],
    pub gripper_id: u8,
    pub profile_velocity_raw: u32,
    pub profile_acceleration_raw: u32,
    /// Extra wait for replies in the control loop (USB and scheduling latency), s.
    pub reply_margin_s: f64,
}

/// Start-up is not in a hurry: a longer wait and a few tries per step, so one late reply
/// on a busy computer does not stop the daemon from starting.
const START_MARGIN_S: f64 = 0.05;
const START_TRIES: usize = 3;

/// Operating Mode value for position control.
const POSITION_MODE: i64 = 3;

/// Opens the serial port (or pty) at `path`.
pub fn open(path: &str, baud: u32) -> anyhow::Result<Client<dynamixel::port::SerialPort>> {
    let port = dynamixel::port::open(path.as_ref(), baud)
        .with_context(|| format!("cannot open the servo bus {path}"))?;
    Ok(Client::new(port, Timing::new(baud)))
}

/// Finds every servo, checks it is an XM430-W350, applies Return Delay Time 0, position mode
/// and the profile, enables torque, and finds out whether Fast Sync Read works.
pub async fn start_up<T: AsyncRead + AsyncWrite + Unpin>(
    client: &mut Client<T>,
    setup: &BusSetup,
) -> anyhow::Result<ReadMode> {
    let all: Vec<u8> = setup
        .joint_ids
        .iter()
        .copied()
        .chain([setup.gripper_id])
        .collect();
    client.timing_mut().margin_s = START_MARGIN_S;
    for &id in &all {
        let mut ping = client.ping(id).await;
        for _ in 1..START_TRIES {
            if ping.is_ok() {
                break;
            }
            ping = client.ping(id).await;
        }
        let info = ping.with_context(|| {
            format!("servo {id} does not answer a ping: check power, wiring, ID and baud")
        })?;
        if info.model != xm430::MODEL_NUMBER {
            bail!(
                "servo {id} is model {}, expected an XM430-W350 ({})",
                info.model,
                xm430::MODEL_NUMBER
            );
        }
        if info.alert {
            bail!(
                "servo {id} reports a hardware error: read Hardware Error Status, then reboot it"
            );
        }
    }
    for &id in &all {
        // EEPROM settings can only be written with torque off: touch them only when needed.
        let eeprom = [
            (&xm430::RETURN_DELAY_TIME, 0),
            (&xm430::OPERATING_MODE, POSITION_MODE),
        ];
        let mut needs = Vec::new();
        for (reg, want) in eeprom {
            if read(client, id, reg).await? != want {
                needs.push((reg, want));
            }
        }
        if !needs.is_empty() {
            if read(client, id, &xm430::TORQUE_ENABLE).await? != 0 {
                tracing::warn!("servo {id}: torque off briefly to change its EEPROM settings");
            }
            write(client, id, &xm430::TORQUE_ENABLE, 0).await?;
            for (reg, want) in needs {
                write(client, id, reg, want).await?;
            }
        }
        write(
            client,
            id,
            &xm430::PROFILE_ACCELERATION,
            i64::from(setup.profile_acceleration_raw),
        )
        .await?;
        write(
            client,
            id,
            &xm430::PROFILE_VELOCITY,
            i64::from(setup.profile_velocity_raw),
        )
        .await?;
        write(client, id, &xm430::TORQUE_ENABLE, 1).await?;
    }
    client.timing_mut().return_delay_s = 0.0;
    let joints = setup.joint_ids.to_vec();
    let fast = read_positions(client, ReadMode::Fast, &joints).await;
    if fast.outcomes.iter().all(|(_, r)| r.is_ok()) {
        client.timing_mut().margin_s = setup.reply_margin_s;
        return Ok(ReadMode::Fast);
    }
    let plain = read_positions(client, ReadMode::Plain, &joints).await;
    if let Some((id, Err(e))) = plain.outcomes.iter().find(|(_, r)| r.is_err()) {
        bail!("servo {id}: present position cannot be read: {e}");
    }
    tracing::warn!("Fast Sync Read not answered: using Sync Read");
    client.timing_mut().margin_s = setup.reply_margin_s;
    Ok(ReadMode::Plain)
}

async fn read<T: AsyncRead + AsyncWrite + Unpin>(
    client: &mut Client<T>,
    id: u8,
    reg: &Register,
) -> anyhow::Result<i64> {
    let mut result = client.read_register(id, reg).await;
    for _ in 1..START_TRIES {
        if result.is_ok() {
            break;
        }
        result = client.read_register(id, reg).await;
    }
    result.with_context(|| format!("servo {id}: cannot read {}", reg.name))
}

async fn write<T: AsyncRead + AsyncWrite + Unpin>(
    client: &mut Client<T>,
    id: u8,
    reg: &Register,
    value: i64,
) -> anyhow::Result<()> {
    let mut result = client.write_register(id, reg, value).await;
    for _ in 1..START_TRIES {
        if result.is_ok() {
            break;
        }
        result = client.write_register(id, reg, value).await;
    }
    result.with_context(|| format!("servo {id}: cannot write {} = {value}", reg.name))
}

/// Present positions by Fast Sync Read or Sync Read, each servo's outcome.
pub async fn read_positions<T: AsyncRead + AsyncWrite + Unpin>(
    client: &mut Client<T>,
    mode: ReadMode,
    ids: &[u8],
) -> ServoReadings {
    let result = client.transact(&mode.instruction(ids)).await;
    ServoReadings {
        outcomes: to_readings(ids, result),
    }
}
