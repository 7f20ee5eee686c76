//! The autopilot link: heartbeat, each input stream's presence and rate, sample timing.

use super::{Expectations, ExpectedStream};
use crate::cli::doctor::findings::{Finding, Topic};
use crate::cli::doctor::observations::{
    AutopilotHeartbeat, AutopilotKind, IntervalAnswer, LinkObservation, StreamObservation,
};
use crate::cli::doctor::timing::{StreamTiming, stream_timing};

/// A stream below this fraction of its configured rate is a problem (beyond clock drift and
/// link batching; the observer itself copes with the interval actually seen).
const MIN_RATE_FRACTION: f64 = 0.8;
/// More irregular intervals than this fraction make the timing jittery.
const MAX_IRREGULAR_FRACTION: f64 = 0.1;
/// A gap longer than this fraction of the failsafe timeout risks a spurious failsafe.
const MAX_GAP_FRACTION_OF_FAILSAFE: f64 = 0.5;

pub fn check(expect: &Expectations, link: &LinkObservation) -> Vec<Finding> {
    let (url, heartbeat_wait_s, heartbeat, other_heartbeats, mavlink1_frames, window_s, streams) =
        match link {
            LinkObservation::CouldNotOpen { url, error } => {
                return vec![Finding::problem(
                    Topic::Link,
                    format!("cannot open {url}: {error}"),
                    open_fix(url, error),
                )];
            }
            LinkObservation::Listened {
                url,
                heartbeat_wait_s,
                heartbeat,
                other_heartbeats,
                mavlink1_frames,
                window_s,
                streams,
                ..
            } => (
                url,
                *heartbeat_wait_s,
                heartbeat,
                *other_heartbeats,
                *mavlink1_frames,
                *window_s,
                streams,
            ),
        };
    let Some(hb) = heartbeat else {
        return vec![no_heartbeat(
            url,
            heartbeat_wait_s,
            other_heartbeats,
            mavlink1_frames,
        )];
    };
    let mut findings = vec![Finding::ok(
        Topic::Link,
        format!(
            "heartbeat from system {} component {} ({}), {}",
            hb.system_id,
            hb.component_id,
            kind_name(hb.kind),
            if hb.armed { "armed" } else { "disarmed" }
        ),
    )];
    for want in &expect.streams {
        let seen = streams.iter().find(|s| s.message_id == want.message_id);
        findings.extend(check_stream(expect, hb, want, seen, window_s));
    }
    findings
}

fn kind_name(kind: AutopilotKind) -> &'static str {
    match kind {
        AutopilotKind::Px4 => "PX4",
        AutopilotKind::ArduPilot => "ArduPilot",
        AutopilotKind::Other => "another autopilot",
    }
}

fn open_fix(url: &str, error: &str) -> String {
    if url.starts_with("serial:") {
        "check that the device exists (ls -l /dev/serial0 /dev/ttyAMA0 /dev/ttyTHS1 /dev/ttyUSB*), \
         that this user is in the dialout group, and that no other program holds the port \
         (stop the daemon first: systemctl stop aadc)"
            .into()
    } else if error.to_ascii_lowercase().contains("in use") {
        "another program already listens on this address, most likely the daemon: \
         stop it while the doctor runs (systemctl stop aadc) or pass another --mavlink URL"
            .into()
    } else {
        "check the URL: udpin:HOST:PORT, udpout:HOST:PORT, tcpout:HOST:PORT or serial:DEVICE:BAUD"
            .into()
    }
}

