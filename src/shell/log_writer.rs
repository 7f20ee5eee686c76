//! The flight log and the tlog, written on a thread of their own. A `write()` into the page
//! cache can block for a second and more when the machine writes a lot (the kernel throttles
//! a writer while dirty pages pile up), and the control loop must never wait on it: the loop
//! hands each record to a bounded queue without blocking and the writer thread, which takes
//! what is queued every [`WRITER_PERIOD`] (it is never woken per record), puts it in its
//! file. The file rules stay those of [`crate::logfile::RecordFile`] (whole records only, one
//! outage report per disk outage, resume); the writer sends each outage report back for the
//! loop to tell the operator. A record that finds the queue full is dropped and counted,
//! and the loop says so once per stall; closing the writer writes everything queued, then
//! syncs and closes the files.

use std::sync::mpsc::{self, Receiver, SyncSender, TryRecvError, TrySendError};
use std::thread::JoinHandle;
use std::time::Duration;

use crate::core::CycleRecord;
use crate::flightlog::FlightLog;
use crate::logfile::{AppendFile, Outage, RecordFile};

/// Records the queue holds: several seconds of the flight log and every frame at 200 Hz.
pub const QUEUE_RECORDS: usize = 8192;

/// How often the writer thread takes what is queued, and the longest a record waits in memory
/// before its write: about 90 records at 200 Hz with the tlog on, a hundredth of the queue.
/// Each pass is a wake-up of the thread; longer than the page cache's own delay it is not.
const WRITER_PERIOD: Duration = Duration::from_millis(100);

/// Drops closer together than this belong to one stall, reported once.
const STALL_GAP_S: f64 = 1.0;

/// Which file a record or a report is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogKind {
    FlightLog,
    Tlog,
}

impl LogKind {
    pub fn name(self) -> &'static str {
        match self {
            LogKind::FlightLog => "flight log",
            LogKind::Tlog => "tlog",
        }
    }
}

/// One record for the writer.
#[derive(Debug)]
pub enum Record {
    /// A control cycle's flight log line.
    Cycle { now_s: f64, record: CycleRecord },
    /// A MAVLink frame for the tlog, stamped in Unix microseconds.
    Frame {
        now_s: f64,
        unix_us: u64,
        frame: FrameBytes,
    },
}

/// One MAVLink frame's bytes, held inline: a frame goes from the link to the writer thread
/// without a heap allocation (one per frame in both directions at 200 Hz).
#[derive(Clone, Copy)]
pub struct FrameBytes {
    bytes: [u8; mavlink::consts::MAX_FRAME_SIZE],
    len: u16,
}

impl FrameBytes {
    /// A copy of `frame`; `None` if it is longer than any MAVLink frame.
    pub fn new(frame: &[u8]) -> Option<FrameBytes> {
        let mut bytes = [0; mavlink::consts::MAX_FRAME_SIZE];
        bytes.get_mut(..frame.len())?.copy_from_slice(frame);
        Some(FrameBytes {
            bytes,
            len: frame.len() as u16,
        })
    }

    pub fn as_slice(&self) -> &[u8] {
        &self.bytes[..usize::from(self.len)]
    }
}

impl std::fmt::Debug for FrameBytes {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_tuple("FrameBytes").field(&self.as_slice()).finish()
    }
}

impl Record {
    fn kind(&self) -> LogKind {
        match self {
            Record::Cycle { .. } => LogKind::FlightLog,
            Record::Frame { .. } => LogKind::Tlog,
        }
    }
}

/// How a file ended: the outage its last write started (if any) and the records lost to
/// write failures in all.
pub type Closed = (Option<Outage>, u64);

/// The files behind the writer thread (a trait so that tests can stall the disk).
pub trait LogFiles: Send + 'static {
    /// Writes one record; says when an outage starts or ends.
    fn write(&mut self, record: Record) -> Option<(LogKind, Outage)>;
    /// Writes what is buffered, syncs, closes: each file that was open, and how it ended.
    fn close(self) -> Vec<(LogKind, Closed)>;
}

