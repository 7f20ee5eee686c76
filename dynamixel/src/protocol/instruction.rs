//! Instruction packets: every Protocol 2.0 instruction, encoded for the bus and parsed back
//! (the mock servos parse what a client sends).

use super::packet::{BROADCAST_ID, EncodeError, Packet, encode_packet_into};
use thiserror::Error;

/// Instruction codes.
pub mod code {
    pub const PING: u8 = 0x01;
    pub const READ: u8 = 0x02;
    pub const WRITE: u8 = 0x03;
    pub const REG_WRITE: u8 = 0x04;
    pub const ACTION: u8 = 0x05;
    pub const FACTORY_RESET: u8 = 0x06;
    pub const REBOOT: u8 = 0x08;
    pub const CLEAR: u8 = 0x10;
    pub const CONTROL_TABLE_BACKUP: u8 = 0x20;
    pub const SYNC_READ: u8 = 0x82;
    pub const SYNC_WRITE: u8 = 0x83;
    pub const FAST_SYNC_READ: u8 = 0x8A;
    pub const BULK_READ: u8 = 0x92;
    pub const BULK_WRITE: u8 = 0x93;
    pub const FAST_BULK_READ: u8 = 0x9A;
}

/// The fixed parameters of Clear (multi-turn position reset).
pub const CLEAR_MULTI_TURN: [u8; 5] = [0x01, 0x44, 0x58, 0x4C, 0x22];
/// The key that follows the operation byte of Control Table Backup ("CTRL").
pub const BACKUP_KEY: [u8; 4] = [0x43, 0x54, 0x52, 0x4C];

/// What Factory Reset keeps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FactoryReset {
    /// Everything back to the defaults, ID 1 included (0xFF).
    All,
    /// All but the ID (0x01).
    KeepId,
    /// All but the ID and the baud rate (0x02).
    KeepIdAndBaud,
}

impl FactoryReset {
    fn byte(self) -> u8 {
        match self {
            FactoryReset::All => 0xFF,
            FactoryReset::KeepId => 0x01,
            FactoryReset::KeepIdAndBaud => 0x02,
        }
    }
}

/// Control Table Backup: store the control table in the backup area or restore it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backup {
    Store,
    Restore,
}

/// One servo's part of a Bulk Read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BulkReadItem {
    pub id: u8,
    pub address: u16,
    pub length: u16,
}

/// One servo's part of a Bulk Write.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BulkWriteItem {
    pub id: u8,
    pub address: u16,
    pub data: Vec<u8>,
}

/// An instruction with its parameters. Sync and Bulk instructions always go to broadcast.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Instruction {
    Ping {
        id: u8,
    },
    Read {
        id: u8,
        address: u16,
        length: u16,
    },
    Write {
        id: u8,
        address: u16,
        data: Vec<u8>,
    },
    RegWrite {
        id: u8,
        address: u16,
        data: Vec<u8>,
    },
    Action {
        id: u8,
    },
    FactoryReset {
        id: u8,
        mode: FactoryReset,
    },
    Reboot {
        id: u8,
    },
    Clear {
        id: u8,
    },
    ControlTableBackup {
        id: u8,
        op: Backup,
    },
    SyncRead {
        address: u16,
        length: u16,
        ids: Vec<u8>,
    },
    SyncWrite {
        address: u16,
        length: u16,
        data: Vec<(u8, Vec<u8>)>,
    },
    FastSyncRead {
        address: u16,
        length: u16,
        ids: Vec<u8>,
    },
    BulkRead {
        items: Vec<BulkReadItem>,
    },
    BulkWrite {
        items: Vec<BulkWriteItem>,
    },
    FastBulkRead {
        items: Vec<BulkReadItem>,
    },
}

/// Why an instruction packet does not parse (the mock answers these with error 2 or 5).
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum ParseError {
    #[error("unknown instruction 0x{0:02X}")]
    UnknownInstruction(u8),
    #[error("instruction 0x{instruction:02X} with {got} parameter bytes: {why}")]
    BadParameters {
        instruction: u8,
        got: usize,
        why: &'static str,
    },
}

impl Instruction {
    /// The packet's ID: the target servo, or broadcast.
    pub fn id(&self) -> u8 {
        use Instruction::*;
        match self {
            Ping { id }
            | Read { id, .. }
            | Write { id, .. }
            | RegWrite { id, .. }
            | Action { id }
            | FactoryReset { id, .. }
            | Reboot { id }
            | Clear { id }
            | ControlTableBackup { id, .. } => *id,
            SyncRead { .. }
            | SyncWrite { .. }
            | FastSyncRead { .. }
            | BulkRead { .. }
            | BulkWrite { .. }
            | FastBulkRead { .. } => BROADCAST_ID,
        }
    }

