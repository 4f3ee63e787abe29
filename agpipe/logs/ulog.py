"""PX4 ULog files, read with pyulog.

ULog time stamps are microseconds since the autopilot booted. They are moved to UTC with the
offset between the GPS receiver's UTC time and its ULog time stamp (median over the samples with
a fix); a log that already counts in Unix time (SITL) is kept; a log with neither says that its
times are not UTC. Multi-instance messages use instance 0, and the others are listed in notes.
"""

from __future__ import annotations

import contextlib
import io
import json
import struct
from collections.abc import Collection, Sequence
from typing import Any

import numpy as np
from pyulog import ULog
from pyulog.core import ULogException

from agpipe.errors import LogError
from agpipe.logs.formats import LogPath
from agpipe.logs.topics import (
    FloatArray,
    Int64Array,
    RawTopic,
    ReadResult,
    TopicInfo,
    TopicRequest,
)

__all__ = ["ULogSource"]

_GPS_TOPICS = ("vehicle_gps_position", "sensor_gps")
# Topics read for the vehicle facts (see ULogSource.vehicle), whatever the profile asks for.
_FACT_TOPICS = ("hover_thrust_estimate", "vehicle_land_detected")
VEHICLE_NOTE = "vehicle: "
"""Prefix of the ingest note that carries a ULog's vehicle facts as JSON (see vehicle())."""
# MAVLink MAV_TYPE -> (agpipe robot kind, rotor count); VTOLs fly only, like a multirotor.
# Shared with the tlog reader (HEARTBEAT.type).
MAV_TYPE_KINDS: dict[int, tuple[str, int]] = {
    2: ("multirotor", 4),  # quadrotor
    3: ("multirotor", 2),  # coaxial
    13: ("multirotor", 6),  # hexarotor
    14: ("multirotor", 8),  # octorotor
    15: ("multirotor", 3),  # tricopter
    10: ("rover", 0),  # ground rover
    11: ("rover", 0),  # surface boat
    **{t: ("multirotor", 0) for t in range(19, 26)},  # VTOL types: fly only
}
_UNIX_2001_US = 978_307_200_000_000  # a boot clock never counts this far; a Unix clock does


_HEADER_BYTES = 16  # magic, version, start time stamp
_MESSAGE_HEAD = struct.Struct("<HB")  # payload size, message type
_MESSAGE_TYPES = frozenset(b"BFIMPQARDLCSO")  # the ULog message types (ULog file format spec)


def _cut_at(path: Any) -> str | None:
    """Where the file stops mid-message, if it does (a ULog has no stated length, so a cut
    shows only as a last message that runs past the end of the file); ``None`` when every
    message is complete."""
    try:
        data = path.read_bytes()
    except OSError:
        return None
    size, pos = len(data), _HEADER_BYTES
    while pos + _MESSAGE_HEAD.size <= size:
        length, kind = _MESSAGE_HEAD.unpack_from(data, pos)
        if kind not in _MESSAGE_TYPES:
            return None  # damaged, not cut: pyulog resynchronises and says so itself
        end = pos + _MESSAGE_HEAD.size + length
        if end > size:
            return f"a {length}-byte message at byte {pos} of {size}"
        pos = end
    if pos < size:
        return f"a message header at byte {pos} of {size}"
    return None


