//! The autopilot link: MAVLink 2 frames over UDP (our own socket, so that each frame's sender
//! address is known and output goes where [`crate::routing::Router`] says), or over TCP and
//! serial through the `mavlink` crate's connection (one peer: nothing to route). Optional
//! MAVLink 2 signing. The main loop polls the link's descriptor ([`Link::wait_fd`]) and then
//! takes every message that has come in one turn ([`Link::receive_waiting`]), each decoded
//! with its raw frame (for the tlog) and its sender's address. A datagram link is read by the
//! loop itself, straight from the socket until it is empty, a burst per system call
//! ([`super::datagrams`]): no task in between, so the datagrams of one burst cost one wake-up
//! and usually one call, and a cycle never waits for another task to hand over the sample it
//! follows. Its frames are cut from each datagram's bytes in place (the `mavlink` crate's
//! reader would allocate a zeroed buffer per datagram). A stream link's bytes are framed by
//! the `mavlink` crate on a reader task of the async runtime, which rings the loop's bell
//! ([`super::wait`]) for each message. Frames are encoded here, with our own sequence numbers
//! and signatures, so what the tlog records is byte for byte what was sent.

use std::net::SocketAddr;
use std::os::fd::{AsFd as _, BorrowedFd};
use std::sync::Arc;

use anyhow::Context as _;
use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{
    AsyncMavConnection, MAVLinkMessageRaw, MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message,
    SigningConfig, SigningData,
};
use tokio::sync::mpsc;
use tokio::task::JoinHandle;

use super::datagrams::{self, Batch};
use super::log_writer::FrameBytes;
use super::wait::{self, Bell, Ringer};
use crate::core::inputs;
use crate::routing::{AllowList, Router};

/// A stream connection of the `mavlink` crate, shared between the reader task and the sender.
type StreamConnection = Arc<mavlink::AsyncConnection<MavMessage>>;

enum Transport {
    /// `udpin:` (listens; destinations from the routing table) or `udpout:`/`udpbcast:` (a
    /// fixed destination besides).
    Datagram {
        /// Non-blocking; the loop polls it for reading only. Sends go straight out (a UDP
        /// send does not wait, and a socket also watched for writing would wake the loop each
        /// time its send buffer drained).
        socket: std::net::UdpSocket,
        /// The receive buffers.
        batch: Box<Batch>,
        fixed: Option<SocketAddr>,
        /// Whether a datagram from a refused address was reported (once).
        refused_reported: bool,
    },
    /// `tcpin:`, `tcpout:`, `serial:`: one peer, framed by a reader task.
    Stream {
        conn: StreamConnection,
        inbox: mpsc::Receiver<Received>,
        /// Rung by the reader for each message it puts in the inbox.
        bell: Bell,
        reader: JoinHandle<()>,
        /// The runtime the connection's I/O belongs to, for sending from the loop's thread.
        runtime: tokio::runtime::Handle,
    },
}

/// At most this many datagrams are read in one turn of the loop, so that a flood cannot
/// hold the cycle off; what is left is read on the next turn, straight after the cycle.
const DATAGRAMS_PER_TURN: usize = 256;

/// The open link.
pub struct Link {
    transport: Transport,
    signing: Option<Arc<SigningData>>,
    sequence: u8,
}

/// One received message.
pub struct Received {
    pub header: MavHeader,
    pub message_id: u32,
    /// `None` for a message the daemon does not take ([`inputs::is_taken`]): not parsed,
    /// routed and recorded all the same.
    pub message: Option<MavMessage>,
    /// The frame carried a signature the link verified.
    pub signed: bool,
    /// The sender's address on a datagram link.
    pub from: Option<SocketAddr>,
    /// The frame as it came (for the tlog).
    pub frame: FrameBytes,
}

