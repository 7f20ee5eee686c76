//! The mock bus served on a pseudo-terminal, so that any serial client (the ROBOTIS SDK,
//! `dynamixel2`, the daemon) talks to it as to a U2D2. A pty has no baud timing, so the
//! replies are held back until the bus clock reaches the time the [`MockBus`] computed.

use super::MockBus;
use crate::record::{Direction, LATE_NOTE_S, Recorder};
use std::collections::VecDeque;
use std::fs::File;
use std::io::{self, Read, Write};
use std::os::fd::OwnedFd;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use tokio::io::unix::AsyncFd;
use tokio::task::JoinHandle;

/// Where the bus's time comes from: the wall clock, or a simulation's clock.
pub trait BusClock: Send + Sync + 'static {
    /// Bus time now (s).
    fn now_s(&self) -> f64;
    /// Real seconds until bus time `t_s`.
    fn real_delay_s(&self, t_s: f64) -> f64 {
        (t_s - self.now_s()).max(0.0)
    }
}

/// Real time since creation.
#[derive(Debug, Clone, Copy)]
pub struct WallClock(Instant);

impl WallClock {
    pub fn new() -> WallClock {
        WallClock(Instant::now())
    }
}

impl Default for WallClock {
    fn default() -> Self {
        WallClock::new()
    }
}

impl BusClock for WallClock {
    fn now_s(&self) -> f64 {
        self.0.elapsed().as_secs_f64()
    }
}

/// Real time since creation times a speed factor (a SITL running faster than real time).
#[derive(Debug, Clone, Copy)]
pub struct ScaledClock {
    start: Instant,
    offset_s: f64,
    speed: f64,
}

impl ScaledClock {
    /// Bus time `offset_s` now, running `speed` times as fast as the wall clock.
    pub fn new(offset_s: f64, speed: f64) -> ScaledClock {
        ScaledClock {
            start: Instant::now(),
            offset_s,
            speed: speed.max(1e-6),
        }
    }
}

impl BusClock for ScaledClock {
    fn now_s(&self) -> f64 {
        self.offset_s + self.start.elapsed().as_secs_f64() * self.speed
    }
    fn real_delay_s(&self, t_s: f64) -> f64 {
        ((t_s - self.now_s()) / self.speed).max(0.0)
    }
}

/// A running pty server. Dropping it stops serving and removes the link.
#[derive(Debug)]
pub struct PtyServer {
    link: PathBuf,
    device: PathBuf,
    task: JoinHandle<io::Result<()>>,
}

impl PtyServer {
    /// The link clients open.
    pub fn link(&self) -> &Path {
        &self.link
    }

    /// The pty device the link points to (/dev/pts/N).
    pub fn device(&self) -> &Path {
        &self.device
    }

    /// Waits for the server to fail (it never ends otherwise).
    pub async fn join(&mut self) -> io::Result<()> {
        (&mut self.task).await.map_err(io::Error::other)?
    }
}

impl Drop for PtyServer {
    fn drop(&mut self) {
        self.task.abort();
        let _ = std::fs::remove_file(&self.link);
    }
}

/// Serves `bus` on a new pty linked at `link` (an existing file there is replaced).
/// Must be called inside a tokio runtime.
pub fn serve_pty(
    link: &Path,
    bus: Arc<Mutex<MockBus>>,
    clock: Arc<dyn BusClock>,
) -> io::Result<PtyServer> {
    serve_pty_recorded(link, bus, clock, None)
}

/// As [`serve_pty`], recording both directions of the session.
pub fn serve_pty_recorded(
    link: &Path,
    bus: Arc<Mutex<MockBus>>,
    clock: Arc<dyn BusClock>,
    recorder: Option<Arc<Mutex<Recorder>>>,
) -> io::Result<PtyServer> {
    let pty = nix::pty::openpty(None, None).map_err(io::Error::from)?;
    make_raw(&pty.slave)?;
    let device = nix::unistd::ttyname(&pty.slave).map_err(io::Error::from)?;
    set_nonblocking(&pty.master)?;
    match std::fs::symlink_metadata(link) {
        Ok(_) => std::fs::remove_file(link)?,
        Err(e) if e.kind() == io::ErrorKind::NotFound => {}
        Err(e) => return Err(e),
    }
    std::os::unix::fs::symlink(&device, link)?;
    // SAFETY: the File owns the master's descriptor; it stays open and the same until the
    // AsyncFd (which owns the File) is dropped.
    let master = unsafe { AsyncFd::register(File::from(pty.master)) }?;
    // The server keeps the slave open too, so the master never sees EIO between clients.
    let slave = pty.slave;
    let task = tokio::spawn(async move {
        let _slave = slave;
        serve(master, bus, clock, recorder).await
    });
    Ok(PtyServer {
        link: link.to_path_buf(),
        device,
        task,
    })
}

