//! Property tests of the decoder: random, truncated and corrupt streams.

use dynamixel::protocol::{
    DecodeError, Decoder, FastBlock, Packet, StatusByte, encode_fast_reply, encode_packet,
    split_fast_reply,
};
use proptest::prelude::*;

/// A valid packet: any device ID or broadcast, any instruction, a body rich in the
/// bytes that stuffing and header search care about.
fn packet() -> impl Strategy<Value = Packet> {
    let byte = prop_oneof![Just(0xFFu8), Just(0xFD), Just(0x00), any::<u8>()];
    (
        prop_oneof![0u8..=252, Just(0xFE)],
        any::<u8>(),
        prop::collection::vec(byte, 0..40),
    )
        .prop_filter_map(
            "a Fast reply is not stuffed, so only the Fast encoder makes one",
            |(id, instruction, body)| {
                (!(id == 0xFE && instruction == 0x55)).then_some(Packet {
                    id,
                    instruction,
                    body,
                })
            },
        )
}

fn encode(p: &Packet) -> Vec<u8> {
    encode_packet(p.id, p.instruction, &p.body).unwrap()
}

/// Decodes `chunks` fed one by one, then enough padding to flush any half-read frame.
fn decode_chunks<'a>(
    chunks: impl IntoIterator<Item = &'a [u8]>,
) -> Vec<Result<Packet, DecodeError>> {
    let mut d = Decoder::new();
    let mut out = Vec::new();
    for c in chunks {
        d.push(c);
        out.extend(d.by_ref());
    }
    d.push(&[0u8; dynamixel::protocol::decoder::DEFAULT_MAX_LENGTH + 8]);
    out.extend(d.by_ref());
    out
}

fn packets(items: &[Result<Packet, DecodeError>]) -> Vec<Packet> {
    items
        .iter()
        .filter_map(|i| i.as_ref().ok().cloned())
        .collect()
}

