//! The async bus client: a thin tokio shell that writes a [`Transaction`]'s request, feeds
//! what comes back to the transaction until it is complete or its wait is
//! over, and reports every servo's outcome. Any byte transport works: a serial port, a pty,
//! or an in-memory mock ([`crate::transport::MockTransport`]).

use crate::protocol::{BulkReadItem, BulkWriteItem, EncodeError, FactoryReset, Instruction};
use crate::transaction::{Outcomes, Reply, ServoError, Timing, Transaction};
use crate::xm430::{self, Register, UnitError};
use std::pin::Pin;
use std::task::{Context, Poll};
use std::time::Duration;
use thiserror::Error;
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt, ReadBuf};
use tokio::time::Instant;

/// Why a client call failed. A cause is in the message, not also a `source()`, so an error
/// chain (`{:#}`) prints it once.
#[derive(Debug, Error)]
pub enum ClientError {
    #[error("bus I/O: {0}")]
    Io(std::io::Error),
    #[error("cannot build the request: {0}")]
    Encode(EncodeError),
    #[error(transparent)]
    Unit(#[from] UnitError),
    #[error("servo {id}: {error}")]
    Servo { id: u8, error: ServoError },
    #[error("{value} does not fit {register} ({size} bytes)")]
    Value {
        register: &'static str,
        value: i64,
        size: u8,
    },
}

/// What a Ping returns.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PingInfo {
    pub model: u16,
    pub firmware: u8,
    pub alert: bool,
}

impl From<std::io::Error> for ClientError {
    fn from(e: std::io::Error) -> Self {
        ClientError::Io(e)
    }
}

impl From<EncodeError> for ClientError {
    fn from(e: EncodeError) -> Self {
        ClientError::Encode(e)
    }
}

impl PingInfo {
    fn from_reply(r: &Reply) -> Option<PingInfo> {
        match r.data.as_slice() {
            [lo, hi, fw] => Some(PingInfo {
                model: u16::from_le_bytes([*lo, *hi]),
                firmware: *fw,
                alert: r.alert,
            }),
            _ => None,
        }
    }
}

/// A Protocol 2.0 client over any byte transport.
#[derive(Debug)]
pub struct Client<T> {
    io: T,
    timing: Timing,
}

impl<T: AsyncRead + AsyncWrite + Unpin> Client<T> {
    pub fn new(io: T, timing: Timing) -> Client<T> {
        Client { io, timing }
    }

    pub fn timing(&self) -> &Timing {
        &self.timing
    }

    /// Changes the timing assumptions (after `setup` sets Return Delay Time 0, say).
    pub fn timing_mut(&mut self) -> &mut Timing {
        &mut self.timing
    }

    pub fn transport(&self) -> &T {
        &self.io
    }

    pub fn transport_mut(&mut self) -> &mut T {
        &mut self.io
    }

    pub fn into_inner(self) -> T {
        self.io
    }

    /// Sends one instruction and collects each servo's outcome. Errs only when the bus
    /// itself fails; servo failures are in the outcomes.
    pub async fn transact(&mut self, instruction: &Instruction) -> Result<Outcomes, ClientError> {
        let mut tx = Transaction::new(instruction, &self.timing)?;
        self.discard_stale_input().await?;
        let deadline = Instant::now() + Duration::from_secs_f64(tx.timeout_s());
        self.io.write_all(tx.request()).await?;
        self.io.flush().await?;
        let mut buf = [0u8; 512];
        while !tx.is_complete() {
            let n = match tokio::time::timeout_at(deadline, self.io.read(&mut buf)).await {
                Err(_elapsed) => break,
                Ok(r) => r?,
            };
            if n == 0 {
                return Err(ClientError::Io(std::io::ErrorKind::UnexpectedEof.into()));
            }
            tx.on_bytes(&buf[..n]);
        }
        Ok(tx.finish())
    }

