//! The codec against the e-manual's byte examples (as listed in the reference) and the
//! decoder against broken streams.

use super::*;

pub(crate) fn hex(s: &str) -> Vec<u8> {
    s.split_whitespace()
        .map(|b| u8::from_str_radix(b, 16).unwrap())
        .collect()
}

fn decode_all(bytes: &[u8]) -> Vec<Result<Packet, DecodeError>> {
    let mut d = Decoder::new();
    d.push(bytes);
    d.collect()
}

#[test]
fn ping_example() {
    assert_eq!(
        Instruction::Ping { id: 1 }.encode().unwrap(),
        hex("FF FF FD 00 01 03 00 01 19 4E")
    );
}

#[test]
fn ping_reply_example_decodes_to_model_1030_firmware_38() {
    let got = decode_all(&hex("FF FF FD 00 01 07 00 55 00 06 04 26 65 5D"));
    let status = Status::from_packet(got[0].clone().unwrap()).unwrap();
    assert_eq!(
        status,
        Status {
            id: 1,
            error: StatusByte(0),
            params: vec![0x06, 0x04, 0x26]
        }
    );
    assert_eq!(
        u16::from_le_bytes([status.params[0], status.params[1]]),
        1030
    );
    let mut re = Vec::new();
    status.encode_into(&mut re).unwrap();
    assert_eq!(re, hex("FF FF FD 00 01 07 00 55 00 06 04 26 65 5D"));
}

#[test]
fn write_goal_position_example_and_its_reply() {
    let w = Instruction::Write {
        id: 1,
        address: 116,
        data: 512u32.to_le_bytes().to_vec(),
    };
    assert_eq!(
        w.encode().unwrap(),
        hex("FF FF FD 00 01 09 00 03 74 00 00 02 00 00 CA 89")
    );
    let reply = Status {
        id: 1,
        error: StatusByte(0),
        params: vec![],
    };
    let mut re = Vec::new();
    reply.encode_into(&mut re).unwrap();
    assert_eq!(re, hex("FF FF FD 00 01 04 00 55 00 A1 0C"));
}

#[test]
fn open_manipulator_examples() {
    let w = Instruction::Write {
        id: 11,
        address: 116,
        data: 2048u32.to_le_bytes().to_vec(),
    };
    assert_eq!(
        w.encode().unwrap(),
        hex("FF FF FD 00 0B 09 00 03 74 00 00 08 00 00 C0 49")
    );
    let sr = Instruction::SyncRead {
        address: 132,
        length: 4,
        ids: vec![11, 12, 13, 14, 15],
    };
    assert_eq!(
        sr.encode().unwrap(),
        hex("FF FF FD 00 FE 0C 00 82 84 00 04 00 0B 0C 0D 0E 0F 32 16")
    );
}

#[test]
fn every_instruction_round_trips_through_the_decoder() {
    let all = vec![
        Instruction::Ping { id: 3 },
        Instruction::Read {
            id: 3,
            address: 132,
            length: 4,
        },
        Instruction::Write {
            id: 3,
            address: 116,
            data: vec![0xFF, 0xFF, 0xFD, 0x00],
        },
        Instruction::RegWrite {
            id: 3,
            address: 65,
            data: vec![1],
        },
        Instruction::Action { id: BROADCAST_ID },
        Instruction::FactoryReset {
            id: 3,
            mode: FactoryReset::KeepIdAndBaud,
        },
        Instruction::Reboot { id: 3 },
        Instruction::Clear { id: 3 },
        Instruction::ControlTableBackup {
            id: 3,
            op: Backup::Restore,
        },
        Instruction::SyncRead {
            address: 132,
            length: 4,
            ids: vec![1, 2],
        },
        Instruction::SyncWrite {
            address: 116,
            length: 4,
            data: vec![(1, vec![0, 8, 0, 0]), (2, vec![0xFF, 0xFF, 0xFD, 0])],
        },
        Instruction::FastSyncRead {
            address: 132,
            length: 4,
            ids: vec![1, 2],
        },
        Instruction::BulkRead {
            items: vec![
                BulkReadItem {
                    id: 1,
                    address: 132,
                    length: 4,
                },
                BulkReadItem {
                    id: 2,
                    address: 126,
                    length: 2,
                },
            ],
        },
        Instruction::BulkWrite {
            items: vec![
                BulkWriteItem {
                    id: 1,
                    address: 116,
                    data: vec![0, 8, 0, 0],
                },
                BulkWriteItem {
                    id: 2,
                    address: 65,
                    data: vec![1],
                },
            ],
        },
        Instruction::FastBulkRead {
            items: vec![BulkReadItem {
                id: 1,
                address: 132,
                length: 4,
            }],
        },
    ];
    let mut stream = Vec::new();
    for i in &all {
        i.encode_into(&mut stream).unwrap();
    }
    let decoded: Vec<Instruction> = decode_all(&stream)
        .into_iter()
        .map(|p| Instruction::parse(&p.unwrap()).unwrap())
        .collect();
    assert_eq!(decoded, all);
}

