//! The servo bus side of the shell: start-up (find the servos, check their model, apply the
//! settings, torque on) with the DYNAMIXEL client, and the client's outcomes in the core's
//! terms. The control loop's own bus traffic is in [`crate::daemon::servo_pipeline`].

use anyhow::{Context as _, bail};
use dynamixel::client::Client;
use dynamixel::protocol::ErrorCode;
use dynamixel::transaction::{ServoError, Timing};
use dynamixel::xm430::{self, Register};
use tokio::io::{AsyncRead, AsyncWrite};

use crate::config::ServoConfig;
use crate::core::ServoReadings;
use crate::core::servo_health::{self, ServoHealth, Verdict};
use crate::daemon::servo_pipeline::{HealthForm, ReadForms, ReadMode, to_readings};
use crate::servo_setup::{self, ServoPlan};

/// What start-up applies.
#[derive(Debug, Clone)]
pub struct BusSetup {
    /// The servos and their settings ([`servo_setup::plan`]).
    pub servos: ServoConfig,
    /// Extra wait for replies in the control loop (USB and scheduling latency), s.
    pub reply_margin_s: f64,
}

/// Start-up is not in a hurry: a longer wait and a few tries per step, so one late reply
/// on a busy computer does not stop the daemon from starting.
const START_MARGIN_S: f64 = 0.05;
const START_TRIES: usize = 3;

/// Opens the serial port (or pty) at `path`.
pub fn open(path: &str, baud: u32) -> anyhow::Result<Client<dynamixel::port::SerialPort>> {
    let port = dynamixel::port::open(path.as_ref(), baud)
        .with_context(|| format!("cannot open the servo bus {path}"))?;
    Ok(Client::new(port, Timing::new(baud)))
}

/// Finds every servo, checks it is an XM430-W350 and judges its Shutdown and Hardware Error
/// Status as the daemon will once its torque is on ([`servo_health::judge`]: a fault is
/// refused, a warning such as an input-voltage alarm is logged), applies the set-up plan
/// ([`servo_setup::plan`]), enables torque, and finds out whether Fast Sync Read works and
/// whether the servos answer the health block ([`HealthForm`]).
pub async fn start_up<T: AsyncRead + AsyncWrite + Unpin>(
    client: &mut Client<T>,
    setup: &BusSetup,
) -> anyhow::Result<ReadForms> {
    let s = &setup.servos;
    let all: Vec<u8> = s.joint_ids.iter().copied().chain([s.gripper_id]).collect();
    client.timing_mut().margin_s = START_MARGIN_S;
    let mut shutdown = Vec::with_capacity(s.joint_ids.len());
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
        let health = ServoHealth {
            shutdown: read(client, id, &xm430::SHUTDOWN).await? as u8,
            // As the daemon judges it once the torque is on: start-up turns it on.
            torque_enabled: true,
            hardware_error: read(client, id, &xm430::HARDWARE_ERROR_STATUS).await? as u8,
        };
        match servo_health::judge(&health) {
            Verdict::Fault(cause) => bail!(
                "servo {id} reports a hardware error: {}; {}",
                cause.explain(health.hardware_error),
                servo_health::fault_fix(id)
            ),
            Verdict::Warning { bits } => tracing::warn!(
                "servo {id} warns (Hardware Error Status 0x{bits:02x}): {}; starting, the swing \
                 runs with it",
                servo_health::warning_meaning(bits)
            ),
            Verdict::Healthy => {}
        }
        if s.joint_ids.contains(&id) {
            shutdown.push((id, health.shutdown));
        }
    }
    for servo in servo_setup::plan(&setup.servos) {
        let changes = apply(client, &servo).await?;
        if !changes.is_empty() {
            tracing::warn!("servo {} set up: {}", servo.id, changes.join(", "));
        }
        write(client, servo.id, &xm430::TORQUE_ENABLE, 1).await?;
    }
    client.timing_mut().return_delay_s = 0.0;
    let joints = s.joint_ids.to_vec();
    let fast = read_positions(client, ReadMode::Fast, &joints).await;
    let positions = if fast.outcomes.iter().all(|(_, r)| r.is_ok()) {
        ReadMode::Fast
    } else {
        let plain = read_positions(client, ReadMode::Plain, &joints).await;
        if let Some((id, Err(e))) = plain.outcomes.iter().find(|(_, r)| r.is_err()) {
            bail!("servo {id}: present position cannot be read: {e}");
        }
        tracing::warn!("Fast Sync Read not answered: using Sync Read");
        ReadMode::Plain
    };
    let health = health_form(client, positions, &joints, shutdown).await?;
    client.timing_mut().margin_s = setup.reply_margin_s;
    Ok(ReadForms { positions, health })
}

