//! Sans-IO transactions: for a request, the replies it should get, how long to wait for
//! them at the bus's baud, and each servo's outcome from the bytes that did arrive. A
//! transaction owns its decoder and the bytes it was given (like rustls's `read_tls`): a
//! driver writes [`Transaction::request`], feeds whatever it reads to
//! [`Transaction::on_bytes`] until [`Transaction::is_complete`] or the timeout, then takes
//! [`Transaction::finish`].
//!
//! Replies are matched by ID, not by position: a servo that stays silent or answers
//! garbage gets its own error and never takes another servo's reply (the defect of
//! `dynamixel2`'s `sync_read`).

use crate::protocol::packet::OVERHEAD;
use crate::protocol::{
    BROADCAST_ID, DecodeError, Decoder, EncodeError, ErrorCode, Instruction, Packet, Status,
    split_fast_reply, verified_fast_blocks, wire_time_s,
};
use thiserror::Error;

/// Bytes of an ordinary status packet around its data: header, ID, LEN, INST, ERR, CRC.
const STATUS_OVERHEAD: usize = OVERHEAD + 1;

/// What the wait for replies is computed from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timing {
    /// The bus baud rate.
    pub baud: u32,
    /// The servos' Return Delay Time (factory default 500 µs; `aadc servo setup` sets 0).
    pub return_delay_s: f64,
    /// Added to every wait: USB latency, OS scheduling (FTDI's latency timer adds up to
    /// its setting, 16 ms by default, 1 ms when set up).
    pub margin_s: f64,
    /// The servos' Status Return Level: 2 all replies, 1 reads and Ping, 0 Ping only.
    pub status_return_level: u8,
}

impl Timing {
    /// Factory-default servos at `baud`, 10 ms margin.
    pub fn new(baud: u32) -> Timing {
        Timing {
            baud,
            return_delay_s: 500e-6,
            margin_s: 0.010,
            status_return_level: 2,
        }
    }

    fn reply_s(&self, data_len: usize) -> f64 {
        // Stuffing can add a byte per three of data.
        self.return_delay_s + wire_time_s(STATUS_OVERHEAD + data_len + data_len / 3, self.baud)
    }
}

/// A servo's successful reply.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Reply {
    pub id: u8,
    /// The alert bit: a hardware error stands (read Hardware Error Status).
    pub alert: bool,
    pub data: Vec<u8>,
}

/// Why one servo's part of a transaction failed.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum ServoError {
    #[error("no reply before the timeout")]
    Timeout,
    #[error("corrupt reply: {0}")]
    Corrupt(DecodeError),
    #[error("the servo refused: {code}{}", if *.alert { " (alert bit set: hardware error)" } else { "" })]
    Refused { code: ErrorCode, alert: bool },
    #[error("reply has {got} data bytes, {expected} expected")]
    Length { expected: usize, got: usize },
    #[error("its block of the Fast reply is corrupt")]
    CorruptFastBlock,
}

/// Each servo's outcome, in request order.
pub type Outcomes = Vec<(u8, Result<Reply, ServoError>)>;

/// One servo's expected reply and, once known, its outcome.
#[derive(Debug, Clone)]
struct Slot {
    id: u8,
    data_len: usize,
    outcome: Option<Result<Reply, ServoError>>,
}

#[derive(Debug, Clone)]
enum Expect {
    /// Ordinary status packets from these IDs, with these data lengths.
    Each,
    /// One combined Fast reply with these blocks.
    Fast,
    /// Broadcast Ping: any device may answer.
    Anyone,
}

/// One request and the replies it is waiting for.
#[derive(Debug, Clone)]
pub struct Transaction {
    request: Vec<u8>,
    expect: Expect,
    slots: Vec<Slot>,
    timeout_s: f64,
    decoder: Decoder,
    /// Every byte given to [`Transaction::on_bytes`], from which a cut-short or partly
    /// corrupt Fast reply is salvaged at the end.
    received: Vec<u8>,
}

