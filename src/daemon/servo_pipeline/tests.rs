//! The pipeline against the simulated bus of the `dynamixel` crate: its bytes go to the
//! servos, their replies come back when the bus model says they arrive.

use super::*;
use crate::core::{ServoFailure, ServoReading};
use crate::daemon::test_bus::TestBus;

const IDS: [u8; 4] = [11, 12, 13, 14];
const BAUD: u32 = 1_000_000;

/// The pipeline and a bus, polled every `period_s` as the shell does on its wake-ups.
struct Loop {
    pipeline: ServoPipeline,
    bus: TestBus,
    /// What each wake-up wrote.
    sent: Vec<Vec<u8>>,
    /// Reply bytes delivered.
    received: usize,
}

impl Loop {
    fn new(mode: ReadMode) -> Self {
        Loop::with_forms(ReadForms {
            positions: mode,
            health: HealthForm::Block,
        })
    }

    fn with_forms(forms: ReadForms) -> Self {
        Self {
            pipeline: ServoPipeline::new(Timing::new(BAUD), forms),
            bus: TestBus::new(BAUD),
            sent: Vec::new(),
            received: 0,
        }
    }

    /// A first cycle (goals 2048) sent at 0, whose read servo 14 answers 6 ms late.
    fn with_a_late_read() -> Self {
        let mut l = Loop::new(ReadMode::Fast);
        l.bus.bus.servo_mut(14).unwrap().faults.extra_delay_s = 0.006;
        l.cycle(2048);
        l.wake(0.0);
        l
    }

    /// The replies that have arrived by `t` go in.
    fn deliver(&mut self, t: f64) {
        for bytes in self.bus.arrived(t) {
            self.received += bytes.len();
            self.pipeline.on_bytes(&bytes);
        }
    }

    /// One wake-up at `t`: what arrived goes in, the pipeline is polled, its bytes go out.
    fn wake(&mut self, t: f64) -> Option<BusEvent> {
        self.deliver(t);
        let mut out = Vec::new();
        let event = self.pipeline.poll(t, &mut out);
        self.bus.send(&out, t);
        self.sent.push(out);
        event
    }

    fn cycle(&mut self, goals_raw: i32) {
        let goals = IDS.iter().map(|id| (*id, goals_raw)).collect();
        self.pipeline.submit(ServoRequest::WriteGoals { goals });
        self.pipeline
            .submit(ServoRequest::ReadPositions { ids: IDS.to_vec() });
    }
}

fn positions(event: Option<BusEvent>) -> Vec<(u8, Result<ServoReading, ServoFailure>)> {
    match event {
        Some(BusEvent::Readings(r)) => r.outcomes,
        other => panic!("expected readings, got {other:?}"),
    }
}

/// Goals go out with the read; the positions come back at the next wake-up, and they are
/// where the servos have moved to.
#[test]
fn goals_and_reads_go_out_together_and_positions_come_at_the_next_wake_up() {
    for mode in [ReadMode::Fast, ReadMode::Plain] {
        let mut l = Loop::new(mode);
        l.cycle(2100);
        assert_eq!(l.wake(0.0), None, "nothing has been read yet");
        assert!(l.bus.replies_pending(), "the read was sent");
        let mut last = Vec::new();
        for k in 1..200 {
            l.cycle(2100);
            let event = l.wake(k as f64 * 0.005);
            last = positions(event);
        }
        assert_eq!(last.len(), 4);
        for (id, r) in &last {
            let raw = r.as_ref().unwrap().position_raw;
            assert!((raw - 2100).abs() <= 1, "{mode:?} servo {id} at {raw}");
        }
    }
}

/// Servos that say nothing get a timeout once the deadline has passed; the next cycle's read
/// waits until then, its goals do not.
#[test]
fn silence_ends_in_no_reply_after_the_deadline() {
    let mut l = Loop::new(ReadMode::Fast);
    for id in IDS {
        l.bus.bus.servo_mut(id).unwrap().faults.disconnected = true;
    }
    l.cycle(2048);
    l.wake(0.0);
    // Within the 10 ms margin: still waiting for the read, but its replies' time on the
    // bus is over, so the goals go out (and only they).
    l.cycle(2050);
    assert_eq!(l.wake(0.005), None);
    let mut goals = Vec::new();
    let reg = &xm430::GOAL_POSITION;
    let data = IDS.iter().map(|id| (*id, 2050i32.to_le_bytes().to_vec()));
    Instruction::SyncWrite {
        address: reg.address,
        length: u16::from(reg.size),
        data: data.collect(),
    }
    .encode_into(&mut goals)
    .unwrap();
    assert_eq!(
        l.sent.last(),
        Some(&goals),
        "the goals, without waiting for the read, and no second read while the first waits"
    );
    let event = l.wake(0.015);
    let outcomes = positions(event);
    assert!(
        outcomes
            .iter()
            .all(|(_, r)| matches!(r, Err(ServoFailure::NoReply))),
        "{outcomes:?}"
    );
    assert_eq!(l.pipeline.superseded_goals(), 0);
}

