#!/usr/bin/env python3
"""Soak test: `aadc run` against `aadc-sitl` in real time for N minutes, swinging all the while.

The SITL flies a long scenario (sine disturbances on roll and pitch and a step every minute,
generated for the requested length) with its servo bus on a pty; a pymavlink ground station
enables the swing (AADC_ENABLE = 1) through the SITL's GCS link. Every `--sample-s` seconds the
daemon's resident memory and CPU time come from /proc; at the end its flight log gives the gaps
between control cycles. It passes when, after the first minute's warm-up, RSS stays flat (grows
by less than `--rss-growth-mb`), the daemon never leaves `active` (no fault, no failsafe) and no
cycle gap exceeds 50 ms; it prints the figures either way and exits 1 on a failure. The daemon
runs with a 100 ms servo reply margin (as the end-to-end test does: the pty is another process
on a shared machine) unless `--config` names another configuration; the share of time its
threads waited for a CPU (schedstat) tells a busy machine from a slow daemon.

    MAVLINK20=1 nice python3 benches/daemon_soak.py --minutes 10 [--bin-dir target/release]
"""

import argparse
import csv
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ["MAVLINK20"] = "1"
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "python"))
sys.path.insert(0, str(ROOT / "benches"))

import proc_sample  # noqa: E402
from daemon_peers import free_udp_port  # noqa: E402
from proc_sample import wait_for  # noqa: E402
from pymavlink import mavutil  # noqa: E402

MAX_CYCLE_GAP_S = 0.05
SETTLE_S = 20.0
# The SITL's servo pty is served by another process on a shared machine: give its replies the
# margin the end-to-end test gives (tests/python/test_e2e_sim2.py), not a real bus's 10 ms; a
# silent servo still faults the daemon.
CONFIG = """
[servos]
read_timeout_ms = 100
"""


def scenario_toml(minutes):
    """A long flight: slow sines on roll and pitch the whole time, a 0.5 N·m roll step for 10 s
    every minute."""
    duration = 60.0 * minutes
    lines = [
        'name = "soak"',
        f"duration_s = {duration}",
        f"settle_s = {SETTLE_S}",
        "load_kg = 0.0",
    ]
    for axis, amp, period in (("roll", 0.6, 23.0), ("pitch", 0.8, 37.0)):
        lines += ["[[disturbance]]", f'axis = "{axis}"', 'kind = "sine"', f"amplitude_nm = {amp}",
                  f"period_s = {period}", "start_s = 0.0", f"end_s = {duration}"]
    for k in range(int(minutes)):
        lines += ["[[disturbance]]", 'axis = "roll"', 'kind = "step"', "amplitude_nm = 0.5",
                  f"start_s = {60.0 * k + 30.0}", f"end_s = {60.0 * k + 40.0}"]
    return "\n".join(lines) + "\n"


def flight_log(path):
    """(t_s, state) of every line of the daemon's flight log: one line per control cycle."""
    with open(path) as f:
        return [(float(r["t_s"]), r["state"]) for r in csv.DictReader(f)]


def sample(t_s, pid):
    """(seconds since the daemon started, RSS MB, CPU s, run-queue wait s)."""
    return (t_s, proc_sample.rss_mb(pid), proc_sample.cpu_s(pid), proc_sample.run_delay_s(pid))


def rss_slope_mb_h(samples):
    """Least-squares slope of RSS over time, MB per hour."""
    if len(samples) < 2:
        return 0.0
    ts, ys = [x[0] for x in samples], [x[1] for x in samples]
    t_mean, y_mean = sum(ts) / len(ts), sum(ys) / len(ys)
    var = sum((t - t_mean) ** 2 for t in ts)
    cov = sum((t - t_mean) * (y - y_mean) for t, y in zip(ts, ys))
    return 3600.0 * cov / var if var > 0 else 0.0


