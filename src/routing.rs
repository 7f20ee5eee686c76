//! Where the daemon's MAVLink frames go on a datagram link, and whose frames it believes: the
//! routing table of mavlink-router and PX4's forwarding, without I/O (the shell owns the
//! socket and passes the time in).
//!
//! A UDP port hears anyone who can reach it, so the address a frame came from is not who the
//! link belongs to. The table remembers the address each (system, component) was last heard
//! from; a binding moves to a new address only once the old one has been silent for the
//! timeout, so a second sender claiming the autopilot's ids is dropped while the autopilot
//! lives. Output goes to the autopilot's address and, as a router would forward it, to every
//! address that has shown a heartbeat or sent a request (parameter or command) within the
//! timeout: a ground station on the same port sees the daemon, and a request is answered where
//! it came from. An address that only sends other frames gets nothing, and nothing any sender
//! does takes the output away from the autopilot. `mavlink.allow_from` shuts out every other
//! address before any of this.

use std::net::{IpAddr, SocketAddr};

/// Most (system, component) bindings remembered; a flood of made-up ids cannot grow it.
const MAX_ROUTES: usize = 64;
/// Most addresses that get copies of the output besides the autopilot.
const MAX_PEERS: usize = 8;

/// One entry of `mavlink.allow_from`: an address with port, an address (any port), or a CIDR
/// block.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AllowRule {
    Exact(SocketAddr),
    Net { ip: IpAddr, prefix_bits: u8 },
}

impl AllowRule {
    /// Parses `"127.0.0.1:14550"`, `"10.0.0.2"`, `"192.168.1.0/24"` or `"[::1]:14550"`.
    pub fn parse(text: &str) -> Result<AllowRule, String> {
        let text = text.trim();
        if let Ok(addr) = text.parse::<SocketAddr>() {
            return Ok(AllowRule::Exact(addr));
        }
        let (ip_text, prefix) = match text.split_once('/') {
            Some((ip, bits)) => (ip, Some(bits)),
            None => (text, None),
        };
        let ip: IpAddr = ip_text.parse().map_err(|_| {
            format!("{text:?} is not an address (IP:PORT, IP or IP/PREFIX, e.g. 192.168.1.0/24)")
        })?;
        let max_bits = if ip.is_ipv4() { 32 } else { 128 };
        let prefix_bits = match prefix {
            None => max_bits,
            Some(bits) => bits
                .parse::<u8>()
                .ok()
                .filter(|b| *b <= max_bits)
                .ok_or_else(|| format!("{text:?}: prefix length must be 0..={max_bits}"))?,
        };
        Ok(AllowRule::Net { ip, prefix_bits })
    }

    pub fn permits(&self, addr: SocketAddr) -> bool {
        match *self {
            AllowRule::Exact(a) => a == addr,
            AllowRule::Net { ip, prefix_bits } => match (ip, addr.ip()) {
                (IpAddr::V4(net), IpAddr::V4(a)) => {
                    same_prefix(u32::from(net).into(), u32::from(a).into(), prefix_bits, 32)
                }
                (IpAddr::V6(net), IpAddr::V6(a)) => {
                    same_prefix(u128::from(net), u128::from(a), prefix_bits, 128)
                }
                _ => false,
            },
        }
    }
}

fn same_prefix(a: u128, b: u128, prefix_bits: u8, width: u32) -> bool {
    let shift = width - u32::from(prefix_bits);
    shift >= width || (a >> shift) == (b >> shift)
}

/// `mavlink.allow_from`: empty allows every address.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct AllowList(Vec<AllowRule>);

impl AllowList {
    /// Parses every entry; the error names the first bad one.
    pub fn parse<S: AsRef<str>>(entries: &[S]) -> Result<AllowList, String> {
        entries
            .iter()
            .map(|e| AllowRule::parse(e.as_ref()))
            .collect::<Result<_, _>>()
            .map(AllowList)
    }

    pub fn permits(&self, addr: SocketAddr) -> bool {
        self.0.is_empty() || self.0.iter().any(|r| r.permits(addr))
    }
}

/// What a frame says about its sender, for routing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameKind {
    Heartbeat,
    /// A parameter request or set, or a command: it wants an answer.
    Request,
    Other,
}

impl FrameKind {
    /// By MAVLink message id.
    pub fn of_message_id(id: u32) -> FrameKind {
        use mavlink::MessageData;
        use mavlink::dialects::ardupilotmega::{
            COMMAND_INT_DATA, COMMAND_LONG_DATA, FILE_TRANSFER_PROTOCOL_DATA, HEARTBEAT_DATA,
            PARAM_REQUEST_LIST_DATA, PARAM_REQUEST_READ_DATA, PARAM_SET_DATA,
        };
        const REQUESTS: [u32; 6] = [
            PARAM_REQUEST_READ_DATA::ID,
            PARAM_REQUEST_LIST_DATA::ID,
            PARAM_SET_DATA::ID,
            COMMAND_INT_DATA::ID,
            COMMAND_LONG_DATA::ID,
            FILE_TRANSFER_PROTOCOL_DATA::ID,
        ];
        if id == HEARTBEAT_DATA::ID {
            FrameKind::Heartbeat
        } else if REQUESTS.contains(&id) {
            FrameKind::Request
        } else {
            FrameKind::Other
        }
    }
}

