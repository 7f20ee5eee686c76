"""pymavlink (pinned, MAVLink 2) talks to `aadc-sitl` as a companion computer and as a
ground station: an independent peer checks framing, CRCs, message layouts, rates,
SET_MESSAGE_INTERVAL, forwarding and robustness against malformed input.
"""

import os

os.environ["MAVLINK20"] = "1"  # before pymavlink is imported

import random
import struct
import subprocess
import time

import pytest
from pymavlink import mavutil
from testbed import ROOT, BIN_DIR, free_udp_port

apm = mavutil.mavlink

SCENARIO = """
name = "pytest-hover"
duration_s = 600.0
settle_s = 0.0
load_kg = 0.4
"""


class Sitl:
    def __init__(self, tmp, servo_record=None, extra=()):
        self.onboard_port, self.gcs_port = free_udp_port(), free_udp_port()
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
            ] + (["--servo-record", str(servo_record)] if servo_record else []) + list(extra),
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


def test_a_quad_configuration_is_a_quadrotor_on_four_outputs(tmp_path):
    """`aadc-sitl --config deploy/quad-x.toml`: the heartbeat says QUADROTOR (both autopilots'
    rule for four rotors) and every motor message lists the four outputs the quad uses."""
    s = Sitl(tmp_path, extra=["--config", str(ROOT / "deploy" / "quad-x.toml")])
    try:
        drain(s.companion)
        hb = recv_from_vehicle(s.companion, "HEARTBEAT")
        assert hb is not None and hb.type == apm.MAV_TYPE_QUADROTOR, hb
        msgs = collect(s.companion, 1.5)
        aos = [m for m in msgs if m.get_type() == "ACTUATOR_OUTPUT_STATUS"]
        assert len(aos) >= 10
        for a in aos:
            assert a.active == 4, a
            assert all(1000.0 < us < 2000.0 for us in a.actuator[:4]), a.actuator[:4]
            assert all(us == 0.0 for us in a.actuator[4:]), a.actuator[4:8]
        raw = [m for m in msgs if m.get_type() == "SERVO_OUTPUT_RAW"]
        assert raw
        for r in raw:
            pwm = [getattr(r, f"servo{n}_raw") for n in range(1, 17)]
            assert all(1000 < p < 2000 for p in pwm[:4]) and not any(pwm[4:]), pwm
        escs = [esc_status(m) for m in msgs if m.get_type() in ("ESC_STATUS", "UNKNOWN_291")]
        assert escs
        # Four ESCs: one message of four, every one a spinning motor.
        assert all(e["index"] == 0 and all(r > 0 for r in e["rpm"]) for e in escs), escs[:2]
    finally:
        code, err = s.stop()
    assert code == 0, err
    assert s.truth.read_text().splitlines()[0].count("motor") == 4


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
    # PX4: each output's pulse in µs and `active` the number of outputs; the paper vehicle's
    # pulse is linear in rotor speed over 1000-2000 µs (PX4's THR_MDL_FAC = 1).
    assert out.active == 6
    assert all(1500 < x < 2000 for x in out.actuator[:6]), out.actuator[:6]
    u = [(x - 1000) / 1000 for x in out.actuator[:6]]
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
    # Timing notes (`# late`, `# stall`: the SITL slowed by a loaded machine) are comments.
    events = [line.split(" ", 2) for line in lines[2:] if not line.startswith("#")]
    times = [float(t) for t, _, _ in events]
    assert times == sorted(times)
    sent = [b for _, d, b in events if d == ">"]
    got = [b for _, d, b in events if d == "<"]
    # Ping of ID 11 (instruction 0x01) and its status: model 1020 (0x03FC), firmware.
    assert any(b.startswith("FF FF FD 00 0B 03 00 01") for b in sent), sent
    assert any(b.startswith("FF FF FD 00 0B 07 00 55 00 FC 03") for b in got), got
    assert any(b.startswith("FF FF FD 00 0F 07 00 55 00 FC 03") for b in got), got


