"""Peers for the `aadc run` tests: a pymavlink autopilot and a daemon with `dxl-mockbus`."""

import contextlib
import os
import subprocess
import time

os.environ["MAVLINK20"] = "1"  # before pymavlink is imported: rust-mavlink drops MAVLink 1

from pymavlink import mavutil
from testbed import BIN_DIR, free_udp_port

AP_SYSID = 42
DAEMON_COMP = 191
HOVER_PWM = 1770  # equal outputs: no propeller torque

# The mock bus is a separate process on a shared, busy test machine: give its replies more
# time than a real bus needs (the daemon's fault detection still works on silence).
BASE_CONFIG = """
[servos]
read_timeout_ms = 50

[mavlink]
torque_source = "servo_output_raw"
attitude_hz = 50.0
actuator_hz = 50.0
"""


def daemon_params():
    """The daemon's MAVLink parameters as `aadc config --params` prints its table, in list
    order: name -> (min, max)."""
    out = subprocess.run(
        [str(BIN_DIR / "aadc"), "config", "--params"], check=True, capture_output=True, text=True
    ).stdout
    table = {}
    for line in out.splitlines():
        name, lo, hi = line.split()[:3]
        table[name] = (float(lo), float(hi))
    return table


class Autopilot:
    """The ArduPilot-like peer: streams heartbeat, attitude and PWM outputs, collects replies."""

    def __init__(self, port, url=None, signing_key=None):
        """Sends to the daemon's `udpin:` port, or uses the pymavlink connection `url`; signs
        what it sends with `signing_key` when given."""
        self.port = port
        self.mav = mavutil.mavlink_connection(
            url or f"udpout:127.0.0.1:{port}", source_system=AP_SYSID, source_component=1, dialect="ardupilotmega"
        )
        if signing_key is not None:
            self.mav.setup_signing(signing_key, sign_outgoing=True)
        self.streaming = True
        self.armed = True
        # The landed state sent with each heartbeat (EXTENDED_SYS_STATE); None sends none.
        self.landed_state = None
        self.pwm = [HOVER_PWM] * 6  # the six motor outputs, µs
        self.t0 = time.monotonic()
        self.next_hb = 0.0
        self.next_data = 0.0
        self.received = []

    def ms(self):
        return int((time.monotonic() - self.t0) * 1000) + 1000

    def send_due(self):
        now = time.monotonic()
        m = self.mav.mav
        if now >= self.next_hb:
            self.next_hb = now + 1.0
            mode = mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0
            m.heartbeat_send(
                mavutil.mavlink.MAV_TYPE_HEXAROTOR,
                mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                mode,
                0,
                mavutil.mavlink.MAV_STATE_ACTIVE,
            )
            if self.landed_state is not None:
                m.extended_sys_state_send(mavutil.mavlink.MAV_VTOL_STATE_UNDEFINED, self.landed_state)
        if self.streaming and now >= self.next_data:
            self.next_data = now + 0.02
            t = self.ms()
            m.attitude_quaternion_send(t, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, repr_offset_q=[0, 0, 0, 0])
            m.servo_output_raw_send(t * 1000, 0, *self.pwm, 0, 0)

    def pump(self, seconds, until=None):
        """Runs the peer for up to `seconds`; returns the first message satisfying `until`."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.send_due()
            msg = self.mav.recv_match(blocking=True, timeout=0.005)
            if msg is None or msg.get_type() == "BAD_DATA":
                continue
            self.received.append((time.monotonic(), msg))
            if until is not None and until(msg):
                return msg
        return None

    def from_daemon(self, msg, kind):
        return msg.get_type() == kind and msg.get_srcComponent() == DAEMON_COMP


def signing_lines(tmp_path, key):
    """The `[mavlink]` line that has the daemon sign with `key` (written to a file in tmp_path);
    none for no key."""
    if key is None:
        return ""
    key_file = tmp_path / "signing.key"
    key_file.write_text(key.hex() + "\n")
    return f'signing_key_file = "{key_file}"\n'


def start_mockbus(link, args=()):
    """`dxl-mockbus` on the pty link `link` with extra `args`, once it is ready; its stdin is a
    pipe (for `--faults-stdin`)."""
    bus = subprocess.Popen(
        [str(BIN_DIR / "dxl-mockbus"), "--link", str(link), *args],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )
    assert bus.stdout.readline().strip() == "ready"
    return bus


@contextlib.contextmanager
def start_daemon(tmp_path, mavlink_lines="", buses=None, mavlink_url=None, bus_args=()):
    """dxl-mockbus and `aadc run` with BASE_CONFIG plus `mavlink_lines` (keys of its [mavlink]
    table); yields
    (UDP port the daemon listens on, log dir, daemon process). The mock bus process is
    appended to `buses` (a list) when given, and whatever the caller appends there is
    stopped at the end too. `mavlink_url` replaces the daemon's `udpin:` link; `bus_args`
    go to dxl-mockbus."""
    link = tmp_path / "ttyDXL"
    buses = [] if buses is None else buses
    procs = []
    try:
        buses.append(start_mockbus(link, bus_args))
        config = tmp_path / "aadc.toml"
        config.write_text(BASE_CONFIG + mavlink_lines)
        port = free_udp_port()
        logs = tmp_path / "logs"
        stderr = tmp_path / "aadc-run.stderr"
        run = subprocess.Popen(
            [
                str(BIN_DIR / "aadc"), "run", "--config", str(config), "--log-dir", str(logs),
                "--mavlink", mavlink_url or f"udpin:127.0.0.1:{port}", "--servo", str(link),
            ],
            stderr=stderr.open("w"),
        )
        procs.append(run)
        deadline = time.monotonic() + 30
        while "aadc run: ready" not in stderr.read_text():
            assert run.poll() is None, f"aadc run exited before it was ready:\n{stderr.read_text()}"
            assert time.monotonic() < deadline, "aadc run not ready in 30 s"
            time.sleep(0.05)
        yield port, logs, run
    finally:
        for p in reversed(procs + buses):
            if p.poll() is None:
                p.terminate()
                p.wait(timeout=10)
