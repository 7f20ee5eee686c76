//! The whole daemon without I/O: the [`Core`] and its servo bus schedule
//! ([`servo_pipeline::ServoPipeline`]) behind one calling contract. Every driver feeds it what
//! arrived and the time, and sends what it gives back: the tokio shell (`aadc run`) with a
//! socket, a serial port and the monotonic clock, the simulation (`aadc sim`) with the SITL's
//! byte streams and its virtual clock, the tests with hand-made frames. So the order of the
//! calls, the hand-over of servo requests to the bus and the handling of the bus's outcomes
//! exist once, here.

pub mod servo_pipeline;
#[cfg(test)]
mod test_bus;

use std::collections::VecDeque;

use dynamixel::transaction::Timing;
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{MavMessage, MavSeverity};

use crate::core::{Core, CycleRecord, Outbox};
use servo_pipeline::{BusEvent, ReadForms, ServoPipeline};

/// What a driver should report that is not a MAVLink message or a log record.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// A gripper write that the servo did not acknowledge.
    GripperFailed { id: u8, error: String },
}

/// The daemon's state machine and its servo bus schedule.
///
/// # Calling contract
///
/// On every wake-up, in this order (the way `quinn-proto`'s `Connection` is driven):
///
/// 1. `handle_*` for each input that has come: [`Daemon::handle_mavlink`] for each decoded
///    MAVLink message, [`Daemon::handle_servo_bytes`] for each chunk read from the servo port
///    (a driver that pays for each read, a system call, may read only while
///    [`Daemon::awaits_servo_bytes`] says so).
/// 2. [`Daemon::handle_timeout`] with the time now, whether or not the timeout passed: it is
///    cheap when nothing is due, and it is where a control cycle runs right after the sample
///    it uses, ends a servo instruction once its replies are in, and gives the bus its next
///    instruction.
/// 3. `poll_*` until each returns nothing: [`Daemon::poll_servo_transmit`] (bytes for the
///    servo port), [`Daemon::poll_mavlink`] (messages for the autopilot link, sent with
///    [`Daemon::mav_header`]), [`Daemon::poll_log`] (flight log records),
///    [`Daemon::poll_event`] (to report).
/// 4. Sleep until [`Daemon::poll_timeout`] or the next input, whichever comes first.
///
/// Time is seconds on the driver's monotonic clock, never decreasing. Servo replies are
/// only looked at in step 2, so a reply waits for the next wake-up rather than causing one:
/// the next sample comes within a cycle, before the cycle that needs the positions.
pub struct Daemon {
    core: Core,
    servo: ServoPipeline,
    /// Bytes for the servo port, and where each chunk (one bus turn's worth) ends.
    servo_tx: Vec<u8>,
    servo_tx_ends: VecDeque<usize>,
    servo_tx_sent: usize,
    mavlink: VecDeque<MavMessage>,
    log: VecDeque<CycleRecord>,
    events: VecDeque<Event>,
    /// Goals superseded on the bus schedules replaced by [`Daemon::reset_servo_bus`].
    superseded_before: u64,
}

impl Daemon {
    /// `timing` and `forms`: how the servos answer, as start-up found them.
    pub fn new(core: Core, timing: Timing, forms: ReadForms) -> Self {
        Self {
            core,
            servo: ServoPipeline::new(timing, forms),
            servo_tx: Vec::with_capacity(128),
            servo_tx_ends: VecDeque::with_capacity(4),
            servo_tx_sent: 0,
            mavlink: VecDeque::with_capacity(32),
            log: VecDeque::with_capacity(4),
            events: VecDeque::new(),
            superseded_before: 0,
        }
    }

    /// A decoded MAVLink message; `signed`: its frame carried a valid signature. Its answers
    /// (parameter values, acks, refusals) are queued for [`Daemon::poll_mavlink`] at once, so
    /// a driver that polls right after this call gets exactly them and can send them where
    /// the message came from.
    pub fn handle_mavlink(
        &mut self,
        now_s: f64,
        header: &MavHeader,
        msg: &MavMessage,
        signed: bool,
    ) {
        self.core.handle_mavlink(now_s, header, msg, signed);
        self.mavlink.extend(self.core.poll_outbox_mavlink());
    }

