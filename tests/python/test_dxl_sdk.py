"""ROBOTIS's own DynamixelSDK (dynamixel-sdk, pinned) drives `dxl-mockbus` over its pty.

An independent peer: if the mock's framing, CRC, stuffing, Fast Sync Read layout, timing
or error codes were wrong, the SDK would report COMM_RX_CORRUPT, timeouts or wrong values.
"""

import subprocess
import time

import pytest
from dynamixel_sdk import (
    COMM_RX_TIMEOUT,
    COMM_SUCCESS,
    GroupBulkRead,
    GroupSyncRead,
    GroupSyncWrite,
    PacketHandler,
    PortHandler,
)

import dynamixel_sdk.port_handler as sdk_port
from testbed import BIN_DIR

# The SDK waits 2 × LATENCY_TIMER (16 ms, an FTDI's default) + 2 ms beyond the wire time.
# A pty on a loaded two-core CI machine can be late by more than that; give it 50 ms.
sdk_port.LATENCY_TIMER = 50

IDS = [11, 12, 13, 14, 15]
BAUD = 1_000_000

# XM430-W350 control table (e-manual).
MODEL_NUMBER, RETURN_DELAY, DRIVE_MODE, OPERATING_MODE = 0, 9, 10, 11
TORQUE_ENABLE, LED, POSITION_P_GAIN, GOAL_PWM, GOAL_CURRENT = 64, 65, 84, 100, 102
PROFILE_ACCELERATION, PROFILE_VELOCITY, GOAL_POSITION = 108, 112, 116
MOVING, PRESENT_POSITION = 122, 132
ERR_DATA_RANGE, ERR_DATA_LIMIT, ERR_ACCESS = 4, 6, 7


