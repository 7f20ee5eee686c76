#!/usr/bin/env python3
"""Latency of `aadc run` from an ATTITUDE_QUATERNION datagram arriving at its socket to the Sync
Write of the goals leaving on its servo port, at 200 Hz (cycle, attitude and motor outputs).

The times are the daemon's own system calls, from strace (`-ttt`, attached once the daemon
runs): the recvfrom/recvmsg that returns the datagram, the write() whose bytes start with a
Sync Write (instruction 0x83). Each sample counts once, up to the first Sync Write after it: a
sample that comes just after a cycle and waits for the next one shows as a long latency.
strace slows every system call down, so the figures are pessimistic.

Two autopilots:
- `sitl`: `aadc-sitl` flying sim2 in real time, its servo bus on a pty;
- `pymavlink`: a pymavlink peer streaming a level hover, the servos on `dxl-mockbus` (pty).

    MAVLINK20=1 python3 benches/sample_to_sync_write.py [--autopilot sitl|pymavlink|both]
        [--bin-dir target/release] [--seconds 20]
"""

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ["MAVLINK20"] = "1"
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "python"))

from daemon_peers import free_udp_port  # noqa: E402
from pymavlink import mavutil  # noqa: E402

CONFIG = """
[daemon]
cycle_hz = 200.0
enable_at_start = true
[mavlink]
attitude_hz = 200.0
actuator_hz = 200.0
{extra}
"""

LINE = re.compile(r'^(?:\[pid\s+)?(\d+)\]?\s+(\d+\.\d+) (\w+)\((\d+), "((?:[^"\\]|\\.)*)"')
HEX = re.compile(r"\\x([0-9a-f]{2})")


def unescape(text):
    """strace -x string: every byte as \\xNN."""
    return bytes(int(h, 16) for h in HEX.findall(text))


def is_attitude(frame):
    # MAVLink 2: 0xFD, len, incompat, compat, seq, sys, comp, msgid (3 bytes, little endian).
    return len(frame) >= 10 and frame[0] == 0xFD and frame[7:10] == bytes([31, 0, 0])


def is_sync_write(data):
    # Protocol 2.0: FF FF FD 00, ID, LEN (2 bytes), INST.
    return len(data) >= 8 and data[:4] == b"\xff\xff\xfd\x00" and data[7] == 0x83


def latencies(trace_path):
    """Per sample, seconds from its arrival to the next Sync Write."""
    pending, out = [], []
    for line in Path(trace_path).read_text(errors="replace").splitlines():
        m = LINE.match(line)
        if not m:
            continue
        t, call, data = float(m.group(2)), m.group(3), unescape(m.group(5))
        if call in ("recvfrom", "recvmsg", "recv") and is_attitude(data):
            pending.append(t)
        elif call == "write" and is_sync_write(data):
            out.extend(t - a for a in pending)
            pending = []
    return out


def percentile(values, p):
    v = sorted(values)
    return v[min(len(v) - 1, int(round(p * (len(v) - 1))))]


def start_daemon(bins, tmp, port, link, extra=""):
    (tmp / "aadc.toml").write_text(CONFIG.format(extra=extra))
    stderr = tmp / "daemon.err"
    run = subprocess.Popen(
        [str(bins / "aadc"), "run", "--config", str(tmp / "aadc.toml"), "--log-dir",
         str(tmp / "logs"), "--mavlink", f"udpin:127.0.0.1:{port}", "--servo", str(link)],
        stderr=stderr.open("w"),
    )
    end = time.monotonic() + 30
    while "aadc run: ready" not in stderr.read_text():
        if run.poll() is not None or time.monotonic() > end:
            raise SystemExit(f"the daemon did not start:\n{stderr.read_text()}")
        time.sleep(0.05)
    return run


def trace(pid, seconds, path):
    """strace the daemon's receives and writes for `seconds`."""
    st = subprocess.Popen(
        ["strace", "-f", "-ttt", "-x", "-s", "16", "-e", "trace=recvfrom,recvmsg,recv,write",
         "-o", str(path), "-p", str(pid)],
        stderr=subprocess.DEVNULL,
    )
    return st


