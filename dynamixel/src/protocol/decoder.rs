//! A streaming packet decoder: feed it bytes as they arrive, take packets out. It finds
//! headers, checks lengths and CRCs, unstuffs bodies (not those of Fast replies), and
//! resynchronises after garbage or a broken packet. Every problem is a typed error; no
//! input makes it panic.

use super::crc;
use super::packet::{BROADCAST_ID, HEADER, MAX_DEVICE_ID, Packet, STATUS_INSTRUCTION};
use super::stuffing::unstuff;
use thiserror::Error;

/// The default largest LEN accepted. Anything longer is taken as a corrupt length field.
pub const DEFAULT_MAX_LENGTH: usize = 1024;

/// What the decoder found wrong in the stream. After each error it has already skipped
/// ahead to look for the next header.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum DecodeError {
    #[error("skipped {skipped} bytes that are not part of any packet")]
    Garbage { skipped: usize },
    #[error("header with ID 0x{id:02X}, which no packet carries")]
    InvalidId { id: u8 },
    #[error("packet from ID {id} has LEN {length}, shorter than INST + CRC")]
    LengthTooShort { id: u8, length: usize },
    #[error("packet from ID {id} has LEN {length}, more than the {max} accepted")]
    LengthTooLong { id: u8, length: usize, max: usize },
    #[error(
        "packet from ID {id} (instruction 0x{instruction:02X}) has CRC 0x{received:04X}, computed 0x{computed:04X}"
    )]
    BadCrc {
        id: u8,
        instruction: u8,
        received: u16,
        computed: u16,
    },
}

impl DecodeError {
    /// The ID the broken packet claimed, if it got that far.
    pub fn claimed_id(&self) -> Option<u8> {
        match self {
            DecodeError::BadCrc { id, .. }
            | DecodeError::LengthTooShort { id, .. }
            | DecodeError::LengthTooLong { id, .. } => Some(*id),
            DecodeError::Garbage { .. } | DecodeError::InvalidId { .. } => None,
        }
    }
}

/// The streaming decoder.
#[derive(Debug, Clone)]
pub struct Decoder {
    buf: Vec<u8>,
    max_length: usize,
}

impl Default for Decoder {
    fn default() -> Self {
        Decoder::new()
    }
}

impl Decoder {
    pub fn new() -> Decoder {
        Decoder::with_max_length(DEFAULT_MAX_LENGTH)
    }

    /// A decoder that rejects LEN fields above `max_length`.
    pub fn with_max_length(max_length: usize) -> Decoder {
        Decoder {
            buf: Vec::with_capacity(256),
            max_length: max_length.max(3),
        }
    }

    /// Appends received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// Bytes received and not yet decoded (a partial packet, usually).
    pub fn pending(&self) -> &[u8] {
        &self.buf
    }

    /// Forgets everything buffered.
    pub fn clear(&mut self) {
        self.buf.clear();
    }

    /// The next packet or error, or `None` when more bytes are needed.
    pub fn next_packet(&mut self) -> Option<Result<Packet, DecodeError>> {
        match find_header(&self.buf) {
            Some(0) => {}
            Some(start) => {
                self.buf.drain(..start);
                return Some(Err(DecodeError::Garbage { skipped: start }));
            }
            None => {
                // Keep a tail that may be the start of a header.
                let keep = (1..=3.min(self.buf.len()))
                    .rev()
                    .find(|&k| self.buf[self.buf.len() - k..] == HEADER[..k])
                    .unwrap_or(0);
                let skipped = self.buf.len() - keep;
                if skipped == 0 {
                    return None;
                }
                self.buf.drain(..skipped);
                return Some(Err(DecodeError::Garbage { skipped }));
            }
        }
        if self.buf.len() < 7 {
            return None;
        }
        let id = self.buf[4];
        let length = usize::from(u16::from_le_bytes([self.buf[5], self.buf[6]]));
        if id > MAX_DEVICE_ID && id != BROADCAST_ID {
            return Some(Err(self.reject_header(DecodeError::InvalidId { id })));
        }
        if length < 3 {
            return Some(Err(
                self.reject_header(DecodeError::LengthTooShort { id, length })
            ));
        }
        if length > self.max_length {
            let max = self.max_length;
            return Some(Err(self.reject_header(DecodeError::LengthTooLong {
                id,
                length,
                max,
            })));
        }
        let total = 7 + length;
        if self.buf.len() < total {
            return None;
        }
        let instruction = self.buf[7];
        let computed = crc::crc16(&self.buf[..total - 2]);
        let received = u16::from_le_bytes([self.buf[total - 2], self.buf[total - 1]]);
        if computed != received {
            return Some(Err(self.reject_header(DecodeError::BadCrc {
                id,
                instruction,
                received,
                computed,
            })));
        }
        let raw_body = &self.buf[8..total - 2];
        let is_fast_reply = id == BROADCAST_ID && instruction == STATUS_INSTRUCTION;
        let body = if is_fast_reply {
            raw_body.to_vec()
        } else {
            unstuff(raw_body)
        };
        self.buf.drain(..total);
        Some(Ok(Packet {
            id,
            instruction,
            body,
        }))
    }

    /// Drops the first byte of a header that led nowhere, so the search resumes inside it
    /// (the real packet may start there).
    fn reject_header(&mut self, error: DecodeError) -> DecodeError {
        self.buf.drain(..1);
        error
    }
}

impl Iterator for Decoder {
    type Item = Result<Packet, DecodeError>;
    fn next(&mut self) -> Option<Self::Item> {
        self.next_packet()
    }
}

fn find_header(buf: &[u8]) -> Option<usize> {
    buf.windows(4).position(|w| w == HEADER)
}