def pct(sorted_values, p):
    if not sorted_values:
        return float("nan")
    return sorted_values[min(len(sorted_values) - 1, int(p / 100 * len(sorted_values)))]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0, help="measured flight time")
    ap.add_argument("--bin-dir", default=str(ROOT / "target" / "release"))
    ap.add_argument("--sample-s", type=float, default=10.0, help="RSS/CPU sampling period")
    ap.add_argument("--rss-growth-mb", type=float, default=1.0,
                    help="largest RSS growth after the first minute that counts as flat")
    ap.add_argument("--config", help="the daemon's configuration (default: the built-in one with a "
                    "100 ms servo reply margin)")
    ap.add_argument("--json", help="write the figures and samples here too")
    args = ap.parse_args()
    bins = Path(args.bin_dir)
    tmp = Path(tempfile.mkdtemp(prefix="aadc-soak-"))
    (tmp / "soak.toml").write_text(scenario_toml(args.minutes))
    config = Path(args.config) if args.config else tmp / "aadc.toml"
    if not args.config:
        config.write_text(CONFIG)
    onboard, gcs_port = free_udp_port(), free_udp_port()
    link = tmp / "arm"
    sitl = subprocess.Popen(
        [str(bins / "aadc-sitl"), "--scenario", str(tmp / "soak.toml"), "--speed", "1",
         "--autopilot", f"udpout:127.0.0.1:{onboard}", "--gcs", f"udpin:127.0.0.1:{gcs_port}",
         "--servo-link", str(link), "--servo-record", str(tmp / "servos.rec")],
        stdout=subprocess.PIPE, stderr=(tmp / "sitl.err").open("w"), text=True,
    )
    run = None
    failures = []
    try:
        assert sitl.stdout.readline().strip() == "ready", (tmp / "sitl.err").read_text()
        stderr = tmp / "daemon.err"
        run = subprocess.Popen(
            [str(bins / "aadc"), "run", "--config", str(config), "--log-dir", str(tmp / "logs"),
             "--mavlink", f"udpin:127.0.0.1:{onboard}", "--servo", str(link)],
            stderr=stderr.open("w"),
        )
        t_start = time.monotonic()
        wait_for(lambda: "aadc run: ready" in stderr.read_text() or run.poll() is not None, 30,
                 "the daemon")
        assert run.poll() is None, stderr.read_text()
        gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{gcs_port}", source_system=255,
                                         source_component=190, dialect="ardupilotmega")
        total_s = SETTLE_S + 60.0 * args.minutes
        samples = []  # (daemon-relative s, rss MB, cpu s)
        next_hb = next_sample = time.monotonic()
        enabled_at = None
        next_progress = time.monotonic() + 60.0
        while sitl.poll() is None and run.poll() is None:
            now = time.monotonic()
            if now >= next_hb:
                next_hb += 1.0
                gcs.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID,
                                       0, 0, 0)
                if enabled_at is None and now - t_start > 3.0:
                    gcs.mav.param_set_send(1, 191, b"AADC_ENABLE", 1.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
            if now >= next_sample:
                next_sample += args.sample_s
                samples.append(sample(now - t_start, run.pid))
            if now >= next_progress:
                next_progress += 60.0
                print(f"soak: {now - t_start:.0f} s of about {total_s:.0f} s, RSS {samples[-1][1]:.2f} MB",
                      file=sys.stderr, flush=True)
            m = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.1)
            if m is not None and m.param_id == "AADC_ENABLE" and m.param_value == 1.0 and enabled_at is None:
                enabled_at = time.monotonic() - t_start
        if run.poll() is not None:
            failures.append(f"the daemon exited (rc {run.returncode}) before the SITL's flight ended")
        else:
            samples.append(sample(time.monotonic() - t_start, run.pid))
            run.send_signal(signal.SIGTERM)
            if run.wait(timeout=10) != 0:
                failures.append(f"aadc run exited {run.returncode} on SIGTERM")
        if enabled_at is None:
            failures.append("AADC_ENABLE = 1 was never confirmed")
    finally:
        for p in (run, sitl):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait(timeout=10)

    logs = list((tmp / "logs").glob("*.csv"))
    if len(logs) != 1:
        raise SystemExit(f"expected one flight log in {tmp / 'logs'}, found {logs}")
    # From a second after the enable to a second before the SITL's end (its exit takes the bus).
    rows = flight_log(logs[0])
    t_from, t_to = (enabled_at or 0.0) + 1.0, (rows[-1][0] - 1.0 if rows else 0.0)
    flying = [(t, state) for t, state in rows if t_from <= t <= t_to]
    in_flight = [t for t, _ in flying]
    gaps = sorted(b - a for a, b in zip(in_flight, in_flight[1:]))
    flying_states = {}
    for _, state in flying:
        flying_states[state] = flying_states.get(state, 0) + 1
    warm = [s for s in samples if s[0] >= 60.0] or samples
    rss_growth = max(s[1] for s in warm) - warm[0][1]
    slope = rss_slope_mb_h(warm)
    cpu_pct = 100 * (samples[-1][2] - warm[0][2]) / max(samples[-1][0] - warm[0][0], 1e-9)
    flew_s = (in_flight[-1] - in_flight[0]) if len(in_flight) > 1 else 0.0
    figures = {
        "minutes": args.minutes,
        "flown_active_s": round(flew_s, 1),
        "cycles": len(in_flight),
        "rss_mb_after_1_min": round(warm[0][1], 2),
        "rss_mb_end": round(samples[-1][1], 2),
        "rss_mb_max": round(max(s[1] for s in samples), 2),
        "rss_growth_mb": round(rss_growth, 3),
        "rss_slope_mb_per_h": round(slope, 3),
        "cpu_percent_one_core": round(cpu_pct, 2),
        # Of the measured wall time, the share the daemon's threads waited for a CPU.
        "run_queue_wait_percent": round(100 * (samples[-1][3] - warm[0][3]) / max(samples[-1][0] - warm[0][0], 1e-9), 2),
        "cycle_gap_ms_median": round(1e3 * pct(gaps, 50), 2),
        "cycle_gap_ms_p99": round(1e3 * pct(gaps, 99), 2),
        "cycle_gap_ms_p999": round(1e3 * pct(gaps, 99.9), 2),
        "cycle_gap_ms_max": round(1e3 * gaps[-1], 2) if gaps else None,
        "cycle_gaps_over_50ms": sum(1 for g in gaps if g > MAX_CYCLE_GAP_S),
        "states_while_flying": flying_states,
        "stalls_noted_by_sitl": sum(1 for line in open(tmp / "servos.rec") if line.startswith("# stall")),
        "late_replies_noted_by_sitl": sum(1 for line in open(tmp / "servos.rec") if line.startswith("# late")),
        "work_dir": str(tmp),
    }
    if set(flying_states) != {"active"}:
        failures.append(f"states while flying: {flying_states} (want only active)")
    if flew_s < 60.0 * args.minutes * 0.95:
        failures.append(f"only {flew_s:.0f} s flown active")
    if rss_growth >= args.rss_growth_mb:
        failures.append(f"RSS grew {rss_growth:.2f} MB after the first minute")
    if figures["cycle_gaps_over_50ms"]:
        failures.append(f"{figures['cycle_gaps_over_50ms']} cycle gaps over 50 ms (max {figures['cycle_gap_ms_max']} ms)")
    daemon_err = (tmp / "daemon.err").read_text(errors="replace").splitlines()
    faults = [line.strip() for line in daemon_err
              if "stopped answering" in line or "-> fault" in line or "-> failsafe" in line]
    if faults:
        failures.append(f"faults: {faults[0][-100:]}")
    behind = [line.strip() for line in daemon_err if "writer is behind" in line or "dropped while" in line]
    figures["log_writer_behind"] = behind
    if behind:
        failures.append(f"log records dropped: {behind[-1][-100:]}")
    figures["faults"] = faults
    figures["failures"] = failures
    print(json.dumps(figures, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps({**figures, "samples": samples}, indent=2))
    print(f"soak verdict: {'FAIL' if failures else 'PASS'}: {figures['flown_active_s']:.0f} s active, "
          f"RSS {figures['rss_mb_after_1_min']:.2f} -> {figures['rss_mb_end']:.2f} MB "
          f"(slope {slope:+.3f} MB/h), CPU {figures['cpu_percent_one_core']:.2f} % of a core, "
          f"cycle gaps over 50 ms: {figures['cycle_gaps_over_50ms']} "
          f"(max {figures['cycle_gap_ms_max']} ms, p99.9 {figures['cycle_gap_ms_p999']} ms), "
          f"faults: {len(faults)}, run-queue wait {figures['run_queue_wait_percent']:.1f} %"
          + ("".join(f"\n  - {f}" for f in failures)))
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
