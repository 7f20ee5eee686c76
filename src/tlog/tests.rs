use super::*;
use mavlink::dialects::ardupilotmega::{HEARTBEAT_DATA, MavMessage};
use mavlink::{MAVLinkV2MessageRaw, MavHeader};

const T0_US: u64 = 1_765_000_000_000_000;

fn frame(sequence: u8) -> Vec<u8> {
    let mut raw = MAVLinkV2MessageRaw::new();
    let header = MavHeader {
        system_id: 1,
        component_id: 191,
        sequence,
    };
    raw.serialize_message(header, &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
    raw.raw_bytes().to_vec()
}

fn file(n: u8) -> Vec<u8> {
    let mut out = Vec::new();
    for i in 0..n {
        encode_record(&mut out, T0_US + u64::from(i) * 10_000, &frame(i));
    }
    out
}

#[test]
fn records_round_trip_with_big_endian_microseconds() {
    let bytes = file(3);
    assert_eq!(&bytes[..8], &T0_US.to_be_bytes());
    assert_eq!(bytes[8], 0xFD);
    let records: Vec<_> = TlogReader::new(&bytes).collect::<Result<_, _>>().unwrap();
    assert_eq!(records.len(), 3);
    assert_eq!(records[2].unix_us, T0_US + 20_000);
    assert_eq!(records[2].frame, frame(2).as_slice());
    assert_eq!(records[1].offset, 8 + frame(0).len());
}

#[test]
fn frame_lengths_follow_the_header() {
    assert_eq!(frame_len(&frame(0)), Some(frame(0).len()));
    // MAVLink 1: 6 header bytes + payload + 2; MAVLink 2 signed: 13 more.
    assert_eq!(frame_len(&[0xFE, 9]), Some(17));
    assert_eq!(frame_len(&[0xFD, 9, 0x01]), Some(12 + 9 + 13));
    assert_eq!(frame_len(&[0x00, 9, 0]), None);
    assert_eq!(frame_len(&[0xFD]), None);
}

#[test]
fn garbage_is_skipped_with_its_offset_and_reading_goes_on() {
    let mut bytes = file(2);
    let at = bytes.len();
    bytes.extend_from_slice(b"not a record at all");
    let good = file(2);
    bytes.extend_from_slice(&good);
    let items: Vec<_> = TlogReader::new(&bytes).collect();
    assert_eq!(items.len(), 5, "{items:?}");
    assert_eq!(
        items[2],
        Err(TlogDamage::Skipped {
            offset: at,
            len: 19
        })
    );
    assert!(items[3].is_ok() && items[4].is_ok());
}

#[test]
fn a_cut_last_record_is_reported_and_the_rest_read() {
    let mut bytes = file(3);
    let last = bytes.len() - (8 + frame(2).len());
    for cut in [1, 5, 8, 10, frame(2).len() + 7] {
        bytes.truncate(last + cut);
        let items: Vec<_> = TlogReader::new(&bytes).collect();
        assert_eq!(items.len(), 3, "cut {cut}: {items:?}");
        assert_eq!(
            items[2],
            Err(TlogDamage::Truncated {
                offset: last,
                len: cut
            }),
            "cut {cut}"
        );
        bytes = file(3);
    }
}

#[test]
fn a_file_that_is_not_a_tlog_is_one_skipped_run() {
    let text = b"t_s,state,qw\n0.0,idle,1.0\n".repeat(4);
    let items: Vec<_> = TlogReader::new(&text).collect();
    assert_eq!(
        items,
        vec![Err(TlogDamage::Skipped {
            offset: 0,
            len: text.len()
        })]
    );
    assert_eq!(TlogReader::new(&[]).count(), 0);
}

#[test]
fn a_clock_set_by_days_mid_file_keeps_every_record() {
    // A companion's clock at its last shutdown's time, set by NTP three weeks later.
    let mut bytes = Vec::new();
    for i in 0..6u8 {
        let step = if i >= 3 { 21 * 86_400 * 1_000_000 } else { 0 };
        encode_record(&mut bytes, T0_US + u64::from(i) * 10_000 + step, &frame(i));
    }
    let records: Vec<_> = TlogReader::new(&bytes).collect::<Result<_, _>>().unwrap();
    assert_eq!(records.len(), 6);
    assert_eq!(records[3].unix_us, T0_US + 30_000 + 21 * 86_400 * 1_000_000);
    // So is the last record alone after the step; a lone timestamp days away followed by no
    // record is not.
    let mut tail = file(3);
    encode_record(&mut tail, T0_US + 21 * 86_400 * 1_000_000, &frame(3));
    assert_eq!(TlogReader::new(&tail).filter(Result::is_ok).count(), 4);
    let mut stray = file(3);
    let at = stray.len();
    stray.extend_from_slice(&(T0_US + 21 * 86_400 * 1_000_000).to_be_bytes());
    stray.extend_from_slice(&frame(3)[..5]);
    stray.extend_from_slice(b"rubbish after it");
    stray.extend_from_slice(&file(2));
    let items: Vec<_> = TlogReader::new(&stray).collect();
    assert!(
        matches!(items[3], Err(TlogDamage::Skipped { offset, .. }) if offset == at),
        "{items:?}"
    );
    assert_eq!(items.iter().filter(|i| i.is_ok()).count(), 5);
}