impl Transaction {
    /// Encodes `instruction` and works out the replies and the wait.
    pub fn new(instruction: &Instruction, timing: &Timing) -> Result<Transaction, EncodeError> {
        let request = instruction.encode()?;
        let level = timing.status_return_level;
        let id = instruction.id();
        let mut expect = Expect::Each;
        let slots: Vec<(u8, usize)> = match instruction {
            Instruction::Ping { id: BROADCAST_ID } => {
                expect = Expect::Anyone;
                vec![]
            }
            Instruction::Ping { id } => vec![(*id, 3)],
            Instruction::Read { .. }
            | Instruction::Write { .. }
            | Instruction::RegWrite { .. }
            | Instruction::Action { .. }
            | Instruction::Reboot { .. }
            | Instruction::FactoryReset { .. }
            | Instruction::Clear { .. }
            | Instruction::ControlTableBackup { .. }
                if id == BROADCAST_ID =>
            {
                vec![]
            }
            Instruction::Read { id, length, .. } if level >= 1 => vec![(*id, usize::from(*length))],
            Instruction::SyncRead { length, ids, .. } if level >= 1 => {
                ids.iter().map(|&i| (i, usize::from(*length))).collect()
            }
            Instruction::BulkRead { items } if level >= 1 => items
                .iter()
                .map(|i| (i.id, usize::from(i.length)))
                .collect(),
            Instruction::FastSyncRead { length, ids, .. } if level >= 1 => {
                expect = Expect::Fast;
                ids.iter().map(|&i| (i, usize::from(*length))).collect()
            }
            Instruction::FastBulkRead { items } if level >= 1 => {
                expect = Expect::Fast;
                items
                    .iter()
                    .map(|i| (i.id, usize::from(i.length)))
                    .collect()
            }
            Instruction::Write { id, .. }
            | Instruction::RegWrite { id, .. }
            | Instruction::Action { id }
            | Instruction::Reboot { id }
            | Instruction::FactoryReset { id, .. }
            | Instruction::Clear { id }
            | Instruction::ControlTableBackup { id, .. }
                if level >= 2 =>
            {
                vec![(*id, 0)]
            }
            _ => vec![],
        };
        let replies_s: f64 = match expect {
            Expect::Each => slots.iter().map(|&(_, len)| timing.reply_s(len)).sum(),
            Expect::Fast => {
                let bytes: usize = 8 + slots.iter().map(|&(_, len)| len + 4).sum::<usize>();
                slots.len() as f64 * timing.return_delay_s + wire_time_s(bytes, timing.baud)
            }
            Expect::Anyone => f64::from(crate::protocol::MAX_DEVICE_ID + 1) * timing.reply_s(3),
        };
        let timeout_s = wire_time_s(request.len(), timing.baud) + replies_s + timing.margin_s;
        let slots = slots
            .into_iter()
            .map(|(id, data_len)| Slot {
                id,
                data_len,
                outcome: None,
            })
            .collect();
        Ok(Transaction {
            request,
            expect,
            slots,
            timeout_s,
            decoder: Decoder::new(),
            received: Vec::new(),
        })
    }

    /// The bytes to send.
    pub fn request(&self) -> &[u8] {
        &self.request
    }

    /// How long to wait for every reply, from when the request starts going out.
    pub fn timeout_s(&self) -> f64 {
        self.timeout_s
    }

    /// True once no more replies are expected (a broadcast Ping waits for the timeout).
    pub fn is_complete(&self) -> bool {
        !matches!(self.expect, Expect::Anyone) && self.slots.iter().all(|s| s.outcome.is_some())
    }

    /// Bytes read from the bus since the request went out, in any pieces.
    pub fn on_bytes(&mut self, bytes: &[u8]) {
        self.received.extend_from_slice(bytes);
        self.decoder.push(bytes);
        while let Some(item) = self.decoder.next_packet() {
            self.on_packet(item);
        }
    }

    fn on_packet(&mut self, item: Result<Packet, DecodeError>) {
        match item {
            Ok(packet) => match self.expect {
                Expect::Fast => self.on_fast_packet(&packet),
                Expect::Each | Expect::Anyone => self.on_status_packet(packet),
            },
            Err(e) => {
                // A broken packet is charged to the servo it claims to be from, if that
                // servo still owes a reply; otherwise it is noise.
                if let Some(slot) = e.claimed_id().and_then(|id| self.open_slot(id)) {
                    slot.outcome = Some(Err(ServoError::Corrupt(e)));
                }
            }
        }
    }

