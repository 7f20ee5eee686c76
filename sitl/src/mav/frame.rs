//! MAVLink 2 framing on raw bytes: a tolerant scanner that keeps every valid
//! frame (with its raw bytes, for forwarding untouched) and counts the rest.

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{MavHeader, MavlinkVersion, Message};

const STX_V2: u8 = 0xFD;
const HEADER_LEN: usize = 10;
const CRC_LEN: usize = 2;
const SIGNATURE_LEN: usize = 13;
const IFLAG_SIGNED: u8 = 0x01;

/// One valid frame: its header, decoded message and exact bytes.
#[derive(Debug, Clone)]
pub struct Frame {
    pub header: MavHeader,
    pub message: MavMessage,
    pub raw: Vec<u8>,
}

/// What a link has received, good and bad.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkStats {
    /// Valid frames decoded.
    pub frames: u64,
    /// Frame candidates rejected: bad CRC, truncated, unknown flags or message, bad payload.
    pub malformed: u64,
    /// Bytes that were not part of any valid frame.
    pub discarded_bytes: u64,
}

/// Scans `bytes` (one datagram or chunk) for MAVLink 2 frames.
pub fn scan(bytes: &[u8], stats: &mut LinkStats) -> Vec<Frame> {
    let mut frames = Vec::new();
    let mut i = 0;
    let mut used = 0u64;
    while i < bytes.len() {
        if bytes[i] != STX_V2 {
            i += 1;
            continue;
        }
        match frame_at(&bytes[i..]) {
            Some(Ok(frame)) => {
                i += frame.raw.len();
                used += frame.raw.len() as u64;
                stats.frames += 1;
                frames.push(frame);
            }
            Some(Err(())) | None => {
                stats.malformed += 1;
                i += 1;
            }
        }
    }
    stats.discarded_bytes += bytes.len() as u64 - used;
    frames
}

/// A frame starting at `b[0]` (an STX): `None` when truncated, `Err` when invalid.
fn frame_at(b: &[u8]) -> Option<Result<Frame, ()>> {
    if b.len() < HEADER_LEN + CRC_LEN {
        return None;
    }
    let payload_len = b[1] as usize;
    let incompat = b[2];
    if incompat & !IFLAG_SIGNED != 0 {
        return Some(Err(()));
    }
    let signature = if incompat & IFLAG_SIGNED != 0 {
        SIGNATURE_LEN
    } else {
        0
    };
    let total = HEADER_LEN + payload_len + CRC_LEN + signature;
    if b.len() < total {
        return None;
    }
    let msg_id = u32::from_le_bytes([b[7], b[8], b[9], 0]);
    let crc_end = HEADER_LEN + payload_len;
    let crc = u16::from_le_bytes([b[crc_end], b[crc_end + 1]]);
    if mavlink::calculate_crc(&b[1..crc_end], MavMessage::extra_crc(msg_id)) != crc {
        return Some(Err(()));
    }
    let Ok(message) = MavMessage::parse(MavlinkVersion::V2, msg_id, &b[HEADER_LEN..crc_end]) else {
        return Some(Err(()));
    };
    Some(Ok(Frame {
        header: MavHeader {
            system_id: b[5] as u32,
            component_id: b[6],
            sequence: b[4],
        },
        message,
        raw: b[..total].to_vec(),
    }))
}

/// One MAVLink 2 frame for `message` with `header`.
pub fn encode(header: MavHeader, message: &MavMessage) -> Vec<u8> {
    let mut out = Vec::with_capacity(64);
    // Writing into a Vec cannot fail.
    let _ = mavlink::write_v2_msg(&mut out, header, message);
    out
}

/// Every valid frame in `bytes` as (header, message), for in-process peers.
pub fn decode(bytes: &[u8]) -> Vec<(MavHeader, MavMessage)> {
    let mut stats = LinkStats::default();
    scan(bytes, &mut stats)
        .into_iter()
        .map(|f| (f.header, f.message))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega as apm;

    fn heartbeat() -> Vec<u8> {
        let hb = MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA {
            custom_mode: 7,
            mavtype: apm::MavType::MAV_TYPE_GCS,
            autopilot: apm::MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: apm::MavModeFlag::empty(),
            system_status: apm::MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        });
        encode(
            MavHeader {
                system_id: 255,
                component_id: 190,
                sequence: 9,
            },
            &hb,
        )
    }

    #[test]
    fn valid_frames_survive_garbage_bad_crc_and_truncation() {
        let good = heartbeat();
        let mut bad_crc = good.clone();
        let n = bad_crc.len();
        bad_crc[n - 1] ^= 0x55;
        let mut bytes = vec![0x00, 0xFD, 0x13, 0xFE, 0x42];
        bytes.extend(&bad_crc);
        bytes.extend(&good);
        bytes.extend(&good[..7]);
        let mut stats = LinkStats::default();
        let frames = scan(&bytes, &mut stats);
        assert_eq!(frames.len(), 1);
        assert_eq!(frames[0].raw, good);
        assert_eq!(frames[0].header.component_id, 190);
        assert_eq!(frames[0].header.sequence, 9);
        assert!(matches!(frames[0].message, MavMessage::HEARTBEAT(ref h) if h.custom_mode == 7));
        assert_eq!(stats.frames, 1);
        assert!(stats.malformed >= 3, "{stats:?}");
        assert_eq!(stats.discarded_bytes, (bytes.len() - good.len()) as u64);
    }

    #[test]
    fn random_bytes_never_panic() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut stats = LinkStats::default();
        for _ in 0..2000 {
            let len = rng.random_range(0..300);
            let mut b: Vec<u8> = (0..len).map(|_| rng.random()).collect();
            if len > 0 {
                b[0] = 0xFD;
            }
            let _ = scan(&b, &mut stats);
        }
        assert!(stats.discarded_bytes > 0);
    }
}
