//! A tlog's records decoded into MAVLink messages: the shared record format
//! ([`crate::tlog::TlogReader`]) walks the file, the `mavlink` crate checks each frame's
//! checksum and decodes it. Damage is a warning naming the file and the byte offset; every
//! whole frame is still used.

use std::path::Path;

use anyhow::Context as _;
use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::error::ParserError;
use mavlink::{MavHeader, MavlinkVersion, Message as _};

use crate::tlog::{TIMESTAMP_BYTES, TlogDamage, TlogReader};

/// One decoded record.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Arrival time, µs since the UNIX epoch.
    pub unix_us: u64,
    /// Where the record starts in the file.
    pub offset: usize,
    pub version: MavlinkVersion,
    pub header: MavHeader,
    pub message: MavMessage,
    /// The frame carried a MAVLink 2 signature (not verified: the replay trusts its file).
    pub signed: bool,
}

/// A tlog as decoded.
#[derive(Debug, Clone, Default)]
pub struct Decoded {
    pub frames: Vec<Frame>,
    /// Frames of messages this build's dialect does not know: `(message id, count)`.
    pub unknown: Vec<(u32, u64)>,
    /// MAVLink 1 frames among `frames`.
    pub v1_frames: usize,
    /// What could not be read, each naming the file and byte offset.
    pub warnings: Vec<String>,
}

/// Why a whole frame did not decode.
enum Undecodable {
    Unknown(u32),
    Bad(&'static str),
}

fn decode_frame(
    frame: &[u8],
) -> Result<(MavlinkVersion, MavHeader, MavMessage, bool), Undecodable> {
    let v2 = frame[0] == 0xFD;
    let (version, header_len) = if v2 {
        (MavlinkVersion::V2, 10)
    } else {
        (MavlinkVersion::V1, 6)
    };
    let payload_len = usize::from(frame[1]);
    let (sequence, system_id, component_id, id) = if v2 {
        let id = u32::from_le_bytes([frame[7], frame[8], frame[9], 0]);
        (frame[4], frame[5], frame[6], id)
    } else {
        (frame[2], frame[3], frame[4], u32::from(frame[5]))
    };
    let signed = v2 && frame[2] & 0x01 != 0;
    if v2 && frame[2] & !0x01 != 0 {
        return Err(Undecodable::Bad(
            "a MAVLink 2 incompatibility flag this reader does not know",
        ));
    }
    let crc_at = header_len + payload_len;
    let payload = &frame[header_len..crc_at];
    let message = match MavMessage::parse(version, id, payload) {
        Ok(m) => m,
        Err(ParserError::UnknownMessage { id }) => return Err(Undecodable::Unknown(id)),
        Err(_) => {
            return Err(Undecodable::Bad(
                "a payload its message's definition does not allow",
            ));
        }
    };
    let crc = u16::from_le_bytes([frame[crc_at], frame[crc_at + 1]]);
    if mavlink::calculate_crc(&frame[1..crc_at], MavMessage::extra_crc(id)) != crc {
        return Err(Undecodable::Bad("a frame whose checksum does not match"));
    }
    let header = MavHeader {
        system_id: u32::from(system_id),
        component_id,
        sequence,
    };
    Ok((version, header, message, signed))
}

/// Most warnings listed one by one; the rest are counted in a last one.
const LISTED_WARNINGS: usize = 20;

/// Decodes a tlog's bytes; `file` names it in errors and warnings. An error only when
/// nothing in it is a MAVLink record.
pub fn decode(bytes: &[u8], file: &str) -> anyhow::Result<Decoded> {
    anyhow::ensure!(!bytes.is_empty(), "{file}: empty file: not a tlog");
    let mut d = Decoded::default();
    let mut warnings = Vec::new();
    // Where in the recording's time damage is: after the last whole record, from the first.
    let mut first_us = None;
    let mut last_us = None;
    let when = |first: Option<u64>, last: Option<u64>| match (first, last) {
        (Some(f), Some(l)) => format!(
            " ({:.3} s into the recording)",
            l.saturating_sub(f) as f64 * 1e-6
        ),
        _ => " (before the first record)".to_string(),
    };
    for item in TlogReader::new(bytes) {
        let record = match item {
            Ok(r) => r,
            Err(TlogDamage::Skipped { offset, len }) => {
                warnings.push(format!(
                    "{file}: byte offset {offset}{}: {len} bytes are not a tlog record: skipped",
                    when(first_us, last_us)
                ));
                continue;
            }
            Err(TlogDamage::Truncated { offset, len }) => {
                warnings.push(format!(
                    "{file}: byte offset {offset}{}: the last record is cut off ({len} bytes left): ignored",
                    when(first_us, last_us)
                ));
                continue;
            }
        };
        first_us.get_or_insert(record.unix_us);
        last_us = Some(record.unix_us);
        match decode_frame(record.frame) {
            Ok((version, header, message, signed)) => {
                if version == MavlinkVersion::V1 {
                    d.v1_frames += 1;
                }
                d.frames.push(Frame {
                    unix_us: record.unix_us,
                    offset: record.offset,
                    version,
                    header,
                    message,
                    signed,
                });
            }
            Err(Undecodable::Unknown(id)) => match d.unknown.binary_search_by_key(&id, |e| e.0) {
                Ok(i) => d.unknown[i].1 += 1,
                Err(i) => d.unknown.insert(i, (id, 1)),
            },
            Err(Undecodable::Bad(why)) => warnings.push(format!(
                "{file}: byte offset {}{}: {why}: skipped ({} bytes)",
                record.offset,
                when(first_us, last_us),
                TIMESTAMP_BYTES + record.frame.len()
            )),
        }
    }
    if d.frames.is_empty() && d.unknown.is_empty() {
        anyhow::bail!(
            "{file}: not a tlog: none of its {} bytes is a MAVLink record (a tlog is MAVLink 1 or 2 frames, each after its 8-byte big-endian UNIX time in µs)",
            bytes.len()
        );
    }
    if warnings.len() > LISTED_WARNINGS {
        let more = warnings.len() - LISTED_WARNINGS;
        warnings.truncate(LISTED_WARNINGS);
        warnings.push(format!("{file}: and {more} more damaged places"));
    }
    d.warnings = warnings;
    Ok(d)
}

/// Reads and decodes the tlog at `path`.
pub fn read(path: &Path) -> anyhow::Result<Decoded> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    decode(&bytes, &path.display().to_string())
}

#[cfg(test)]
mod tests;
