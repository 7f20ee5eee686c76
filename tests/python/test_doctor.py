"""`aadc doctor` against independent peers: a pymavlink autopilot that behaves like PX4's
Onboard-mode link (heartbeat, ATTITUDE_QUATERNION by default, other streams only when asked with
MAV_CMD_SET_MESSAGE_INTERVAL, each acknowledged) and `dxl-mockbus` servos set up with the ROBOTIS
SDK. Each test breaks one thing and checks the doctor names it, exits non-zero, and takes < 5 s."""

import math
import os
import socket
import subprocess
import sys
import threading
import time

os.environ["MAVLINK20"] = "1"
import pytest  # noqa: E402
from pymavlink import mavutil  # noqa: E402
from dynamixel_sdk import PacketHandler, PortHandler  # noqa: E402
import dynamixel_sdk.port_handler as sdk_port  # noqa: E402
from testbed import ROOT, BIN_DIR, free_udp_port

# The SDK waits 2 × LATENCY_TIMER (16 ms, an FTDI's default) + 2 ms for a reply; a pty on a loaded
# two-core machine can be later than that (as in test_dxl_sdk.py).
sdk_port.LATENCY_TIMER = 50

SERVO_IDS = [11, 12, 13, 14, 15]
RETURN_DELAY_TIME = 9  # XM430 control table address

# The built-in configuration's vehicle: 2.65 kg + arm links + 0.4 kg payload, k_f, 1100 rad/s.
ARM_KG = 0.238 + 0.123 + 0.118 + 0.224
WEIGHT_N = (2.65 + ARM_KG + 0.4) * 9.81
HOVER_U = math.sqrt(WEIGHT_N / 6 / 8.54858e-6) / 1100.0


class FakeAutopilot(threading.Thread):
    """A PX4-like autopilot on UDP: streams at the intervals asked for, except `refuse`d ones."""

    def __init__(self, port, armed=True, refuse=(), rate_cap_hz=None, thrust_scale=1.0, ardupilot=False):
        super().__init__(daemon=True)
        self.mav = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=1, source_component=1, dialect="common"
        )
        self.armed = armed
        self.refuse = set(refuse)
        self.rate_cap_hz = rate_cap_hz
        self.u = HOVER_U * math.sqrt(thrust_scale)
        self.ardupilot = ardupilot
        if ardupilot:  # ArduPilot has no ACTUATOR_OUTPUT_STATUS or ESC_STATUS stream
            self.refuse |= {375, 291}
        self.intervals = {31: 1 / 50.0}  # message id -> s; PX4 Onboard sends attitude by default
        self.stop = threading.Event()
        self.requests = []

    def interval_asked(self, msg_id, interval_us):
        self.requests.append(msg_id)
        if msg_id in self.refuse:
            return mavutil.mavlink.MAV_RESULT_DENIED
        if interval_us < 0:
            self.intervals.pop(msg_id, None)
        elif interval_us > 0:
            interval = interval_us / 1e6
            if self.rate_cap_hz:
                interval = max(interval, 1.0 / self.rate_cap_hz)
            self.intervals[msg_id] = interval
        return mavutil.mavlink.MAV_RESULT_ACCEPTED

    def send(self, msg_id, t):
        boot_ms = int(t * 1000)
        if msg_id == 31:
            self.mav.mav.attitude_quaternion_send(boot_ms, 1, 0, 0, 0, 0.0, 0.0, 0.0, (0, 0, 0, 0))
        elif msg_id == 375:
            # PX4 sends each output's pulse in µs (the paper vehicle: linear in rotor speed).
            out = [1000.0 + 1000.0 * (self.u if self.armed else 0.0)] * 6 + [0.0] * 26
            self.mav.mav.actuator_output_status_send(int(t * 1e6), 6, out)
        elif msg_id == 36:
            pwm = [round(1000 + 1000 * (self.u if self.armed else 0.0))] * 6 + [0, 0]
            self.mav.mav.servo_output_raw_send(int(t * 1e6) & 0xFFFFFFFF, 0, *pwm)

    def run(self):
        t0 = time.monotonic()
        next_hb = t0
        due = {}
        while not self.stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                base = mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0
                kind = mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA if self.ardupilot else mavutil.mavlink.MAV_AUTOPILOT_PX4
                self.mav.mav.heartbeat_send(
                    mavutil.mavlink.MAV_TYPE_HEXAROTOR, kind, base, 0,
                    mavutil.mavlink.MAV_STATE_ACTIVE,
                )
                next_hb += 1.0
            for msg_id, interval in list(self.intervals.items()):
                at = due.get(msg_id, now)
                if now >= at:
                    # Stamped with its schedule, as an autopilot stamps a sample with its own clock;
                    # this thread's scheduling delays only the sending.
                    self.send(msg_id, at - t0)
                    due[msg_id] = at + interval
            while True:
                m = self.mav.recv_match(blocking=False)
                if m is None:
                    break
                if m.get_type() == "COMMAND_LONG" and m.command == 511:
                    result = self.interval_asked(int(m.param1), m.param2)
                    self.mav.mav.command_ack_send(511, result, 0, 0, m.get_srcSystem(), m.get_srcComponent())
            time.sleep(0.0005)