class ULogSource:
    """A ``.ulg`` file parsed once (only the messages of interest) with pyulog."""

    def __init__(self, log: LogPath, interest: Collection[str] | None = None) -> None:
        self._log = log
        names = None if interest is None else sorted({*interest, *_GPS_TOPICS, *_FACT_TOPICS})
        printed = io.StringIO()
        try:
            with contextlib.redirect_stdout(printed):  # pyulog prints what it finds corrupt
                self._ulog = ULog(str(log.path), names)
        except (ULogException, OSError, ValueError, IndexError, struct.error) as err:
            raise LogError(f"{log.path}: not a readable PX4 ULog ({err})") from err
        self._printed = " ".join(printed.getvalue().split())
        if not self._ulog.data_list and self._printed:
            raise LogError(f"{log.path}: not a readable PX4 ULog ({self._printed})")
        self._data: dict[str, Any] = {}
        self._instances: dict[str, int] = {}
        for data in self._ulog.data_list:
            self._instances[data.name] = self._instances.get(data.name, 0) + 1
            if data.multi_id == 0 or data.name not in self._data:
                self._data[data.name] = data
        self._offset_us, self._utc, self._time_note, self._clock = self._utc_offset()
        self._cut = _cut_at(log.path)

    @property
    def log(self) -> LogPath:
        return self._log

    def topics(self) -> list[TopicInfo]:
        return [
            TopicInfo(name, name, len(d.data["timestamp"]))
            for name, d in sorted(self._data.items())
        ]

    def simulated(self) -> bool:
        """PX4 SITL logs name their hardware ``PX4_SITL``."""
        return "SITL" in str(self._ulog.msg_info_dict.get("ver_hw", "")).upper()

    def vehicle(self) -> dict[str, Any]:
        """What the log says about the vehicle: MAV_TYPE and the robot kind it means, the rotor
        count (CA_ROTOR_COUNT, else from MAV_TYPE), SYS_AUTOSTART (the airframe), the pack's
        series cells (BAT1_N_CELLS / BAT_N_CELLS) and the median of PX4's hover thrust estimate
        (0-1, valid estimates while airborne): thrust, hence mass, up to the airframe's
        thrust curve. Keys are left out when the log does not say."""
        params = self._ulog.initial_parameters
        facts: dict[str, Any] = {}
        if "MAV_TYPE" in params:
            mav = int(params["MAV_TYPE"])
            facts["mav_type"] = mav
            kind, rotors = MAV_TYPE_KINDS.get(mav, ("", 0))
            if kind:
                facts["kind"] = kind
            if rotors:
                facts["rotors"] = rotors
        if int(params.get("CA_ROTOR_COUNT", 0) or 0) > 0:
            facts["rotors"] = int(params["CA_ROTOR_COUNT"])
        if "SYS_AUTOSTART" in params:
            facts["sys_autostart"] = int(params["SYS_AUTOSTART"])
        for key in ("BAT1_N_CELLS", "BAT_N_CELLS"):
            if int(params.get(key, 0) or 0) > 0:
                facts["cells"] = int(params[key])
                break
        hover = self._hover_thrust()
        if hover is not None:
            facts["hover_thrust"] = hover
        return facts

    def _hover_thrust(self) -> float | None:
        data = self._data.get("hover_thrust_estimate")
        if data is None or "hover_thrust" not in data.data:
            return None
        t = data.data["timestamp"].astype(np.int64)
        value = data.data["hover_thrust"].astype(np.float64)
        good = np.isfinite(value) & (value > 0.0) & (value < 1.0)
        if "valid" in data.data:
            good &= data.data["valid"].astype(bool)
        landed = self._data.get("vehicle_land_detected")
        if landed is not None and "landed" in landed.data and landed.data["landed"].size:
            lt = landed.data["timestamp"].astype(np.int64)
            idx = np.clip(np.searchsorted(lt, t, side="right") - 1, 0, lt.size - 1)
            good &= ~landed.data["landed"].astype(bool)[idx]
        return float(np.median(value[good])) if good.any() else None

    def _utc_offset(self) -> tuple[int, bool, str, str]:
        for name in _GPS_TOPICS:
            gps = self._data.get(name)
            if gps is None or "time_utc_usec" not in gps.data:
                continue
            utc = gps.data["time_utc_usec"].astype(np.int64)
            good = utc > 0
            if "fix_type" in gps.data:
                good &= gps.data["fix_type"] >= 2
            if good.any():
                offset = int(np.median(utc[good] - gps.data["timestamp"][good].astype(np.int64)))
                note = f"ULog times moved to UTC by the {name}.time_utc_usec offset"
                return offset, True, note, "UTC via GPS time"
        if self._ulog.start_timestamp > _UNIX_2001_US:
            note = "ULog times are already Unix time (simulator clock)"
            return 0, True, note, "Unix time"
        note = "no GPS UTC time in the ULog: times count from the autopilot boot, not UTC"
        return 0, False, note, "since boot, not UTC"

    def read(self, requests: Sequence[TopicRequest]) -> ReadResult:
        warnings: list[str] = []
        notes = [self._time_note]
        facts = self.vehicle()
        if facts:
            notes.append(VEHICLE_NOTE + json.dumps(facts, sort_keys=True))
        if not self._utc:
            warnings.append(self._time_note)
        if self._ulog.dropouts:
            lost_ms = sum(d.duration for d in self._ulog.dropouts)
            warnings.append(
                f"{self._log.path.name}: the logger dropped data {len(self._ulog.dropouts)} "
                f"times ({lost_ms} ms in all)"
            )
        if self._ulog.file_corruption or self._printed:
            said = f" ({self._printed})" if self._printed else ""
            warnings.append(
                f"{self._log.path.name}: pyulog found corrupt data and skipped it{said}"
            )
        if self._cut is not None:
            read_s = max(0, self._ulog.last_timestamp - self._ulog.start_timestamp) / 1e6
            warnings.append(
                f"{self._log.path.name}: the file ends inside a message ({self._cut}): the log was "
                f"cut short; kept the {read_s:.1f} s read, whatever was logged after is lost"
            )
        topics: dict[str, RawTopic] = {}
        for request in requests:
            data = self._data.get(request.topic)
            if data is None:
                continue
            if self._instances.get(request.topic, 1) > 1:
                n = self._instances[request.topic]
                notes.append(f"{request.topic}: {n} instances logged; used instance 0")
            columns: dict[str, Any] = data.data
            log_ns: Int64Array = (columns["timestamp"].astype(np.int64) + self._offset_us) * 1000
            values: dict[str, FloatArray] = {}
            resolved: dict[str, str] = {}
            for name, sources in request.values.items():
                values[name] = np.full(log_ns.shape, np.nan)
                resolved[name] = ""
                for source in sources:
                    if source.path in columns:
                        values[name] = columns[source.path].astype(np.float64) * source.scale
                        resolved[name] = source.path
                        break
            topics[request.slot] = RawTopic(
                request.slot,
                request.topic,
                request.msgtype,
                log_ns,
                None,
                values,
                {},
                resolved,
                f"ULog timestamp ({self._clock})",
            )
        return ReadResult(topics, tuple(warnings), tuple(notes), self._utc)

    def close(self) -> None:
        self._data.clear()
