"""`aadc run`'s MAVLink routing on `udpin:` against a second, flooding peer on the same port.

The daemon must keep its periodic output (heartbeat, AADC_STATE telemetry) going to the
autopilot's address however fast another address sends, with signing off and on; a peer that
shows a heartbeat gets copies, a request is answered where it came from and only there, frames claiming the
autopilot's ids from another address are dropped, and `mavlink.allow_from` shuts everything
else out. `udpout:` and `tcpout:` links, with one peer, reach it.
"""

import hashlib
import socket
import threading
import time

import pytest
from daemon_peers import AP_SYSID, DAEMON_COMP, Autopilot, free_udp_port, mavutil, signing_lines, start_daemon
from testbed import free_tcp_port

KEY = hashlib.sha256(b"aadc routing test").digest()
FLOOD_HZ = 2000
FLOOD_S = 3.0
TELEMETRY_HZ = 20  # the default mavlink.telemetry_hz: one AADC_STATE per telemetry tick


class Flooder:
    """A second peer on its own socket: a GCS heartbeat, parameter reads and frames spoofing
    the autopilot's ids, sent at FLOOD_HZ for FLOOD_S (bounded) from `bind_ip`."""

    def __init__(self, port, bind_ip="127.0.0.1"):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((bind_ip, 0))
        self.sock.settimeout(0.01)
        self.dest = ("127.0.0.1", port)
        gcs = mavutil.mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        spoof = mavutil.mavlink.MAVLink(None, srcSystem=AP_SYSID, srcComponent=1)
        self.frames = [
            gcs.heartbeat_encode(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(gcs),
            gcs.param_request_read_encode(AP_SYSID, DAEMON_COMP, b"AADC_ENABLE", -1).pack(gcs),
            # Claims to be the autopilot, disarmed: believed, it would stop the swing.
            spoof.heartbeat_encode(
                mavutil.mavlink.MAV_TYPE_HEXAROTOR, mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 0
            ).pack(spoof),
        ]
        self.received = []
        self.sent = 0
        self.thread = threading.Thread(target=self.run, daemon=True)

    def run(self):
        parser = mavutil.mavlink.MAVLink(None)
        parser.robust_parsing = True
        start = time.monotonic()
        while (elapsed := time.monotonic() - start) < FLOOD_S:
            while self.sent < elapsed * FLOOD_HZ:
                self.sock.sendto(self.frames[self.sent % len(self.frames)], self.dest)
                self.sent += 1
            try:
                data = self.sock.recv(4096)
            except (TimeoutError, BlockingIOError):
                continue
            except OSError:
                continue
            for m in parser.parse_buffer(data) or []:
                self.received.append(m)

    def start(self):
        self.thread.start()

    def join(self):
        self.thread.join(timeout=FLOOD_S + 5)


def states_from_daemon(ap, since):
    return [
        m for t, m in ap.received
        if t >= since and m.get_type() == "NAMED_VALUE_FLOAT" and m.name == "AADC_STATE"
        and m.get_srcComponent() == DAEMON_COMP
    ]


def run_flood(ap, port, bind_ip="127.0.0.1"):
    """Floods for FLOOD_S while the autopilot streams; returns (autopilot's AADC_STATE count,
    its daemon heartbeats, the flooder)."""
    assert ap.pump(5, lambda m: ap.from_daemon(m, "HEARTBEAT")) is not None, "no heartbeat before the flood"
    flood = Flooder(port, bind_ip)
    since = time.monotonic()
    flood.start()
    ap.pump(FLOOD_S)
    flood.join()
    # On a loaded machine the Python sender may fall behind; half the rate still takes today's
    # udpin connection's output away (it followed every datagram's sender).
    assert flood.sent >= FLOOD_HZ * FLOOD_S / 2, f"the flood was too slow to test anything: {flood.sent}"
    states = states_from_daemon(ap, since)
    heartbeats = [m for t, m in ap.received if t >= since and ap.from_daemon(m, "HEARTBEAT")]
    return states, heartbeats, flood


@pytest.mark.parametrize("signing", [False, True], ids=["unsigned", "signed"])
def test_a_flooding_peer_does_not_take_the_autopilots_stream(tmp_path, signing):
    key = KEY if signing else None
    with start_daemon(tmp_path, signing_lines(tmp_path, key)) as (port, _, run):
        ap = Autopilot(port, signing_key=key)
        states, heartbeats, flood = run_flood(ap, port)
        expected = TELEMETRY_HZ * FLOOD_S
        assert len(states) >= 0.8 * expected, f"{len(states)} AADC_STATE of ~{expected:.0f} reached the autopilot"
        assert len(heartbeats) >= FLOOD_S - 1, f"{len(heartbeats)} heartbeats reached the autopilot"
        # The spoofed disarmed heartbeats from the flooder's address were not believed: the
        # autopilot stays the one at the first address and nothing failed over.
        assert all(m.value != 2 for m in states), "failsafe during the flood"
        # The flooder showed a heartbeat and asked for a parameter: it gets copies and answers.
        kinds = {m.get_type() for m in flood.received}
        assert "HEARTBEAT" in kinds and "PARAM_VALUE" in kinds, kinds
        # Its answers went to it alone: the autopilot asked nothing and got no PARAM_VALUE.
        assert not [m for _, m in ap.received if m.get_type() == "PARAM_VALUE"]
        assert run.poll() is None


def test_allow_from_shuts_other_addresses_out(tmp_path):
    # The autopilot sends from 127.0.0.1, the flooder from 127.0.0.2 (both loopback).
    with start_daemon(tmp_path, 'allow_from = ["127.0.0.1/32"]\n') as (port, _, run):
        ap = Autopilot(port)
        states, _, flood = run_flood(ap, port, bind_ip="127.0.0.2")
        assert len(states) >= 0.8 * TELEMETRY_HZ * FLOOD_S
        assert flood.received == [], "a refused address got answers"
        # The autopilot's own request is still answered.
        ap.mav.mav.param_request_read_send(AP_SYSID, DAEMON_COMP, b"AADC_ENABLE", -1)
        assert ap.pump(2, lambda m: m.get_type() == "PARAM_VALUE") is not None
        assert run.poll() is None


@pytest.mark.parametrize("scheme", ["udpout", "tcpout"])
def test_udpout_and_tcp_links_reach_their_one_peer(tmp_path, scheme):
    # The peer listens first; the daemon connects (or sends) to it.
    port = free_tcp_port() if scheme == "tcpout" else free_udp_port()
    peer_url = f"{'tcpin' if scheme == 'tcpout' else 'udpin'}:127.0.0.1:{port}"
    ap = Autopilot(port, url=peer_url)
    with start_daemon(tmp_path, mavlink_url=f"{scheme}:127.0.0.1:{port}") as (_, _, run):
        hb = ap.pump(10, lambda m: ap.from_daemon(m, "HEARTBEAT") and m.get_srcSystem() == AP_SYSID)
        assert hb is not None, "no heartbeat from the daemon"
        ap.mav.mav.param_request_read_send(AP_SYSID, DAEMON_COMP, b"AADC_ENABLE", -1)
        assert ap.pump(3, lambda m: m.get_type() == "PARAM_VALUE") is not None
        assert states_from_daemon(ap, 0), "no telemetry"
        assert run.poll() is None
