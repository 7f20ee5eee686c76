//! Reading a UDP socket a burst at a time: Linux's `recvmmsg` takes up to [`SLOTS`] datagrams,
//! with their senders, in one system call, and a batch that comes back short says that the
//! socket was empty, so no further call is needed to find that out. At 200 Hz the autopilot's
//! datagrams come two or three to a wake-up; read one call each and one more to find the
//! socket empty, they were half of the daemon's system calls.
//!
//! The one `unsafe` block here hands the kernel pointers into buffers this module owns, for
//! the length of the call.

use std::io;
use std::net::{Ipv4Addr, Ipv6Addr, SocketAddr, SocketAddrV4, SocketAddrV6};
use std::os::fd::{AsRawFd, RawFd};

/// Datagrams taken per system call. A wake-up's burst at 200 Hz is two or three; a longer one
/// (after the host held the daemon off the CPU) takes a call per this many.
pub const SLOTS: usize = 8;

/// A slot's size: the largest UDP payload fits, so that no datagram is cut, however many
/// frames it carries. Only the pages a datagram is written to become resident.
const SLOT_BYTES: usize = 65_536;

/// Receive buffers and senders for one call.
pub struct Batch {
    data: Vec<u8>,
    senders: [libc::sockaddr_storage; SLOTS],
    lens: [usize; SLOTS],
    sender_lens: [libc::socklen_t; SLOTS],
}

impl Default for Batch {
    fn default() -> Self {
        Self::new()
    }
}

impl Batch {
    pub fn new() -> Self {
        Self {
            data: vec![0u8; SLOTS * SLOT_BYTES],
            // SAFETY: sockaddr_storage is plain old data; all zeroes is a valid (unspecified)
            // address.
            senders: unsafe { std::mem::zeroed() },
            lens: [0; SLOTS],
            sender_lens: [0; SLOTS],
        }
    }

    /// Datagram `i` (below what the last [`Batch::receive`] returned) and its sender (`None` for an address family other
    /// than IPv4 and IPv6, which a UDP socket does not give).
    pub fn get(&self, i: usize) -> (&[u8], Option<SocketAddr>) {
        let start = i * SLOT_BYTES;
        let bytes = &self.data[start..start + self.lens[i]];
        (bytes, socket_addr(&self.senders[i], self.sender_lens[i]))
    }

    /// Takes the datagrams waiting in `socket`, up to [`SLOTS`], without waiting: `Ok(n)`
    /// with `n < SLOTS` means the socket was empty when the call returned; `WouldBlock` that it
    /// was empty to begin with.
    pub fn receive(&mut self, socket: &impl AsRawFd) -> io::Result<usize> {
        recvmmsg(socket.as_raw_fd(), self)
    }
}

fn recvmmsg(fd: RawFd, batch: &mut Batch) -> io::Result<usize> {
    let base = batch.data.as_mut_ptr();
    let mut iov: [libc::iovec; SLOTS] = std::array::from_fn(|i| libc::iovec {
        // In bounds: `data` holds SLOTS slots of SLOT_BYTES.
        iov_base: base.wrapping_add(i * SLOT_BYTES).cast(),
        iov_len: SLOT_BYTES,
    });
    // SAFETY: mmsghdr is plain old data; all zeroes is an empty header, filled in below.
    let mut headers: [libc::mmsghdr; SLOTS] = unsafe { std::mem::zeroed() };
    for (i, h) in headers.iter_mut().enumerate() {
        h.msg_hdr.msg_name = (&mut batch.senders[i] as *mut libc::sockaddr_storage).cast();
        h.msg_hdr.msg_namelen = size_of::<libc::sockaddr_storage>() as libc::socklen_t;
        h.msg_hdr.msg_iov = &mut iov[i];
        h.msg_hdr.msg_iovlen = 1;
    }
    // SAFETY: every pointer in `headers` (the iovecs, their slots in `batch.data`, the sender
    // addresses) points into memory owned by this frame or by `batch`, valid and not otherwise
    // borrowed for the call, with the lengths given; the kernel writes only within them.
    let n = unsafe {
        libc::recvmmsg(
            fd,
            headers.as_mut_ptr(),
            SLOTS as libc::c_uint,
            libc::MSG_DONTWAIT as _,
            std::ptr::null_mut(),
        )
    };
    if n < 0 {
        return Err(io::Error::last_os_error());
    }
    let n = n as usize;
    for (i, h) in headers.iter().enumerate().take(n) {
        batch.lens[i] = (h.msg_len as usize).min(SLOT_BYTES);
        batch.sender_lens[i] = h.msg_hdr.msg_namelen;
    }
    Ok(n)
}