/// What to do with a received frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    Accept,
    /// The address is not in `mavlink.allow_from`.
    NotAllowed,
    /// Its (system, component) is bound to another address that is still alive.
    Spoofed {
        bound_to: SocketAddr,
    },
}

#[derive(Debug, Clone, Copy)]
struct Route {
    system_id: u8,
    component_id: u8,
    addr: SocketAddr,
    last_heard_s: f64,
}

#[derive(Debug, Clone, Copy)]
struct Peer {
    addr: SocketAddr,
    last_heard_s: f64,
}

/// The routing table of one datagram link.
#[derive(Debug, Clone)]
pub struct Router {
    allow: AllowList,
    /// `udpout:`'s configured destination: always sent to.
    fixed: Option<SocketAddr>,
    timeout_s: f64,
    routes: Vec<Route>,
    peers: Vec<Peer>,
    spoofed_frames: u64,
}

impl Router {
    /// `timeout_s`: how long a binding or a peer lives without a frame (the heartbeat timeout).
    pub fn new(allow: AllowList, fixed: Option<SocketAddr>, timeout_s: f64) -> Router {
        Router {
            allow,
            fixed,
            timeout_s,
            routes: Vec::new(),
            peers: Vec::new(),
            spoofed_frames: 0,
        }
    }

    /// Whether datagrams from `addr` are read at all.
    pub fn permits(&self, addr: SocketAddr) -> bool {
        self.allow.permits(addr)
    }

    /// A frame from `from` with the sender's ids; updates the table and says whether to
    /// believe it.
    pub fn on_frame(
        &mut self,
        now_s: f64,
        from: SocketAddr,
        system_id: u8,
        component_id: u8,
        kind: FrameKind,
    ) -> Verdict {
        if !self.allow.permits(from) {
            return Verdict::NotAllowed;
        }
        let alive = |t: f64| now_s - t < self.timeout_s;
        match self
            .routes
            .iter_mut()
            .find(|r| r.system_id == system_id && r.component_id == component_id)
        {
            Some(r) if r.addr != from && alive(r.last_heard_s) => {
                self.spoofed_frames += 1;
                return Verdict::Spoofed { bound_to: r.addr };
            }
            Some(r) => {
                r.addr = from;
                r.last_heard_s = now_s;
            }
            None => {
                let route = Route {
                    system_id,
                    component_id,
                    addr: from,
                    last_heard_s: now_s,
                };
                insert_bounded(&mut self.routes, route, MAX_ROUTES, |r| {
                    (!alive(r.last_heard_s)).then_some(r.last_heard_s)
                });
            }
        }
        if kind != FrameKind::Other {
            match self.peers.iter_mut().find(|p| p.addr == from) {
                Some(p) => p.last_heard_s = now_s,
                None => {
                    let peer = Peer {
                        addr: from,
                        last_heard_s: now_s,
                    };
                    insert_bounded(&mut self.peers, peer, MAX_PEERS, |p| {
                        (!alive(p.last_heard_s)).then_some(p.last_heard_s)
                    });
                }
            }
        }
        Verdict::Accept
    }

    /// Frames dropped as [`Verdict::Spoofed`] so far.
    pub fn spoofed_frames(&self) -> u64 {
        self.spoofed_frames
    }

    /// The address `(system, component)` was last heard from, however long ago.
    pub fn address_of(&self, system_id: u8, component_id: u8) -> Option<SocketAddr> {
        self.routes
            .iter()
            .find(|r| r.system_id == system_id && r.component_id == component_id)
            .map(|r| r.addr)
    }

    /// Where the daemon's output goes now: the fixed destination, the autopilot's address
    /// (kept while it is silent, so stream requests reach it when it comes back) and every
    /// peer heard within the timeout, each once.
    pub fn destinations(&self, now_s: f64, autopilot: Option<(u8, u8)>, out: &mut Vec<SocketAddr>) {
        out.clear();
        let mut add = |a: SocketAddr| {
            if !out.contains(&a) {
                out.push(a);
            }
        };
        self.fixed.into_iter().for_each(&mut add);
        autopilot
            .and_then(|(s, c)| self.address_of(s, c))
            .into_iter()
            .for_each(&mut add);
        self.peers
            .iter()
            .filter(|p| now_s - p.last_heard_s < self.timeout_s)
            .for_each(|p| add(p.addr));
    }
}

/// Pushes `item`, or when `items` is full replaces the entry `evictable` ranks lowest (it
/// returns a rank only for entries that may go); with none, `item` is not kept.
fn insert_bounded<T>(
    items: &mut Vec<T>,
    item: T,
    capacity: usize,
    evictable: impl Fn(&T) -> Option<f64>,
) {
    if items.len() < capacity {
        items.push(item);
        return;
    }
    let oldest = items
        .iter()
        .enumerate()
        .filter_map(|(i, x)| evictable(x).map(|rank| (i, rank)))
        .min_by(|a, b| a.1.total_cmp(&b.1));
    if let Some((i, _)) = oldest {
        items[i] = item;
    }
}

#[cfg(test)]
mod tests;
