"""A ground station's parameter workflow against the daemon, with MAVProxy as the ground station
and the judge: `aadc-sitl` hovers (the autopilot), `aadc run` is its companion, and MAVProxy,
typed into on its stdin as a user types (started as a user starts it: `--daemon` and
`--non-interactive` read no input), talks to the autopilot's ground-station link, which
forwards to the daemon. The user's steps are deploy/README's: `set target_component 191`,
`param fetch`, `param show`, `param set`, `param save` and `param load`.

Each value MAVProxy shows or sets is checked against an independent reading: the daemon's
configuration as the test wrote it, and pymavlink asking the daemon itself on its own port,
past the autopilot and MAVProxy.

MAVProxy's `param fetch` tries MAVLink FTP (`@PARAM/param.pck`) first; a daemon that did not
answer it would keep MAVProxy waiting out its FTP request's retries (11.3 s measured) before it
asks with PARAM_REQUEST_LIST, so the fetch's time is asserted."""

import math
import os
import queue
import re
import struct
import subprocess
import sys
import threading
import time
import tomllib

import pytest
from daemon_peers import DAEMON_COMP, daemon_params, mavutil
from testbed import BIN_DIR, free_udp_port, mavproxy

SCENARIO = """
name = "gcs-hover"
duration_s = 600.0
settle_s = 0.0
load_kg = 0.4
"""
# Values away from the defaults, so that a parameter that does not start from its key shows.
# The servo pty is served by another process on a shared machine: as test_e2e_sim2.py.
CONFIG = """
[servos]
read_timeout_ms = 100
[observer]
bandwidth_rad_s = [9.0, 7.5, 2.5]
[solver]
w1 = [2.5, 2.5, 2.5]
w2 = [0.75, 0.75, 0.75, 0.75]
d_s_m = 0.05
[arm]
payload_kg = 0.3
"""


def configured_values():
    """Each parameter's starting value, from CONFIG by the keys the README names for it."""
    c = tomllib.loads(CONFIG)
    w = c["observer"]["bandwidth_rad_s"]
    return {
        "AADC_ENABLE": 0.0,  # daemon.enable_at_start is false by default
        "AADC_ESO_W_R": w[0], "AADC_ESO_W_P": w[1], "AADC_ESO_W_Y": w[2],
        "AADC_W1": c["solver"]["w1"][0], "AADC_W2": c["solver"]["w2"][0],
        "AADC_D_S": c["solver"]["d_s_m"], "AADC_LOAD_KG": c["arm"]["payload_kg"],
        "AADC_KF_SCALE": 1.0, "AADC_TAU_OFS_R": 0.0, "AADC_TAU_OFS_P": 0.0,
    }


def real32(value):
    """`value` as a REAL32 parameter carries it."""
    return struct.unpack("<f", struct.pack("<f", value))[0]


def same_real32(a, b):
    """Equal once both are REAL32."""
    return math.isclose(real32(a), real32(b), rel_tol=1e-6, abs_tol=1e-9)


