"""`aadc run`'s log files read by independent readers: the .tlog by pymavlink's own tlog reader
(and a byte walk of the format), the flight log as CSV; and both under a full disk (a 64 kB
tmpfs), where only whole records may reach the files, the operator hears once per outage,
writing resumes when space comes back and SIGTERM still exits 0."""

import hashlib
import os
import signal
import struct
import subprocess
import time

import pytest
from daemon_peers import AP_SYSID, DAEMON_COMP, Autopilot, mavutil, signing_lines, start_daemon

# The flight log's columns as the README documents them: every line has as many fields.
FLIGHT_LOG_HEADER = (
    "t_s,state,qw,qx,qy,qz,p_rad_s,q_rad_s,r_rad_s,tau_lum_x_nm,tau_lum_y_nm,tau_lum_z_nm,"
    "tau_target_x_nm,tau_target_y_nm,tau_target_z_nm,q1_cmd_rad,q2_cmd_rad,q3_cmd_rad,q4_cmd_rad,"
    "q1_meas_rad,q2_meas_rad,q3_meas_rad,q4_meas_rad,solve_us,solver_status,authority_roll,"
    "authority_pitch,tau_prop_x_nm,tau_prop_y_nm,tau_prop_z_nm,thrust_n"
)
KEY = hashlib.sha256(b"aadc tlog test").digest()


def walk_tlog(data):
    """(timestamp µs, frame) of each record, by the format alone; asserts nothing is left over."""
    records, at = [], 0
    while at < len(data):
        assert len(data) - at >= 8 + 3, f"torn record at {at} of {len(data)}"
        (stamp,) = struct.unpack(">Q", data[at:at + 8])
        stx, length, flags = data[at + 8], data[at + 9], data[at + 10]
        assert stx == 0xFD, f"no MAVLink 2 frame at {at + 8}"
        size = 12 + length + (13 if flags & 1 else 0)
        assert at + 8 + size <= len(data), f"torn frame at {at}"
        records.append((stamp, data[at + 8:at + 8 + size]))
        at += 8 + size
    return records


def read_with_pymavlink(path):
    log = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    messages = []
    while (m := log.recv_match()) is not None:
        messages.append(m)
    return messages


def csv_lines(logs):
    (csv,) = logs.glob("aadc-*.csv")
    text = csv.read_text()
    assert text.endswith("\n"), "the flight log ends in a torn line"
    lines = text.splitlines()
    assert lines[0] == FLIGHT_LOG_HEADER
    fields = FLIGHT_LOG_HEADER.count(",") + 1
    assert all(len(line.split(",")) == fields for line in lines), "a torn line"
    return lines


