//! The mock bus through its byte interface, decoded with the crate's own decoder.

use super::*;
use crate::protocol::status::split_fast_reply;
use crate::protocol::{Decoder, Status, verified_fast_blocks};

fn send(bus: &mut MockBus, i: &Instruction, t: f64) -> Vec<(f64, Vec<u8>)> {
    bus.receive(&i.encode().unwrap(), t)
}

fn statuses(replies: &[(f64, Vec<u8>)]) -> Vec<Status> {
    let mut d = Decoder::new();
    for (_, b) in replies {
        d.push(b);
    }
    d.filter_map(Result::ok)
        .map(|p| Status::from_packet(p).unwrap())
        .collect()
}

fn read(id: u8, r: &xm430::Register) -> Instruction {
    Instruction::Read {
        id,
        address: r.address,
        length: u16::from(r.size),
    }
}

fn write(id: u8, r: &xm430::Register, v: i64) -> Instruction {
    Instruction::Write {
        id,
        address: r.address,
        data: r.encode(v),
    }
}

#[test]
fn ping_reply_timing_is_request_wire_time_plus_return_delay_plus_reply_wire_time() {
    let mut bus = MockBus::new(&[1], 1_000_000);
    let r = send(&mut bus, &Instruction::Ping { id: 1 }, 2.0);
    assert_eq!(r.len(), 1);
    let s = &statuses(&r)[0];
    assert_eq!(s.params, [0xFC, 0x03, xm430::MOCK_FIRMWARE]);
    // 10 bytes out, 500 µs default Return Delay Time, 14 bytes back, 10 µs a byte.
    let expected = 2.0 + 10e-5 + 500e-6 + 14e-5;
    assert!((r[0].0 - expected).abs() < 1e-9, "{} vs {expected}", r[0].0);
}

#[test]
fn nobody_answers_an_unknown_id_or_a_wrong_baud() {
    let mut bus = MockBus::new(&[1, 2], 57_600);
    assert!(send(&mut bus, &Instruction::Ping { id: 3 }, 0.0).is_empty());
    send(&mut bus, &write(2, &xm430::BAUD_RATE, 3), 1.0);
    assert!(
        send(&mut bus, &Instruction::Ping { id: 2 }, 2.0).is_empty(),
        "ID 2 now listens at 1 Mbps"
    );
    assert_eq!(
        statuses(&send(
            &mut bus,
            &Instruction::Ping { id: BROADCAST_ID },
            3.0
        ))
        .len(),
        1
    );
}

#[test]
fn status_return_level_and_eeprom_lock() {
    let mut bus = MockBus::new(&[5], 1_000_000);
    let s = statuses(&send(&mut bus, &write(5, &xm430::TORQUE_ENABLE, 1), 0.0));
    assert_eq!(s[0].error, StatusByte(0));
    let s = statuses(&send(&mut bus, &write(5, &xm430::OPERATING_MODE, 1), 0.1));
    assert_eq!(s[0].error.code(), Some(ErrorCode::Access));
    send(&mut bus, &write(5, &xm430::STATUS_RETURN_LEVEL, 1), 0.2);
    assert!(
        send(&mut bus, &write(5, &xm430::LED, 1), 0.3).is_empty(),
        "level 1: no reply to Write"
    );
    let read = Instruction::Read {
        id: 5,
        address: xm430::LED.address,
        length: 1,
    };
    assert_eq!(statuses(&send(&mut bus, &read, 0.4))[0].params, [1]);
    send(&mut bus, &write(5, &xm430::STATUS_RETURN_LEVEL, 0), 0.5);
    assert!(
        send(&mut bus, &read, 0.6).is_empty(),
        "level 0: no reply to Read"
    );
    assert_eq!(
        statuses(&send(&mut bus, &Instruction::Ping { id: 5 }, 0.7)).len(),
        1,
        "Ping always"
    );
}

#[test]
fn sync_read_with_a_dropped_reply_keeps_the_others_and_their_order() {
    let mut bus = MockBus::new(&[11, 12, 13, 14], 1_000_000);
    for id in [11, 12, 13, 14] {
        send(&mut bus, &write(id, &xm430::RETURN_DELAY_TIME, 0), 0.0);
    }
    bus.servo_mut(12).unwrap().faults.drop_replies = 1;
    bus.servo_mut(13).unwrap().faults.corrupt_replies = 1;
    let req = Instruction::SyncRead {
        address: 132,
        length: 4,
        ids: vec![11, 12, 13, 14],
    };
    let replies = send(&mut bus, &req, 1.0);
    assert_eq!(replies.len(), 3);
    assert!(replies.windows(2).all(|w| w[0].0 < w[1].0));
    let mut d = Decoder::new();
    for (_, b) in &replies {
        d.push(b);
    }
    let items: Vec<_> = d.collect();
    assert_eq!(items[0].as_ref().unwrap().id, 11);
    assert!(
        items
            .iter()
            .any(|i| matches!(i, Err(DecodeError::BadCrc { id: 13, .. })))
    );
    assert_eq!(items.last().unwrap().as_ref().unwrap().id, 14);
    // The faults were one-shot.
    assert_eq!(statuses(&send(&mut bus, &req, 2.0)).len(), 4);
}

