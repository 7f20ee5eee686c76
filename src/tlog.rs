//! Telemetry logs (`.tlog`), the MAVLink recording MAVProxy, QGroundControl and pymavlink
//! write and the ecosystem's tools read: each record is the frame's arrival time as an 8-byte
//! big-endian count of microseconds since the UNIX epoch, then the MAVLink frame as it was on
//! the wire (MAVLink 1 or 2, signed or not). There is no file header and no index: a reader
//! walks the records by the frames' own length fields.
//!
//! Reading is forgiving, because a tlog is most wanted after something went wrong: a frame
//! whose checksum fails or a stretch of bytes that is no record is skipped up to the next
//! valid record, a record cut off at the end (the recorder was killed mid-write) is dropped,
//! and each such place is reported with its byte offset; every whole frame is still used. A
//! frame of a message this build's dialect does not know is counted and skipped.

use std::path::Path;

use anyhow::Context as _;
use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::error::ParserError;
use mavlink::{MavHeader, MavlinkVersion, Message as _};

/// Bytes of the timestamp before each frame.
pub const TIMESTAMP_LEN: usize = 8;
const STX_V1: u8 = 0xFE;
const STX_V2: u8 = 0xFD;
const V2_SIGNED: u8 = 0x01;
const V2_SIGNATURE_LEN: usize = 13;
/// A skipped stretch resynchronises only on a record within this much time of the last good
/// one: a checksum alone would let a random byte run pass now and then.
const RESYNC_WINDOW_US: u64 = 3_600_000_000;

/// One record of a tlog.
#[derive(Debug, Clone, PartialEq)]
pub struct Record {
    /// Arrival time, µs since the UNIX epoch.
    pub time_us: u64,
    /// Where the record starts in the file.
    pub offset: usize,
    pub version: MavlinkVersion,
    pub header: MavHeader,
    pub message: MavMessage,
    /// The frame carried a MAVLink 2 signature (not verified here).
    pub signed: bool,
}

/// A tlog as read.
#[derive(Debug, Clone, Default)]
pub struct Tlog {
    pub records: Vec<Record>,
    /// Frames of messages the dialect does not know: `(message id, count)`, by id.
    pub unknown: Vec<(u32, u64)>,
    /// What could not be read, each naming the file and byte offset.
    pub warnings: Vec<String>,
}

/// Reads the tlog at `path`.
pub fn read(path: &Path) -> anyhow::Result<Tlog> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    parse(&bytes, &path.display().to_string())
}

