"""`aadc run` when the servo device vanishes and comes back (the U2D2's USB cable pulled and
plugged in again, the udev link reappearing at the same path): the daemon faults, reopens the
port with a bounded back-off, runs the start-up checks again and leaves the fault by the
README's rule (AADC_ENABLE 0 and the servos answering cleanly)."""

import time

from daemon_peers import AP_SYSID, DAEMON_COMP, Autopilot, mavutil, start_daemon, start_mockbus


def state_is(value):
    return lambda m: m.get_type() == "NAMED_VALUE_FLOAT" and m.name == "AADC_STATE" and m.value == value


def test_the_daemon_reopens_a_servo_device_that_came_back(tmp_path):
    buses = []
    with start_daemon(tmp_path, buses=buses) as (port, _, run):
        ap = Autopilot(port)
        assert ap.pump(5, state_is(0)) is not None, "not idle at the start"

        buses[0].kill()  # the cable is pulled
        buses[0].wait(timeout=5)
        assert ap.pump(5, state_is(3)) is not None, "no fault when the servo device vanished"
        ap.pump(1)  # a while unplugged: reopening keeps failing

        buses.append(start_mockbus(tmp_path / "ttyDXL"))  # plugged in again, same path
        t_plug = time.monotonic()
        assert ap.pump(10, state_is(0)) is not None, "still in fault after the servos came back"
        recovered_s = time.monotonic() - t_plug
        assert recovered_s < 5, recovered_s

        # And it works again: enabled, armed and streaming, it goes active.
        ap.mav.mav.param_set_send(AP_SYSID, DAEMON_COMP, b"AADC_ENABLE", 1.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
        assert ap.pump(5, state_is(1)) is not None, "not active after the recovery"
        assert run.poll() is None
        stderr = (tmp_path / "aadc-run.stderr").read_text()
        assert "servo bus" in stderr and "reopened" in stderr, stderr