#[test]
fn encoding_refuses_inconsistent_requests() {
    let sw = Instruction::SyncWrite {
        address: 116,
        length: 4,
        data: vec![(1, vec![0, 0])],
    };
    assert!(matches!(
        sw.encode(),
        Err(EncodeError::DataLength {
            expected: 4,
            got: 2,
            ..
        })
    ));
    assert!(matches!(
        Instruction::SyncRead {
            address: 0,
            length: 1,
            ids: vec![]
        }
        .encode(),
        Err(EncodeError::Empty(_))
    ));
    assert_eq!(
        Instruction::SyncRead {
            address: 0,
            length: 1,
            ids: vec![BROADCAST_ID]
        }
        .encode(),
        Err(EncodeError::InvalidId(0xFE))
    );
}

#[test]
fn resynchronises_after_garbage_and_a_corrupt_packet() {
    let good = hex("FF FF FD 00 01 04 00 55 00 A1 0C");
    let mut corrupt = good.clone();
    corrupt[8] = 0x07; // error byte changed, CRC no longer matches
    let mut stream = hex("00 FF 12 FF FF FD");
    stream.extend(&corrupt);
    stream.extend(&good);
    let got = decode_all(&stream);
    assert_eq!(got[0], Err(DecodeError::Garbage { skipped: 6 }));
    assert!(matches!(got[1], Err(DecodeError::BadCrc { id: 1, .. })));
    assert!(matches!(got[2], Err(DecodeError::Garbage { .. })));
    assert_eq!(
        got[3],
        Ok(Packet {
            id: 1,
            instruction: 0x55,
            body: vec![0]
        })
    );
    assert_eq!(got.len(), 4);
}

#[test]
fn absurd_length_fields_are_rejected_without_waiting_for_them() {
    let mut stream = hex("FF FF FD 00 05 FF FF 55");
    stream.extend(hex("FF FF FD 00 01 04 00 55 00 A1 0C"));
    let got = decode_all(&stream);
    assert!(matches!(
        got[0],
        Err(DecodeError::LengthTooLong {
            id: 5,
            length: 0xFFFF,
            ..
        })
    ));
    assert_eq!(got.last().unwrap().as_ref().unwrap().id, 1);
    let short = decode_all(&hex("FF FF FD 00 05 02 00 55 00"));
    assert!(matches!(
        short[0],
        Err(DecodeError::LengthTooShort { id: 5, length: 2 })
    ));
}

#[test]
fn a_packet_split_anywhere_decodes_the_same() {
    let bytes = hex("FF FF FD 00 01 0A 00 03 74 00 FF FF FD FD 00 21 E7");
    for cut in 0..bytes.len() {
        let mut d = Decoder::new();
        d.push(&bytes[..cut]);
        assert!(d.next_packet().is_none(), "cut at {cut}");
        d.push(&bytes[cut..]);
        let p = d.next_packet().unwrap().unwrap();
        assert_eq!(p.body, [0x74, 0x00, 0xFF, 0xFF, 0xFD, 0x00]);
    }
}

#[test]
fn fast_reply_layout_and_split() {
    let blocks = vec![
        FastBlock {
            error: StatusByte(0),
            id: 11,
            data: vec![0x00, 0x08, 0x00, 0x00],
        },
        FastBlock {
            error: StatusByte::new(true, None),
            id: 12,
            data: vec![0xFF, 0xFF, 0xFD, 0x00],
        },
        FastBlock {
            error: StatusByte::new(false, Some(ErrorCode::Access)),
            id: 13,
            data: vec![1, 2, 3, 4],
        },
    ];
    let raw = encode_fast_reply(&blocks).unwrap();
    // LEN = 1 + Σ(X + 4) = 25; total = 7 + 25; not stuffed despite FF FF FD in the data.
    assert_eq!(raw.len(), 32);
    assert_eq!(&raw[..8], &hex("FF FF FD 00 FE 19 00 55"));
    assert_eq!(raw[8], 0x00);
    assert_eq!(raw[9], 11);
    // The first block's CRC is the running CRC of everything before it.
    assert_eq!(
        u16::from_le_bytes([raw[14], raw[15]]),
        crc::crc16(&raw[..14])
    );
    let packet = decode_all(&raw).remove(0).unwrap();
    assert_eq!(split_fast_reply(&packet, &[4, 4, 4]).unwrap(), blocks);
    assert!(split_fast_reply(&packet, &[4, 4]).is_err());
    // A truncated reply still yields the blocks before the cut.
    assert_eq!(verified_fast_blocks(&raw[..24], &[4, 4, 4]), blocks[..2]);
    assert_eq!(verified_fast_blocks(&raw[..23], &[4, 4, 4]), blocks[..1]);
    assert_eq!(verified_fast_blocks(&raw[..15], &[4, 4, 4]), []);
    let mut flipped = raw.clone();
    flipped[18] ^= 0x40; // inside block 2's data
    assert_eq!(verified_fast_blocks(&flipped, &[4, 4, 4]), blocks[..1]);
}

#[test]
fn status_byte_bits() {
    let s = StatusByte(0x87);
    assert!(s.alert());
    assert_eq!(s.code(), Some(ErrorCode::Access));
    assert_eq!(StatusByte(0x80).code(), None);
    assert_eq!(StatusByte::new(false, Some(ErrorCode::DataLimit)).0, 6);
}