/// Opens the link. With a key, outgoing frames are signed and incoming signed frames are
/// verified (bad or replayed signatures are dropped); unsigned frames still come through, so
/// the autopilot's streams need not be signed, and the core refuses unsigned sets and commands.
pub async fn connect(url: &str, signing_key: Option<[u8; 32]>) -> anyhow::Result<Link> {
    let config = signing_key.map(|key| SigningConfig::new(key, 0, true, true));
    let transport = match datagram_url(url) {
        Some((mode, address)) => {
            let target = tokio::net::lookup_host(address)
                .await
                .ok()
                .and_then(|mut a| a.next())
                .with_context(|| format!("MAVLink link {url}: cannot resolve {address}"))?;
            let (bind, fixed) = match mode {
                "udpin" => (target, None),
                _ => (SocketAddr::new(unspecified_like(target), 0), Some(target)),
            };
            let socket = std::net::UdpSocket::bind(bind)
                .with_context(|| format!("cannot open MAVLink link {url}"))?;
            socket.set_nonblocking(true)?;
            if mode == "udpbcast" {
                socket.set_broadcast(true)?;
            }
            Transport::Datagram {
                socket,
                batch: Box::new(Batch::new()),
                fixed,
                refused_reported: false,
            }
        }
        None => {
            let mut conn = mavlink::connect_async::<MavMessage>(url)
                .await
                .with_context(|| format!("cannot open MAVLink link {url}"))?;
            conn.set_protocol_version(MavlinkVersion::V2);
            conn.setup_signing(config.clone());
            let conn = Arc::new(conn);
            let (tx, inbox) = mpsc::channel(256);
            let (ringer, bell) = wait::bell()?;
            let reader = tokio::spawn(read_stream(conn.clone(), tx, ringer));
            Transport::Stream {
                conn,
                inbox,
                bell,
                reader,
                runtime: tokio::runtime::Handle::current(),
            }
        }
    };
    Ok(Link {
        transport,
        signing: config.map(|c| Arc::new(SigningData::from_config(c))),
        sequence: 0,
    })
}

/// `udpin:`/`udpout:`/`udpbcast:` URLs as (scheme, HOST:PORT).
fn datagram_url(url: &str) -> Option<(&str, &str)> {
    let (scheme, address) = url.split_once(':')?;
    matches!(scheme, "udpin" | "udpout" | "udpbcast").then_some((scheme, address))
}

fn unspecified_like(addr: SocketAddr) -> std::net::IpAddr {
    match addr {
        SocketAddr::V4(_) => std::net::Ipv4Addr::UNSPECIFIED.into(),
        SocketAddr::V6(_) => std::net::Ipv6Addr::UNSPECIFIED.into(),
    }
}

impl Link {
    /// The routing table for this link (datagram links only).
    pub fn router(&self, allow: AllowList, timeout_s: f64) -> Option<Router> {
        match &self.transport {
            Transport::Datagram { fixed, .. } => Some(Router::new(allow, *fixed, timeout_s)),
            Transport::Stream { .. } => None,
        }
    }

    /// Encodes one message as a MAVLink 2 frame with the next sequence number, signed when
    /// the link signs.
    pub fn encode(&mut self, header: &MavHeader, message: &MavMessage) -> MAVLinkV2MessageRaw {
        let header = MavHeader {
            sequence: self.sequence,
            ..*header
        };
        self.sequence = self.sequence.wrapping_add(1);
        let mut frame = MAVLinkV2MessageRaw::new();
        match &self.signing {
            Some(signing) => {
                frame.serialize_message_for_signing(header, message);
                signing.sign_message(&mut frame);
            }
            None => frame.serialize_message(header, message),
        }
        frame
    }

    /// Sends one frame: to each of `destinations` on a datagram link (the router's), to the
    /// peer on a stream link. Returns whether it went anywhere (a datagram link with no
    /// destination yet, or a `tcpin:` link with no client, sends nothing). Called from the
    /// loop's thread, outside the async runtime (a stream link's send waits on it there).
    pub fn send(
        &self,
        frame: &MAVLinkV2MessageRaw,
        destinations: &[SocketAddr],
    ) -> std::io::Result<bool> {
        match &self.transport {
            Transport::Datagram { socket, .. } => {
                let mut result = Ok(false);
                for to in destinations {
                    match socket.send_to(frame.raw_bytes(), to) {
                        Ok(_) => {
                            result = result.map(|_| true);
                        }
                        Err(e) => result = Err(e),
                    }
                }
                result
            }
            Transport::Stream { conn, runtime, .. } => runtime
                .block_on(conn.send_raw(&MAVLinkMessageRaw::V2(*frame)))
                .map(|n| n > 0)
                .map_err(std::io::Error::other),
        }
    }

