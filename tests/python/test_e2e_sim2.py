"""End to end, as separate processes: `aadc-sitl` (UDP and a servo pty) and `aadc run`, with a
pymavlink ground station on the SITL's GCS link. The ground station lists the daemon's
parameters and sets AADC_ENABLE through the autopilot's forwarding, as an operator would, and
sim2 runs in real time twice: swing off and swing on. The vehicle's peak horizontal offset over
the measured part (from the SITL's truth file) must at least halve with the swing on.

A random scenario with steps (`scenarios/random-steps.toml`, drawn by `aadc sweep`'s family,
a 30 s flight) is flown the same way, twice, and its ratio of peak offsets with and without
the swing must be the one `aadc sim --mode compare` gives for it, within 0.1: the in-process
simulation stands for the real-time system.

Each pair of flights runs once for the module (about 100 s and 70 s of wall clock); the tests
judge them. A fault or a failsafe while flying fails them, except where the SITL's own servo
record proves that the SITL itself stalled just before it: for a fault (a servo stopped
answering), its loop or a reply late by more than the daemon's read timeout; for a failsafe
(autopilot data lost), its loop, whose streams stop with it, by more than the daemon's
failsafe timeout (`rig_excuse`).
"""

import csv
import json
import math
import os
import signal
import statistics
import subprocess
import time
import tomllib
from pathlib import Path

os.environ["MAVLINK20"] = "1"  # before pymavlink is imported: rust-mavlink drops MAVLink 1

import pytest
from pymavlink import mavutil
from daemon_peers import daemon_params
from testbed import BIN_DIR, free_udp_port

DAEMON_COMP = 191
# The servo pty is served by another process on a shared two-core test machine: give its
# replies more time than a real bus needs (silence still faults the daemon).
READ_TIMEOUT_S = 0.1
# The daemon's default: a stream silent this long is data lost.
FAILSAFE_TIMEOUT_S = 0.5
CONFIG = f"""
[daemon]
failsafe_timeout_s = {FAILSAFE_TIMEOUT_S}
[servos]
read_timeout_ms = {round(READ_TIMEOUT_S * 1000)}
"""


def wait_for_line(proc, word, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        line = proc.stdout.readline()
        if not line:
            raise AssertionError(f"process exited before printing {word!r}: rc={proc.poll()}")
        if line.strip() == word:
            return
    raise AssertionError(f"no {word!r} within {timeout} s")


class GroundStation:
    def __init__(self, port):
        self.mav = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=255, source_component=190, dialect="ardupilotmega"
        )
        self.next_hb = 0.0

    def heartbeat_due(self):
        if time.monotonic() >= self.next_hb:
            self.next_hb = time.monotonic() + 1.0
            self.mav.mav.heartbeat_send(
                mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
            )

    def recv(self, kind, timeout, pred=lambda m: True):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.heartbeat_due()
            m = self.mav.recv_match(type=kind, blocking=True, timeout=0.2)
            if m is not None and m.get_srcComponent() == DAEMON_COMP and pred(m):
                return m
        return None


RANDOM_STEPS = Path(__file__).resolve().parent / "scenarios" / "random-steps.toml"


