//! The autopilot link: a `mavlink` async connection (`udpin:`, `udpout:`, `tcpout:`,
//! `serial:` URLs), optional MAVLink 2 signing, and a reader task that hands decoded messages,
//! with whether their frame was signed, to the main loop.

use std::sync::Arc;

use anyhow::Context as _;
use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{AsyncMavConnection, MAVLinkMessageRaw, MavHeader, Message};
use tokio::sync::mpsc;

/// The connection, shared between the reader task and the sender.
pub type Link = Arc<mavlink::AsyncConnection<MavMessage>>;

/// One received message.
pub struct Received {
    pub header: MavHeader,
    pub message: MavMessage,
    /// The frame carried a signature the connection verified.
    pub signed: bool,
}

/// Opens the link. With a key, outgoing frames are signed and incoming signed frames are
/// verified (bad or replayed signatures are dropped); unsigned frames still come through, so
/// the autopilot's streams need not be signed, and the core refuses unsigned sets and commands.
pub async fn connect(url: &str, signing_key: Option<[u8; 32]>) -> anyhow::Result<Link> {
    let mut conn = mavlink::connect_async::<MavMessage>(url)
        .await
        .with_context(|| format!("cannot open MAVLink link {url}"))?;
    conn.set_protocol_version(mavlink::MavlinkVersion::V2);
    if let Some(key) = signing_key {
        conn.setup_signing(Some(mavlink::SigningConfig::new(key, 0, true, true)));
    }
    Ok(Arc::new(conn))
}

/// Reads frames until the link fails, decoding each; frames that do not decode (unknown
/// messages, bad enums) are skipped: garbage on the link must not stop the daemon.
pub fn spawn_reader(link: Link, tx: mpsc::Sender<Received>) -> tokio::task::JoinHandle<()> {
    tokio::spawn(async move {
        loop {
            let raw = match link.recv_raw().await {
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
            let Some(received) = decode(&raw) else {
                continue;
            };
            if tx.send(received).await.is_err() {
                return;
            }
        }
    })
}

fn decode(raw: &MAVLinkMessageRaw) -> Option<Received> {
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
    })
}
