//! The daemon's servo requests carried as DYNAMIXEL Protocol 2.0 packets to the SITL's servo
//! bus and back: encoded and matched by `dynamixel`'s sans-IO transactions, the replies parsed
//! by its decoder, on the virtual clock at the bus's baud.

use dynamixel::protocol::{Decoder, EncodeError, Instruction};
use dynamixel::transaction::{Outcomes, ServoError, Timing, Transaction};
use dynamixel::xm430::{
    GOAL_POSITION, PRESENT_POSITION, PROFILE_ACCELERATION, PROFILE_VELOCITY, RETURN_DELAY_TIME,
    TORQUE_ENABLE,
};

use crate::core::{ServoReadings, ServoRequest};
use crate::shell::servo::to_readings;

/// A servo bus in virtual time: bytes the host sends at `now_s` in, the replies out as
/// `(time the last byte arrives, bytes)`.
pub trait ServoBus {
    fn exchange(&mut self, bytes: &[u8], now_s: f64) -> Vec<(f64, Vec<u8>)>;
}

impl ServoBus for dynamixel::mock::MockBus {
    fn exchange(&mut self, bytes: &[u8], now_s: f64) -> Vec<(f64, Vec<u8>)> {
        self.receive(bytes, now_s)
    }
}

/// The Protocol 2.0 instruction that carries `request`: goals by Sync Write, positions by
/// Fast Sync Read, the gripper by Write, all on the XM430's Goal/Present Position.
pub fn instruction(request: &ServoRequest) -> Instruction {
    match request {
        ServoRequest::WriteGoals { goals } => Instruction::SyncWrite {
            address: GOAL_POSITION.address,
            length: u16::from(GOAL_POSITION.size),
            data: goals
                .iter()
                .map(|&(id, raw)| (id, GOAL_POSITION.encode(i64::from(raw))))
                .collect(),
        },
        ServoRequest::ReadPositions { ids } => Instruction::FastSyncRead {
            address: PRESENT_POSITION.address,
            length: u16::from(PRESENT_POSITION.size),
            ids: ids.clone(),
        },
        ServoRequest::WriteGripper { id, raw } => Instruction::Write {
            id: *id,
            address: GOAL_POSITION.address,
            data: GOAL_POSITION.encode(i64::from(*raw)),
        },
    }
}

/// What a finished exchange gave: readings for a read, and when the bus is free again.
pub struct Exchange {
    pub readings: Option<ServoReadings>,
    pub done_at_s: f64,
    /// Servos that refused a write or did not acknowledge it.
    pub write_failures: Vec<(u8, ServoError)>,
}

/// The host's side of the bus.
pub struct ServoWire {
    timing: Timing,
    decoder: Decoder,
}

impl ServoWire {
    pub fn new(timing: Timing) -> Self {
        Self {
            timing,
            decoder: Decoder::new(),
        }
    }

    /// Sends `instruction` at `now_s` and waits (in virtual time) for its replies.
    fn transact(
        &mut self,
        bus: &mut dyn ServoBus,
        instruction: &Instruction,
        now_s: f64,
    ) -> Result<(Outcomes, f64), EncodeError> {
        let mut tx = Transaction::new(instruction, &self.timing)?;
        let deadline = now_s + tx.timeout_s();
        let mut received = Vec::new();
        let mut last = now_s;
        self.decoder.clear();
        for (at, bytes) in bus.exchange(tx.request(), now_s) {
            if at > deadline {
                break; // too late: the host has given up on this transaction
            }
            last = at;
            received.extend_from_slice(&bytes);
            self.decoder.push(&bytes);
            while let Some(item) = self.decoder.next_packet() {
                tx.on_packet(item);
            }
        }
        let done_at_s = if tx.is_complete() { last } else { deadline };
        Ok((tx.finish(&received), done_at_s))
    }