def fly_sim2(tmp, enable, scenario="sim2", flight_s=50, config_text=CONFIG):
    """Flies `scenario` (sim2, or a file) once in real time with the daemon in the loop, its
    pre-roll and measured part lasting `flight_s`; returns the truth rows and the daemon's log."""
    tmp.mkdir()
    onboard, gcs_port = free_udp_port(), free_udp_port()
    link = tmp / "arm"
    truth = tmp / "truth.csv"
    servo_record = tmp / "servos.rec"
    config = tmp / "aadc.toml"
    config.write_text(config_text)
    sitl = subprocess.Popen(
        [
            str(BIN_DIR / "aadc-sitl"),
            "--scenario", str(scenario),
            "--speed", "1",
            "--autopilot", f"udpout:127.0.0.1:{onboard}",
            "--gcs", f"udpin:127.0.0.1:{gcs_port}",
            "--servo-link", str(link),
            "--truth-out", str(truth),
            "--servo-record", str(servo_record),
        ],
        stdout=subprocess.PIPE,
        stderr=open(tmp / "sitl.err", "w"),
        text=True,
    )
    daemon = None
    try:
        wait_for_line(sitl, "ready", 30)
        sitl_ready_s = time.monotonic()  # the SITL's bus clock starts just before "ready"
        daemon_start_s = time.monotonic()
        daemon = subprocess.Popen(
            [
                str(BIN_DIR / "aadc"), "run",
                "--config", str(config),
                "--mavlink", f"udpin:127.0.0.1:{onboard}",
                "--servo", str(link),
                "--log-dir", str(tmp / "log"),
            ],
            stdout=subprocess.PIPE,
            stderr=open(tmp / "daemon.err", "w"),
            text=True,
        )
        gs = GroundStation(gcs_port)
        hb = gs.recv("HEARTBEAT", 15)
        assert hb is not None, "no daemon heartbeat forwarded to the ground station"
        assert hb.type == mavutil.mavlink.MAV_TYPE_ONBOARD_CONTROLLER

        # List the parameters, as a ground station does on connecting: all of the table
        # `aadc config --params` prints.
        params = set(daemon_params())
        seen = {}
        gs.mav.mav.param_request_list_send(1, DAEMON_COMP)
        end = time.monotonic() + 5
        while set(seen) != params and time.monotonic() < end:
            m = gs.recv("PARAM_VALUE", 1)
            if m is not None:
                seen[m.param_id] = m.param_value
        assert set(seen) == params, f"parameters listed: {sorted(seen)}"
        assert seen["AADC_ENABLE"] == 0.0, "the swing must start disabled"

        if enable:
            for _ in range(5):
                gs.mav.mav.param_set_send(
                    1, DAEMON_COMP, b"AADC_ENABLE", 1.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32
                )
                m = gs.recv("PARAM_VALUE", 1, lambda m: m.param_id == "AADC_ENABLE")
                if m is not None and m.param_value == 1.0:
                    break
            else:
                raise AssertionError("AADC_ENABLE = 1 was not confirmed")
            text = gs.recv("STATUSTEXT", 5, lambda m: "active" in m.text)
            assert text is not None, "no STATUSTEXT for the change to active"

        # The scenario (pre-roll + measured part) runs in real time; keep the ground station alive.
        end = time.monotonic() + flight_s + 40
        while sitl.poll() is None and time.monotonic() < end:
            gs.recv("STATUSTEXT", 0.5)
        assert sitl.wait(timeout=10) == 0, "aadc-sitl failed"
        daemon.send_signal(signal.SIGTERM)
        assert daemon.wait(timeout=10) == 0, "aadc run did not exit 0 on SIGTERM"
    finally:
        for p in (daemon, sitl):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
    rows = list(csv.DictReader(open(truth)))
    logs = list((tmp / "log").glob("*.csv"))
    assert len(logs) == 1, f"flight logs: {logs}"
    log = list(csv.DictReader(open(logs[0])))
    return rows, log, rig_excuse(log, tmp / "daemon.err", servo_record,
                                 daemon_start_s - sitl_ready_s)


