use super::*;

fn addr(s: &str) -> SocketAddr {
    s.parse().unwrap()
}

const AP: &str = "127.0.0.1:5000";
const GCS: &str = "127.0.0.1:6000";
const OTHER: &str = "127.0.0.1:7000";

fn router() -> Router {
    Router::new(AllowList::default(), None, 3.0)
}

fn dests(r: &Router, now_s: f64, ap: Option<(u8, u8)>) -> Vec<SocketAddr> {
    let mut out = vec![addr("9.9.9.9:9")]; // cleared first
    r.destinations(now_s, ap, &mut out);
    out
}

#[test]
fn output_goes_to_the_autopilot_and_heartbeat_peers_not_to_whoever_sent_last() {
    let mut r = router();
    assert!(dests(&r, 0.0, None).is_empty());
    assert_eq!(
        r.on_frame(0.0, addr(AP), 42, 1, FrameKind::Heartbeat),
        Verdict::Accept
    );
    assert_eq!(
        r.on_frame(0.1, addr(GCS), 255, 190, FrameKind::Heartbeat),
        Verdict::Accept
    );
    // A flood of other frames from a third address.
    for i in 0..10_000 {
        let t = 0.2 + i as f64 * 1e-4;
        assert_eq!(
            r.on_frame(t, addr(OTHER), 7, 1, FrameKind::Other),
            Verdict::Accept
        );
    }
    assert_eq!(
        dests(&r, 1.5, Some((42, 1))),
        vec![addr(AP), addr(GCS)],
        "the third address never showed a heartbeat or asked anything"
    );
}

#[test]
fn a_request_is_answered_where_it_came_from_and_peers_expire() {
    let mut r = router();
    r.on_frame(0.0, addr(AP), 42, 1, FrameKind::Heartbeat);
    r.on_frame(1.0, addr(OTHER), 250, 1, FrameKind::Request);
    assert_eq!(dests(&r, 1.0, Some((42, 1))), vec![addr(AP), addr(OTHER)]);
    // Three seconds later the requester is no longer a peer; the autopilot's address stays
    // even when it is silent (stream requests must reach it when it returns).
    assert_eq!(dests(&r, 10.0, Some((42, 1))), vec![addr(AP)]);
}

#[test]
fn the_autopilots_ids_from_another_address_are_spoofs_until_it_falls_silent() {
    let mut r = router();
    r.on_frame(0.0, addr(AP), 42, 1, FrameKind::Heartbeat);
    assert_eq!(
        r.on_frame(1.0, addr(OTHER), 42, 1, FrameKind::Heartbeat),
        Verdict::Spoofed { bound_to: addr(AP) }
    );
    assert_eq!(
        dests(&r, 1.0, Some((42, 1))),
        vec![addr(AP)],
        "a spoof is no peer"
    );
    // The autopilot keeps its binding as long as it speaks.
    r.on_frame(2.9, addr(AP), 42, 1, FrameKind::Other);
    assert!(matches!(
        r.on_frame(5.0, addr(OTHER), 42, 1, FrameKind::Other),
        Verdict::Spoofed { .. }
    ));
    // Silent for the timeout (it came back on a new port, say): the binding moves.
    assert_eq!(
        r.on_frame(6.0, addr(OTHER), 42, 1, FrameKind::Heartbeat),
        Verdict::Accept
    );
    assert_eq!(r.address_of(42, 1), Some(addr(OTHER)));
    assert_eq!(dests(&r, 6.0, Some((42, 1))), vec![addr(OTHER)]);
    assert_eq!(r.spoofed_frames(), 2);
}

#[test]
fn made_up_ids_and_addresses_cannot_push_the_autopilot_out() {
    let mut r = router();
    r.on_frame(0.0, addr(AP), 42, 1, FrameKind::Heartbeat);
    for i in 0..5_000u32 {
        let from = SocketAddr::new(addr(OTHER).ip(), 10_000 + (i % 60_000) as u16);
        r.on_frame(
            0.5,
            from,
            (i % 250) as u8,
            (i / 250) as u8,
            FrameKind::Heartbeat,
        );
    }
    assert_eq!(r.address_of(42, 1), Some(addr(AP)));
    let d = dests(&r, 0.6, Some((42, 1)));
    assert_eq!(d[0], addr(AP));
    assert!(d.len() <= 1 + MAX_PEERS, "{}", d.len());
    assert!(r.routes.len() <= MAX_ROUTES);
}

#[test]
fn udpout_destination_is_always_sent_to() {
    let r = Router::new(AllowList::default(), Some(addr(AP)), 3.0);
    assert_eq!(dests(&r, 0.0, None), vec![addr(AP)]);
}

#[test]
fn allow_list_forms_and_refusals() {
    let list = AllowList::parse(&["127.0.0.1:14550", "10.1.0.0/16", "::1", "192.168.2.7"]).unwrap();
    assert!(list.permits(addr("127.0.0.1:14550")));
    assert!(!list.permits(addr("127.0.0.1:14551")));
    assert!(list.permits(addr("10.1.200.3:1")));
    assert!(!list.permits(addr("10.2.0.1:1")));
    assert!(list.permits(addr("[::1]:9")));
    assert!(list.permits(addr("192.168.2.7:40000")));
    assert!(!list.permits(addr("192.168.2.8:40000")));
    assert!(
        AllowList::parse(&["0.0.0.0/0"])
            .unwrap()
            .permits(addr("8.8.8.8:53"))
    );
    assert!(
        AllowList::parse::<&str>(&[])
            .unwrap()
            .permits(addr("8.8.8.8:53"))
    );

    let mut r = Router::new(AllowList::parse(&["127.0.0.1/32"]).unwrap(), None, 3.0);
    assert_eq!(
        r.on_frame(0.0, addr("127.0.0.2:5"), 255, 190, FrameKind::Heartbeat),
        Verdict::NotAllowed
    );
    assert!(dests(&r, 0.0, None).is_empty());

    for bad in ["localhost", "10.0.0.0/33", "::1/129", "1.2.3.4:99999", ""] {
        let e = AllowList::parse(&[bad]).unwrap_err();
        assert!(e.contains(&format!("{:?}", bad.trim())), "{e}");
    }
}

#[test]
fn frame_kinds_by_message_id() {
    assert_eq!(FrameKind::of_message_id(0), FrameKind::Heartbeat);
    for id in [20, 21, 23, 75, 76] {
        assert_eq!(FrameKind::of_message_id(id), FrameKind::Request);
    }
    assert_eq!(FrameKind::of_message_id(31), FrameKind::Other);
}
