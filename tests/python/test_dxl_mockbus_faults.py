"""`dxl-mockbus --faults FILE` seen through ROBOTIS's DynamixelSDK: each scripted fault shows
up as the SDK reports it on real hardware (alert bit, COMM_RX_CORRUPT, COMM_RX_TIMEOUT, another
model number) at its time, and ends when the script says."""

import subprocess
import time

from dynamixel_sdk import COMM_RX_CORRUPT, COMM_RX_TIMEOUT, COMM_SUCCESS, PacketHandler, PortHandler

import dynamixel_sdk.port_handler as sdk_port

from test_dxl_sdk import BAUD, BIN_DIR, IDS, PRESENT_POSITION

sdk_port.LATENCY_TIMER = 50  # a pty on a loaded CI machine can be late (see test_dxl_sdk)

ALERT = 0x80  # the status packet's error byte while a hardware error stands

SCRIPT = """
[[fault]]
at_s = 0.0
ids = [14]
kind = "model"
model = 1060

[[fault]]
at_s = 0.5
ids = [12]
kind = "overload"

[[fault]]
at_s = 1.0
until_s = 2.0
kind = "corrupt"

[[fault]]
at_s = 2.5
until_s = 3.5
ids = [13]
kind = "silent"
"""


def start(tmp_path, script):
    link = tmp_path / "ttyDXL"
    faults = tmp_path / "faults.toml"
    faults.write_text(script)
    proc = subprocess.Popen(
        [str(BIN_DIR / "dxl-mockbus"), "--link", str(link), "--ids", ",".join(map(str, IDS)), "--faults", str(faults)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    return link, proc


def test_scripted_faults_happen_on_cue_and_end_on_cue(tmp_path):
    link, proc = start(tmp_path, SCRIPT)
    try:
        assert proc.stdout.readline().strip() == "ready"
        t0 = time.monotonic()
        port = PortHandler(str(link))
        assert port.openPort() and port.setBaudRate(BAUD)
        ph = PacketHandler(2.0)

        def read(dxl_id):
            _, result, error = ph.read4ByteTxRx(port, dxl_id, PRESENT_POSITION)
            return result, error

        def wait_until(t_s):
            time.sleep(max(0.0, t0 + t_s - time.monotonic()))

        model, result, _ = ph.ping(port, 14)
        assert (result, model) == (COMM_SUCCESS, 1060)
        assert read(12) == (COMM_SUCCESS, 0)

        wait_until(0.7)
        assert read(12) == (COMM_SUCCESS, ALERT), "the overload sets the alert bit"
        assert read(11) == (COMM_SUCCESS, 0)

        wait_until(1.2)
        assert read(11)[0] == COMM_RX_CORRUPT
        assert read(15)[0] == COMM_RX_CORRUPT

        wait_until(2.2)
        assert read(11) == (COMM_SUCCESS, 0), "the corruption ends at until_s"
        assert read(12) == (COMM_SUCCESS, ALERT), "a hardware error stays until a reboot"

        wait_until(2.7)
        assert read(13)[0] == COMM_RX_TIMEOUT
        assert read(11) == (COMM_SUCCESS, 0)

        wait_until(3.7)
        assert read(13) == (COMM_SUCCESS, 0), "the silent servo comes back"
        assert ph.reboot(port, 12)[0] == COMM_SUCCESS
        time.sleep(0.05)
        assert read(12) == (COMM_SUCCESS, 0), "a reboot clears the overload"
        port.closePort()
    finally:
        proc.terminate()
        _, stderr = proc.communicate(timeout=5)
    for line in ["servo 12: overload", "every servo: corrupt starts", "every servo: corrupt ends", "servo 13: silent ends"]:
        assert line in stderr, stderr


def test_a_bad_script_is_refused_with_the_fault_and_the_reason(tmp_path):
    for script, reason in [
        ('[[fault]]\nat_s = 1.0\nkind = "overload"\nuntil_s = 2.0\n', "fault 1: until_s"),
        ('[[fault]]\nat_s = 1.0\nids = [40]\nkind = "silent"\n', "servo 40 is not on the bus"),
        ('[[fault]]\nat_s = 1.0\nkind = "melt"\n', "melt"),
    ]:
        _, proc = start(tmp_path, script)
        out, err = proc.communicate(timeout=10)
        assert proc.returncode == 1 and out == "", (out, err)
        assert "faults.toml" in err and reason in err, err
