//! The core's MAVLink endpoint: which autopilot it follows (learned from its heartbeat), the
//! header it sends with, which messages are addressed to it, and the input streams it asks
//! for, re-asks for while they do not come and reports when they stop or resume.

use mavlink::MavHeader;
use mavlink::MessageData;
use mavlink::dialects::ardupilotmega::{
    EXTENDED_SYS_STATE_DATA, HEARTBEAT_DATA, MavLandedState, MavMessage, MavModeFlag,
};

use super::inputs::{self, StreamSpec};
use super::messages;
use super::settings::CoreSettings;

/// Interval between re-requests of a stream that does not come.
const STREAM_REREQUEST_S: f64 = 2.0;
/// Interval between re-requests of the landed state while it does not come: an autopilot
/// may not send it at all, and nothing depends on it then.
const LANDED_STATE_REREQUEST_S: f64 = 10.0;
/// The rate the landed state is asked for (EXTENDED_SYS_STATE), Hz.
pub const LANDED_STATE_HZ: f64 = 2.0;
/// The landed state is asked for again when none has come for this long, s.
const LANDED_STATE_STALE_S: f64 = 5.0;

/// Who sent a message.
#[derive(Debug, Clone, Copy)]
pub struct Sender {
    pub system_id: u8,
    pub component_id: u8,
}

/// The autopilot we follow, learned from its heartbeat.
#[derive(Debug, Clone, Copy)]
pub struct Autopilot {
    pub system_id: u8,
    pub component_id: u8,
    pub armed: bool,
    pub last_heartbeat_s: f64,
    /// The last landed state it reported (EXTENDED_SYS_STATE).
    pub landed: Option<MavLandedState>,
}

impl Autopilot {
    /// Whether the autopilot says its vehicle is in the air ([`landed_state_in_air`]), by the
    /// last landed state it sent: `None` when it has sent none or UNDEFINED. A landed state
    /// that stops coming holds (it is asked for again meanwhile): the stream lost on the way
    /// does not make a vehicle on the ground one in the air.
    pub fn in_air(&self) -> Option<bool> {
        landed_state_in_air(self.landed?)
    }
}

/// What a landed state says of the air: `None` for UNDEFINED; taking off and landing are not
/// in the air (the vehicle is near the ground).
pub fn landed_state_in_air(state: MavLandedState) -> Option<bool> {
    match state {
        MavLandedState::MAV_LANDED_STATE_UNDEFINED => None,
        MavLandedState::MAV_LANDED_STATE_IN_AIR => Some(true),
        _ => Some(false),
    }
}

/// One requested input stream and when it last came.
#[derive(Debug, Clone)]
struct Stream {
    spec: StreamSpec,
    last_seen_s: Option<f64>,
    last_request_s: Option<f64>,
    /// Reported as stopped (so the notice goes out once per stop).
    reported_stopped: bool,
}

/// The endpoint's state.
#[derive(Debug, Clone)]
pub struct Link {
    /// Our system id; 0 = take the autopilot's.
    system_id: u8,
    component_id: u8,
    autopilot: Option<Autopilot>,
    streams: Vec<Stream>,
    /// The landed state, asked for beside the streams but needed by none of them (none when
    /// `daemon.swing_only_in_air` is off).
    landed_stream: Option<Stream>,
}

impl Link {
    pub fn new(settings: &CoreSettings) -> Self {
        let streams = settings
            .required_streams()
            .into_iter()
            .map(|spec| Stream {
                spec,
                last_seen_s: None,
                last_request_s: None,
                reported_stopped: false,
            })
            .collect();
        Self {
            system_id: settings.system_id,
            component_id: settings.component_id,
            autopilot: None,
            streams,
            landed_stream: settings.swing_only_in_air.then_some(Stream {
                spec: StreamSpec {
                    message_id: EXTENDED_SYS_STATE_DATA::ID,
                    name: EXTENDED_SYS_STATE_DATA::NAME,
                    rate_hz: LANDED_STATE_HZ,
                    rate_key: "daemon.swing_only_in_air",
                },
                last_seen_s: None,
                last_request_s: None,
                reported_stopped: false,
            }),
        }
    }

    pub fn autopilot(&self) -> Option<&Autopilot> {
        self.autopilot.as_ref()
    }

    /// The header to send our messages with: the autopilot's system id (once known), our
    /// component id.
    pub fn mav_header(&self) -> MavHeader {
        let system_id = match (self.system_id, self.autopilot) {
            (0, Some(ap)) => ap.system_id,
            (0, None) => 1,
            (id, _) => id,
        };
        MavHeader {
            system_id: u32::from(system_id),
            component_id: self.component_id,
            sequence: 0,
        }
    }