/// Requests queued while the bus is busy coalesce: only the newest goals go out, once the
/// read's replies are off the bus by its timing (and no earlier: the driver is told when).
#[test]
fn goals_queued_while_busy_coalesce_to_the_newest() {
    let mut l = Loop::with_a_late_read();
    l.cycle(2200);
    l.cycle(2300);
    assert_eq!(l.pipeline.superseded_goals(), 1);
    let goal = |l: &Loop| l.bus.bus.servo(11).unwrap().get(&xm430::GOAL_POSITION);
    let quiet_s = l
        .pipeline
        .poll_timeout()
        .expect("goals wait for a quiet bus");
    // Four factory-default 500 µs Return Delay Times, the wire and the guard: before the
    // next cycle.
    assert!(quiet_s > 0.003 && quiet_s < 0.005, "{quiet_s}");
    assert_eq!(l.wake(quiet_s - 1e-4), None, "the read is still on its way");
    assert_eq!(
        goal(&l),
        2048,
        "nothing goes out while the replies may be on the bus"
    );
    assert_eq!(l.wake(quiet_s), None, "the read is still on its way");
    assert_eq!(
        goal(&l),
        2300,
        "the newest goals went out once the bus was quiet"
    );
    assert_eq!(l.pipeline.poll_timeout(), None);
    positions(l.wake(0.011));
    for k in 3..300 {
        l.cycle(2300);
        l.wake(k as f64 * 0.005);
    }
    assert_eq!(goal(&l), 2300);
}

/// A late reply to a read that timed out is not taken for the next read's.
#[test]
fn a_late_reply_is_dropped_not_taken_for_the_next_one() {
    let mut l = Loop::new(ReadMode::Fast);
    l.bus.bus.servo_mut(11).unwrap().faults.extra_delay_s = 0.020;
    l.cycle(2048);
    l.wake(0.0);
    let first = positions(l.wake(0.015));
    assert!(first.iter().all(|(_, r)| r.is_err()), "{first:?}");
    // The late reply arrives at about 0.021, while nothing waits for it.
    l.bus.bus.servo_mut(11).unwrap().faults.extra_delay_s = 0.0;
    assert_eq!(l.wake(0.0215), None);
    l.cycle(2048);
    l.wake(0.022);
    let second = positions(l.wake(0.030));
    assert!(second.iter().all(|(_, r)| r.is_ok()), "{second:?}");
}

/// A servo that rebooted (torque off, profile at its defaults) gets the restore's Sync
/// Writes before the next goals and follows them again; the other servos keep their settings.
#[test]
fn a_restore_torques_a_rebooted_servo_on_with_its_profile_before_the_goals() {
    let servos = crate::config::ServoConfig::default();
    let mut l = Loop::new(ReadMode::Fast);
    let rebooted = l.bus.bus.servo_mut(12).unwrap();
    let reg = &xm430::PROFILE_ACCELERATION;
    let configured = i64::from(servos.profile_acceleration_raw);
    rebooted
        .write(reg.address, &reg.encode(configured), 0.0)
        .unwrap();
    rebooted.reboot(0.0);
    assert!(!rebooted.torque_enabled());
    assert_ne!(rebooted.get(reg), configured);
    l.pipeline.submit(ServoRequest::Restore {
        writes: crate::servo_setup::restore(&servos),
    });
    l.cycle(2300);
    l.wake(0.001);
    let mut last = Vec::new();
    for k in 1..100 {
        l.cycle(2300);
        if let Some(event) = l.wake(0.001 + 0.01 * f64::from(k)) {
            last = positions(Some(event));
        }
    }
    for id in IDS {
        let servo = l.bus.bus.servo(id).unwrap();
        assert!(servo.torque_enabled(), "servo {id}");
        let want = i64::from(if id == servos.joint_ids[0] {
            servos.base_profile_acceleration_raw
        } else {
            servos.profile_acceleration_raw
        });
        assert_eq!(servo.get(&xm430::PROFILE_ACCELERATION), want, "servo {id}");
    }
    assert!(
        last.iter()
            .all(|(_, r)| r.as_ref().is_ok_and(|r| (r.position_raw - 2300).abs() <= 1)),
        "{last:?}"
    );
}

