//! Timed fault scripts for the mock bus: a TOML file of faults, each from a time (seconds on
//! the bus clock) for some servos, optionally until a later time. `dxl-mockbus --faults FILE`
//! plays one, so a client (the daemon, a user's own program) can be tested against a bus
//! that misbehaves on cue.
//!
//! ```toml
//! [[fault]]
//! at_s = 2.0
//! ids = [12]            # optional: every servo on the bus when left out
//! kind = "overload"     # sets Hardware Error Status; stays until a Reboot
//!
//! [[fault]]
//! at_s = 3.0
//! until_s = 4.0         # optional: for good when left out
//! kind = "corrupt"      # every reply has one bit flipped
//! ```
//!
//! Kinds that last (`until_s` allowed): `silent` (unplugged: hears nothing, says nothing),
//! `drop` (obeys, but its replies are lost), `corrupt`, `delay` (with `delay_ms`),
//! `no_fast_read` (firmware without Fast Sync/Bulk Read), `model` (answers as model `model`),
//! `strict_reads` (refuses with the Access error any read that touches an address no register
//! covers, such as 66-67 between LED and Status Return Level: ROBOTIS's e-manual lists
//! "reading an address that has not been defined" under that error; by default such gaps
//! read as 0).
//! Events at one instant: `overload`, `overheating`, `electrical_shock`, `encoder`,
//! `input_voltage` (Hardware Error Status bits, cleared only by a Reboot instruction, as on
//! the real servo) and `reboot` (power cycle: RAM defaults, error cleared, torque off).
//!
//! The script is pure: [`FaultScript::apply_due`] takes the bus and the time, so tests can
//! play one on a virtual clock.

use serde::Deserialize;

use super::MockBus;
use crate::xm430::{self, hardware_error};

/// Why a fault script was refused: which `[[fault]]` (counted from 1) and what is wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScriptError {
    #[error("{0}")]
    Toml(String),
    #[error("fault {index}: {problem}")]
    Fault { index: usize, problem: String },
}

/// One `[[fault]]` table as written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Entry {
    at_s: f64,
    until_s: Option<f64>,
    ids: Option<Vec<u8>>,
    kind: Kind,
    delay_ms: Option<f64>,
    model: Option<u16>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    #[serde(default)]
    fault: Vec<Entry>,
}

/// What a fault does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Kind {
    Silent,
    Drop,
    Corrupt,
    Delay,
    NoFastRead,
    StrictReads,
    Model,
    Overload,
    Overheating,
    ElectricalShock,
    Encoder,
    InputVoltage,
    Reboot,
}

impl Kind {
    /// The Hardware Error Status bit of a hardware-error kind.
    fn hardware_error_bit(self) -> Option<u8> {
        Some(match self {
            Kind::Overload => hardware_error::OVERLOAD,
            Kind::Overheating => hardware_error::OVERHEATING,
            Kind::ElectricalShock => hardware_error::ELECTRICAL_SHOCK,
            Kind::Encoder => hardware_error::ENCODER,
            Kind::InputVoltage => hardware_error::INPUT_VOLTAGE,
            _ => return None,
        })
    }

    /// The name a script gives it.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Silent => "silent",
            Kind::Drop => "drop",
            Kind::Corrupt => "corrupt",
            Kind::Delay => "delay",
            Kind::NoFastRead => "no_fast_read",
            Kind::StrictReads => "strict_reads",
            Kind::Model => "model",
            Kind::Overload => "overload",
            Kind::Overheating => "overheating",
            Kind::ElectricalShock => "electrical_shock",
            Kind::Encoder => "encoder",
            Kind::InputVoltage => "input_voltage",
            Kind::Reboot => "reboot",
        }
    }

    /// Happens at one instant (no `until_s`).
    fn is_event(self) -> bool {
        self == Kind::Reboot || self.hardware_error_bit().is_some()
    }
}

