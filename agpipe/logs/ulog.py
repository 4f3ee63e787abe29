"""PX4 ULog files, read with pyulog.

ULog time stamps are microseconds since the autopilot booted. They are moved to UTC with the
offset between the GPS receiver's UTC time and its ULog time stamp (median over the samples with
a fix); a log that already counts in Unix time (SITL) is kept; a log with neither says that its
times are not UTC. Multi-instance messages use instance 0, and the others are listed in notes.
"""

from __future__ import annotations

import contextlib
import io
import struct
from collections.abc import Collection, Sequence
from typing import Any

import numpy as np
from pyulog import ULog
from pyulog.core import ULogException

from agpipe.errors import LogError
from agpipe.logs.formats import LogPath
from agpipe.logs.records import (
    FloatArray,
    Int64Array,
    RawTopic,
    ReadResult,
    TopicInfo,
    TopicRequest,
)

__all__ = ["ULogSource"]

_GPS_TOPICS = ("vehicle_gps_position", "sensor_gps")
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
        names = None if interest is None else sorted({*interest, *_GPS_TOPICS})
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