/// Garbage without 0xFF cannot hold a header; a truncated fake header is added on top.
fn garbage() -> impl Strategy<Value = Vec<u8>> {
    let noise = prop::collection::vec(0u8..0xFF, 0..12);
    let fake_header = prop_oneof![
        Just(vec![]),
        (0u8..=252, 3u16..60).prop_map(|(id, len)| {
            let mut h = vec![0xFF, 0xFF, 0xFD, 0x00, id];
            h.extend(len.to_le_bytes());
            h
        }),
        Just(vec![0xFF, 0xFF, 0xFD, 0x00, 0x01, 0xFF, 0xFF]),
        Just(vec![0xFF, 0xFF, 0xFD]),
    ];
    (noise, fake_header).prop_map(|(mut n, h)| {
        n.extend(h);
        n
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn random_bytes_never_panic_and_stay_bounded(bytes in prop::collection::vec(any::<u8>(), 0..2000), cut in 0usize..2000) {
        let cut = cut.min(bytes.len());
        let mut d = Decoder::new();
        d.push(&bytes[..cut]);
        let _: Vec<_> = d.by_ref().collect();
        d.push(&bytes[cut..]);
        let _: Vec<_> = d.by_ref().collect();
        prop_assert!(d.pending().len() < dynamixel::protocol::decoder::DEFAULT_MAX_LENGTH + 7);
    }

    #[test]
    fn valid_packets_survive_garbage_between_them_and_any_chunking(
        items in prop::collection::vec((garbage(), packet()), 1..6),
        chunk in 1usize..17,
    ) {
        let mut stream = Vec::new();
        for (g, p) in &items {
            stream.extend(g);
            stream.extend(encode(p));
        }
        let want: Vec<Packet> = items.iter().map(|(_, p)| p.clone()).collect();
        prop_assert_eq!(packets(&decode_chunks(stream.chunks(chunk))), want);
    }

    #[test]
    fn a_truncated_packet_yields_nothing_until_completed(p in packet(), cut in 0usize..60) {
        let bytes = encode(&p);
        let cut = cut.min(bytes.len() - 1);
        let mut d = Decoder::new();
        d.push(&bytes[..cut]);
        prop_assert!(d.by_ref().all(|i| i.is_err()));
        d.push(&bytes[cut..]);
        prop_assert_eq!(packets(&d.by_ref().collect::<Vec<_>>()), vec![p]);
    }

    #[test]
    fn one_corrupt_byte_is_caught_and_the_next_packet_still_decodes(
        p in packet(), next in packet(), at in 0usize..60, flip in 1u8..=255,
    ) {
        let mut bytes = encode(&p);
        // Not the LEN field: a changed length moves the CRC, which a 16-bit CRC then
        // catches only with probability 1 − 2⁻¹⁶; every other single-byte error it always does.
        let at = [0, 1, 2, 3, 4, 7].into_iter().chain(7..bytes.len()).nth(at % (bytes.len() - 1)).unwrap_or(0);
        bytes[at] ^= flip;
        let next_bytes = encode(&next);
        bytes.extend(&next_bytes);
        let got = packets(&decode_chunks([bytes.as_slice()]));
        prop_assert_eq!(got, vec![next]);
    }

    #[test]
    fn fast_replies_split_back_into_their_blocks(
        blocks in prop::collection::vec((any::<u8>(), 0u8..=252, prop::collection::vec(any::<u8>(), 4)), 1..8),
    ) {
        let blocks: Vec<FastBlock> = blocks.into_iter().map(|(e, id, data)| FastBlock { error: StatusByte(e), id, data }).collect();
        let raw = encode_fast_reply(&blocks).unwrap();
        let decoded = packets(&decode_chunks([raw.as_slice()]));
        prop_assert_eq!(decoded.len(), 1);
        prop_assert_eq!(split_fast_reply(&decoded[0], &vec![4; blocks.len()]).unwrap(), blocks);
    }
}

/// What one expected servo sends in a Sync Read.
#[derive(Debug, Clone, Copy)]
enum Fate {
    Good,
    Missing,
    Corrupt,
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    /// Whatever the others do, and whatever strangers say in between, each servo's outcome
    /// is its own: a good reply is Ok, a missing one Timeout, a corrupt one Corrupt.
    #[test]
    fn each_servo_gets_its_own_outcome(
        fates in prop::collection::vec(prop_oneof![Just(Fate::Good), Just(Fate::Missing), Just(Fate::Corrupt)], 4),
        strangers in prop::collection::vec((20u8..30, 0usize..5), 0..4),
        data in prop::collection::vec(any::<[u8; 4]>(), 4),
        chunk in 1usize..32,
    ) {
        use dynamixel::protocol::{Instruction, Status};
        use dynamixel::transaction::{ServoError, Timing, Transaction};
        let ids = [11u8, 12, 13, 14];
        let status = |id: u8, params: &[u8]| {
            let mut b = Vec::new();
            Status { id, error: StatusByte(0), params: params.to_vec() }.encode_into(&mut b).unwrap();
            b
        };
        let mut pieces: Vec<Vec<u8>> = Vec::new();
        for (k, (&id, fate)) in ids.iter().zip(&fates).enumerate() {
            match fate {
                Fate::Good => pieces.push(status(id, &data[k])),
                Fate::Missing => {}
                Fate::Corrupt => {
                    let mut b = status(id, &data[k]);
                    b[10] ^= 0x5A; // a data byte: header, ID and LEN intact
                    pieces.push(b);
                }
            }
        }
        for (id, at) in strangers {
            let at = at.min(pieces.len());
            pieces.insert(at, status(id, &[1, 2, 3, 4]));
        }
        let stream: Vec<u8> = pieces.concat();
        let req = Instruction::SyncRead { address: 132, length: 4, ids: ids.to_vec() };
        let mut tx = Transaction::new(&req, &Timing::new(1_000_000)).unwrap();
        for c in stream.chunks(chunk) {
            tx.on_bytes(c);
        }
        let out = tx.finish();
        prop_assert_eq!(out.len(), 4);
        for (k, ((id, result), fate)) in out.iter().zip(&fates).enumerate() {
            prop_assert_eq!(*id, ids[k]);
            match fate {
                Fate::Good => prop_assert_eq!(&result.as_ref().unwrap().data, &data[k].to_vec()),
                Fate::Missing => prop_assert_eq!(result, &Err(ServoError::Timeout)),
                Fate::Corrupt => {
                    let corrupt = matches!(result, Err(ServoError::Corrupt(DecodeError::BadCrc { .. })));
                    prop_assert!(corrupt, "{:?}", result);
                }
            }
        }
    }
}
