//! An append-only file of whole records (the flight log's CSV lines, the tlog's frames) that
//! a full disk cannot tear. Records are buffered whole and written together at least once a
//! flush interval; when a write fails (ENOSPC, EIO), whatever part of it reached the file is
//! cut off again, so the file ends at the last whole record, and the buffered records are
//! dropped and counted. The control loop keeps flying: the writer says once when the outage
//! starts and once when writes have succeeded for [`RESUME_CONFIRM_S`] (with how many records
//! were lost), and the caller tells the operator. A disk that is nearly full lets some writes
//! through (another file freed a little space) and refuses the next: waiting for a run of
//! good writes keeps that one outage, not a warning every second. A shutdown during an outage is no error. The sink is a trait so
//! tests can inject a disk that fills up.

use std::fs::{File, OpenOptions};
use std::io::{self, Write as _};
use std::path::Path;

/// How long writes must succeed before an outage counts as over.
pub const RESUME_CONFIRM_S: f64 = 5.0;

/// Where the bytes go.
pub trait Sink {
    /// Appends `bytes`; on error, any prefix of them may have been written.
    fn append(&mut self, bytes: &[u8]) -> io::Result<()>;
    /// Cuts the file back to `len` bytes (later appends go after them).
    fn truncate(&mut self, len: u64) -> io::Result<()>;
    /// Flushes to the disk.
    fn sync(&mut self) -> io::Result<()>;
}

/// A file opened for appending: after a truncation the next write lands at the new end.
pub struct AppendFile(File);

impl AppendFile {
    /// Creates (or empties) the file at `path`.
    pub fn create(path: &Path) -> io::Result<Self> {
        File::create(path)?;
        OpenOptions::new().append(true).open(path).map(AppendFile)
    }
}

impl Sink for AppendFile {
    fn append(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.0.write_all(bytes)
    }
    fn truncate(&mut self, len: u64) -> io::Result<()> {
        self.0.set_len(len)
    }
    fn sync(&mut self) -> io::Result<()> {
        self.0.sync_all()
    }
}

/// A change the operator should hear about.
#[derive(Debug)]
pub enum Outage {
    /// A write failed; records are being dropped until one succeeds.
    Started(io::Error),
    /// Writes have succeeded for [`RESUME_CONFIRM_S`] after `lost_records` were dropped.
    Ended { lost_records: u64 },
}

#[derive(Debug, Clone, Copy)]
struct OutageState {
    /// Records dropped since it started.
    lost: u64,
    /// Since when writes have succeeded, if the last one did.
    good_since_s: Option<f64>,
}

/// Whole records to a [`Sink`], buffered for up to `flush_interval_s`.
pub struct RecordFile<S: Sink> {
    sink: S,
    /// Bytes of whole records in the file.
    good_len: u64,
    buffer: Vec<u8>,
    buffered_records: u64,
    flush_interval_s: f64,
    last_flush_s: f64,
    /// The current outage (`None`: writing fine).
    outage: Option<OutageState>,
    lost_total: u64,
}

impl<S: Sink> RecordFile<S> {
    /// A writer appending to `sink`, which already holds `existing_len` bytes of whole records.
    pub fn new(sink: S, existing_len: u64, flush_interval_s: f64, now_s: f64) -> Self {
        Self {
            sink,
            good_len: existing_len,
            buffer: Vec::with_capacity(64 * 1024),
            buffered_records: 0,
            flush_interval_s,
            last_flush_s: now_s,
            outage: None,
            lost_total: 0,
        }
    }

    /// Buffers one record, which `write` appends whole to the buffer it is given; writes the
    /// buffer out if the last write is `flush_interval_s` old.
    pub fn append(&mut self, now_s: f64, write: impl FnOnce(&mut Vec<u8>)) -> Option<Outage> {
        write(&mut self.buffer);
        self.buffered_records += 1;
        if now_s - self.last_flush_s >= self.flush_interval_s {
            self.flush(now_s)
        } else {
            None
        }
    }

    /// Writes the buffered records out.
    pub fn flush(&mut self, now_s: f64) -> Option<Outage> {
        self.last_flush_s = now_s;
        if self.buffer.is_empty() {
            return None;
        }
        let result = self.sink.append(&self.buffer);
        let records = std::mem::take(&mut self.buffered_records);
        let len = self.buffer.len() as u64;
        self.buffer.clear();
        match result {
            Ok(()) => {
                self.good_len += len;
                let outage = self.outage.as_mut()?;
                let good_since_s = *outage.good_since_s.get_or_insert(now_s);
                if now_s - good_since_s < RESUME_CONFIRM_S {
                    return None;
                }
                let lost_records = outage.lost;
                self.outage = None;
                Some(Outage::Ended { lost_records })
            }
            Err(e) => {
                // Cut the torn tail: the file ends at the last whole record. Space freed by
                // the cut is what makes this work on a full disk.
                if let Err(t) = self.sink.truncate(self.good_len) {
                    tracing::error!("cannot cut a torn record off the log: {t}");
                }
                self.lost_total += records;
                match &mut self.outage {
                    Some(outage) => {
                        outage.lost += records;
                        outage.good_since_s = None;
                        None
                    }
                    None => {
                        self.outage = Some(OutageState {
                            lost: records,
                            good_since_s: None,
                        });
                        Some(Outage::Started(e))
                    }
                }
            }
        }
    }

    /// Records dropped by outages so far.
    pub fn lost_records(&self) -> u64 {
        self.lost_total
    }

    /// Writes what is buffered and syncs; returns the outage that started on this last write
    /// (if any) and the records lost in all. Never fails: a full disk at shutdown is reported,
    /// not an error.
    pub fn close(mut self) -> (Option<Outage>, u64) {
        let outage = self.flush(self.last_flush_s);
        if let Err(e) = self.sink.sync() {
            tracing::warn!("syncing a log file: {e}");
        }
        (outage, self.lost_total)
    }

    pub fn sink(&self) -> &S {
        &self.sink
    }
}

impl<S: Sink> Drop for RecordFile<S> {
    fn drop(&mut self) {
        self.flush(self.last_flush_s);
    }
}

#[cfg(test)]
mod tests;
