//! The thin I/O side of the servo check: the adapter's latency timer from sysfs, then a ping
//! and three register reads per configured servo (one register a read: a servo may refuse a
//! read across the control table's undefined addresses), and for the silent ones a ping at
//! the other standard bauds.

use std::path::Path;

use dynamixel::client::{Client, ClientError};
use dynamixel::transaction::ServoError;
use dynamixel::xm430;
use tokio::io::{AsyncRead, AsyncWrite};

use super::observations::{AdapterLatency, BusObservation, ServoFound, ServoState};
use crate::shell::servo::open;

/// The bauds a servo may have been left at (factory default 57600 first).
const OTHER_BAUDS: [u32; 6] = [57_600, 1_000_000, 115_200, 2_000_000, 3_000_000, 4_000_000];
/// Pings at the configured baud before a servo counts as silent (one lost reply is not a fault).
const PING_TRIES: usize = 3;
/// Wait beyond the wire time for each reply: the doctor is not in a hurry, and a busy computer
/// must not make a present servo look absent.
const REPLY_MARGIN_S: f64 = 0.05;

pub async fn gather(path: &str, baud: u32, ids: &[u8]) -> BusObservation {
    let adapter = adapter_latency(Path::new(path), Path::new("/sys/bus/usb-serial/devices"));
    let mut client = match open(path, baud) {
        Ok(c) => c,
        Err(e) => {
            return BusObservation::CouldNotOpen {
                path: path.into(),
                error: format!("{e:#}"),
            };
        }
    };
    client.timing_mut().margin_s = REPLY_MARGIN_S;
    let mut servos = Vec::with_capacity(ids.len());
    for &id in ids {
        servos.push((id, probe(&mut client, id).await));
    }
    drop(client);
    // A pseudo-terminal (the mock bus) has no baud rate: every baud "works" there.
    let has_baud = !std::fs::canonicalize(path).is_ok_and(|p| p.starts_with("/dev/pts"));
    for (id, found) in servos
        .iter_mut()
        .filter(|(_, f)| has_baud && *f == ServoFound::Silent)
    {
        for other in OTHER_BAUDS.into_iter().filter(|&b| b != baud) {
            let Ok(mut c) = open(path, other) else { break };
            c.timing_mut().margin_s = REPLY_MARGIN_S;
            if c.ping(*id).await.is_ok() {
                *found = ServoFound::AtOtherBaud(other);
                break;
            }
        }
    }
    BusObservation::Probed {
        path: path.into(),
        adapter,
        servos,
    }
}

async fn probe<T: AsyncRead + AsyncWrite + Unpin>(client: &mut Client<T>, id: u8) -> ServoFound {
    let mut ping = Err(ServoFound::Silent);
    for _ in 0..PING_TRIES {
        ping = match client.ping(id).await {
            Ok(info) => Ok(info),
            Err(ClientError::Servo {
                error: ServoError::Timeout,
                ..
            }) => Err(ServoFound::Silent),
            Err(e) => Err(ServoFound::ReadFailed(e.to_string())),
        };
        if ping.is_ok() {
            break;
        }
    }
    let info = match ping {
        Ok(info) => info,
        Err(found) => return found,
    };
    let mut read = async |reg| client.read_register(id, reg).await;
    let registers = async {
        let return_delay = read(&xm430::RETURN_DELAY_TIME).await?;
        let shutdown = read(&xm430::SHUTDOWN).await?;
        let hardware_error = read(&xm430::HARDWARE_ERROR_STATUS).await?;
        Ok::<_, ClientError>((return_delay, shutdown, hardware_error))
    };
    let byte = |v: i64| u8::try_from(v).unwrap_or(u8::MAX);
    match registers.await {
        Ok((return_delay, shutdown, hardware_error)) => ServoFound::Answered(ServoState {
            model_number: info.model,
            firmware: info.firmware,
            return_delay_raw: byte(return_delay),
            shutdown: byte(shutdown),
            hardware_error: byte(hardware_error),
        }),
        Err(e) => ServoFound::ReadFailed(e.to_string()),
    }
}

/// The FTDI latency timer of the adapter behind `device` (a /dev path or a symlink to one),
/// from `sysfs_usb_serial`/ttyUSBn/latency_timer; not an FTDI device if there is none.
pub fn adapter_latency(device: &Path, sysfs_usb_serial: &Path) -> AdapterLatency {
    let real = std::fs::canonicalize(device).unwrap_or_else(|_| device.to_path_buf());
    let Some(name) = real.file_name() else {
        return AdapterLatency::NotFtdi;
    };
    let file = sysfs_usb_serial.join(name).join("latency_timer");
    match std::fs::read_to_string(file)
        .ok()
        .and_then(|t| t.trim().parse().ok())
    {
        Some(latency_timer_ms) => AdapterLatency::Ftdi { latency_timer_ms },
        None => AdapterLatency::NotFtdi,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latency_timer_is_read_through_the_device_symlink() {
        let dir = std::env::temp_dir().join(format!("aadc-doctor-sysfs-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let sysfs = dir.join("usb-serial");
        std::fs::create_dir_all(sysfs.join("ttyUSB3")).unwrap();
        std::fs::write(sysfs.join("ttyUSB3/latency_timer"), "16\n").unwrap();
        let dev = dir.join("ttyUSB3");
        std::fs::write(&dev, "").unwrap();
        let link = dir.join("u2d2");
        std::os::unix::fs::symlink(&dev, &link).unwrap();
        assert_eq!(
            adapter_latency(&link, &sysfs),
            AdapterLatency::Ftdi {
                latency_timer_ms: 16
            }
        );
        assert_eq!(
            adapter_latency(&dir.join("pts-7"), &sysfs),
            AdapterLatency::NotFtdi
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
