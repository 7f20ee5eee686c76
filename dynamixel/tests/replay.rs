//! Recorded bus sessions replayed against the codec and the client.
//!
//! `sdk_session.rec`: ROBOTIS's DynamixelSDK talking to `dxl-mockbus` (see
//! `fixtures/record_sdk_session.py`). Replaying the same steps with this crate's client
//! must send byte for byte what the SDK sent and decode the same answers.
//!
//! `faults_session.rec`: this crate's client against a mock with a corrupt reply and a
//! silent servo; replay reproduces each servo's outcome exactly. Regenerate with
//! `cargo test -p dynamixel --test replay -- --ignored`.

use dynamixel::client::{Client, ClientError};
use dynamixel::mock::MockBus;
use dynamixel::protocol::{DecodeError, ErrorCode, Instruction, Status};
use dynamixel::record::{
    Direction, Recorded, Recorder, Recording, ReplayTransport, decode_session,
};
use dynamixel::transaction::{ServoError, Timing};
use dynamixel::transport::MockTransport;
use dynamixel::xm430;
use std::path::PathBuf;

fn fixture(name: &str) -> Recording {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name);
    Recording::parse(&std::fs::read_to_string(&path).unwrap()).unwrap()
}

/// Short waits: a replay answers at once or never.
fn timing() -> Timing {
    Timing {
        margin_s: 0.02,
        ..Timing::new(1_000_000)
    }
}

#[test]
fn sdk_session_decodes_to_the_instructions_and_replies_sent() {
    let rec = fixture("sdk_session.rec");
    assert_eq!(rec.baud, Some(1_000_000));
    let decoded = decode_session(&rec);
    let sent: Vec<Instruction> = decoded
        .iter()
        .filter(|e| e.direction == Direction::ToServos)
        .flat_map(|e| {
            e.items
                .iter()
                .map(|i| Instruction::parse(i.as_ref().unwrap()).unwrap())
        })
        .collect();
    assert_eq!(sent[0], Instruction::Ping { id: 11 });
    assert_eq!(
        sent[3],
        Instruction::Write {
            id: 13,
            address: 11,
            data: vec![4]
        }
    );
    assert_eq!(
        sent[5],
        Instruction::SyncRead {
            address: 132,
            length: 4,
            ids: vec![11, 12, 13]
        }
    );
    assert_eq!(
        sent[6],
        Instruction::FastSyncRead {
            address: 132,
            length: 4,
            ids: vec![11, 12, 13]
        }
    );
    let replies: Vec<_> = decoded
        .iter()
        .filter(|e| e.direction == Direction::ToHost)
        .flat_map(|e| e.items.clone())
        .collect();
    assert!(replies.iter().all(Result::is_ok), "every reply decodes");
    let refusal = Status::from_packet(replies[3].clone().unwrap()).unwrap();
    assert_eq!(
        (refusal.id, refusal.error.code()),
        (13, Some(ErrorCode::Access))
    );
}

#[tokio::test]
async fn own_client_replays_the_sdk_session_byte_for_byte() {
    let rec = fixture("sdk_session.rec");
    let mut c = Client::new(ReplayTransport::new(&rec), timing());
    assert_eq!(c.ping(11).await.unwrap().model, 1020);
    assert_eq!(
        c.read_register(12, &xm430::RETURN_DELAY_TIME)
            .await
            .unwrap(),
        250
    );
    c.set_torque(13, true).await.unwrap();
    let e = c
        .write_register(13, &xm430::OPERATING_MODE, 4)
        .await
        .unwrap_err();
    assert!(
        matches!(
            e,
            ClientError::Servo {
                id: 13,
                error: ServoError::Refused {
                    code: ErrorCode::Access,
                    ..
                }
            }
        ),
        "{e}"
    );
    c.sync_write(116, 4, vec![(13, 3000u32.to_le_bytes().to_vec())])
        .await
        .unwrap();
    let raw = |out: Vec<(u8, Result<f64, ServoError>)>| -> Vec<i32> {
        out.into_iter()
            .map(|(_, r)| xm430::rad_to_raw(r.unwrap()).unwrap())
            .collect()
    };
    assert_eq!(
        raw(c.sync_read_positions_rad(&[11, 12, 13]).await.unwrap()),
        [2048, 2048, 3000]
    );
    assert_eq!(
        raw(c.fast_sync_read_positions_rad(&[11, 12, 13]).await.unwrap()),
        [2048, 2048, 3000]
    );
    assert!(
        c.transport().finished(),
        "every recorded event was replayed"
    );
}

#[tokio::test]
async fn a_diverging_client_is_caught() {
    let rec = fixture("sdk_session.rec");
    let mut c = Client::new(ReplayTransport::new(&rec), timing());
    let e = c.ping(12).await.unwrap_err();
    assert!(
        matches!(&e, ClientError::Io(io) if io.to_string().contains("diverged in event 1")),
        "{e}"
    );
}

/// The steps of the fault session, run against whatever transport: live or replayed.
async fn fault_steps<T: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin>(
    c: &mut Client<T>,
) -> Vec<String> {
    let ids = [11, 12, 13, 14];
    let mut log = Vec::new();
    let out = c.sync_read(132, 4, &ids).await.unwrap();
    log.push(format!("{out:?}"));
    let out = c.fast_sync_read(132, 4, &ids).await.unwrap();
    log.push(format!("{out:?}"));
    log
}

#[tokio::test]
async fn fault_session_replays_to_the_same_outcomes() {
    let rec = fixture("faults_session.rec");
    let mut c = Client::new(ReplayTransport::new(&rec), timing());
    let log = fault_steps(&mut c).await;
    assert!(c.transport().finished());
    let expected = std::fs::read_to_string(
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/faults_session.outcomes"),
    )
    .unwrap();
    assert_eq!(log.join("\n"), expected.trim_end());
    // And at the codec level: the corrupt reply from 12 is a CRC error naming it.
    let errors: Vec<DecodeError> = decode_session(&rec)
        .into_iter()
        .flat_map(|e| e.items)
        .filter_map(Result::err)
        .collect();
    assert!(
        errors
            .iter()
            .any(|e| matches!(e, DecodeError::BadCrc { id: 12, .. })),
        "{errors:?}"
    );
}

#[tokio::test]
#[ignore = "regenerates tests/fixtures/faults_session.*"]
async fn regenerate_fault_session() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let mut bus = MockBus::new(&[11, 12, 13, 14], 1_000_000);
    bus.servo_mut(12).unwrap().faults.corrupt_replies = 1;
    bus.servo_mut(13).unwrap().faults.disconnected = true;
    bus.servo_mut(14).unwrap().place_at_rad(0.75);
    let recorder = Recorder::create(&dir.join("faults_session.rec"), Some(1_000_000)).unwrap();
    let mut c = Client::new(Recorded::new(MockTransport::new(bus), recorder), timing());
    let log = fault_steps(&mut c).await;
    std::fs::write(dir.join("faults_session.outcomes"), log.join("\n") + "\n").unwrap();
}