/// A kernel socket address as the standard library's.
fn socket_addr(s: &libc::sockaddr_storage, len: libc::socklen_t) -> Option<SocketAddr> {
    let len = len as usize;
    match s.ss_family as libc::c_int {
        libc::AF_INET if len >= size_of::<libc::sockaddr_in>() => {
            // SAFETY: the family says the storage holds a sockaddr_in, and it is large enough.
            let a = unsafe { &*(s as *const libc::sockaddr_storage).cast::<libc::sockaddr_in>() };
            let ip = Ipv4Addr::from(u32::from_be(a.sin_addr.s_addr));
            Some(SocketAddrV4::new(ip, u16::from_be(a.sin_port)).into())
        }
        libc::AF_INET6 if len >= size_of::<libc::sockaddr_in6>() => {
            // SAFETY: the family says the storage holds a sockaddr_in6, and it is large enough.
            let a = unsafe { &*(s as *const libc::sockaddr_storage).cast::<libc::sockaddr_in6>() };
            let ip = Ipv6Addr::from(a.sin6_addr.s6_addr);
            let port = u16::from_be(a.sin6_port);
            Some(SocketAddrV6::new(ip, port, a.sin6_flowinfo, a.sin6_scope_id).into())
        }
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::net::UdpSocket;

    /// Bursts shorter than, as long as and longer than a batch come whole, in order, with
    /// their senders, over IPv4 and IPv6; a short batch and `WouldBlock` say the socket is
    /// empty.
    #[test]
    fn a_burst_comes_whole_in_order_with_its_senders() {
        for host in ["127.0.0.1:0", "[::1]:0"] {
            let Ok(rx) = UdpSocket::bind(host) else {
                continue; // no IPv6 on this host
            };
            let tx = UdpSocket::bind(host).unwrap();
            let at = rx.local_addr().unwrap();
            let mut batch = Batch::new();
            assert_eq!(
                batch.receive(&rx).unwrap_err().kind(),
                io::ErrorKind::WouldBlock
            );
            for burst in [3, SLOTS, SLOTS + 3] {
                let sent: Vec<Vec<u8>> = (0..burst).map(|k| vec![k as u8; 10 + 300 * k]).collect();
                for d in &sent {
                    tx.send_to(d, at).unwrap();
                }
                let mut got = Vec::new();
                loop {
                    match batch.receive(&rx) {
                        Ok(n) => {
                            for i in 0..n {
                                let (bytes, from) = batch.get(i);
                                assert_eq!(from, Some(tx.local_addr().unwrap()));
                                got.push(bytes.to_vec());
                            }
                            if n < SLOTS {
                                break;
                            }
                        }
                        Err(e) if e.kind() == io::ErrorKind::WouldBlock => break,
                        Err(e) => panic!("{e}"),
                    }
                }
                assert_eq!(got, sent, "a burst of {burst} from {host}");
            }
        }
    }

    /// The largest datagram UDP carries is taken uncut.
    #[test]
    fn the_largest_datagram_is_not_cut() {
        let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
        let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
        let big: Vec<u8> = (0..65_507).map(|k| (k % 251) as u8).collect();
        tx.send_to(&big, rx.local_addr().unwrap()).unwrap();
        tx.send_to(b"after", rx.local_addr().unwrap()).unwrap();
        let mut batch = Batch::new();
        assert_eq!(batch.receive(&rx).unwrap(), 2);
        assert_eq!(batch.get(0).0, &big[..]);
        assert_eq!(batch.get(1).0, b"after");
    }
}