fn no_heartbeat(
    url: &str,
    waited_s: f64,
    other_heartbeats: usize,
    mavlink1_frames: usize,
) -> Finding {
    let mut what = format!("no heartbeat from an autopilot on {url} within {waited_s:.1} s");
    let fix = if mavlink1_frames > 0 {
        what.push_str(&format!(", but {mavlink1_frames} MAVLink 1 frames"));
        "the autopilot speaks MAVLink 1 on this port and the daemon only MAVLink 2: on PX4 set \
         MAV_PROTO_VER = 2; on ArduPilot set SERIALn_PROTOCOL = 2 (MAVLink 2), not 1"
            .to_string()
    } else if url.starts_with("serial:") {
        "check the wiring (autopilot TX to computer RX, RX to TX, common ground), that the baud in \
         the URL equals the autopilot's (PX4 SER_TEL2_BAUD = 921600, ArduPilot SERIALn_BAUD = 921), \
         and that the port runs MAVLink for a companion: PX4 MAV_1_CONFIG = TELEM 2 with \
         MAV_1_MODE = Onboard, ArduPilot SERIALn_PROTOCOL = 2; reboot the autopilot after changing them"
            .to_string()
    } else {
        "check that the autopilot sends to this address and port (PX4 SITL's onboard link sends to \
         UDP 14540; a PX4 Ethernet link needs MAV_2_CONFIG = Ethernet, MAV_2_MODE = Onboard and \
         MAV_2_REMOTE_PRT), that no firewall drops it, and for udpout/tcpout that the autopilot is \
         reachable at that address"
            .to_string()
    };
    if other_heartbeats > 0 {
        what.push_str(&format!(
            " ({other_heartbeats} heartbeats from ground stations or other components)"
        ));
    }
    Finding::problem(Topic::Link, what, fix)
}

fn check_stream(
    expect: &Expectations,
    hb: &AutopilotHeartbeat,
    want: &ExpectedStream,
    seen: Option<&StreamObservation>,
    window_s: f64,
) -> Vec<Finding> {
    let topic = Topic::Stream(want.name);
    let answer = seen.map_or(&IntervalAnswer::NotAnswered, |s| &s.answer);
    let arrivals = seen.map_or(&[][..], |s| &s.arrivals[..]);
    if let IntervalAnswer::Refused(result) = answer {
        return vec![Finding::problem(
            topic,
            format!(
                "the autopilot refused to send {} at {} Hz ({result})",
                want.name, want.rate_hz
            ),
            refused_fix(hb.kind, want),
        )];
    }
    if arrivals.is_empty() {
        let asked = match answer {
            IntervalAnswer::Accepted => "although it accepted the request",
            _ => "and did not answer the request for it",
        };
        return vec![Finding::problem(
            topic,
            format!("{} does not arrive, {asked}", want.name),
            missing_fix(hb.kind, want),
        )];
    }
    let Some(timing) = stream_timing(arrivals, window_s) else {
        return vec![Finding::problem(
            topic,
            format!(
                "only {} {} messages in {window_s:.1} s",
                arrivals.len(),
                want.name
            ),
            rate_fix(hb.kind, want),
        )];
    };
    let mut findings = Vec::new();
    if timing.rate_hz < MIN_RATE_FRACTION * want.rate_hz {
        findings.push(Finding::problem(
            topic,
            format!(
                "{} arrives at {:.1} Hz, {} asks for {} Hz",
                want.name, timing.rate_hz, want.rate_key, want.rate_hz
            ),
            rate_fix(hb.kind, want),
        ));
    } else {
        findings.push(Finding::ok(
            topic,
            format!(
                "{} at {:.1} Hz (asked {} Hz)",
                want.name, timing.rate_hz, want.rate_hz
            ),
        ));
    }
    findings.push(check_timing(expect, want, &timing));
    findings
}

fn check_timing(expect: &Expectations, want: &ExpectedStream, t: &StreamTiming) -> Finding {
    let topic = Topic::Timing(want.name);
    let batching_fix = "something between the autopilot and this computer bunches or drops \
        messages: a USB-serial adapter's latency timer (set it to 1 ms), a busy CPU here (see top), \
        or a link near its capacity (raise the baud to 921600 or lower the rates)";
    if t.irregular_fraction > MAX_IRREGULAR_FRACTION {
        return Finding::problem(
            topic,
            format!(
                "{:.0}% of the intervals between {} samples are more than 50% off the median of {:.1} ms",
                100.0 * t.irregular_fraction,
                want.name,
                1e3 * t.median_interval_s
            ),
            batching_fix,
        );
    }
    if t.longest_gap_s > MAX_GAP_FRACTION_OF_FAILSAFE * expect.failsafe_timeout_s {
        return Finding::problem(
            topic,
            format!(
                "a gap of {:.0} ms in {}: the daemon goes to failsafe after {:.0} ms without data",
                1e3 * t.longest_gap_s,
                want.name,
                1e3 * expect.failsafe_timeout_s
            ),
            batching_fix,
        );
    }
    Finding::ok(
        topic,
        format!(
            "{} regular: median interval {:.1} ms, longest gap {:.0} ms",
            want.name,
            1e3 * t.median_interval_s,
            1e3 * t.longest_gap_s
        ),
    )
}

