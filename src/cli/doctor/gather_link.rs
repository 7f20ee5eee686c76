//! The thin I/O side of the link check: open the autopilot link, wait for its heartbeat,
//! request the daemon's streams, listen for a window, and hand everything to the recorder.

use std::time::Duration;

use mavlink::dialects::ardupilotmega::{
    COMMAND_LONG_DATA, EXTENDED_SYS_STATE_DATA, MavCmd, MavMessage, PARAM_REQUEST_READ_DATA,
};
use mavlink::{AsyncMavConnection, MavHeader, Message, MessageData};
use tokio::time::{Instant, timeout_at};

use super::checks::{self, Expectations, ExpectedStream};
use super::link_recorder::LinkRecorder;
use super::observations::{AutopilotHeartbeat, LinkObservation};

/// How long to wait for the autopilot's 1 Hz heartbeat.
pub const HEARTBEAT_WAIT_S: f64 = 2.5;
/// Time for the autopilot to act on the interval requests before measuring.
const SETTLE_S: f64 = 0.4;
/// The measurement window.
pub const WINDOW_S: f64 = 2.0;
/// Interval requests still unanswered after this are sent once more (a lost frame).
const RESEND_AFTER_S: f64 = 0.2;

type Connection = mavlink::AsyncConnection<MavMessage>;

pub async fn gather(url: &str, component_id: u8, expect: &Expectations) -> LinkObservation {
    let ids: Vec<u32> = expect.streams.iter().map(|s| s.message_id).collect();
    let mut recorder = LinkRecorder::new(url, component_id, &ids, expect.motor_map.clone());
    let mut conn: Connection = match mavlink::connect_async::<MavMessage>(url).await {
        Ok(c) => c,
        Err(e) => {
            return LinkObservation::CouldNotOpen {
                url: url.into(),
                error: e.to_string(),
            };
        }
    };
    // Hear MAVLink 1 too, only to say so: the daemon itself ignores it.
    conn.set_allow_recv_any_version(true);
    conn.set_protocol_version(mavlink::MavlinkVersion::V2);
    let start = Instant::now();
    let since = |t: Instant| t.duration_since(start).as_secs_f64();
    let mut own = MavHeader {
        system_id: 255,
        component_id,
        sequence: 0,
    };
    send_heartbeat(&conn, &own).await;

    let hb_deadline = start + Duration::from_secs_f64(HEARTBEAT_WAIT_S);
    let autopilot = loop {
        if let Some(a) = recorder.autopilot() {
            break a;
        }
        if !receive_until(&conn, &mut recorder, hb_deadline, since).await {
            return recorder.finish(HEARTBEAT_WAIT_S, 0.0);
        }
    };
    own.system_id = u32::from(autopilot.system_id);
    send_heartbeat(&conn, &own).await;
    request_streams(&conn, &own, &autopilot, expect.streams.iter()).await;
    if expect.landed_state {
        // After the streams: the autopilot's acks answer the requests in order.
        let (id, hz) = (EXTENDED_SYS_STATE_DATA::ID, crate::core::LANDED_STATE_HZ);
        request_interval(
            &conn,
            &own,
            autopilot.system_id,
            autopilot.component_id,
            id,
            hz,
        )
        .await;
    }
    let params = checks::params_to_read(autopilot.kind);
    request_params(&conn, &own, &autopilot, &params).await;
    let resend_at = Instant::now() + Duration::from_secs_f64(RESEND_AFTER_S);
    let window_at = Instant::now() + Duration::from_secs_f64(SETTLE_S);
    while receive_until(&conn, &mut recorder, resend_at, since).await {}
    let unanswered = recorder.unanswered();
    let again = expect
        .streams
        .iter()
        .filter(|s| unanswered.contains(&s.message_id));
    request_streams(&conn, &own, &autopilot, again).await;
    let missing: Vec<String> = params
        .iter()
        .filter(|name| !recorder.has_param(name))
        .cloned()
        .collect();
    request_params(&conn, &own, &autopilot, &missing).await;
    while receive_until(&conn, &mut recorder, window_at, since).await {}
    recorder.open_window(since(Instant::now()));
    let window_end = Instant::now() + Duration::from_secs_f64(WINDOW_S);
    let mut next_heartbeat = Instant::now() + Duration::from_secs(1);
    loop {
        let until = next_heartbeat.min(window_end);
        while receive_until(&conn, &mut recorder, until, since).await {}
        if until == window_end {
            break;
        }
        send_heartbeat(&conn, &own).await;
        next_heartbeat += Duration::from_secs(1);
    }
    recorder.finish(HEARTBEAT_WAIT_S, WINDOW_S)
}

/// Receives one frame into the recorder; `false` once `deadline` has passed or the link died.
async fn receive_until(
    conn: &Connection,
    recorder: &mut LinkRecorder,
    deadline: Instant,
    since: impl Fn(Instant) -> f64,
) -> bool {
    match timeout_at(deadline, conn.recv_raw()).await {
        Err(_) => false,
        Ok(Err(mavlink::error::MessageReadError::Io(e))) => {
            // A serial link that keeps failing would spin: wait out the deadline instead.
            tracing::debug!("doctor: MAVLink link: {e}");
            tokio::time::sleep_until(deadline).await;
            false
        }
        Ok(Err(_)) => true,
        Ok(Ok(raw)) => {
            let now_s = since(Instant::now());
            // Unknown or malformed messages are skipped, as the daemon skips them.
            if let Ok(msg) = MavMessage::parse(raw.version(), raw.message_id(), raw.payload()) {
                let system_id = u8::try_from(raw.system_id()).unwrap_or(u8::MAX);
                recorder.record(raw.version(), system_id, raw.component_id(), &msg, now_s);
            }
            true
        }
    }
}

async fn send_heartbeat(conn: &Connection, own: &MavHeader) {
    // The daemon's own heartbeat while idle: the autopilot sees the companion it will fly with.
    let hb = crate::core::messages::heartbeat(crate::core::SupervisorState::Idle);
    // Before the first datagram on udpin this sends nothing; that is fine.
    let _ = conn.send(own, &hb).await;
}

async fn request_streams(
    conn: &Connection,
    own: &MavHeader,
    autopilot: &AutopilotHeartbeat,
    streams: impl Iterator<Item = &ExpectedStream>,
) {
    for s in streams {
        request_interval(
            conn,
            own,
            autopilot.system_id,
            autopilot.component_id,
            s.message_id,
            s.rate_hz,
        )
        .await;
    }
}

/// PARAM_REQUEST_READ by name for each parameter (an autopilot without one does not answer).
async fn request_params(
    conn: &Connection,
    own: &MavHeader,
    autopilot: &AutopilotHeartbeat,
    names: &[String],
) {
    for name in names {
        let read = MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
            param_index: -1,
            target_system: autopilot.system_id,
            target_component: autopilot.component_id,
            param_id: name.as_str().into(),
        });
        if let Err(e) = conn.send(own, &read).await {
            tracing::debug!("doctor: cannot send PARAM_REQUEST_READ: {e}");
        }
    }
}

async fn request_interval(
    conn: &Connection,
    own: &MavHeader,
    target_system: u8,
    target_component: u8,
    message_id: u32,
    rate_hz: f64,
) {
    let cmd = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: message_id as f32,
        param2: (1e6 / rate_hz) as f32,
        command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        target_system,
        target_component,
        ..Default::default()
    });
    if let Err(e) = conn.send(own, &cmd).await {
        tracing::debug!("doctor: cannot send SET_MESSAGE_INTERVAL: {e}");
    }
}
