"""`aadc run` against a misbehaving `dxl-mockbus` (`--faults FILE`, `--faults-stdin`) and a
pymavlink autopilot: what the README promises for servo faults, in the real shell.

- start-up refuses a servo of another model and a servo with a hardware error;
- servos without Fast Sync Read: the daemon falls back to Sync Read and flies;
- a silent servo and a second of corrupt replies are each a fault (AADC_STATE 3, STATUSTEXT),
  which clears by the README's rule (AADC_ENABLE 0 once the servos answer cleanly again);
- an overload is a fault naming the servo;
- a servo that reboots mid-flight (torque off, profile lost) is a fault naming it (its
  Torque Enable read back); the fault torques it on again with its profile, and once cleared
  the arm swings again without another fault;
- SIGTERM and SIGINT leave the arm held: torque on, the last goal kept (read back from the
  mock's registers with ROBOTIS's SDK after the daemon has exited).
"""

import contextlib
import signal
import subprocess
import time

import pytest
from daemon_peers import AP_SYSID, BASE_CONFIG, BIN_DIR, DAEMON_COMP, HOVER_PWM, Autopilot, mavutil, start_daemon, start_mockbus
from dynamixel_sdk import COMM_SUCCESS, PacketHandler, PortHandler

import dynamixel_sdk.port_handler as sdk_port

sdk_port.LATENCY_TIMER = 50  # a pty on a loaded CI machine can be late (see test_dxl_sdk)

TORQUE_ENABLE, PROFILE_ACCELERATION, GOAL_POSITION, PRESENT_POSITION = 64, 108, 116, 132
SERVO_IDS = [11, 12, 13, 14, 15]


def state_is(ap, value, seconds):
    return ap.pump(
        seconds, lambda m: m.get_type() == "NAMED_VALUE_FLOAT" and m.name == "AADC_STATE" and m.value == value
    )


def set_enable(ap, value):
    ap.mav.mav.param_set_send(AP_SYSID, DAEMON_COMP, b"AADC_ENABLE", value, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)


def texts_since(ap, t):
    return [m.text for when, m in ap.received if when >= t and m.get_type() == "STATUSTEXT"]


def cue(bus, fault):
    """One fault for `dxl-mockbus --faults-stdin`, its times counting from now."""
    bus.stdin.write(fault + "\n")
    bus.stdin.flush()


@contextlib.contextmanager
def swinging_with_cues(tmp_path):
    """The daemon active against `dxl-mockbus --faults-stdin`; yields (autopilot, bus, daemon)."""
    buses = []
    with start_daemon(tmp_path, buses=buses, bus_args=["--faults-stdin"]) as (port, _, run):
        (bus,) = buses
        ap = Autopilot(port)
        active(ap)
        yield ap, bus, run


def active(ap):
    assert ap.pump(5, lambda m: ap.from_daemon(m, "HEARTBEAT") and m.get_srcSystem() == AP_SYSID)
    set_enable(ap, 1.0)
    assert state_is(ap, 1.0, 8) is not None, "never active while enabled, armed and streaming"


@pytest.mark.parametrize(
    "fault, refusal",
    [
        ('ids = [13]\nkind = "model"\nmodel = 1060', "servo 13 is model 1060, expected an XM430-W350"),
        ('ids = [12]\nkind = "overload"', "servo 12 reports a hardware error"),
    ],
)
def test_start_up_refuses_a_wrong_model_and_a_hardware_error(tmp_path, fault, refusal):
    faults = tmp_path / "faults.toml"
    faults.write_text(f"[[fault]]\nat_s = 0.0\n{fault}\n")
    link = tmp_path / "ttyDXL"
    bus = start_mockbus(link, ["--faults", str(faults)])
    try:
        config = tmp_path / "aadc.toml"
        config.write_text(BASE_CONFIG)
        run = subprocess.run(
            [str(BIN_DIR / "aadc"), "run", "--config", str(config), "--log-dir", str(tmp_path / "logs"),
             "--mavlink", "udpin:127.0.0.1:0", "--servo", str(link)],
            capture_output=True, text=True, timeout=60,
        )
        assert run.returncode != 0 and refusal in run.stderr, run.stderr
        assert "aadc run: ready" not in run.stderr
        # Nothing was switched on.
        port = PortHandler(str(link))
        assert port.openPort() and port.setBaudRate(1_000_000)
        ph = PacketHandler(2.0)
        for dxl_id in SERVO_IDS:
            torque, result, _ = ph.read1ByteTxRx(port, dxl_id, TORQUE_ENABLE)
            assert (result, torque) == (COMM_SUCCESS, 0), dxl_id
        port.closePort()
    finally:
        bus.terminate()
        bus.wait(timeout=10)