/// The daemon's files: the flight log and, if asked for, the tlog.
pub struct Files {
    pub flight_log: FlightLog,
    pub tlog: Option<RecordFile<AppendFile>>,
}

impl LogFiles for Files {
    fn write(&mut self, record: Record) -> Option<(LogKind, Outage)> {
        let kind = record.kind();
        let outage = match record {
            Record::Cycle { now_s, record } => self.flight_log.append(&record, now_s),
            Record::Frame {
                now_s,
                unix_us,
                frame,
            } => self.tlog.as_mut()?.append(now_s, |buffer| {
                crate::tlog::encode_record(buffer, unix_us, frame.as_slice())
            }),
        };
        outage.map(|o| (kind, o))
    }

    fn close(self) -> Vec<(LogKind, Closed)> {
        let mut closed = vec![(LogKind::FlightLog, self.flight_log.close())];
        if let Some(tlog) = self.tlog {
            closed.push((LogKind::Tlog, tlog.close()));
        }
        closed
    }
}

/// Records that found the queue full, per file.
#[derive(Debug, Clone, Copy, Default)]
struct Dropped {
    count: u64,
    last_s: Option<f64>,
}

/// What closing the writer found: outage reports not yet polled, and how each file ended.
pub struct Shutdown {
    pub reports: Vec<(LogKind, Outage)>,
    pub closed: Vec<(LogKind, Closed)>,
}

/// The loop's end of the writer thread.
pub struct LogWriter {
    queue: SyncSender<Record>,
    reports: Receiver<(LogKind, Outage)>,
    thread: JoinHandle<Vec<(LogKind, Closed)>>,
    dropped: [Dropped; 2],
}

impl LogWriter {
    /// Starts the writer thread on `files` with a queue of `capacity` records.
    pub fn spawn(files: impl LogFiles, capacity: usize) -> std::io::Result<Self> {
        let (queue, records) = mpsc::sync_channel(capacity);
        let (report, reports) = mpsc::channel();
        let thread = std::thread::Builder::new()
            .name("aadc-log".into())
            .spawn(move || {
                let mut files = files;
                loop {
                    // The queue is looked at every WRITER_PERIOD rather than waited on: a
                    // thread blocked on it would be woken (a futex call in the loop and a
                    // context switch) for every record, several a cycle.
                    loop {
                        match records.try_recv() {
                            Ok(record) => {
                                if let Some(r) = files.write(record) {
                                    // The loop is gone only at shutdown, when nobody hears it.
                                    let _ = report.send(r);
                                }
                            }
                            Err(TryRecvError::Empty) => break,
                            Err(TryRecvError::Disconnected) => return files.close(),
                        }
                    }
                    std::thread::sleep(WRITER_PERIOD);
                }
            })?;
        Ok(Self {
            queue,
            reports,
            thread,
            dropped: [Dropped::default(); 2],
        })
    }