    fn open_slot(&mut self, id: u8) -> Option<&mut Slot> {
        self.slots
            .iter_mut()
            .find(|s| s.id == id && s.outcome.is_none())
    }

    fn on_status_packet(&mut self, packet: Packet) {
        let Ok(status) = Status::from_packet(packet) else {
            return;
        }; // e.g. an echo
        if matches!(self.expect, Expect::Anyone) {
            if status.id != BROADCAST_ID && !self.slots.iter().any(|s| s.id == status.id) {
                let len = status.params.len();
                self.slots.push(Slot {
                    id: status.id,
                    data_len: 3,
                    outcome: None,
                });
                let slot = self.slots.last_mut().map(|s| &mut s.outcome);
                if let Some(slot) = slot {
                    *slot = Some(outcome(status, 3, len));
                }
            }
            return;
        }
        let id = status.id;
        let Some(slot) = self.open_slot(id) else {
            return;
        }; // unexpected or duplicate
        let expected = slot.data_len;
        let got = status.params.len();
        slot.outcome = Some(outcome(status, expected, got));
    }

    fn on_fast_packet(&mut self, packet: &Packet) {
        if packet.id != BROADCAST_ID {
            return;
        }
        let lengths: Vec<usize> = self.slots.iter().map(|s| s.data_len).collect();
        let Ok(blocks) = split_fast_reply(packet, &lengths) else {
            return;
        }; // salvaged at finish
        for (slot, block) in self.slots.iter_mut().zip(blocks) {
            if slot.outcome.is_some() {
                continue;
            }
            slot.outcome = Some(if block.id != slot.id {
                Err(ServoError::CorruptFastBlock)
            } else {
                let status = Status {
                    id: block.id,
                    error: block.error,
                    params: block.data,
                };
                outcome(status, slot.data_len, slot.data_len)
            });
        }
    }

    /// Ends the transaction (complete or timed out): each servo's outcome, in request order.
    pub fn finish(mut self) -> Outcomes {
        if matches!(self.expect, Expect::Fast) && !self.is_complete() {
            let received = std::mem::take(&mut self.received);
            self.salvage_fast(&received);
        }
        self.slots
            .into_iter()
            .map(|s| (s.id, s.outcome.unwrap_or(Err(ServoError::Timeout))))
            .collect()
    }

    fn salvage_fast(&mut self, received: &[u8]) {
        let lengths: Vec<usize> = self.slots.iter().map(|s| s.data_len).collect();
        let header = [0xFF, 0xFF, 0xFD, 0x00, BROADCAST_ID];
        let Some(start) = received.windows(5).position(|w| w == header) else {
            return;
        };
        let raw = &received[start..];
        let blocks = verified_fast_blocks(raw, &lengths);
        let mut end = 8;
        for (k, slot) in self.slots.iter_mut().enumerate() {
            end += slot.data_len + 4;
            if slot.outcome.is_some() {
                continue;
            }
            slot.outcome = Some(match blocks.get(k) {
                Some(b) if b.id == slot.id => {
                    let status = Status {
                        id: b.id,
                        error: b.error,
                        params: b.data.clone(),
                    };
                    outcome(status, slot.data_len, slot.data_len)
                }
                Some(_) => Err(ServoError::CorruptFastBlock),
                None if raw.len() >= end => Err(ServoError::CorruptFastBlock),
                None => Err(ServoError::Timeout),
            });
        }
    }
}