def rig_excuse(log, daemon_err, servo_record, daemon_to_bus_s):
    """Why the daemon's first departure from its states while flying (a fault or a failsafe)
    was the SITL's doing, if its own servo record proves it; None otherwise, and then the
    departure fails the tests. Each departure has one excuse:
    - a fault because a servo stopped answering, if the SITL's replies went out late or its
      loop stalled (`late` or `stall` notes) for at least the daemon's read timeout;
    - a failsafe (autopilot data lost), if the SITL's loop itself stalled (`stall` notes,
      its streams stop with it) for at least the daemon's failsafe timeout.
    Either within the second before the departure (or half a second after: the two clocks
    are a few tens of milliseconds apart). Anything else is the daemon's failure."""
    departed = [r for r in while_flying(log) if r["state"] in ("fault", "failsafe")]
    if not departed:
        return None
    state = departed[0]["state"]
    # The daemon's log counts from its start, the SITL's bus clock from "ready".
    at_bus_s = float(departed[0]["t_s"]) + daemon_to_bus_s
    # The first change in the daemon's stderr says why ("AADC: active -> fault: ...").
    causes = [line for line in open(daemon_err) if f"-> {state}:" in line]
    cause = causes[0].strip() if causes else ""
    if state == "fault":
        kinds, least_s, proven = ("late", "stall"), READ_TIMEOUT_S, "stopped answering" in cause
    else:
        kinds, least_s, proven = ("stall",), FAILSAFE_TIMEOUT_S, "autopilot data lost" in cause
    stalls = [
        (t, d)
        for kind, t, d in rig_timing_notes(servo_record)
        if kind in kinds and d >= least_s and at_bus_s - 1.0 <= t <= at_bus_s + 0.5
    ]
    if not (proven and stalls):
        return None
    t, d = max(stalls, key=lambda s: s[1])
    return (
        f"aadc-sitl stalled {d * 1e3:.0f} ms at bus time {t:.2f} s, the daemon went to {state} "
        f"at {at_bus_s:.2f} s: {cause[-60:]}"
    )


# The SITL streams the attitude the daemon's cycle follows at 100 Hz from bus time 0.
SAMPLE_PERIOD_S = 0.01
SYNC_WRITE = 0x83