    /// The descriptor that becomes readable when a message may have come: the socket
    /// (datagram links) or the reader's bell (stream links; a reader that has ended never
    /// rings).
    pub fn wait_fd(&self) -> BorrowedFd<'_> {
        match &self.transport {
            Transport::Datagram { socket, .. } => socket.as_fd(),
            Transport::Stream { bell, .. } => bell.as_fd(),
        }
    }

    /// Appends to `out` every message that has come, decoded, without waiting for more. On
    /// a datagram link: every datagram in the socket (up to [`DATAGRAMS_PER_TURN`]), read
    /// until it is empty, [`datagrams::SLOTS`] per system call (a short batch says it is
    /// empty), so that the cycle after it judges the streams on all the autopilot has sent,
    /// also after the daemon was held off the CPU; datagrams from addresses `allow` refuses
    /// are dropped, frames that do not decode (unknown messages, bad enums, bad signatures)
    /// skipped: garbage on the link must not stop the daemon.
    pub fn receive_waiting(&mut self, allow: &AllowList, out: &mut Vec<Received>) {
        let signing = self.signing.as_deref();
        match &mut self.transport {
            Transport::Datagram {
                socket,
                batch,
                refused_reported,
                ..
            } => {
                let mut taken = 0;
                while taken < DATAGRAMS_PER_TURN {
                    let n = match batch.receive(socket) {
                        Ok(n) => n,
                        Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => return,
                        Err(e) => {
                            // ICMP port unreachable from a peer that went away, and the like.
                            tracing::debug!("MAVLink link: {e}");
                            taken += 1;
                            continue;
                        }
                    };
                    taken += n;
                    for i in 0..n {
                        let (bytes, from) = batch.get(i);
                        let Some(from) = from else { continue };
                        if !allow.permits(from) {
                            if !*refused_reported {
                                tracing::warn!(
                                    "MAVLink from {from} ignored: not in mavlink.allow_from"
                                );
                                *refused_reported = true;
                            }
                            continue;
                        }
                        datagram_messages(bytes, from, signing, out);
                    }
                    if n < datagrams::SLOTS {
                        return;
                    }
                }
            }
            Transport::Stream { inbox, bell, .. } => {
                // Cleared first: a message put in after this rings again.
                bell.clear();
                while let Ok(m) = inbox.try_recv() {
                    out.push(m);
                }
            }
        }
    }
}

impl Drop for Link {
    fn drop(&mut self) {
        if let Transport::Stream { reader, .. } = &self.transport {
            reader.abort();
        }
    }
}

