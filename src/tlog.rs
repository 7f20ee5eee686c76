//! The telemetry log (`.tlog`) format of MAVProxy, QGroundControl and pymavlink: each MAVLink
//! frame as it went over the link, preceded by its 8-byte big-endian UNIX time in
//! microseconds, one after another with nothing else. Without I/O: [`encode_record`] appends a
//! record to a buffer (the daemon's writer keeps only whole records in the file), and
//! [`TlogReader`] walks a file's bytes, resynchronising after damage and saying where it was.

/// MAVLink 1 and 2 start bytes.
const STX_V1: u8 = 0xFE;
const STX_V2: u8 = 0xFD;
/// The size of a record's timestamp.
pub const TIMESTAMP_BYTES: usize = 8;
/// A timestamp more than this far from the previous record's (or, for the first record,
/// outside 2000-2100) is not one: the reader is out of step, unless the record is whole and
/// the next one follows it (a clock set by days: a companion without a real-time clock
/// booting at its last shutdown's time until NTP sets it).
const PLAUSIBLE_JUMP_US: u64 = 86_400 * 1_000_000;
const YEAR_2000_US: u64 = 946_684_800 * 1_000_000;
const YEAR_2100_US: u64 = 4_102_444_800 * 1_000_000;

/// Appends one record: `unix_us` big-endian, then the frame.
pub fn encode_record(out: &mut Vec<u8>, unix_us: u64, frame: &[u8]) {
    out.extend_from_slice(&unix_us.to_be_bytes());
    out.extend_from_slice(frame);
}

/// The length of the MAVLink frame starting at `bytes[0]` from its header, or `None` if
/// `bytes` does not start with a start byte or is too short to tell.
pub fn frame_len(bytes: &[u8]) -> Option<usize> {
    match *bytes {
        // STX, len, seq, sys, comp, msgid, payload, crc
        [STX_V1, len, ..] => Some(6 + usize::from(len) + 2),
        // STX, len, incompat, compat, seq, sys, comp, msgid×3, payload, crc, signature
        [STX_V2, len, incompat, ..] => {
            let signature = if incompat & 0x01 != 0 { 13 } else { 0 };
            Some(10 + usize::from(len) + 2 + signature)
        }
        _ => None,
    }
}

/// One record of a tlog.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Record<'a> {
    /// Byte offset of the record (its timestamp) in the file.
    pub offset: usize,
    pub unix_us: u64,
    /// The whole frame, start byte to checksum (and signature).
    pub frame: &'a [u8],
}

/// What the reader could not read; it goes on after [`TlogDamage::Skipped`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum TlogDamage {
    /// Bytes that are no record, from `offset`; reading resumed at `offset + len`.
    #[error("{len} bytes at offset {offset} are not a tlog record (skipped)")]
    Skipped { offset: usize, len: usize },
    /// The file ends inside the record at `offset` (a recording cut short).
    #[error("the file ends inside the record at offset {offset} ({len} bytes left)")]
    Truncated { offset: usize, len: usize },
}

/// Iterates over the records of a tlog's bytes; damage comes as `Err` items, and reading
/// goes on at the next plausible record.
#[derive(Debug, Clone)]
pub struct TlogReader<'a> {
    bytes: &'a [u8],
    offset: usize,
    last_unix_us: Option<u64>,
}

impl<'a> TlogReader<'a> {
    pub fn new(bytes: &'a [u8]) -> Self {
        Self {
            bytes,
            offset: 0,
            last_unix_us: None,
        }
    }

    /// A record at `at`, if one plausibly starts there: `Ok(None)` if not, `Err(len)` if one
    /// starts there but runs past the end (`len` bytes left).
    fn record_at(&self, at: usize) -> Result<Option<Record<'a>>, usize> {
        let rest = &self.bytes[at..];
        let Some(stamp) = rest.get(..TIMESTAMP_BYTES) else {
            return Err(rest.len());
        };
        let unix_us = u64::from_be_bytes(stamp.try_into().expect("8 bytes"));
        let in_century = (YEAR_2000_US..YEAR_2100_US).contains(&unix_us);
        let plausible = match self.last_unix_us {
            Some(last) => {
                unix_us.abs_diff(last) <= PLAUSIBLE_JUMP_US
                    || in_century && self.chains(at, unix_us)
            }
            None => in_century,
        };
        let frame_start = &rest[TIMESTAMP_BYTES..];
        if frame_start.len() < 3 {
            return if plausible && matches!(frame_start.first(), Some(&STX_V1 | &STX_V2) | None) {
                Err(rest.len())
            } else {
                Ok(None)
            };
        }
        let Some(len) = frame_len(frame_start).filter(|_| plausible) else {
            return Ok(None);
        };
        match frame_start.get(..len) {
            Some(frame) => Ok(Some(Record {
                offset: at,
                unix_us,
                frame,
            })),
            None => Err(rest.len()),
        }
    }
}

impl TlogReader<'_> {
    /// Whether a whole frame follows the timestamp `unix_us` at `at` and the next record
    /// starts right after it within a day of it (or the file ends there).
    fn chains(&self, at: usize, unix_us: u64) -> bool {
        let frame_at = at + TIMESTAMP_BYTES;
        let Some(len) = self.bytes.get(frame_at..).and_then(frame_len) else {
            return false;
        };
        let next = frame_at + len;
        if next == self.bytes.len() {
            return true;
        }
        let Some(stamp) = self.bytes.get(next..next + TIMESTAMP_BYTES) else {
            return false;
        };
        let next_us = u64::from_be_bytes(stamp.try_into().expect("8 bytes"));
        next_us.abs_diff(unix_us) <= PLAUSIBLE_JUMP_US
            && self
                .bytes
                .get(next + TIMESTAMP_BYTES..)
                .and_then(frame_len)
                .is_some_and(|l| next + TIMESTAMP_BYTES + l <= self.bytes.len())
    }
}

impl<'a> Iterator for TlogReader<'a> {
    type Item = Result<Record<'a>, TlogDamage>;

    fn next(&mut self) -> Option<Self::Item> {
        let start = self.offset;
        if start >= self.bytes.len() {
            return None;
        }
        let mut at = start;
        while at < self.bytes.len() {
            match self.record_at(at) {
                Ok(Some(record)) if at == start => {
                    self.offset = at + TIMESTAMP_BYTES + record.frame.len();
                    self.last_unix_us = Some(record.unix_us);
                    return Some(Ok(record));
                }
                Ok(Some(_)) => {
                    self.offset = at;
                    return Some(Err(TlogDamage::Skipped {
                        offset: start,
                        len: at - start,
                    }));
                }
                Ok(None) => at += 1,
                // Too few bytes left to tell: the tail of the garbage.
                Err(_) if at > start && self.bytes.len() - at < TIMESTAMP_BYTES => at += 1,
                Err(len) if at == start => {
                    self.offset = self.bytes.len();
                    return Some(Err(TlogDamage::Truncated { offset: at, len }));
                }
                Err(_) => {
                    // A truncated record after garbage: report the garbage first.
                    self.offset = at;
                    return Some(Err(TlogDamage::Skipped {
                        offset: start,
                        len: at - start,
                    }));
                }
            }
        }
        self.offset = self.bytes.len();
        Some(Err(TlogDamage::Skipped {
            offset: start,
            len: self.bytes.len() - start,
        }))
    }
}

#[cfg(test)]
mod tests;
