"""pymavlink (pinned, MAVLink 2) talks to `aadc-sitl` as a companion computer and as a
ground station: an independent peer checks framing, CRCs, message layouts, rates,
SET_MESSAGE_INTERVAL, forwarding and robustness against malformed input.
"""

import os

os.environ["MAVLINK20"] = "1"  # before pymavlink is imported

import random
import socket
import struct
import subprocess
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

ROOT = Path(__file__).resolve().parents[2]
BIN_DIR = Path(os.environ.get("AADC_BIN_DIR", ROOT / "target" / "debug"))
apm = mavutil.mavlink

SCENARIO = """
name = "pytest-hover"
duration_s = 600.0
settle_s = 0.0
load_kg = 0.4
"""


def free_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Sitl:
    def __init__(self, tmp, servo_record=None):
        self.onboard_port, self.gcs_port = free_port(), free_port()
        scenario = tmp / "hover.toml"
        scenario.write_text(SCENARIO)
        self.truth = tmp / "truth.csv"
        self.link = tmp / "ttySITL"
        # The companion listens where PX4 SITL's onboard link sends.
        self.companion = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{self.onboard_port}", source_system=1, source_component=191, dialect="ardupilotmega"
        )
        self.proc = subprocess.Popen(
            [
                str(BIN_DIR / "aadc-sitl"),
                "--scenario", str(scenario),
                "--autopilot", f"udpout:127.0.0.1:{self.onboard_port}",
                "--gcs", f"udpin:127.0.0.1:{self.gcs_port}",
                "--servo-link", str(self.link),
                "--speed", "1",
                "--truth-out", str(self.truth),
            ] + (["--servo-record", str(servo_record)] if servo_record else []),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        assert self.proc.stdout.readline().strip() == "ready"
        assert self.link.is_symlink(), "the servo bus pty is linked before ready"
        self.gcs = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{self.gcs_port}", source_system=255, source_component=190, dialect="ardupilotmega"
        )
        # A udpin link learns its peer from the first datagram.
        self.gcs.mav.heartbeat_send(apm.MAV_TYPE_GCS, apm.MAV_AUTOPILOT_INVALID, 0, 0, apm.MAV_STATE_ACTIVE)
        # The companion learns the vehicle's address from its first stream.
        assert self.companion.recv_match(type="HEARTBEAT", blocking=True, timeout=5) is not None

    def stop(self):
        self.proc.terminate()
        _, err = self.proc.communicate(timeout=10)
        return self.proc.returncode, err


@pytest.fixture(scope="module")
def sitl(tmp_path_factory):
    s = Sitl(tmp_path_factory.mktemp("sitl"))
    yield s
    if s.proc.poll() is None:
        s.proc.kill()
        s.proc.wait()


def source(m):
    """(system, component) of the sender; for messages pymavlink cannot decode
    (MAVLink_unknown), from the raw frame it keeps."""
    if m.get_type().startswith("UNKNOWN_"):
        return m.data[5], m.data[6]
    return m.get_srcSystem(), m.get_srcComponent()


def collect(conn, seconds):
    """Every message received for `seconds` of wall time."""
    out = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        m = conn.recv_match(blocking=True, timeout=0.2)
        if m is not None and m.get_type() != "BAD_DATA" and source(m) == (1, 1):
            out.append(m)
    return out


def rate_hz(msgs, kind):
    """Rate of `kind` on the vehicle's own clock (robust to a slow debug build)."""
    ms = [m for m in msgs if m.get_type() == kind]
    assert len(ms) >= 3, f"too few {kind}: {len(ms)}"
    if hasattr(ms[0], "time_boot_ms"):
        t = [m.time_boot_ms * 1e-3 for m in ms]
    else:
        t = [m.time_usec * 1e-6 for m in ms]
    return (len(ms) - 1) / (t[-1] - t[0])


def esc_status(m):
    """ESC_STATUS (291) decoded here: pymavlink 2.4.50's dialects lack it and hand it
    over as UNKNOWN_291 with the raw frame (MAVLink 2 trims trailing zeros)."""
    if m.get_type() == "ESC_STATUS":
        return {k: getattr(m, k) for k in ("time_usec", "rpm", "voltage", "current", "index")}
    frame = bytes(m.data)
    assert frame[0] == 0xFD and int.from_bytes(frame[7:10], "little") == 291
    payload = frame[10 : 10 + frame[1]].ljust(57, b"\0")
    f = struct.unpack("<Q4i4f4fB", payload)
    return {"time_usec": f[0], "rpm": f[1:5], "voltage": f[5:9], "current": f[9:13], "index": f[13]}