/// Appends the messages of one datagram from `from` to `out`, framed straight from the
/// datagram's bytes (no reader, no buffer on the heap: a datagram is already whole in
/// memory). The framing is the `mavlink` crate's for MAVLink 2: a candidate starts at a start
/// byte; one with unknown incompatibility flags or a bad CRC is retried from its next byte
/// (a start byte inside it may begin a real frame); one whose signature fails is skipped
/// whole; one that runs past the datagram's end ends it.
fn datagram_messages(
    datagram: &[u8],
    from: SocketAddr,
    signing: Option<&SigningData>,
    out: &mut Vec<Received>,
) {
    use mavlink::consts::{CHECKSUM_SIZE, MAX_FRAME_SIZE, STX_SIZE, v2};
    let mut at = 0;
    while let Some(offset) = datagram[at..]
        .iter()
        .position(|&b| b == mavlink::MAV_STX_V2)
    {
        at += offset;
        let candidate = &datagram[at..];
        let [_, payload_len, flags, ..] = *candidate else {
            return;
        };
        if flags & !v2::SUPPORTED_IFLAGS != 0 {
            at += 1;
            continue;
        }
        let header_len = match flags & v2::IFLAG_SYSID32 != 0 {
            true => v2::MAX_HEADER_SIZE,
            false => v2::MIN_HEADER_SIZE,
        };
        let signature_len = match flags & v2::IFLAG_SIGNED != 0 {
            true => v2::SIGNATURE_SIZE,
            false => 0,
        };
        let frame_len =
            STX_SIZE + header_len + usize::from(payload_len) + CHECKSUM_SIZE + signature_len;
        let Some(frame) = candidate.get(..frame_len) else {
            return;
        };
        let mut bytes = [0; MAX_FRAME_SIZE];
        bytes[..frame_len].copy_from_slice(frame);
        let raw = MAVLinkV2MessageRaw::from_bytes_unparsed(bytes);
        if !raw.has_valid_crc::<MavMessage>() {
            at += 1;
            continue;
        }
        at += frame_len;
        if signing.is_some_and(|s| !s.verify_signature(&raw)) {
            continue;
        }
        out.extend(decode(&MAVLinkMessageRaw::V2(raw), Some(from)));
    }
}

async fn read_stream(conn: StreamConnection, tx: mpsc::Sender<Received>, bell: Ringer) {
    loop {
        let raw = match conn.recv_raw().await {
            Ok(raw) => raw,
            Err(mavlink::error::MessageReadError::Io(e)) => {
                tracing::error!("MAVLink link: {e}");
                if e.kind() == std::io::ErrorKind::UnexpectedEof {
                    return;
                }
                tokio::time::sleep(std::time::Duration::from_millis(100)).await;
                continue;
            }
            Err(e) => {
                tracing::debug!("MAVLink frame skipped: {e}");
                continue;
            }
        };
        let Some(received) = decode(&raw, None) else {
            continue;
        };
        if tx.send(received).await.is_err() {
            return;
        }
        bell.ring();
    }
}

/// A raw frame's bytes.
pub fn frame_bytes(raw: &MAVLinkMessageRaw) -> &[u8] {
    match raw {
        MAVLinkMessageRaw::V1(v1) => v1.raw_bytes(),
        MAVLinkMessageRaw::V2(v2) => v2.raw_bytes(),
    }
}