    /// Bytes read from the servo port.
    pub fn handle_servo_bytes(&mut self, bytes: &[u8]) {
        self.servo.on_bytes(bytes);
    }

    /// Whether reading the servo port at `now_s` can give anything of use: false while the
    /// instruction in flight cannot have been answered yet by the bus's timing, and once it
    /// is answered. Reading regardless is correct too, only dearer.
    pub fn awaits_servo_bytes(&self, now_s: f64) -> bool {
        self.servo.awaits_bytes(now_s)
    }

    /// Runs what is due at `now_s`: a servo instruction that is answered or past its wait
    /// ends (its outcome goes to the core), the core runs its timers (the control cycle,
    /// heartbeat, telemetry, stream requests), and its servo requests go to the bus.
    pub fn handle_timeout(&mut self, now_s: f64) {
        // The positions first, for the cycle; its goals then go out first, before any read.
        match self.servo.poll_outcome(now_s) {
            Some(BusEvent::Readings(r)) => self.core.handle_servo_readings(now_s, &r),
            Some(BusEvent::Health(h)) => self.core.handle_servo_health(now_s, &h),
            Some(BusEvent::GripperFailed { id, error }) => {
                self.events.push_back(Event::GripperFailed { id, error })
            }
            None => {}
        }
        self.core.handle_timeout(now_s);
        let Outbox {
            mavlink,
            servo,
            log,
        } = self.core.poll_outbox();
        self.mavlink.extend(mavlink);
        self.log.extend(log);
        for request in servo {
            self.servo.submit(request);
        }
        let before = self.servo_tx.len();
        self.servo.transmit(now_s, &mut self.servo_tx);
        if self.servo_tx.len() > before {
            self.servo_tx_ends.push_back(self.servo_tx.len());
        }
    }

    /// Appends to `out` the next chunk of bytes for the servo port; false when there is none.
    /// A chunk is what one turn of the bus schedule sends together (goals, then an instruction
    /// with replies); a driver may write the chunks of one wake-up in one go.
    pub fn poll_servo_transmit(&mut self, out: &mut Vec<u8>) -> bool {
        let Some(end) = self.servo_tx_ends.pop_front() else {
            self.servo_tx.clear();
            self.servo_tx_sent = 0;
            return false;
        };
        out.extend_from_slice(&self.servo_tx[self.servo_tx_sent..end]);
        self.servo_tx_sent = end;
        true
    }

    /// The next message for the autopilot link.
    pub fn poll_mavlink(&mut self) -> Option<MavMessage> {
        self.mavlink.pop_front()
    }

    /// The next control cycle's flight log record.
    pub fn poll_log(&mut self) -> Option<CycleRecord> {
        self.log.pop_front()
    }

    /// The next event to report.
    pub fn poll_event(&mut self) -> Option<Event> {
        self.events.pop_front()
    }

    /// When [`Daemon::handle_timeout`] next has something to do if no input comes first: the
    /// core's timers, and goals waiting for the servo bus to be quiet.
    pub fn poll_timeout(&self) -> f64 {
        let servo_s = self.servo.poll_timeout().unwrap_or(f64::INFINITY);
        self.core.poll_timeout().min(servo_s)
    }

    /// The header to send [`Daemon::poll_mavlink`]'s messages with.
    pub fn mav_header(&self) -> MavHeader {
        self.core.mav_header()
    }

    /// Queues a STATUSTEXT from the driver (a log outage, say), as the core's own.
    pub fn notify(&mut self, severity: MavSeverity, text: &str) {
        self.core.notify(severity, text);
    }

    /// Replaces the bus schedule after the servo port was reopened: whatever was in flight on
    /// the old port is forgotten (its silence is the core's to judge), and the servos answer
    /// as the new start-up found them.
    pub fn reset_servo_bus(&mut self, timing: Timing, forms: ReadForms) {
        self.superseded_before += self.servo.superseded_goals();
        self.servo = ServoPipeline::new(timing, forms);
        self.servo_tx.clear();
        self.servo_tx_ends.clear();
        self.servo_tx_sent = 0;
    }

    /// The state machine, to look at.
    pub fn core(&self) -> &Core {
        &self.core
    }