/// Gripper writes go out in order, each acknowledged; a refused one is reported.
#[test]
fn gripper_writes_are_acknowledged_and_failures_reported() {
    let mut l = Loop::new(ReadMode::Fast);
    l.pipeline
        .submit(ServoRequest::WriteGripper { id: 15, raw: 2500 });
    l.wake(0.0);
    assert_eq!(l.wake(0.005), None, "acknowledged");
    assert_eq!(
        l.bus.bus.servo(15).unwrap().get(&xm430::GOAL_POSITION),
        2500
    );
    l.bus.bus.servo_mut(15).unwrap().faults.disconnected = true;
    l.pipeline
        .submit(ServoRequest::WriteGripper { id: 15, raw: 2000 });
    l.wake(0.010);
    match l.wake(0.030) {
        Some(BusEvent::GripperFailed { id: 15, .. }) => {}
        other => panic!("expected a gripper failure, got {other:?}"),
    }
}

/// Replies are matched by ID: a servo that is not on the bus gets no reply, never another's
/// position.
#[test]
fn a_missing_servo_is_no_reply_not_anothers_position() {
    let mut l = Loop::new(ReadMode::Fast);
    l.pipeline
        .submit(ServoRequest::ReadPositions { ids: vec![11, 42] });
    l.wake(0.0);
    let outcomes = positions(l.wake(0.015));
    assert_eq!(outcomes[0].0, 11);
    assert_eq!(outcomes[0].1.as_ref().unwrap().position_raw, 2048);
    assert_eq!(outcomes[1].0, 42);
    assert!(outcomes[1].1.is_err(), "{outcomes:?}");
}

/// A read still queued when a cycle runs (the one before it came back late) goes out after
/// the cycle's goals, once, with the cycle's: the Sync Write never waits behind a read sent
/// just before it.
#[test]
fn a_queued_read_goes_after_the_next_cycles_goals() {
    let mut l = Loop::with_a_late_read();
    // The next cycle: its goals go out (the bus is quiet), its read waits for the late reply.
    l.cycle(2100);
    assert_eq!(l.wake(0.005), None);
    l.bus.bus.servo_mut(14).unwrap().faults.extra_delay_s = 0.0;
    // The late reply is in by the next cycle's wake-up: the driver takes the outcome, runs the
    // cycle, then transmits.
    let t = 0.010;
    l.deliver(t);
    positions(l.pipeline.poll_outcome(t));
    l.cycle(2200);
    let mut out = Vec::new();
    l.pipeline.transmit(t, &mut out);
    let mut decoder = dynamixel::protocol::Decoder::new();
    decoder.push(&out);
    let mut instructions = Vec::new();
    while let Some(packet) = decoder.next_packet() {
        instructions.push(packet.unwrap().instruction);
    }
    let sync_write = 0x83;
    let fast_sync_read = 0x8A;
    assert_eq!(
        instructions,
        vec![sync_write, fast_sync_read],
        "goals first, one read"
    );
}

/// Once a read is answered in full and nothing is in flight, no byte is awaited; after one
/// that timed out, the late replies are, until the next instruction goes out, and they are
/// dropped, not taken for its replies.
#[test]
fn bytes_are_awaited_with_nothing_in_flight_only_after_a_timeout() {
    let mut l = Loop::new(ReadMode::Fast);
    l.cycle(2048);
    l.wake(0.0);
    positions(l.wake(0.005));
    assert!(!l.pipeline.awaits_bytes(0.005), "answered in full");
    assert!(!l.pipeline.awaits_bytes(0.009));
    // Servo 14 answers 20 ms late, after the read's deadline (its replies' time on the bus
    // plus the 10 ms margin).
    let mut l = Loop::new(ReadMode::Fast);
    l.bus.bus.servo_mut(14).unwrap().faults.extra_delay_s = 0.020;
    l.cycle(2048);
    l.wake(0.0);
    let outcomes = positions(l.wake(0.015));
    assert!(
        outcomes.iter().any(|(id, r)| *id == 14 && r.is_err()),
        "{outcomes:?}"
    );
    assert!(
        l.pipeline.awaits_bytes(0.015),
        "servo 14's reply may still come"
    );
    // It comes and is dropped; the next read's replies are the servos' own.
    l.deliver(0.025);
    l.bus.bus.servo_mut(14).unwrap().faults.extra_delay_s = 0.0;
    l.cycle(2100);
    l.wake(0.025);
    let outcomes = positions(l.wake(0.030));
    assert!(outcomes.iter().all(|(_, r)| r.is_ok()), "{outcomes:?}");
    assert!(!l.pipeline.awaits_bytes(0.030), "answered in full");
}

