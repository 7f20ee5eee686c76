//! The Protocol 2.0 codec, without I/O.

pub mod crc;
pub mod decoder;
pub mod instruction;
pub mod packet;
pub mod status;
pub mod stuffing;

pub use decoder::{DecodeError, Decoder};
pub use instruction::{Backup, BulkReadItem, BulkWriteItem, FactoryReset, Instruction, ParseError};
pub use packet::{BROADCAST_ID, EncodeError, MAX_DEVICE_ID, Packet, encode_packet, wire_time_s};
pub use status::{
    ErrorCode, FastBlock, Status, StatusByte, StatusError, encode_fast_reply, split_fast_reply,
    verified_fast_blocks,
};

#[cfg(test)]
mod tests;