    /// The instruction byte.
    pub fn code(&self) -> u8 {
        use Instruction::*;
        match self {
            Ping { .. } => code::PING,
            Read { .. } => code::READ,
            Write { .. } => code::WRITE,
            RegWrite { .. } => code::REG_WRITE,
            Action { .. } => code::ACTION,
            FactoryReset { .. } => code::FACTORY_RESET,
            Reboot { .. } => code::REBOOT,
            Clear { .. } => code::CLEAR,
            ControlTableBackup { .. } => code::CONTROL_TABLE_BACKUP,
            SyncRead { .. } => code::SYNC_READ,
            SyncWrite { .. } => code::SYNC_WRITE,
            FastSyncRead { .. } => code::FAST_SYNC_READ,
            BulkRead { .. } => code::BULK_READ,
            BulkWrite { .. } => code::BULK_WRITE,
            FastBulkRead { .. } => code::FAST_BULK_READ,
        }
    }

    /// Appends the encoded packet to `out` (nothing on error).
    pub fn encode_into(&self, out: &mut Vec<u8>) -> Result<(), EncodeError> {
        let mut params = Vec::new();
        self.write_params(&mut params)?;
        encode_packet_into(self.id(), self.code(), &params, true, out)
    }

    /// The encoded packet.
    pub fn encode(&self) -> Result<Vec<u8>, EncodeError> {
        let mut out = Vec::new();
        self.encode_into(&mut out)?;
        Ok(out)
    }

    fn write_params(&self, p: &mut Vec<u8>) -> Result<(), EncodeError> {
        use Instruction::*;
        match self {
            Ping { .. } | Action { .. } | Reboot { .. } => {}
            Read {
                address, length, ..
            } => {
                p.extend_from_slice(&address.to_le_bytes());
                p.extend_from_slice(&length.to_le_bytes());
            }
            Write { address, data, .. } | RegWrite { address, data, .. } => {
                p.extend_from_slice(&address.to_le_bytes());
                p.extend_from_slice(data);
            }
            FactoryReset { mode, .. } => p.push(mode.byte()),
            Clear { .. } => p.extend_from_slice(&CLEAR_MULTI_TURN),
            ControlTableBackup { op, .. } => {
                p.push(match op {
                    Backup::Store => 0x01,
                    Backup::Restore => 0x02,
                });
                p.extend_from_slice(&BACKUP_KEY);
            }
            SyncRead {
                address,
                length,
                ids,
            }
            | FastSyncRead {
                address,
                length,
                ids,
            } => {
                non_empty(ids, "Sync Read")?;
                p.extend_from_slice(&address.to_le_bytes());
                p.extend_from_slice(&length.to_le_bytes());
                for &id in ids {
                    device_id(id)?;
                    p.push(id);
                }
            }
            SyncWrite {
                address,
                length,
                data,
            } => {
                non_empty(data, "Sync Write")?;
                p.extend_from_slice(&address.to_le_bytes());
                p.extend_from_slice(&length.to_le_bytes());
                for (id, bytes) in data {
                    device_id(*id)?;
                    if bytes.len() != usize::from(*length) {
                        return Err(EncodeError::DataLength {
                            what: format!("Sync Write data for ID {id}"),
                            expected: usize::from(*length),
                            got: bytes.len(),
                        });
                    }
                    p.push(*id);
                    p.extend_from_slice(bytes);
                }
            }
            BulkRead { items } | FastBulkRead { items } => {
                non_empty(items, "Bulk Read")?;
                for item in items {
                    device_id(item.id)?;
                    p.push(item.id);
                    p.extend_from_slice(&item.address.to_le_bytes());
                    p.extend_from_slice(&item.length.to_le_bytes());
                }
            }
            BulkWrite { items } => {
                non_empty(items, "Bulk Write")?;
                for item in items {
                    device_id(item.id)?;
                    let len = u16::try_from(item.data.len())
                        .map_err(|_| EncodeError::TooLong(item.data.len()))?;
                    p.push(item.id);
                    p.extend_from_slice(&item.address.to_le_bytes());
                    p.extend_from_slice(&len.to_le_bytes());
                    p.extend_from_slice(&item.data);
                }
            }
        }
        Ok(())
    }