def drain(conn):
    """Discards what queued up while nobody read (the streams never stop)."""
    while conn.recv_msg() is not None:
        pass


def command(conn, target_comp, cmd, *params):
    drain(conn)
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(1, target_comp, cmd, 0, *p)


def recv_from_vehicle(conn, kind, timeout=3.0):
    """The next `kind` sent by the autopilot itself (1, 1), skipping forwarded traffic."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = conn.recv_match(type=kind, blocking=True, timeout=0.2)
        if m is not None and source(m) == (1, 1):
            return m
    return None


def test_heartbeat_is_an_armed_px4_hexarotor(sitl):
    drain(sitl.companion)
    hb = recv_from_vehicle(sitl.companion, "HEARTBEAT")
    assert hb is not None
    assert hb.type == apm.MAV_TYPE_HEXAROTOR
    assert hb.autopilot == apm.MAV_AUTOPILOT_PX4
    assert hb.base_mode & apm.MAV_MODE_FLAG_SAFETY_ARMED
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
    assert sitl.companion.mavlink20()


def test_every_stream_at_its_rate_with_real_fields(sitl):
    drain(sitl.companion)
    msgs = collect(sitl.companion, 3.0)
    for kind, hz in [
        ("ATTITUDE", 100),
        ("ATTITUDE_QUATERNION", 50),
        ("HIGHRES_IMU", 50),
        ("LOCAL_POSITION_NED", 30),
        ("ACTUATOR_OUTPUT_STATUS", 50),
        ("SERVO_OUTPUT_RAW", 10),
    ]:
        assert rate_hz(msgs, kind) == pytest.approx(hz, rel=0.1), kind
    esc = [esc_status(m) for m in msgs if m.get_type() in ("ESC_STATUS", "UNKNOWN_291")]
    assert {e["index"] for e in esc} == {0, 4}, "six ESCs in two ESC_STATUS blocks"
    first = [e["time_usec"] * 1e-6 for e in esc if e["index"] == 0]
    assert (len(first) - 1) / (first[-1] - first[0]) == pytest.approx(10, rel=0.15)

    last = {m.get_type(): m for m in msgs}
    att, q = last["ATTITUDE"], last["ATTITUDE_QUATERNION"]
    # Hovering, near level; quaternion of unit norm; attitude agrees with it.
    assert abs(att.roll) < 0.05 and abs(att.pitch) < 0.05
    assert q.q1**2 + q.q2**2 + q.q3**2 + q.q4**2 == pytest.approx(1.0, abs=1e-5)
    imu = last["HIGHRES_IMU"]
    assert imu.zacc == pytest.approx(-9.81, abs=0.2), "specific force in hover"
    assert imu.time_usec > 0
    pos = last["LOCAL_POSITION_NED"]
    assert abs(pos.x) < 0.01 and abs(pos.y) < 0.01 and abs(pos.z) < 0.01
    out = last["ACTUATOR_OUTPUT_STATUS"]
    u = out.actuator[:6]
    assert out.active == 0x3F
    assert all(0.5 < x < 1.0 for x in u), u
    # Hover thrust k_f (1100 u)² summed over the rotors carries the vehicle (3.753 kg).
    thrust = sum(8.54858e-6 * (1100 * x) ** 2 for x in u)
    assert thrust == pytest.approx(3.753 * 9.81, rel=0.02)
    pwm = last["SERVO_OUTPUT_RAW"]
    raw = [pwm.servo1_raw, pwm.servo2_raw, pwm.servo3_raw, pwm.servo4_raw, pwm.servo5_raw, pwm.servo6_raw]
    for r, x in zip(raw, u):
        assert r == pytest.approx(1000 + 1000 * x, abs=15)
    block0 = [e for e in esc if e["index"] == 0][-1]
    block4 = [e for e in esc if e["index"] == 4][-1]
    assert all(6000 < r < 10500 for r in block0["rpm"]), block0
    assert all(6000 < r < 10500 for r in block4["rpm"][:2]) and block4["rpm"][2:] == (0, 0), block4
    # Current × voltage is the rotor's mechanical power, k_m k_f Ω³ at that speed.
    omega = block0["rpm"][0] * 2 * 3.141592653589793 / 60
    power = 0.016 * 8.54858e-6 * omega**3
    assert block0["voltage"][0] * block0["current"][0] == pytest.approx(power, rel=0.05)


def test_set_message_interval_is_acknowledged_and_takes_effect(sitl):
    # On the GCS link: HIGHRES_IMU from 50 Hz to 10 Hz, LOCAL_POSITION_NED off.
    command(sitl.gcs, 1, apm.MAV_CMD_SET_MESSAGE_INTERVAL, apm.MAVLINK_MSG_ID_HIGHRES_IMU, 100_000)
    ack = recv_from_vehicle(sitl.gcs, "COMMAND_ACK")
    assert ack is not None
    assert ack.command == apm.MAV_CMD_SET_MESSAGE_INTERVAL
    assert ack.result == apm.MAV_RESULT_ACCEPTED
    assert (ack.target_system, ack.target_component) == (255, 190)
    command(sitl.gcs, 1, apm.MAV_CMD_SET_MESSAGE_INTERVAL, apm.MAVLINK_MSG_ID_LOCAL_POSITION_NED, -1)
    ack = recv_from_vehicle(sitl.gcs, "COMMAND_ACK")
    assert ack.result == apm.MAV_RESULT_ACCEPTED
    time.sleep(0.2)
    msgs = collect(sitl.gcs, 2.5)
    assert rate_hz(msgs, "HIGHRES_IMU") == pytest.approx(10, rel=0.1)
    assert not [m for m in msgs if m.get_type() == "LOCAL_POSITION_NED"]
    assert rate_hz(msgs, "ATTITUDE") == pytest.approx(100, rel=0.1)
    # The companion's link keeps its own rates.
    drain(sitl.companion)
    msgs = collect(sitl.companion, 1.5)
    assert rate_hz(msgs, "HIGHRES_IMU") == pytest.approx(50, rel=0.1)
    # A stream the vehicle does not have is refused, not silently accepted.
    command(sitl.gcs, 1, apm.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 100_000)
    ack = recv_from_vehicle(sitl.gcs, "COMMAND_ACK")
    assert ack.result == apm.MAV_RESULT_DENIED


def test_messages_for_other_components_are_forwarded(sitl):
    # GCS → the daemon (component 191): reaches the onboard link as sent.
    drain(sitl.companion)
    command(sitl.gcs, 191, apm.MAV_CMD_DO_GRIPPER, 1, 0)
    fwd = sitl.companion.recv_match(type="COMMAND_LONG", blocking=True, timeout=3)
    assert fwd is not None
    assert (fwd.target_system, fwd.target_component) == (1, 191)
    assert fwd.command == apm.MAV_CMD_DO_GRIPPER
    assert (fwd.get_srcSystem(), fwd.get_srcComponent()) == (255, 190)
    # The daemon's telemetry reaches the GCS with the daemon's own ids.
    drain(sitl.gcs)
    sitl.companion.mav.named_value_float_send(1234, b"AADC_US", 42.0)
    nvf = sitl.gcs.recv_match(type="NAMED_VALUE_FLOAT", blocking=True, timeout=3)
    assert nvf is not None and nvf.value == 42.0
    assert (nvf.get_srcSystem(), nvf.get_srcComponent()) == (1, 191)


def test_malformed_input_is_ignored_counted_and_the_vehicle_goes_on(sitl):
    rng = random.Random(5)
    good = sitl.gcs.mav.command_long_encode(
        1, 1, apm.MAV_CMD_SET_MESSAGE_INTERVAL, 0, apm.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 20_000, 0, 0, 0, 0, 0
    ).pack(sitl.gcs.mav)
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    for conn in (sitl.gcs, sitl.companion):
        for _ in range(20):
            conn.write(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 120))))
        conn.write(bytes(bad_crc))
        conn.write(good[: len(good) // 2])
    # Still alive, still answering, still streaming.
    drain(sitl.gcs)
    sitl.gcs.write(good)
    ack = recv_from_vehicle(sitl.gcs, "COMMAND_ACK")
    assert ack is not None and ack.result == apm.MAV_RESULT_ACCEPTED
    assert sitl.proc.poll() is None
    assert recv_from_vehicle(sitl.companion, "ATTITUDE") is not None

    # SIGTERM: exit 0, the counters reported, the truth file written.
    code, err = sitl.stop()
    assert code == 0, err
    for link in ("Onboard", "Gcs"):
        line = next(l for l in err.splitlines() if f"{link} link:" in l)
        malformed = int(line.split(",")[1].split()[0])
        assert malformed >= 2, line
    lines = sitl.truth.read_text().splitlines()
    assert lines[0].startswith("t_s,x_m,y_m,z_m,roll_rad,pitch_rad,yaw_rad,p_rad_s,q_rad_s,r_rad_s,motor1_rad_s")
    assert lines[0].endswith("dist_roll_nm,dist_pitch_nm,dist_yaw_nm")
    assert len(lines) > 100


def test_servo_commands_over_the_pty_move_the_plant_arm(tmp_path):
    """ROBOTIS's SDK on the SITL's servo pty: what it commands is what the arm does."""
    from dynamixel_sdk import COMM_SUCCESS, PacketHandler, PortHandler

    s = Sitl(tmp_path)
    try:
        port, ph = PortHandler(str(s.link)), PacketHandler(2.0)
        assert port.openPort() and port.setBaudRate(1_000_000)
        for dxl_id in (11, 12, 13, 14, 15):
            model, comm, err = ph.ping(port, dxl_id)
            assert comm == COMM_SUCCESS and err == 0 and model == 1020, (dxl_id, model)
        assert ph.write1ByteTxRx(port, 12, 64, 1)[0] == COMM_SUCCESS  # Torque Enable
        goal = 2048 + 400
        assert ph.write4ByteTxRx(port, 12, 116, goal)[0] == COMM_SUCCESS
        drain(s.companion)
        pitches = [m.pitch for m in collect(s.companion, 3.0) if m.get_type() == "ATTITUDE"]
        present, comm, err = ph.read4ByteTxRx(port, 12, 132)
        assert comm == COMM_SUCCESS and abs(present - goal) <= 2
        port.closePort()
        # The arm's swing moves the vehicle: its pitch leaves trim.
        assert max(pitches) - min(pitches) > 0.002, (min(pitches), max(pitches))
    finally:
        code, err = s.stop()
    assert code == 0, err
    rows = s.truth.read_text().splitlines()
    header = rows[0].split(",")
    last = dict(zip(header, map(float, rows[-1].split(","))))
    assert last["joint2_rad"] == pytest.approx(400 * 2 * 3.141592653589793 / 4096, abs=2e-3)
    assert last["joint1_rad"] == 0.0


def test_the_servo_session_can_be_recorded(tmp_path):
    """`--servo-record`: the SDK's pings and the servos' replies, in the recording format."""
    from dynamixel_sdk import COMM_SUCCESS, PacketHandler, PortHandler

    record = tmp_path / "servos.rec"
    s = Sitl(tmp_path, servo_record=record)
    try:
        port, ph = PortHandler(str(s.link)), PacketHandler(2.0)
        assert port.openPort() and port.setBaudRate(1_000_000)
        for dxl_id in (11, 15):
            assert ph.ping(port, dxl_id)[1] == COMM_SUCCESS
        port.closePort()
    finally:
        code, err = s.stop()
    assert code == 0, err
    lines = record.read_text().splitlines()
    assert lines[:2] == ["# dxl-bus-recording v1", "# baud 1000000"], lines[:2]
    events = [line.split(" ", 2) for line in lines[2:]]
    times = [float(t) for t, _, _ in events]
    assert times == sorted(times)
    sent = [b for _, d, b in events if d == ">"]
    got = [b for _, d, b in events if d == "<"]
    # Ping of ID 11 (instruction 0x01) and its status: model 1020 (0x03FC), firmware.
    assert any(b.startswith("FF FF FD 00 0B 03 00 01") for b in sent), sent
    assert any(b.startswith("FF FF FD 00 0B 07 00 55 00 FC 03") for b in got), got
    assert any(b.startswith("FF FF FD 00 0F 07 00 55 00 FC 03") for b in got), got