def command_latency_ms(path):
    """The median time from a sample's grid point to the daemon's Sync Write of goals on the
    bus, ms, from the SITL's servo record: what `aadc sim --command-latency-ms` stands for."""
    phases = []
    for line in open(path):
        parts = line.split()
        if len(parts) > 8 and parts[1] == ">" and int(parts[9], 16) == SYNC_WRITE:
            phases.append(float(parts[0]) % SAMPLE_PERIOD_S)
    assert phases, "no Sync Write in the servo record"
    phases.sort()
    return phases[len(phases) // 2] * 1e3


def rig_timing_notes(path):
    """The SITL's `# late T D` and `# stall T D` notes (dynamixel's record format): when the
    SITL's replies went out late or its loop did not run."""
    notes = []
    for line in open(path):
        parts = line.split()
        if len(parts) == 4 and parts[0] == "#" and parts[1] in ("late", "stall"):
            notes.append((parts[1], float(parts[2]), float(parts[3])))
    return notes


def while_flying(log):
    end = float(log[-1]["t_s"]) - 1.0
    return [r for r in log if float(r["t_s"]) < end]


def peak_offset(rows, duration_s=30.0):
    measured = [r for r in rows if float(r["t_s"]) >= 0.0]
    assert measured and float(measured[-1]["t_s"]) >= duration_s - 0.1
    return max(math.hypot(float(r["x_m"]), float(r["y_m"])) for r in measured)


@pytest.fixture(scope="module")
def flights(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sim2")
    off_rows, off_log, off_excuse = fly_sim2(tmp / "no-swing", enable=False)
    on_rows, on_log, on_excuse = fly_sim2(tmp / "aadc", enable=True)
    off, on = peak_offset(off_rows), peak_offset(on_rows)
    print(f"sim2 end to end: peak horizontal offset {off:.4f} m without swing, {on:.4f} m with, ratio {on / off:.3f}")
    (on_log_path,) = (tmp / "aadc" / "log").glob("*.csv")
    return off_log, on_log, off, on, off_excuse or on_excuse, on_log_path


def rig_stalled(excuse):
    """Not the daemon's failure: the SITL's own record shows that the SITL stalled just
    before the daemon left its states (`rig_excuse`; README, SITL)."""
    if excuse:
        pytest.xfail(excuse)


def test_swing_stays_active_and_stable_in_sim2(flights):
    off_log, on_log, off, on, excuse, _ = flights
    rig_stalled(excuse)
    # The disabled daemon never swung; the enabled one stayed active (no fault, no failsafe)
    # while the vehicle flew. Its last second is left out: the SITL has exited and taken the
    # servo bus with it, which faults the daemon, as it should.
    assert {r["state"] for r in while_flying(off_log)} == {"idle"}
    on_states = [r["state"] for r in while_flying(on_log)]
    assert "active" in on_states and "fault" not in on_states and "failsafe" not in on_states
    assert off > 0.01, "the disturbance should move the vehicle without the swing"
    # Before the shaped swing trajectory this loop diverged (2 m off); the swing must help.
    assert on < off, f"peak offset {on:.4f} m with the swing vs {off:.4f} m without"


def test_swing_halves_the_peak_offset_of_sim2(flights):
    _, _, off, on, excuse, _ = flights
    rig_stalled(excuse)
    assert on <= 0.5 * off, f"peak offset {on:.4f} m with the swing vs {off:.4f} m without"


def propellers_roll_pitch_nm(row):
    """The magnitude of the propellers' roll/pitch torque the daemon logged, or None."""
    try:
        return math.hypot(float(row["tau_prop_x_nm"]), float(row["tau_prop_y_nm"]))
    except ValueError:
        return None


def test_the_flight_logs_say_the_propellers_worked_less(flights, tmp_path):
    """What the daemon logs of the propellers halves with the swing on, in real time (the
    issue's sim2 target for the mean control torque, measured from the daemon's own flight
    log), and `aadc log plot` on that log tells the same figure for the swing's active part."""
    off_log, on_log, _, _, excuse, on_log_path = flights
    rig_stalled(excuse)
    active = [r for r in while_flying(on_log) if r["state"] == "active"]
    first_s, last_s = float(active[0]["t_s"]), float(active[-1]["t_s"])
    # The same span of the flight without the swing (both daemons start as the SITL is ready).
    off_span = [r for r in off_log if first_s <= float(r["t_s"]) <= last_s]
    with_swing = [v for v in map(propellers_roll_pitch_nm, active) if v is not None]
    without = [v for v in map(propellers_roll_pitch_nm, off_span) if v is not None]
    assert len(with_swing) > 1000 and len(without) > 1000
    on_mean, off_mean = statistics.fmean(with_swing), statistics.fmean(without)
    print(f"propellers' roll/pitch torque, mean: {on_mean:.4f} N·m with the swing, {off_mean:.4f} without")
    assert on_mean <= 0.5 * off_mean, f"{on_mean:.4f} N·m with the swing, {off_mean:.4f} without"

    out = tmp_path / "plots"
    run = subprocess.run(
        [str(BIN_DIR / "aadc"), "log", "plot", str(on_log_path), "--out", str(out)],
        capture_output=True, text=True, timeout=120,
    )
    assert run.returncode == 0, run.stderr
    row = next(l for l in run.stdout.splitlines() if l.startswith("| propellers' roll/pitch torque"))
    tool_mean = float(row.split("|")[2].split("/")[0])
    # The tool counts only cycles in flight; here the vehicle hovers throughout.
    assert abs(tool_mean - on_mean) <= 0.002, f"log plot says {tool_mean}, the log {on_mean:.4f}"


@pytest.fixture(scope="module")
def random_steps(tmp_path_factory):
    """The random scenario with steps: flown in real time both ways, and by `aadc sim`."""
    tmp = tmp_path_factory.mktemp("random-steps")
    config = tmp / "aadc.toml"
    config.write_text(CONFIG)
    sim = subprocess.run(
        [
            str(BIN_DIR / "aadc"), "sim",
            "--scenario", str(RANDOM_STEPS),
            "--mode", "compare",
            "--config", str(config),
            "--out", str(tmp / "sim"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert sim.returncode == 0, sim.stderr
    sim_ratio = json.loads((tmp / "sim" / "comparison.json").read_text())["max_horizontal_offset_m"]
    scenario = tomllib.loads(RANDOM_STEPS.read_text())
    flight_s = scenario["settle_s"] + scenario["duration_s"]
    assert flight_s <= 30, "keep the real-time flights short"
    # The daemon is told the scenario's payload, as the operator configures it for the flight
    # and as `aadc sim` does (`sim::daemon::flight_config`); a daemon that believes it carries
    # a payload the vehicle does not have swings against a torque that is not there.
    flown = CONFIG + f"\n[arm]\npayload_kg = {scenario['load_kg']}\n"
    off_rows, _, off_excuse = fly_sim2(tmp / "no-swing", False, RANDOM_STEPS, flight_s, flown)
    on_rows, _, on_excuse = fly_sim2(tmp / "aadc", True, RANDOM_STEPS, flight_s, flown)
    duration_s = scenario["duration_s"]
    off, on = peak_offset(off_rows, duration_s), peak_offset(on_rows, duration_s)
    latency_ms = command_latency_ms(tmp / "aadc" / "servos.rec")
    print(
        f"random steps end to end: peak offset {off:.4f} m without swing, {on:.4f} m with, "
        f"ratio {on / off:.3f}; aadc sim ratio {sim_ratio:.3f}; the rig's Sync Write "
        f"{latency_ms:.1f} ms after its sample (median)"
    )
    return off, on, sim_ratio, latency_ms, off_excuse or on_excuse


def test_random_steps_in_real_time_match_aadc_sim(random_steps):
    off, on, sim_ratio, latency_ms, excuse = random_steps
    rig_stalled(excuse)
    assert off > 0.02, "the steps should move the vehicle without the swing"
    # This case's ratio moves with the rig's command latency (README, "The rig's latency"):
    # the message says the rig's, for `aadc sim --command-latency-ms` to fly it again.
    assert abs(on / off - sim_ratio) <= 0.1, (
        f"real time: ratio {on / off:.3f} ({on:.4f} m / {off:.4f} m); aadc sim: {sim_ratio:.3f}; "
        f"the rig's Sync Write {latency_ms:.1f} ms after its sample"
    )


def test_the_servo_record_gives_the_command_latency(tmp_path):
    record = tmp_path / "servos.rec"
    write = "FF FF FD 00 FE 1B 00 83 74 00 04 00"
    read = "FF FF FD 00 FE 0B 00 8A 80 00 08 00"
    record.write_text(
        "# dxl-bus-recording v1\n"
        f"1.0018 > {write}\n1.0020 > {read}\n1.0031 < FF FF FD 00 FE 31 00 55 00\n"
        f"1.0122 > {write}\n1.0215 > {write}\n"
    )
    assert command_latency_ms(record) == pytest.approx(1.8, abs=1e-6)


def excuse_for(tmp_path, state, cause, notes):
    """`rig_excuse` for a 10 s flight log that leaves active at 5 s for `state`."""
    log = [{"t_s": f"{0.1 * k:.1f}", "state": "active" if k < 50 else state} for k in range(100)]
    (tmp_path / "daemon.err").write_text(f"AADC: active -> {state}: {cause}\n")
    (tmp_path / "servo.rec").write_text("".join(f"# {k} {t} {d}\n" for k, t, d in notes))
    return rig_excuse(log, tmp_path / "daemon.err", tmp_path / "servo.rec", 0.0)


def test_only_a_stall_in_the_sitl_s_own_record_excuses_a_failsafe_or_a_fault(tmp_path):
    # The SITL's loop stalled longer than the failsafe timeout just before: the rig's doing.
    assert excuse_for(tmp_path, "failsafe", "autopilot data lost", [("stall", 4.6, 0.6)])
    # A shorter stall, one long before, or only late replies do not explain lost data.
    assert excuse_for(tmp_path, "failsafe", "autopilot data lost", [("stall", 4.6, 0.3)]) is None
    assert excuse_for(tmp_path, "failsafe", "autopilot data lost", [("stall", 2.0, 0.9)]) is None
    assert excuse_for(tmp_path, "failsafe", "autopilot data lost", [("late", 4.6, 0.9)]) is None
    assert excuse_for(tmp_path, "failsafe", "autopilot data lost", []) is None
    # A servo that stopped answering behind a late reply or a stall of the read timeout.
    stopped = "servo 2 stopped answering"
    assert excuse_for(tmp_path, "fault", stopped, [("late", 4.8, 0.2)])
    assert excuse_for(tmp_path, "fault", stopped, [("late", 4.8, 0.05)]) is None
    # Any other fault is the daemon's, whatever the SITL did.
    assert excuse_for(tmp_path, "fault", "servo 2 hardware error", [("stall", 4.8, 0.9)]) is None