# The personalities, read by pymavlink and turned into thrust with the autopilots' published
# formulas written here again (../shared/reference/airframes.md §3-4), independently of the
# Rust code: the hover's thrust must carry the vehicle (2.65 kg + 0.702 kg arm + 0.4 kg ball).
K_F, OMEGA_MAX, WEIGHT_N = 8.54858e-6, 1100.0, 3.752 * 9.81


def px4_thrust_n(pwm, lo=1000.0, hi=2000.0, f=0.0):
    s = (pwm - lo) / (hi - lo)
    return K_F * OMEGA_MAX**2 * (f * s * s + (1 - f) * s)


def ardupilot_thrust_n(pwm, lo=1000.0, hi=2000.0, spin_min=0.15, spin_max=0.95, e=0.65):
    a = (pwm - lo) / (hi - lo)
    r = (a - spin_min) / (spin_max - spin_min)
    return K_F * OMEGA_MAX**2 * (e * r * r + (1 - e) * r)


def params(conn, names=None):
    """PARAM_VALUE by name (PARAM_REQUEST_READ) or all of them (PARAM_REQUEST_LIST)."""
    drain(conn)
    if names is None:
        conn.mav.param_request_list_send(1, 1)
    else:
        for n in names:
            conn.mav.param_request_read_send(1, 1, n.encode(), -1)
    got, end = {}, time.monotonic() + 3
    while time.monotonic() < end and (names is None or len(got) < len(names)):
        m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.3)
        if m is not None:
            got[m.param_id] = m
            if names is None and len(got) == m.param_count:
                break
    return got


@pytest.fixture(scope="module")
def px4_sitl(tmp_path_factory):
    s = Sitl(
        tmp_path_factory.mktemp("px4"),
        extra=["--autopilot-kind", "px4", "--param", "THR_MDL_FAC=0.4",
               "--param", "PWM_MAIN_FUNC1=102", "--param", "PWM_MAIN_FUNC2=101"],
    )
    yield s
    s.proc.kill()
    s.proc.wait()


def test_px4_sends_pulses_in_us_through_thr_mdl_fac_and_its_output_functions(px4_sitl):
    got = params(px4_sitl.companion, ["PWM_MAIN_FUNC1", "PWM_MAIN_FUNC2", "PWM_MAIN_MIN1", "THR_MDL_FAC"])
    # PX4 encodes integer parameters bytewise in the float.
    as_int = lambda m: struct.unpack("<i", struct.pack("<f", m.param_value))[0]
    assert got["PWM_MAIN_FUNC1"].param_type == apm.MAV_PARAM_TYPE_INT32
    assert (as_int(got["PWM_MAIN_FUNC1"]), as_int(got["PWM_MAIN_FUNC2"])) == (102, 101)
    assert as_int(got["PWM_MAIN_MIN1"]) == 1000
    assert got["THR_MDL_FAC"].param_value == pytest.approx(0.4)
    msgs = collect(px4_sitl.companion, 1.5)
    out = [m for m in msgs if m.get_type() == "ACTUATOR_OUTPUT_STATUS"][-1]
    assert out.active == 6
    thrust = sum(px4_thrust_n(x, f=0.4) for x in out.actuator[:6])
    assert thrust == pytest.approx(WEIGHT_N, rel=0.02)
    # Motors 1 and 2 swapped outputs: output 1 now carries motor 2 (and the ESC order is the
    # motors'). The ESC's actual speed is what the pulse asked for, in hover.
    esc = [esc_status(m) for m in msgs if m.get_type() in ("ESC_STATUS", "UNKNOWN_291")]
    rpm = [e for e in esc if e["index"] == 0][-1]["rpm"]
    omega_of = lambda x: OMEGA_MAX * (px4_thrust_n(x, f=0.4) / (K_F * OMEGA_MAX**2)) ** 0.5
    assert omega_of(out.actuator[1]) * 60 / (2 * 3.141592653589793) == pytest.approx(rpm[0], rel=0.03)
    assert omega_of(out.actuator[0]) * 60 / (2 * 3.141592653589793) == pytest.approx(rpm[1], rel=0.03)