def test_servos_without_fast_sync_read_fall_back_to_sync_read_and_fly(tmp_path):
    faults = tmp_path / "faults.toml"
    faults.write_text('[[fault]]\nat_s = 0.0\nids = [12]\nkind = "no_fast_read"\n')
    with start_daemon(tmp_path, bus_args=["--faults", str(faults)]) as (port, _, run):
        ap = Autopilot(port)
        active(ap)
        t = time.monotonic()
        ap.pump(2)
        assert not [m for when, m in ap.received if when >= t and m.get_type() == "NAMED_VALUE_FLOAT"
                    and m.name == "AADC_STATE" and m.value != 1.0], "left the active state on Sync Read"
    stderr = (tmp_path / "aadc-run.stderr").read_text()
    assert "Fast Sync Read not answered: using Sync Read" in stderr, stderr
    assert "Plain Sync Read" in stderr, stderr


def test_a_silent_servo_and_corrupt_replies_are_faults_that_clear_by_the_readme_rule(tmp_path):
    with swinging_with_cues(tmp_path) as (ap, bus, run):
        for fault, cause in [
            ('{ at_s = 0.0, until_s = 1.0, ids = [13], kind = "silent" }', "servo 13"),
            ('{ at_s = 0.0, until_s = 1.0, kind = "corrupt" }', "servo"),
        ]:
            t = time.monotonic()
            cue(bus, fault)
            assert state_is(ap, 3.0, 3) is not None, f"{fault}: no fault; {texts_since(ap, t)}"
            t_fault = ap.received[-1][0]
            assert t_fault - t < 0.9, f"{fault}: the fault came {t_fault - t:.2f} s after the cue"
            ap.pump(0.3)
            assert any("-> fault" in x and cause in x for x in texts_since(ap, t)), texts_since(ap, t)
            # Latched while enabled, even once the servos answer again.
            ap.pump(max(0.0, t + 1.5 - time.monotonic()))
            assert state_is(ap, 3.0, 0.5) is not None, "the fault cleared while still enabled"
            set_enable(ap, 0.0)
            assert state_is(ap, 0.0, 3) is not None, f"{fault}: the fault did not clear with AADC_ENABLE 0"
            active(ap)
    assert run.returncode == 0


def test_an_overload_while_swinging_is_a_fault_naming_the_servo(tmp_path):
    with swinging_with_cues(tmp_path) as (ap, bus, _):
        t = time.monotonic()
        cue(bus, '{ at_s = 0.0, ids = [12], kind = "overload" }')
        assert state_is(ap, 3.0, 3) is not None, texts_since(ap, t)
        ap.pump(0.3)
        assert any("-> fault" in x and "servo 12" in x for x in texts_since(ap, t)), texts_since(ap, t)
        # An overload stands until the servo reboots: AADC_ENABLE 0 does not clear it.
        set_enable(ap, 0.0)
        ap.pump(1.0)
        assert state_is(ap, 3.0, 0.5) is not None


