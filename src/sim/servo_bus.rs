//! The SITL's servo bus in virtual time, as the simulation's daemon sees it: bytes in at a
//! time, replies out with when they arrive. The control loop's traffic goes through the
//! daemon's own [`crate::daemon::servo_pipeline::ServoPipeline`]; here is only what the
//! daemon's start-up leaves on the bus.

use dynamixel::protocol::{EncodeError, Instruction};
use dynamixel::transaction::{Outcomes, Timing, Transaction};

use crate::servo_setup::ServoPlan;

/// A servo bus in virtual time: bytes the host sends at `now_s` in, the replies out as
/// `(time the last byte arrives, bytes)`.
pub trait TimedBus {
    fn exchange(&mut self, bytes: &[u8], now_s: f64) -> Vec<(f64, Vec<u8>)>;
}

impl TimedBus for dynamixel::mock::MockBus {
    fn exchange(&mut self, bytes: &[u8], now_s: f64) -> Vec<(f64, Vec<u8>)> {
        self.receive(bytes, now_s)
    }
}

/// The host's side of the bus at start-up.
pub struct ServoWire {
    timing: Timing,
}

impl ServoWire {
    pub fn new(timing: Timing) -> Self {
        Self { timing }
    }

    /// Sends `instruction` at `now_s` and waits (in virtual time) for its replies.
    fn transact(
        &mut self,
        bus: &mut dyn TimedBus,
        instruction: &Instruction,
        now_s: f64,
    ) -> Result<(Outcomes, f64), EncodeError> {
        let mut tx = Transaction::new(instruction, &self.timing)?;
        let deadline = now_s + tx.timeout_s();
        let mut last = now_s;
        for (at, bytes) in bus.exchange(tx.request(), now_s) {
            if at > deadline {
                break; // too late: the host has given up on this transaction
            }
            last = at;
            tx.on_bytes(&bytes);
        }
        let done_at_s = if tx.is_complete() { last } else { deadline };
        Ok((tx.finish(), done_at_s))
    }

    /// What the daemon's start-up leaves on the bus before flight: the set-up plan
    /// ([`crate::servo_setup::plan`]), one Write per servo and setting (the SITL's
    /// servos start with torque off, so EEPROM is writable), then torque on. Returns when the
    /// bus is free; the host then expects replies without delay ([`ServoWire::timing`]).
    pub fn prepare(
        &mut self,
        bus: &mut dyn TimedBus,
        plan: &[ServoPlan],
        now_s: f64,
    ) -> Result<f64, anyhow::Error> {
        let mut t = now_s;
        for servo in plan {
            for setting in servo
                .settings
                .iter()
                .chain([&crate::servo_setup::TORQUE_ON])
            {
                let register = setting.register;
                let write = Instruction::Write {
                    id: servo.id,
                    address: register.address,
                    data: register.encode(setting.value),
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

    /// The timing the host works with (after [`ServoWire::prepare`], no return delay).
    pub fn timing(&self) -> Timing {
        self.timing
    }
}

/// The host's writes on their way to the bus: each chunk reaches it `latency_s` after the
/// daemon hands it over, in the order handed over. It stands for what a real companion
/// computer adds between a sample and its Sync Write on the wire (the cycle's own run time,
/// the USB adapter's write latency); the in-process daemon's turn takes no virtual time.
#[derive(Debug, Default)]
pub struct DelayLine {
    latency_s: f64,
    queue: std::collections::VecDeque<(f64, Vec<u8>)>,
}

impl DelayLine {
    pub fn new(latency_s: f64) -> Self {
        Self {
            latency_s,
            queue: Default::default(),
        }
    }

    /// A chunk the host sent at `now_s`.
    pub fn push(&mut self, bytes: Vec<u8>, now_s: f64) {
        self.queue.push_back((now_s + self.latency_s, bytes));
    }

    /// The next chunk that has reached the bus by `now_s` (within a nanosecond: the
    /// latency is a whole number of the caller's steps when it is one).
    pub fn pop_due(&mut self, now_s: f64) -> Option<Vec<u8>> {
        match self.queue.front() {
            Some((at_s, _)) if *at_s <= now_s + 1e-9 => self.queue.pop_front().map(|(_, b)| b),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dynamixel::mock::MockBus;
    use dynamixel::xm430;

    const IDS: [u8; 5] = [11, 12, 13, 14, 15];

    #[test]
    fn start_up_leaves_the_servos_set_and_the_host_without_return_delay() {
        let mut bus = MockBus::new(&IDS, 1_000_000);
        let mut wire = ServoWire::new(Timing::new(1_000_000));
        let servos = crate::config::ServoConfig {
            profile_velocity_raw: 200,
            profile_acceleration_raw: 10,
            base_profile_acceleration_raw: 10,
            ..Default::default()
        };
        let plan = crate::servo_setup::plan(&servos);
        let t = wire.prepare(&mut bus, &plan, 0.0).unwrap();
        assert!(t > 0.0 && t < 0.05, "{t}");
        for id in IDS {
            let s = bus.servo(id).unwrap();
            assert!(s.torque_enabled());
            assert_eq!(s.get(&xm430::RETURN_DELAY_TIME), 0);
            assert_eq!(s.get(&xm430::PROFILE_VELOCITY), 200);
            assert_eq!(s.get(&xm430::PROFILE_ACCELERATION), 10);
            let mode = if id == 15 { 5 } else { 3 };
            assert_eq!(s.get(&xm430::OPERATING_MODE), mode, "servo {id}");
        }
        assert_eq!(wire.timing().return_delay_s, 0.0);
    }

    #[test]
    fn chunks_arrive_after_the_latency_in_order() {
        let mut line = DelayLine::new(0.003);
        line.push(vec![1], 1.000);
        line.push(vec![2], 1.000);
        line.push(vec![3], 1.001);
        assert_eq!(line.pop_due(1.002), None);
        assert_eq!(line.pop_due(1.003), Some(vec![1]));
        assert_eq!(line.pop_due(1.003), Some(vec![2]));
        assert_eq!(line.pop_due(1.003), None);
        assert_eq!(line.pop_due(1.004), Some(vec![3]));
        assert_eq!(line.pop_due(10.0), None);
    }

    #[test]
    fn no_latency_passes_each_chunk_at_once() {
        let mut line = DelayLine::new(0.0);
        line.push(vec![7], 2.5);
        assert_eq!(line.pop_due(2.5), Some(vec![7]));
    }
}