    /// Parses a received instruction packet.
    pub fn parse(packet: &Packet) -> Result<Instruction, ParseError> {
        let inst = packet.instruction;
        let p = &packet.body;
        let id = packet.id;
        let bad = |why| ParseError::BadParameters {
            instruction: inst,
            got: p.len(),
            why,
        };
        let word = |i: usize| u16::from_le_bytes([p[i], p[i + 1]]);
        Ok(match inst {
            code::PING => Instruction::Ping { id },
            code::ACTION => Instruction::Action { id },
            code::REBOOT => Instruction::Reboot { id },
            code::READ => {
                if p.len() != 4 {
                    return Err(bad("Read takes address and length"));
                }
                Instruction::Read {
                    id,
                    address: word(0),
                    length: word(2),
                }
            }
            code::WRITE | code::REG_WRITE => {
                if p.len() < 3 {
                    return Err(bad("Write takes an address and at least one data byte"));
                }
                let (address, data) = (word(0), p[2..].to_vec());
                if inst == code::WRITE {
                    Instruction::Write { id, address, data }
                } else {
                    Instruction::RegWrite { id, address, data }
                }
            }
            code::FACTORY_RESET => {
                let mode = match p.as_slice() {
                    [0xFF] => FactoryReset::All,
                    [0x01] => FactoryReset::KeepId,
                    [0x02] => FactoryReset::KeepIdAndBaud,
                    _ => return Err(bad("Factory Reset takes one of 0xFF, 0x01, 0x02")),
                };
                Instruction::FactoryReset { id, mode }
            }
            code::CLEAR => {
                if p.as_slice() != CLEAR_MULTI_TURN {
                    return Err(bad("Clear takes 01 44 58 4C 22"));
                }
                Instruction::Clear { id }
            }
            code::CONTROL_TABLE_BACKUP => {
                let op = match p.as_slice() {
                    [0x01, key @ ..] if key == BACKUP_KEY => Backup::Store,
                    [0x02, key @ ..] if key == BACKUP_KEY => Backup::Restore,
                    _ => return Err(bad("Control Table Backup takes 01|02 43 54 52 4C")),
                };
                Instruction::ControlTableBackup { id, op }
            }
            code::SYNC_READ | code::FAST_SYNC_READ => {
                if p.len() < 5 {
                    return Err(bad("Sync Read takes address, length and IDs"));
                }
                let (address, length, ids) = (word(0), word(2), p[4..].to_vec());
                if inst == code::SYNC_READ {
                    Instruction::SyncRead {
                        address,
                        length,
                        ids,
                    }
                } else {
                    Instruction::FastSyncRead {
                        address,
                        length,
                        ids,
                    }
                }
            }
            code::SYNC_WRITE => {
                if p.len() < 4 {
                    return Err(bad("Sync Write takes address, length and data"));
                }
                let (address, length) = (word(0), word(2));
                let stride = usize::from(length) + 1;
                let rest = &p[4..];
                if length == 0 || rest.is_empty() || !rest.len().is_multiple_of(stride) {
                    return Err(bad(
                        "Sync Write data is not a whole number of (ID, data) records",
                    ));
                }
                let data = rest
                    .chunks(stride)
                    .map(|c| (c[0], c[1..].to_vec()))
                    .collect();
                Instruction::SyncWrite {
                    address,
                    length,
                    data,
                }
            }
            code::BULK_READ | code::FAST_BULK_READ => {
                if p.is_empty() || !p.len().is_multiple_of(5) {
                    return Err(bad(
                        "Bulk Read takes (ID, address, length) records of 5 bytes",
                    ));
                }
                let items = p
                    .chunks(5)
                    .map(|c| BulkReadItem {
                        id: c[0],
                        address: u16::from_le_bytes([c[1], c[2]]),
                        length: u16::from_le_bytes([c[3], c[4]]),
                    })
                    .collect();
                if inst == code::BULK_READ {
                    Instruction::BulkRead { items }
                } else {
                    Instruction::FastBulkRead { items }
                }
            }
            code::BULK_WRITE => {
                let mut items = Vec::new();
                let mut rest = p.as_slice();
                while !rest.is_empty() {
                    if rest.len() < 5 {
                        return Err(bad("Bulk Write record shorter than its 5-byte head"));
                    }
                    let len = usize::from(u16::from_le_bytes([rest[3], rest[4]]));
                    if len == 0 || rest.len() < 5 + len {
                        return Err(bad("Bulk Write record shorter than its length field"));
                    }
                    items.push(BulkWriteItem {
                        id: rest[0],
                        address: u16::from_le_bytes([rest[1], rest[2]]),
                        data: rest[5..5 + len].to_vec(),
                    });
                    rest = &rest[5 + len..];
                }
                if items.is_empty() {
                    return Err(bad("Bulk Write needs at least one record"));
                }
                Instruction::BulkWrite { items }
            }
            other => return Err(ParseError::UnknownInstruction(other)),
        })
    }
}

fn non_empty<T>(items: &[T], what: &'static str) -> Result<(), EncodeError> {
    if items.is_empty() {
        Err(EncodeError::Empty(what))
    } else {
        Ok(())
    }
}

fn device_id(id: u8) -> Result<(), EncodeError> {
    if id <= super::packet::MAX_DEVICE_ID {
        Ok(())
    } else {
        Err(EncodeError::InvalidId(id))
    }
}
