//! How the loop sleeps: one `poll(2)` on the MAVLink link and the stop bell, with the time to
//! the daemon's next deadline as its timeout, on a thread of its own. A timer of the async
//! runtime instead costs more than the sleep itself at 200 Hz: each time the loop's next
//! deadline comes earlier than the one the runtime sleeps towards (after most cycles: the
//! servo replies are due before the next tick), tokio wakes its own reactor through an
//! eventfd, a write and one more return from `epoll_wait` for nothing, 40-70 times a second.
//! What is not a socket wakes the loop through a [`Bell`]: the stop signal, and the reader
//! task of a stream link.

use std::io::{self, Read as _, Write as _};
use std::os::fd::{AsFd, BorrowedFd};
use std::os::unix::net::UnixStream;

use nix::errno::Errno;
use nix::poll::{PollFd, PollFlags, PollTimeout, poll};

/// Rings a [`Bell`] from another thread or task.
#[derive(Debug)]
pub struct Ringer(UnixStream);

/// What the loop polls for a ring.
#[derive(Debug)]
pub struct Bell(UnixStream);

/// A bell and its ringer (a non-blocking socket pair: a ring is a byte in it).
pub fn bell() -> io::Result<(Ringer, Bell)> {
    let (tx, rx) = UnixStream::pair()?;
    tx.set_nonblocking(true)?;
    rx.set_nonblocking(true)?;
    Ok((Ringer(tx), Bell(rx)))
}

impl Ringer {
    /// Rings; a bell still full of rings the loop has not cleared needs no more.
    pub fn ring(&self) {
        let _ = (&self.0).write(&[1]);
    }
}

impl Bell {
    /// Clears the rings so far: the loop clears the bell before it takes what the ringer
    /// announced, so that a ring after that wakes it again.
    pub fn clear(&self) {
        let mut rings = [0u8; 64];
        while matches!((&self.0).read(&mut rings), Ok(n) if n > 0) {}
    }
}

impl AsFd for Bell {
    fn as_fd(&self) -> BorrowedFd<'_> {
        self.0.as_fd()
    }
}

/// What ended a [`wait`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Woken {
    /// The link has something to read.
    pub link: bool,
    /// The stop bell rang.
    pub stop: bool,
}

/// Sleeps until `link` or `stop` is readable or `timeout_s` has passed (rounded up to the
/// millisecond, as tokio's timer does: a wake-up is never early). A signal that interrupts
/// the sleep ends it like the timeout.
pub fn wait(link: BorrowedFd<'_>, stop: BorrowedFd<'_>, timeout_s: f64) -> io::Result<Woken> {
    let ms = (timeout_s.max(0.0) * 1e3).ceil().min(f64::from(i32::MAX)) as i32;
    let timeout = PollTimeout::try_from(ms).unwrap_or(PollTimeout::MAX);
    let mut fds = [
        PollFd::new(link, PollFlags::POLLIN),
        PollFd::new(stop, PollFlags::POLLIN),
    ];
    match poll(&mut fds, timeout) {
        Ok(_) => {}
        Err(Errno::EINTR) => {
            return Ok(Woken {
                link: false,
                stop: false,
            });
        }
        Err(e) => return Err(e.into()),
    }
    let ready = |fd: &PollFd| fd.revents().is_some_and(|r| !r.is_empty());
    Ok(Woken {
        link: ready(&fds[0]),
        stop: ready(&fds[1]),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{Duration, Instant};

    /// The timeout ends the wait (never early); a ring from another thread ends it at once
    /// and says so; a cleared bell sleeps again.
    #[test]
    fn a_ring_or_the_timeout_ends_the_wait() {
        let (_quiet, link) = bell().unwrap();
        let (ringer, bell) = bell().unwrap();
        let start = Instant::now();
        let woken = wait(link.as_fd(), bell.as_fd(), 0.0201).unwrap();
        assert!(start.elapsed() >= Duration::from_millis(20));
        assert_eq!(
            woken,
            Woken {
                link: false,
                stop: false
            }
        );
        let ring = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(20));
            ringer.ring();
            ringer.ring();
            ringer
        });
        let start = Instant::now();
        let woken = wait(link.as_fd(), bell.as_fd(), 10.0).unwrap();
        assert!(start.elapsed() < Duration::from_secs(5));
        assert_eq!(
            woken,
            Woken {
                link: false,
                stop: true
            }
        );
        let _ringer = ring.join().unwrap();
        bell.clear();
        let woken = wait(link.as_fd(), bell.as_fd(), 0.01).unwrap();
        assert_eq!(
            woken,
            Woken {
                link: false,
                stop: false
            }
        );
    }
}
