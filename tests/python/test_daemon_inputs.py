"""`aadc run` against a pymavlink autopilot that sends the odd bad value: one sample stamped
far in the future, a parameter set to a huge value. Neither may cost the swing, and a refusal
must say why within one STATUSTEXT."""

import struct
import time

from daemon_peers import AP_SYSID, DAEMON_COMP, Autopilot, mavutil, start_daemon


def test_one_sample_from_the_future_is_dropped_without_a_failsafe(tmp_path):
    with start_daemon(tmp_path) as (port, _, _):
        ap = Autopilot(port)
        assert ap.pump(5, lambda m: ap.from_daemon(m, "HEARTBEAT") and m.get_srcSystem() == AP_SYSID)
        ap.mav.mav.param_set_send(AP_SYSID, DAEMON_COMP, b"AADC_ENABLE", 1.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
        assert ap.pump(8, lambda m: m.get_type() == "NAMED_VALUE_FLOAT" and m.name == "AADC_STATE" and m.value == 1.0)
        ap.pump(0.5)
        t = time.monotonic()
        hour_ms = 3_600_000
        ap.mav.mav.attitude_quaternion_send(ap.ms() + hour_ms, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, repr_offset_q=[0] * 4)
        ap.pump(2.0)
        states = [m.value for when, m in ap.received
                  if when >= t and m.get_type() == "NAMED_VALUE_FLOAT" and m.name == "AADC_STATE"]
        assert len(states) > 20 and set(states) == {1.0}, f"states after the outlier: {sorted(set(states))}"


def test_a_huge_parameter_value_is_refused_with_its_reason_in_one_statustext(tmp_path):
    with start_daemon(tmp_path) as (port, _, _):
        ap = Autopilot(port)
        assert ap.pump(5, lambda m: ap.from_daemon(m, "HEARTBEAT") and m.get_srcSystem() == AP_SYSID)
        ap.mav.mav.param_set_send(AP_SYSID, DAEMON_COMP, b"AADC_W1", 3.4e12, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
        text = ap.pump(3, lambda m: m.get_type() == "STATUSTEXT" and "AADC_W1" in m.text)
        assert text is not None and text.text == "AADC_W1 3.4e12 out of range [0.001, 1000]", text


def test_a_file_transfer_request_is_answered_at_once(tmp_path):
    """The daemon keeps no files, but a ground station that asks for one over MAVLink FTP (as
    MAVProxy does for a parameter download, `@PARAM/param.pck`) gets an answer, not silence:
    a NAK with FileNotFound for the open (then it falls back to PARAM_REQUEST_LIST), an ACK for
    resetting the sessions; sequence number one on, the request's opcode echoed (pymavlink
    decodes it)."""
    with start_daemon(tmp_path) as (port, _, _):
        ap = Autopilot(port)
        assert ap.pump(5, lambda m: ap.from_daemon(m, "HEARTBEAT") and m.get_srcSystem() == AP_SYSID)
        path = b"@PARAM/param.pck"
        header = struct.pack("<HBBBBBBI", 41, 3, 4, len(path), 0, 0, 0, 0)  # seq 41, session 3, OpenFileRO
        payload = list(header + path) + [0] * (251 - 12 - len(path))
        for opcode_sent, opcode_back, error in [(4, 129, 10), (2, 128, None)]:
            payload[3] = opcode_sent
            ap.received.clear()
            ap.mav.mav.file_transfer_protocol_send(0, AP_SYSID, DAEMON_COMP, payload)
            reply = ap.pump(2, lambda m: m.get_type() == "FILE_TRANSFER_PROTOCOL")
            assert reply is not None, f"no answer to FTP opcode {opcode_sent}"
            seq, session, opcode, size, req_opcode = struct.unpack("<HBBBB", bytes(reply.payload[:6]))
            assert (seq, session, opcode, req_opcode) == (42, 3, opcode_back, opcode_sent)
            assert (reply.target_system, reply.target_component) == (AP_SYSID, 1)
            if error is not None:
                assert (size, reply.payload[12]) == (1, error)