def against_sitl(bins, seconds, tmp):
    onboard, gcs_port = free_udp_port(), free_udp_port()
    link = tmp / "arm"
    sitl = subprocess.Popen(
        [str(bins / "aadc-sitl"), "--scenario", "sim2", "--speed", "1",
         "--autopilot", f"udpout:127.0.0.1:{onboard}", "--gcs", f"udpin:127.0.0.1:{gcs_port}",
         "--servo-link", str(link)],
        stdout=subprocess.PIPE, stderr=(tmp / "sitl.err").open("w"), text=True,
    )
    run = st = None
    try:
        assert sitl.stdout.readline().strip() == "ready", (tmp / "sitl.err").read_text()
        run = start_daemon(bins, tmp, onboard, link)
        time.sleep(3.0)  # streams requested, swinging
        st = trace(run.pid, seconds, tmp / "strace.txt")
        time.sleep(seconds)
    finally:
        for p in (st, run, sitl):
            if p is not None and p.poll() is None:
                p.terminate()
                p.wait(timeout=10)
    return latencies(tmp / "strace.txt")


def against_pymavlink(bins, seconds, tmp):
    link = tmp / "ttyDXL"
    bus = subprocess.Popen([str(bins / "dxl-mockbus"), "--link", str(link)], stdout=subprocess.PIPE,
                           text=True)
    run = st = None
    try:
        assert bus.stdout.readline().strip() == "ready"
        port = free_udp_port()
        run = start_daemon(bins, tmp, port, link, 'torque_source = "servo_output_raw"')
        mav = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=42,
                                         source_component=1, dialect="ardupilotmega")
        t0 = time.monotonic()
        next_hb = next_data = t0
        traced_at = t0 + 3.0
        while time.monotonic() < traced_at + seconds:
            now = time.monotonic()
            if st is None and now >= traced_at:
                st = trace(run.pid, seconds, tmp / "strace.txt")
            if now >= next_hb:
                next_hb += 1.0
                mav.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_HEXAROTOR,
                                       mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                       mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 0,
                                       mavutil.mavlink.MAV_STATE_ACTIVE)
            if now >= next_data:
                next_data += 0.005
                ms = int((now - t0) * 1000) + 1000
                mav.mav.attitude_quaternion_send(ms, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                                 repr_offset_q=[0, 0, 0, 0])
                mav.mav.servo_output_raw_send(ms * 1000, 0, *([1770] * 6), 0, 0)
            while mav.recv_msg() is not None:
                pass
            time.sleep(max(0.0, min(next_data, next_hb) - time.monotonic()))
    finally:
        for p in (st, run, bus):
            if p is not None and p.poll() is None:
                p.terminate()
                p.wait(timeout=10)
    return latencies(tmp / "strace.txt")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--autopilot", choices=["sitl", "pymavlink", "both"], default="both")
    ap.add_argument("--bin-dir", default=str(ROOT / "target" / "release"))
    ap.add_argument("--seconds", type=float, default=20.0)
    args = ap.parse_args()
    bins = Path(args.bin_dir)
    kinds = ["sitl", "pymavlink"] if args.autopilot == "both" else [args.autopilot]
    for kind in kinds:
        tmp = Path(tempfile.mkdtemp(prefix=f"aadc-latency-{kind}-"))
        run = against_sitl if kind == "sitl" else against_pymavlink
        lat = run(bins, args.seconds, tmp)
        if len(lat) < 10:
            raise SystemExit(f"{kind}: only {len(lat)} samples followed by a Sync Write ({tmp})")
        ms = [1e3 * x for x in lat]
        print(f"{kind}: {len(ms)} samples, sample to Sync Write median {percentile(ms, 0.5):.2f} ms, "
              f"p90 {percentile(ms, 0.9):.2f} ms, p99 {percentile(ms, 0.99):.2f} ms, "
              f"max {max(ms):.2f} ms")


if __name__ == "__main__":
    main()
