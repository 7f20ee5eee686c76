use super::*;
use crate::tlog::encode_record;
use mavlink::dialects::ardupilotmega::{ATTITUDE_QUATERNION_DATA, HEARTBEAT_DATA};

fn header(seq: u8) -> MavHeader {
    MavHeader {
        system_id: 1,
        component_id: 1,
        sequence: seq,
    }
}

fn attitude(ms: u32) -> MavMessage {
    MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
        time_boot_ms: ms,
        q1: 1.0,
        rollspeed: 0.25,
        ..Default::default()
    })
}

/// `n` records, alternating MAVLink 2 and 1, 10 ms apart.
fn tlog(n: u32) -> Vec<u8> {
    let mut out = Vec::new();
    for k in 0..n {
        let mut frame = Vec::new();
        if k % 2 == 0 {
            mavlink::write_v2_msg(&mut frame, header(k as u8), &attitude(10 * k)).unwrap();
        } else {
            mavlink::write_v1_msg(&mut frame, header(k as u8), &attitude(10 * k)).unwrap();
        }
        encode_record(
            &mut out,
            1_700_000_000_000_000 + 10_000 * u64::from(k),
            &frame,
        );
    }
    out
}

#[test]
fn mavlink_1_and_2_records_read_in_order_with_their_times() {
    let t = decode(&tlog(6), "a.tlog").unwrap();
    assert!(t.warnings.is_empty(), "{:?}", t.warnings);
    assert_eq!(t.frames.len(), 6);
    for (k, r) in t.frames.iter().enumerate() {
        assert_eq!(r.unix_us, 1_700_000_000_000_000 + 10_000 * k as u64);
        assert_eq!(r.message, attitude(10 * k as u32));
        assert_eq!(r.header.sequence, k as u8);
        let v = if k % 2 == 0 {
            MavlinkVersion::V2
        } else {
            MavlinkVersion::V1
        };
        assert_eq!(r.version, v);
    }
    let mut first = Vec::new();
    mavlink::write_v2_msg(&mut first, header(0), &attitude(0)).unwrap();
    assert_eq!(t.frames[1].offset, TIMESTAMP_BYTES + first.len());
}

#[test]
fn a_truncated_tlog_keeps_every_whole_record_and_names_the_offset() {
    let whole = tlog(5);
    let cut = &whole[..whole.len() - 7];
    let t = decode(cut, "cut.tlog").unwrap();
    assert_eq!(t.frames.len(), 4);
    assert_eq!(t.warnings.len(), 1);
    let start = decode(&whole, "whole").unwrap().frames[4].offset;
    assert!(
        t.warnings[0].starts_with(&format!(
            "cut.tlog: byte offset {start} (0.030 s into the recording): the last record is cut off"
        )),
        "{:?}",
        t.warnings
    );
}

#[test]
fn damage_in_the_middle_is_skipped_to_the_next_record() {
    let mut bytes = tlog(6);
    let t0 = decode(&bytes, "x").unwrap();
    let third = t0.frames[2].offset;
    bytes[third + 8 + 12] ^= 0x55; // a payload byte of record 2: its checksum fails
    let t = decode(&bytes, "d.tlog").unwrap();
    assert_eq!(t.frames.len(), 5, "{:?}", t.warnings);
    assert_eq!(t.warnings.len(), 1);
    let fourth = t0.frames[3].offset;
    assert!(
        t.warnings[0].starts_with(&format!(
            "d.tlog: byte offset {third} (0.020 s into the recording): a frame whose checksum does not match: skipped ({} bytes)",
            fourth - third
        )),
        "{:?}",
        t.warnings
    );
    // Garbage inserted between records.
    let mut bytes = tlog(4);
    let at = t0.frames[2].offset;
    bytes.splice(at..at, b"hello, not mavlink".iter().copied());
    let t = decode(&bytes, "g.tlog").unwrap();
    assert_eq!(t.frames.len(), 4, "{:?}", t.warnings);
    assert!(
        t.warnings[0].contains(&format!(
            "byte offset {at} (0.010 s into the recording): 18 bytes are not a tlog record"
        )),
        "{:?}",
        t.warnings
    );
}

#[test]
fn a_file_that_is_not_a_tlog_is_an_error_naming_it() {
    let csv = b"t_s,state,qw,qx,qy,qz\n0.0,idle,1,0,0,0\n".repeat(20);
    let e = decode(&csv, "flight.csv").unwrap_err().to_string();
    assert!(e.starts_with("flight.csv: not a tlog"), "{e}");
    assert!(
        decode(b"", "e.tlog")
            .unwrap_err()
            .to_string()
            .contains("empty")
    );
    assert!(decode(b"\0\0\0", "s.tlog").is_err());
}

#[test]
fn unknown_messages_are_counted_and_signed_frames_read() {
    let mut out = Vec::new();
    // A MAVLink 2 frame of message id 60123 (not in the dialect), 3-byte payload.
    let unknown = [
        0xFD, 3, 0, 0, 7, 1, 1, 0xDB, 0xEA, 0x00, 1, 2, 3, 0xAA, 0xBB,
    ];
    encode_record(&mut out, 1_700_000_000_000_000, &unknown);
    // A signed heartbeat: flag set, checksum over the flagged header, 13 signature bytes.
    let mut frame = Vec::new();
    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
    mavlink::write_v2_msg(&mut frame, header(9), &hb).unwrap();
    frame[2] = 0x01;
    let crc_at = frame.len() - 2;
    let crc = mavlink::calculate_crc(&frame[1..crc_at], MavMessage::extra_crc(0));
    frame[crc_at..].copy_from_slice(&crc.to_le_bytes());
    frame.extend_from_slice(&[0u8; 13]);
    encode_record(&mut out, 1_700_000_000_000_001, &frame);
    let t = decode(&out, "u.tlog").unwrap();
    assert!(t.warnings.is_empty(), "{:?}", t.warnings);
    assert_eq!(t.unknown, [(60123, 1)]);
    assert_eq!(t.frames.len(), 1);
    assert!(t.frames[0].signed);
    assert_eq!(t.frames[0].message, hb);
}