    /// Runs one of the core's requests at `now_s`.
    pub fn run(
        &mut self,
        bus: &mut dyn ServoBus,
        request: &ServoRequest,
        now_s: f64,
    ) -> Result<Exchange, EncodeError> {
        let (outcomes, done_at_s) = self.transact(bus, &instruction(request), now_s)?;
        let readings = match request {
            ServoRequest::ReadPositions { ids } => Some(ServoReadings {
                outcomes: to_readings(ids, Ok(outcomes.clone())),
            }),
            _ => None,
        };
        let write_failures = if readings.is_some() {
            Vec::new()
        } else {
            outcomes
                .into_iter()
                .filter_map(|(id, r)| r.err().map(|e| (id, e)))
                .collect()
        };
        Ok(Exchange {
            readings,
            done_at_s,
            write_failures,
        })
    }

    /// What the daemon's start-up leaves on the bus before flight (as `shell::servo` does it):
    /// no return delay, the configured profile, torque on, one Write per servo and register.
    /// Returns when the bus is free; the host then expects replies without delay.
    pub fn prepare(
        &mut self,
        bus: &mut dyn ServoBus,
        ids: &[u8],
        profile_velocity_raw: u32,
        profile_acceleration_raw: u32,
        now_s: f64,
    ) -> Result<f64, anyhow::Error> {
        let mut t = now_s;
        for &id in ids {
            for (register, value) in [
                (&RETURN_DELAY_TIME, 0),
                (&PROFILE_ACCELERATION, i64::from(profile_acceleration_raw)),
                (&PROFILE_VELOCITY, i64::from(profile_velocity_raw)),
                (&TORQUE_ENABLE, 1),
            ] {
                let write = Instruction::Write {
                    id,
                    address: register.address,
                    data: register.encode(value),
                };
                let (outcomes, done) = self.transact(bus, &write, t)?;
                for (id, r) in outcomes {
                    if let Err(e) = r {
                        anyhow::bail!("servo {id}: setting {}: {e}", register.name);
                    }
                }
                t = done;
            }
        }
        self.timing.return_delay_s = 0.0;
        Ok(t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dynamixel::mock::MockBus;

    const IDS: [u8; 5] = [11, 12, 13, 14, 15];

    fn prepared() -> (MockBus, ServoWire, f64) {
        let mut bus = MockBus::new(&IDS, 1_000_000);
        let mut wire = ServoWire::new(Timing::new(1_000_000));
        let t = wire.prepare(&mut bus, &IDS, 0, 0, 0.0).unwrap();
        (bus, wire, t)
    }

    #[test]
    fn goals_written_are_positions_read_back() {
        let (mut bus, mut wire, t) = prepared();
        let goals = vec![(11, 2048 + 300), (12, 2048 - 200), (13, 2100), (14, 1900)];
        let w = wire
            .run(
                &mut bus,
                &ServoRequest::WriteGoals {
                    goals: goals.clone(),
                },
                t,
            )
            .unwrap();
        assert!(w.readings.is_none() && w.write_failures.is_empty());
        bus.advance(t + 2.0);
        let ids = vec![11, 12, 13, 14];
        let r = wire
            .run(&mut bus, &ServoRequest::ReadPositions { ids }, t + 2.0)
            .unwrap();
        let got: Vec<(u8, i32)> = r
            .readings
            .unwrap()
            .outcomes
            .into_iter()
            .map(|(id, r)| (id, r.unwrap().position_raw))
            .collect();
        assert_eq!(got, goals);
        // A Fast Sync Read of four servos at 1 Mbps takes well under a millisecond.
        assert!(
            r.done_at_s > t + 2.0 && r.done_at_s < t + 2.005,
            "{}",
            r.done_at_s
        );
    }

    #[test]
    fn a_missing_servo_is_no_reply_not_anothers_position() {
        let (mut bus, mut wire, t) = prepared();
        let r = wire
            .run(
                &mut bus,
                &ServoRequest::ReadPositions { ids: vec![11, 42] },
                t,
            )
            .unwrap();
        let outcomes = r.readings.unwrap().outcomes;
        assert_eq!(outcomes[0].1.as_ref().unwrap().position_raw, 2048);
        assert!(outcomes[1].1.is_err(), "{outcomes:?}");
    }
}
