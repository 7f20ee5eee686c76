//! Status packets: the error byte, ordinary replies, and the combined reply of
//! Fast Sync Read / Fast Bulk Read.

use super::crc;
use super::packet::{
    BROADCAST_ID, EncodeError, HEADER, Packet, STATUS_INSTRUCTION, encode_packet_into,
};
use thiserror::Error;

/// The error number in bits 0-6 of a status packet's error byte.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum ErrorCode {
    #[error("result fail (1): the instruction could not be processed")]
    ResultFail,
    #[error("instruction error (2): undefined instruction, or Action without Reg Write")]
    Instruction,
    #[error("CRC error (3): the servo received a packet with a wrong CRC")]
    Crc,
    #[error("data range error (4): value outside the register's range")]
    DataRange,
    #[error("data length error (5): data shorter than the register")]
    DataLength,
    #[error("data limit error (6): value beyond the configured limit")]
    DataLimit,
    #[error("access error (7): read-only or undefined address, or EEPROM write with torque on")]
    Access,
    #[error("unknown error number {0}")]
    Other(u8),
}

impl ErrorCode {
    /// The number in the error byte.
    pub fn number(self) -> u8 {
        match self {
            ErrorCode::ResultFail => 1,
            ErrorCode::Instruction => 2,
            ErrorCode::Crc => 3,
            ErrorCode::DataRange => 4,
            ErrorCode::DataLength => 5,
            ErrorCode::DataLimit => 6,
            ErrorCode::Access => 7,
            ErrorCode::Other(n) => n & 0x7F,
        }
    }

    fn from_number(n: u8) -> Option<ErrorCode> {
        Some(match n {
            0 => return None,
            1 => ErrorCode::ResultFail,
            2 => ErrorCode::Instruction,
            3 => ErrorCode::Crc,
            4 => ErrorCode::DataRange,
            5 => ErrorCode::DataLength,
            6 => ErrorCode::DataLimit,
            7 => ErrorCode::Access,
            n => ErrorCode::Other(n),
        })
    }
}

/// A status packet's error byte: the alert bit (a hardware fault, see register 70) and an
/// error number.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StatusByte(pub u8);

impl StatusByte {
    pub const ALERT: u8 = 0x80;

    pub fn new(alert: bool, code: Option<ErrorCode>) -> StatusByte {
        StatusByte(if alert { Self::ALERT } else { 0 } | code.map_or(0, ErrorCode::number))
    }
    pub fn alert(self) -> bool {
        self.0 & Self::ALERT != 0
    }
    pub fn code(self) -> Option<ErrorCode> {
        ErrorCode::from_number(self.0 & 0x7F)
    }
}

/// A decoded ordinary status packet.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Status {
    pub id: u8,
    pub error: StatusByte,
    pub params: Vec<u8>,
}

/// Why a framed packet is not the status packet expected.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum StatusError {
    #[error("packet from ID {id} has instruction 0x{instruction:02X}, not a status (0x55)")]
    NotStatus { id: u8, instruction: u8 },
    #[error("status packet from ID {id} has no error byte")]
    NoErrorByte { id: u8 },
    #[error("Fast reply: {0}")]
    Fast(String),
}

impl Status {
    /// Interprets a framed packet as an ordinary status packet.
    pub fn from_packet(packet: Packet) -> Result<Status, StatusError> {
        if packet.instruction != STATUS_INSTRUCTION {
            return Err(StatusError::NotStatus {
                id: packet.id,
                instruction: packet.instruction,
            });
        }
        let Packet { id, mut body, .. } = packet;
        if body.is_empty() {
            return Err(StatusError::NoErrorByte { id });
        }
        let error = StatusByte(body.remove(0));
        Ok(Status {
            id,
            error,
            params: body,
        })
    }

    /// Appends the encoded status packet to `out`.
    pub fn encode_into(&self, out: &mut Vec<u8>) -> Result<(), EncodeError> {
        let mut body = Vec::with_capacity(self.params.len() + 1);
        body.push(self.error.0);
        body.extend_from_slice(&self.params);
        encode_packet_into(self.id, STATUS_INSTRUCTION, &body, true, out)
    }
}

