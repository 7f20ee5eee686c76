"""End to end, as separate processes: `aadc run` against `aadc-sitl` playing each autopilot,
with the motors on other outputs and another thrust curve than the paper vehicle's. The daemon,
configured as that autopilot is (its torque source, `vehicle.output_channels`,
`vehicle.thrust_model`), must rebuild the propellers' torque from what the autopilot really
sends (PX4: ACTUATOR_OUTPUT_STATUS in µs; ArduPilot: ESC_TELEMETRY_1_TO_4 and 5_TO_8, rpm by
output channel), so that its disturbance estimate (the flight log's τ̂_lum, swing off) follows
the scenario's true disturbance from the SITL's truth file; and the same for the example quad-X
(deploy/quad-x.toml) given to both. A 12 s scenario per flight.
"""

import signal
import subprocess
import time
import tomllib

import pytest
import sitl_truth
from testbed import ROOT, BIN_DIR, free_udp_port

SCENARIO = ROOT / "tests" / "scenarios" / "replay-short.toml"
SETTLE_S = tomllib.loads(SCENARIO.read_text())["settle_s"]

PX4 = {
    "sitl": ["--autopilot-kind", "px4", "--param", "THR_MDL_FAC=0.4",
             "--param", "PWM_MAIN_FUNC1=103", "--param", "PWM_MAIN_FUNC3=101"],
    "config": """
[mavlink]
torque_source = "actuator_output_status"
[vehicle]
output_channels = [3, 2, 1, 4, 5, 6]
thrust_model = "px4"
thr_mdl_fac = 0.4
""",
}
ARDUPILOT = {
    "sitl": ["--autopilot-kind", "ardupilot"]
    + [a for n in range(1, 9) for a in ("--param", f"SERVO{n}_FUNCTION={30 + n if n >= 3 else 0}")],
    "config": """
[mavlink]
torque_source = "esc_telemetry"
[vehicle]
output_channels = [3, 4, 5, 6, 7, 8]
thrust_model = "ardupilot"
""",
}

# The example quad-X on PX4 as `aadc-sitl --config` builds it: four rotors on outputs 1-4, the
# daemon configured with the same [vehicle] table.
QUAD_X = ROOT / "deploy" / "quad-x.toml"
QUAD = {
    "sitl": ["--autopilot-kind", "px4", "--config", str(QUAD_X)],
    "config": """
[mavlink]
torque_source = "actuator_output_status"
[vehicle]"""
    + QUAD_X.read_text().split("[vehicle]", 1)[1].split("\n[", 1)[0],
}


def fly(tmp, kind):
    onboard = free_udp_port()
    config = tmp / "aadc.toml"
    # The servo pty is served by another process on a shared machine: as test_e2e_sim2.py.
    config.write_text(kind["config"] + "\n[servos]\nread_timeout_ms = 100\n")
    sitl = subprocess.Popen(
        [
            str(BIN_DIR / "aadc-sitl"), "--scenario", str(SCENARIO), "--speed", "1",
            "--autopilot", f"udpout:127.0.0.1:{onboard}",
            "--gcs", f"udpin:127.0.0.1:{free_udp_port()}",
            "--servo-link", str(tmp / "arm"), "--truth-out", str(tmp / "truth.csv"),
        ] + kind["sitl"],
        stdout=subprocess.PIPE, stderr=open(tmp / "sitl.err", "w"), text=True,
    )
    daemon = None
    try:
        assert sitl.stdout.readline().strip() == "ready", (tmp / "sitl.err").read_text()
        ready_s = time.monotonic()
        daemon = subprocess.Popen(
            [
                str(BIN_DIR / "aadc"), "run", "--config", str(config),
                "--mavlink", f"udpin:127.0.0.1:{onboard}", "--servo", str(tmp / "arm"),
                "--log-dir", str(tmp / "log"),
            ],
            stdout=subprocess.DEVNULL, stderr=open(tmp / "daemon.err", "w"),
        )
        daemon_start_s = time.monotonic()
        assert sitl.wait(timeout=60) == 0, (tmp / "sitl.err").read_text()
        daemon.send_signal(signal.SIGTERM)
        assert daemon.wait(timeout=10) == 0, (tmp / "daemon.err").read_text()
    finally:
        for p in (daemon, sitl):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
    truth = sitl_truth.read(tmp / "truth.csv")
    (log_file,) = list((tmp / "log").glob("*.csv"))
    log = sitl_truth.read(log_file)
    return truth, log, daemon_start_s - ready_s


def tracking_error(truth, log, offset_s):
    """RMS of τ̂_lum − disturbance (roll, pitch) over the disturbed part, and the disturbance's."""
    err, dist, n = sitl_truth.estimate_error(
        truth,
        log[::10],
        lambda r: float(r["t_s"]) + offset_s - SETTLE_S,
        (1.5, 9.0),
        # Idle (swing off, data fresh): a servo fault or a failsafe on a starved shared machine
        # (the SITL's own stalls) says nothing about how the motors were read.
        keep=lambda r: r["tau_lum_x_nm"] != "" and r["state"] == "idle",
    )
    assert n > 40, f"{n} idle samples in the disturbed part"
    return err, dist


@pytest.mark.parametrize("name,kind", [("px4", PX4), ("ardupilot", ARDUPILOT), ("quad-x", QUAD)])
def test_the_daemon_reads_each_autopilot_and_tracks_the_true_disturbance(tmp_path, name, kind):
    truth, log, offset_s = fly(tmp_path, kind)
    err, dist = tracking_error(truth, log, offset_s)
    print(f"{name}: τ̂ error RMS {err:.3f} N·m against the disturbance's {dist:.3f}")
    # The observer's lag at its 8 rad/s bandwidth is most of the error (the in-process replay
    # of this scenario: 0.10-0.12 of 0.90 N·m); a torque misread (normalised for µs, wrong
    # channels) leaves an estimate off by the hover torque, several times the disturbance.
    assert err < 0.25 * dist, (err, dist)