fn make_raw(fd: &OwnedFd) -> io::Result<()> {
    use nix::sys::termios::{SetArg, cfmakeraw, tcgetattr, tcsetattr};
    let mut t = tcgetattr(fd).map_err(io::Error::from)?;
    cfmakeraw(&mut t);
    tcsetattr(fd, SetArg::TCSANOW, &t).map_err(io::Error::from)
}

fn set_nonblocking(fd: &OwnedFd) -> io::Result<()> {
    use nix::fcntl::{FcntlArg, OFlag, fcntl};
    let flags = OFlag::from_bits_truncate(fcntl(fd, FcntlArg::F_GETFL).map_err(io::Error::from)?);
    fcntl(fd, FcntlArg::F_SETFL(flags | OFlag::O_NONBLOCK)).map_err(io::Error::from)?;
    Ok(())
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

async fn serve(
    master: AsyncFd<File>,
    bus: Arc<Mutex<MockBus>>,
    clock: Arc<dyn BusClock>,
    recorder: Option<Arc<Mutex<Recorder>>>,
) -> io::Result<()> {
    let mut due: VecDeque<(f64, Vec<u8>)> = VecDeque::new();
    let mut buf = [0u8; 4096];
    let record = |dir: Direction, t: f64, bytes: &[u8]| {
        if let Some(r) = &recorder {
            let _ = lock(r).record(t, dir, bytes);
        }
    };
    loop {
        let wait = due
            .front()
            .map(|(t, _)| Duration::from_secs_f64(clock.real_delay_s(*t)));
        tokio::select! {
            readable = master.readable() => {
                let mut guard = readable?;
                match guard.try_io(|f| f.get_ref().read(&mut buf)) {
                    Ok(Ok(0)) => tokio::time::sleep(Duration::from_millis(1)).await,
                    Ok(Ok(n)) => {
                        let now = clock.now_s();
                        record(Direction::ToServos, now, &buf[..n]);
                        let replies = lock(&bus).receive(&buf[..n], now);
                        for reply in replies {
                            let at = due.iter().position(|(t, _)| *t > reply.0).unwrap_or(due.len());
                            due.insert(at, reply);
                        }
                    }
                    // EIO while no client holds the slave on some systems: wait for one.
                    Ok(Err(e)) if e.raw_os_error() == Some(nix::libc::EIO) => tokio::time::sleep(Duration::from_millis(5)).await,
                    Ok(Err(e)) => return Err(e),
                    Err(_would_block) => {}
                }
            }
            _ = tokio::time::sleep(wait.unwrap_or(Duration::ZERO)), if wait.is_some() => {
                let now = clock.now_s();
                while due.front().is_some_and(|(t, _)| *t <= now) {
                    let Some((t, bytes)) = due.pop_front() else { break };
                    record(Direction::ToHost, t, &bytes);
                    if now - t > LATE_NOTE_S
                        && let Some(r) = &recorder
                    {
                        let _ = lock(r).note("late", t, now - t);
                    }
                    write_all(&master, &bytes).await?;
                }
            }
        }
    }
}

async fn write_all(master: &AsyncFd<File>, mut bytes: &[u8]) -> io::Result<()> {
    while !bytes.is_empty() {
        let mut guard = master.writable().await?;
        match guard.try_io(|f| f.get_ref().write(bytes)) {
            Ok(Ok(n)) => bytes = &bytes[n..],
            Ok(Err(e)) => return Err(e),
            Err(_would_block) => {}
        }
    }
    Ok(())
}
