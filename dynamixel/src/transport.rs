//! An in-memory byte transport that connects a [`crate::client::Client`] to a
//! [`MockBus`] in virtual time: a write reaches the bus at once, each reply can be read at
//! once and moves the virtual clock to when its last byte would have arrived. So tests and
//! benchmarks run at host speed while [`MockTransport::now_s`] keeps the bus's wire time.

use crate::mock::MockBus;
use crate::protocol::wire_time_s;
use std::collections::VecDeque;
use std::io;
use std::pin::Pin;
use std::task::{Context, Poll, Waker};
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};

/// A client-side transport to a mock bus.
#[derive(Debug)]
pub struct MockTransport {
    bus: MockBus,
    now_s: f64,
    inbox: VecDeque<(f64, Vec<u8>)>,
    reader: Option<Waker>,
}

impl MockTransport {
    pub fn new(bus: MockBus) -> MockTransport {
        MockTransport {
            bus,
            now_s: 0.0,
            inbox: VecDeque::new(),
            reader: None,
        }
    }

    pub fn bus(&self) -> &MockBus {
        &self.bus
    }

    pub fn bus_mut(&mut self) -> &mut MockBus {
        &mut self.bus
    }

    /// Virtual time on the bus (s).
    pub fn now_s(&self) -> f64 {
        self.now_s
    }

    /// Lets virtual time pass (servos move meanwhile).
    pub fn advance_to(&mut self, t: f64) {
        self.now_s = self.now_s.max(t);
        self.bus.advance(self.now_s);
    }
}

impl AsyncWrite for MockTransport {
    fn poll_write(
        self: Pin<&mut Self>,
        _cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        let this = self.get_mut();
        let replies = this.bus.receive(buf, this.now_s);
        this.now_s += wire_time_s(buf.len(), this.bus.baud());
        this.inbox.extend(replies);
        if let Some(w) = this.reader.take() {
            w.wake();
        }
        Poll::Ready(Ok(buf.len()))
    }

    fn poll_flush(self: Pin<&mut Self>, _cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Poll::Ready(Ok(()))
    }

    fn poll_shutdown(self: Pin<&mut Self>, _cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Poll::Ready(Ok(()))
    }
}

impl AsyncRead for MockTransport {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        let this = self.get_mut();
        let Some((t, bytes)) = this.inbox.front_mut() else {
            // Nothing will come unless the client writes again: its timeout ends the wait.
            this.reader = Some(cx.waker().clone());
            return Poll::Pending;
        };
        this.now_s = this.now_s.max(*t);
        let n = bytes.len().min(buf.remaining());
        buf.put_slice(&bytes[..n]);
        bytes.drain(..n);
        if bytes.is_empty() {
            this.inbox.pop_front();
        }
        Poll::Ready(Ok(()))
    }
}