    /// Goal sets replaced by newer ones while the bus was busy.
    pub fn superseded_goals(&self) -> u64 {
        self.superseded_before + self.servo.superseded_goals()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::core::{CoreSettings, SolverPlanner};
    use crate::model::ArmModel;
    use mavlink::dialects::ardupilotmega::{HEARTBEAT_DATA, MavAutopilot, MavModeFlag, MavType};
    use test_bus::TestBus;

    const BAUD: u32 = 1_000_000;

    /// The daemon and the `dynamixel` crate's simulated bus, woken every millisecond as the
    /// contract says.
    struct Rig {
        daemon: Daemon,
        bus: TestBus,
        t: f64,
    }

    impl Rig {
        fn new() -> Self {
            let config = Config::default();
            let core = Core::new(
                CoreSettings::from_config(&config).unwrap(),
                Box::new(ArmModel::new(&config)),
                Box::new(SolverPlanner::new(&config).unwrap()),
                0.0,
            )
            .unwrap();
            let timing = Timing {
                return_delay_s: 0.0,
                ..Timing::new(BAUD)
            };
            Self {
                daemon: Daemon::new(core, timing, ReadForms::FAST_BLOCK),
                bus: TestBus::new(BAUD),
                t: 0.0,
            }
        }

        fn wake(&mut self, inputs: &[(MavHeader, MavMessage)]) -> Vec<MavMessage> {
            for (h, m) in inputs {
                self.daemon.handle_mavlink(self.t, h, m, false);
            }
            for bytes in self.bus.arrived(self.t) {
                self.daemon.handle_servo_bytes(&bytes);
            }
            self.daemon.handle_timeout(self.t);
            let mut out = Vec::new();
            while self.daemon.poll_servo_transmit(&mut out) {}
            self.bus.send(&out, self.t);
            let sent = std::iter::from_fn(|| self.daemon.poll_mavlink()).collect();
            self.t += 0.001;
            sent
        }
    }

    fn autopilot() -> (MavHeader, MavMessage) {
        // Disarmed (on the ground): the idle arm goes home at the return speed.
        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            mavtype: MavType::MAV_TYPE_HEXAROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode: MavModeFlag::empty(),
            ..Default::default()
        });
        let header = MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: 0,
        };
        (header, hb)
    }

    /// Each cycle's read goes out, its replies come back through the port and reach the core
    /// at a later wake-up; the idle arm's goals go out; a log record per cycle.
    #[test]
    fn cycles_read_the_servos_and_the_positions_reach_the_core() {
        let mut rig = Rig::new();
        rig.wake(&[autopilot()]);
        for _ in 0..50 {
            rig.wake(&[]);
        }
        // The servos start at 0 rad and the idle arm heads home slowly: what was read is
        // close to what was commanded a cycle before.
        let q = rig.daemon.core().measured_pose().expect("positions read");
        let q_cmd = rig.daemon.core().commanded_pose().expect("goals commanded");
        for j in 0..4 {
            assert!((q[j] - q_cmd[j]).abs() < 0.01, "{q:?} against {q_cmd:?}");
        }
        assert!(
            q_cmd.iter().any(|v| v.abs() > 0.005),
            "moving home: {q_cmd:?}"
        );
        let records = std::iter::from_fn(|| rig.daemon.poll_log()).count();
        assert!(
            (5..=7).contains(&records),
            "{records} cycles in 51 ms at 100 Hz"
        );
        assert!(rig.daemon.poll_timeout() > rig.t - 0.001);
    }

    /// Each hardware error bit, raised in the simulated bus's servo 12 under its factory
    /// Shutdown, and a reboot, through the bus schedule: the bits the servo turns its torque
    /// off for (overheating, electrical shock, overload: off at once), the encoder's (torque
    /// on) and a reboot (torque off, no error left: the servo still at its goal) are a fault
    /// naming the servo within a
    /// health read's period and two cycles; an input-voltage alarm is a warning, once, and the
    /// arm goes on being commanded; cleared, the warning is said to be.
    #[test]
    fn each_hardware_error_bit_and_a_reboot_through_the_bus() {
        use crate::core::SupervisorState;
        use crate::core::servo_health::HEALTH_READ_PERIOD_S;
        use dynamixel::xm430::hardware_error::{
            ELECTRICAL_SHOCK, ENCODER, INPUT_VOLTAGE, OVERHEATING, OVERLOAD,
        };
        let texts = |sent: &[MavMessage]| -> Vec<String> {
            sent.iter()
                .filter_map(|m| match m {
                    MavMessage::STATUSTEXT(s) => Some(crate::core::name_of(&s.text)),
                    _ => None,
                })
                .collect()
        };
        let bound_s = HEALTH_READ_PERIOD_S + 0.02;
        let faults: [(Option<u8>, &str); 5] = [
            (Some(OVERHEATING), "servo 12 off: overheat"),
            (Some(ENCODER), "servo 12 encoder"),
            (Some(ELECTRICAL_SHOCK), "servo 12 off: shock"),
            (Some(OVERLOAD), "servo 12 off: overload"),
            (None, "servo 12 torque off"),
        ];
        for (bit, why) in faults {
            let mut rig = Rig::new();
            rig.wake(&[autopilot()]);
            for _ in 0..300 {
                rig.wake(&[]);
            }
            assert_eq!(rig.daemon.core().state(), SupervisorState::Idle);
            let t0 = rig.t;
            let servo = rig.bus.bus.servo_mut(12).unwrap();
            match bit {
                Some(b) => servo.inject_hardware_error(b),
                None => servo.reboot(t0),
            }
            let mut sent = Vec::new();
            while rig.daemon.core().state() != SupervisorState::Fault {
                assert!(rig.t - t0 < bound_s, "{why}: no fault within {bound_s} s");
                sent.extend(rig.wake(&[]));
            }
            sent.extend(rig.wake(&[]));
            let said = texts(&sent);
            assert!(
                said.iter()
                    .any(|t| *t == format!("AADC: idle -> fault: {why}")),
                "{said:?}"
            );
        }
        // The input-voltage alarm: no fault, the arm still commanded, one warning.
        let mut rig = Rig::new();
        rig.wake(&[autopilot()]);
        for _ in 0..300 {
            rig.wake(&[]);
        }
        let t0 = rig.t;
        let goals = |rig: &Rig| rig.bus.bus.servo(12).unwrap().goal_position_rad();
        let before = goals(&rig);
        rig.bus
            .bus
            .servo_mut(12)
            .unwrap()
            .inject_hardware_error(INPUT_VOLTAGE);
        let mut sent = Vec::new();
        while rig.t - t0 < 1.0 {
            sent.extend(rig.wake(&[]));
        }
        assert_eq!(rig.daemon.core().state(), SupervisorState::Idle);
        assert_ne!(goals(&rig), before, "the warned servo still goes home");
        let said = texts(&sent);
        let warning = "AADC: servo 12 voltage warning: swinging on";
        assert_eq!(said.iter().filter(|t| *t == warning).count(), 1, "{said:?}");
        assert_eq!(rig.daemon.core().counters().servo_warnings, 1);
        rig.bus
            .bus
            .servo_mut(12)
            .unwrap()
            .clear_hardware_error(INPUT_VOLTAGE);
        let mut sent = Vec::new();
        for _ in 0..200 {
            sent.extend(rig.wake(&[]));
        }
        assert!(
            texts(&sent).contains(&"AADC: servo 12 warning cleared".to_string()),
            "{:?}",
            texts(&sent)
        );
        assert_eq!(rig.daemon.core().state(), SupervisorState::Idle);
    }

    /// A gripper write the servo does not acknowledge comes out as an event for the driver.
    #[test]
    fn an_unacknowledged_gripper_write_is_an_event() {
        let mut rig = Rig::new();
        rig.wake(&[autopilot()]);
        rig.bus.bus.servo_mut(15).unwrap().faults.disconnected = true;
        let release = crate::core::messages::gripper_release(1, 191);
        let (header, _) = autopilot();
        rig.wake(&[(header, release)]);
        assert_eq!(rig.daemon.poll_event(), None, "still waiting for the reply");
        for _ in 0..30 {
            rig.wake(&[]);
        }
        match rig.daemon.poll_event() {
            Some(Event::GripperFailed { id: 15, .. }) => {}
            other => panic!("expected the gripper's failure, got {other:?}"),
        }
    }
}
