//! Packet framing shared by instruction and status packets:
//! `FF FF FD 00 ID LEN_L LEN_H INST BODY… CRC_L CRC_H`, LEN = stuffed(INST + BODY) + 2.

use super::{crc, stuffing};
use thiserror::Error;

/// The four header bytes (the fourth is "reserved", always 0).
pub const HEADER: [u8; 4] = [0xFF, 0xFF, 0xFD, 0x00];
/// The broadcast ID.
pub const BROADCAST_ID: u8 = 0xFE;
/// The highest ID a device may have.
pub const MAX_DEVICE_ID: u8 = 252;
/// The instruction byte of a status packet.
pub const STATUS_INSTRUCTION: u8 = 0x55;
/// Bytes before the body: header, ID, LEN (2), INST.
pub const PREFIX_LEN: usize = 8;
/// Bytes of framing around a body: prefix plus CRC.
pub const OVERHEAD: usize = PREFIX_LEN + 2;

/// A framed packet with a valid CRC, its body unstuffed (for a Fast reply: as received,
/// since those are not stuffed).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Packet {
    pub id: u8,
    pub instruction: u8,
    pub body: Vec<u8>,
}

/// Why a packet could not be built.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum EncodeError {
    #[error("ID {0} is not a device ID (0-252) or broadcast (254)")]
    InvalidId(u8),
    #[error("packet body of {0} bytes does not fit the 16-bit length field")]
    TooLong(usize),
    #[error("{what} has {got} data bytes but the length field says {expected}")]
    DataLength {
        what: String,
        expected: usize,
        got: usize,
    },
    #[error("{0} needs at least one servo")]
    Empty(&'static str),
}

/// True for an ID a packet may carry (a device or broadcast).
pub fn is_valid_id(id: u8) -> bool {
    id <= MAX_DEVICE_ID || id == BROADCAST_ID
}

/// Appends a whole packet to `out`. `stuff` is false only for Fast replies.
pub fn encode_packet_into(
    id: u8,
    instruction: u8,
    body: &[u8],
    stuff: bool,
    out: &mut Vec<u8>,
) -> Result<(), EncodeError> {
    if !is_valid_id(id) {
        return Err(EncodeError::InvalidId(id));
    }
    let start = out.len();
    out.extend_from_slice(&HEADER);
    out.extend_from_slice(&[id, 0, 0, instruction]);
    if stuff {
        stuffing::stuff_into(body, out);
    } else {
        out.extend_from_slice(body);
    }
    let length = out.len() - start - PREFIX_LEN + 3;
    let Ok(length16) = u16::try_from(length) else {
        out.truncate(start);
        return Err(EncodeError::TooLong(body.len()));
    };
    out[start + 5..start + 7].copy_from_slice(&length16.to_le_bytes());
    let crc = crc::crc16(&out[start..]);
    out.extend_from_slice(&crc.to_le_bytes());
    Ok(())
}

/// A whole packet as a new vector.
pub fn encode_packet(id: u8, instruction: u8, body: &[u8]) -> Result<Vec<u8>, EncodeError> {
    let mut out = Vec::with_capacity(body.len() + OVERHEAD + 4);
    encode_packet_into(id, instruction, body, true, &mut out)?;
    Ok(out)
}

/// Wire time of `bytes` at `baud`, 8N1 (10 bits a byte).
pub fn wire_time_s(bytes: usize, baud: u32) -> f64 {
    bytes as f64 * 10.0 / f64::from(baud.max(1))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hex(s: &str) -> Vec<u8> {
        s.split_whitespace()
            .map(|b| u8::from_str_radix(b, 16).unwrap())
            .collect()
    }

    #[test]
    fn stuffed_write_example_from_the_reference() {
        let p = encode_packet(1, 0x03, &[0x74, 0x00, 0xFF, 0xFF, 0xFD, 0x00]).unwrap();
        assert_eq!(p, hex("FF FF FD 00 01 0A 00 03 74 00 FF FF FD FD 00 21 E7"));
    }

    #[test]
    fn rejects_ids_that_are_not_addresses() {
        assert_eq!(
            encode_packet(0xFF, 1, &[]),
            Err(EncodeError::InvalidId(0xFF))
        );
        assert_eq!(
            encode_packet(0xFD, 1, &[]),
            Err(EncodeError::InvalidId(0xFD))
        );
    }

    #[test]
    fn rejects_bodies_beyond_the_length_field() {
        let mut out = vec![9];
        let r = encode_packet_into(1, 3, &vec![0; 70_000], true, &mut out);
        assert_eq!(r, Err(EncodeError::TooLong(70_000)));
        assert_eq!(out, [9], "nothing half-written");
    }
}
