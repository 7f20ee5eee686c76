"""`aadc servo` against `dxl-mockbus`, as a person at the bench would use them."""

import subprocess

import pytest
from testbed import BIN_DIR


@pytest.fixture
def link(tmp_path):
    path = tmp_path / "ttyDXL"
    proc = subprocess.Popen(
        [str(BIN_DIR / "dxl-mockbus"), "--link", str(path), "--ids", "11,12,13,14,15"],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout.readline().strip() == "ready"
        yield path
    finally:
        proc.terminate()
        proc.wait(timeout=5)


def servo(link, *args):
    return subprocess.run(
        [str(BIN_DIR / "aadc"), "servo", *args, "--servo", str(link), "--margin-ms", "100"],
        capture_output=True,
        text=True,
        timeout=30,
    )


def test_scan_lists_the_five_servos(link):
    r = servo(link, "scan")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert [int(line.split(":")[0].split()[1]) for line in lines] == [11, 12, 13, 14, 15]
    assert all("model 1020 (XM430-W350)" in line for line in lines)


def test_setup_changes_then_finds_nothing_to_change(link):
    first = servo(link, "setup")
    assert first.returncode == 0, first.stderr
    assert "ID 15: Return Delay Time 250 -> 0, Operating Mode 3 -> 5" in first.stdout
    second = servo(link, "setup")
    assert second.returncode == 0, second.stderr
    assert second.stdout.count("already set up") == 5
    r = servo(link, "read", "12", "return_delay_time")
    assert r.stdout.strip() == "ID 12 Return Delay Time = 0 (0 µs)"


def test_write_read_and_refusals(link):
    assert servo(link, "write", "11", "torque_enable", "1").returncode == 0
    assert servo(link, "write", "11", "goal_position", "3072").returncode == 0
    refused = servo(link, "write", "11", "goal_position", "5000")
    assert refused.returncode == 1 and "data limit error (6)" in refused.stderr
    locked = servo(link, "write", "11", "operating_mode", "1")
    assert locked.returncode == 1 and "access error (7)" in locked.stderr
    silent = servo(link, "ping", "3")
    assert silent.returncode == 1 and "no reply" in silent.stderr
    assert servo(link, "reboot", "11").returncode == 0
    assert servo(link, "read", "11", "torque_enable").stdout.strip() == "ID 11 Torque Enable = 0"
