"""`aadc doctor` against `aadc-sitl`: the simulated PX4-like vehicle (hovering, armed) and its
servo bus. The SITL's own physics decide whether the motor outputs hold the weight. A UDP relay
between the SITL and the doctor stands for a link that loses one stream (a MAVLink router
filter, an instance out of bandwidth): the doctor must name that stream."""

import os
import select
import socket
import subprocess
import threading
import time

os.environ["MAVLINK20"] = "1"
import pytest  # noqa: E402
from dynamixel_sdk import PacketHandler, PortHandler  # noqa: E402
from test_doctor import write_with_retries  # noqa: E402
from testbed import BIN_DIR, free_udp_port


SCENARIO = """
name = "doctor-hover"
duration_s = 600.0
settle_s = 0.0
load_kg = 0.4
"""


def frames(datagram):
    """Splits a datagram into MAVLink frames: (message id, bytes); unknown bytes stay whole."""
    i = 0
    while i < len(datagram):
        magic = datagram[i]
        if magic == 0xFD and i + 10 <= len(datagram):
            length, incompat = datagram[i + 1], datagram[i + 2]
            msg_id = int.from_bytes(datagram[i + 7 : i + 10], "little")
            end = i + 12 + length + (13 if incompat & 1 else 0)
        elif magic == 0xFE and i + 6 <= len(datagram):
            msg_id, end = datagram[i + 5], i + 8 + datagram[i + 1]
        else:
            yield None, datagram[i:]
            return
        yield msg_id, datagram[i:end]
        i = end


class Relay(threading.Thread):
    """Forwards between the SITL's onboard link and the doctor, dropping `drop` message ids."""

    def __init__(self, sitl_side_port, doctor_port, drop=()):
        super().__init__(daemon=True)
        self.from_sitl = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.from_sitl.bind(("127.0.0.1", sitl_side_port))
        self.to_doctor = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.to_doctor.bind(("127.0.0.1", 0))
        self.doctor = ("127.0.0.1", doctor_port)
        self.drop = set(drop)
        self.sitl = None
        self.dropped = 0
        self.stop = threading.Event()

    def run(self):
        while not self.stop.is_set():
            ready, _, _ = select.select([self.from_sitl, self.to_doctor], [], [], 0.05)
            for sock in ready:
                data, addr = sock.recvfrom(65536)
                if sock is self.from_sitl:
                    self.sitl = addr
                    kept = b"".join(f for mid, f in frames(data) if mid not in self.drop)
                    self.dropped += len(data) - len(kept)
                    if kept:
                        self.to_doctor.sendto(kept, self.doctor)
                elif self.sitl is not None:
                    self.from_sitl.sendto(data, self.sitl)


