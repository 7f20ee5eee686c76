//! The control loop's servo bus, without I/O: the core's [`ServoRequest`]s in, bytes to write
//! and each read's outcome out, one instruction with replies on the bus at a time.
//!
//! The [`super::Daemon`] feeds it what arrived on the port and polls it on every wake-up,
//! so a reply is taken at the next wake-up (the next sample, a cycle later at most) rather
//! than waking the daemon by itself: at 200 Hz such wake-ups would be a third of the daemon's CPU time. The
//! positions still reach the core before the cycle that uses them. A cycle's goals go out at
//! once, before its read, and never wait for a read in flight once that read's replies are
//! off the bus by its timing (the host may see them later: a loaded machine, USB latency);
//! only the next instruction with replies waits for them. Requests that queue while the bus
//! is busy coalesce: the newest goals go out, one read answers every read, and gripper writes
//! keep their order.

use std::collections::VecDeque;

use dynamixel::client::ClientError;
use dynamixel::protocol::Instruction;
use dynamixel::transaction::{Outcomes, ServoError, Timing, Transaction};
use dynamixel::xm430;

use crate::core::{
    RegisterWrite, ServoFailure, ServoHealth, ServoHealthReadings, ServoReading, ServoReadings,
    ServoRequest,
};

/// Appends a Sync Write of `register` (each servo its own value) to `out`; one that cannot be
/// encoded is logged and left out.
fn append_sync_write(
    register: &xm430::Register,
    values: impl IntoIterator<Item = (u8, i64)>,
    out: &mut Vec<u8>,
) {
    let write = Instruction::SyncWrite {
        address: register.address,
        length: u16::from(register.size),
        data: values
            .into_iter()
            .map(|(id, v)| (id, register.encode(v)))
            .collect(),
    };
    if let Err(e) = write.encode_into(out) {
        tracing::error!("{} Sync Write: {e}", register.name);
    }
}

/// What one read takes from each servo: Present Velocity (128, 4 B) and Present Position
/// (132, 4 B), adjacent in the XM430's table, so one 8-byte block. The core uses the velocity
/// for the arm's angular momentum (its reaction torque on the body).
const READ_BLOCK: (u16, u16) = {
    let (v, p) = (&xm430::PRESENT_VELOCITY, &xm430::PRESENT_POSITION);
    assert!(v.address + v.size as u16 == p.address);
    (v.address, (v.size + p.size) as u16)
};

/// What a health read takes from each servo: Shutdown (63) through Hardware Error Status (70),
/// one 8-byte block, for [`crate::core::servo_health`]. The two bytes between LED and Status
/// Return Level (66-67) are not defined: the servos tried so far read them as 0, but ROBOTIS's
/// e-manual lists "reading an address that has not been defined" under the Access error, so a
/// servo may refuse the block ([`HealthForm`]).
const HEALTH_BLOCK: (u16, u16) = {
    let (first, last) = (&xm430::SHUTDOWN, &xm430::HARDWARE_ERROR_STATUS);
    (
        first.address,
        last.address + last.size as u16 - first.address,
    )
};

/// The reads of [`HealthForm::Apart`]: Torque Enable, then Hardware Error Status.
const APART_READS: [(u16, u16); 2] = [
    (
        xm430::TORQUE_ENABLE.address,
        xm430::TORQUE_ENABLE.size as u16,
    ),
    (
        xm430::HARDWARE_ERROR_STATUS.address,
        xm430::HARDWARE_ERROR_STATUS.size as u16,
    ),
];