    /// Drops bytes left from an earlier transaction (a late reply), so they cannot be
    /// taken for replies to this one.
    async fn discard_stale_input(&mut self) -> Result<(), ClientError> {
        let mut buf = [0u8; 256];
        // Poll once per chunk, without a timer: a zero timeout would wait for the next
        // timer tick (up to 1 ms) whenever nothing is pending, which is the usual case.
        while let Some(n) =
            std::future::poll_fn(|cx| poll_read_now(&mut self.io, cx, &mut buf)).await?
        {
            if n == 0 {
                break;
            }
        }
        Ok(())
    }

    /// One servo's outcome of a single-servo instruction (`None` when no reply is due).
    async fn single(&mut self, instruction: &Instruction) -> Result<Option<Reply>, ClientError> {
        let out = self.transact(instruction).await?;
        match out.into_iter().next() {
            None => Ok(None),
            Some((_, Ok(reply))) => Ok(Some(reply)),
            Some((id, Err(error))) => Err(ClientError::Servo { id, error }),
        }
    }

    /// Ping: model number and firmware version.
    pub async fn ping(&mut self, id: u8) -> Result<PingInfo, ClientError> {
        let reply = self.single(&Instruction::Ping { id }).await?;
        let got = reply.as_ref().map_or(0, |r| r.data.len());
        reply
            .as_ref()
            .and_then(PingInfo::from_reply)
            .ok_or(ClientError::Servo {
                id,
                error: ServoError::Length { expected: 3, got },
            })
    }

    /// Broadcast Ping: every servo that answers, by ID.
    pub async fn scan(&mut self) -> Result<Vec<(u8, PingInfo)>, ClientError> {
        let out = self
            .transact(&Instruction::Ping {
                id: crate::protocol::BROADCAST_ID,
            })
            .await?;
        let mut found: Vec<(u8, PingInfo)> = out
            .iter()
            .filter_map(|(id, r)| Some((*id, PingInfo::from_reply(r.as_ref().ok()?)?)))
            .collect();
        found.sort_by_key(|f| f.0);
        Ok(found)
    }

    pub async fn read(&mut self, id: u8, address: u16, length: u16) -> Result<Reply, ClientError> {
        self.single(&Instruction::Read {
            id,
            address,
            length,
        })
        .await?
        .ok_or(ClientError::Servo {
            id,
            error: ServoError::Timeout,
        })
    }

    /// Write; Ok once the servo acknowledged (or at once when no reply is due).
    pub async fn write(&mut self, id: u8, address: u16, data: &[u8]) -> Result<(), ClientError> {
        self.single(&Instruction::Write {
            id,
            address,
            data: data.to_vec(),
        })
        .await
        .map(drop)
    }

    pub async fn reg_write(
        &mut self,
        id: u8,
        address: u16,
        data: &[u8],
    ) -> Result<(), ClientError> {
        self.single(&Instruction::RegWrite {
            id,
            address,
            data: data.to_vec(),
        })
        .await
        .map(drop)
    }

    pub async fn action(&mut self, id: u8) -> Result<(), ClientError> {
        self.single(&Instruction::Action { id }).await.map(drop)
    }

    /// Reboot: clears a hardware error (and RAM); torque comes back off.
    pub async fn reboot(&mut self, id: u8) -> Result<(), ClientError> {
        self.single(&Instruction::Reboot { id }).await.map(drop)
    }

    pub async fn factory_reset(&mut self, id: u8, mode: FactoryReset) -> Result<(), ClientError> {
        self.single(&Instruction::FactoryReset { id, mode })
            .await
            .map(drop)
    }

    pub async fn clear_multi_turn(&mut self, id: u8) -> Result<(), ClientError> {
        self.single(&Instruction::Clear { id }).await.map(drop)
    }

    /// Sync Write (no replies).
    pub async fn sync_write(
        &mut self,
        address: u16,
        length: u16,
        data: Vec<(u8, Vec<u8>)>,
    ) -> Result<(), ClientError> {
        self.transact(&Instruction::SyncWrite {
            address,
            length,
            data,
        })
        .await
        .map(drop)
    }