    /// Queues `record` without waiting. When the queue is full the record is dropped and
    /// counted; returns true for the first drop of a stall (the caller tells the operator).
    pub fn push(&mut self, record: Record) -> bool {
        let (kind, now_s) = match &record {
            Record::Cycle { now_s, .. } | Record::Frame { now_s, .. } => (record.kind(), *now_s),
        };
        match self.queue.try_send(record) {
            Ok(()) => false,
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                let d = &mut self.dropped[kind as usize];
                d.count += 1;
                let new_stall = d.last_s.is_none_or(|t| now_s - t > STALL_GAP_S);
                d.last_s = Some(now_s);
                new_stall
            }
        }
    }

    /// The next outage report from the writer thread.
    pub fn poll_report(&mut self) -> Option<(LogKind, Outage)> {
        self.reports.try_recv().ok()
    }

    /// Records of `kind` dropped on a full queue so far.
    pub fn dropped(&self, kind: LogKind) -> u64 {
        self.dropped[kind as usize].count
    }

    /// Writes everything queued, closes the files and returns how each ended (with the
    /// outage reports not yet polled, first).
    pub fn close(self) -> Shutdown {
        let LogWriter {
            queue,
            reports,
            thread,
            ..
        } = self;
        drop(queue);
        let closed = thread.join().unwrap_or_else(|_| {
            tracing::error!("the log writer thread panicked");
            Vec::new()
        });
        Shutdown {
            reports: reports.try_iter().collect(),
            closed,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::{Arc, Mutex};

    /// Files whose disk stalls while the test holds `stall`; records what was written.
    struct StalledDisk {
        stall: Arc<Mutex<()>>,
        written: Arc<Mutex<Vec<f64>>>,
    }

    impl LogFiles for StalledDisk {
        fn write(&mut self, record: Record) -> Option<(LogKind, Outage)> {
            let _wait = self.stall.lock().unwrap();
            let now_s = match record {
                Record::Cycle { now_s, .. } | Record::Frame { now_s, .. } => now_s,
            };
            self.written.lock().unwrap().push(now_s);
            (now_s == 2.0).then(|| {
                let e = std::io::Error::other("disk full");
                (LogKind::FlightLog, Outage::Started(e))
            })
        }
        fn close(self) -> Vec<(LogKind, Closed)> {
            vec![(LogKind::FlightLog, (None, 0))]
        }
    }

    fn cycle(now_s: f64) -> Record {
        Record::Cycle {
            now_s,
            record: CycleRecord {
                t_s: now_s,
                state: crate::core::SupervisorState::Idle,
                attitude: [1.0, 0.0, 0.0, 0.0],
                rates: Default::default(),
                tau_lum: Default::default(),
                tau_target: Default::default(),
                q_cmd: None,
                q_meas: None,
                solve_us: 0.0,
                solver_status: None,
                authority: [1.0; 2],
                tau_prop: nalgebra::Vector3::new(0.05, -0.02, 0.01),
                thrust_n: 26.0,
            },
        }
    }

    /// A stalled disk never blocks the pushes: what does not fit is counted (one report per
    /// stall), and closing writes everything that was queued, in order.
    #[test]
    fn a_stalled_disk_drops_and_counts_but_never_blocks_and_close_writes_the_queue() {
        let stall = Arc::new(Mutex::new(()));
        let written = Arc::new(Mutex::new(Vec::new()));
        let files = StalledDisk {
            stall: stall.clone(),
            written: written.clone(),
        };
        let held = stall.lock().unwrap();
        let mut writer = LogWriter::spawn(files, 4).unwrap();
        let started = std::time::Instant::now();
        // One record may be taken by the thread (and wait on the disk), four queue.
        let stalls: Vec<bool> = (0..20)
            .map(|k| writer.push(cycle(f64::from(k) * 0.1)))
            .collect();
        assert!(started.elapsed().as_secs_f64() < 0.5, "a push waited");
        let dropped = writer.dropped(LogKind::FlightLog);
        assert!((15..=16).contains(&dropped), "{dropped} dropped");
        assert_eq!(stalls.iter().filter(|s| **s).count(), 1, "{stalls:?}");
        assert_eq!(writer.dropped(LogKind::Tlog), 0);
        // A drop over a second after the last is a new stall.
        assert!(writer.push(cycle(3.5)));
        drop(held);
        // The disk is back: the outage report comes through.
        let (_, report) = loop {
            writer.push(cycle(2.0));
            if let Some(r) = writer.poll_report() {
                break r;
            }
            std::thread::sleep(std::time::Duration::from_millis(5));
        };
        assert!(matches!(report, Outage::Started(_)));
        // The last record goes in once the writer has made room.
        loop {
            let before = writer.dropped(LogKind::FlightLog);
            writer.push(cycle(9.0));
            if writer.dropped(LogKind::FlightLog) == before {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        let closed = writer.close().closed;
        assert_eq!(closed.len(), 1);
        let written = written.lock().unwrap();
        assert_eq!(
            written.last(),
            Some(&9.0),
            "close wrote the queue: {written:?}"
        );
        // What fitted in the queue (and perhaps one the thread had taken), in order.
        let first: Vec<f64> = (0..4).map(|k| f64::from(k) * 0.1).collect();
        assert_eq!(&written[..4], &first[..], "in order");
    }
}
