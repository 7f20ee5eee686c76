//! Recording and replay of bus sessions.
//!
//! # File format (`dxl-bus-recording v1`)
//! Plain text, one event a line, so a session can be read, diffed and edited by hand:
//! ```text
//! # dxl-bus-recording v1
//! # baud 1000000
//! 0.000000 > FF FF FD 00 01 03 00 01 19 4E
//! 0.000740 < FF FF FD 00 01 07 00 55 00 FC 03 34 2B 1D
//! ```
//! - Lines starting with `#` are comments; `# baud N` gives the bus baud (optional).
//! - An event is `T DIR HEX…`: `T` seconds since the session began (decimal), `DIR` `>`
//!   for bytes the host sent to the servos or `<` for bytes the servos sent to the host,
//!   then the bytes as they crossed the wire (two hex digits each, space separated), in
//!   the chunks they arrived in. Times never decrease.
//! - A server that cannot keep the bus's time notes it in comments a reader may skip:
//!   `# late T D` (the mock's pty server: a reply due at bus time `T` went out `D` seconds
//!   late, written when `D` exceeds [`LATE_NOTE_S`]) and `# stall T D` (`aadc-sitl`: its
//!   simulation loop did not run for `D` seconds before bus time `T`). A test that sees a
//!   client time out can tell from them whether the bus was slow.
//!
//! A [`Recorder`] writes this (the `dxl-mockbus --record` option and the [`Recorded`]
//! transport wrapper use it); [`Recording::parse`] reads it; [`decode_session`] runs a
//! recording through the codec, and [`ReplayTransport`] plays it back to a
//! [`crate::client::Client`], failing if the client sends anything other than what was
//! recorded, so a decoded result or a regression reproduces exactly.

use crate::protocol::{DecodeError, Decoder, Packet};
use std::collections::VecDeque;
use std::io::{self, Write};
use std::pin::Pin;
use std::task::{Context, Poll, Waker};
use std::time::Instant;
use thiserror::Error;
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};

/// The first line of every recording.
pub const MAGIC: &str = "# dxl-bus-recording v1";

/// Replies later than this are noted as `# late` by the mock's pty server, s.
pub const LATE_NOTE_S: f64 = 0.002;

/// Which way bytes went.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// Host to servos (`>`).
    ToServos,
    /// Servos to host (`<`).
    ToHost,
}

impl Direction {
    fn symbol(self) -> char {
        match self {
            Direction::ToServos => '>',
            Direction::ToHost => '<',
        }
    }
}

/// One chunk of bytes on the wire.
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    pub t_s: f64,
    pub direction: Direction,
    pub bytes: Vec<u8>,
}

/// A parsed recording.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Recording {
    pub baud: Option<u32>,
    pub events: Vec<Event>,
}

/// A recording that does not parse, with the line and the reason.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("recording line {line}: {why}")]
pub struct RecordError {
    pub line: usize,
    pub why: String,
}

impl Recording {
    /// Parses the text format.
    pub fn parse(text: &str) -> Result<Recording, RecordError> {
        let mut rec = Recording::default();
        let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l.trim()));
        match lines.next() {
            Some((_, MAGIC)) => {}
            _ => {
                return Err(RecordError {
                    line: 1,
                    why: format!("expected `{MAGIC}`"),
                });
            }
        }
        let mut last_t = f64::NEG_INFINITY;
        for (line, l) in lines {
            let err = |why: String| RecordError { line, why };
            if let Some(comment) = l.strip_prefix('#') {
                if let Some(b) = comment.trim().strip_prefix("baud ") {
                    rec.baud = Some(
                        b.trim()
                            .parse()
                            .map_err(|_| err(format!("baud `{b}` is not a number")))?,
                    );
                }
                continue;
            }
            if l.is_empty() {
                continue;
            }
            let mut fields = l.split_whitespace();
            let t = fields.next().unwrap_or_default();
            let t_s: f64 = t
                .parse()
                .map_err(|_| err(format!("time `{t}` is not a number")))?;
            if !t_s.is_finite() || t_s < last_t {
                return Err(err(format!("time {t} is not finite or goes backwards")));
            }
            last_t = t_s;
            let direction = match fields.next() {
                Some(">") => Direction::ToServos,
                Some("<") => Direction::ToHost,
                other => return Err(err(format!("direction {other:?} is neither `>` nor `<`"))),
            };
            let bytes = fields
                .map(|h| match (h.len(), u8::from_str_radix(h, 16)) {
                    (2, Ok(b)) => Ok(b),
                    _ => Err(err(format!("`{h}` is not a hex byte"))),
                })
                .collect::<Result<Vec<u8>, _>>()?;
            if bytes.is_empty() {
                return Err(err("an event without bytes".into()));
            }
            rec.events.push(Event {
                t_s,
                direction,
                bytes,
            });
        }
        Ok(rec)
    }

    /// The text format.
    pub fn to_text(&self) -> String {
        let mut out = header(self.baud);
        for e in &self.events {
            out.push_str(&event_line(e.t_s, e.direction, &e.bytes));
        }
        out
    }
}

