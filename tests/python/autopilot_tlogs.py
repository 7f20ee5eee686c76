"""Telemetry logs as ground stations and companions record them, written with pymavlink's own
encoders: each record is the arrival time (8 bytes, big-endian µs since the UNIX epoch) and
one MAVLink frame as it came over the link (pymavlink's `mavfile.setup_logfile` and
MAVProxy's `mav.tlog` write exactly this).

The message sets are the ones the autopilots stream (../shared/reference/mavlink.md §2):
ArduPilot sends ATTITUDE (not ATTITUDE_QUATERNION unless a companion asks for it on its link),
RAW_IMU and SCALED_IMU2, SERVO_OUTPUT_RAW and, on a MAVLink 2 link, ESC_TELEMETRY_1_TO_4; PX4
sends ATTITUDE and ATTITUDE_QUATERNION, HIGHRES_IMU, ACTUATOR_OUTPUT_STATUS (when asked) and
SERVO_OUTPUT_RAW (and ESC_STATUS, left out here: pymavlink 2.4.50's dialects lack it, so the
peer could not read it back). Other systems on the link (a ground station, a companion, a
gimbal) send their own heartbeats and messages. A MAVLink 1 link (an old ArduPilot serial
link) carries no message with an id above 255.

The vehicle hovers with a slow roll/pitch wobble; its motors answer it, so a replay has a
disturbance-like signal to estimate. `boot_s` is the autopilot's time since boot at the
log's start: a log a GCS began mid-flight starts far from zero.
"""

import math
import os
import struct

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v10 import ardupilotmega as mav1
from pymavlink.dialects.v20 import ardupilotmega as mav2

START_UNIX_S = 1_797_000_000.0


class Sender:
    """One component's encoder: its own sequence numbers, MAVLink 1 or 2, optionally signed."""

    def __init__(self, system, component, v1=False, signing_key=None, link_id=0):
        dialect = mav1 if v1 else mav2
        self.mav = dialect.MAVLink(None, srcSystem=system, srcComponent=component)
        self.dialect = dialect
        self.v1 = v1
        if signing_key is not None:
            self.mav.signing.secret_key = signing_key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = link_id
            # 10 µs units since 2015-01-01, as a signing peer stamps its frames.
            self.mav.signing.timestamp = int((START_UNIX_S - 1_420_070_400) * 1e5)

    def frame(self, name, *args, **kwargs):
        msg = getattr(self.mav, f"{name.lower()}_encode")(*args, **kwargs)
        return msg.pack(self.mav)


class Log:
    """Records in arrival order; `frames` counts what was written by (system, component, type)."""

    def __init__(self):
        self.records = []  # (unix_us, frame bytes, (sys, comp, type))

    def add(self, t_s, sender, name, *args, **kwargs):
        frame = sender.frame(name, *args, **kwargs)
        self.records.append((int(round((START_UNIX_S + t_s) * 1e6)), frame, name))

    def sorted(self):
        return sorted(self.records, key=lambda r: r[0])

    def bytes(self):
        return b"".join(struct.pack(">Q", t) + f for t, f, _ in self.sorted())


def wobble(t_s):
    """Roll, pitch (rad) and their rates (rad/s): a slow swing the motors answer."""
    roll = 0.05 * math.sin(2 * math.pi * 0.3 * t_s)
    pitch = 0.04 * math.sin(2 * math.pi * 0.2 * t_s + 1.0)
    droll = 0.05 * 2 * math.pi * 0.3 * math.cos(2 * math.pi * 0.3 * t_s)
    dpitch = 0.04 * 2 * math.pi * 0.2 * math.cos(2 * math.pi * 0.2 * t_s + 1.0)
    return roll, pitch, droll, dpitch


def quaternion(roll, pitch, yaw):
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]


def motor_pulses(t_s, motors=6):
    """Each motor's pulse (µs) about a 1500 µs hover, leaning against the wobble."""
    roll, pitch, _, _ = wobble(t_s + 0.3)
    return [
        1500 + 120 * (roll * math.sin(2 * math.pi * i / motors) + pitch * math.cos(2 * math.pi * i / motors)) / 0.05
        for i in range(motors)
    ]


def every(rate_hz, duration_s, phase_s=0.0):
    n = int(duration_s * rate_hz)
    return [phase_s + i / rate_hz for i in range(n) if phase_s + i / rate_hz < duration_s]


