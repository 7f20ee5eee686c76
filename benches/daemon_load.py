#!/usr/bin/env python3
"""CPU and memory of `aadc run` at 200 Hz: the daemon (cycle 200 Hz) with `dxl-mockbus` and a
pymavlink autopilot streaming ATTITUDE_QUATERNION and ACTUATOR_OUTPUT_STATUS at 200 Hz,
swinging (AADC_ENABLE = 1) against a turning lumped torque. Reads the daemon's CPU time and
peak resident memory from /proc.

    MAVLINK20=1 python3 benches/daemon_load.py [--bin-dir target/release] [--seconds 20]
"""

import argparse
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ["MAVLINK20"] = "1"
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "python"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import daemon_200hz  # noqa: E402
from daemon_peers import free_udp_port  # noqa: E402
from proc_sample import cpu_s, peak_rss_mb, rss_mb  # noqa: E402
from pymavlink import mavutil  # noqa: E402

ROTOR_DEG = [90.0, -90.0, -30.0, 150.0, 30.0, -150.0]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin-dir", default=str(Path(__file__).resolve().parents[1] / "target" / "release"))
    ap.add_argument("--seconds", type=float, default=20.0)
    args = ap.parse_args()
    bins = Path(args.bin_dir)
    tmp = Path(tempfile.mkdtemp(prefix="aadc-load-"))
    link = tmp / "ttyDXL"
    bus = subprocess.Popen([str(bins / "dxl-mockbus"), "--link", str(link)], stdout=subprocess.PIPE, text=True)
    assert bus.stdout.readline().strip() == "ready"
    (tmp / "aadc.toml").write_text(daemon_200hz.config())
    port = free_udp_port()
    stderr = tmp / "stderr"
    run = subprocess.Popen(
        [str(bins / "aadc"), "run", "--config", str(tmp / "aadc.toml"), "--log-dir", str(tmp / "logs"),
         "--mavlink", f"udpin:127.0.0.1:{port}", "--servo", str(link)],
        stderr=stderr.open("w"),
    )
    try:
        while "aadc run: ready" not in stderr.read_text():
            assert run.poll() is None, stderr.read_text()
            time.sleep(0.05)
        mav = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1,
                                         dialect="ardupilotmega")
        t0 = time.monotonic()
        next_hb = next_data = t0
        enabled = False
        states = []
        cpu0 = None
        while time.monotonic() - t0 < args.seconds + 3.0:
            now = time.monotonic()
            if now >= next_hb:
                next_hb += 1.0
                mav.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_HEXAROTOR, mavutil.mavlink.MAV_AUTOPILOT_PX4,
                                       mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 0, mavutil.mavlink.MAV_STATE_ACTIVE)
                if now - t0 > 1.0 and not enabled:
                    mav.mav.param_set_send(1, 191, b"AADC_ENABLE", 1.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
                    enabled = True
            if now >= next_data:
                next_data += 0.005
                t = now - t0
                ms = int(t * 1000) + 1000
                mav.mav.attitude_quaternion_send(ms, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, repr_offset_q=[0, 0, 0, 0])
                # Pulses in µs, as PX4 sends them (the paper vehicle: linear in rotor speed).
                act = [1000.0 + 1000.0 * (0.77 + 0.03 * math.cos(math.radians(d) - 0.3 * t)) for d in ROTOR_DEG] + [0.0] * 26
                mav.mav.actuator_output_status_send(ms * 1000, 6, act)
            if cpu0 is None and now - t0 >= 3.0:
                cpu0, wall0 = cpu_s(run.pid), now
            msg = mav.recv_match(blocking=False)
            while msg is not None:
                if msg.get_type() == "NAMED_VALUE_FLOAT" and msg.name == "AADC_STATE":
                    states.append(msg.value)
                msg = mav.recv_match(blocking=False)
            time.sleep(0.0005)
        cpu = cpu_s(run.pid) - cpu0
        wall = time.monotonic() - wall0
        rss_peak, rss_now = peak_rss_mb(run.pid), rss_mb(run.pid)
        active = daemon_200hz.active_share(states)
        print(f"aadc run at 200 Hz over {wall:.1f} s: CPU {100 * cpu / wall:.2f} % of one core, "
              f"RSS {rss_now:.1f} MB (peak {rss_peak:.1f} MB), active {100 * active:.0f} % of telemetry samples")
    finally:
        run.terminate()
        run.wait(timeout=10)
        bus.terminate()
        bus.wait(timeout=10)


if __name__ == "__main__":
    main()
