//! The servo port as the control loop sees it: open, or gone and being reopened. A USB
//! adapter that is pulled leaves a dead descriptor (EIO on every read and write); when the
//! udev link reappears the port must be opened anew and the servos set up again (they may
//! have lost power, and with it torque and profile). Reopening runs the same start-up checks
//! as `aadc run`'s start, in a task so the loop keeps its MAVLink and timers going, with a
//! bounded back-off between attempts. The core sees only silence while the port is gone, and
//! clears its fault by its own rule once the servos answer cleanly again.

use anyhow::Context as _;
use dynamixel::port::PolledPort;
use dynamixel::transaction::Timing;
use tokio::task::JoinHandle;

use super::servo::{self, BusSetup};
use crate::daemon::servo_pipeline::ReadForms;

/// First wait before reopening, and the longest.
const FIRST_RETRY_S: f64 = 0.1;
const MAX_RETRY_S: f64 = 2.0;

/// An opened and set-up bus.
pub struct OpenBus {
    pub port: PolledPort,
    pub timing: Timing,
    pub reads: ReadForms,
}

/// Opens the bus at `path`, runs the start-up checks and set-up ([`servo::start_up`]), then
/// reopens it for polling (the control loop reads it without a reactor).
pub async fn open_bus(path: &str, baud: u32, setup: &BusSetup) -> anyhow::Result<OpenBus> {
    let mut client = servo::open(path, baud)?;
    let reads = servo::start_up(&mut client, setup)
        .await
        .with_context(|| format!("servo bus {path}"))?;
    let timing = *client.timing();
    drop(client);
    let port = dynamixel::port::open_polled(path.as_ref(), baud)
        .with_context(|| format!("servo bus {path}"))?;
    Ok(OpenBus {
        port,
        timing,
        reads,
    })
}

/// Bounded exponential back-off: `FIRST_RETRY_S`, doubling, at most `MAX_RETRY_S`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Backoff {
    delay_s: f64,
    next_s: f64,
}

impl Backoff {
    /// The first attempt is due `FIRST_RETRY_S` after `now_s`.
    pub fn new(now_s: f64) -> Self {
        Self {
            delay_s: FIRST_RETRY_S,
            next_s: now_s + FIRST_RETRY_S,
        }
    }

    pub fn due(&self, now_s: f64) -> bool {
        now_s >= self.next_s
    }

    /// An attempt failed at `now_s`: the next waits twice as long (up to the bound).
    pub fn failed(&mut self, now_s: f64) {
        self.delay_s = (self.delay_s * 2.0).min(MAX_RETRY_S);
        self.next_s = now_s + self.delay_s;
    }
}

/// The port's state.
pub enum BusPort {
    Open(PolledPort),
    Lost {
        backoff: Backoff,
        /// The attempt in flight, if any.
        attempt: Option<JoinHandle<anyhow::Result<OpenBus>>>,
        /// Attempts that failed in this outage (the first failure is logged as a warning).
        failures: u32,
    },
}

impl BusPort {
    /// The port failed with `error` at `now_s`: drop it and start reopening.
    pub fn lose(&mut self, now_s: f64, path: &str, error: &std::io::Error) {
        if matches!(self, BusPort::Open(_)) {
            tracing::error!("servo bus {path}: {error}; reopening it");
        }
        *self = BusPort::Lost {
            backoff: Backoff::new(now_s),
            attempt: None,
            failures: 0,
        };
    }

    pub fn port(&mut self) -> Option<&mut PolledPort> {
        match self {
            BusPort::Open(port) => Some(port),
            BusPort::Lost { .. } => None,
        }
    }

    /// While lost: starts an attempt when one is due (a task on the async runtime, so the
    /// loop goes on meanwhile), and returns the bus when an attempt succeeded (the port is
    /// then open again). Called from the loop's thread, outside the runtime.
    pub fn poll_reopen(
        &mut self,
        now_s: f64,
        path: &str,
        baud: u32,
        setup: &BusSetup,
    ) -> Option<(Timing, ReadForms)> {
        let BusPort::Lost {
            backoff,
            attempt,
            failures,
        } = self
        else {
            return None;
        };
        match attempt {
            None if backoff.due(now_s) => {
                let (path, setup) = (path.to_string(), setup.clone());
                *attempt = Some(tokio::spawn(
                    async move { open_bus(&path, baud, &setup).await },
                ));
                None
            }
            Some(task) if task.is_finished() => {
                // Finished: the wait returns at once.
                let outcome = tokio::runtime::Handle::current()
                    .block_on(task)
                    .unwrap_or_else(|e| Err(anyhow::anyhow!(e)));
                *attempt = None;
                match outcome {
                    Ok(bus) => {
                        *self = BusPort::Open(bus.port);
                        Some((bus.timing, bus.reads))
                    }
                    Err(e) => {
                        if *failures == 0 {
                            tracing::warn!("{e:#}; retrying (at most every {MAX_RETRY_S} s)");
                        } else {
                            tracing::debug!("{e:#}");
                        }
                        *failures += 1;
                        backoff.failed(now_s);
                        None
                    }
                }
            }
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_up_to_its_bound() {
        let mut b = Backoff::new(10.0);
        assert!(!b.due(10.05) && b.due(10.1));
        let mut now = 10.1;
        let mut waits = Vec::new();
        for _ in 0..8 {
            b.failed(now);
            let next = b.next_s;
            waits.push(next - now);
            assert!(!b.due(next - 1e-6) && b.due(next));
            now = next;
        }
        let expected = [0.2, 0.4, 0.8, 1.6, 2.0, 2.0, 2.0, 2.0];
        for (w, e) in waits.iter().zip(expected) {
            assert!((w - e).abs() < 1e-9, "{waits:?}");
        }
    }
}