fn refused_fix(kind: AutopilotKind, want: &ExpectedStream) -> String {
    use mavlink::MessageData;
    use mavlink::dialects::ardupilotmega::{ACTUATOR_OUTPUT_STATUS_DATA, ESC_STATUS_DATA};
    let not_on_ardupilot =
        [ACTUATOR_OUTPUT_STATUS_DATA::ID, ESC_STATUS_DATA::ID].contains(&want.message_id);
    match kind {
        AutopilotKind::ArduPilot if not_on_ardupilot => format!(
            "ArduPilot cannot send {}: set mavlink.torque_source = \"servo_output_raw\" (with \
             vehicle.thrust_model = \"ardupilot\") or \"esc_telemetry\"",
            want.name
        ),
        _ => format!(
            "this firmware may not have the {} stream; choose another mavlink.torque_source \
             (actuator_output_status, servo_output_raw, esc_status or esc_telemetry)",
            want.name
        ),
    }
}

fn missing_fix(kind: AutopilotKind, want: &ExpectedStream) -> String {
    match kind {
        AutopilotKind::Px4 => format!(
            "check that the link's instance is in Onboard mode (MAV_1_MODE = Onboard) and that its \
             data rate leaves room (MAV_1_RATE = 0 for the baud rate's budget); on the PX4 console \
             `mavlink status streams` lists what it sends; ask for {} with MAV_CMD_SET_MESSAGE_INTERVAL",
            want.name
        ),
        AutopilotKind::ArduPilot => {
            "a ground station may have reset the stream rates: set bit 12 of \
             SERIALn_OPTIONS (ignore streamrate requests) or `set streamrate -1` in MAVProxy; \
             check that SERIALn_PROTOCOL = 2 on this port"
                .into()
        }
        AutopilotKind::Other => format!("make the autopilot send {} on this link", want.name),
    }
}

fn rate_fix(kind: AutopilotKind, want: &ExpectedStream) -> String {
    let lower = format!("or lower {} to what the link delivers", want.rate_key);
    match kind {
        AutopilotKind::Px4 => format!(
            "give the link more room: SER_TEL2_BAUD = 921600 and MAV_1_RATE = 0 (the baud rate's \
             budget), and keep other streams on this instance low; {lower}"
        ),
        AutopilotKind::ArduPilot => format!(
            "ArduPilot caps a stream at 0.8 × SCHED_LOOP_RATE and slows streams during parameter or \
             mission transfers; SERIALn_BAUD = 921; {lower}"
        ),
        AutopilotKind::Other => format!("raise the link's baud; {lower}"),
    }
}

#[cfg(test)]
mod tests {
    use super::super::fixtures;
    use super::*;
    use crate::cli::doctor::findings::Severity;

    fn link_findings(edit: impl FnOnce(&mut LinkObservation)) -> Vec<Finding> {
        let mut seen = fixtures::healthy();
        edit(&mut seen.link);
        check(&fixtures::expectations(), &seen.link)
    }

    fn streams(link: &mut LinkObservation) -> &mut Vec<StreamObservation> {
        match link {
            LinkObservation::Listened { streams, .. } => streams,
            LinkObservation::CouldNotOpen { .. } => unreachable!(),
        }
    }

    fn problems(findings: &[Finding]) -> Vec<&Finding> {
        findings
            .iter()
            .filter(|f| f.severity == Severity::Problem)
            .collect()
    }

    #[test]
    fn healthy_link_has_no_problem() {
        let f = link_findings(|_| {});
        assert!(problems(&f).is_empty(), "{f:#?}");
        assert_eq!(f.len(), 5);
    }

    #[test]
    fn no_heartbeat_on_serial_points_at_wiring_baud_and_onboard_mode() {
        let f = link_findings(|l| {
            *l = LinkObservation::Listened {
                url: "serial:/dev/ttyAMA0:921600".into(),
                heartbeat_wait_s: 2.5,
                heartbeat: None,
                other_heartbeats: 0,
                mavlink1_frames: 0,
                window_s: 0.0,
                streams: vec![],
                motor_samples: vec![],
                autopilot_params: vec![],
                landed_state: None,
            }
        });
        assert_eq!(f.len(), 1);
        assert_eq!(
            (f[0].topic, f[0].severity),
            (Topic::Link, Severity::Problem)
        );
        for word in ["baud", "Onboard", "SERIALn_PROTOCOL = 2", "wiring"] {
            assert!(f[0].fix.contains(word), "{word}: {}", f[0].fix);
        }
    }

