//! What a recording holds, sender by sender: a ground station's log carries several systems
//! on one link (the autopilot, the ground station, a companion, a gimbal), and a user whose
//! replay comes out empty needs to see who sent what. Each `(system, component)` with its
//! heartbeat's type and autopilot, the count of each message it sent, and its first and last
//! arrival. Also the one check that a recording can drive the configured daemon at all: the
//! followed autopilot sent every stream the configuration needs (the same list the daemon
//! requests, [`crate::core::CoreSettings::required_streams`]), or the refusal says which is
//! missing, what the autopilot sent instead, and how to fix it.
//!
//! Pure: frames in, counts and text out.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use mavlink::MavlinkVersion;
use mavlink::Message as _;
use mavlink::dialects::ardupilotmega::{HEARTBEAT_DATA, MavAutopilot, MavMessage, MavType};

use super::input::Frame;
use crate::core::CoreSettings;
use crate::core::inputs::{
    self, TORQUE_SOURCES, torque_source_key, torque_source_message, torque_source_messages,
};

/// One sender in the recording.
#[derive(Debug, Clone, PartialEq)]
pub struct Source {
    pub system: u8,
    pub component: u8,
    /// Its first heartbeat's type and autopilot, if it sent one.
    pub heartbeat: Option<(MavType, MavAutopilot)>,
    /// By message id, each with its count and first and last arrival (µs since the epoch).
    by_id: BTreeMap<u32, (u64, u64, u64)>,
    pub v1_frames: u64,
    pub signed_frames: u64,
    pub first_unix_us: u64,
    pub last_unix_us: u64,
}

impl Source {
    /// Frames of these message ids.
    pub fn count_of(&self, ids: &[u32]) -> u64 {
        ids.iter()
            .filter_map(|id| self.by_id.get(id))
            .map(|e| e.0)
            .sum()
    }

    /// Frames in all.
    pub fn frames(&self) -> u64 {
        self.by_id.values().map(|e| e.0).sum()
    }

    /// `(name, count, first µs, last µs)` for every message it sent, by name.
    pub fn message_spans(&self) -> Vec<(&'static str, u64, u64, u64)> {
        let mut v: Vec<_> = self
            .by_id
            .iter()
            .map(|(id, &(n, first, last))| (name_of_id(*id), n, first, last))
            .collect();
        v.sort_by_key(|e| e.0);
        v
    }

    /// "1/1 (MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_TYPE_HEXAROTOR)" or "1/154 (no heartbeat)".
    pub fn who(&self) -> String {
        let what = match self.heartbeat {
            Some((t, MavAutopilot::MAV_AUTOPILOT_INVALID)) => format!("{t:?}"),
            Some((t, a)) => format!("{a:?}, {t:?}"),
            None => "no heartbeat".to_string(),
        };
        format!("{}/{} ({what})", self.system, self.component)
    }
}

fn name_of_id(id: u32) -> &'static str {
    MavMessage::default_message_from_id(id).map_or("?", |m| m.message_name())
}

/// The senders of `frames`, in the order they were first heard.
pub fn of(frames: &[Frame]) -> Vec<Source> {
    let mut sources: Vec<Source> = Vec::new();
    for f in frames {
        let (system, component) = (f.header.system_id as u8, f.header.component_id);
        let i = match sources
            .iter()
            .position(|s| s.system == system && s.component == component)
        {
            Some(i) => i,
            None => {
                sources.push(Source {
                    system,
                    component,
                    heartbeat: None,
                    by_id: BTreeMap::new(),
                    v1_frames: 0,
                    signed_frames: 0,
                    first_unix_us: f.unix_us,
                    last_unix_us: f.unix_us,
                });
                sources.len() - 1
            }
        };
        let s = &mut sources[i];
        if let (MavMessage::HEARTBEAT(hb), None) = (&f.message, s.heartbeat) {
            s.heartbeat = Some((hb.mavtype, hb.autopilot));
        }
        let e = s
            .by_id
            .entry(f.message.message_id())
            .or_insert((0, f.unix_us, f.unix_us));
        e.0 += 1;
        e.2 = f.unix_us;
        s.v1_frames += u64::from(f.version == MavlinkVersion::V1);
        s.signed_frames += u64::from(f.signed);
        s.first_unix_us = s.first_unix_us.min(f.unix_us);
        s.last_unix_us = s.last_unix_us.max(f.unix_us);
    }
    sources
}

