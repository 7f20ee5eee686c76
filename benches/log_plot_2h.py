#!/usr/bin/env python3
"""`aadc log plot` on a long flight: a flight log of `--hours` (default 2) at the daemon's log
rate (one line per cycle, `daemon.cycle_hz` 100 Hz: 720 000 lines for two hours), written with
the flight log's columns (the header `aadc run` writes) and values shaped like a flight's
(a slow wobble, the swing on and off, a failsafe, solve times). Reports the file's size, the
wall time of `aadc log plot` and its peak resident memory (the child's ru_maxrss), median of
`--runs`.

    python3 benches/log_plot_2h.py [--bin-dir target/release] [--hours 2] [--runs 3]
"""

import argparse
import math
import resource
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CYCLE_HZ = 100.0


def header():
    src = (ROOT / "src" / "flightlog.rs").read_text()
    start = src.index('pub const HEADER: &str = "') + len('pub const HEADER: &str = "')
    text = src[start:src.index('";', start)]
    return "".join(part.strip() for part in text.split("\\\n"))


def write_log(path, hours):
    columns = header().split(",")
    n = int(hours * 3600 * CYCLE_HZ)
    with open(path, "w") as f:
        f.write(",".join(columns) + "\n")
        for k in range(n):
            t = k / CYCLE_HZ
            minute = int(t // 60)
            state = "failsafe" if minute % 17 == 16 else ("idle" if minute % 5 == 0 else "active")
            roll = 0.05 * math.sin(0.6 * math.pi * t)
            pitch = 0.04 * math.sin(0.4 * math.pi * t + 1.0)
            qw, qx, qy = math.cos(roll / 2) * math.cos(pitch / 2), math.sin(roll / 2), math.sin(pitch / 2)
            tau = (0.4 * math.sin(0.5 * t), 0.6 * math.sin(0.3 * t + 0.5), 0.01)
            active = state == "active"
            q = (0.3 * math.sin(0.1 * t), -0.9 + 0.2 * math.sin(0.2 * t), 1.2, 0.0)
            row = [f"{t:.6f}", state, f"{qw:.6f}", f"{qx:.6f}", f"{qy:.6f}", "0.000000",
                   f"{0.1 * math.cos(t):.6f}", f"{0.08 * math.sin(t):.6f}", "0.001000",
                   *(f"{v:.6f}" for v in tau),
                   *(f"{-v:.6f}" if active else "0.000000" for v in tau),
                   *(f"{v:.6f}" for v in q), *(f"{v - 0.01:.6f}" for v in q),
                   f"{3.0 + (k % 7):.1f}" if active else "", "solved" if active else "",
                   "1.000000", "1.000000",
                   # The propellers: the torque whole with the swing off, a fifth of it on.
                   *(f"{(0.2 if active else 1.0) * v:.6f}" for v in tau), "35.000000"]
            f.write(",".join(row) + "\n")
    return n


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bin-dir", default=str(ROOT / "target" / "release"))
    ap.add_argument("--hours", type=float, default=2.0)
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "aadc-long.csv"
        n = write_log(log, args.hours)
        walls, peaks = [], []
        for run in range(args.runs):
            started = time.monotonic()
            done = subprocess.run(
                [str(Path(args.bin_dir) / "aadc"), "log", "plot", str(log), "--out", str(Path(tmp) / f"out{run}")],
                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
            )
            walls.append(time.monotonic() - started)
            assert done.returncode == 0, done.stderr
            # ru_maxrss of the children is the largest of them: each run is measured alone
            # only if it is the largest so far, so report the running maximum (KiB on Linux).
            peaks.append(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024)
        print(f"{args.hours} h at {CYCLE_HZ:.0f} Hz: {n} lines, {log.stat().st_size / 1e6:.0f} MB")
        print(f"aadc log plot: wall median {statistics.median(walls):.2f} s "
              f"(runs {', '.join(f'{w:.2f}' for w in walls)}), peak RSS {max(peaks):.0f} MiB")


if __name__ == "__main__":
    main()