    #[test]
    fn mavlink1_only_is_named_as_such() {
        let f = link_findings(|l| {
            if let LinkObservation::Listened {
                heartbeat,
                mavlink1_frames,
                ..
            } = l
            {
                *heartbeat = None;
                *mavlink1_frames = 40;
            }
        });
        assert!(f[0].what.contains("MAVLink 1"), "{}", f[0].what);
        assert!(f[0].fix.contains("MAV_PROTO_VER"), "{}", f[0].fix);
    }

    #[test]
    fn port_in_use_says_stop_the_daemon() {
        let f = link_findings(|l| {
            *l = LinkObservation::CouldNotOpen {
                url: "udpin:0.0.0.0:14540".into(),
                error: "Address in use (os error 98)".into(),
            }
        });
        assert_eq!(f[0].severity, Severity::Problem);
        assert!(f[0].fix.contains("systemctl stop aadc"), "{}", f[0].fix);
    }

    #[test]
    fn a_missing_stream_is_a_problem_naming_it() {
        let f = link_findings(|l| streams(l)[1].arrivals.clear());
        let p = problems(&f);
        assert_eq!(p.len(), 1, "{f:#?}");
        assert_eq!(p[0].topic, Topic::Stream("ACTUATOR_OUTPUT_STATUS"));
        assert!(p[0].fix.contains("Onboard"));
    }

    #[test]
    fn a_stream_below_its_rate_is_a_problem_and_at_85_percent_is_not() {
        let slow =
            link_findings(|l| streams(l)[0].arrivals = fixtures::regular_arrivals(70.0, 2.0));
        let p = problems(&slow);
        assert_eq!(p.len(), 1, "{slow:#?}");
        assert_eq!(p[0].topic, Topic::Stream("ATTITUDE_QUATERNION"));
        assert!(p[0].what.contains("70.0 Hz"), "{}", p[0].what);
        let fine =
            link_findings(|l| streams(l)[0].arrivals = fixtures::regular_arrivals(85.0, 2.0));
        assert!(problems(&fine).is_empty(), "{fine:#?}");
    }

    #[test]
    fn ardupilot_refusing_actuator_output_status_suggests_servo_output_raw() {
        let f = link_findings(|l| {
            if let LinkObservation::Listened {
                heartbeat: Some(hb),
                ..
            } = l
            {
                hb.kind = AutopilotKind::ArduPilot;
            }
            let s = &mut streams(l)[1];
            s.answer = IntervalAnswer::Refused("MAV_RESULT_DENIED".into());
            s.arrivals.clear();
        });
        let p = problems(&f);
        assert_eq!(p.len(), 1);
        assert!(p[0].fix.contains("servo_output_raw"), "{}", p[0].fix);
    }

    #[test]
    fn jittery_sender_timestamps_are_a_timing_problem() {
        let f = link_findings(|l| {
            let a = &mut streams(l)[0].arrivals;
            for (i, s) in a.iter_mut().enumerate() {
                let base = s.sender_time_s.unwrap();
                s.sender_time_s = Some(base + if i % 2 == 0 { 0.0 } else { 0.007 });
            }
        });
        let p = problems(&f);
        assert_eq!(p.len(), 1, "{f:#?}");
        assert_eq!(p[0].topic, Topic::Timing("ATTITUDE_QUATERNION"));
    }

    #[test]
    fn a_long_gap_risks_failsafe() {
        let f = link_findings(|l| {
            let a = &mut streams(l)[0].arrivals;
            // 300 ms of nothing in the middle of the window
            a.retain(|x| !(0.8..1.1).contains(&x.at_s));
        });
        let p = problems(&f);
        assert!(
            p.iter()
                .any(|f| f.topic == Topic::Timing("ATTITUDE_QUATERNION")
                    && f.what.contains("failsafe")),
            "{f:#?}"
        );
    }
}