    pub fn component_id(&self) -> u8 {
        self.component_id
    }

    /// A message with these targets is for us (0 is a broadcast).
    pub fn addressed_to_us(&self, target_system: u8, target_component: u8) -> bool {
        let ours = self.mav_header();
        (target_system == 0 || u32::from(target_system) == ours.system_id)
            && (target_component == 0 || target_component == ours.component_id)
    }

    pub fn is_from_autopilot(&self, sender: &Sender) -> bool {
        self.autopilot.is_some_and(|ap| {
            ap.system_id == sender.system_id && ap.component_id == sender.component_id
        })
    }

    /// A heartbeat; returns true when it is the first of the autopilot we now follow.
    pub fn on_heartbeat(&mut self, now_s: f64, sender: &Sender, hb: &HEARTBEAT_DATA) -> bool {
        let wanted = self.system_id;
        if !inputs::is_autopilot(hb) || (wanted != 0 && sender.system_id != wanted) {
            return false;
        }
        let found = self.autopilot.is_none();
        if !found && !self.is_from_autopilot(sender) {
            return false; // follow the first autopilot seen
        }
        self.autopilot = Some(Autopilot {
            system_id: sender.system_id,
            component_id: sender.component_id,
            armed: hb
                .base_mode
                .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED),
            last_heartbeat_s: now_s,
            landed: self.autopilot.and_then(|ap| ap.landed),
        });
        found
    }

    /// The autopilot's EXTENDED_SYS_STATE; returns what it now says of the air
    /// ([`Autopilot::in_air`]) when that differs from what it said before.
    pub fn on_extended_sys_state(
        &mut self,
        now_s: f64,
        sender: &Sender,
        state: &EXTENDED_SYS_STATE_DATA,
    ) -> Option<Option<bool>> {
        if !self.is_from_autopilot(sender) {
            return None;
        }
        if let Some(s) = &mut self.landed_stream {
            s.last_seen_s = Some(now_s);
        }
        let ap = self.autopilot.as_mut()?;
        let before = ap.in_air();
        ap.landed = Some(state.landed_state);
        let after = ap.in_air();
        (after != before).then_some(after)
    }

    /// A message of stream `message_id` came; returns the stream's name when it had been
    /// reported stopped.
    pub fn stream_seen(&mut self, message_id: u32, now_s: f64) -> Option<&'static str> {
        let stream = self
            .streams
            .iter_mut()
            .find(|s| s.spec.message_id == message_id)?;
        stream.last_seen_s = Some(now_s);
        if stream.reported_stopped {
            stream.reported_stopped = false;
            return Some(stream.spec.name);
        }
        None
    }

    /// Requests each stream once, then again while it does not come; appends the requests to
    /// `out` and the names of streams that have just stopped to `stopped`.
    pub fn request_streams(
        &mut self,
        now_s: f64,
        failsafe_timeout_s: f64,
        out: &mut Vec<MavMessage>,
        stopped: &mut Vec<&'static str>,
    ) {
        let Some(ap) = self.autopilot else { return };
        for s in &mut self.streams {
            let stale_after = (5.0 / s.spec.rate_hz).max(failsafe_timeout_s);
            let fresh = s.last_seen_s.is_some_and(|t| now_s - t <= stale_after);
            if !fresh && s.last_seen_s.is_some() && !s.reported_stopped {
                s.reported_stopped = true;
                stopped.push(s.spec.name);
            }
            s.request_if_due(now_s, fresh, STREAM_REREQUEST_S, &ap, out);
        }
        if let Some(s) = &mut self.landed_stream {
            let fresh = s
                .last_seen_s
                .is_some_and(|t| now_s - t <= LANDED_STATE_STALE_S);
            s.request_if_due(now_s, fresh, LANDED_STATE_REREQUEST_S, &ap, out);
        }
    }
}

impl Stream {
    /// Asks for the stream once (the autopilot's own rate may be lower than ours), then every
    /// `rerequest_s` while it is not `fresh`.
    fn request_if_due(
        &mut self,
        now_s: f64,
        fresh: bool,
        rerequest_s: f64,
        ap: &Autopilot,
        out: &mut Vec<MavMessage>,
    ) {
        let due = match self.last_request_s {
            None => true,
            Some(t) => !fresh && now_s - t >= rerequest_s,
        };
        if due {
            self.last_request_s = Some(now_s);
            out.push(messages::set_message_interval(
                self.spec.message_id,
                self.spec.rate_hz,
                ap.system_id,
                ap.component_id,
            ));
        }
    }
}
