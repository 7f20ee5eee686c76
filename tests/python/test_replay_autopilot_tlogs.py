"""`aadc replay` on telemetry logs as ground stations and companions record them
(autopilot_tlogs.py writes them with pymavlink's encoders): ArduPilot on a MAVLink 2 link and
on an old MAVLink 1 link (ATTITUDE only, SERVO_OUTPUT_RAW), PX4 signed (ATTITUDE_QUATERNION,
ACTUATOR_OUTPUT_STATUS), with a ground station, a companion and a gimbal on the same link,
each log starting mid-flight. The independent peer is pymavlink's own tlog reader
(`mavutil.mavlogfile`): the replay's account of the file (`messages.csv`: each sender's
messages by type, their first and last arrival) must be pymavlink's reading of the same bytes.
Damaged logs (a serial glitch's garbage mid-file, a last record cut off) must replay every
whole record the generator wrote, with warnings naming the byte offset; a log that cannot
drive the daemon is refused with what is missing and who was heard.
"""

import csv
import os
import random
import struct
import subprocess
from collections import Counter

os.environ["MAVLINK20"] = "1"  # before pymavlink is imported

import autopilot_tlogs as at
import pytest
from pymavlink import mavutil
from testbed import BIN_DIR, ROOT

DURATION_S = 20.0
ARDUPILOT_CONFIG = ROOT / "deploy" / "ardupilot.toml"
PX4_CONFIG = ROOT / "deploy" / "px4.toml"


def ardupilot_v2():
    log = at.Log()
    at.ardupilot(log, DURATION_S, boot_s=612.0)
    at.gcs(log, DURATION_S)
    at.companion(log, DURATION_S)
    at.gimbal(log, DURATION_S)
    return log, ARDUPILOT_CONFIG


def ardupilot_v1():
    log = at.Log()
    at.ardupilot(log, DURATION_S, boot_s=1805.0, v1=True, extra1_hz=4.0, rc_chan_hz=4.0)
    at.gcs(log, DURATION_S, v1=True)
    return log, ARDUPILOT_CONFIG


def px4_signed():
    log = at.Log()
    at.px4(log, DURATION_S, boot_s=95.0, signing_key=bytes(range(32)))
    at.gcs(log, DURATION_S)
    at.gimbal(log, DURATION_S)
    return log, PX4_CONFIG


LOGS = {"ardupilot-mavlink2": ardupilot_v2, "ardupilot-mavlink1": ardupilot_v1, "px4-signed": px4_signed}