/// One change to the bus at a time.
#[derive(Debug, Clone, PartialEq)]
pub struct Change {
    pub t_s: f64,
    /// The servos it applies to; empty: every servo on the bus.
    pub ids: Vec<u8>,
    pub kind: Kind,
    /// A lasting fault starts (true) or ends (false); events are always `true`.
    pub on: bool,
    delay_s: f64,
    model: u16,
}

impl Change {
    fn apply(&self, bus: &mut MockBus) {
        let ids = if self.ids.is_empty() {
            bus.ids()
        } else {
            self.ids.clone()
        };
        let now_s = bus.now_s;
        for id in ids {
            let Some(s) = bus.servo_mut(id) else { continue };
            let f = &mut s.faults;
            let count = if self.on { u32::MAX } else { 0 };
            match self.kind {
                Kind::Silent => f.disconnected = self.on,
                Kind::Drop => f.drop_replies = count,
                Kind::Corrupt => f.corrupt_replies = count,
                Kind::Delay => f.extra_delay_s = if self.on { self.delay_s } else { 0.0 },
                Kind::NoFastRead => f.no_fast_read = self.on,
                Kind::StrictReads => f.strict_reads = self.on,
                Kind::Model => s.set_model_number(if self.on {
                    self.model
                } else {
                    xm430::MODEL_NUMBER
                }),
                Kind::Reboot => s.reboot(now_s),
                k => {
                    if let Some(bit) = k.hardware_error_bit() {
                        s.inject_hardware_error(bit);
                    }
                }
            }
        }
    }
}

impl std::fmt::Display for Change {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let who = if self.ids.is_empty() {
            "every servo".to_string()
        } else {
            let ids: Vec<String> = self.ids.iter().map(u8::to_string).collect();
            format!("servo {}", ids.join(","))
        };
        let kind = self.kind.name();
        match (self.kind.is_event(), self.on) {
            (true, _) => write!(f, "{who}: {kind}"),
            (false, true) => write!(f, "{who}: {kind} starts"),
            (false, false) => write!(f, "{who}: {kind} ends"),
        }
    }
}

/// A parsed fault script and how far it has been played.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FaultScript {
    changes: Vec<Change>,
    next: usize,
}

impl FaultScript {
    /// Parses and checks a script (see the module documentation for the format).
    pub fn parse(text: &str) -> Result<FaultScript, ScriptError> {
        let file: File =
            toml::from_str(text).map_err(|e| ScriptError::Toml(e.to_string().trim().into()))?;
        let mut changes = Vec::new();
        for (i, e) in file.fault.into_iter().enumerate() {
            let bad = |problem: String| ScriptError::Fault {
                index: i + 1,
                problem,
            };
            if !(e.at_s.is_finite() && e.at_s >= 0.0) {
                return Err(bad(format!("at_s = {}: expected a time >= 0 s", e.at_s)));
            }
            if let Some(&id) = e.ids.iter().flatten().find(|&&id| id > 252) {
                return Err(bad(format!("ids: {id} is not a servo ID (0-252)")));
            }
            if e.ids.as_ref().is_some_and(Vec::is_empty) {
                return Err(bad(
                    "ids = []: name at least one servo, or leave ids out for all".into(),
                ));
            }
            if let Some(until_s) = e.until_s {
                if e.kind.is_event() {
                    return Err(bad(format!(
                        "until_s: {} happens at one instant (a hardware error stays until a reboot)",
                        e.kind.name()
                    )));
                }
                if !(until_s.is_finite() && until_s > e.at_s) {
                    return Err(bad(format!(
                        "until_s = {until_s}: expected a time after at_s = {}",
                        e.at_s
                    )));
                }
            }
            let delay_s = match (e.kind, e.delay_ms) {
                (Kind::Delay, Some(ms)) if ms.is_finite() && ms > 0.0 && ms <= 1000.0 => ms * 1e-3,
                (Kind::Delay, Some(ms)) => {
                    return Err(bad(format!(
                        "delay_ms = {ms}: expected 0 < delay_ms <= 1000"
                    )));
                }
                (Kind::Delay, None) => return Err(bad("kind = \"delay\" needs delay_ms".into())),
                (_, Some(_)) => return Err(bad("delay_ms is only for kind = \"delay\"".into())),
                (_, None) => 0.0,
            };
            let model = match (e.kind, e.model) {
                (Kind::Model, Some(m)) => m,
                (Kind::Model, None) => {
                    return Err(bad("kind = \"model\" needs model (a model number)".into()));
                }
                (_, Some(_)) => return Err(bad("model is only for kind = \"model\"".into())),
                (_, None) => 0,
            };
            let change = Change {
                t_s: e.at_s,
                ids: e.ids.unwrap_or_default(),
                kind: e.kind,
                on: true,
                delay_s,
                model,
            };
            if let Some(until_s) = e.until_s {
                changes.push(Change {
                    t_s: until_s,
                    on: false,
                    ..change.clone()
                });
            }
            changes.push(change);
        }
        sort(&mut changes);
        Ok(FaultScript { changes, next: 0 })
    }

