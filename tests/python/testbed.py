"""What every Python test needs from the machine: where the checkout and the binaries are,
a free local port, and MAVProxy (the ground station some tests drive).

`AADC_BIN_DIR` (tests/run sets it) names the folder of `aadc`, `aadc-sitl` and `dxl-mockbus`;
a relative one is taken from the checkout's root, so a test reads the same binaries from
whatever folder pytest was started in. Without it: the debug build, `target/debug`.
"""

import os
import shutil
import socket
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
BIN_DIR = Path(os.environ.get("AADC_BIN_DIR", ROOT / "target" / "debug"))
if not BIN_DIR.is_absolute():
    BIN_DIR = ROOT / BIN_DIR


def free_port(kind):
    """A port on 127.0.0.1 that no socket of `kind` (socket.SOCK_DGRAM, SOCK_STREAM) holds."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_udp_port():
    return free_port(socket.SOCK_DGRAM)


def free_tcp_port():
    return free_port(socket.SOCK_STREAM)


def mavproxy():
    """The path of MAVProxy's script in this interpreter's environment (run it with
    sys.executable); skips the calling test where it is not installed."""
    path = shutil.which("mavproxy.py", path=str(Path(sys.executable).parent))
    if path is None:
        pytest.skip("MAVProxy is not installed (tests/python/requirements.txt pins it)")
    return path