@pytest.mark.parametrize("signing", [False, True], ids=["unsigned", "signed"])
def test_the_tlog_holds_every_frame_both_ways_and_pymavlink_reads_it(tmp_path, signing):
    key = KEY if signing else None
    with start_daemon(tmp_path, signing_lines(tmp_path, key)) as (port, logs, run):
        ap = Autopilot(port, signing_key=key)
        t_start = time.time()
        assert ap.pump(5, lambda m: ap.from_daemon(m, "HEARTBEAT")) is not None
        ap.mav.mav.param_request_read_send(AP_SYSID, DAEMON_COMP, b"AADC_ENABLE", -1)
        assert ap.pump(2, lambda m: m.get_type() == "PARAM_VALUE") is not None
        ap.pump(1)
        run.send_signal(signal.SIGTERM)
        assert run.wait(timeout=10) == 0
        t_end = time.time()

    (tlog,) = logs.glob("aadc-*.tlog")
    assert tlog.stem == next(logs.glob("aadc-*.csv")).stem, "the tlog sits beside the flight log"
    records = walk_tlog(tlog.read_bytes())
    stamps = [s / 1e6 for s, _ in records]
    assert t_start - 30 <= stamps[0] and stamps[-1] <= t_end + 1, (stamps[0], stamps[-1], t_start, t_end)
    assert all(b >= a for a, b in zip(stamps, stamps[1:])), "time goes backwards in the tlog"

    messages = read_with_pymavlink(tlog)
    assert len(messages) == len(records), "pymavlink and the format disagree on the frames"
    assert not [m for m in messages if m.get_type() == "BAD_DATA"]
    kinds = {(m.get_srcComponent(), m.get_type()) for m in messages}
    # Received from the autopilot ...
    assert {(1, "HEARTBEAT"), (1, "ATTITUDE_QUATERNION"), (1, "SERVO_OUTPUT_RAW")} <= kinds, kinds
    assert (mavutil.mavlink.MAV_COMP_ID_AUTOPILOT1, "PARAM_REQUEST_READ") in kinds
    # ... and sent by the daemon.
    assert {(DAEMON_COMP, "HEARTBEAT"), (DAEMON_COMP, "PARAM_VALUE"), (DAEMON_COMP, "COMMAND_LONG")} <= kinds
    assert any(m.get_type() == "NAMED_VALUE_FLOAT" and m.name == "AADC_STATE" for m in messages)
    # Signed frames are recorded with their signatures (13 bytes after the checksum).
    signed_frames = [f for _, f in records if f[2] & 1]
    assert len(signed_frames) == (len(records) if signing else 0)
    # pymavlink's timestamps are the records' own.
    assert messages[-1]._timestamp == pytest.approx(stamps[-1], abs=1e-3)


@pytest.fixture
def tiny_disk(tmp_path):
    """A 64 kB tmpfs as the log directory (root and tmpfs needed; skipped without)."""
    mount = tmp_path / "logs"
    mount.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mount)], capture_output=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs: {done.stderr.decode().strip()}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)


def statustexts(ap, part):
    return [m.text for _, m in ap.received if m.get_type() == "STATUSTEXT" and part in m.text]


def test_a_full_disk_tears_nothing_warns_once_resumes_and_sigterm_exits_0(tmp_path, tiny_disk):
    filler = tiny_disk / "filler"
    filler.write_bytes(b"\0" * 40 * 1024)  # leaves the logs a few seconds' room
    with start_daemon(tmp_path) as (port, logs, run):
        assert logs == tiny_disk
        ap = Autopilot(port)
        ap.pump(30, lambda m: m.get_type() == "STATUSTEXT" and "not written" in m.text)
        assert statustexts(ap, "not written"), "no STATUSTEXT when the disk filled"
        ap.pump(2.5)  # flushes keep failing: still one notice per log
        full = statustexts(ap, "not written")
        assert len(full) <= 2 and len(set(full)) == len(full), full  # at most one per log
        stderr = (tmp_path / "aadc-run.stderr").read_text()
        assert stderr.count("flight log: ") - stderr.count("flight log: writing again") == 1, stderr

        # Space comes back: the filler goes and the file system grows (5 s of good writes
        # end the outage, more than the 64 kB would hold).
        os.remove(filler)
        subprocess.run(["mount", "-o", "remount,size=8m", str(tiny_disk)], check=True)
        # Resumed once writes have succeeded for 5 s (RESUME_CONFIRM_S).
        assert ap.pump(12, lambda m: m.get_type() == "STATUSTEXT" and "flight log resumed" in m.text) is not None, \
            "logging did not resume when space came back"
        csv_before_stop = len(csv_lines(logs))
        run.send_signal(signal.SIGTERM)
        assert run.wait(timeout=10) == 0, (tmp_path / "aadc-run.stderr").read_text()

    lines = csv_lines(logs)
    assert len(lines) >= csv_before_stop
    times = [float(line.split(",")[0]) for line in lines[1:]]
    assert all(b > a for a, b in zip(times, times[1:]))
    walk_tlog(next(logs.glob("aadc-*.tlog")).read_bytes())