    pub async fn bulk_write(&mut self, items: Vec<BulkWriteItem>) -> Result<(), ClientError> {
        self.transact(&Instruction::BulkWrite { items })
            .await
            .map(drop)
    }

    pub async fn sync_read(
        &mut self,
        address: u16,
        length: u16,
        ids: &[u8],
    ) -> Result<Outcomes, ClientError> {
        self.transact(&Instruction::SyncRead {
            address,
            length,
            ids: ids.to_vec(),
        })
        .await
    }

    pub async fn fast_sync_read(
        &mut self,
        address: u16,
        length: u16,
        ids: &[u8],
    ) -> Result<Outcomes, ClientError> {
        self.transact(&Instruction::FastSyncRead {
            address,
            length,
            ids: ids.to_vec(),
        })
        .await
    }

    pub async fn bulk_read(&mut self, items: &[BulkReadItem]) -> Result<Outcomes, ClientError> {
        self.transact(&Instruction::BulkRead {
            items: items.to_vec(),
        })
        .await
    }

    pub async fn fast_bulk_read(
        &mut self,
        items: &[BulkReadItem],
    ) -> Result<Outcomes, ClientError> {
        self.transact(&Instruction::FastBulkRead {
            items: items.to_vec(),
        })
        .await
    }

    /// Reads a control-table register as a number (signed where the register is).
    pub async fn read_register(&mut self, id: u8, register: &Register) -> Result<i64, ClientError> {
        let reply = self
            .read(id, register.address, u16::from(register.size))
            .await?;
        register.decode(&reply.data).ok_or(ClientError::Servo {
            id,
            error: ServoError::Length {
                expected: usize::from(register.size),
                got: reply.data.len(),
            },
        })
    }

    /// Writes a register, refusing values its size cannot hold before anything is sent.
    pub async fn write_register(
        &mut self,
        id: u8,
        register: &Register,
        value: i64,
    ) -> Result<(), ClientError> {
        checked(register, value)?;
        self.write(id, register.address, &register.encode(value))
            .await
    }

    pub async fn set_torque(&mut self, id: u8, on: bool) -> Result<(), ClientError> {
        self.write_register(id, &xm430::TORQUE_ENABLE, i64::from(on))
            .await
    }

    pub async fn present_position_rad(&mut self, id: u8) -> Result<f64, ClientError> {
        let raw = self.read_register(id, &xm430::PRESENT_POSITION).await?;
        Ok(xm430::raw_to_rad(raw as i32))
    }

    pub async fn present_velocity_rad_s(&mut self, id: u8) -> Result<f64, ClientError> {
        let raw = self.read_register(id, &xm430::PRESENT_VELOCITY).await?;
        Ok(xm430::velocity_raw_to_rad_s(raw as i32))
    }

    pub async fn present_current_a(&mut self, id: u8) -> Result<f64, ClientError> {
        let raw = self.read_register(id, &xm430::PRESENT_CURRENT).await?;
        Ok(xm430::current_raw_to_a(raw as i16))
    }

    pub async fn set_goal_position_rad(&mut self, id: u8, rad: f64) -> Result<(), ClientError> {
        let raw = xm430::rad_to_raw(rad)?;
        self.write_register(id, &xm430::GOAL_POSITION, i64::from(raw))
            .await
    }

    /// Goal Velocity (velocity mode), checked against the register before sending.
    pub async fn set_goal_velocity_rad_s(&mut self, id: u8, rad_s: f64) -> Result<(), ClientError> {
        let raw = xm430::rad_s_to_velocity_raw(rad_s)?;
        self.write_register(id, &xm430::GOAL_VELOCITY, i64::from(raw))
            .await
    }