def write_with_retries(packets, port, servo, address, value, tries=5):
    """Set-up, not the thing under test: on a loaded machine the SDK's 34 ms reply timeout can
    expire (-3001) before the mock's process is scheduled; a register write is idempotent."""
    for _ in range(tries):
        result, error = packets.write1ByteTxRx(port, servo, address, value)
        if result == 0:
            break
    return result, error


@pytest.fixture
def mockbus(tmp_path):
    yield from start_mockbus(tmp_path)


def start_mockbus(tmp_path, *extra):
    """dxl-mockbus with every servo's Return Delay Time set to 0 except those listed later."""
    link = tmp_path / "dxl"
    proc = subprocess.Popen(
        [BIN_DIR / "dxl-mockbus", "--link", str(link), "--ids", ",".join(map(str, SERVO_IDS)), *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    assert proc.stdout.readline().strip() == "ready"

    def set_return_delay(ids, value):
        port = PortHandler(str(link))
        assert port.openPort() and port.setBaudRate(1_000_000)
        packets = PacketHandler(2.0)
        for servo in ids:
            result, error = write_with_retries(packets, port, servo, RETURN_DELAY_TIME, value)
            # The Alert bit (0x80) says a hardware error stands, not that the write failed.
            assert (result, error & 0x7F) == (0, 0), servo
        port.closePort()

    set_return_delay(SERVO_IDS, 0)
    yield link, set_return_delay
    proc.terminate()
    proc.wait(timeout=5)


def doctor(*args):
    start = time.monotonic()
    done = subprocess.run([BIN_DIR / "aadc", "doctor", *map(str, args)], capture_output=True, text=True, timeout=30)
    return done, time.monotonic() - start


def problems(out):
    return [line for line in out.splitlines() if line.startswith("PROBLEM")]


def run_against(autopilot, link, port, *extra):
    autopilot.start()
    try:
        return doctor("--mavlink", f"udpin:127.0.0.1:{port}", "--servo", link, *extra)
    finally:
        autopilot.stop.set()
        autopilot.join()


def test_a_healthy_vehicle_is_ready(mockbus):
    link, _ = mockbus
    port = free_udp_port()
    ap = FakeAutopilot(port)
    done, took = run_against(ap, link, port)
    assert done.returncode == 0, done.stdout + done.stderr
    assert done.stdout.rstrip().endswith("READY: nothing found that stops a flight."), done.stdout
    assert "ok      torque source" in done.stdout
    assert 375 in ap.requests, "the doctor must ask for the torque source's stream"
    assert took < 5.0, took


def test_ardupilot_with_the_deploy_configuration_is_ready_on_servo_output_raw(mockbus):
    link, _ = mockbus
    port = free_udp_port()
    ap = FakeAutopilot(port, ardupilot=True)
    done, took = run_against(ap, link, port, "--config", ROOT / "deploy" / "ardupilot.toml")
    assert done.returncode == 0, done.stdout + done.stderr
    assert "(ArduPilot), armed" in done.stdout and "SERVO_OUTPUT_RAW at" in done.stdout, done.stdout
    assert "ok      torque source" in done.stdout, done.stdout
    assert 36 in ap.requests and 375 not in ap.requests
    # This autopilot sends no EXTENDED_SYS_STATE though asked: a note, not a refusal.
    assert 245 in ap.requests
    assert "note    landed state: the autopilot sent no landed state" in done.stdout, done.stdout
    assert took < 5.0, took


def test_ardupilot_asked_for_actuator_output_status_suggests_servo_output_raw(mockbus):
    link, _ = mockbus
    port = free_udp_port()
    done, _ = run_against(FakeAutopilot(port, ardupilot=True), link, port, "--config", ROOT / "deploy" / "px4.toml")
    assert done.returncode != 0
    assert 'set mavlink.torque_source = "servo_output_raw"' in done.stdout, done.stdout


def test_a_stream_the_autopilot_will_not_send_is_named(mockbus):
    link, _ = mockbus
    port = free_udp_port()
    done, took = run_against(FakeAutopilot(port, refuse=[375]), link, port)
    assert done.returncode != 0
    p = problems(done.stdout)
    assert len(p) == 1 and "ACTUATOR_OUTPUT_STATUS" in p[0] and "refused" in p[0], done.stdout
    assert took < 5.0, took


def test_a_stream_below_its_rate_is_named(mockbus):
    link, _ = mockbus
    port = free_udp_port()
    done, took = run_against(FakeAutopilot(port, rate_cap_hz=50), link, port)
    assert done.returncode != 0
    p = problems(done.stdout)
    assert len(p) == 2 and all("asks for 100" in line for line in p), done.stdout
    assert took < 5.0, took


def test_motor_outputs_that_do_not_hold_the_weight_are_named(mockbus):
    link, _ = mockbus
    port = free_udp_port()
    done, _ = run_against(FakeAutopilot(port, thrust_scale=1.6), link, port)
    p = problems(done.stdout)
    assert len(p) == 1 and "torque source" in p[0] and "weighs" in p[0], done.stdout


def test_on_the_ground_the_thrust_check_is_skipped_not_failed(mockbus):
    link, _ = mockbus
    port = free_udp_port()
    done, _ = run_against(FakeAutopilot(port, armed=False), link, port)
    assert done.returncode == 0, done.stdout
    assert "skipped torque source" in done.stdout


def test_a_servo_with_its_default_return_delay_is_named(mockbus):
    link, set_return_delay = mockbus
    set_return_delay([13], 250)
    port = free_udp_port()
    done, took = run_against(FakeAutopilot(port), link, port)
    assert done.returncode != 0
    p = problems(done.stdout)
    assert len(p) == 1 and p[0].startswith("PROBLEM servo 13") and "500 µs" in p[0], done.stdout
    assert took < 5.0, took


def test_servo_errors_are_judged_by_the_daemons_rule_on_servos_that_refuse_undefined_reads(tmp_path):
    """An overload is a problem with its fix; an input-voltage alarm a note (the swing runs);
    servos that refuse reads across the control table's gaps are still read."""
    faults = tmp_path / "faults.toml"
    faults.write_text(
        '[[fault]]\nat_s = 0.0\nkind = "strict_reads"\n'
        '[[fault]]\nat_s = 0.0\nids = [12]\nkind = "input_voltage"\n'
        '[[fault]]\nat_s = 0.0\nids = [13]\nkind = "overload"\n'
    )
    bus = start_mockbus(tmp_path, "--faults", str(faults))
    link, _ = next(bus)
    port = free_udp_port()
    done, took = run_against(FakeAutopilot(port), link, port)
    next(bus, None)
    assert done.returncode != 0
    p = problems(done.stdout)
    assert len(p) == 1 and p[0].startswith("PROBLEM servo 13") and "overload" in p[0], done.stdout
    assert "aadc servo reboot 13" in done.stdout, done.stdout
    note = [line for line in done.stdout.splitlines() if "servo 12" in line]
    assert note and "input voltage" in note[0] and "swing will run" in note[0], done.stdout
    assert "battery" in done.stdout, done.stdout
    assert took < 5.0, took


def test_no_autopilot_and_no_servos(tmp_path):
    port = free_udp_port()
    done, took = doctor("--mavlink", f"udpin:127.0.0.1:{port}", "--servo", tmp_path / "nothing")
    assert done.returncode != 0
    assert "no heartbeat" in done.stdout and "fix:" in done.stdout, done.stdout
    assert "PROBLEM servo bus: cannot open" in done.stdout, done.stdout
    assert took < 5.0, took


def test_a_port_held_by_the_running_daemon_says_stop_it(tmp_path):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as held:
        held.bind(("127.0.0.1", 0))
        port = held.getsockname()[1]
        done, took = doctor("--mavlink", f"udpin:127.0.0.1:{port}", "--servo", tmp_path / "nothing")
    assert done.returncode != 0
    link = [line for line in problems(done.stdout) if "autopilot link" in line]
    assert len(link) == 1 and "cannot open" in link[0], done.stdout
    assert "systemctl stop aadc" in done.stdout, done.stdout
    assert took < 5.0, took


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-q"]))