def ardupilot(log, duration_s, boot_s=0.0, v1=False, system=1, quaternion_stream=False,
              extra1_hz=10.0, raw_sens_hz=2.0, rc_chan_hz=10.0, extra3_hz=2.0):
    """ArduPilot Copter as a GCS link hears it: its SRx_ stream groups at the GCS's rates.
    `quaternion_stream`: a companion asked for ATTITUDE_QUATERNION on this link."""
    ap = Sender(system, 1, v1=v1)
    d = ap.dialect
    for t in every(1.0, duration_s, 0.05):
        log.add(t, ap, "HEARTBEAT", d.MAV_TYPE_HEXAROTOR, d.MAV_AUTOPILOT_ARDUPILOTMEGA,
                d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | d.MAV_MODE_FLAG_SAFETY_ARMED, 5, d.MAV_STATE_ACTIVE)
        log.add(t + 0.001, ap, "SYS_STATUS", 0, 0, 0, 500, 15800, 2100, 87, 0, 0, 0, 0, 0, 0)
    for t in every(extra1_hz, duration_s, 0.01):
        roll, pitch, droll, dpitch = wobble(t)
        boot_ms = int((boot_s + t) * 1000)
        log.add(t, ap, "ATTITUDE", boot_ms, roll, pitch, 0.3, droll, dpitch, 0.0)
        log.add(t + 0.0005, ap, "AHRS2", roll, pitch, 0.3, 0, 0, 0)
        if quaternion_stream:
            log.add(t + 0.001, ap, "ATTITUDE_QUATERNION", boot_ms, *quaternion(roll, pitch, 0.3),
                    droll, dpitch, 0.0)
    for t in every(raw_sens_hz, duration_s, 0.02):
        boot_us = int((boot_s + t) * 1e6)
        log.add(t, ap, "RAW_IMU", boot_us, 2, -3, -1000, 1, 2, 0, 200, 10, -400)
        log.add(t + 0.0005, ap, "SCALED_IMU2", int((boot_s + t) * 1000), 2, -3, -1000, 1, 2, 0, 200, 10, -400)
        log.add(t + 0.001, ap, "SCALED_PRESSURE", int((boot_s + t) * 1000), 1001.2, 0.1, 2150)
    for t in every(rc_chan_hz, duration_s, 0.03):
        boot_us = int((boot_s + t) * 1e6)
        pulses = [int(p) for p in motor_pulses(t)] + [0, 0]
        log.add(t, ap, "SERVO_OUTPUT_RAW", boot_us & 0xFFFFFFFF, 0, *pulses)
        log.add(t + 0.0005, ap, "RC_CHANNELS", int((boot_s + t) * 1000), 8,
                *([1500] * 8 + [0] * 10), 255)
    for t in every(extra3_hz, duration_s, 0.04):
        log.add(t, ap, "SYSTEM_TIME", int((START_UNIX_S + t) * 1e6), int((boot_s + t) * 1000))
        log.add(t + 0.0005, ap, "VIBRATION", int((boot_s + t) * 1e6), 3.0, 3.1, 4.0, 0, 0, 0)
        if not v1:  # id 11030: MAVLink 2 only
            rpm = [int(4800 + 3 * (p - 1500)) for p in motor_pulses(t)[:4]]
            log.add(t + 0.001, ap, "ESC_TELEMETRY_1_TO_4", [30] * 4, [1580] * 4, [1200] * 4,
                    [500] * 4, rpm, [100] * 4)
    for t in every(3.0, duration_s, 0.06):
        log.add(t, ap, "GLOBAL_POSITION_INT", int((boot_s + t) * 1000), 473977420, 85455940,
                10000, 5000, 0, 0, 0, 3000)
        log.add(t + 0.0005, ap, "VFR_HUD", 0.0, 0.0, 17, 48, 5.0, 0.0)
    return ap


