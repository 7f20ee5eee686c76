//! Simulated XM430-W350 servos on one bus, pure: bytes in at a time, replies out with the
//! times they finish arriving. The pty shell ([`pty`]) serves it to real clients.
//!
//! Timing: the line carries 10 bits a byte at the bus baud. A request occupies the line
//! from when it is received (or when the line frees up); each reply starts Return Delay
//! Time (plus any injected delay) after the line is free, and is delivered whole when its
//! last byte would have arrived. In a Sync/Bulk Read the servos answer in list order;
//! a silent servo's slot is skipped (real firmware's behaviour here is unverified).

pub mod cli;
pub mod profile;
pub mod pty;
pub mod script;
pub mod servo;

pub use profile::{Kinematics, Motion, ProfileKind, ProfileSpec};
pub use servo::{Faults, MockServo};

use crate::protocol::status::encode_fast_reply;
use crate::protocol::{
    BROADCAST_ID, BulkReadItem, DecodeError, Decoder, ErrorCode, FactoryReset, FastBlock,
    Instruction, Packet, ParseError, Status, StatusByte, wire_time_s,
};
use crate::xm430;

/// Seconds a byte takes at `baud`.
fn byte_time(baud: u32) -> f64 {
    wire_time_s(1, baud)
}

/// A bus of simulated servos.
#[derive(Debug, Clone)]
pub struct MockBus {
    baud: u32,
    servos: Vec<MockServo>,
    decoder: Decoder,
    line_free_at: f64,
    now_s: f64,
}

/// What a servo does with an instruction addressed to it.
enum Answer {
    /// No reply (broadcast, Status Return Level, or no reply defined).
    Silent,
    /// An ordinary status packet.
    Status(StatusByte, Vec<u8>),
}

impl MockBus {
    /// Servos with `ids`, factory defaults, listening at `baud`.
    pub fn new(ids: &[u8], baud: u32) -> MockBus {
        let code = xm430::code_of_baud(baud).unwrap_or(xm430::BAUD_RATE.default as u8);
        MockBus {
            baud,
            servos: ids
                .iter()
                .map(|&id| MockServo::new(id, code, 0.0))
                .collect(),
            decoder: Decoder::new(),
            line_free_at: 0.0,
            now_s: 0.0,
        }
    }

    pub fn baud(&self) -> u32 {
        self.baud
    }

    /// The IDs of the servos on the bus (as their ID registers say now).
    pub fn ids(&self) -> Vec<u8> {
        self.servos.iter().map(MockServo::id).collect()
    }

    pub fn servo(&self, id: u8) -> Option<&MockServo> {
        self.servos.iter().find(|s| s.id() == id)
    }

    pub fn servo_mut(&mut self, id: u8) -> Option<&mut MockServo> {
        self.servos.iter_mut().find(|s| s.id() == id)
    }

    /// Moves every servo's profile on to `now_s`.
    pub fn advance(&mut self, now_s: f64) {
        self.now_s = now_s;
        for s in &mut self.servos {
            s.advance(now_s);
        }
    }

    /// Feeds bytes the host sent, received at `now_s`; returns the replies as
    /// `(time the last byte arrives, bytes)`, in time order.
    pub fn receive(&mut self, bytes: &[u8], now_s: f64) -> Vec<(f64, Vec<u8>)> {
        let bt = byte_time(self.baud);
        let start = now_s.max(self.line_free_at);
        self.line_free_at = start + bytes.len() as f64 * bt;
        self.decoder.push(bytes);
        let mut out = Vec::new();
        while let Some(item) = self.decoder.next_packet() {
            let t = self.line_free_at;
            self.advance(t.max(self.now_s));
            match item {
                Ok(packet) => self.handle(&packet, t, &mut out),
                Err(DecodeError::BadCrc { id, .. }) if id != BROADCAST_ID => {
                    self.reply_one(
                        id,
                        Answer::Status(StatusByte::new(false, Some(ErrorCode::Crc)), vec![]),
                        &mut out,
                    );
                }
                Err(_) => {}
            }
        }
        out
    }

