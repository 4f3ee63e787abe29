"""Synthetic MAVLink telemetry logs written with pymavlink's own encoder: a quadcopter that
sits 5 s on the ground, takes off to 10 m, hovers and lands, as a ground station records it
(each packet after its big-endian receive time in us), with a ground station's own heartbeats
mixed in."""

from __future__ import annotations

import math
import struct
from pathlib import Path
from typing import NamedTuple

from pymavlink.dialects.v20 import ardupilotmega as dialect

START_US = 1_700_000_000_000_000  # 2023-11-14T22:13:20Z
RATE_HZ = 10


class TlogTruth(NamedTuple):
    """What a synthetic tlog holds: per message type, how many packets; the flight's
    voltage (V), hover current (A) and take-off and landing times (s from the start)."""

    counts: dict[str, int]
    voltage_v: float
    hover_current_a: float
    takeoff_s: float
    landing_s: float
    seconds: float


def _height_m(t: float, takeoff: float, landing: float) -> float:
    if t < takeoff or t > landing:
        return 0.0
    return 10.0 * min(1.0, (t - takeoff) / 5.0, (landing - t) / 5.0)


def write_tlog(
    path: Path, seconds: float = 30.0, mavlink2: bool = True, local_position: bool = True
) -> TlogTruth:
    """Write a tlog of ``seconds`` at 10 Hz and return what it holds (without
    LOCAL_POSITION_NED when ``local_position`` is False)."""
    takeoff, landing = 5.0, seconds - 5.0
    vehicle = dialect.MAVLink(None, srcSystem=1, srcComponent=1)
    gcs = dialect.MAVLink(None, srcSystem=255, srcComponent=190)
    for mav in (vehicle, gcs):
        mav.robust_parsing = True
        if not mavlink2:
            mav.WIRE_PROTOCOL_VERSION = "1.0"
    counts: dict[str, int] = {}
    out = bytearray()

    def put(mav: dialect.MAVLink, msg: dialect.MAVLink_message, t_s: float) -> None:
        out.extend(struct.pack(">Q", START_US + int(t_s * 1e6)))
        out.extend(msg.pack(mav, force_mavlink1=not mavlink2))
        if mav is vehicle:
            counts[msg.get_type()] = counts.get(msg.get_type(), 0) + 1

    put(vehicle, vehicle.statustext_encode(6, b"ArduCopter V4.3.7 (abcdef12)"), 0.0)
    put(vehicle, vehicle.statustext_encode(6, b"Frame: QUAD/X"), 0.0)
    for i, (name, value) in enumerate(
        (("BATT_CAPACITY", 5200.0), ("FRAME_CLASS", 1.0), ("MOT_BAT_VOLT_MAX", 16.8))
    ):
        put(vehicle, vehicle.param_value_encode(name.encode(), value, 9, 3, i), 0.001 * (i + 1))
    voltage, hover = 15.6, 14.0
    n = int(seconds * RATE_HZ)
    for k in range(n):
        t = 0.01 + k / RATE_HZ
        boot_ms = int(t * 1000)
        airborne = takeoff <= t <= landing
        armed = takeoff - 1.0 <= t <= landing + 1.0
        z = _height_m(t, takeoff, landing)
        current = hover if airborne else (2.0 if armed else 0.5)
        if k % RATE_HZ == 0:
            base = 0x80 if armed else 0
            put(vehicle, vehicle.heartbeat_encode(2, 3, base | 0x01, 5, 4, 3), t)
            put(gcs, gcs.heartbeat_encode(6, 8, 0, 0, 0, 3), t + 0.002)
            landed_state = 2 if airborne else 1
            put(vehicle, vehicle.extended_sys_state_encode(0, landed_state), t + 0.003)
        put(
            vehicle,
            vehicle.sys_status_encode(
                0, 0, 0, 0, int(voltage * 1000), int(current * 100), 80, 0, 0, 0, 0, 0, 0
            ),
            t,
        )
        cells = [int(voltage * 1000)] + [0xFFFF] * 9
        put(
            vehicle,
            vehicle.battery_status_encode(0, 0, 0, 2500, cells, int(current * 100), 100, 1000, 80),
            t + 0.004,
        )
        if local_position:
            put(
                vehicle,
                vehicle.local_position_ned_encode(boot_ms, t * 0.1, 0.0, -z, 0.1, 0.0, 0.0),
                t + 0.005,
            )
        lat, lon = int(-35.3632 * 1e7), int(149.1652 * 1e7)
        put(
            vehicle,
            vehicle.global_position_int_encode(
                boot_ms, lat, lon, int((584 + z) * 1000), int(z * 1000), 10, 0, 0, 9000
            ),
            t + 0.006,
        )
        put(
            vehicle,
            vehicle.attitude_encode(boot_ms, 0.01, -0.02, math.pi / 2, 0.0, 0.0, 0.0),
            t + 0.007,
        )
        put(
            vehicle,
            vehicle.raw_imu_encode(int(t * 1e6), 0, 0, -1000, 10, 0, 0, 0, 0, 0),
            t + 0.008,
        )
        put(
            vehicle,
            vehicle.gps_raw_int_encode(int(t * 1e6), 3, lat, lon, 584 * 1000, 100, 100, 10, 0, 10),
            t + 0.009,
        )
    path.write_bytes(bytes(out))
    return TlogTruth(counts, voltage, hover, takeoff, landing, seconds)