/// The first form of the health read the joint servos all answer: the block, else the
/// registers apart ([`HealthForm`]). Only a refusal rules a form out: a lost reply says
/// nothing of it (the control loop judges silence).
async fn health_form<T: AsyncRead + AsyncWrite + Unpin>(
    client: &mut Client<T>,
    mode: ReadMode,
    joints: &[u8],
    shutdown: Vec<(u8, u8)>,
) -> anyhow::Result<HealthForm> {
    let block = HealthForm::Block;
    let Some((id, code)) = refusal(client, &block, mode, joints).await? else {
        return Ok(block);
    };
    tracing::warn!(
        "servo {id} refuses a read of Shutdown to Hardware Error Status (63-70, across the \
         undefined 66-67): {code}; reading Torque Enable and Hardware Error Status apart"
    );
    let apart = HealthForm::Apart { shutdown };
    let Some((id, code)) = refusal(client, &apart, mode, joints).await? else {
        return Ok(apart);
    };
    bail!(
        "servo {id} refuses a read of Torque Enable or Hardware Error Status ({code}): the \
         daemon could not see it shut down; check its firmware (`aadc servo read {id} \
         hardware_error_status`)"
    )
}

/// The first servo that refuses a health read of `form`, and its error.
async fn refusal<T: AsyncRead + AsyncWrite + Unpin>(
    client: &mut Client<T>,
    form: &HealthForm,
    mode: ReadMode,
    joints: &[u8],
) -> anyhow::Result<Option<(u8, ErrorCode)>> {
    for read in form.instructions(mode, joints) {
        let outcomes = client
            .transact(&read)
            .await
            .context("reading the servos' health registers")?;
        let refused = outcomes.into_iter().find_map(|(id, r)| match r {
            Err(ServoError::Refused { code, .. }) => Some((id, code)),
            _ => None,
        });
        if refused.is_some() {
            return Ok(refused);
        }
    }
    Ok(None)
}