    /// One fault as a TOML inline table, the form `dxl-mockbus --faults-stdin` reads a line
    /// at a time: `{ at_s = 0, until_s = 1, ids = [13], kind = "silent" }`.
    pub fn parse_line(line: &str) -> Result<FaultScript, ScriptError> {
        FaultScript::parse(&format!("fault = [{line}]"))
    }

    /// Adds `other`'s changes, `offset_s` later, to those still to come (`offset_s`: now,
    /// for faults whose times count from when they were given).
    pub fn extend(&mut self, other: FaultScript, offset_s: f64) {
        let mut rest = self.changes.split_off(self.next);
        rest.extend(other.changes.into_iter().map(|c| Change {
            t_s: c.t_s + offset_s,
            ..c
        }));
        sort(&mut rest);
        self.changes.extend(rest);
    }

    /// Every change in the order it happens.
    pub fn changes(&self) -> &[Change] {
        &self.changes
    }

    /// The first servo ID the script names that is not among `ids`.
    pub fn unknown_id(&self, ids: &[u8]) -> Option<u8> {
        self.changes
            .iter()
            .flat_map(|c| c.ids.iter())
            .copied()
            .find(|id| !ids.contains(id))
    }

    /// Applies every change due by `now_s` that has not been applied, after moving the bus
    /// on to `now_s`; returns them, and the time of the next one (`None`: the script is done).
    pub fn apply_due(&mut self, bus: &mut MockBus, now_s: f64) -> (Vec<Change>, Option<f64>) {
        bus.advance(now_s.max(bus.now_s));
        let mut applied = Vec::new();
        while let Some(c) = self.changes.get(self.next).filter(|c| c.t_s <= now_s) {
            c.apply(bus);
            applied.push(c.clone());
            self.next += 1;
        }
        (applied, self.changes.get(self.next).map(|c| c.t_s))
    }
}

