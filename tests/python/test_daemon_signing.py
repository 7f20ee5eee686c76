"""`aadc run` with MAVLink 2 signing: with a key file configured, a pymavlink peer's unsigned
parameter sets and commands are refused, signed ones accepted, and the daemon signs its own
frames (pymavlink verifies them with the same key)."""

import hashlib
import time

import pytest
from daemon_peers import AP_SYSID, DAEMON_COMP, Autopilot, mavutil, signing_lines, start_daemon


KEY = hashlib.sha256(b"aadc signing test").digest()


@pytest.fixture
def signed_daemon(tmp_path):
    with start_daemon(tmp_path, signing_lines(tmp_path, KEY)) as (port, logs, run):
        yield Autopilot(port), run


def enable_reply(ap):
    return ap.pump(2, lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "AADC_ENABLE")


def test_unsigned_sets_and_commands_are_refused_signed_ones_accepted(signed_daemon):
    ap, _ = signed_daemon
    hb = ap.pump(5, lambda m: ap.from_daemon(m, "HEARTBEAT") and m.get_srcSystem() == AP_SYSID)
    assert hb is not None

    ap.mav.mav.param_set_send(AP_SYSID, DAEMON_COMP, b"AADC_ENABLE", 1.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
    reply = enable_reply(ap)
    assert reply is not None and reply.param_value == 0.0, "an unsigned set must not change the value"
    ap.mav.mav.command_long_send(AP_SYSID, DAEMON_COMP, mavutil.mavlink.MAV_CMD_DO_GRIPPER, 0, 1, 0, 0, 0, 0, 0, 0)
    ack = ap.pump(2, lambda m: m.get_type() == "COMMAND_ACK")
    assert ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_DENIED
    ap.pump(0.3)
    texts = [m.text for _, m in ap.received if m.get_type() == "STATUSTEXT"]
    assert any("unsigned" in t for t in texts), texts

    # Now sign: the same requests go through, and what comes back is signed with our key.
    ap.mav.setup_signing(KEY, sign_outgoing=True)
    ap.received.clear()
    ap.mav.mav.param_set_send(AP_SYSID, DAEMON_COMP, b"AADC_ENABLE", 1.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
    reply = enable_reply(ap)
    assert reply is not None and reply.param_value == 1.0
    assert getattr(reply, "_signed", False), "the daemon's reply is not signed"
    ap.mav.mav.command_long_send(AP_SYSID, DAEMON_COMP, mavutil.mavlink.MAV_CMD_DO_GRIPPER, 0, 1, 0, 0, 0, 0, 0, 0)
    ack = ap.pump(2, lambda m: m.get_type() == "COMMAND_ACK")
    assert ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED


def test_a_wrong_key_is_not_a_signature(signed_daemon):
    ap, run = signed_daemon
    assert ap.pump(5, lambda m: ap.from_daemon(m, "HEARTBEAT")) is not None
    ap.mav.setup_signing(hashlib.sha256(b"wrong").digest(), sign_outgoing=True, allow_unsigned_callback=lambda *a: True)
    ap.mav.mav.param_set_send(AP_SYSID, DAEMON_COMP, b"AADC_ENABLE", 1.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
    time.sleep(0.2)
    # Frames with a bad signature are dropped by the link: no reply, and the value is unchanged.
    ap.mav.setup_signing(KEY, sign_outgoing=True)
    ap.mav.mav.param_request_read_send(AP_SYSID, DAEMON_COMP, b"AADC_ENABLE", -1)
    reply = enable_reply(ap)
    assert reply is not None and reply.param_value == 0.0
    assert run.poll() is None


def test_a_signed_frame_sent_again_is_refused(signed_daemon):
    """A hostile network that captured a signed "AADC_ENABLE 1" and sends it again later (from
    the autopilot's own address) must not switch the swing back on: MAVLink signing refuses a
    timestamp not newer than the last one of that stream."""
    ap, run = signed_daemon
    assert ap.pump(5, lambda m: ap.from_daemon(m, "HEARTBEAT")) is not None
    ap.mav.setup_signing(KEY, sign_outgoing=True)
    enable = ap.mav.mav.param_set_encode(
        AP_SYSID, DAEMON_COMP, b"AADC_ENABLE", 1.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32
    )
    captured = enable.pack(ap.mav.mav)  # signed with the link's next timestamp
    ap.mav.mav.seq = (ap.mav.mav.seq + 1) % 256
    ap.mav.write(captured)
    reply = enable_reply(ap)
    assert reply is not None and reply.param_value == 1.0, "the original frame is accepted"
    ap.mav.mav.param_set_send(AP_SYSID, DAEMON_COMP, b"AADC_ENABLE", 0.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
    reply = enable_reply(ap)
    assert reply is not None and reply.param_value == 0.0
    ap.received.clear()
    ap.mav.write(captured)  # the replay, byte for byte
    time.sleep(0.3)
    ap.mav.mav.param_request_read_send(AP_SYSID, DAEMON_COMP, b"AADC_ENABLE", -1)
    reply = enable_reply(ap)
    assert reply is not None and reply.param_value == 0.0, "the replayed frame switched the swing on"
    assert run.poll() is None