fn outcome(status: Status, expected: usize, got: usize) -> Result<Reply, ServoError> {
    let alert = status.error.alert();
    if let Some(code) = status.error.code() {
        return Err(ServoError::Refused { code, alert });
    }
    if got != expected {
        return Err(ServoError::Length { expected, got });
    }
    Ok(Reply {
        id: status.id,
        alert,
        data: status.params,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mock::MockBus;

    /// Runs a transaction against a mock bus in virtual time, as a client would.
    fn run(bus: &mut MockBus, instruction: &Instruction, timing: &Timing) -> Outcomes {
        run_at(bus, instruction, timing, 10.0)
    }

    /// The same, sending at `t`.
    fn run_at(bus: &mut MockBus, instruction: &Instruction, timing: &Timing, t: f64) -> Outcomes {
        let mut tx = Transaction::new(instruction, timing).unwrap();
        let deadline = t + tx.timeout_s();
        let replies = bus.receive(tx.request(), t);
        for (t, bytes) in replies {
            assert!(t <= deadline, "reply at {t} after the deadline {deadline}");
            tx.on_bytes(&bytes);
        }
        tx.finish()
    }

    fn position(raw: i32) -> Vec<u8> {
        raw.to_le_bytes().to_vec()
    }

    #[test]
    fn timeout_is_wire_time_plus_delays_plus_margin() {
        let t = Timing {
            baud: 1_000_000,
            return_delay_s: 0.0,
            margin_s: 0.001,
            status_return_level: 2,
        };
        let tx = Transaction::new(
            &Instruction::Read {
                id: 1,
                address: 132,
                length: 4,
            },
            &t,
        )
        .unwrap();
        // 14-byte request, 15-byte reply (+1 for possible stuffing), 10 µs a byte.
        assert!(
            (tx.timeout_s() - (14e-5 + 16e-5 + 0.001)).abs() < 1e-12,
            "{}",
            tx.timeout_s()
        );
    }

    #[test]
    fn silent_and_corrupt_servos_do_not_swallow_the_others() {
        let mut bus = MockBus::new(&[11, 12, 14], 1_000_000);
        bus.servo_mut(12).unwrap().faults.corrupt_replies = 1;
        let ids = vec![11, 12, 7, 14];
        let out = run(
            &mut bus,
            &Instruction::SyncRead {
                address: 132,
                length: 4,
                ids,
            },
            &Timing::new(1_000_000),
        );
        assert_eq!(
            out[0],
            (
                11,
                Ok(Reply {
                    id: 11,
                    alert: false,
                    data: position(2048)
                })
            )
        );
        assert!(matches!(
            out[1],
            (
                12,
                Err(ServoError::Corrupt(DecodeError::BadCrc { id: 12, .. }))
            )
        ));
        assert_eq!(out[2], (7, Err(ServoError::Timeout)));
        assert_eq!(
            out[3],
            (
                14,
                Ok(Reply {
                    id: 14,
                    alert: false,
                    data: position(2048)
                })
            )
        );
    }

    #[test]
    fn fast_sync_read_salvages_the_blocks_before_a_silent_servo() {
        let mut bus = MockBus::new(&[11, 12, 13, 14], 1_000_000);
        bus.servo_mut(13).unwrap().faults.drop_replies = 1;
        let req = Instruction::FastSyncRead {
            address: 132,
            length: 4,
            ids: vec![11, 12, 13, 14],
        };
        let out = run(&mut bus, &req, &Timing::new(1_000_000));
        assert!(out[0].1.is_ok() && out[1].1.is_ok());
        assert_eq!(out[2].1, Err(ServoError::Timeout));
        assert_eq!(out[3].1, Err(ServoError::Timeout));
        let out = run(&mut bus, &req, &Timing::new(1_000_000));
        assert!(out.iter().all(|(_, r)| r.is_ok()), "{out:?}");
        bus.servo_mut(12).unwrap().faults.corrupt_replies = 1;
        let out = run(&mut bus, &req, &Timing::new(1_000_000));
        assert!(out[0].1.is_ok());
        assert_eq!(out[1].1, Err(ServoError::CorruptFastBlock));
    }

    #[test]
    fn refusals_carry_the_code_and_the_alert_bit() {
        let mut bus = MockBus::new(&[3], 1_000_000);
        let timing = Timing::new(1_000_000);
        run(
            &mut bus,
            &Instruction::Write {
                id: 3,
                address: 64,
                data: vec![1],
            },
            &timing,
        );
        bus.servo_mut(3)
            .unwrap()
            .inject_hardware_error(crate::xm430::hardware_error::INPUT_VOLTAGE); // not a Shutdown bit: torque stays on
        let out = run(
            &mut bus,
            &Instruction::Write {
                id: 3,
                address: 11,
                data: vec![1],
            },
            &timing,
        );
        assert_eq!(
            out[0].1,
            Err(ServoError::Refused {
                code: ErrorCode::Access,
                alert: true
            })
        );
        let out = run(
            &mut bus,
            &Instruction::Read {
                id: 3,
                address: 132,
                length: 4,
            },
            &timing,
        );
        assert!(out[0].1.as_ref().unwrap().alert);
    }

    #[test]
    fn broadcast_ping_collects_everyone_and_writes_to_broadcast_expect_nothing() {
        let mut bus = MockBus::new(&[13, 11], 1_000_000);
        let out = run(
            &mut bus,
            &Instruction::Ping { id: BROADCAST_ID },
            &Timing::new(1_000_000),
        );
        let ids: Vec<u8> = out.iter().map(|o| o.0).collect();
        assert_eq!(ids, [11, 13]);
        let tx = Transaction::new(
            &Instruction::Write {
                id: BROADCAST_ID,
                address: 65,
                data: vec![1],
            },
            &Timing::new(1_000_000),
        )
        .unwrap();
        assert!(tx.is_complete());
        let quiet = Timing {
            status_return_level: 1,
            ..Timing::new(1_000_000)
        };
        assert!(
            Transaction::new(
                &Instruction::Write {
                    id: 1,
                    address: 65,
                    data: vec![1]
                },
                &quiet
            )
            .unwrap()
            .is_complete()
        );
        assert!(
            !Transaction::new(
                &Instruction::Read {
                    id: 1,
                    address: 65,
                    length: 1
                },
                &quiet
            )
            .unwrap()
            .is_complete()
        );
    }

    #[test]
    fn replies_from_unexpected_ids_and_duplicates_are_ignored() {
        let timing = Timing::new(1_000_000);
        let req = Instruction::SyncRead {
            address: 132,
            length: 4,
            ids: vec![11, 12],
        };
        let mut tx = Transaction::new(&req, &timing).unwrap();
        let status = |id: u8, v: u8| {
            let mut b = Vec::new();
            Status {
                id,
                error: crate::protocol::StatusByte(0),
                params: vec![v, 0, 0, 0],
            }
            .encode_into(&mut b)
            .unwrap();
            b
        };
        for (id, v) in [(99, 1), (11, 2), (11, 3), (12, 4)] {
            tx.on_bytes(&status(id, v));
        }
        assert!(tx.is_complete());
        let out = tx.finish();
        assert_eq!(
            out.iter()
                .map(|o| (o.0, o.1.as_ref().unwrap().data[0]))
                .collect::<Vec<_>>(),
            [(11, 2), (12, 4)]
        );
    }

    #[test]
    fn a_healthy_bus_always_answers_within_the_computed_wait_even_without_margin() {
        for baud in [57_600, 1_000_000, 4_000_000] {
            for rdt in [0u8, 1, 50, 250] {
                let mut bus = MockBus::new(&[1, 2, 3, 4, 5], baud);
                for id in 1..=5 {
                    bus.servo_mut(id)
                        .unwrap()
                        .write(crate::xm430::RETURN_DELAY_TIME.address, &[rdt], 0.0)
                        .unwrap();
                }
                let timing = Timing {
                    baud,
                    return_delay_s: f64::from(rdt) * 2e-6,
                    margin_s: 0.0,
                    status_return_level: 2,
                };
                let requests = [
                    Instruction::Ping { id: 3 },
                    Instruction::Read {
                        id: 2,
                        address: 0,
                        length: 148,
                    },
                    Instruction::SyncRead {
                        address: 132,
                        length: 4,
                        ids: vec![1, 2, 3, 4, 5],
                    },
                    Instruction::FastSyncRead {
                        address: 126,
                        length: 10,
                        ids: vec![5, 4, 3, 2, 1],
                    },
                    Instruction::Write {
                        id: 4,
                        address: 65,
                        data: vec![1],
                    },
                ];
                for (k, req) in requests.iter().enumerate() {
                    // `run_at` asserts each reply lands before the deadline.
                    let out = run_at(&mut bus, req, &timing, 10.0 + k as f64);
                    assert!(
                        out.iter().all(|(_, r)| r.is_ok()),
                        "{baud} baud, RDT {rdt}, {req:?}: {out:?}"
                    );
                }
            }
        }
    }
}
