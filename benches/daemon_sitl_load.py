#!/usr/bin/env python3
"""CPU and memory of `aadc run` at 200 Hz against the SITL (target: at most 5 % of
one core and 30 MB resident). `aadc-sitl` flies sim2 in real time with its servo bus on a pty;
the daemon runs its cycle at 200 Hz with ATTITUDE_QUATERNION and ACTUATOR_OUTPUT_STATUS
requested at 200 Hz, and swings (AADC_ENABLE = 1, set by a pymavlink ground station through
the SITL's GCS link). The daemon's CPU time (user + system) and resident memory come from
/proc over the scenario's measured part.

    MAVLINK20=1 python3 benches/daemon_sitl_load.py [--bin-dir target/release] [--seconds 25]

With SERVO_RECORD=FILE in the environment the SITL records the servo session there
(`aadc-sitl --servo-record`), to look at reply timing afterwards.
"""

import argparse
import os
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
from proc_sample import cpu_s, peak_rss_mb, rss_mb, switches, wait_for  # noqa: E402
from pymavlink import mavutil  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bin-dir", default=str(ROOT / "target" / "release"))
    ap.add_argument("--seconds", type=float, default=25.0, help="measured time (at most 45)")
    args = ap.parse_args()
    bins = Path(args.bin_dir)
    tmp = Path(tempfile.mkdtemp(prefix="aadc-sitl-load-"))
    (tmp / "aadc.toml").write_text(daemon_200hz.config())
    onboard, gcs_port = free_udp_port(), free_udp_port()
    link = tmp / "arm"
    sitl = subprocess.Popen(
        [str(bins / "aadc-sitl"), "--scenario", "sim2", "--speed", "1",
         "--autopilot", f"udpout:127.0.0.1:{onboard}", "--gcs", f"udpin:127.0.0.1:{gcs_port}",
         "--servo-link", str(link)] + (["--servo-record", os.environ["SERVO_RECORD"]] if "SERVO_RECORD" in os.environ else []),
        stdout=subprocess.PIPE, stderr=(tmp / "sitl.err").open("w"), text=True,
    )
    run = None
    try:
        assert sitl.stdout.readline().strip() == "ready", (tmp / "sitl.err").read_text()
        stderr = tmp / "daemon.err"
        run = subprocess.Popen(
            [str(bins / "aadc"), "run", "--config", str(tmp / "aadc.toml"), "--log-dir",
             str(tmp / "logs"), "--mavlink", f"udpin:127.0.0.1:{onboard}", "--servo", str(link)],
            stderr=stderr.open("w"),
        )
        wait_for(lambda: "aadc run: ready" in stderr.read_text() or run.poll() is not None, 30,
                 "the daemon")
        assert run.poll() is None, stderr.read_text()
        gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{gcs_port}", source_system=255,
                                         source_component=190, dialect="ardupilotmega")
        states = []
        t_enable = time.monotonic() + 2.0
        enabled = False
        cpu0 = switches0 = None
        t0 = time.monotonic()
        next_hb = t0
        while time.monotonic() - t0 < args.seconds + 6.0 and sitl.poll() is None:
            now = time.monotonic()
            if now >= next_hb:
                next_hb += 1.0
                gcs.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID,
                                       0, 0, 0)
            if now >= t_enable and not enabled:
                gcs.mav.param_set_send(1, 191, b"AADC_ENABLE", 1.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
                enabled = True
            if cpu0 is None and now - t0 >= 5.0:
                cpu0, switches0, wall0 = cpu_s(run.pid), switches(run.pid), now
            m = gcs.recv_match(type="NAMED_VALUE_FLOAT", blocking=True, timeout=0.1)
            if m is not None and m.name == "AADC_STATE":
                states.append(m.value)
        assert run.poll() is None, stderr.read_text()
        cpu = cpu_s(run.pid) - cpu0
        n_switches = switches(run.pid) - switches0
        wall = time.monotonic() - wall0
        rss_peak, rss_now = peak_rss_mb(run.pid), rss_mb(run.pid)
        active = daemon_200hz.active_share(states)
        print(f"aadc run at 200 Hz against aadc-sitl over {wall:.1f} s: CPU {100 * cpu / wall:.2f} % of one "
              f"core, RSS {rss_now:.1f} MB (peak {rss_peak:.1f} MB), {n_switches / wall:.0f} context "
              f"switches/s, active in {100 * active:.0f} % of AADC_STATE samples")
    finally:
        for p in (run, sitl):
            if p is not None and p.poll() is None:
                p.terminate()
                p.wait(timeout=10)


if __name__ == "__main__":
    main()