/// In time order; at one instant, in the order given (the sort is stable) with ends first, so
/// a fault that ends when another of its kind starts leaves the new one on.
fn sort(changes: &mut [Change]) {
    changes.sort_by(|a, b| a.t_s.total_cmp(&b.t_s).then(a.on.cmp(&b.on)));
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::{Decoder, Instruction, Status};

    const SCRIPT: &str = r#"
        [[fault]]
        at_s = 2.0
        ids = [12]
        kind = "overload"

        [[fault]]
        at_s = 3.0
        until_s = 4.0
        kind = "corrupt"

        [[fault]]
        at_s = 5.0
        until_s = 6.0
        ids = [13]
        kind = "silent"

        [[fault]]
        at_s = 0.0
        ids = [14]
        kind = "model"
        model = 1060
    "#;

    /// A Read of Present Position from `id` at `t_s`: the decoded status, or why none.
    fn read(bus: &mut MockBus, id: u8, t_s: f64) -> Result<Status, String> {
        let reg = &xm430::PRESENT_POSITION;
        let mut bytes = Vec::new();
        Instruction::Read {
            id,
            address: reg.address,
            length: u16::from(reg.size),
        }
        .encode_into(&mut bytes)
        .unwrap();
        let replies = bus.receive(&bytes, t_s);
        let (_, reply) = replies.first().ok_or("no reply")?;
        let mut decoder = Decoder::new();
        decoder.push(reply);
        let packet = decoder
            .next_packet()
            .ok_or("incomplete")?
            .map_err(|e| e.to_string())?;
        Status::from_packet(packet).map_err(|e| e.to_string())
    }

    #[test]
    fn a_script_plays_its_faults_at_their_times_and_ends_them() {
        let mut script = FaultScript::parse(SCRIPT).unwrap();
        assert_eq!(script.changes().len(), 6);
        let mut bus = MockBus::new(&[11, 12, 13, 14], 1_000_000);
        let (applied, next) = script.apply_due(&mut bus, 0.0);
        assert_eq!(applied.len(), 1);
        assert_eq!(next, Some(2.0));
        assert_eq!(bus.servo(14).unwrap().get(&xm430::MODEL), 1060);
        assert!(read(&mut bus, 12, 1.0).is_ok_and(|s| !s.error.alert()));

        script.apply_due(&mut bus, 2.5);
        assert!(bus.servo(12).unwrap().alert());
        assert!(read(&mut bus, 12, 2.6).is_ok_and(|s| s.error.alert()));
        assert!(!bus.servo(11).unwrap().alert());

        script.apply_due(&mut bus, 3.0);
        for id in [11, 13] {
            assert!(read(&mut bus, id, 3.1).is_err(), "servo {id} corrupt");
        }
        script.apply_due(&mut bus, 4.0);
        assert!(read(&mut bus, 11, 4.1).is_ok());

        script.apply_due(&mut bus, 5.5);
        assert_eq!(read(&mut bus, 13, 5.6), Err("no reply".into()));
        assert!(read(&mut bus, 11, 5.7).is_ok());
        let (_, next) = script.apply_due(&mut bus, 6.0);
        assert_eq!(next, None);
        assert!(read(&mut bus, 13, 6.1).is_ok());
        // A hardware error stays until the servo reboots.
        assert!(bus.servo(12).unwrap().alert());
    }

    #[test]
    fn faults_given_later_count_from_when_they_were_given() {
        let mut script = FaultScript::parse(SCRIPT).unwrap();
        let mut bus = MockBus::new(&[11, 12, 13, 14], 1_000_000);
        script.apply_due(&mut bus, 2.5);
        let line = "{ at_s = 0.5, until_s = 1.0, ids = [11], kind = \"drop\" }";
        script.extend(FaultScript::parse_line(line).unwrap(), 2.5);
        let (applied, next) = script.apply_due(&mut bus, 2.9);
        assert!(applied.is_empty());
        assert_eq!(next, Some(3.0));
        let (applied, _) = script.apply_due(&mut bus, 3.0);
        assert_eq!(applied.len(), 2, "{applied:?}");
        assert_eq!(applied[1].kind, Kind::Drop);
        assert_eq!(read(&mut bus, 11, 3.1), Err("no reply".into()));
        script.apply_due(&mut bus, 3.5);
        let corrupt = read(&mut bus, 11, 3.6);
        assert!(
            corrupt.is_err() && corrupt != Err("no reply".into()),
            "{corrupt:?}"
        );
        script.apply_due(&mut bus, 4.0);
        assert!(read(&mut bus, 11, 4.1).is_ok());
    }

    #[test]
    fn mistakes_name_the_fault_and_what_is_wrong() {
        let cases = [
            (
                "[[fault]]\nat_s = 1.0\nkind = \"overload\"\nuntil_s = 2.0\n",
                "fault 1: until_s",
            ),
            (
                "[[fault]]\nat_s = 1.0\nkind = \"silent\"\nuntil_s = 0.5\n",
                "after at_s",
            ),
            ("[[fault]]\nat_s = -1.0\nkind = \"silent\"\n", "at_s = -1"),
            (
                "[[fault]]\nat_s = 1.0\nkind = \"delay\"\n",
                "needs delay_ms",
            ),
            ("[[fault]]\nat_s = 1.0\nkind = \"model\"\n", "needs model"),
            (
                "[[fault]]\nat_s = 1.0\nkind = \"silent\"\nids = [253]\n",
                "253 is not a servo ID",
            ),
            ("[[fault]]\nat_s = 1.0\nkind = \"melt\"\n", "melt"),
            ("[[fault]]\nat_s = 1.0\nkind = \"silent\"\nid = 3\n", "id"),
        ];
        for (text, want) in cases {
            let e = FaultScript::parse(text).unwrap_err().to_string();
            assert!(e.contains(want), "{text}: {e}");
        }
        let script = FaultScript::parse(SCRIPT).unwrap();
        assert_eq!(script.unknown_id(&[11, 12, 13, 14]), None);
        assert_eq!(script.unknown_id(&[11, 12, 13]), Some(14));
    }

    #[test]
    fn a_servo_without_fast_read_cuts_the_fast_reply_and_still_answers_sync_read() {
        let text = "[[fault]]\nat_s = 0.0\nids = [12]\nkind = \"no_fast_read\"\n";
        let mut script = FaultScript::parse(text).unwrap();
        let mut bus = MockBus::new(&[11, 12], 1_000_000);
        script.apply_due(&mut bus, 0.0);
        let reg = &xm430::PRESENT_POSITION;
        let (address, length) = (reg.address, u16::from(reg.size));
        let reply_len = |bus: &mut MockBus, instruction: Instruction, t_s: f64| {
            let mut bytes = Vec::new();
            instruction.encode_into(&mut bytes).unwrap();
            bus.receive(&bytes, t_s)
                .iter()
                .map(|(_, r)| r.len())
                .collect::<Vec<_>>()
        };
        let ids = vec![11, 12];
        let fast = Instruction::FastSyncRead {
            address,
            length,
            ids: ids.clone(),
        };
        let plain = Instruction::SyncRead {
            address,
            length,
            ids,
        };
        // Servo 11's block only: shorter than the full two-block reply.
        assert_eq!(reply_len(&mut bus, fast, 0.1), vec![8 + 8]);
        assert_eq!(reply_len(&mut bus, plain, 0.2), vec![15, 15]);
    }

    #[test]
    fn a_strict_servo_refuses_a_read_across_the_gap_while_the_fault_lasts() {
        let text = "[[fault]]\nat_s = 1.0\nuntil_s = 2.0\nids = [12]\nkind = \"strict_reads\"\n";
        let mut script = FaultScript::parse(text).unwrap();
        let mut bus = MockBus::new(&[11, 12], 1_000_000);
        let read_block = |bus: &mut MockBus, id, t_s| {
            let mut bytes = Vec::new();
            Instruction::Read {
                id,
                address: xm430::SHUTDOWN.address,
                length: 8,
            }
            .encode_into(&mut bytes)
            .unwrap();
            let replies = bus.receive(&bytes, t_s);
            let mut decoder = Decoder::new();
            decoder.push(&replies[0].1);
            let status = Status::from_packet(decoder.next_packet().unwrap().unwrap()).unwrap();
            status.error.code()
        };
        assert_eq!(read_block(&mut bus, 12, 0.5), None);
        script.apply_due(&mut bus, 1.0);
        assert_eq!(
            read_block(&mut bus, 12, 1.1),
            Some(crate::protocol::ErrorCode::Access)
        );
        assert_eq!(read_block(&mut bus, 11, 1.2), None, "only servo 12");
        script.apply_due(&mut bus, 2.0);
        assert_eq!(read_block(&mut bus, 12, 2.1), None);
        assert_eq!(
            script.changes()[0].to_string(),
            "servo 12: strict_reads starts"
        );
    }
}