/// How the health registers are read, as start-up found the servos answer
/// ([`crate::shell::servo::start_up`] probes the block).
///
/// Bus time of one health read of four servos at 1 Mbaud (10 bits a byte, the
/// [`Timing`] model, Return Delay Time 0), measured by this module's tests: the block by
/// Fast Sync Read is 18 + 56 bytes, 0.74 ms (by Sync Read 18 + 76, 0.94 ms); apart, two Fast
/// Sync Reads of one byte are 2 × (18 + 28) bytes, 0.92 ms (by Sync Read 2 × (18 + 48),
/// 1.32 ms), and one more turn of the bus (a USB frame's latency on a real adapter). Both fit
/// the gap after a cycle's position read at 200 Hz; at [`HEALTH_READ_PERIOD_S`] the form
/// apart takes 0.9 % of the bus.
///
/// [`HEALTH_READ_PERIOD_S`]: crate::core::servo_health::HEALTH_READ_PERIOD_S
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum HealthForm {
    /// Shutdown through Hardware Error Status in one read ([`HEALTH_BLOCK`]), the gap at
    /// 66-67 included.
    Block,
    /// For servos that refuse the block: Torque Enable, then Hardware Error Status, two reads
    /// without the gap; Shutdown (EEPROM, locked while the torque is on) as start-up read it
    /// from each servo, `(id, Shutdown)`.
    Apart { shutdown: Vec<(u8, u8)> },
}

impl HealthForm {
    /// The blocks `(address, length)` one health read reads from each servo, in order.
    fn reads(&self) -> &'static [(u16, u16)] {
        match self {
            HealthForm::Block => std::slice::from_ref(&HEALTH_BLOCK),
            HealthForm::Apart { .. } => &APART_READS,
        }
    }

    /// Servo `id`'s [`ServoHealth`] from its data of every read, one after another.
    fn decode(&self, id: u8, data: &[u8]) -> Option<ServoHealth> {
        let want: u16 = self.reads().iter().map(|(_, len)| len).sum();
        if data.len() != usize::from(want) {
            return None;
        }
        match self {
            HealthForm::Block => {
                let byte = |r: &xm430::Register| data[usize::from(r.address - HEALTH_BLOCK.0)];
                Some(ServoHealth {
                    shutdown: byte(&xm430::SHUTDOWN),
                    torque_enabled: byte(&xm430::TORQUE_ENABLE) != 0,
                    hardware_error: byte(&xm430::HARDWARE_ERROR_STATUS),
                })
            }
            HealthForm::Apart { shutdown } => Some(ServoHealth {
                shutdown: shutdown.iter().find(|(i, _)| *i == id)?.1,
                torque_enabled: data[0] != 0,
                hardware_error: data[1],
            }),
        }
    }

    /// The instructions that read `ids` this form, in order.
    pub fn instructions(&self, mode: ReadMode, ids: &[u8]) -> Vec<Instruction> {
        self.reads()
            .iter()
            .map(|&block| mode.block_instruction(block, ids))
            .collect()
    }
}

/// How start-up found the servos answer: the position reads' mode and the health reads' form.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReadForms {
    pub positions: ReadMode,
    pub health: HealthForm,
}

impl ReadForms {
    /// Fast Sync Read and the health block: what firmware v45 or later answers, and what a
    /// driver without real servos (the simulation) uses.
    pub const FAST_BLOCK: ReadForms = ReadForms {
        positions: ReadMode::Fast,
        health: HealthForm::Block,
    };
}

impl std::fmt::Display for ReadForms {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let health = match self.health {
            HealthForm::Block => "the health registers in one block",
            HealthForm::Apart { .. } => "the health registers apart",
        };
        write!(f, "{:?} Sync Read, {health}", self.positions)
    }
}

/// Velocity and position from one servo's [`READ_BLOCK`] reply.
fn decode_block(data: &[u8]) -> Option<(i32, i32)> {
    let (v, p) = (&xm430::PRESENT_VELOCITY, &xm430::PRESENT_POSITION);
    if data.len() != usize::from(READ_BLOCK.1) {
        return None;
    }
    let (vel, pos) = data.split_at(usize::from(v.size));
    Some((v.decode(vel)? as i32, p.decode(pos)? as i32))
}

