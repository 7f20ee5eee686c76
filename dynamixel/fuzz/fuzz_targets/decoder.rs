//! Fuzzes the streaming decoder and everything that interprets its packets: the first
//! byte picks a chunk size, the rest is the stream. Any panic is a bug.
#![no_main]

use dynamixel::protocol::{Decoder, Instruction, Status, split_fast_reply};
use dynamixel::transaction::{Timing, Transaction};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&chunk, stream)) = data.split_first() else {
        return;
    };
    let chunk = usize::from(chunk).max(1);
    let mut decoder = Decoder::with_max_length(512);
    let request = Instruction::FastSyncRead {
        address: 132,
        length: 4,
        ids: vec![11, 12, 13],
    };
    let mut tx = Transaction::new(&request, &Timing::new(1_000_000)).expect("a valid request");
    for piece in stream.chunks(chunk) {
        decoder.push(piece);
        while let Some(item) = decoder.next_packet() {
            if let Ok(packet) = &item {
                let _ = Instruction::parse(packet);
                let _ = split_fast_reply(packet, &[4, 4, 4]);
                let _ = Status::from_packet(packet.clone());
            }
        }
        assert!(decoder.pending().len() < 512 + 7);
        tx.on_bytes(piece);
    }
    let _ = tx.finish();
});