fn decode(raw: &MAVLinkMessageRaw, from: Option<SocketAddr>) -> Option<Received> {
    let message_id = raw.message_id();
    let message = match inputs::is_taken(message_id) {
        true => Some(MavMessage::parse(raw.version(), message_id, raw.payload()).ok()?),
        false => None,
    };
    let signed = match raw {
        MAVLinkMessageRaw::V2(v2) => v2.incompatibility_flags() & 0x01 != 0,
        MAVLinkMessageRaw::V1(_) => false,
    };
    let header = MavHeader {
        system_id: raw.system_id(),
        component_id: raw.component_id(),
        sequence: raw.sequence(),
    };
    Some(Received {
        header,
        message_id,
        message,
        signed,
        from,
        frame: FrameBytes::new(frame_bytes(raw))?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::{
        ATTITUDE_DATA, ATTITUDE_QUATERNION_DATA, HEARTBEAT_DATA,
    };
    use mavlink::{MavlinkReader, MessageData};
    use std::os::fd::AsFd;
    use std::time::Duration;

    fn frame(sequence: u8, message: &MavMessage) -> Vec<u8> {
        let header = MavHeader {
            system_id: 1,
            component_id: 1,
            sequence,
        };
        let mut raw = MAVLinkV2MessageRaw::new();
        raw.serialize_message(header, message);
        raw.raw_bytes().to_vec()
    }

    async fn udpin() -> (Link, SocketAddr) {
        let link = connect("udpin:127.0.0.1:0", None).await.unwrap();
        let Transport::Datagram { socket, .. } = &link.transport else {
            unreachable!("a udpin link is a datagram link")
        };
        let at = socket.local_addr().unwrap();
        (link, at)
    }

    /// Whether the loop's wait on the link would end within `within`.
    fn woken(link: &Link, within: Duration) -> bool {
        let (_ringer, stop) = wait::bell().unwrap();
        wait::wait(link.wait_fd(), stop.as_fd(), within.as_secs_f64())
            .unwrap()
            .link
    }

    /// A burst of datagrams (one with two frames) is taken in one wake-up, every message in
    /// order, and the link then sleeps until the next datagram.
    #[tokio::test]
    async fn a_burst_is_taken_in_one_turn_and_the_link_then_sleeps_until_the_next_datagram() {
        let (mut link, at) = udpin().await;
        let peer = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let attitude = MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA::default());
        let heartbeat = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
        for seq in 0..5u8 {
            peer.send_to(&frame(seq, &attitude), at).unwrap();
        }
        let mut two = frame(5, &heartbeat);
        two.extend(frame(6, &attitude));
        peer.send_to(&two, at).unwrap();
        assert!(woken(&link, Duration::from_secs(5)));
        let mut out = Vec::new();
        link.receive_waiting(&AllowList::default(), &mut out);
        let sequences: Vec<u8> = out.iter().map(|m| m.header.sequence).collect();
        assert_eq!(sequences, [0, 1, 2, 3, 4, 5, 6]);
        assert!(
            out.iter()
                .all(|m| m.from == Some(peer.local_addr().unwrap()))
        );
        assert!(matches!(out[5].message, Some(MavMessage::HEARTBEAT(_))));
        assert!(
            !woken(&link, Duration::from_millis(50)),
            "woken with nothing to read"
        );
        peer.send_to(&frame(7, &heartbeat), at).unwrap();
        assert!(woken(&link, Duration::from_secs(5)));
        out.clear();
        link.receive_waiting(&AllowList::default(), &mut out);
        assert_eq!(out.len(), 1);
        // A message the daemon does not take comes unparsed, with its frame for the tlog.
        let unused = MavMessage::ATTITUDE(ATTITUDE_DATA::default());
        let sent = frame(8, &unused);
        peer.send_to(&sent, at).unwrap();
        assert!(woken(&link, Duration::from_secs(5)));
        out.clear();
        link.receive_waiting(&AllowList::default(), &mut out);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].message_id, ATTITUDE_DATA::ID);
        assert!(out[0].message.is_none());
        assert_eq!(out[0].frame.as_slice(), sent);
    }

    /// Bursts that fill the batches exactly and one more than that are read whole in one turn;
    /// a datagram that comes after a read has found the socket empty, before the loop waits
    /// again, still wakes it, and so does one that comes while it waits.
    #[tokio::test]
    async fn full_batches_are_read_on_and_a_datagram_after_a_short_one_still_wakes() {
        let (mut link, at) = udpin().await;
        let peer = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let heartbeat = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
        let mut out = Vec::new();
        let mut sequence = 0u8;
        for burst in [datagrams::SLOTS, 2 * datagrams::SLOTS + 1, 1] {
            for _ in 0..burst {
                peer.send_to(&frame(sequence, &heartbeat), at).unwrap();
                sequence = sequence.wrapping_add(1);
            }
            assert!(woken(&link, Duration::from_secs(5)));
            out.clear();
            link.receive_waiting(&AllowList::default(), &mut out);
            assert_eq!(out.len(), burst, "a burst of {burst}");
            // Sent after the read, before the wait.
            peer.send_to(&frame(sequence, &heartbeat), at).unwrap();
            sequence = sequence.wrapping_add(1);
            assert!(
                woken(&link, Duration::from_secs(5)),
                "a datagram after a burst of {burst} did not wake the link"
            );
            out.clear();
            link.receive_waiting(&AllowList::default(), &mut out);
            assert_eq!(out.len(), 1);
            assert!(!woken(&link, Duration::from_millis(50)));
        }
        // Sent while the link waits.
        let wait = std::thread::spawn(move || {
            let woke = woken(&link, Duration::from_secs(5));
            (woke, link)
        });
        std::thread::sleep(Duration::from_millis(20));
        peer.send_to(&frame(sequence, &heartbeat), at).unwrap();
        let (woke, mut link) = wait.join().unwrap();
        assert!(woke);
        out.clear();
        link.receive_waiting(&AllowList::default(), &mut out);
        assert_eq!(out.len(), 1);
    }

    /// Datagrams that came while the loop was not asleep are read without a wait first, and
    /// only those from allowed senders.
    #[tokio::test]
    async fn what_came_without_a_wake_up_is_read_and_refused_senders_are_dropped() {
        let (mut link, at) = udpin().await;
        let heartbeat = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
        let allowed = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let refused = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let allow = AllowList::parse(&[allowed.local_addr().unwrap().to_string()]).unwrap();
        refused.send_to(&frame(1, &heartbeat), at).unwrap();
        allowed.send_to(&frame(2, &heartbeat), at).unwrap();
        let mut out = Vec::new();
        let deadline = std::time::Instant::now() + Duration::from_secs(5);
        while out.is_empty() && std::time::Instant::now() < deadline {
            link.receive_waiting(&allow, &mut out);
        }
        let sequences: Vec<u8> = out.iter().map(|m| m.header.sequence).collect();
        assert_eq!(sequences, [2]);
    }

    /// The datagram framing agrees with the `mavlink` crate's reader on the same bytes, frame
    /// for frame: whole frames, frames with a corrupted byte (bad CRC, a bad length, unknown
    /// flags, a start byte moved), signed frames with a good and a bad signature, a frame cut
    /// off at the datagram's end, garbage in between.
    #[test]
    fn datagram_framing_agrees_with_the_mavlink_reader() {
        let key = [7u8; 32];
        let signer = SigningData::from_config(SigningConfig::new(key, 0, true, false));
        let attitude = MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA::default());
        let heartbeat = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
        let mut state = 0x2545_f491_4f6c_dd1d_u64;
        let mut next = move |n: usize| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state % n as u64) as usize
        };
        for round in 0..400 {
            let mut datagram = Vec::new();
            for sequence in 0..(1 + next(5)) as u8 {
                let message = if next(2) == 0 { &attitude } else { &heartbeat };
                let header = MavHeader {
                    system_id: 1,
                    component_id: 1,
                    sequence,
                };
                let mut raw = MAVLinkV2MessageRaw::new();
                if next(2) == 0 {
                    raw.serialize_message_for_signing(header, message);
                    signer.sign_message(&mut raw);
                } else {
                    raw.serialize_message(header, message);
                }
                let mut bytes = raw.raw_bytes().to_vec();
                match next(4) {
                    0 => {
                        let at = next(bytes.len());
                        bytes[at] = next(256) as u8;
                    }
                    1 => datagram.extend((0..next(6)).map(|_| [0xfd, 0, 3][next(3)])),
                    _ => {}
                }
                datagram.extend(bytes);
            }
            if next(3) == 0 {
                datagram.truncate(datagram.len() - 1 - next(datagram.len()));
            }
            let from: SocketAddr = "127.0.0.1:9".parse().unwrap();
            for signing in [false, true] {
                let verifier = |signing: bool| {
                    signing
                        .then(|| SigningData::from_config(SigningConfig::new(key, 0, true, true)))
                };
                let mut ours = Vec::new();
                datagram_messages(&datagram, from, verifier(signing).as_ref(), &mut ours);
                let ours: Vec<&[u8]> = ours.iter().map(|m| m.frame.as_slice()).collect();
                let reference_signing = verifier(signing);
                let mut reader = MavlinkReader::new(&datagram[..]);
                let mut theirs = Vec::new();
                while let Ok(raw) = reader.read_raw_message_signed::<MavMessage>(
                    MavlinkVersion::V2,
                    reference_signing.as_ref(),
                ) {
                    if decode(&raw, Some(from)).is_some() {
                        theirs.push(frame_bytes(&raw).to_vec());
                    }
                }
                assert_eq!(
                    ours, theirs,
                    "round {round}, signing {signing}: {datagram:?}"
                );
            }
        }
    }
}