/// A driver that reads the port only while the pipeline awaits bytes loses nothing: the
/// same outcomes come at the same wake-ups as when it reads at every one, with fewer reads
/// (a cycle every 5 ms, a wake-up every 0.5 ms: none while a read's replies cannot be in).
#[test]
fn reading_only_while_bytes_are_awaited_loses_nothing() {
    let run = |gated: bool| {
        let mut l = Loop::new(ReadMode::Fast);
        let (mut events, mut reads) = (Vec::new(), 0);
        for k in 0..400 {
            let t = f64::from(k) * 0.0005;
            if k % 10 == 0 {
                l.cycle(2048 + k / 10);
            }
            if !gated || l.pipeline.awaits_bytes(t) {
                reads += 1;
                l.deliver(t);
            }
            if let Some(event) = l.wake(t) {
                events.push((k, event));
            }
        }
        (events, reads)
    };
    let (every, reads_every) = run(false);
    let (awaited, reads_awaited) = run(true);
    assert_eq!(every.len(), 40, "a reading per cycle");
    assert_eq!(awaited, every);
    assert!(
        reads_awaited < reads_every,
        "{reads_awaited} reads against {reads_every}"
    );
}

/// Servo 12 gets an input-voltage alarm (torque on), 13 an overload that turns it off, 14
/// reboots (torque off, no error).
fn injure(bus: &mut dynamixel::mock::MockBus) {
    use dynamixel::xm430::hardware_error::{INPUT_VOLTAGE, OVERLOAD};
    bus.servo_mut(12)
        .unwrap()
        .inject_hardware_error(INPUT_VOLTAGE);
    bus.servo_mut(13).unwrap().inject_hardware_error(OVERLOAD);
    bus.servo_mut(14).unwrap().reboot(0.0);
}

/// A health read's outcome says what [`injure`] did, servo 14 with Shutdown `shutdown_14`.
fn assert_injured(h: &ServoHealthReadings, shutdown_14: u8, what: &str) {
    use crate::core::ServoHealth;
    use dynamixel::xm430::hardware_error::{INPUT_VOLTAGE, OVERLOAD};
    let well = ServoHealth::WELL;
    let want = [
        (11, well),
        (
            12,
            ServoHealth {
                hardware_error: INPUT_VOLTAGE,
                ..well
            },
        ),
        (
            13,
            ServoHealth {
                torque_enabled: false,
                hardware_error: OVERLOAD,
                ..well
            },
        ),
        (
            14,
            ServoHealth {
                shutdown: shutdown_14,
                torque_enabled: false,
                hardware_error: 0,
            },
        ),
    ];
    for (id, health) in want {
        assert_eq!(h.of(id), Some(&Ok(health)), "{what} servo {id}");
    }
}

/// A health read goes out once the position read is answered and reads each servo's
/// Shutdown, Torque Enable and Hardware Error Status as the servo holds them (an input-voltage
/// alarm with the torque on, an overload that turned it off, a reboot), by either read.
#[test]
fn a_health_read_follows_the_position_read_and_reads_each_servos_registers() {
    for mode in [ReadMode::Fast, ReadMode::Plain] {
        let mut l = Loop::new(mode);
        injure(&mut l.bus.bus);
        let (h, parts) = one_health_read(&mut l);
        // Its cost on the bus: 18 + 56 bytes by Fast Sync Read (0.74 ms at 1 Mbaud, 10 bits a
        // byte), 18 + 4 × 19 by Sync Read.
        let want = match mode {
            ReadMode::Fast => (18, 56),
            ReadMode::Plain => (18, 76),
        };
        assert_eq!(parts, vec![want], "{mode:?}");
        assert_injured(&h, 0x34, &format!("{mode:?}"));
    }
}

