//! The servos the daemon's tests talk to: the `dynamixel` crate's simulated bus with the
//! default configuration's servos, torque on, and the replies on their way back, each with
//! the time its last byte arrives. The `Daemon` tests and the servo pipeline's tests drive
//! their side; this is the wire between.

use dynamixel::mock::MockBus;
use dynamixel::xm430;

/// The default configuration's joints and gripper.
pub const IDS: [u8; 5] = [11, 12, 13, 14, 15];

pub struct TestBus {
    pub bus: MockBus,
    /// Replies on their way: (arrival time, bytes).
    wire: Vec<(f64, Vec<u8>)>,
}

impl TestBus {
    pub fn new(baud: u32) -> Self {
        let mut bus = MockBus::new(&IDS, baud);
        for id in IDS {
            bus.servo_mut(id)
                .unwrap()
                .write(xm430::TORQUE_ENABLE.address, &[1], 0.0)
                .unwrap();
        }
        Self {
            bus,
            wire: Vec::new(),
        }
    }

    /// The replies that have arrived by `now_s`, in order, taken off the wire.
    pub fn arrived(&mut self, now_s: f64) -> Vec<Vec<u8>> {
        let (arrived, later): (Vec<_>, Vec<_>) =
            self.wire.drain(..).partition(|(at, _)| *at <= now_s);
        self.wire = later;
        arrived.into_iter().map(|(_, bytes)| bytes).collect()
    }

    /// `bytes` sent to the servos at `now_s`; their replies go on the wire.
    pub fn send(&mut self, bytes: &[u8], now_s: f64) {
        if !bytes.is_empty() {
            self.wire.extend(self.bus.receive(bytes, now_s));
        }
    }

    /// Whether a reply is still on its way.
    pub fn replies_pending(&self) -> bool {
        !self.wire.is_empty()
    }
}
