"""`aadc replay` on tlogs that independent recorders wrote: `aadc-sitl` flies a short sim2-like
scenario (swing off, the arm at home) in real time while pymavlink (`setup_logfile`) or
MAVProxy (`--state-basedir`, its `mav.tlog`) records the onboard link. The replayed τ̂_lum
must follow the scenario's disturbance (the SITL's truth file gives it as a function of
scenario time), and two replays of one recording must write the same trace.
"""

import os
import struct
import subprocess
import sys
import time
import tomllib

os.environ["MAVLINK20"] = "1"  # before pymavlink is imported

import sitl_truth
from pymavlink import mavutil
from testbed import ROOT, BIN_DIR, free_udp_port, mavproxy

SCENARIO = ROOT / "tests" / "scenarios" / "replay-short.toml"
SETTLE_S = tomllib.loads(SCENARIO.read_text())["settle_s"]


def start_sitl(tmp, port):
    sitl = subprocess.Popen(
        [
            str(BIN_DIR / "aadc-sitl"),
            "--scenario", str(SCENARIO),
            "--speed", "1",
            "--autopilot", f"udpout:127.0.0.1:{port}",
            "--gcs", f"udpin:127.0.0.1:{free_udp_port()}",
            "--servo-link", str(tmp / "arm"),
            "--truth-out", str(tmp / "truth.csv"),
        ],
        stdout=subprocess.PIPE,
        stderr=open(tmp / "sitl.err", "w"),
        text=True,
    )
    assert sitl.stdout.readline().strip() == "ready"
    return sitl


def record_with_pymavlink(tmp):
    """pymavlink parses the link; each message goes into the tlog as MAVProxy writes it (the
    arrival time, 8 bytes big-endian µs, then the frame as received). pymavlink's UDP links do
    not log by themselves."""
    port = free_udp_port()
    link = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", dialect="ardupilotmega")
    tlog = tmp / "pymavlink.tlog"
    sitl = start_sitl(tmp, port)
    with open(tlog, "wb") as out:
        while sitl.poll() is None:
            m = link.recv_match(blocking=True, timeout=0.2)
            if m is not None and m.get_type() != "BAD_DATA":
                out.write(struct.pack(">Q", int(m._timestamp * 1e6)) + m.get_msgbuf())
    assert sitl.wait(timeout=10) == 0
    return tlog


def record_with_mavproxy(tmp):
    port = free_udp_port()
    state = tmp / "mavproxy"
    state.mkdir()
    proxy = subprocess.Popen(
        [
            sys.executable, mavproxy(),
            f"--master=udpin:127.0.0.1:{port}",
            f"--state-basedir={state}",
            "--daemon", "--non-interactive",
        ],
        stdout=open(tmp / "mavproxy.out", "w"),
        stderr=subprocess.STDOUT,
        cwd=tmp,
    )
    try:
        time.sleep(3)  # MAVProxy opens its port
        assert proxy.poll() is None, (tmp / "mavproxy.out").read_text()
        sitl = start_sitl(tmp, port)
        assert sitl.wait(timeout=60) == 0
        time.sleep(0.5)
    finally:
        proxy.terminate()
        proxy.wait(timeout=10)
    tlogs = list(state.rglob("mav.tlog"))
    assert tlogs, f"MAVProxy wrote no mav.tlog under {state}"
    return tlogs[0]


def arm_pose(tmp):
    """Where the SITL's arm stood: without a daemon on the link nothing moved it."""
    truth = sitl_truth.read(tmp / "truth.csv")
    poses = {tuple(round(float(r[f"joint{j}_rad"]), 4) for j in range(1, 5)) for r in truth}
    assert len(poses) == 1, f"the arm moved: {sorted(poses)[:3]}"
    return ",".join(str(q) for q in poses.pop())


def replay(tlog, out, pose):
    run = subprocess.run(
        [str(BIN_DIR / "aadc"), "replay", str(tlog), "--out", str(out), "--arm-pose", pose],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr
    return run.stderr


def boot_offset_s(tlog):
    """UNIX arrival time minus the autopilot's time since boot, from pymavlink's own reading
    of the tlog: maps the replay's clock to the scenario's."""
    log = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    first, offsets = None, []
    while True:
        m = log.recv_match(blocking=False)
        if m is None:
            break
        if first is None:
            first = m._timestamp
        if m.get_type() == "ATTITUDE_QUATERNION" and m.get_srcComponent() == 1:
            offsets.append(m._timestamp - m.time_boot_ms * 1e-3)
    offsets.sort()
    assert len(offsets) > 200, f"{len(offsets)} ATTITUDE_QUATERNION in {tlog}"
    return first, offsets[len(offsets) // 2]


def check_tracking(tmp, tlog):
    pose = arm_pose(tmp)
    report = replay(tlog, tmp / "out", pose)
    again = replay(tlog, tmp / "again", pose)
    trace = (tmp / "out" / "trace.csv").read_bytes()
    assert trace == (tmp / "again" / "trace.csv").read_bytes(), "same recording, same trace"
    for f in ("report.md", "torques.png", "joints.png", "overview.png"):
        assert (tmp / "out" / f).exists(), f
    first_unix, offset = boot_offset_s(tlog)
    truth = sitl_truth.read(tmp / "truth.csv")
    rows = sitl_truth.read(tmp / "out" / "trace.csv")
    err, dist, n = sitl_truth.estimate_error(
        truth,
        rows[::10],
        lambda r: float(r["t_s"]) + first_unix - offset - SETTLE_S,
        (1.0, 9.0),
    )
    assert n > 50, f"{n} samples in the disturbed part"
    print(f"{tlog.name}: replayed τ̂ error RMS {err:.4f} N·m against the disturbance's {dist:.4f}")
    # The observer's lag at its 8 rad/s bandwidth is most of this (measured: 0.10 of 0.90 N·m
    # from pymavlink's recording, 0.12 from MAVProxy's; an estimate that does not follow the
    # disturbance, or is offset by the arm's torque, is 0.9-1.0).
    assert err < 0.2 * dist, (err, dist, report)
    assert any(r["state"] == "active" for r in rows), "the replayed swing never ran"


def test_replay_of_a_pymavlink_recording(tmp_path):
    check_tracking(tmp_path, record_with_pymavlink(tmp_path))


def test_replay_of_a_mavproxy_recording(tmp_path):
    check_tracking(tmp_path, record_with_mavproxy(tmp_path))