/// A health read never holds a cycle's read back: it goes after the position read, and only
/// if by the bus's timing it is answered by its `by_s`; behind a read whose replies are late
/// it wakes the driver once when they should be in, then at the deadline, not at every poll
/// in between; once it could no longer be answered in time it waits for the next gap.
#[test]
fn a_health_read_goes_only_in_the_gap_before_the_next_cycle() {
    let health = |by_s| ServoRequest::ReadHealth {
        ids: IDS.to_vec(),
        by_s,
    };
    // Servo 14 answers 6 ms late; the health read must be answered by 20 ms.
    let mut l = Loop::with_a_late_read();
    l.pipeline.submit(health(0.020));
    let quiet_s = l
        .pipeline
        .poll_timeout()
        .expect("a wake-up for the health read");
    assert_eq!(l.wake(quiet_s), None, "servo 14's reply is late");
    let deadline_s = l.pipeline.poll_timeout().expect("then the deadline");
    assert!(deadline_s > quiet_s + 0.005, "{quiet_s} then {deadline_s}");
    let mut t = quiet_s;
    let readings = loop {
        t += 0.001;
        if let Some(e) = l.wake(t) {
            break e;
        }
    };
    assert_eq!(positions(Some(readings)).len(), 4);
    let health_out = |l: &Loop| l.sent.last().is_some_and(|b| b.len() > 8 && b[7] == 0x8A);
    assert!(health_out(&l), "the health read follows the positions");
    // The health read is late too: the next cycle's read waits for it, once.
    l.cycle(2048);
    let mut events = Vec::new();
    for k in 1..80 {
        events.extend(l.wake(t + 0.0005 * f64::from(k)));
        if events.len() == 2 {
            break;
        }
    }
    assert!(
        matches!(
            events.as_slice(),
            [BusEvent::Health(_), BusEvent::Readings(_)]
        ),
        "{events:?}"
    );

    // A health read that cannot be answered by its time stays queued, wakes nothing, and goes
    // in the next gap that has room.
    let mut l = Loop::new(ReadMode::Fast);
    let until_event = |l: &mut Loop, from_s: f64| {
        let mut t = from_s;
        loop {
            t += 0.0005;
            assert!(t < from_s + 0.02, "nothing came");
            if let Some(e) = l.wake(t) {
                return (t, e);
            }
        }
    };
    l.cycle(2048);
    l.wake(0.0);
    l.pipeline.submit(health(0.0015));
    assert_eq!(l.pipeline.poll_timeout(), None, "no room before 1.5 ms");
    let (t, readings) = until_event(&mut l, 0.0);
    positions(Some(readings));
    assert!(!health_out(&l), "not sent past its time");
    l.cycle(2048);
    l.wake(t + 0.005);
    l.pipeline.submit(health(t + 0.020));
    let (t, readings) = until_event(&mut l, t + 0.005);
    positions(Some(readings));
    assert!(health_out(&l), "sent in the next gap");
    match until_event(&mut l, t) {
        (_, BusEvent::Health(h)) => assert_eq!(h.outcomes.len(), 4),
        other => panic!("{other:?}"),
    }
}

/// A cycle and a health read of every joint from 0; the health read's outcome, and the bytes
/// each of its reads' requests and replies took on the bus.
fn one_health_read(l: &mut Loop) -> (ServoHealthReadings, Vec<(usize, usize)>) {
    l.cycle(2048);
    l.pipeline.submit(ServoRequest::ReadHealth {
        ids: IDS.to_vec(),
        by_s: f64::INFINITY,
    });
    l.wake(0.0);
    let quiet_s = l.pipeline.poll_timeout().expect("the health read waits");
    positions(l.wake(quiet_s));
    let mut parts = Vec::new();
    let mut part = (l.sent.last().unwrap().len(), l.received);
    for k in 1..40 {
        let sent_before = l.sent.len();
        let event = l.wake(quiet_s + 0.001 * f64::from(k));
        if l.sent.len() > sent_before && !l.sent.last().unwrap().is_empty() {
            parts.push((part.0, l.received - part.1));
            part = (l.sent.last().unwrap().len(), l.received);
        }
        if let Some(event) = event {
            let BusEvent::Health(h) = event else {
                panic!("expected the health read's outcome, got {event:?}");
            };
            parts.push((part.0, l.received - part.1));
            return (h, parts);
        }
    }
    panic!("no health read outcome");
}

