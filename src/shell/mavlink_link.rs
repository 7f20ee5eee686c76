//! The autopilot link: MAVLink 2 frames over UDP (our own socket, so that each frame's sender
//! address is known and output goes where [`crate::routing::Router`] says), or over TCP and
//! serial through the `mavlink` crate's connection (one peer: nothing to route). Optional
//! MAVLink 2 signing; a reader task hands each decoded message, its raw frame (for the tlog)
//! and its sender's address to the main loop. Frames are encoded here, with our own sequence
//! numbers and signatures, so what the tlog records is byte for byte what was sent.

use std::net::SocketAddr;
use std::sync::Arc;

use anyhow::Context as _;
use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{
    AsyncMavConnection, MAVLinkMessageRaw, MAVLinkV2MessageRaw, MavHeader, MavlinkReader,
    MavlinkVersion, Message, SigningConfig, SigningData,
};
use tokio::net::UdpSocket;
use tokio::sync::mpsc;

use crate::routing::{AllowList, Router};

/// A stream connection of the `mavlink` crate, shared between the reader task and the sender.
type StreamConnection = Arc<mavlink::AsyncConnection<MavMessage>>;

enum Transport {
    /// `udpin:` (listens; destinations from the routing table) or `udpout:`/`udpbcast:` (a
    /// fixed destination besides).
    Datagram {
        socket: Arc<UdpSocket>,
        fixed: Option<SocketAddr>,
        /// The same socket (a duplicate descriptor, non-blocking) read directly by
        /// [`Link::receive_waiting`]: tokio's `try_recv_from` answers from its cached
        /// readiness, which its driver has not yet refreshed on a wake-up after a stall.
        direct: std::net::UdpSocket,
    },
    /// `tcpin:`, `tcpout:`, `serial:`: one peer.
    Stream(StreamConnection),
}

/// The open link.
pub struct Link {
    transport: Transport,
    signing: Option<Arc<SigningData>>,
    sequence: u8,
}

/// One received message.
pub struct Received {
    pub header: MavHeader,
    pub message: MavMessage,
    /// The frame carried a signature the link verified.
    pub signed: bool,
    /// The sender's address on a datagram link.
    pub from: Option<SocketAddr>,
    /// The frame as it came (for the tlog).
    pub frame: Vec<u8>,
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
            let direct = socket.try_clone()?;
            Transport::Datagram {
                socket: Arc::new(UdpSocket::from_std(socket)?),
                fixed,
                direct,
            }
        }
        None => {
            let mut conn = mavlink::connect_async::<MavMessage>(url)
                .await
                .with_context(|| format!("cannot open MAVLink link {url}"))?;
            conn.set_protocol_version(MavlinkVersion::V2);
            conn.setup_signing(config.clone());
            Transport::Stream(Arc::new(conn))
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
            Transport::Stream(_) => None,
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
    /// destination yet, or a `tcpin:` link with no client, sends nothing).
    pub async fn send(
        &self,
        frame: &MAVLinkV2MessageRaw,
        destinations: &[SocketAddr],
    ) -> std::io::Result<bool> {
        match &self.transport {
            Transport::Datagram { socket, .. } => {
                let mut result = Ok(false);
                for to in destinations {
                    match socket.send_to(frame.raw_bytes(), to).await {
                        Ok(_) => {
                            result = result.map(|_| true);
                        }
                        Err(e) => result = Err(e),
                    }
                }
                result
            }
            Transport::Stream(conn) => conn
                .send_raw(&MAVLinkMessageRaw::V2(*frame))
                .await
                .map(|n| n > 0)
                .map_err(std::io::Error::other),
        }
    }

    /// Every datagram already waiting in the socket, decoded, without waiting for more
    /// (datagram links; a stream link leaves its bytes to the reader task). The main loop
    /// takes these after the reader task's and before a cycle: after the daemon itself was
    /// off the CPU, what the autopilot sent meanwhile sits in the socket, and the cycle must
    /// judge the streams on it, not on the part the reader task has passed on so far (it
    /// would see streams that never stopped as stale and go to failsafe).
    pub fn receive_waiting(&self, allow: &AllowList, buffer: &mut [u8], out: &mut Vec<Received>) {
        let Transport::Datagram { direct, .. } = &self.transport else {
            return;
        };
        while let Ok((n, from)) = direct.recv_from(buffer) {
            if allow.permits(from) {
                out.extend(datagram_messages(
                    &buffer[..n],
                    from,
                    self.signing.as_deref(),
                ));
            }
        }
    }

    /// Reads frames until the link fails, decoding each; frames that do not decode (unknown
    /// messages, bad enums, bad signatures) are skipped: garbage on the link must not stop the
    /// daemon. On a datagram link, datagrams from addresses `allow` refuses are not read.
    pub fn spawn_reader(
        &self,
        tx: mpsc::Sender<Received>,
        allow: AllowList,
    ) -> tokio::task::JoinHandle<()> {
        match &self.transport {
            Transport::Datagram { socket, .. } => {
                let socket = socket.clone();
                let signing = self.signing.clone();
                tokio::spawn(read_datagrams(socket, signing, allow, tx))
            }
            Transport::Stream(conn) => tokio::spawn(read_stream(conn.clone(), tx)),
        }
    }
}

async fn read_datagrams(
    socket: Arc<UdpSocket>,
    signing: Option<Arc<SigningData>>,
    allow: AllowList,
    tx: mpsc::Sender<Received>,
) {
    let mut buffer = vec![0u8; 65_536];
    let mut refused_reported = false;
    loop {
        let (n, from) = match socket.recv_from(&mut buffer).await {
            Ok(got) => got,
            Err(e) => {
                // ICMP port unreachable from a peer that went away, and the like; a pause so
                // that an error that persists cannot spin.
                tracing::debug!("MAVLink link: {e}");
                tokio::time::sleep(std::time::Duration::from_millis(1)).await;
                continue;
            }
        };
        if !allow.permits(from) {
            if !refused_reported {
                tracing::warn!("MAVLink from {from} ignored: not in mavlink.allow_from");
                refused_reported = true;
            }
            continue;
        }
        for received in datagram_messages(&buffer[..n], from, signing.as_deref()) {
            if tx.send(received).await.is_err() {
                return;
            }
        }
    }
}

/// The messages of one datagram from `from`; frames that do not decode (or whose signature
/// fails) are skipped.
fn datagram_messages(
    datagram: &[u8],
    from: SocketAddr,
    signing: Option<&SigningData>,
) -> Vec<Received> {
    let mut reader = MavlinkReader::new(datagram);
    let mut out = Vec::new();
    // Ends at the datagram's end (an EOF error); bad frames are skipped inside.
    while let Ok(raw) = reader.read_raw_message_signed::<MavMessage>(MavlinkVersion::V2, signing) {
        out.extend(decode(&raw, Some(from)));
    }
    out
}

async fn read_stream(conn: StreamConnection, tx: mpsc::Sender<Received>) {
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
    let message = MavMessage::parse(raw.version(), raw.message_id(), raw.payload()).ok()?;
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
        message,
        signed,
        from,
        frame: frame_bytes(raw).to_vec(),
    })
}
