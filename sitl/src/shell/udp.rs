//! MAVLink-over-UDP links with the URL forms of interfaces.md:
//! `udpout:HOST:PORT` sends to a fixed peer (and hears whatever comes back);
//! `udpin:ADDR:PORT` binds and answers the last peer that sent to it.

use std::net::SocketAddr;

use tokio::net::{UdpSocket, lookup_host};

#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("link URL `{0}`: expected udpin:ADDR:PORT or udpout:HOST:PORT")]
    BadUrl(String),
    // The causes are in the messages, not also a `source()`, so an error chain prints them once.
    #[error("link URL `{url}`: cannot resolve `{addr}`: {error}")]
    Resolve {
        url: String,
        addr: String,
        error: std::io::Error,
    },
    #[error("link URL `{url}`: {error}")]
    Socket { url: String, error: std::io::Error },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Mode {
    In,
    Out,
}

pub struct UdpLink {
    socket: UdpSocket,
    peer: Option<SocketAddr>,
    mode: Mode,
    url: String,
}

impl UdpLink {
    pub async fn open(url: &str) -> Result<UdpLink, LinkError> {
        let (mode, addr) = match url.split_once(':') {
            Some(("udpin", rest)) => (Mode::In, rest),
            Some(("udpout", rest)) => (Mode::Out, rest),
            _ => return Err(LinkError::BadUrl(url.to_string())),
        };
        if addr
            .rsplit_once(':')
            .is_none_or(|(_, p)| p.parse::<u16>().is_err())
        {
            return Err(LinkError::BadUrl(url.to_string()));
        }
        let resolved = lookup_host(addr)
            .await
            .map_err(|error| LinkError::Resolve {
                url: url.to_string(),
                addr: addr.to_string(),
                error,
            })?
            .next()
            .ok_or_else(|| LinkError::BadUrl(url.to_string()))?;
        let socket_err = |error| LinkError::Socket {
            url: url.to_string(),
            error,
        };
        let (socket, peer) = match mode {
            Mode::In => (UdpSocket::bind(resolved).await.map_err(socket_err)?, None),
            Mode::Out => {
                let any: SocketAddr = if resolved.is_ipv4() {
                    "0.0.0.0:0".parse().expect("literal address")
                } else {
                    "[::]:0".parse().expect("literal address")
                };
                (
                    UdpSocket::bind(any).await.map_err(socket_err)?,
                    Some(resolved),
                )
            }
        };
        Ok(UdpLink {
            socket,
            peer,
            mode,
            url: url.to_string(),
        })
    }

    pub fn url(&self) -> &str {
        &self.url
    }

    /// Sends one datagram to the peer; without a peer yet (udpin before
    /// anyone spoke) the bytes are dropped, as rust-mavlink does.
    pub async fn send(&self, bytes: &[u8]) {
        if let Some(peer) = self.peer {
            // UDP is lossy by nature; an unreachable peer is not an error here.
            let _ = self.socket.send_to(bytes, peer).await;
        }
    }

    /// Receives one datagram into `buf`; for udpin the sender becomes the peer.
    pub async fn recv(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        loop {
            match self.socket.recv_from(buf).await {
                Ok((n, from)) => {
                    if self.mode == Mode::In {
                        self.peer = Some(from);
                    }
                    return Ok(n);
                }
                // ICMP port-unreachable from an absent peer surfaces here on Linux.
                Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => continue,
                Err(e) => return Err(e),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn bad_urls_are_refused_with_the_url_in_the_message() {
        for url in [
            "tcp:1.2.3.4:5",
            "udpin:0.0.0.0",
            "udpout:localhost:notaport",
            "14540",
        ] {
            let e = UdpLink::open(url).await.err().expect(url);
            assert!(e.to_string().contains(url), "{e}");
        }
    }

    #[tokio::test]
    async fn udpin_answers_whoever_spoke_last() {
        let mut server = UdpLink::open("udpin:127.0.0.1:0").await.unwrap();
        let port = server.socket.local_addr().unwrap().port();
        let client = UdpLink::open(&format!("udpout:127.0.0.1:{port}"))
            .await
            .unwrap();
        server.send(b"lost").await;
        client.send(b"hello").await;
        let mut buf = [0u8; 64];
        let n = server.recv(&mut buf).await.unwrap();
        assert_eq!(&buf[..n], b"hello");
        server.send(b"back").await;
        let n = client.socket.recv(&mut buf).await.unwrap();
        assert_eq!(&buf[..n], b"back");
    }
}