/// Applies one servo's plan: each setting is read and written only where it differs, so a
/// servo that is set up keeps its EEPROM untouched; torque goes off first when an EEPROM
/// setting must change (EEPROM is locked while torque is on). Returns what changed, as
/// `Register old -> new`.
pub async fn apply<T: AsyncRead + AsyncWrite + Unpin>(
    client: &mut Client<T>,
    plan: &ServoPlan,
) -> anyhow::Result<Vec<String>> {
    let id = plan.id;
    let mut changes = Vec::new();
    let mut torque_off = false;
    for setting in &plan.settings {
        let (reg, value) = (setting.register, setting.value);
        let now = read(client, id, reg).await?;
        if now == value {
            continue;
        }
        if setting.is_eeprom() && !torque_off && read(client, id, &xm430::TORQUE_ENABLE).await? != 0
        {
            write(client, id, &xm430::TORQUE_ENABLE, 0).await?;
            changes.push("Torque Enable 1 -> 0 (to change EEPROM)".to_string());
            torque_off = true;
        }
        write(client, id, reg, value).await?;
        changes.push(format!("{} {now} -> {value}", reg.name));
    }
    Ok(changes)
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

#[cfg(test)]
mod tests {
    use super::*;
    use dynamixel::mock::MockBus;
    use dynamixel::mock::pty::{WallClock, serve_pty};
    use std::sync::{Arc, Mutex};

    use dynamixel::xm430::hardware_error::{ENCODER, INPUT_VOLTAGE, OVERLOAD};

    /// `start_up` with the default configuration (and `servos`' profile) against `bus` on a
    /// pty; the bus afterwards.
    async fn start_up_on(
        bus: MockBus,
        tag: &str,
    ) -> (anyhow::Result<ReadForms>, Arc<Mutex<MockBus>>) {
        let link = std::env::temp_dir().join(format!("aadc-start-up-{tag}-{}", std::process::id()));
        let bus = Arc::new(Mutex::new(bus));
        let server = serve_pty(&link, bus.clone(), Arc::new(WallClock::new())).unwrap();
        let mut client = open(link.to_str().unwrap(), 1_000_000).unwrap();
        let servos = ServoConfig {
            profile_velocity_raw: 20,
            profile_acceleration_raw: 10,
            base_profile_acceleration_raw: 10,
            ..Default::default()
        };
        let setup = BusSetup {
            servos,
            reply_margin_s: 0.02,
        };
        let forms = start_up(&mut client, &setup).await;
        drop(server);
        (forms, bus)
    }

    fn bus_with(id: u8, bits: u8) -> MockBus {
        let mut bus = MockBus::new(&[11, 12, 13, 14, 15], 1_000_000);
        bus.servo_mut(id).unwrap().inject_hardware_error(bits);
        bus
    }

    /// An input-voltage alarm is what the daemon warns of and swings on with: start-up goes
    /// on (and turns the torque on), as the control loop will.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn start_up_goes_on_with_an_input_voltage_alarm() {
        let (forms, bus) = start_up_on(bus_with(12, INPUT_VOLTAGE), "voltage").await;
        assert_eq!(forms.unwrap(), ReadForms::FAST_BLOCK);
        let bus = bus.lock().unwrap();
        assert!(bus.servo(12).unwrap().torque_enabled());
        assert_eq!(bus.servo(12).unwrap().hardware_error(), INPUT_VOLTAGE);
    }

    /// A bit the servo turns its torque off for, or the encoder, is refused with what it is and
    /// how to fix it, and no servo's torque goes on; also on the gripper.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn start_up_refuses_a_fault_by_the_daemons_rule_and_says_how_to_fix_it() {
        for (id, bits, names) in [
            (12, OVERLOAD, "overload"),
            (13, ENCODER, "encoder"),
            (15, OVERLOAD | INPUT_VOLTAGE, "input voltage"),
        ] {
            let (forms, bus) = start_up_on(bus_with(id, bits), "fault").await;
            let e = format!("{:#}", forms.unwrap_err());
            assert!(
                e.contains(&format!("servo {id} reports a hardware error"))
                    && e.contains(names)
                    && e.contains(&format!("aadc servo reboot {id}")),
                "{e}"
            );
            let bus = bus.lock().unwrap();
            for s in [11, 12, 13, 14, 15] {
                assert!(!bus.servo(s).unwrap().torque_enabled(), "servo {s}: {e}");
            }
        }
    }

    /// Servos that refuse a read across the undefined 66-67 get their health read apart, with
    /// each joint's Shutdown as start-up read it; one strict servo is enough.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn start_up_reads_the_health_apart_from_servos_that_refuse_the_block() {
        let mut bus = MockBus::new(&[11, 12, 13, 14, 15], 1_000_000);
        bus.servo_mut(13).unwrap().faults.strict_reads = true;
        bus.servo_mut(13)
            .unwrap()
            .write(xm430::SHUTDOWN.address, &[0x35], 0.0)
            .unwrap();
        let (forms, _) = start_up_on(bus, "strict").await;
        let shutdown = vec![(11, 0x34), (12, 0x34), (13, 0x35), (14, 0x34)];
        assert_eq!(
            forms.unwrap(),
            ReadForms {
                positions: ReadMode::Fast,
                health: HealthForm::Apart { shutdown }
            }
        );
    }

    /// `aadc servo setup` puts the gripper in current-based position mode; the daemon's
    /// start-up follows the same plan, so it leaves that mode (and the gripper's EEPROM) as it
    /// is, and sets a fresh servo the same way.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn start_up_keeps_the_gripper_in_the_mode_servo_setup_gave_it() {
        let mut bus = MockBus::new(&[11, 12, 13, 14, 15], 1_000_000);
        let gripper = bus.servo_mut(15).unwrap();
        gripper
            .write(xm430::OPERATING_MODE.address, &[5], 0.0)
            .unwrap();
        gripper
            .write(xm430::RETURN_DELAY_TIME.address, &[0], 0.0)
            .unwrap();
        let (forms, bus) = start_up_on(bus, "gripper").await;
        assert_eq!(forms.unwrap(), ReadForms::FAST_BLOCK);
        let bus = bus.lock().unwrap();
        for id in [11, 12, 13, 14] {
            assert_eq!(bus.servo(id).unwrap().get(&xm430::OPERATING_MODE), 3);
        }
        let gripper = bus.servo(15).unwrap();
        assert_eq!(
            gripper.get(&xm430::OPERATING_MODE),
            5,
            "the gripper's mode kept"
        );
        assert_eq!(gripper.get(&xm430::PROFILE_VELOCITY), 20);
        assert!(gripper.torque_enabled());
    }
}