/// One servo's block in a Fast reply.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FastBlock {
    pub error: StatusByte,
    pub id: u8,
    pub data: Vec<u8>,
}

/// Encodes a Fast reply: one packet from broadcast, blocks `ERR ID DATA CRC`, each CRC a
/// running CRC over the packet so far, the last one the packet's CRC. Not stuffed.
pub fn encode_fast_reply(blocks: &[FastBlock]) -> Result<Vec<u8>, EncodeError> {
    // LEN = INST + Σ(ERR + ID + DATA + CRC): known before any CRC is computed.
    let length: usize = 1 + blocks.iter().map(|b| b.data.len() + 4).sum::<usize>();
    let length16 = u16::try_from(length).map_err(|_| EncodeError::TooLong(length))?;
    let mut out = Vec::with_capacity(length + 7);
    out.extend_from_slice(&HEADER);
    out.push(BROADCAST_ID);
    out.extend_from_slice(&length16.to_le_bytes());
    out.push(STATUS_INSTRUCTION);
    for b in blocks {
        out.push(b.error.0);
        out.push(b.id);
        out.extend_from_slice(&b.data);
        let running = crc::crc16(&out);
        out.extend_from_slice(&running.to_le_bytes());
    }
    if blocks.is_empty() {
        let running = crc::crc16(&out);
        out.extend_from_slice(&running.to_le_bytes());
    }
    Ok(out)
}

/// Walks the blocks of a Fast reply in raw packet bytes (from the header on, possibly
/// truncated), given each expected block's data length in order, and returns the blocks
/// whose running CRC checks out, stopping at the first that does not.
pub fn verified_fast_blocks(raw: &[u8], data_lengths: &[usize]) -> Vec<FastBlock> {
    let mut blocks = Vec::new();
    let mut offset = 8; // the first ERR sits where an ordinary status has its error byte
    if raw.len() < offset
        || raw[..4] != HEADER
        || raw[4] != BROADCAST_ID
        || raw[7] != STATUS_INSTRUCTION
    {
        return blocks;
    }
    for &len in data_lengths {
        let end = offset + 2 + len;
        let Some(crc_bytes) = raw.get(end..end + 2) else {
            break;
        };
        if crc::crc16(&raw[..end]) != u16::from_le_bytes([crc_bytes[0], crc_bytes[1]]) {
            break;
        }
        blocks.push(FastBlock {
            error: StatusByte(raw[offset]),
            id: raw[offset + 1],
            data: raw[offset + 2..end].to_vec(),
        });
        offset = end + 2;
    }
    blocks
}

/// Splits a decoded Fast reply (whose packet CRC the decoder has checked) into its blocks.
pub fn split_fast_reply(
    packet: &Packet,
    data_lengths: &[usize],
) -> Result<Vec<FastBlock>, StatusError> {
    if packet.id != BROADCAST_ID || packet.instruction != STATUS_INSTRUCTION {
        return Err(StatusError::Fast(format!(
            "packet from ID {} with instruction 0x{:02X} is not a Fast reply",
            packet.id, packet.instruction
        )));
    }
    let expected: usize = data_lengths
        .iter()
        .map(|l| l + 4)
        .sum::<usize>()
        .saturating_sub(2);
    if packet.body.len() != expected {
        return Err(StatusError::Fast(format!(
            "{} body bytes where {} blocks of {:?} data bytes need {expected}",
            packet.body.len(),
            data_lengths.len(),
            data_lengths
        )));
    }
    let mut raw = Vec::with_capacity(packet.body.len() + 10);
    raw.extend_from_slice(&HEADER);
    raw.push(BROADCAST_ID);
    raw.extend_from_slice(&((packet.body.len() + 3) as u16).to_le_bytes());
    raw.push(STATUS_INSTRUCTION);
    raw.extend_from_slice(&packet.body);
    let crc = crc::crc16(&raw);
    raw.extend_from_slice(&crc.to_le_bytes());
    let blocks = verified_fast_blocks(&raw, data_lengths);
    if blocks.len() != data_lengths.len() {
        return Err(StatusError::Fast(format!(
            "the running CRC of block {} of {} does not match",
            blocks.len() + 1,
            data_lengths.len()
        )));
    }
    Ok(blocks)
}
