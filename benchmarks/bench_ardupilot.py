"""The ArduPilot readers' messages per second against pymavlink's own ``recv_match`` loop on the
same file (issue 19 part 1), run by hand:

    .venv/bin/python benchmarks/bench_ardupilot.py [--rounds 5]

- DataFlash: ``../shared/data/logs/arducopter_4s_flight_243s.bin``. pymavlink's loop opens the
  file with ``DFReader_binary`` and calls ``recv_match(type=...)`` until it returns None, over
  the message types the ``ardupilot`` profile reads from it for its tables (CURR, EKF1, ATT,
  IMU, GPS); agpipe opens it with ``DataFlashSource`` and reads the whole profile (those types,
  every field the profile asks for as numpy columns in SI units, and the EV land state); the
  messages of those five types are counted on both sides.
- tlog: the same flight written as a MAVLink 2 telemetry log with pymavlink's encoder (CURR as
  SYS_STATUS, EKF1 as LOCAL_POSITION_NED, ATT as ATTITUDE, IMU as SCALED_IMU, GPS as
  GPS_RAW_INT, a HEARTBEAT a second, a ground station's HEARTBEAT beside it) in a temporary
  folder; pymavlink's loop is ``mavutil.mavlink_connection(path).recv_match(type=...)``.

Each side is timed by CPU time (``time.process_time``: another process on the core does not
inflate it), alternating, best of ``--rounds``; both count the messages they returned, which must
be equal. The load average is printed beside.
"""

from __future__ import annotations

import argparse
import os
import struct
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from pymavlink import DFReader, mavutil
from pymavlink.dialects.v20 import ardupilotmega as dialect

from agpipe.logs import LogFormat, LogPath, builtin_profile, open_log
from agpipe.logs.profiles import select_topics

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "logs"
BIN = SHARED / "arducopter_4s_flight_243s.bin"
DF_TYPES = ["CURR", "EKF1", "ATT", "IMU", "GPS"]
COUNTED = ("battery", "pose", "attitude", "imu", "gnss")  # the slots of those types
TLOG_TYPES = ["SYS_STATUS", "LOCAL_POSITION_NED", "ATTITUDE", "SCALED_IMU", "GPS_RAW_INT"]
START_US = 1_448_149_431_000_000  # the flight's own UTC start, 2015-11-21


def pymavlink_dataflash() -> int:
    reader = DFReader.DFReader_binary(str(BIN))
    n = 0
    while reader.recv_match(type=DF_TYPES) is not None:
        n += 1
    return n


def agpipe_read(path: Path, fmt: LogFormat) -> int:
    source = open_log(LogPath(path, fmt))
    try:
        profile = builtin_profile("ardupilot")
        chosen = select_topics(profile, source.topics()).chosen
        result = source.read([s.request(chosen[s.name]) for s in profile.slots if s.name in chosen])
    finally:
        source.close()
    return sum(len(t) for slot, t in result.topics.items() if slot in COUNTED)


def _int16(value: float) -> int:
    return max(-32768, min(32767, int(value)))


def write_tlog(path: Path) -> int:
    """The DataFlash flight as a tlog (see the module docstring); returns its vehicle packets
    of TLOG_TYPES."""
    reader = DFReader.DFReader_binary(str(BIN))
    vehicle = dialect.MAVLink(None, srcSystem=1, srcComponent=1)
    gcs = dialect.MAVLink(None, srcSystem=255, srcComponent=190)
    out = bytearray()
    n, last_beat = 0, -1

    def put(mav: dialect.MAVLink, msg: dialect.MAVLink_message, boot_ms: int) -> None:
        out.extend(struct.pack(">Q", START_US + boot_ms * 1000))
        out.extend(msg.pack(mav))

    while (m := reader.recv_match(type=["CURR", "EKF1", "ATT", "IMU", "GPS"])) is not None:
        kind = m.get_type()
        ms = int(m.T) if kind == "GPS" else int(m.TimeMS)
        if ms // 1000 != last_beat:
            last_beat = ms // 1000
            put(vehicle, vehicle.heartbeat_encode(2, 3, 0x81, 5, 4, 3), ms)
            put(gcs, gcs.heartbeat_encode(6, 8, 0, 0, 0, 3), ms)
        if kind == "CURR":
            msg = vehicle.sys_status_encode(
                0, 0, 0, 0, int(m.Volt) * 10, int(m.Curr), -1, 0, 0, 0, 0, 0, 0
            )
        elif kind == "EKF1":
            msg = vehicle.local_position_ned_encode(ms, m.PN, m.PE, m.PD, m.VN, m.VE, m.VD)
        elif kind == "ATT":
            rad = 3.141592653589793 / 180.0
            msg = vehicle.attitude_encode(ms, m.Roll * rad, m.Pitch * rad, m.Yaw * rad, 0, 0, 0)
        elif kind == "IMU":
            g = 1000.0 / 9.80665
            acc = [_int16(v * g) for v in (m.AccX, m.AccY, m.AccZ)]
            gyro = [_int16(v * 1000) for v in (m.GyrX, m.GyrY, m.GyrZ)]
            msg = vehicle.scaled_imu_encode(ms, *acc, *gyro, 0, 0, 0)
        else:
            msg = vehicle.gps_raw_int_encode(
                ms * 1000, int(m.Status), int(m.Lat * 1e7), int(m.Lng * 1e7),
                int(m.Alt * 1000), 100, 100, 0, 0, int(m.NSats),
            )  # fmt: skip
        put(vehicle, msg, ms)
        n += 1
    path.write_bytes(bytes(out))
    return n


def pymavlink_tlog(path: Path) -> int:
    conn = mavutil.mavlink_connection(str(path))
    n = 0
    while (m := conn.recv_match(type=TLOG_TYPES)) is not None:
        n += m.get_srcSystem() == 1
    conn.close()
    return n


def best(fn: Callable[[], int], rounds: int) -> tuple[float, int]:
    times, count = [], 0
    for _ in range(rounds):
        t0 = time.process_time()
        count = fn()
        times.append(time.process_time() - t0)
    return min(times), count


def compare(name: str, theirs: Callable[[], int], ours: Callable[[], int], rounds: int) -> None:
    tt, tn, ot, on = [], 0, [], 0
    for _ in range(rounds):  # alternating, so a change of load hits both
        t, tn = best(theirs, 1)
        tt.append(t)
        t, on = best(ours, 1)
        ot.append(t)
    assert tn == on, f"{name}: pymavlink returned {tn} messages, agpipe {on}"
    ts, os_ = min(tt), min(ot)
    print(
        f"{name}: {tn} messages; pymavlink recv_match {ts:.3f} s CPU ({tn / ts:,.0f} msg/s), "
        f"agpipe {os_:.3f} s CPU ({on / os_:,.0f} msg/s): {ts / os_:.1f}x "
        f"(load average {os.getloadavg()[0]:.1f})"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    compare(
        "DataFlash",
        pymavlink_dataflash,
        lambda: agpipe_read(BIN, LogFormat.DATAFLASH),
        args.rounds,
    )
    with tempfile.TemporaryDirectory(prefix="agpipe-bench-") as tmp:
        tlog = Path(tmp) / "arducopter_4s_flight_243s.tlog"
        packets = write_tlog(tlog)
        print(
            f"tlog written from the DataFlash log: {packets} packets, {tlog.stat().st_size} bytes"
        )
        compare(
            "tlog",
            lambda: pymavlink_tlog(tlog),
            lambda: agpipe_read(tlog, LogFormat.TLOG),
            args.rounds,
        )


if __name__ == "__main__":
    main()