#[test]
fn fast_sync_read_is_one_packet_and_a_silent_servo_cuts_it_short() {
    let mut bus = MockBus::new(&[11, 12, 13], 1_000_000);
    bus.servo_mut(12).unwrap().place_at_rad(0.5);
    let req = Instruction::FastSyncRead {
        address: 132,
        length: 4,
        ids: vec![11, 12, 13],
    };
    let replies = send(&mut bus, &req, 0.0);
    assert_eq!(replies.len(), 1);
    let packet = Decoder::new().chain_push(&replies[0].1).unwrap();
    let blocks = split_fast_reply(&packet, &[4, 4, 4]).unwrap();
    let raw: Vec<i32> = blocks
        .iter()
        .map(|b| i32::from_le_bytes(b.data.clone().try_into().unwrap()))
        .collect();
    assert_eq!(raw, [2048, 2048 + 326, 2048]);
    bus.servo_mut(12).unwrap().faults.disconnected = true;
    let cut = send(&mut bus, &req, 1.0);
    let got = verified_fast_blocks(&cut[0].1, &[4, 4, 4]);
    assert_eq!(got.len(), 1);
    assert_eq!(got[0].id, 11);
}

#[test]
fn broadcast_ping_answers_in_id_order_and_broadcast_write_is_silent() {
    let mut bus = MockBus::new(&[15, 11, 13], 1_000_000);
    let ids: Vec<u8> = statuses(&send(
        &mut bus,
        &Instruction::Ping { id: BROADCAST_ID },
        0.0,
    ))
    .iter()
    .map(|s| s.id)
    .collect();
    assert_eq!(ids, [11, 13, 15]);
    assert!(send(&mut bus, &write(BROADCAST_ID, &xm430::LED, 1), 1.0).is_empty());
    assert!(
        bus.ids()
            .iter()
            .all(|&id| bus.servo(id).unwrap().get(&xm430::LED) == 1)
    );
}

#[test]
fn overload_sets_the_alert_bit_until_reboot() {
    let mut bus = MockBus::new(&[11], 1_000_000);
    send(&mut bus, &write(11, &xm430::TORQUE_ENABLE, 1), 0.0);
    bus.servo_mut(11)
        .unwrap()
        .inject_hardware_error(xm430::hardware_error::OVERLOAD);
    let s = statuses(&send(
        &mut bus,
        &read(11, &xm430::HARDWARE_ERROR_STATUS),
        0.1,
    ));
    assert!(s[0].error.alert());
    assert_eq!(s[0].params, [xm430::hardware_error::OVERLOAD]);
    send(&mut bus, &Instruction::Reboot { id: 11 }, 0.2);
    let s = statuses(&send(
        &mut bus,
        &read(11, &xm430::HARDWARE_ERROR_STATUS),
        0.3,
    ));
    assert!(!s[0].error.alert());
    assert_eq!(s[0].params, [0]);
}

#[test]
fn corrupt_instruction_gets_a_crc_error_and_garbage_is_ignored() {
    let mut bus = MockBus::new(&[1], 1_000_000);
    let mut bytes = Instruction::Ping { id: 1 }.encode().unwrap();
    bytes[7] = 0x02;
    let mut stream = vec![0x00, 0xFF, 0x42];
    stream.extend(bytes);
    let s = statuses(&bus.receive(&stream, 0.0));
    assert_eq!(s[0].error.code(), Some(ErrorCode::Crc));
    let unknown = crate::protocol::encode_packet(1, 0x77, &[]).unwrap();
    assert_eq!(
        statuses(&bus.receive(&unknown, 1.0))[0].error.code(),
        Some(ErrorCode::Instruction)
    );
}

#[test]
fn sync_write_moves_every_servo_and_the_sitl_sees_the_kinematics() {
    let mut bus = MockBus::new(&[11, 12], 1_000_000);
    for id in [11, 12] {
        send(&mut bus, &write(id, &xm430::DRIVE_MODE, 4), 0.0);
        send(&mut bus, &write(id, &xm430::PROFILE_VELOCITY, 200), 0.0);
        send(&mut bus, &write(id, &xm430::PROFILE_ACCELERATION, 50), 0.0);
        send(&mut bus, &write(id, &xm430::TORQUE_ENABLE, 1), 0.0);
    }
    let goal = |rad: f64| xm430::rad_to_raw(rad).unwrap().to_le_bytes().to_vec();
    let sw = Instruction::SyncWrite {
        address: 116,
        length: 4,
        data: vec![(11, goal(0.3)), (12, goal(-0.2))],
    };
    assert!(send(&mut bus, &sw, 1.0).is_empty());
    bus.advance(1.02);
    let s = bus.servo(11).unwrap();
    assert!(s.present_velocity_rad_s() > 0.0 && s.present_acceleration_rad_s2() > 0.0);
    bus.advance(1.5);
    assert!((bus.servo(11).unwrap().present_position_rad() - 0.3).abs() < 2e-3);
    assert!((bus.servo(12).unwrap().present_position_rad() + 0.2).abs() < 2e-3);
    assert_eq!(bus.servo(12).unwrap().present_velocity_rad_s(), 0.0);
}

trait ChainPush {
    fn chain_push(self, bytes: &[u8]) -> Option<Packet>;
}

impl ChainPush for Decoder {
    fn chain_push(mut self, bytes: &[u8]) -> Option<Packet> {
        self.push(bytes);
        self.next_packet().and_then(Result::ok)
    }
}