/// Servos that refuse a read across the undefined 66-67: read apart (Torque Enable, then
/// Hardware Error Status, with Shutdown as start-up read it), the registers come as the
/// servos hold them, by either read, for the bus time the module documents.
#[test]
fn the_health_read_apart_reads_each_servos_registers_from_strict_servos() {
    for mode in [ReadMode::Fast, ReadMode::Plain] {
        let shutdown = vec![(11, 0x34), (12, 0x34), (13, 0x34), (14, 0x35)];
        let mut l = Loop::with_forms(ReadForms {
            positions: mode,
            health: HealthForm::Apart { shutdown },
        });
        for id in IDS {
            l.bus.bus.servo_mut(id).unwrap().faults.strict_reads = true;
        }
        injure(&mut l.bus.bus);
        let (h, parts) = one_health_read(&mut l);
        // Two reads of one byte: 2 × (18 + 28) bytes by Fast Sync Read (0.92 ms at 1 Mbaud, 10
        // bits a byte), 2 × (18 + 4 × 12) by Sync Read (1.32 ms).
        let want = match mode {
            ReadMode::Fast => vec![(18, 28); 2],
            ReadMode::Plain => vec![(18, 48); 2],
        };
        assert_eq!(parts, want, "{mode:?}");
        assert_injured(&h, 0x35, &format!("{mode:?}, Shutdown as start-up read it"));
    }
}

/// The block from a strict servo is refused: its outcome says so (error 7, Access), with the
/// Alert bit or without, for the core to say; the others' registers come as ever.
#[test]
fn a_refused_health_block_is_a_refusal_whatever_the_alert_bit() {
    use dynamixel::xm430::hardware_error::OVERLOAD;
    for mode in [ReadMode::Fast, ReadMode::Plain] {
        let mut l = Loop::new(mode);
        let bus = &mut l.bus.bus;
        for id in [12, 13] {
            bus.servo_mut(id).unwrap().faults.strict_reads = true;
        }
        bus.servo_mut(13).unwrap().inject_hardware_error(OVERLOAD);
        let (h, parts) = one_health_read(&mut l);
        assert_eq!(parts.len(), 1);
        assert!(h.of(11).unwrap().is_ok(), "{h:?}");
        for id in [12, 13] {
            assert_eq!(
                h.of(id),
                Some(&Err(ServoFailure::Refused { error_number: 7 })),
                "{mode:?} servo {id}"
            );
        }
    }
}

/// The core asks for the health read each cycle until it is answered: a read apart asked
/// again while its first part is in flight, and again once that is done, goes on with its
/// second part rather than starting over (which on a late host would never end).
#[test]
fn a_health_read_apart_asked_again_part_way_goes_on() {
    let shutdown = IDS.iter().map(|id| (*id, 0x34)).collect();
    let mut l = Loop::with_forms(ReadForms {
        positions: ReadMode::Fast,
        health: HealthForm::Apart { shutdown },
    });
    let ask = |l: &mut Loop| {
        l.pipeline.submit(ServoRequest::ReadHealth {
            ids: IDS.to_vec(),
            by_s: f64::INFINITY,
        })
    };
    l.cycle(2048);
    ask(&mut l);
    l.wake(0.0);
    let quiet_s = l.pipeline.poll_timeout().expect("the health read waits");
    positions(l.wake(quiet_s));
    // The address each Fast Sync Read of the health asks for.
    let address =
        |b: &Vec<u8>| (b.len() > 9 && b[7] == 0x8A).then(|| u16::from_le_bytes([b[8], b[9]]));
    let mut asked: Vec<u16> = l.sent.iter().filter_map(address).collect();
    assert_eq!(asked, vec![xm430::TORQUE_ENABLE.address]);
    ask(&mut l);
    let mut event = None;
    for k in 1..40 {
        event = l.wake(quiet_s + 0.0005 * f64::from(k));
        if event.is_some() {
            break;
        }
        if let Some(a) = l.sent.last().and_then(address) {
            asked.push(a);
            ask(&mut l);
        }
    }
    assert_eq!(
        asked,
        vec![
            xm430::TORQUE_ENABLE.address,
            xm430::HARDWARE_ERROR_STATUS.address
        ]
    );
    let Some(BusEvent::Health(h)) = event else {
        panic!("no health read outcome: {event:?}");
    };
    assert!(h.outcomes.iter().all(|(_, r)| r.is_ok()), "{h:?}");
}
