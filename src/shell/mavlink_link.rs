//! The autopilot link: a `mavlink` async connection (`udpin:`, `udpout:`, `tcpout:`,
//! `serial:` URLs), optional MAVLink 2 signing, and a reader task that hands decoded messages,
//! with whether their frame was signed, to the main loop.

use std::path::Path;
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

/// Reads a signing key file: 64 hexadecimal characters (the 32-byte key, as
/// `sha256(passphrase).hexdigest()` gives it for pymavlink's `setup_signing`).
pub fn read_signing_key(path: &Path) -> anyhow::Result<[u8; 32]> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read signing key file {}", path.display()))?;
    parse_hex_key(text.trim()).with_context(|| {
        format!(
            "signing key file {}: expected 64 hexadecimal characters",
            path.display()
        )
    })
}

fn parse_hex_key(text: &str) -> anyhow::Result<[u8; 32]> {
    anyhow::ensure!(
        text.len() == 64 && text.is_ascii(),
        "got {} characters",
        text.len()
    );
    let mut key = [0u8; 32];
    for (i, byte) in key.iter_mut().enumerate() {
        *byte = u8::from_str_radix(&text[2 * i..2 * i + 2], 16)?;
    }
    Ok(key)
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hex_keys_parse_and_anything_else_is_refused() {
        let hex = "00112233445566778899aabbccddeeff00112233445566778899AABBCCDDEEFF";
        let key = parse_hex_key(hex).unwrap();
        assert_eq!(key[1], 0x11);
        assert_eq!(key[31], 0xff);
        assert!(parse_hex_key("abc").is_err());
        assert!(parse_hex_key(&"zz".repeat(32)).is_err());
    }
}