/// How present positions are read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReadMode {
    /// One Fast Sync Read (a single combined reply).
    Fast,
    /// Ordinary Sync Read, for servos (older firmware) that do not answer Fast Sync Read.
    Plain,
}

impl ReadMode {
    /// The instruction that reads Present Velocity and Position of `ids` this way.
    pub fn instruction(self, ids: &[u8]) -> Instruction {
        self.block_instruction(READ_BLOCK, ids)
    }

    /// The instruction that reads `length` bytes from `address` of each of `ids` this way.
    fn block_instruction(self, (address, length): (u16, u16), ids: &[u8]) -> Instruction {
        let ids = ids.to_vec();
        match self {
            ReadMode::Fast => Instruction::FastSyncRead {
                address,
                length,
                ids,
            },
            ReadMode::Plain => Instruction::SyncRead {
                address,
                length,
                ids,
            },
        }
    }
}

/// What came of an instruction.
#[derive(Debug, Clone, PartialEq)]
pub enum BusEvent {
    /// The outcome of a position read, for [`crate::core::Core::handle_servo_readings`].
    Readings(ServoReadings),
    /// The outcome of a health read, for [`crate::core::Core::handle_servo_health`].
    Health(ServoHealthReadings),
    /// A gripper write that was not acknowledged.
    GripperFailed { id: u8, error: String },
}

enum Expecting {
    Positions(Vec<u8>),
    Health(HealthRead),
    Gripper(u8),
}

struct InFlight {
    tx: Transaction,
    /// When the wait for its replies ends.
    deadline_s: f64,
    /// When its replies are off the bus if the servos answer as timed (the margin for a late
    /// host is the deadline's, not the bus's): writes without replies may go out from then.
    quiet_s: f64,
    /// A wake-up at or after `quiet_s` has come with the replies not all in: a health read
    /// waiting behind it next wakes the driver at the deadline, not again and again.
    quiet_passed: bool,
    expecting: Expecting,
}

/// A queued [`ServoRequest::ReadHealth`], or one part way through its reads.
struct HealthRead {
    ids: Vec<u8>,
    /// It (and each further read of it) starts only if answered by then by its timing.
    by_s: f64,
    /// Each read's time from its start to its replies off the bus, by its timing, and the
    /// guard after them.
    read_busy_s: Vec<f64>,
    /// The reads of [`HealthForm::reads`] done.
    done: usize,
    /// Each servo's data of the reads done, one after another, or its first failure.
    data: Vec<(u8, Result<Vec<u8>, ServoFailure>)>,
}

impl HealthRead {
    /// From the start of its next read to the replies of its last off the bus.
    fn busy_s(&self) -> f64 {
        self.read_busy_s[self.done..].iter().sum()
    }
}

/// Added to the replies' wire time before a write goes out behind them: the request may
/// reach the bus up to a USB frame (1 ms) after it was written, and the write after it
/// must not overtake the replies on a half-duplex bus.
pub const BUS_QUIET_GUARD_S: f64 = 0.001;

/// The bus schedule of the control loop.
pub struct ServoPipeline {
    timing: Timing,
    mode: ReadMode,
    health_form: HealthForm,
    goals: Option<Vec<(u8, i32)>>,
    /// Sync Writes that go out before the next goals (a restore after a servo fault).
    restore: Vec<RegisterWrite>,
    read: Option<Vec<u8>>,
    /// A health read, after the position read and only while it can be answered before the
    /// next cycle's read is due: it never holds a cycle's positions back.
    health: Option<HealthRead>,
    gripper: VecDeque<(u8, i32)>,
    in_flight: Option<InFlight>,
    /// The last instruction ended without all its replies, so late ones may still come.
    late_replies: bool,
    /// Goal sets replaced by newer ones before they went out.
    superseded_goals: u64,
}

impl ServoPipeline {
    pub fn new(timing: Timing, forms: ReadForms) -> Self {
        Self {
            timing,
            mode: forms.positions,
            health_form: forms.health,
            goals: None,
            restore: Vec::new(),
            read: None,
            health: None,
            gripper: VecDeque::new(),
            in_flight: None,
            late_replies: false,
            superseded_goals: 0,
        }
    }