    /// Goal Current (current and current-based position modes, e.g. the gripper).
    pub async fn set_goal_current_a(&mut self, id: u8, amps: f64) -> Result<(), ClientError> {
        let raw = xm430::a_to_current_raw(amps)?;
        self.write_register(id, &xm430::GOAL_CURRENT, i64::from(raw))
            .await
    }

    /// One Sync Write of goal positions. A NaN or out-of-range goal fails the whole call
    /// before anything is sent, so no servo gets half a command.
    pub async fn sync_write_goal_positions_rad(
        &mut self,
        goals: &[(u8, f64)],
    ) -> Result<(), ClientError> {
        let data = goals
            .iter()
            .map(|&(id, rad)| Ok((id, xm430::rad_to_raw(rad)?.to_le_bytes().to_vec())))
            .collect::<Result<Vec<_>, UnitError>>()?;
        self.sync_write(
            xm430::GOAL_POSITION.address,
            u16::from(xm430::GOAL_POSITION.size),
            data,
        )
        .await
    }

    /// Present positions of `ids` by one Fast Sync Read, each servo's own outcome.
    pub async fn fast_sync_read_positions_rad(
        &mut self,
        ids: &[u8],
    ) -> Result<Positions, ClientError> {
        let r = &xm430::PRESENT_POSITION;
        let out = self
            .fast_sync_read(r.address, u16::from(r.size), ids)
            .await?;
        Ok(positions_rad(out))
    }

    /// Present positions of `ids` by one (ordinary) Sync Read.
    pub async fn sync_read_positions_rad(&mut self, ids: &[u8]) -> Result<Positions, ClientError> {
        let r = &xm430::PRESENT_POSITION;
        let out = self.sync_read(r.address, u16::from(r.size), ids).await?;
        Ok(positions_rad(out))
    }
}

/// Each servo's present position (rad) or why it is missing.
pub type Positions = Vec<(u8, Result<f64, ServoError>)>;

fn positions_rad(out: Outcomes) -> Positions {
    let r = &xm430::PRESENT_POSITION;
    out.into_iter()
        .map(|(id, res)| (id, res.and_then(|reply| position_rad(r, &reply))))
        .collect()
}

/// One read attempt: `Some(bytes read)` if the transport had data (or hit EOF: `Some(0)`),
/// `None` if it would have to wait.
fn poll_read_now<T: AsyncRead + Unpin>(
    io: &mut T,
    cx: &mut Context<'_>,
    buf: &mut [u8],
) -> Poll<std::io::Result<Option<usize>>> {
    let mut rb = ReadBuf::new(buf);
    match Pin::new(io).poll_read(cx, &mut rb) {
        Poll::Ready(Ok(())) => Poll::Ready(Ok(Some(rb.filled().len()))),
        Poll::Ready(Err(e)) => Poll::Ready(Err(e)),
        Poll::Pending => Poll::Ready(Ok(None)),
    }
}

fn position_rad(r: &Register, reply: &Reply) -> Result<f64, ServoError> {
    let raw = r.decode(&reply.data).ok_or(ServoError::Length {
        expected: usize::from(r.size),
        got: reply.data.len(),
    })?;
    Ok(xm430::raw_to_rad(raw as i32))
}

fn checked(register: &Register, value: i64) -> Result<(), ClientError> {
    if register.holds(value) {
        Ok(())
    } else {
        Err(ClientError::Value {
            register: register.name,
            value,
            size: register.size,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::error::Error as _;

    #[test]
    fn a_cause_is_told_once_in_an_error_chain() {
        let errors = [
            ClientError::from(EncodeError::InvalidId(253)),
            ClientError::from(std::io::Error::other("the port went away")),
        ];
        for e in errors {
            // The message carries the cause; a chain printer (anyhow's `{:#}`) that walks
            // `source()` would print it a second time.
            assert!(e.source().is_none(), "{e}");
        }
        let e = ClientError::from(EncodeError::InvalidId(253)).to_string();
        assert!(e.contains("cannot build the request: ID 253"), "{e}");
    }
}