    fn handle(&mut self, packet: &Packet, t: f64, out: &mut Vec<(f64, Vec<u8>)>) {
        if packet.instruction == crate::protocol::packet::STATUS_INSTRUCTION {
            return; // another device's status packet
        }
        let instruction = match Instruction::parse(packet) {
            Ok(i) => i,
            Err(e) => {
                let code = match e {
                    ParseError::UnknownInstruction(_) => ErrorCode::Instruction,
                    ParseError::BadParameters { .. } => ErrorCode::DataLength,
                };
                if packet.id != BROADCAST_ID {
                    self.reply_one(
                        packet.id,
                        Answer::Status(StatusByte::new(false, Some(code)), vec![]),
                        out,
                    );
                }
                return;
            }
        };
        match instruction {
            Instruction::Ping { id: BROADCAST_ID } => {
                let mut ids = self.listening_ids();
                ids.sort_unstable();
                for id in ids {
                    if let Some(s) = self.servo(id) {
                        let answer = Self::ping_answer(s);
                        self.reply_one(id, answer, out);
                    }
                }
            }
            Instruction::SyncRead {
                address,
                length,
                ids,
            } => {
                for id in ids {
                    let answer = self.read_answer(id, address, length, t);
                    self.reply_one(id, answer, out);
                }
            }
            Instruction::BulkRead { items } => {
                for BulkReadItem {
                    id,
                    address,
                    length,
                } in items
                {
                    let answer = self.read_answer(id, address, length, t);
                    self.reply_one(id, answer, out);
                }
            }
            Instruction::FastSyncRead {
                address,
                length,
                ids,
            } => {
                let items: Vec<_> = ids
                    .into_iter()
                    .map(|id| BulkReadItem {
                        id,
                        address,
                        length,
                    })
                    .collect();
                self.fast_reply(&items, t, out);
            }
            Instruction::FastBulkRead { items } => self.fast_reply(&items, t, out),
            Instruction::SyncWrite { address, data, .. } => {
                for (id, bytes) in data {
                    if let Some(s) = self.listening_mut(id) {
                        let _ = s.write(address, &bytes, t);
                    }
                }
            }
            Instruction::BulkWrite { items } => {
                for item in items {
                    if let Some(s) = self.listening_mut(item.id) {
                        let _ = s.write(item.address, &item.data, t);
                    }
                }
            }
            single => self.handle_single(single, t, out),
        }
    }

    /// Instructions for one ID (or broadcast, then applied to all without replies). The
    /// reply is decided by the Status Return Level in force when the instruction arrived and
    /// carries the ID it was addressed to, even if the instruction changes either.
    fn handle_single(&mut self, instruction: Instruction, t: f64, out: &mut Vec<(f64, Vec<u8>)>) {
        let id = instruction.id();
        let broadcast = id == BROADCAST_ID;
        let targets: Vec<u8> = if broadcast {
            self.listening_ids()
        } else {
            vec![id]
        };
        for target in targets {
            let Some(index) = self.listening_index(target) else {
                continue;
            };
            let s = &mut self.servos[index];
            let acknowledges = !broadcast && s.status_return_level() >= 2;
            let result = match &instruction {
                Instruction::Ping { .. } => {
                    let answer = Self::ping_answer(s);
                    self.reply_at(index, target, answer, out);
                    continue;
                }
                Instruction::Read {
                    address, length, ..
                } => {
                    if !broadcast {
                        let answer = self.read_answer(target, *address, *length, t);
                        self.reply_at(index, target, answer, out);
                    }
                    continue;
                }
                Instruction::FactoryReset { mode, .. } => {
                    let (keep_id, keep_baud) = match mode {
                        FactoryReset::All => (false, false),
                        FactoryReset::KeepId => (true, false),
                        FactoryReset::KeepIdAndBaud => (true, true),
                    };
                    s.factory_reset(keep_id, keep_baud, t);
                    Ok(())
                }
                Instruction::Write { address, data, .. } => s.write(*address, data, t),
                Instruction::RegWrite { address, data, .. } => s.reg_write(*address, data),
                Instruction::Action { .. } => s.action(t),
                Instruction::Reboot { .. } => {
                    s.reboot(t);
                    Ok(())
                }
                Instruction::Clear { .. } => s.clear_multi_turn(t),
                Instruction::ControlTableBackup { op, .. } => {
                    s.backup(*op == crate::protocol::Backup::Restore, t)
                }
                _ => Ok(()),
            };
            if acknowledges {
                let alert = self.servos[index].alert();
                self.reply_at(
                    index,
                    target,
                    Answer::Status(StatusByte::new(alert, result.err()), vec![]),
                    out,
                );
            }
        }
    }

    fn ping_answer(s: &MockServo) -> Answer {
        let mut p = (s.get(&xm430::MODEL) as u16).to_le_bytes().to_vec();
        p.push(xm430::MOCK_FIRMWARE);
        Answer::Status(StatusByte::new(s.alert(), None), p)
    }

    fn read_answer(&mut self, id: u8, address: u16, length: u16, t: f64) -> Answer {
        let Some(s) = self.listening_mut(id) else {
            return Answer::Silent;
        };
        if s.status_return_level() < 1 {
            return Answer::Silent;
        }
        let alert = s.alert();
        match s.read(address, length, t) {
            Ok(data) => Answer::Status(StatusByte::new(alert, None), data),
            Err(code) => Answer::Status(StatusByte::new(alert, Some(code)), vec![]),
        }
    }

    fn listening_ids(&self) -> Vec<u8> {
        self.servos
            .iter()
            .filter(|s| hears(self.baud, s))
            .map(MockServo::id)
            .collect()
    }

    fn listening_mut(&mut self, id: u8) -> Option<&mut MockServo> {
        let index = self.listening_index(id)?;
        Some(&mut self.servos[index])
    }

    fn listening_index(&self, id: u8) -> Option<usize> {
        self.servos
            .iter()
            .position(|s| s.id() == id && hears(self.baud, s))
    }