def test_a_servo_that_reboots_mid_flight_is_a_fault_that_restores_its_torque(tmp_path):
    buses = []
    link = tmp_path / "ttyDXL"
    with start_daemon(tmp_path, buses=buses, bus_args=["--faults-stdin"]) as (port, _, run):
        (bus,) = buses
        ap = Autopilot(port)
        active(ap)
        ap.pump(1.0)
        t = time.monotonic()
        cue(bus, '{ at_s = 0.0, ids = [12], kind = "reboot" }')
        # At rest where it was sent (the mock does not sag under gravity): noticed by its
        # Torque Enable, read every 0.1 s, not by its position (1.5 s: a loaded test machine).
        assert state_is(ap, 3.0, 1.5) is not None, texts_since(ap, t)
        ap.pump(0.3)
        assert "AADC: active -> fault: servo 12 torque off" in texts_since(ap, t), texts_since(ap, t)
        # A roll torque (motors 1 and 2 sit at +-90 degrees), for the swing once cleared.
        ap.pwm = [HOVER_PWM + 60, HOVER_PWM - 60] + [HOVER_PWM] * 4
        set_enable(ap, 0.0)
        assert state_is(ap, 0.0, 3) is not None, texts_since(ap, t)
        active(ap)
        # Swinging again under the same torque: servo 12 follows, no new fault.
        t_active = time.monotonic()
        ap.pump(5.0)
        again = [x for x in texts_since(ap, t_active) if "-> fault" in x]
        assert not again, again
        run.send_signal(signal.SIGTERM)
        assert run.wait(timeout=10) == 0
        sdk = PortHandler(str(link))
        assert sdk.openPort() and sdk.setBaudRate(1_000_000)
        ph = PacketHandler(2.0)
        for _ in range(5):
            torque, result, _ = ph.read1ByteTxRx(sdk, 12, TORQUE_ENABLE)
            if result == COMM_SUCCESS:
                break
        for _ in range(5):
            accel, result_accel, _ = ph.read4ByteTxRx(sdk, 12, PROFILE_ACCELERATION)
            if result_accel == COMM_SUCCESS:
                break
        sdk.closePort()
        assert (result, torque) == (COMM_SUCCESS, 1)
        assert (result_accel, accel) == (COMM_SUCCESS, 13), "the profile is the configured one again"


@pytest.mark.parametrize("stop", [signal.SIGTERM, signal.SIGINT])
def test_sigterm_and_sigint_leave_the_arm_held_with_torque_on(tmp_path, stop):
    link = tmp_path / "ttyDXL"
    buses = []
    with start_daemon(tmp_path, buses=buses) as (port, _, run):
        ap = Autopilot(port)
        active(ap)
        ap.pump(1.0)
        run.send_signal(stop)
        assert run.wait(timeout=10) == 0
        # The bus outlives the daemon: read what the servos were left with.
        sdk = PortHandler(str(link))
        assert sdk.openPort() and sdk.setBaudRate(1_000_000)
        ph = PacketHandler(2.0)

        def read(how, dxl_id, address):
            # A pty on a loaded machine can miss the SDK's deadline: a few tries.
            for _ in range(5):
                value, result, _ = how(sdk, dxl_id, address)
                if result == COMM_SUCCESS:
                    return value
            raise AssertionError(f"servo {dxl_id} register {address}: no answer")

        def registers():
            return {
                dxl_id: (read(ph.read1ByteTxRx, dxl_id, TORQUE_ENABLE), read(ph.read4ByteTxRx, dxl_id, GOAL_POSITION))
                for dxl_id in SERVO_IDS
            }

        first = registers()
        time.sleep(0.5)
        second = registers()
        sdk.closePort()
    assert all(torque == 1 for torque, _ in first.values()), first
    assert first == second, "a goal changed after the daemon exited"
    # The goals held are the daemon's (the home pose puts joints 2 and 3 off the mock's
    # power-on 2048), not a reset.
    assert first[12][1] != 2048 and first[13][1] != 2048, first