    /// Queues a request; it goes out at the next [`ServoPipeline::poll`] with the bus free.
    pub fn submit(&mut self, request: ServoRequest) {
        match request {
            ServoRequest::WriteGoals { goals } => {
                if self.goals.replace(goals).is_some() {
                    self.superseded_goals += 1;
                }
            }
            ServoRequest::ReadPositions { ids } => self.read = Some(ids),
            ServoRequest::ReadHealth { ids, by_s } => {
                let reads = self.health_form.instructions(self.mode, &ids);
                let busy: Result<Vec<f64>, _> = reads
                    .iter()
                    .map(|read| {
                        Transaction::new(read, &self.timing)
                            .map(|tx| tx.timeout_s() - self.timing.margin_s + BUS_QUIET_GUARD_S)
                    })
                    .collect();
                match busy {
                    // One part way through its reads goes on, by the newer one's time: the
                    // core asks each cycle until answered, and a read of two parts that
                    // started again at each request would never end on a late host.
                    Ok(_) if self.health.as_ref().is_some_and(|h| h.done > 0) => {
                        self.health.iter_mut().for_each(|h| h.by_s = by_s);
                    }
                    Ok(read_busy_s) => {
                        self.health = Some(HealthRead {
                            data: ids.iter().map(|id| (*id, Ok(Vec::new()))).collect(),
                            ids,
                            by_s,
                            read_busy_s,
                            done: 0,
                        });
                    }
                    Err(e) => tracing::error!("servo health read: {e}"),
                }
            }
            ServoRequest::WriteGripper { id, raw } => self.gripper.push_back((id, raw)),
            ServoRequest::Restore { writes } => self.restore.extend(writes),
        }
    }

    /// Bytes read from the port. Bytes with no instruction waiting for them (late replies
    /// to one that timed out) are dropped, so they cannot pass for the next one's replies.
    pub fn on_bytes(&mut self, bytes: &[u8]) {
        let Some(flight) = &mut self.in_flight else {
            return;
        };
        flight.tx.on_bytes(bytes);
    }

    /// Whether bytes read from the port at `now_s` can be of use: not while the instruction
    /// in flight cannot have been answered yet (its replies are not off the bus by their
    /// timing), nor once it is answered. With nothing in flight, only after an instruction
    /// that ended without all its replies: its late replies are read and dropped then, not
    /// taken for the next one's. After one that was answered in full no byte is due (each
    /// servo answers an instruction once), and a read would only find the port empty.
    pub fn awaits_bytes(&self, now_s: f64) -> bool {
        match &self.in_flight {
            Some(f) => !f.tx.is_complete() && now_s >= f.quiet_s - BUS_QUIET_GUARD_S,
            None => self.late_replies,
        }
    }

    /// At `now_s`: [`ServoPipeline::poll_outcome`], then [`ServoPipeline::transmit`].
    pub fn poll(&mut self, now_s: f64, out: &mut Vec<u8>) -> Option<BusEvent> {
        let ended = self.poll_outcome(now_s);
        self.transmit(now_s, out);
        ended
    }

    /// Ends the instruction in flight when it is answered or past its deadline, and returns
    /// what came of it.
    pub fn poll_outcome(&mut self, now_s: f64) -> Option<BusEvent> {
        match &self.in_flight {
            Some(f) if f.tx.is_complete() || now_s >= f.deadline_s => self.finish(),
            _ => None,
        }
    }