@pytest.fixture(scope="module")
def ardupilot_sitl(tmp_path_factory):
    # Motors 1-6 on outputs 3-8 and 11 (motor 6), a flatter curve than the default.
    functions = {1: 0, 2: 0, 3: 33, 4: 34, 5: 35, 6: 36, 7: 37, 8: 0, 11: 38}
    extra = ["--autopilot-kind", "ardupilot", "--param", "MOT_THST_EXPO=0.3"]
    for n, f in functions.items():
        extra += ["--param", f"SERVO{n}_FUNCTION={f}"]
    s = Sitl(tmp_path_factory.mktemp("ardupilot"), extra=extra)
    yield s
    s.proc.kill()
    s.proc.wait()


def test_ardupilot_sends_servo_output_raw_and_esc_telemetry_by_output_channel(ardupilot_sitl):
    conn = ardupilot_sitl.companion
    hb = recv_from_vehicle(conn, "HEARTBEAT")
    assert hb.autopilot == apm.MAV_AUTOPILOT_ARDUPILOTMEGA
    every = params(conn)
    assert len(every) == next(iter(every.values())).param_count
    assert every["SERVO11_FUNCTION"].param_value == 38.0, "ArduPilot casts integers to float"
    assert every["MOT_SPIN_MIN"].param_value == pytest.approx(0.15)
    msgs = collect(conn, 2.0)
    kinds = {m.get_type() for m in msgs}
    assert "ACTUATOR_OUTPUT_STATUS" not in kinds
    assert not kinds & {"ESC_STATUS", "UNKNOWN_291"}
    raw = [m for m in msgs if m.get_type() == "SERVO_OUTPUT_RAW"][-1]
    assert raw.port == 0
    pulses = [getattr(raw, f"servo{n}_raw") for n in range(1, 17)]
    driven = [3, 4, 5, 6, 7, 11]
    assert all(pulses[n - 1] == 0 for n in range(1, 17) if n not in driven), pulses
    # Output 11 is a MAVLink 2 extension field: pymavlink decodes it.
    thrust = sum(ardupilot_thrust_n(pulses[n - 1], e=0.3) for n in driven)
    assert thrust == pytest.approx(WEIGHT_N, rel=0.03)
    tlm = {m.get_type(): m for m in msgs if m.get_type().startswith("ESC_TELEMETRY")}
    assert set(tlm) == {"ESC_TELEMETRY_1_TO_4", "ESC_TELEMETRY_5_TO_8", "ESC_TELEMETRY_9_TO_12"}
    rpm_by_output = tlm["ESC_TELEMETRY_1_TO_4"].rpm + tlm["ESC_TELEMETRY_5_TO_8"].rpm + tlm["ESC_TELEMETRY_9_TO_12"].rpm
    for n in range(1, 13):
        if n in driven:
            omega = OMEGA_MAX * (ardupilot_thrust_n(pulses[n - 1], e=0.3) / (K_F * OMEGA_MAX**2)) ** 0.5
            assert rpm_by_output[n - 1] == pytest.approx(omega * 60 / (2 * 3.141592653589793), rel=0.03), n
        else:
            assert rpm_by_output[n - 1] == 0, n
    assert tlm["ESC_TELEMETRY_1_TO_4"].voltage[2] == 2220, "voltage in cV"
    command(conn, 1, apm.MAV_CMD_SET_MESSAGE_INTERVAL, apm.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS, 10_000)
    ack = recv_from_vehicle(conn, "COMMAND_ACK")
    assert ack.result == apm.MAV_RESULT_DENIED, "ArduPilot has no ACTUATOR_OUTPUT_STATUS stream"