class MavProxy:
    """MAVProxy on a pipe: `type` a command line, then look for what it printed since."""

    def __init__(self, tmp, script, master):
        """MAVProxy's `script` (testbed.mavproxy) with `master` as its link."""
        (tmp / "home").mkdir()
        self.proc = subprocess.Popen(
            [sys.executable, script, f"--master={master}", f"--state-basedir={tmp / 'mavproxy'}"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp,
            # No user's ~/.mavinit.scr; its prints reach the pipe as they happen.
            env={**os.environ, "HOME": str(tmp / "home"), "PYTHONUNBUFFERED": "1"},
        )
        self.lines = queue.Queue()
        self.seen = []  # every line printed so far, in order
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stdout:
            self.lines.put(line.rstrip("\n"))

    def type(self, command):
        """Types `command`; returns the index in `seen` of the first line printed after it."""
        while not self.lines.empty():
            self.seen.append(self.lines.get())
        since = len(self.seen)
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()
        return since

    def printed(self, since, timeout_s):
        """The lines printed from `seen[since]` on, waiting for more for up to `timeout_s`."""
        i, end = since, time.monotonic() + timeout_s
        while True:
            while i < len(self.seen):
                yield self.seen[i]
                i += 1
            try:
                self.seen.append(self.lines.get(timeout=max(0.0, end - time.monotonic())))
            except queue.Empty:
                return

    def wait_for(self, pattern, since, timeout_s=5):
        """The first match of `pattern` in a line printed from `seen[since]` on."""
        for line in self.printed(since, timeout_s):
            if m := re.search(pattern, line):
                return m
        raise AssertionError(
            f"MAVProxy printed no {pattern!r} in {timeout_s} s:\n" + "\n".join(self.seen[since:][-40:])
        )

    def shown(self, pattern, names):
        """`param show PATTERN` as MAVProxy prints it: name -> value, once each of `names` is."""
        since = self.type(f"param show {pattern}")
        values = {}
        for line in self.printed(since, 5):
            if m := re.search(r"(AADC_\w+)\s+(\S+)$", line):
                values[m[1]] = float(m[2])
            if set(names) <= set(values):
                return values
        raise AssertionError(f"param show {pattern} printed {values}, not all of {names}")

    def stop(self):
        self.proc.stdin.close()  # end of input: MAVProxy exits as at a user's Ctrl-D
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


class Peer:
    """pymavlink on the daemon's own port: another ground station, past the autopilot and
    MAVProxy."""

    def __init__(self, port):
        self.mav = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=254, source_component=190, dialect="ardupilotmega"
        )

    def _ask(self, request, until, timeout_s):
        end = time.monotonic() + timeout_s
        next_ask = 0.0
        while time.monotonic() < end:
            if time.monotonic() >= next_ask:
                next_ask = time.monotonic() + 0.5
                self.mav.mav.heartbeat_send(
                    mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
                )
                request()
            m = self.mav.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.1)
            if m is not None and m.get_srcComponent() == DAEMON_COMP and until(m):
                return m
        return None

    def value(self, name):
        """The daemon's value of `name`, asked by name."""
        m = self._ask(
            lambda: self.mav.mav.param_request_read_send(1, DAEMON_COMP, name.encode(), -1),
            lambda m: m.param_id == name,
            5,
        )
        assert m is not None, f"the daemon did not answer PARAM_REQUEST_READ {name}"
        return m.param_value

    def becomes(self, name, value, timeout_s=5):
        """The daemon's value of `name` once it is `value` (a set from MAVProxy goes through
        the autopilot first), or the last one read in `timeout_s`."""
        end = time.monotonic() + timeout_s
        while not same_real32(got := self.value(name), value) and time.monotonic() < end:
            time.sleep(0.1)
        return got

    def listed(self, names):
        """The daemon's answer to PARAM_REQUEST_LIST: name -> value."""
        values = {}

        def take(m):
            values[m.param_id] = m.param_value
            return set(names) <= set(values)

        self._ask(lambda: self.mav.mav.param_request_list_send(1, DAEMON_COMP), take, 5)
        return values


@pytest.fixture(scope="module")
def station(tmp_path_factory):
    """The hovering SITL, the daemon, pymavlink on the daemon's port, and MAVProxy on the
    autopilot's ground-station link that has done the user's first steps: it saw the daemon,
    was pointed at it and fetched its parameters (how long that took is `fetch_s`)."""
    script = mavproxy()  # skips here, before anything is started, where it is not installed
    tmp = tmp_path_factory.mktemp("gcs")
    (tmp / "hover.toml").write_text(SCENARIO)
    (tmp / "aadc.toml").write_text(CONFIG)
    onboard, gcs = free_udp_port(), free_udp_port()
    procs = []
    proxy = None
    try:
        sitl = subprocess.Popen(
            [
                str(BIN_DIR / "aadc-sitl"), "--scenario", str(tmp / "hover.toml"), "--speed", "1",
                "--autopilot", f"udpout:127.0.0.1:{onboard}", "--gcs", f"udpin:127.0.0.1:{gcs}",
                "--servo-link", str(tmp / "arm"),
            ],
            stdout=subprocess.PIPE, stderr=open(tmp / "sitl.err", "w"), text=True,
        )
        procs.append(sitl)
        assert sitl.stdout.readline().strip() == "ready", (tmp / "sitl.err").read_text()
        procs.append(subprocess.Popen(
            [
                str(BIN_DIR / "aadc"), "run", "--config", str(tmp / "aadc.toml"),
                "--mavlink", f"udpin:127.0.0.1:{onboard}", "--servo", str(tmp / "arm"),
                "--log-dir", str(tmp / "log"),
            ],
            stderr=open(tmp / "daemon.err", "w"),
        ))
        proxy = MavProxy(tmp, script, f"udpout:127.0.0.1:{gcs}")
        proxy.wait_for(f"Detected vehicle 1:{DAEMON_COMP} ", 0, 30)
        names = list(daemon_params())
        start = time.monotonic()
        since = proxy.type(f"set target_component {DAEMON_COMP}")
        proxy.type("param fetch")
        proxy.wait_for(f"Received {len(names)} parameters", since, 30)
        fetch_s = time.monotonic() - start
        yield proxy, Peer(onboard), names, fetch_s, tmp
    finally:
        if proxy is not None:
            proxy.stop()
        for p in reversed(procs):
            if p.poll() is None:
                p.terminate()
                p.wait(timeout=10)


