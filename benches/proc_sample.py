"""What /proc says about a running process, for the benchmarks that watch `aadc run`: CPU time,
resident memory, context switches, the time its threads waited for a CPU."""

import os
import time
from pathlib import Path


def cpu_s(pid):
    """User + system CPU time of the process (all threads), s."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def status_kb(pid, key, task=None):
    """A kB figure (or count) of /proc/PID/status (VmRSS, VmHWM, ...), or of one thread's
    /proc/PID/task/TID/status; 0 when absent."""
    path = Path(f"/proc/{pid}/status" if task is None else f"/proc/{pid}/task/{task}/status")
    for line in path.read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1])
    return 0


def loop_task(pid):
    """The thread id of the daemon's loop: the thread named `aadc-loop`, or the main thread
    in a build that runs the loop there."""
    for task in Path(f"/proc/{pid}/task").iterdir():
        if (task / "comm").read_text().strip() == "aadc-loop":
            return int(task.name)
    return pid


def rss_mb(pid):
    """Resident memory now, MB."""
    return status_kb(pid, "VmRSS") / 1024


def peak_rss_mb(pid):
    """Peak resident memory so far, MB."""
    return status_kb(pid, "VmHWM") / 1024


def switches(pid):
    """Voluntary + involuntary context switches of the loop thread so far."""
    task = loop_task(pid)
    return (status_kb(pid, "voluntary_ctxt_switches", task)
            + status_kb(pid, "nonvoluntary_ctxt_switches", task))


def run_delay_s(pid):
    """Time the process's threads have spent runnable but waiting for a CPU (schedstat), s."""
    total = 0
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            total += int((task / "schedstat").read_text().split()[1])
        except (OSError, IndexError, ValueError):
            pass
    return total * 1e-9


def wait_for(pred, timeout, what):
    """Polls `pred` every 50 ms; exits with a message naming `what` after `timeout` s."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return
        time.sleep(0.05)
    raise SystemExit(f"timed out waiting for {what}")