    /// Appends to `out` the newest goals (Sync Write, no replies) once the bus is quiet, so
    /// that they never queue behind a read whose replies the host has yet to see; then, with
    /// no instruction in flight, the next one that has replies. A driver that runs the cycle
    /// between [`ServoPipeline::poll_outcome`] and this call sends its goals first and one read
    /// after them (a read still queued from before coalesces with the cycle's).
    pub fn transmit(&mut self, now_s: f64, out: &mut Vec<u8>) {
        if let Some(f) = &mut self.in_flight {
            let quiet = now_s >= f.quiet_s;
            f.quiet_passed |= quiet;
            if quiet {
                self.write_goals(out);
            }
            return;
        }
        self.write_goals(out);
        let in_time = |h: &mut HealthRead| now_s + h.busy_s() <= h.by_s;
        // A health read part way through its reads goes on before anything else queues in.
        let next = if let Some(h) = self.health.take_if(|h| h.done > 0 && in_time(h)) {
            Some(self.health_instruction(h))
        } else if let Some((id, raw)) = self.gripper.pop_front() {
            let reg = &xm430::GOAL_POSITION;
            let write = Instruction::Write {
                id,
                address: reg.address,
                data: raw.to_le_bytes().to_vec(),
            };
            Some((write, Expecting::Gripper(id)))
        } else if let Some(ids) = self.read.take() {
            Some((self.mode.instruction(&ids), Expecting::Positions(ids)))
        } else {
            let h = self.health.take_if(in_time);
            h.map(|h| self.health_instruction(h))
        };
        if let Some((instruction, expecting)) = next {
            match Transaction::new(&instruction, &self.timing) {
                Ok(tx) => {
                    out.extend_from_slice(tx.request());
                    // The wait counts from when the goals before it have gone out too.
                    let deadline_s = now_s + tx.timeout_s() + self.wire_s(out.len())
                        - self.wire_s(tx.request().len());
                    let quiet_s = deadline_s - self.timing.margin_s + BUS_QUIET_GUARD_S;
                    self.in_flight = Some(InFlight {
                        tx,
                        deadline_s,
                        quiet_s,
                        quiet_passed: false,
                        expecting,
                    });
                }
                Err(e) => tracing::error!("servo instruction: {e}"),
            }
        }
    }

    /// When [`ServoPipeline::poll`] next has bytes to send if nothing arrives: goals waiting
    /// for the bus to be quiet; a health read waiting for the instruction in flight, when its
    /// replies should be in (then, if they are late, at its deadline), while it would still be
    /// answered in time. Position replies wake
    /// nothing: the next cycle's poll takes them. Were the health read to wait for the next
    /// wake-up, a driver woken only by the samples would find the cycle's read there first,
    /// every time.
    pub fn poll_timeout(&self) -> Option<f64> {
        let f = self.in_flight.as_ref()?;
        if self.goals.is_some() || !self.restore.is_empty() {
            Some(f.quiet_s)
        } else {
            let wake_s = if f.quiet_passed {
                f.deadline_s
            } else {
                f.quiet_s
            };
            self.health
                .as_ref()
                .filter(|h| wake_s + h.busy_s() <= h.by_s)
                .map(|_| wake_s)
        }
    }

    /// The next read of a health read, and what it expects.
    fn health_instruction(&self, h: HealthRead) -> (Instruction, Expecting) {
        let block = self.health_form.reads()[h.done];
        (
            self.mode.block_instruction(block, &h.ids),
            Expecting::Health(h),
        )
    }

    /// A health read's part done with `outcomes`: the read's outcome once its last part is
    /// in; else it waits for its next read, by the time of a newer one asked meanwhile.
    fn health_part_done(&mut self, mut h: HealthRead, outcomes: Outcomes) -> Option<BusEvent> {
        for (id, so_far) in &mut h.data {
            let Ok(bytes) = so_far else { continue };
            *so_far = match outcomes.iter().find(|(i, _)| i == id) {
                Some((_, Ok(reply))) => {
                    bytes.extend_from_slice(&reply.data);
                    continue;
                }
                Some((_, Err(e))) => Err(health_failure_of(e.clone())),
                None => Err(ServoFailure::NoReply),
            };
        }
        h.done += 1;
        if h.done < h.read_busy_s.len() {
            if let Some(newer) = self.health.take() {
                h.by_s = newer.by_s;
            }
            self.health = Some(h);
            return None;
        }
        let form = &self.health_form;
        Some(BusEvent::Health(ServoHealthReadings {
            outcomes: h
                .data
                .into_iter()
                .map(|(id, data)| {
                    let health =
                        data.and_then(|d| form.decode(id, &d).ok_or(ServoFailure::Corrupt));
                    (id, health)
                })
                .collect(),
        }))
    }