def px4(log, duration_s, boot_s=0.0, system=1, signing_key=None, actuator_output_status=True):
    """PX4 on an onboard-mode link (MAV_X_MODE = Onboard, its default rates), with
    ACTUATOR_OUTPUT_STATUS requested."""
    ap = Sender(system, 1, signing_key=signing_key)
    d = ap.dialect
    for t in every(1.0, duration_s, 0.05):
        log.add(t, ap, "HEARTBEAT", d.MAV_TYPE_HEXAROTOR, d.MAV_AUTOPILOT_PX4,
                d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | d.MAV_MODE_FLAG_SAFETY_ARMED, 0x03000000,
                d.MAV_STATE_ACTIVE)
    for t in every(100.0, duration_s, 0.002):
        roll, pitch, droll, dpitch = wobble(t)
        log.add(t, ap, "ATTITUDE", int((boot_s + t) * 1000), roll, pitch, 0.3, droll, dpitch, 0.0)
    for t in every(50.0, duration_s, 0.004):
        roll, pitch, droll, dpitch = wobble(t)
        boot_ms = int((boot_s + t) * 1000)
        log.add(t, ap, "ATTITUDE_QUATERNION", boot_ms, *quaternion(roll, pitch, 0.3), droll, dpitch, 0.0,
                [0.0] * 4)
        log.add(t + 0.0003, ap, "HIGHRES_IMU", int((boot_s + t) * 1e6), 0.1, -0.1, -9.8, droll, dpitch,
                0.0, 0.2, 0.0, -0.4, 1001.0, 0.0, 120.0, 25.0, 0x1FFF, 0)
    for t in every(30.0, duration_s, 0.006):
        log.add(t, ap, "LOCAL_POSITION_NED", int((boot_s + t) * 1000), 0.0, 0.0, -10.0, 0.0, 0.0, 0.0)
    for t in every(100.0, duration_s, 0.008) if actuator_output_status else []:
        outputs = motor_pulses(t) + [0.0] * 26
        log.add(t, ap, "ACTUATOR_OUTPUT_STATUS", int((boot_s + t) * 1e6), 6, outputs)
    for t in every(10.0, duration_s, 0.009):
        boot_us = int((boot_s + t) * 1e6)
        pulses = [int(p) for p in motor_pulses(t)] + [0, 0]
        log.add(t, ap, "SERVO_OUTPUT_RAW", boot_us & 0xFFFFFFFF, 0, *pulses)
        log.add(t + 0.0006, ap, "TIMESYNC", 0, int((boot_s + t) * 1e9))
    for t in every(1.0, duration_s, 0.07):
        log.add(t, ap, "SYSTEM_TIME", int((START_UNIX_S + t) * 1e6), int((boot_s + t) * 1000))
    return ap


def gcs(log, duration_s, v1=False):
    """A ground station (QGroundControl / MAVProxy: 255/190, MAV_TYPE_GCS) on the link."""
    g = Sender(255, 190, v1=v1)
    d = g.dialect
    for t in every(1.0, duration_s, 0.5):
        log.add(t, g, "HEARTBEAT", d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID, 0, 0, d.MAV_STATE_ACTIVE)
    log.add(0.7, g, "PARAM_REQUEST_LIST", 1, 1)
    return g


def companion(log, duration_s, system=1):
    """A companion computer's own component (191, MAV_TYPE_ONBOARD_CONTROLLER)."""
    c = Sender(system, 191)
    d = c.dialect
    for t in every(1.0, duration_s, 0.3):
        log.add(t, c, "HEARTBEAT", d.MAV_TYPE_ONBOARD_CONTROLLER, d.MAV_AUTOPILOT_INVALID, 0, 0,
                d.MAV_STATE_ACTIVE)
    for t in every(5.0, duration_s, 0.31):
        log.add(t, c, "NAMED_VALUE_FLOAT", int(t * 1000), b"cpu", 12.5)
    return c


def gimbal(log, duration_s, system=1):
    """A MAVLink gimbal (component 154): its heartbeat and GIMBAL_DEVICE_ATTITUDE_STATUS."""
    g = Sender(system, 154)
    d = g.dialect
    for t in every(1.0, duration_s, 0.2):
        log.add(t, g, "HEARTBEAT", d.MAV_TYPE_GIMBAL, d.MAV_AUTOPILOT_INVALID, 0, 0, d.MAV_STATE_ACTIVE)
    for t in every(10.0, duration_s, 0.015):
        log.add(t, g, "GIMBAL_DEVICE_ATTITUDE_STATUS", 0, 0, int(t * 1000), 0,
                quaternion(0.0, -0.3, 0.0), 0.0, 0.0, 0.0, 0, 0.0, 0.0)
    return g