/// Writes a recording line by line, flushing each, so a killed process loses nothing.
pub struct Recorder {
    out: Box<dyn Write + Send>,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Recorder")
    }
}

impl Recorder {
    /// Starts a recording on `out` (writes the header).
    pub fn new<W: Write + Send + 'static>(out: W, baud: Option<u32>) -> io::Result<Recorder> {
        let mut r = Recorder { out: Box::new(out) };
        r.out.write_all(header(baud).as_bytes())?;
        r.out.flush()?;
        Ok(r)
    }

    /// Starts a recording in a new file.
    pub fn create(path: &std::path::Path, baud: Option<u32>) -> io::Result<Recorder> {
        Recorder::new(std::fs::File::create(path)?, baud)
    }

    /// Appends one event.
    pub fn record(&mut self, t_s: f64, direction: Direction, bytes: &[u8]) -> io::Result<()> {
        if bytes.is_empty() {
            return Ok(());
        }
        self.out
            .write_all(event_line(t_s, direction, bytes).as_bytes())?;
        self.out.flush()
    }

    /// Appends a timing note, `# KIND T D` (module doc): `kind` happened at bus time `t_s`,
    /// `d_s` seconds off the bus's time.
    pub fn note(&mut self, kind: &str, t_s: f64, d_s: f64) -> io::Result<()> {
        writeln!(self.out, "# {kind} {t_s:.6} {d_s:.6}")?;
        self.out.flush()
    }
}

fn header(baud: Option<u32>) -> String {
    match baud {
        Some(b) => format!("{MAGIC}\n# baud {b}\n"),
        None => format!("{MAGIC}\n"),
    }
}

fn event_line(t_s: f64, direction: Direction, bytes: &[u8]) -> String {
    let mut line = format!("{t_s:.6} {}", direction.symbol());
    for b in bytes {
        line.push_str(&format!(" {b:02X}"));
    }
    line.push('\n');
    line
}

/// What the codec makes of one recorded chunk.
#[derive(Debug, Clone, PartialEq)]
pub struct DecodedEvent {
    pub t_s: f64,
    pub direction: Direction,
    pub items: Vec<Result<Packet, DecodeError>>,
}

/// Runs a recording through two decoders, one per direction, chunk by chunk as it arrived.
pub fn decode_session(rec: &Recording) -> Vec<DecodedEvent> {
    let (mut to_servos, mut to_host) = (Decoder::new(), Decoder::new());
    rec.events
        .iter()
        .map(|e| {
            let d = match e.direction {
                Direction::ToServos => &mut to_servos,
                Direction::ToHost => &mut to_host,
            };
            d.push(&e.bytes);
            DecodedEvent {
                t_s: e.t_s,
                direction: e.direction,
                items: d.by_ref().collect(),
            }
        })
        .collect()
}

/// A transport wrapper that records everything through it, timed by the wall clock.
#[derive(Debug)]
pub struct Recorded<T> {
    inner: T,
    start: Instant,
    recorder: Recorder,
}

impl<T> Recorded<T> {
    pub fn new(inner: T, recorder: Recorder) -> Recorded<T> {
        Recorded {
            inner,
            start: Instant::now(),
            recorder,
        }
    }

    pub fn into_inner(self) -> T {
        self.inner
    }

    fn log(&mut self, direction: Direction, bytes: &[u8]) -> io::Result<()> {
        let t = self.start.elapsed().as_secs_f64();
        self.recorder.record(t, direction, bytes)
    }
}

impl<T: AsyncRead + Unpin> AsyncRead for Recorded<T> {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        let this = self.get_mut();
        let before = buf.filled().len();
        let r = Pin::new(&mut this.inner).poll_read(cx, buf);
        if let Poll::Ready(Ok(())) = r {
            let fresh = buf.filled()[before..].to_vec();
            this.log(Direction::ToHost, &fresh)?;
        }
        r
    }
}

