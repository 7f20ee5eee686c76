#!/usr/bin/env python3
"""`aadc sweep` throughput as a user runs it: a campaign of the default `random` family (each
case a 20 s pre-roll and 30 s measured, flown in both modes) on one worker per core, with
everything it writes. Reports the wall-clock rate (compare runs/s) and the CPU time per
compare run, from which the rate on idle cores follows (cores / CPU s per run): on a shared
machine the wall rate says how busy the others were, the CPU time what the sweep costs.

    python3 benches/sweep_throughput.py [--bin-dir target/release] [--count 40]
"""

import argparse
import json
import os
import resource
import subprocess
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bin-dir", default=str(ROOT / "target" / "release"))
    ap.add_argument("--count", type=int, default=40)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    cores = len(os.sched_getaffinity(0))
    with tempfile.TemporaryDirectory() as out:
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.monotonic()
        run = subprocess.run(
            [str(Path(args.bin_dir) / "aadc"), "sweep", "--count", str(args.count),
             "--seed", str(args.seed), "--out", out],
            capture_output=True, text=True, check=True,
        )
        wall_s = time.monotonic() - start
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu_s = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    summary = json.loads(run.stdout.strip().splitlines()[-1].removeprefix("sweep-summary "))
    cases = summary["cases_flown"]
    load = os.getloadavg()[0]
    print(f"{cases} cases ({summary['sim_runs_flown']} simulation runs) on {cores} cores in {wall_s:.1f} s wall, "
          f"{cpu_s:.1f} s CPU; load average {load:.1f}")
    print(f"wall rate: {cases / wall_s:.2f} compare runs/s")
    print(f"CPU per compare run: {cpu_s / cases:.3f} s -> {cores * cases / cpu_s:.2f} compare runs/s "
          f"on {cores} idle cores")


if __name__ == "__main__":
    main()
