#!/usr/bin/env python3
"""Latency of `aadc run` from an ATTITUDE_QUATERNION datagram arriving at its socket to the Sync
Write of the goals leaving on its servo port, at 200 Hz (cycle, attitude and motor outputs).

The times are the daemon's own system calls, from strace (`-ttt`, attached once the daemon
runs): the recvfrom/recvmsg/recvmmsg that returns the datagram, the write() whose bytes start with a
Sync Write (instruction 0x83). Each sample counts once, up to the first Sync Write after it: a
sample that comes just after a cycle and waits for the next one shows as a long latency.
strace slows every system call down, so the figures are pessimistic.

Two autopilots:
- `sitl`: `aadc-sitl` flying sim2 in real time, its servo bus on a pty;
- `pymavlink`: a pymavlink peer streaming a level hover, the servos on `dxl-mockbus` (pty).

Before strace attaches, the daemon's CPU time over `--cpu-seconds` comes from /proc (strace
would inflate it). Each latency over 1 ms is put down to one of two causes by the daemon's
waits (`poll`, also traced): `waited` if the daemon went back to sleep between the sample
and the Sync Write (the design held the sample), `off-CPU` if it did not (it was preempted or
runnable behind other work: the machine's doing). `--sched fifo` runs the daemon under
`chrt -f 50` (SCHED_FIFO, as `deploy/aadc.service` does), `--sched nice` under `nice -n -10`,
to tell preemption from design on a shared machine (both need root). The peer (aadc-sitl,
dxl-mockbus and this script's pymavlink autopilot) and strace run under the same policy: a
real autopilot and its servos are not starved by other builds, and a traced daemon waits for
strace at every call.

Counts that do not depend on the machine's load, over the same CPU window: the loop's
wake-ups (voluntary context switches of the daemon's loop thread, /proc) and the log writer
thread's, per second. `--syscalls` replaces the latency trace by `strace -c -f` over
`--seconds` and prints the daemon's system calls per second, by call.

    MAVLINK20=1 python3 benches/sample_to_sync_write.py [--autopilot sitl|pymavlink|both]
        [--bin-dir target/release] [--seconds 20] [--sched normal|nice|fifo] [--syscalls]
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

sys.path.insert(0, str(ROOT / "benches"))

import daemon_200hz  # noqa: E402
from daemon_peers import free_udp_port  # noqa: E402
from proc_sample import cpu_s, loop_task, status_kb  # noqa: E402
from pymavlink import mavutil  # noqa: E402

LINE = re.compile(r'^(?:\[pid\s+)?(\d+)\]?\s+(\d+\.\d+) (\w+)\((\d+), "((?:[^"\\]|\\.)*)"')
# recvmmsg: each datagram's bytes are an iov_base string.
BATCH = re.compile(r'^(?:\[pid\s+)?(\d+)\]?\s+(\d+\.\d+) recvmmsg\(\d+, \[(.*)\], \d+, [^)]*\) = [1-9]')
IOV = re.compile(r'iov_base="((?:[^"\\]|\\.)*)"')
# The loop's sleep: `poll` on its own thread, or `epoll_wait` in a build whose loop sleeps
# in tokio's reactor (the other threads' waits do not return while the daemon runs).
WAIT = re.compile(r"^(?:\[pid\s+)?(\d+)\]?\s+(\d+\.\d+) (?:epoll_wait|epoll_pwait|poll|ppoll)\(")
SCHED = {"normal": [], "nice": ["nice", "-n", "-10"], "fifo": ["chrt", "-f", "50"]}
SLOW_S = 1e-3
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
    """Per sample, (seconds from its arrival to the next Sync Write, whether the daemon went
    back to sleep in between)."""
    pending, out = [], []
    for line in Path(trace_path).read_text(errors="replace").splitlines():
        if WAIT.match(line):
            for p in pending:
                p[1] = True
            continue
        b = BATCH.match(line)
        if b:
            if any(is_attitude(unescape(d)) for d in IOV.findall(b.group(3))):
                pending.append([float(b.group(2)), False])
            continue
        m = LINE.match(line)
        if not m:
            continue
        t, call, data = float(m.group(2)), m.group(3), unescape(m.group(5))
        if call in ("recvfrom", "recvmsg", "recv") and is_attitude(data):
            pending.append([t, False])
        elif call == "write" and is_sync_write(data):
            out.extend((t - a, slept) for a, slept in pending)
            pending = []
    return out


def percentile(values, p):
    v = sorted(values)
    return v[min(len(v) - 1, int(round(p * (len(v) - 1))))]


def start_daemon(opts, tmp, port, link, mavlink=""):
    (tmp / "aadc.toml").write_text(daemon_200hz.config("enable_at_start = true\n", mavlink))
    stderr = tmp / "daemon.err"
    run = subprocess.Popen(
        SCHED[opts.sched] + [
            str(opts.bins / "aadc"), "run", "--config", str(tmp / "aadc.toml"), "--log-dir",
            str(tmp / "logs"), "--mavlink", f"udpin:127.0.0.1:{port}", "--servo", str(link)],
        stderr=stderr.open("w"),
    )
    end = time.monotonic() + 30
    while "aadc run: ready" not in stderr.read_text():
        if run.poll() is not None or time.monotonic() > end:
            raise SystemExit(f"the daemon did not start:\n{stderr.read_text()}")
        time.sleep(0.05)
    return run


def trace(pid, path, sched, count):
    """strace the daemon until terminated: its receives, writes and waits with their times, or
    with `count` every system call counted (`strace -c`)."""
    what = (["-c"] if count else
            ["-ttt", "-x", "-s", "16", "-e",
             "trace=recvfrom,recvmsg,recvmmsg,recv,write,epoll_wait,epoll_pwait,poll,ppoll"])
    return subprocess.Popen(
        SCHED[sched] + ["strace", "-f"] + what + ["-o", str(path), "-p", str(pid)],
        stderr=subprocess.DEVNULL,
    )


def syscalls_per_s(path, seconds):
    """`strace -c` output as [(call, calls per second)], most first, and the total."""
    rows = []
    for line in Path(path).read_text().splitlines():
        f = line.split()
        if len(f) >= 5 and f[-1] not in ("syscall", "total") and f[3].isdigit():
            rows.append((f[-1], int(f[3]) / seconds))
    rows.sort(key=lambda r: -r[1])
    return rows, sum(n for _, n in rows)


def voluntary_switches(pid):
    """Voluntary context switches so far: (the loop thread's, the other threads')."""
    counts = {int(t.name): status_kb(pid, "voluntary_ctxt_switches", t.name)
              for t in Path(f"/proc/{pid}/task").iterdir()}
    main = counts.pop(loop_task(pid), 0)
    return main, sum(counts.values())


class Phases:
    """Warm-up (3 s), CPU measured from /proc (`cpu_seconds`), then strace (`seconds`)."""

    def __init__(self, opts, pid, tmp):
        self.opts, self.pid, self.tmp = opts, pid, tmp
        self.t0 = time.monotonic()
        self.cpu_from = self.t0 + 3.0
        self.trace_from = self.cpu_from + opts.cpu_seconds
        self.end = self.trace_from + opts.seconds
        self.cpu0 = self.cpu = self.strace = self.wakeups = None

    def step(self, now):
        """Moves on to the phase `now` is in; false once over."""
        if self.cpu0 is None and now >= self.cpu_from:
            self.cpu0 = (cpu_s(self.pid), voluntary_switches(self.pid), now)
        if self.strace is None and now >= self.trace_from:
            c0, (m0, o0), w0 = self.cpu0
            (m1, o1), wall = voluntary_switches(self.pid), now - w0
            self.cpu = 100 * (cpu_s(self.pid) - c0) / wall
            self.wakeups = ((m1 - m0) / wall, (o1 - o0) / wall)
            self.strace = trace(self.pid, self.tmp / "strace.txt", self.opts.sched,
                                self.opts.syscalls)
        return now < self.end

    def stop(self):
        if self.strace is not None and self.strace.poll() is None:
            self.strace.terminate()
            self.strace.wait(timeout=10)


def against_sitl(opts, tmp):
    onboard, gcs_port = free_udp_port(), free_udp_port()
    link = tmp / "arm"
    sitl = subprocess.Popen(
        SCHED[opts.sched] + [str(opts.bins / "aadc-sitl"), "--scenario", "sim2", "--speed", "1",
         "--autopilot", f"udpout:127.0.0.1:{onboard}", "--gcs", f"udpin:127.0.0.1:{gcs_port}",
         "--servo-link", str(link)],
        stdout=subprocess.PIPE, stderr=(tmp / "sitl.err").open("w"), text=True,
    )
    run = phases = None
    try:
        assert sitl.stdout.readline().strip() == "ready", (tmp / "sitl.err").read_text()
        run = start_daemon(opts, tmp, onboard, link)
        phases = Phases(opts, run.pid, tmp)  # streams requested, swinging after the warm-up
        while phases.step(time.monotonic()):
            assert sitl.poll() is None, "the SITL's flight ended: use fewer --seconds"
            time.sleep(0.05)
    finally:
        if phases is not None:
            phases.stop()
        for p in (run, sitl):
            if p is not None and p.poll() is None:
                p.terminate()
                p.wait(timeout=10)
    return phases


def against_pymavlink(opts, tmp):
    link = tmp / "ttyDXL"
    bus = subprocess.Popen(SCHED[opts.sched] + [str(opts.bins / "dxl-mockbus"), "--link",
                                                str(link)],
                           stdout=subprocess.PIPE, text=True)
    run = phases = None
    try:
        assert bus.stdout.readline().strip() == "ready"
        port = free_udp_port()
        run = start_daemon(opts, tmp, port, link, 'torque_source = "servo_output_raw"\n')
        mav = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=42,
                                         source_component=1, dialect="ardupilotmega")
        phases = Phases(opts, run.pid, tmp)
        t0 = phases.t0
        next_hb = next_data = t0
        while phases.step(time.monotonic()):
            now = time.monotonic()
            if now >= next_hb:
                next_hb += 1.0
                mav.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_HEXAROTOR,
                                       mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                       mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 0,
                                       mavutil.mavlink.MAV_STATE_ACTIVE)
            if now >= next_data:
                # A steady clock that drops the samples it was late for, as an autopilot's
                # streams do, rather than sending them in a burst: PX4's rule, the next one
                # an interval on, or an interval after this one if it is half an interval late.
                late = now - next_data >= 0.0025
                next_data = (now if late else next_data) + 0.005
                ms = int((now - t0) * 1000) + 1000
                mav.mav.attitude_quaternion_send(ms, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                                 repr_offset_q=[0, 0, 0, 0])
                mav.mav.servo_output_raw_send(ms * 1000, 0, *([1770] * 6), 0, 0)
            while mav.recv_msg() is not None:
                pass
            time.sleep(max(0.0, min(next_data, next_hb) - time.monotonic()))
    finally:
        if phases is not None:
            phases.stop()
        for p in (run, bus):
            if p is not None and p.poll() is None:
                p.terminate()
                p.wait(timeout=10)
    return phases


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--autopilot", choices=["sitl", "pymavlink", "both"], default="both")
    ap.add_argument("--bin-dir", default=str(ROOT / "target" / "release"))
    ap.add_argument("--seconds", type=float, default=20.0, help="traced time")
    ap.add_argument("--cpu-seconds", type=float, default=10.0, help="CPU measured before")
    ap.add_argument("--sched", choices=sorted(SCHED), default="normal",
                    help="run the daemon under chrt -f 50 (fifo) or nice -n -10 (nice)")
    ap.add_argument("--syscalls", action="store_true",
                    help="count the system calls (strace -c) instead of tracing the latency")
    opts = ap.parse_args()
    opts.bins = Path(opts.bin_dir)
    if opts.sched == "fifo":
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
    elif opts.sched == "nice":
        os.nice(-10)
    kinds = ["sitl", "pymavlink"] if opts.autopilot == "both" else [opts.autopilot]
    for kind in kinds:
        tmp = Path(tempfile.mkdtemp(prefix=f"aadc-latency-{kind}-"))
        run = against_sitl if kind == "sitl" else against_pymavlink
        phases = run(opts, tmp)
        cpu, (loop_wakes, other_wakes) = phases.cpu, phases.wakeups
        counts = (f"CPU {cpu:.2f} % of a core and {loop_wakes:.0f} loop wake-ups/s "
                  f"({other_wakes:.0f}/s other threads) before tracing")
        if opts.syscalls:
            rows, total = syscalls_per_s(tmp / "strace.txt", opts.seconds)
            calls = ", ".join(f"{n:.0f} {c}" for c, n in rows if n >= 0.5)
            print(f"{kind} ({opts.sched}): {counts}; {total:.0f} system calls/s: {calls}")
            continue
        lat = latencies(tmp / "strace.txt")
        if len(lat) < 10:
            raise SystemExit(f"{kind}: only {len(lat)} samples followed by a Sync Write ({tmp})")
        ms = [1e3 * x for x, _ in lat]
        slow = [slept for x, slept in lat if x > SLOW_S]
        waited = sum(1 for slept in slow if slept)
        print(f"{kind} ({opts.sched}): {len(ms)} samples, sample to Sync Write median "
              f"{percentile(ms, 0.5):.2f} ms, p90 {percentile(ms, 0.9):.2f} ms, p99 "
              f"{percentile(ms, 0.99):.2f} ms, max {max(ms):.2f} ms; {len(slow)} over 1 ms "
              f"({waited} waited, {len(slow) - waited} off-CPU); {counts}; trace in {tmp}")


if __name__ == "__main__":
    main()
