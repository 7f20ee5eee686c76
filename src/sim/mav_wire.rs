//! MAVLink 2 frames over in-memory byte streams: what goes between the daemon's core and the
//! SITL's autopilot in `aadc sim` is serialised and parsed by the `mavlink` crate, exactly as
//! over UDP, only without the socket.

use std::collections::VecDeque;
use std::io::Read;

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::error::MessageReadError;
use mavlink::{MavHeader, MavlinkReader, MavlinkVersion};

/// Bytes written by one side, not yet read by the other. Reading an empty queue is the end
/// of what has arrived so far, not of the stream.
#[derive(Debug, Default)]
pub struct ByteQueue(VecDeque<u8>);

impl Read for ByteQueue {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        self.0.read(buf)
    }
}

/// The sending side of a MAVLink link: frames to bytes, with the link's sequence numbers.
#[derive(Debug, Default)]
pub struct MavEncoder {
    sequence: u8,
}

impl MavEncoder {
    /// Appends `msg` to `out` as a MAVLink 2 frame from `header`'s system and component.
    pub fn encode(&mut self, header: MavHeader, msg: &MavMessage, out: &mut Vec<u8>) {
        let header = MavHeader {
            sequence: self.sequence,
            ..header
        };
        self.sequence = self.sequence.wrapping_add(1);
        // Writing into a Vec cannot fail.
        let _ = mavlink::write_v2_msg(out, header, msg);
    }
}

/// The receiving side: bytes as they arrive, whole frames out.
pub struct MavDecoder {
    reader: MavlinkReader<ByteQueue>,
}

impl Default for MavDecoder {
    fn default() -> Self {
        Self {
            reader: MavlinkReader::new(ByteQueue::default()),
        }
    }
}

impl MavDecoder {
    pub fn push(&mut self, bytes: &[u8]) {
        self.reader.get_mut().0.extend(bytes);
    }

    /// Every whole frame that has arrived, parsed; a partial frame stays for later, and
    /// bytes that are not a valid frame (bad CRC, unknown message) are skipped, as a UDP
    /// receiver skips them.
    pub fn receive(&mut self) -> Vec<(MavHeader, MavMessage)> {
        let mut out = Vec::new();
        loop {
            match self.reader.read_message::<MavMessage>(MavlinkVersion::V2) {
                Ok(frame) => out.push(frame),
                Err(MessageReadError::Io(_)) => break,
                Err(MessageReadError::Parse(_)) => continue,
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::{HEARTBEAT_DATA, NAMED_VALUE_FLOAT_DATA};

    fn header(system_id: u32) -> MavHeader {
        MavHeader {
            system_id,
            component_id: 191,
            sequence: 99,
        }
    }

    #[test]
    fn frames_round_trip_with_the_wires_sequence() {
        let (mut enc, mut dec) = (MavEncoder::default(), MavDecoder::default());
        let mut bytes = Vec::new();
        let gripper = crate::core::messages::gripper_release(1, 191);
        enc.encode(header(255), &gripper, &mut bytes);
        enc.encode(
            header(1),
            &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
            &mut bytes,
        );
        dec.push(&bytes);
        let got = dec.receive();
        assert_eq!(got.len(), 2);
        assert_eq!(got[0].1, gripper);
        assert_eq!((got[0].0.system_id, got[0].0.sequence), (255, 0));
        assert_eq!((got[1].0.system_id, got[1].0.sequence), (1, 1));
        assert!(dec.receive().is_empty());
    }

    #[test]
    fn a_split_frame_waits_and_garbage_is_skipped() {
        let mut frame = Vec::new();
        let msg = MavMessage::NAMED_VALUE_FLOAT(NAMED_VALUE_FLOAT_DATA {
            time_boot_ms: 7,
            value: 1.5,
            name: "AADC_US".into(),
        });
        mavlink::write_v2_msg(&mut frame, header(1), &msg).unwrap();
        let mut corrupt = frame.clone();
        let last = corrupt.len() - 1;
        corrupt[last] ^= 0xFF; // CRC broken
        let mut dec = MavDecoder::default();
        dec.push(&corrupt);
        dec.push(&frame[..5]);
        assert!(dec.receive().is_empty());
        dec.push(&frame[5..]);
        let got = dec.receive();
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].1, msg);
    }
}