@pytest.fixture
def bus(tmp_path):
    """A running dxl-mockbus; yields (port, packet handler)."""
    link = tmp_path / "ttyDXL"
    proc = subprocess.Popen(
        [str(BIN_DIR / "dxl-mockbus"), "--link", str(link), "--ids", ",".join(map(str, IDS)), "--baud", str(BAUD)],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout.readline().strip() == "ready"
        port = PortHandler(str(link))
        assert port.openPort()
        assert port.setBaudRate(BAUD)
        yield port, PacketHandler(2.0)
        port.closePort()
    finally:
        proc.terminate()
        proc.wait(timeout=5)
    assert not link.exists(), "dxl-mockbus removes its link on SIGTERM"


def ok(result, error=0):
    assert result == COMM_SUCCESS, f"comm result {result}"
    assert error == 0, f"servo error {error}"


def test_ping_and_broadcast_ping(bus):
    port, ph = bus
    model, result, error = ph.ping(port, 11)
    ok(result, error)
    assert model == 1020
    _, result, _ = ph.ping(port, 20)
    assert result == COMM_RX_TIMEOUT
    found, result = ph.broadcastPing(port)
    ok(result)
    assert sorted(found) == IDS
    assert all(found[i][0] == 1020 and found[i][1] >= 45 for i in IDS)


def test_read_and_write_1_2_and_4_byte_registers(bus):
    port, ph = bus
    value, result, error = ph.read2ByteTxRx(port, 12, MODEL_NUMBER)
    ok(result, error)
    assert value == 1020
    value, result, error = ph.read1ByteTxRx(port, 12, RETURN_DELAY)
    ok(result, error)
    assert value == 250, "factory default 500 µs"
    ok(*ph.write1ByteTxRx(port, 12, LED, 1))
    assert ph.read1ByteTxRx(port, 12, LED)[0] == 1
    ok(*ph.write2ByteTxRx(port, 12, POSITION_P_GAIN, 640))
    assert ph.read2ByteTxRx(port, 12, POSITION_P_GAIN)[0] == 640
    ok(*ph.write4ByteTxRx(port, 12, PROFILE_VELOCITY, 32767))
    assert ph.read4ByteTxRx(port, 12, PROFILE_VELOCITY)[0] == 32767
    # Goal PWM -1 and Goal Current -3 in one write: bytes FF FF FD FF, stuffed both ways.
    ok(*ph.write4ByteTxRx(port, 12, GOAL_PWM, 0xFFFDFFFF))
    assert ph.read4ByteTxRx(port, 12, GOAL_PWM)[0] == 0xFFFDFFFF
    assert ph.read2ByteTxRx(port, 12, GOAL_CURRENT)[0] == 0xFFFD


def test_error_codes(bus):
    port, ph = bus
    ok(*ph.write1ByteTxRx(port, 13, TORQUE_ENABLE, 1))
    result, error = ph.write1ByteTxRx(port, 13, OPERATING_MODE, 4)
    assert result == COMM_SUCCESS and error & 0x7F == ERR_ACCESS, "EEPROM write with torque on"
    result, error = ph.write4ByteTxRx(port, 13, GOAL_POSITION, 5000)
    assert result == COMM_SUCCESS and error & 0x7F == ERR_DATA_LIMIT, "goal beyond Max Position Limit"
    result, error = ph.write4ByteTxRx(port, 13, PRESENT_POSITION, 0)
    assert result == COMM_SUCCESS and error & 0x7F == ERR_ACCESS, "read-only register"
    ok(*ph.write1ByteTxRx(port, 13, TORQUE_ENABLE, 0))
    result, error = ph.write1ByteTxRx(port, 13, RETURN_DELAY, 255)
    assert result == COMM_SUCCESS and error & 0x7F == ERR_DATA_RANGE
    ok(*ph.write1ByteTxRx(port, 13, RETURN_DELAY, 0))


def move_joints(port, ph, goals, profile_ms=200):
    """Time-based profiles of `profile_ms`, torque on, one Sync Write of the goals."""
    for dxl_id in goals:
        ok(*ph.write1ByteTxRx(port, dxl_id, DRIVE_MODE, 4))
        ok(*ph.write4ByteTxRx(port, dxl_id, PROFILE_VELOCITY, profile_ms))
        ok(*ph.write4ByteTxRx(port, dxl_id, PROFILE_ACCELERATION, 50))
        ok(*ph.write1ByteTxRx(port, dxl_id, TORQUE_ENABLE, 1))
    writer = GroupSyncWrite(port, ph, GOAL_POSITION, 4)
    for dxl_id, raw in goals.items():
        assert writer.addParam(dxl_id, list(raw.to_bytes(4, "little")))
    ok(writer.txPacket())


def test_sync_write_then_sync_read_and_fast_sync_read(bus):
    port, ph = bus
    goals = {11: 2048, 12: 1500, 13: 2600, 14: 3100}
    move_joints(port, ph, goals, profile_ms=1000)
    reader = GroupSyncRead(port, ph, PRESENT_POSITION, 4)
    for dxl_id in goals:
        assert reader.addParam(dxl_id)
    time.sleep(0.1)
    ok(reader.txRxPacket())
    mid = {i: reader.getData(i, PRESENT_POSITION, 4) for i in goals}
    assert 1500 < mid[12] < 2048 and 2048 < mid[13] < 2600, f"moving along the profile: {mid}"
    assert ph.read1ByteTxRx(port, 12, MOVING)[0] == 1
    time.sleep(1.1)
    ok(reader.txRxPacket())
    assert {i: reader.getData(i, PRESENT_POSITION, 4) for i in goals} == goals
    ok(reader.fastSyncRead())
    assert {i: reader.getData(i, PRESENT_POSITION, 4) for i in goals} == goals
    assert ph.read1ByteTxRx(port, 12, MOVING)[0] == 0


def test_bulk_read_and_fast_bulk_read(bus):
    port, ph = bus
    move_joints(port, ph, {11: 1000})
    time.sleep(0.3)
    reader = GroupBulkRead(port, ph)
    assert reader.addParam(11, PRESENT_POSITION, 4)
    assert reader.addParam(12, MODEL_NUMBER, 2)
    assert reader.addParam(15, TORQUE_ENABLE, 1)
    for read in (reader.txRxPacket, reader.fastBulkRead):
        ok(read())
        assert reader.getData(11, PRESENT_POSITION, 4) == 1000
        assert reader.getData(12, MODEL_NUMBER, 2) == 1020
        assert reader.getData(15, TORQUE_ENABLE, 1) == 0
