//! Opening the bus's serial port, and the FTDI latency-timer check: an FTDI adapter (the
//! U2D2) holds received bytes up to its latency timer, 16 ms by default, which makes every
//! reply that late. 1 ms is what ROBOTIS recommends.

use std::io;
use std::path::{Path, PathBuf};
use std::pin::Pin;
use std::task::{Context, Poll};

use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};

/// The bus's serial port. A write on a tty goes straight to the kernel, so there is nothing
/// to flush; the serial stream's own flush is `tcdrain`, which would block the runtime's
/// thread until the adapter has sent every byte, twice a control cycle. Flushing here is a
/// no-op, and replies are awaited by their deadline, which counts the transmission.
#[derive(Debug)]
pub struct SerialPort(tokio_serial::SerialStream);

/// Opens `path` at `baud`, raw 8N1, for a [`crate::client::Client`]. Works on ptys too.
pub fn open(path: &Path, baud: u32) -> io::Result<SerialPort> {
    let builder = tokio_serial::new(path.to_string_lossy(), baud);
    tokio_serial::SerialStream::open(&builder)
        .map(SerialPort)
        .map_err(|e| open_error(path, baud, e))
}

fn open_error(path: &Path, baud: u32, e: tokio_serial::Error) -> io::Error {
    io::Error::other(format!(
        "cannot open {} at {baud} baud: {e}",
        path.display()
    ))
}

impl AsyncRead for SerialPort {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        Pin::new(&mut self.0).poll_read(cx, buf)
    }
}

impl AsyncWrite for SerialPort {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.0).poll_write(cx, buf)
    }

    fn poll_flush(self: Pin<&mut Self>, _cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Poll::Ready(Ok(()))
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.0).poll_shutdown(cx)
    }
}

/// The bus port of a control loop that reads it on its own wake-ups: the descriptor is
/// non-blocking and no reactor watches it, so a reply does not wake the process by itself.
/// (A reply is a wake-up, a scheduler round trip, that a loop already awake each cycle
/// need not pay.)
#[derive(Debug)]
pub struct PolledPort(std::fs::File);

/// Opens `path` at `baud`, raw 8N1, for polling.
pub fn open_polled(path: &Path, baud: u32) -> io::Result<PolledPort> {
    use nix::fcntl::{FcntlArg, OFlag, fcntl};
    use std::os::fd::{FromRawFd, IntoRawFd};
    let port = tokio_serial::new(path.to_string_lossy(), baud)
        .open_native()
        .map_err(|e| open_error(path, baud, e))?;
    // SAFETY: `into_raw_fd` hands over the open descriptor, which the File then owns alone.
    let file = unsafe { std::fs::File::from_raw_fd(port.into_raw_fd()) };
    let flags =
        OFlag::from_bits_truncate(fcntl(&file, FcntlArg::F_GETFL).map_err(io::Error::from)?);
    fcntl(&file, FcntlArg::F_SETFL(flags | OFlag::O_NONBLOCK)).map_err(io::Error::from)?;
    Ok(PolledPort(file))
}

impl PolledPort {
    /// Writes all of `bytes` without waiting; a full output buffer (the adapter is gone or
    /// stuck) is an error, not a wait.
    pub fn write_now(&mut self, mut bytes: &[u8]) -> io::Result<()> {
        use std::io::Write;
        while !bytes.is_empty() {
            match self.0.write(bytes) {
                Ok(0) => return Err(io::ErrorKind::WriteZero.into()),
                Ok(n) => bytes = &bytes[n..],
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                    return Err(io::Error::other("the port's output buffer is full"));
                }
                Err(e) => return Err(e),
            }
        }
        Ok(())
    }

    /// Whatever has arrived, without waiting: 0 bytes when nothing has.
    pub fn read_now(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        use std::io::Read;
        loop {
            match self.0.read(buf) {
                Ok(n) => return Ok(n),
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => return Ok(0),
                Err(e) => return Err(e),
            }
        }
    }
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