def replay(tlog, out, config, check=True):
    run = subprocess.run(
        [str(BIN_DIR / "aadc"), "replay", str(tlog), "--out", str(out), "--config", str(config)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    if check:
        assert run.returncode == 0, run.stderr
    return run


def replay_account(out):
    """messages.csv as {(system, component, type): (count, first s, last s)}."""
    with open(out / "messages.csv", newline="") as f:
        return {
            (int(r["system"]), int(r["component"]), r["message"]): (
                int(r["count"]), float(r["first_unix_s"]), float(r["last_unix_s"]))
            for r in csv.DictReader(f)
        }


def pymavlink_account(tlog):
    """pymavlink's reading of the file, in the same form."""
    log = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    account = {}
    while True:
        m = log.recv_match()
        if m is None:
            break
        if m.get_type() == "BAD_DATA":
            continue
        key = (m.get_srcSystem(), m.get_srcComponent(), m.get_type())
        n, first, last = account.get(key, (0, m._timestamp, m._timestamp))
        account[key] = (n + 1, first, m._timestamp)
    return account


def counts(account):
    return {k: v[0] for k, v in account.items()}


def rows(out):
    with open(out / "trace.csv", newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize("kind", sorted(LOGS))
def test_the_replays_account_of_a_log_is_pymavlinks_and_the_log_drives_the_daemon(tmp_path, kind):
    log, config = LOGS[kind]()
    tlog = tmp_path / f"{kind}.tlog"
    tlog.write_bytes(log.bytes())
    run = replay(tlog, tmp_path / "out", config)
    assert "warning" not in run.stderr, run.stderr
    ours, peer = replay_account(tmp_path / "out"), pymavlink_account(tlog)
    assert counts(ours) == counts(peer)
    for key, (_, first, last) in peer.items():
        assert abs(ours[key][1] - first) < 2e-6 and abs(ours[key][2] - last) < 2e-6, (key, ours[key], peer[key])
    # Several systems on the link: the replay followed the autopilot, not the others.
    senders = {(s, c) for s, c, _ in ours}
    assert (1, 1) in senders and len(senders) >= 2, senders
    report = (tmp_path / "out" / "report.md").read_text()
    assert "from autopilot 1/1" in report
    if kind.startswith("ardupilot"):
        assert "ATTITUDE frames were fed to the core as ATTITUDE_QUATERNION" in report
    trace = rows(tmp_path / "out")
    active = [r for r in trace if r["state"] == "active"]
    assert len(active) > 0.8 * len(trace), f"{len(active)} of {len(trace)} cycles active"
    # The core took the recorded attitude (ArduPilot's through its Euler angles): at each
    # cycle the generator's attitude then, within what holding the last sample (4-100 Hz)
    # of a 0.3 Hz wobble allows.
    first_s = min(t for t, _, _ in log.records) * 1e-6 - at.START_UNIX_S
    worst = 0.0
    for r in active:
        t = float(r["t_s"]) + first_s
        roll, pitch, _, _ = at.wobble(t)
        expected = at.quaternion(roll, pitch, 0.3)
        got = [float(r[c]) for c in ("qw", "qx", "qy", "qz")]
        worst = max(worst, max(abs(a - b) for a, b in zip(got, expected)))
    assert worst < 0.02, f"attitude off the recorded one by {worst:.4f}"
    if kind == "px4-signed":
        assert "7040 | 0 | 7040" in report, "every PX4 frame counted as signed"


def test_a_damaged_log_replays_every_whole_record_and_says_where(tmp_path):
    log, config = ardupilot_v2()
    records = log.sorted()
    clean = b"".join(struct.pack(">Q", t) + f for t, f, _ in records)
    # A serial glitch: 300 random bytes between two records a third of the way in.
    cut_at = len(records) // 3
    glitch_at = sum(8 + len(f) for _, f, _ in records[:cut_at])
    rng = random.Random(7)
    garbage = bytes(rng.randrange(256) for _ in range(300))
    damaged = clean[:glitch_at] + garbage + clean[glitch_at:]
    # Power lost mid-write: the last record cut off after its timestamp and 5 bytes.
    last = 8 + len(records[-1][1])
    damaged = damaged[: len(damaged) - last + 13]
    tlog = tmp_path / "damaged.tlog"
    tlog.write_bytes(damaged)
    run = replay(tlog, tmp_path / "out", config)
    assert f"byte offset {glitch_at} (" in run.stderr, run.stderr
    assert "the last record is cut off (13 bytes left)" in run.stderr, run.stderr
    # Every record the generator wrote but the cut one, whatever the glitch's bytes held.
    ours = counts(replay_account(tmp_path / "out"))
    written = Counter()
    for t, frame, name in records[:-1]:
        system, component = (frame[5], frame[6]) if frame[0] == 0xFD else (frame[3], frame[4])
        written[(system, component, name)] += 1
    assert ours == dict(written)
    report = (tmp_path / "out" / "report.md").read_text()
    assert f"byte offset {glitch_at}" in report


def test_a_log_that_cannot_drive_the_daemon_says_what_is_missing_and_who_was_heard(tmp_path):
    log, _ = ardupilot_v2()
    tlog = tmp_path / "qgc.tlog"
    tlog.write_bytes(log.bytes())
    out = tmp_path / "out"
    # The built-in configuration takes ACTUATOR_OUTPUT_STATUS, which ArduPilot never sends.
    run = subprocess.run(
        [str(BIN_DIR / "aadc"), "replay", str(tlog), "--out", str(out)],
        capture_output=True, text=True, timeout=120,
    )
    assert run.returncode != 0
    err = run.stderr
    assert "no ACTUATOR_OUTPUT_STATUS from autopilot 1/1 (MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_TYPE_HEXAROTOR)" in err, err
    assert 'SERVO_OUTPUT_RAW (mavlink.torque_source = "servo_output_raw")' in err, err
    assert "1/154 (MAV_TYPE_GIMBAL)" in err and "255/190 (MAV_TYPE_GCS)" in err, err
    assert not out.exists(), "a refused replay leaves no output directory"


def written_counts(records):
    written = Counter()
    for _, frame, name in records:
        system, component = (frame[5], frame[6]) if frame[0] == 0xFD else (frame[3], frame[4])
        written[(system, component, name)] += 1
    return dict(written)


def shifted(records, from_index, by_s):
    return b"".join(
        struct.pack(">Q", t + (int(by_s * 1e6) if i >= from_index else 0)) + f
        for i, (t, f, _) in enumerate(records)
    )


CLOCK_STEPS = {
    # A ground station's clock set back an hour mid-flight.
    "back-an-hour": (-3600.0, "stepped** back by 3600.000 s"),
    # Set forward an hour.
    "forward-an-hour": (3600.0, "stepped** forward by 3600.000 s"),
    # A companion without a real-time clock, set by NTP three weeks on.
    "forward-three-weeks": (21 * 86400.0, "stepped** forward by 1814400.000 s"),
}


@pytest.mark.parametrize("case", sorted(CLOCK_STEPS))
def test_a_step_of_the_recorders_clock_is_taken_out_and_the_flight_replayed_whole(tmp_path, case):
    by_s, said = CLOCK_STEPS[case]
    log, config = px4_signed()
    records = log.sorted()
    tlog = tmp_path / "stepped.tlog"
    tlog.write_bytes(shifted(records, len(records) // 2, by_s))
    run = replay(tlog, tmp_path / "out", config)
    assert "warning" not in run.stderr, run.stderr
    assert counts(replay_account(tmp_path / "out")) == written_counts(records)
    report = (tmp_path / "out" / "report.md").read_text()
    assert said in report, report[:3000]
    trace = rows(tmp_path / "out")
    span_s = float(trace[-1]["t_s"]) - float(trace[0]["t_s"])
    assert abs(span_s - DURATION_S) < 0.5, f"replayed {span_s:.1f} s of a {DURATION_S} s flight"
    assert sum(r["state"] == "active" for r in trace) > 0.9 * len(trace)


def test_a_lost_link_is_replayed_as_the_silence_it_was(tmp_path):
    """30 s without records while the autopilot's boot time ran on: no clock step; the
    daemon sees its streams stop, as it did in flight."""
    log, config = px4_signed()
    records = log.sorted()
    half = len(records) // 2
    tlog = tmp_path / "lost.tlog"
    # Records after the silence: the arrival and the boot time both 30 s on.
    later = at.Log()
    at.px4(later, DURATION_S, boot_s=95.0 + 30.0, signing_key=bytes(range(32)))
    after = [(t + 30_000_000, f, n) for t, f, n in later.sorted()[half:]]
    tlog.write_bytes(b"".join(struct.pack(">Q", t) + f for t, f, _ in records[:half] + after))
    run = replay(tlog, tmp_path / "out", config)
    report = (tmp_path / "out" / "report.md").read_text()
    assert "stepped" not in report
    assert "No records for 30." in report, report[:3000]
    trace = rows(tmp_path / "out")
    assert float(trace[-1]["t_s"]) > DURATION_S + 29
    assert any(r["state"] == "failsafe" for r in trace), "the streams stopped for 30 s"


def test_a_log_of_two_vehicles_follows_the_first_names_the_other_and_replays_either(tmp_path):
    log = at.Log()
    at.px4(log, DURATION_S, boot_s=95.0)
    at.ardupilot(log, DURATION_S, boot_s=612.0, system=2)
    at.gcs(log, DURATION_S)
    tlog = tmp_path / "two.tlog"
    tlog.write_bytes(log.bytes())
    replay(tlog, tmp_path / "first", PX4_CONFIG)
    report = (tmp_path / "first" / "report.md").read_text()
    assert "from autopilot 1/1" in report
    assert "Also heard, not followed (the daemon follows the first autopilot heard): " \
           "2/1 (MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_TYPE_HEXAROTOR)" in report, report[:3000]
    second = tmp_path / "second.toml"
    second.write_text(ARDUPILOT_CONFIG.read_text().replace("system_id = 0", "system_id = 2", 1))
    replay(tlog, tmp_path / "second", second)
    report = (tmp_path / "second" / "report.md").read_text()
    assert "from autopilot 2/1" in report, report[:3000]
    assert "2/1 sent ATTITUDE (Euler angles)" in report