    /// Appends the restore's Sync Writes and the newest goals' to `out`, if any wait.
    fn write_goals(&mut self, out: &mut Vec<u8>) {
        for w in std::mem::take(&mut self.restore) {
            append_sync_write(w.register, w.values, out);
        }
        if let Some(goals) = self.goals.take() {
            let raw = goals.into_iter().map(|(id, raw)| (id, i64::from(raw)));
            append_sync_write(&xm430::GOAL_POSITION, raw, out);
        }
    }

    /// Goal sets replaced by newer ones while the bus was busy.
    pub fn superseded_goals(&self) -> u64 {
        self.superseded_goals
    }

    fn wire_s(&self, bytes: usize) -> f64 {
        dynamixel::protocol::wire_time_s(bytes, self.timing.baud)
    }

    fn finish(&mut self) -> Option<BusEvent> {
        let flight = self.in_flight.take()?;
        self.late_replies = !flight.tx.is_complete();
        let outcomes = flight.tx.finish();
        match flight.expecting {
            Expecting::Positions(ids) => Some(BusEvent::Readings(ServoReadings {
                outcomes: to_readings(&ids, Ok(outcomes)),
            })),
            Expecting::Health(h) => self.health_part_done(h, outcomes),
            Expecting::Gripper(id) => outcomes.into_iter().find_map(|(_, r)| {
                r.err().map(|e| BusEvent::GripperFailed {
                    id,
                    error: e.to_string(),
                })
            }),
        }
    }
}

/// The client's outcomes in the core's terms.
pub fn to_readings(
    ids: &[u8],
    result: Result<Outcomes, ClientError>,
) -> Vec<(u8, Result<ServoReading, ServoFailure>)> {
    match result {
        Err(e) => ids
            .iter()
            .map(|id| (*id, Err(ServoFailure::Other(e.to_string()))))
            .collect(),
        Ok(outcomes) => outcomes
            .into_iter()
            .map(|(id, r)| {
                let reading = match r {
                    Ok(reply) => match decode_block(&reply.data) {
                        Some((velocity_raw, position_raw)) => Ok(ServoReading {
                            position_raw,
                            velocity_raw: Some(velocity_raw),
                            hardware_alert: reply.alert,
                        }),
                        None => Err(ServoFailure::Corrupt),
                    },
                    Err(e) => Err(failure_of(e)),
                };
                (id, reading)
            })
            .collect(),
    }
}

/// A servo's failed part of a health read in the core's terms: a refusal is one whatever the
/// Alert bit (a health read of defined registers is never refused but for the form), so the
/// core can say so ([`crate::core::Core::handle_servo_health`]).
fn health_failure_of(e: ServoError) -> ServoFailure {
    match e {
        ServoError::Refused { code, .. } => ServoFailure::Refused {
            error_number: code.number(),
        },
        e => failure_of(e),
    }
}

/// A servo's failed part of an instruction in the core's terms.
fn failure_of(e: ServoError) -> ServoFailure {
    match e {
        ServoError::Refused { alert: true, .. } => ServoFailure::HardwareAlert,
        ServoError::Timeout => ServoFailure::NoReply,
        ServoError::Corrupt(_) | ServoError::CorruptFastBlock | ServoError::Length { .. } => {
            ServoFailure::Corrupt
        }
        e => ServoFailure::Other(e.to_string()),
    }
}

#[cfg(test)]
mod tests;