impl<T: AsyncWrite + Unpin> AsyncWrite for Recorded<T> {
    fn poll_write(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        let this = self.get_mut();
        let r = Pin::new(&mut this.inner).poll_write(cx, buf);
        if let Poll::Ready(Ok(n)) = r {
            this.log(Direction::ToServos, &buf[..n])?;
        }
        r
    }

    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().inner).poll_flush(cx)
    }

    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().inner).poll_shutdown(cx)
    }
}

/// Plays a recording back as the servos' side of the bus: what the client writes must be
/// exactly the next recorded `>` bytes (in any chunking); then the `<` chunks that followed
/// become readable. Anything else is an `InvalidData` error naming the event.
#[derive(Debug)]
pub struct ReplayTransport {
    events: VecDeque<(usize, Event)>,
    expected: VecDeque<(usize, u8)>,
    readable: VecDeque<u8>,
    reader: Option<Waker>,
}

impl ReplayTransport {
    pub fn new(rec: &Recording) -> ReplayTransport {
        let events = rec.events.iter().cloned().enumerate().collect();
        let mut t = ReplayTransport {
            events,
            expected: VecDeque::new(),
            readable: VecDeque::new(),
            reader: None,
        };
        t.release_replies();
        t
    }

    /// True once every recorded event has been played.
    pub fn finished(&self) -> bool {
        self.events.is_empty() && self.expected.is_empty() && self.readable.is_empty()
    }

    /// Once the host has written everything expected so far: makes the recorded replies
    /// up to the next host chunk readable, and expects that chunk.
    fn release_replies(&mut self) {
        while self.expected.is_empty() {
            let Some((i, e)) = self.events.pop_front() else {
                return;
            };
            match e.direction {
                Direction::ToHost => self.readable.extend(e.bytes),
                Direction::ToServos => self.expected.extend(e.bytes.into_iter().map(|b| (i, b))),
            }
        }
        if !self.readable.is_empty()
            && let Some(w) = self.reader.take()
        {
            w.wake();
        }
    }
}

impl AsyncWrite for ReplayTransport {
    fn poll_write(
        self: Pin<&mut Self>,
        _cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        let this = self.get_mut();
        for (k, &b) in buf.iter().enumerate() {
            match this.expected.pop_front() {
                Some((_, want)) if want == b => {}
                Some((event, want)) => {
                    return Poll::Ready(Err(io::Error::new(
                        io::ErrorKind::InvalidData,
                        format!(
                            "replay diverged in event {}: sent 0x{b:02X} where 0x{want:02X} was recorded",
                            event + 1
                        ),
                    )));
                }
                None => {
                    return Poll::Ready(Err(io::Error::new(
                        io::ErrorKind::InvalidData,
                        format!(
                            "replay diverged: {} bytes sent beyond the recording",
                            buf.len() - k
                        ),
                    )));
                }
            }
            if this.expected.is_empty() {
                this.release_replies();
            }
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

impl AsyncRead for ReplayTransport {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        let this = self.get_mut();
        if this.readable.is_empty() {
            // Nothing was recorded here: the client's timeout ends the wait, as it did.
            this.reader = Some(cx.waker().clone());
            return Poll::Pending;
        }
        let n = this.readable.len().min(buf.remaining());
        let chunk: Vec<u8> = this.readable.drain(..n).collect();
        buf.put_slice(&chunk);
        Poll::Ready(Ok(()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_round_trip_and_errors_name_the_line() {
        let rec = Recording {
            baud: Some(1_000_000),
            events: vec![
                Event {
                    t_s: 0.0,
                    direction: Direction::ToServos,
                    bytes: vec![0xFF, 0x01],
                },
                Event {
                    t_s: 0.25,
                    direction: Direction::ToHost,
                    bytes: vec![0xAB],
                },
            ],
        };
        let text = rec.to_text();
        assert_eq!(
            text,
            "# dxl-bus-recording v1\n# baud 1000000\n0.000000 > FF 01\n0.250000 < AB\n"
        );
        assert_eq!(Recording::parse(&text).unwrap(), rec);
        let bad = "# dxl-bus-recording v1\n0.1 > FF\n0.05 < 01\n";
        assert_eq!(Recording::parse(bad).unwrap_err().line, 3);
        let bad = "# dxl-bus-recording v1\n0.1 ? FF\n";
        assert!(Recording::parse(bad).unwrap_err().why.contains("direction"));
        let bad = "# dxl-bus-recording v1\n0.1 > FFF\n";
        assert!(Recording::parse(bad).unwrap_err().why.contains("hex"));
        assert_eq!(Recording::parse("0.1 > FF").unwrap_err().line, 1);
    }
}