/// Every sender in one line each: who, and its messages with their counts, the most frequent
/// first (at most `most` of them).
pub fn heard(sources: &[Source], most: usize) -> String {
    let mut out = String::new();
    for s in sources {
        let mut m: Vec<(&str, u64)> = s.message_spans().iter().map(|e| (e.0, e.1)).collect();
        m.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(b.0)));
        let listed: Vec<String> = m
            .iter()
            .take(most)
            .map(|(n, c)| format!("{n} ×{c}"))
            .collect();
        let more = if m.len() > most {
            format!(", and {} more kinds", m.len() - most)
        } else {
            String::new()
        };
        let _ = write!(out, "\n  {}: {}{more}", s.who(), listed.join(", "));
    }
    out
}

/// The senders other than `followed` whose heartbeat is an autopilot's (by the daemon's own
/// rule, [`inputs::is_autopilot`]): a ground station's log of several vehicles.
pub fn other_autopilots(sources: &[Source], followed: (u8, u8)) -> Vec<&Source> {
    sources
        .iter()
        .filter(|s| (s.system, s.component) != followed)
        .filter(|s| {
            s.heartbeat.is_some_and(|(mavtype, autopilot)| {
                inputs::is_autopilot(&HEARTBEAT_DATA {
                    mavtype,
                    autopilot,
                    ..Default::default()
                })
            })
        })
        .collect()
}

/// The configuration key's value that names a torque source.
/// Why the followed autopilot's streams cannot drive the configured daemon, if they cannot:
/// a needed stream it never sent. The text names the stream, what the autopilot did send, and
/// the fix.
pub fn missing_inputs(
    sources: &[Source],
    autopilot: (u8, u8),
    settings: &CoreSettings,
    file: &str,
) -> Option<String> {
    let ap = sources
        .iter()
        .find(|s| (s.system, s.component) == autopilot)?;
    let torque_ids = torque_source_messages(settings.torque_source);
    let mut missing = Vec::new();
    for spec in settings.required_streams() {
        let torque = spec.message_id == torque_source_message(settings.torque_source).0;
        let ids: &[u32] = if torque {
            torque_ids
        } else {
            std::slice::from_ref(&spec.message_id)
        };
        if ap.count_of(ids) > 0 {
            continue;
        }
        let fix = if torque {
            let sent: Vec<String> = TORQUE_SOURCES
                .iter()
                .filter(|s| ap.count_of(torque_source_messages(**s)) > 0)
                .map(|s| {
                    format!(
                        "{} (mavlink.torque_source = \"{}\")",
                        torque_source_message(*s).1,
                        torque_source_key(*s)
                    )
                })
                .collect();
            if sent.is_empty() {
                "it sent no motor outputs at all (ACTUATOR_OUTPUT_STATUS, SERVO_OUTPUT_RAW, ESC_STATUS, \
                 ESC_TELEMETRY_*): record the link the daemon asks its streams on (`aadc run --tlog`)"
                    .to_string()
            } else {
                format!(
                    "it sent {}: replay with a configuration that says so (`--config`)",
                    sent.join(", ")
                )
            }
        } else {
            format!(
                "the daemon asks for it at {} Hz ({}); record the link it asks on (`aadc run --tlog`)",
                spec.rate_hz, spec.rate_key
            )
        };
        missing.push(format!(
            "no {} from autopilot {}: {fix}",
            spec.name,
            ap.who()
        ));
    }
    if missing.is_empty() {
        return None;
    }
    Some(format!(
        "{file}: cannot drive the daemon: {}. Heard:{}",
        missing.join("; "),
        heard(sources, 8)
    ))
}

#[cfg(test)]
mod tests;