def start_sitl(tmp_path, extra=()):
    scenario = tmp_path / "hover.toml"
    scenario.write_text(SCENARIO)
    onboard, gcs = free_udp_port(), free_udp_port()
    link = tmp_path / "ttySITL"
    proc = subprocess.Popen(
        [
            BIN_DIR / "aadc-sitl", "--scenario", scenario, "--autopilot", f"udpout:127.0.0.1:{onboard}",
            "--gcs", f"udpin:127.0.0.1:{gcs}", "--servo-link", link, "--speed", "1", *extra,
        ],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    assert proc.stdout.readline().strip() == "ready"
    # What `aadc servo setup` (or the daemon's start-up) does: Return Delay Time 0 on every servo.
    port = PortHandler(str(link))
    assert port.openPort() and port.setBaudRate(1_000_000)
    for servo in [11, 12, 13, 14, 15]:
        assert write_with_retries(PacketHandler(2.0), port, servo, 9, 0) == (0, 0), servo
    port.closePort()
    return proc, onboard, link


@pytest.fixture
def sitl(tmp_path):
    proc, onboard, link = start_sitl(tmp_path)
    yield onboard, link
    proc.terminate()
    proc.wait(timeout=10)


# An ArduPilot with its motors on outputs 3-8 and a flatter thrust curve than the default.
ARDUPILOT = ["--autopilot-kind", "ardupilot", "--param", "MOT_THST_EXPO=0.3"] + [
    a for n in range(1, 9) for a in ("--param", f"SERVO{n}_FUNCTION={30 + n if n >= 3 else 0}")
]


@pytest.fixture
def ardupilot_sitl(tmp_path):
    proc, onboard, link = start_sitl(tmp_path, ARDUPILOT)
    yield onboard, link
    proc.terminate()
    proc.wait(timeout=10)


def run_doctor(sitl, drop=(), config=None):
    onboard, link = sitl
    doctor_port = free_udp_port()
    relay = Relay(onboard, doctor_port, drop)
    relay.start()
    try:
        start = time.monotonic()
        done = subprocess.run(
            [BIN_DIR / "aadc", "doctor", "--mavlink", f"udpin:127.0.0.1:{doctor_port}", "--servo", link]
            + (["--config", config] if config else []),
            capture_output=True, text=True, timeout=30,
        )
        return done, time.monotonic() - start, relay
    finally:
        relay.stop.set()
        relay.join()


def problems(out):
    return [line for line in out.splitlines() if line.startswith("PROBLEM")]


def test_the_hovering_sitl_is_ready(sitl):
    done, took, _ = run_doctor(sitl)
    assert done.returncode == 0, done.stdout + done.stderr
    # The SITL's motors hold its weight: the torque source agrees with the hover thrust.
    assert "ok      torque source" in done.stdout, done.stdout
    assert "(PX4), armed" in done.stdout
    # The hovering SITL answers the daemon's request for its landed state.
    assert "ok      landed state: the autopilot reports its landed state (IN_AIR)" in done.stdout, done.stdout
    assert took < 5.0, took


def test_a_stream_lost_on_the_way_is_named(sitl):
    done, took, relay = run_doctor(sitl, drop=[375])
    assert relay.dropped > 0, "the SITL must have sent ACTUATOR_OUTPUT_STATUS for the relay to drop"
    assert done.returncode != 0
    p = problems(done.stdout)
    assert len(p) == 1, done.stdout
    assert "ACTUATOR_OUTPUT_STATUS does not arrive" in p[0], done.stdout
    assert "skipped torque source" in done.stdout
    assert took < 5.0, took


def test_an_ardupilot_read_as_the_paper_vehicle_is_told_key_values_and_fix(ardupilot_sitl):
    """The doctor reads the autopilot's SERVOn_FUNCTION and MOT_* parameters: the default
    configuration (ACTUATOR_OUTPUT_STATUS, outputs 1-6, speed_linear) disagrees with all three."""
    done, _, _ = run_doctor(ardupilot_sitl)
    assert done.returncode != 0
    p = [line for line in problems(done.stdout) if "motor outputs" in line]
    assert any("does not send ACTUATOR_OUTPUT_STATUS" in line for line in p), done.stdout
    assert any(
        "vehicle.output_channels = [1, 2, 3, 4, 5, 6], the autopilot has the motors on outputs [3, 4, 5, 6, 7, 8]"
        in line for line in p
    ), done.stdout
    assert "set vehicle.output_channels = [3, 4, 5, 6, 7, 8]" in done.stdout
    assert "MOT_THST_EXPO = 0.3" in done.stdout, done.stdout
    assert 'set vehicle.thrust_model = "ardupilot"' in done.stdout, done.stdout


def ardupilot_config(tmp_path):
    """The daemon's configuration for the ARDUPILOT vehicle as it is."""
    config = tmp_path / "ardupilot.toml"
    config.write_text(
        """
[mavlink]
torque_source = "servo_output_raw"
[vehicle]
output_channels = [3, 4, 5, 6, 7, 8]
thrust_model = "ardupilot"
thrust_expo = 0.3
"""
    )
    return config


def test_an_ardupilot_configured_as_it_is_is_ready(ardupilot_sitl, tmp_path):
    config = ardupilot_config(tmp_path)
    done, took, _ = run_doctor(ardupilot_sitl, config=config)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "(ArduPilot), armed" in done.stdout
    assert "ok      motor outputs" in done.stdout, done.stdout
    # Through ArduPilot's curve the hover pulses carry the vehicle's weight.
    assert "ok      torque source" in done.stdout, done.stdout
    assert took < 5.0, took


def notes(out):
    return [line for line in out.splitlines() if line.startswith("note")]


def doctor_on_sitl(tmp_path, extra, config=None):
    proc, onboard, link = start_sitl(tmp_path, extra)
    try:
        done, _, _ = run_doctor((onboard, link), config=config)
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    return done


def test_the_doctor_reads_px4s_tuning_and_names_an_integrator_limit_below_the_arms_load(tmp_path):
    """The SITL's PX4 cascade serves its parameters and flies what it serves: with
    MC_PR_INT_LIM below the 0.080 its pitch integrator holds with the arm at home, the doctor
    says so from the value it read; the other tuning it read at PX4's defaults is fine."""
    done = doctor_on_sitl(tmp_path, ["--controller", "px4", "--param", "MC_PR_INT_LIM=0.05"])
    assert done.returncode == 0, done.stdout + done.stderr  # a note never refuses
    n = notes(done.stdout)
    assert len(n) == 1, done.stdout
    assert "MC_PR_INT_LIM = 0.05" in n[0] and "cannot hold it" in n[0], done.stdout
    assert "MC_PITCHRATE_I = 0.2 (1.0× the default 0.2)" in done.stdout, done.stdout
    assert "MPC_XY_P = 0.95, MPC_XY_VEL_P_ACC = 1.8" in done.stdout, done.stdout
    # The SITL has no MC_AIRMODE to read.
    assert "did not answer for MC_AIRMODE" in done.stdout, done.stdout
    # At the defaults nothing is noted.
    done = doctor_on_sitl(tmp_path, ["--controller", "px4"])
    assert notes(done.stdout) == [], done.stdout
    assert "MC_PR_INT_LIM = 0.3 (default 0.3)" in done.stdout, done.stdout


def test_the_doctor_reads_ardupilots_tuning_and_names_a_soft_position_loop(tmp_path):
    config = ardupilot_config(tmp_path)
    extra = ARDUPILOT + ["--controller", "ardupilot", "--param", "PSC_POSXY_P=0.4"]
    done = doctor_on_sitl(tmp_path, extra, config=config)
    assert done.returncode == 0, done.stdout + done.stderr
    n = notes(done.stdout)
    assert len(n) == 1, done.stdout
    assert "PSC_POSXY_P = 0.4, PSC_VELXY_P = 2" in n[0] and "0.40× the default" in n[0], done.stdout
    assert "ATC_RAT_PIT_IMAX = 0.5 (default 0.5)" in done.stdout, done.stdout
    assert not any("MC_" in line for line in done.stdout.splitlines() if "tuning" in line)