def test_param_fetch_gets_every_parameter_with_its_configured_value_at_once(station):
    proxy, peer, names, fetch_s, _ = station
    print(f"MAVProxy's param fetch: {len(names)} parameters in {fetch_s:.2f} s")
    # Measured 0.3 s with the debug build; waiting out the FTP timeouts takes over 10 s.
    assert fetch_s < 5, f"param fetch took {fetch_s:.1f} s: did the daemon answer MAVProxy's FTP request?"
    shown = proxy.shown("AADC*", names)
    assert sorted(shown) == sorted(names), "MAVProxy shows other parameters than the daemon has"
    listed = peer.listed(names)
    expected = configured_values()
    for name in names:
        assert same_real32(shown[name], expected[name]), (name, shown[name], "configured", expected[name])
        assert same_real32(shown[name], listed[name]), (name, shown[name], "pymavlink", listed[name])


def test_param_set_changes_the_daemon_and_an_out_of_range_value_is_refused(station):
    proxy, peer, _, _, _ = station
    # deploy/README's step: the swing goes active (the SITL's vehicle is armed, hovering).
    since = proxy.type("param set AADC_ENABLE 1")
    proxy.wait_for(re.escape("AADC: idle -> active"), since)
    assert peer.becomes("AADC_ENABLE", 1.0) == 1.0
    since = proxy.type("param set AADC_ENABLE 0")
    proxy.wait_for(r"AADC: \w+ -> idle", since)

    proxy.type("param set AADC_LOAD_KG 0.25")  # the payload changed
    assert same_real32(got := peer.becomes("AADC_LOAD_KG", 0.25), 0.25), f"AADC_LOAD_KG {got} after param set 0.25"

    since = proxy.type("param set AADC_LOAD_KG 250")  # grams typed for kilograms
    # The daemon's STATUSTEXT as MAVProxy shows it, then MAVProxy's own verdict once its
    # retries all came back with the unchanged value.
    proxy.wait_for(re.escape("AADC_LOAD_KG 250 out of range [0, 2]"), since)
    proxy.wait_for(re.escape("Failed to set AADC_LOAD_KG to 250 (invalid returned value 0.25)"), since, 10)
    assert same_real32(peer.value("AADC_LOAD_KG"), 0.25)
    assert same_real32(proxy.shown("AADC_LOAD_KG", ["AADC_LOAD_KG"])["AADC_LOAD_KG"], 0.25)


def test_param_save_and_load_bring_the_values_back(station):
    proxy, peer, names, _, tmp = station
    saved = tmp / "aadc.parm"
    since = proxy.type(f"param save {saved}")
    proxy.wait_for(f"Saved {len(names)} parameters to", since)
    rows = dict(line.split() for line in saved.read_text().splitlines())
    assert sorted(rows) == sorted(names)
    for name, value in rows.items():
        assert math.isclose(float(value), peer.value(name), abs_tol=1e-6), (name, value)

    w2 = float(rows["AADC_W2"])
    proxy.type(f"param set AADC_W2 {2 * w2}")  # trying a tuning
    assert same_real32(got := peer.becomes("AADC_W2", 2 * w2), 2 * w2), f"AADC_W2 {got} after param set {2 * w2}"
    since = proxy.type(f"param load {saved}")  # and back
    proxy.wait_for(f"Loaded {len(names)} parameters from .* \\(changed 1\\)", since, 10)
    assert same_real32(peer.value("AADC_W2"), w2)

    # A file with a value the daemon refuses (another vehicle's payload, in grams): the
    # daemon's STATUSTEXT says so and its value stays. MAVProxy's `param load` takes any
    # PARAM_VALUE reply as done ("changed ... to 400") and shows the file's value until the
    # next `param fetch`, which shows the daemon's. (Not 250 as above: MAVProxy does not
    # print a STATUSTEXT again that it printed less than 2 s before.)
    other = tmp / "other.parm"
    other.write_text("AADC_LOAD_KG 400\n")
    before = peer.value("AADC_LOAD_KG")
    since = proxy.type(f"param load {other}")
    proxy.wait_for(re.escape("AADC_LOAD_KG 400 out of range [0, 2]"), since)
    proxy.wait_for("Loaded 1 parameters from", since)
    assert same_real32(peer.value("AADC_LOAD_KG"), before)
    since = proxy.type("param fetch")
    proxy.wait_for(f"Received {len(names)} parameters", since)
    assert same_real32(proxy.shown("AADC_LOAD_KG", ["AADC_LOAD_KG"])["AADC_LOAD_KG"], before)