    /// Schedules servo `id`'s reply after the line frees up, applying its faults.
    fn reply_one(&mut self, id: u8, answer: Answer, out: &mut Vec<(f64, Vec<u8>)>) {
        if let Some(index) = self.listening_index(id) {
            self.reply_at(index, id, answer, out);
        }
    }

    /// Schedules a reply from the servo at `index`, with `id` in its header.
    fn reply_at(&mut self, index: usize, id: u8, answer: Answer, out: &mut Vec<(f64, Vec<u8>)>) {
        let Answer::Status(error, params) = answer else {
            return;
        };
        let bt = byte_time(self.baud);
        let s = &mut self.servos[index];
        let delay = s.return_delay_s() + s.faults.extra_delay_s;
        let mut bytes = Vec::new();
        if (Status { id, error, params })
            .encode_into(&mut bytes)
            .is_err()
        {
            return;
        }
        let corrupt = take(&mut s.faults.corrupt_replies);
        let dropped = take(&mut s.faults.drop_replies);
        let start = self.line_free_at + delay;
        let end = start + bytes.len() as f64 * bt;
        self.line_free_at = end;
        if dropped {
            return;
        }
        if corrupt {
            flip_a_bit(&mut bytes);
        }
        out.push((end, bytes));
    }

    /// The combined reply of Fast Sync/Bulk Read: each servo appends its block in turn; a
    /// servo that cannot answer cuts the packet short there (the host times out and keeps
    /// the blocks whose running CRCs check).
    fn fast_reply(&mut self, items: &[BulkReadItem], t: f64, out: &mut Vec<(f64, Vec<u8>)>) {
        let mut blocks = Vec::new();
        let mut cut = None;
        let mut corrupt_at = None;
        let mut delay = 0.0;
        for (k, item) in items.iter().enumerate() {
            let answer = self.read_answer(item.id, item.address, item.length, t);
            let Some(s) = self
                .listening_mut(item.id)
                .filter(|s| !s.faults.no_fast_read)
            else {
                cut = Some(k);
                break;
            };
            if k == 0 {
                delay = s.return_delay_s();
            }
            delay += s.faults.extra_delay_s;
            let dropped = take(&mut s.faults.drop_replies);
            let (error, mut data) = match answer {
                Answer::Status(error, data) if !dropped => (error, data),
                _ => {
                    cut = Some(k);
                    break;
                }
            };
            if take(&mut s.faults.corrupt_replies) && corrupt_at.is_none() {
                corrupt_at = Some(k);
            }
            data.resize(usize::from(item.length), 0); // an error reply keeps the layout
            blocks.push(FastBlock {
                error,
                id: item.id,
                data,
            });
        }
        let Ok(mut bytes) = encode_fast_reply_sized(&blocks, items) else {
            return;
        };
        if let Some(k) = cut {
            // Everything after servo k's block would have been its and later servos'.
            let keep: usize = 8 + items[..k]
                .iter()
                .map(|i| usize::from(i.length) + 4)
                .sum::<usize>();
            bytes.truncate(keep);
        }
        if let Some(k) = corrupt_at {
            let offset: usize = 8
                + items[..k]
                    .iter()
                    .map(|i| usize::from(i.length) + 4)
                    .sum::<usize>()
                + 2;
            if let Some(b) = bytes.get_mut(offset) {
                *b ^= 0x01;
            }
        }
        if bytes.len() <= 8 {
            return;
        }
        let start = self.line_free_at + delay;
        let end = start + bytes.len() as f64 * byte_time(self.baud);
        self.line_free_at = end;
        out.push((end, bytes));
    }
}

/// The Fast reply whose LEN covers every requested block (the first servo writes the
/// header for all of them), with the blocks present.
fn encode_fast_reply_sized(
    blocks: &[FastBlock],
    items: &[BulkReadItem],
) -> Result<Vec<u8>, crate::protocol::EncodeError> {
    let mut full = blocks.to_vec();
    for item in &items[blocks.len()..] {
        full.push(FastBlock {
            error: StatusByte(0),
            id: item.id,
            data: vec![0; usize::from(item.length)],
        });
    }
    encode_fast_reply(&full)
}

/// A servo hears the bus if it is plugged in and set to the bus's baud (any, at a baud
/// the XM430 cannot select).
fn hears(baud: u32, s: &MockServo) -> bool {
    !s.faults.disconnected && xm430::code_of_baud(baud).is_none_or(|code| code == s.baud_code())
}

/// Decrements a fault counter; true if it was armed.
fn take(counter: &mut u32) -> bool {
    if *counter > 0 {
        *counter -= 1;
        true
    } else {
        false
    }
}

/// Corrupts a packet the way line noise does: one bit of the last parameter (or error) byte.
fn flip_a_bit(bytes: &mut [u8]) {
    let i = bytes
        .len()
        .saturating_sub(3)
        .max(8)
        .min(bytes.len().saturating_sub(1));
    bytes[i] ^= 0x10;
}

#[cfg(test)]
mod tests;
