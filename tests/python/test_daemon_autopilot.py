"""`aadc run` against independent peers: pymavlink as an ArduPilot-like autopilot (its own
system id, SERVO_OUTPUT_RAW as the torque source) and `dxl-mockbus` as the servo bus.

Covers the MAVLink surface of interfaces.md (heartbeat, stream requests, parameters, gripper
command, acks), the failsafe on a cut link, and garbage on the link.
"""

import random
import signal
import time

import pytest
from daemon_peers import AP_SYSID, DAEMON_COMP, Autopilot, daemon_params, mavutil, start_daemon


@pytest.fixture
def daemon(tmp_path):
    """Yields (autopilot peer, log dir, daemon process)."""
    with start_daemon(tmp_path) as (port, logs, run):
        yield Autopilot(port), logs, run


def test_heartbeat_streams_parameters_and_gripper(daemon):
    ap, _, _ = daemon
    hb = ap.pump(5, lambda m: ap.from_daemon(m, "HEARTBEAT"))
    assert hb is not None, "no heartbeat from the daemon"
    assert hb.get_srcSystem() == AP_SYSID, "the daemon takes the autopilot's system id"
    assert hb.type == mavutil.mavlink.MAV_TYPE_ONBOARD_CONTROLLER
    assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_INVALID
    assert hb.system_status == mavutil.mavlink.MAV_STATE_STANDBY

    # Streams requested from this autopilot at the configured rates.
    ap.pump(3)
    intervals = {
        int(m.param1): m.param2
        for _, m in ap.received
        if m.get_type() == "COMMAND_LONG"
        and m.command == mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
        and m.target_system == AP_SYSID
    }
    assert intervals.get(31) == pytest.approx(20000), intervals  # ATTITUDE_QUATERNION at 50 Hz
    assert intervals.get(36) == pytest.approx(20000), intervals  # SERVO_OUTPUT_RAW at 50 Hz

    # Parameters.
    ap.received.clear()
    ap.mav.mav.param_request_list_send(AP_SYSID, DAEMON_COMP)
    ap.pump(2)
    params = {m.param_id: m for _, m in ap.received if m.get_type() == "PARAM_VALUE"}
    table = list(daemon_params())
    assert set(params) == set(table) and "AADC_ENABLE" in table
    assert all(
        p.param_count == len(table)
        and p.param_index == table.index(name)
        and p.param_type == mavutil.mavlink.MAV_PARAM_TYPE_REAL32
        for name, p in params.items()
    )
    assert params["AADC_ENABLE"].param_value == 0.0
    assert params["AADC_ESO_W_P"].param_value == 8.0

    ap.mav.mav.param_set_send(AP_SYSID, DAEMON_COMP, b"AADC_LOAD_KG", 0.3, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
    reply = ap.pump(2, lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "AADC_LOAD_KG")
    assert reply is not None and reply.param_value == pytest.approx(0.3)

    ap.received.clear()
    ap.mav.mav.param_set_send(AP_SYSID, DAEMON_COMP, b"AADC_ESO_W_R", 5000.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
    reply = ap.pump(2, lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "AADC_ESO_W_R")
    assert reply is not None and reply.param_value == 8.0, "refused: the reply carries the unchanged value"
    ap.pump(0.3)
    texts = [m.text for _, m in ap.received if m.get_type() == "STATUSTEXT"]
    assert any("AADC_ESO_W_R" in t and "out of range" in t for t in texts), texts

    # The gripper command and an unknown one.
    ap.mav.mav.command_long_send(AP_SYSID, DAEMON_COMP, mavutil.mavlink.MAV_CMD_DO_GRIPPER, 0, 1, 0, 0, 0, 0, 0, 0)
    ack = ap.pump(2, lambda m: m.get_type() == "COMMAND_ACK")
    assert ack is not None and ack.command == mavutil.mavlink.MAV_CMD_DO_GRIPPER
    assert ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED
    assert ack.target_system == AP_SYSID and ack.target_component == 1
    ap.mav.mav.command_long_send(AP_SYSID, DAEMON_COMP, mavutil.mavlink.MAV_CMD_DO_SET_SERVO, 0, 1, 1500, 0, 0, 0, 0, 0)
    ack = ap.pump(2, lambda m: m.get_type() == "COMMAND_ACK")
    assert ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_UNSUPPORTED


def state_values(ap, since):
    return [m.value for t, m in ap.received if t >= since and m.get_type() == "NAMED_VALUE_FLOAT" and m.name == "AADC_STATE"]


def test_the_swing_waits_for_the_autopilots_in_air_and_stops_for_its_landing(daemon):
    """EXTENDED_SYS_STATE's landed state, as PX4's land detector and ArduPilot's
    land_complete give it, gates the swing: asked for at 2 Hz; on the ground the enabled,
    armed swing stays idle, in the air it runs, landing it is idle again."""
    ap, _, _ = daemon
    ap.landed_state = mavutil.mavlink.MAV_LANDED_STATE_ON_GROUND
    assert ap.pump(5, lambda m: ap.from_daemon(m, "HEARTBEAT") and m.get_srcSystem() == AP_SYSID)
    ap.mav.mav.param_set_send(AP_SYSID, DAEMON_COMP, b"AADC_ENABLE", 1.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
    since = time.monotonic()
    ap.pump(4)
    asked = [
        m.param2
        for _, m in ap.received
        if m.get_type() == "COMMAND_LONG"
        and m.command == mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
        and int(m.param1) == mavutil.mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE
    ]
    assert asked and asked[0] == pytest.approx(500000), asked
    states = state_values(ap, since)
    assert states and set(states) == {0.0}, f"swung on the ground: {states}"
    texts = [m.text for t, m in ap.received if m.get_type() == "STATUSTEXT"]
    assert "AADC: on the ground, the swing waits" in texts, texts

    ap.landed_state = mavutil.mavlink.MAV_LANDED_STATE_IN_AIR
    active = ap.pump(5, lambda m: m.get_type() == "NAMED_VALUE_FLOAT" and m.name == "AADC_STATE" and m.value == 1.0)
    assert active is not None, "never active in the air"

    ap.landed_state = mavutil.mavlink.MAV_LANDED_STATE_LANDING
    idle = ap.pump(5, lambda m: m.get_type() == "NAMED_VALUE_FLOAT" and m.name == "AADC_STATE" and m.value == 0.0)
    assert idle is not None, "still swinging while landing"
    ap.pump(0.3)
    texts = [m.text for t, m in ap.received if m.get_type() == "STATUSTEXT"]
    assert "AADC: landing, the swing waits" in texts, texts


def test_link_cut_mid_flight_is_failsafe_with_statustext_and_clean_exit(daemon):
    ap, logs, run = daemon
    assert ap.pump(5, lambda m: ap.from_daemon(m, "HEARTBEAT") and m.get_srcSystem() == AP_SYSID)
    ap.mav.mav.param_set_send(AP_SYSID, DAEMON_COMP, b"AADC_ENABLE", 1.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
    active = ap.pump(8, lambda m: m.get_type() == "NAMED_VALUE_FLOAT" and m.name == "AADC_STATE" and m.value == 1.0)
    assert active is not None, "never active while enabled, armed and streaming"

    ap.streaming = False  # the autopilot's data stops; its heartbeat goes on
    cut = time.monotonic()
    failsafe = ap.pump(3, lambda m: m.get_type() == "NAMED_VALUE_FLOAT" and m.name == "AADC_STATE" and m.value == 2.0)
    assert failsafe is not None, "no failsafe after the data stopped"
    t_failsafe = ap.received[-1][0]
    assert 0.4 <= t_failsafe - cut <= 1.0, f"failsafe after {t_failsafe - cut:.2f} s, timeout is 0.5 s"
    ap.pump(1.5)
    texts = [m.text for t, m in ap.received if t >= cut and m.get_type() == "STATUSTEXT"]
    assert any("failsafe" in t for t in texts), texts
    hbs = [m for t, m in ap.received if t >= cut + 1.0 and ap.from_daemon(m, "HEARTBEAT")]
    assert hbs and all(m.system_status == mavutil.mavlink.MAV_STATE_CRITICAL for m in hbs)

    # Data back: active again.
    ap.streaming = True
    back = ap.pump(5, lambda m: m.get_type() == "NAMED_VALUE_FLOAT" and m.name == "AADC_STATE" and m.value == 1.0)
    assert back is not None

    # SIGTERM: exit 0 with a complete flight log.
    run.terminate()
    assert run.wait(timeout=10) == 0
    (csv,) = logs.glob("aadc-*.csv")
    text = csv.read_text()
    assert text.endswith("\n")
    lines = text.splitlines()
    header = lines[0].split(",")
    assert header[:2] == ["t_s", "state"]
    states = {line.split(",")[1] for line in lines[1:]}
    assert {"idle", "active", "failsafe"} <= states
    assert all(len(line.split(",")) == len(header) for line in lines[1:])


def test_a_daemon_held_off_the_cpu_judges_the_streams_on_what_came_meanwhile(daemon):
    """The daemon stopped for longer than the failsafe timeout (SIGSTOP: as a loaded machine
    holds it off the CPU) while the autopilot streams on: on waking it reads what came
    meanwhile before its cycle judges the streams, so it stays active (no failsafe: the data
    never stopped). The servos never stopped either: no fault."""
    ap, logs, run = daemon
    assert ap.pump(5, lambda m: ap.from_daemon(m, "HEARTBEAT") and m.get_srcSystem() == AP_SYSID)
    ap.mav.mav.param_set_send(AP_SYSID, DAEMON_COMP, b"AADC_ENABLE", 1.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
    active = ap.pump(8, lambda m: m.get_type() == "NAMED_VALUE_FLOAT" and m.name == "AADC_STATE" and m.value == 1.0)
    assert active is not None, "never active while enabled, armed and streaming"
    ap.pump(1.0)
    for _ in range(3):
        run.send_signal(signal.SIGSTOP)
        ap.pump(0.8)  # the failsafe timeout is 0.5 s
        run.send_signal(signal.SIGCONT)
        ap.pump(1.0)
    run.terminate()
    assert run.wait(timeout=10) == 0
    (csv,) = logs.glob("aadc-*.csv")
    rows = [line.split(",") for line in csv.read_text().splitlines()[1:]]
    t_active = next(float(r[0]) for r in rows if r[1] == "active")
    states = [r[1] for r in rows if float(r[0]) > t_active]
    assert set(states) == {"active"}, sorted(set(states))


def test_garbage_and_malformed_frames_are_ignored_and_the_rate_holds(daemon):
    ap, _, run = daemon
    ap.pump(2)
    rng = random.Random(7)
    # Through the autopilot's own socket: rust-mavlink's udpin answers the last sender.
    start = time.monotonic()
    sent = 0
    while time.monotonic() - start < 3.0:
        ap.send_due()
        kind = sent % 3
        if kind == 0:
            data = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300)))
        elif kind == 1:
            # A MAVLink 2 frame start with a wrong checksum.
            frame = bytearray(ap.mav.mav.heartbeat_encode(6, 8, 0, 0, 0).pack(ap.mav.mav))
            frame[-1] ^= 0xFF
            data = bytes(frame)
        else:
            # A truncated frame followed by a valid one.
            whole = ap.mav.mav.heartbeat_encode(6, 8, 0, 0, 0).pack(ap.mav.mav)
            data = bytes(whole[:7]) + bytes(whole)
        ap.mav.write(data)
        sent += 1
        msg = ap.mav.recv_match(blocking=True, timeout=0.002)
        if msg is not None and msg.get_type() != "BAD_DATA":
            ap.received.append((time.monotonic(), msg))
    assert run.poll() is None, "the daemon died on garbage"
    telemetry = state_values(ap, start + 0.5)
    # 20 Hz telemetry over the last 2.5 s of garbage (UDP on loopback: allow a little loss).
    assert len(telemetry) >= 40, f"only {len(telemetry)} AADC_STATE messages in 2.5 s"
    ap.mav.mav.param_request_read_send(AP_SYSID, DAEMON_COMP, b"AADC_W1", -1)
    reply = ap.pump(2, lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "AADC_W1")
    assert reply is not None and reply.param_value == 3.0