/// What one position of the file holds.
enum Probe {
    /// A valid record, `len` bytes.
    Frame { record: Box<Record>, len: usize },
    /// A structurally whole frame of a message id the dialect does not know, `len` bytes.
    Unknown { id: u32, len: usize },
    /// Not a valid record (no start byte, bad checksum, bad payload).
    Invalid(&'static str),
    /// A record that runs past the end of the file, needing `need` bytes.
    Truncated { need: usize },
}

fn probe(bytes: &[u8], at: usize) -> Probe {
    let rest = &bytes[at..];
    if rest.len() < TIMESTAMP_LEN + 2 {
        return Probe::Truncated {
            need: TIMESTAMP_LEN + 2,
        };
    }
    let time_us = u64::from_be_bytes(rest[..TIMESTAMP_LEN].try_into().unwrap_or_default());
    let frame = &rest[TIMESTAMP_LEN..];
    let payload_len = usize::from(frame[1]);
    let (version, header_len, frame_len) = match frame[0] {
        STX_V1 => (MavlinkVersion::V1, 6, 6 + payload_len + 2),
        STX_V2 => {
            if frame.len() < 3 {
                return Probe::Truncated {
                    need: TIMESTAMP_LEN + 3,
                };
            }
            let signed = frame[2] & V2_SIGNED != 0;
            let sig = if signed { V2_SIGNATURE_LEN } else { 0 };
            (MavlinkVersion::V2, 10, 10 + payload_len + 2 + sig)
        }
        _ => return Probe::Invalid("no MAVLink start byte after the timestamp"),
    };
    if frame.len() < frame_len {
        return Probe::Truncated {
            need: TIMESTAMP_LEN + frame_len,
        };
    }
    let frame = &frame[..frame_len];
    let (sequence, system_id, component_id, id) = match version {
        MavlinkVersion::V1 => (frame[2], frame[3], frame[4], u32::from(frame[5])),
        MavlinkVersion::V2 => (
            frame[4],
            frame[5],
            frame[6],
            u32::from_le_bytes([frame[7], frame[8], frame[9], 0]),
        ),
    };
    if version == MavlinkVersion::V2 && frame[2] & !V2_SIGNED != 0 {
        // An incompatibility flag this reader does not know: the frame cannot be read.
        return Probe::Unknown {
            id,
            len: TIMESTAMP_LEN + frame_len,
        };
    }
    let payload = &frame[header_len..header_len + payload_len];
    let crc_at = header_len + payload_len;
    let crc = u16::from_le_bytes([frame[crc_at], frame[crc_at + 1]]);
    let message = match MavMessage::parse(version, id, payload) {
        Ok(m) => m,
        Err(ParserError::UnknownMessage { .. }) => {
            return Probe::Unknown {
                id,
                len: TIMESTAMP_LEN + frame_len,
            };
        }
        Err(_) => return Probe::Invalid("a payload the message's definition does not allow"),
    };
    if mavlink::calculate_crc(&frame[1..crc_at], MavMessage::extra_crc(id)) != crc {
        return Probe::Invalid("a frame whose checksum does not match");
    }
    let record = Record {
        time_us,
        offset: at,
        version,
        header: MavHeader {
            system_id: u32::from(system_id),
            component_id,
            sequence,
        },
        message,
        signed: version == MavlinkVersion::V2 && frame[2] & V2_SIGNED != 0,
    };
    Probe::Frame {
        record: Box::new(record),
        len: TIMESTAMP_LEN + frame_len,
    }
}

/// The first position after `from` where a valid record starts (within the resync window of
/// `last_us`, when known).
fn resync(bytes: &[u8], from: usize, last_us: Option<u64>) -> Option<usize> {
    (from..bytes.len().saturating_sub(TIMESTAMP_LEN + 8)).find(|&at| {
        let stx = bytes[at + TIMESTAMP_LEN];
        if stx != STX_V1 && stx != STX_V2 {
            return false;
        }
        match probe(bytes, at) {
            Probe::Frame { record, .. } => {
                last_us.is_none_or(|t| record.time_us.abs_diff(t) <= RESYNC_WINDOW_US)
            }
            _ => false,
        }
    })
}

/// Most warnings listed one by one; the rest are counted in a last one.
const LISTED_WARNINGS: usize = 20;

/// Parses a tlog's bytes; `file` names it in errors and warnings. Errors only when nothing
/// in it is a tlog record.
pub fn parse(bytes: &[u8], file: &str) -> anyhow::Result<Tlog> {
    anyhow::ensure!(!bytes.is_empty(), "{file}: empty file: not a tlog");
    let mut tlog = Tlog::default();
    let mut warnings = Vec::new();
    let mut at = 0;
    let mut last_us = None;
    while at < bytes.len() {
        match probe(bytes, at) {
            Probe::Frame { record, len } => {
                last_us = Some(record.time_us);
                tlog.records.push(*record);
                at += len;
            }
            Probe::Unknown { id, len } => {
                match tlog.unknown.binary_search_by_key(&id, |e| e.0) {
                    Ok(i) => tlog.unknown[i].1 += 1,
                    Err(i) => tlog.unknown.insert(i, (id, 1)),
                }
                at += len;
            }
            Probe::Truncated { need } => {
                warnings.push(format!(
                    "{file}: byte offset {at}: the last record is cut off ({} of its {need} bytes are there): ignored",
                    bytes.len() - at
                ));
                break;
            }
            Probe::Invalid(why) => match resync(bytes, at + 1, last_us) {
                Some(next) => {
                    warnings.push(format!(
                        "{file}: byte offset {at}: {why}: skipped {} bytes to the next record at byte offset {next}",
                        next - at
                    ));
                    at = next;
                }
                None => {
                    if tlog.records.is_empty() {
                        anyhow::bail!(
                            "{file}: not a tlog: no MAVLink record found (byte offset {at}: {why}; a tlog is MAVLink 1 or 2 frames, each after its 8-byte big-endian UNIX time in µs)"
                        );
                    }
                    warnings.push(format!(
                        "{file}: byte offset {at}: {why}: the last {} bytes hold no record: ignored",
                        bytes.len() - at
                    ));
                    break;
                }
            },
        }
    }
    anyhow::ensure!(
        !tlog.records.is_empty() || !tlog.unknown.is_empty(),
        "{file}: not a tlog: no whole MAVLink record in it"
    );
    if warnings.len() > LISTED_WARNINGS {
        let more = warnings.len() - LISTED_WARNINGS;
        warnings.truncate(LISTED_WARNINGS);
        warnings.push(format!("{file}: {more} more damaged places"));
    }
    tlog.warnings = warnings;
    Ok(tlog)
}

/// Appends one record (`time_us`, then the frame) to `out`: the layout [`parse`] reads.
pub fn append_record(out: &mut Vec<u8>, time_us: u64, frame: &[u8]) {
    out.extend_from_slice(&time_us.to_be_bytes());
    out.extend_from_slice(frame);
}

#[cfg(test)]
mod tests;
