//! Opening the bus's serial port, and the FTDI latency-timer check: an FTDI adapter (the
//! U2D2) holds received bytes up to its latency timer, 16 ms by default, which makes every
//! reply that late. 1 ms is what ROBOTIS recommends.

use std::io;
use std::path::{Path, PathBuf};

/// Opens `path` at `baud`, raw 8N1, for a [`crate::client::Client`]. Works on ptys too.
pub fn open(path: &Path, baud: u32) -> io::Result<tokio_serial::SerialStream> {
    let builder = tokio_serial::new(path.to_string_lossy(), baud);
    tokio_serial::SerialStream::open(&builder).map_err(|e| {
        io::Error::other(format!(
            "cannot open {} at {baud} baud: {e}",
            path.display()
        ))
    })
}

/// Where Linux shows the latency timer of USB serial adapter `tty` (e.g. `ttyUSB0`).
pub fn latency_timer_path(tty: &str) -> PathBuf {
    Path::new("/sys/bus/usb-serial/devices")
        .join(tty)
        .join("latency_timer")
}

/// The warning for a latency timer file's contents, if the setting is above 1 ms.
pub fn latency_warning(tty: &str, contents: &str) -> Option<String> {
    let ms: u32 = contents.trim().parse().ok()?;
    (ms > 1).then(|| {
        format!(
            "the USB latency timer of {tty} is {ms} ms, so every servo reply arrives up to {ms} ms late; \
             set it to 1 ms: `echo 1 | sudo tee {}` (or a udev rule with ATTR{{device/latency_timer}}=\"1\")",
            latency_timer_path(tty).display()
        )
    })
}

/// Checks the port at `path` (following symlinks such as /dev/serial/by-id/…): a warning
/// if it is a USB serial adapter whose latency timer is above 1 ms.
pub fn check_latency_timer(path: &Path) -> Option<String> {
    let real = std::fs::canonicalize(path).ok()?;
    let tty = real.file_name()?.to_str()?;
    let contents = std::fs::read_to_string(latency_timer_path(tty)).ok()?;
    latency_warning(tty, &contents)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warns_above_one_millisecond_only() {
        let w = latency_warning("ttyUSB0", "16\n").unwrap();
        assert!(
            w.contains("16 ms") && w.contains("/sys/bus/usb-serial/devices/ttyUSB0/latency_timer"),
            "{w}"
        );
        assert_eq!(latency_warning("ttyUSB0", "1\n"), None);
        assert_eq!(latency_warning("ttyUSB0", "garbage"), None);
    }

    #[test]
    fn a_pty_is_not_a_usb_adapter() {
        assert_eq!(check_latency_timer(Path::new("/dev/null")), None);
    }
}
