"""ArduPilot DataFlash logs (``.bin``), indexed by pymavlink and read column by column.

pymavlink's :class:`~pymavlink.DFReader.DFReader_binary` parses the ``FMT``/``FMTU``/``UNIT``/
``MULT`` records and indexes the file (the byte offset of every message, by type). The fields a
profile asks for are then gathered for all messages of a type at once with numpy from those
offsets, in the layout ``FMT`` gives, instead of one Python object per message; the other
message types are never decoded. Values are converted from their logged units (``FMTU``, or the
documented units of older firmware: :mod:`agpipe.logs.ardupilot_units`) to agpipe's.

Times: each message's ``TimeUS`` (or ``TimeMS``; the boot-time ``T`` of an old ``GPS``) counts
from boot. They are moved to UTC by the median offset between the GPS receiver's week/ms time
and its boot time over the samples with a 3D fix; a log without GPS time keeps boot time and
says so, as a ULog does. Messages without a time field (``EV``) take the time of the message
logged just before them. A cut or damaged file keeps what was indexed and says where it stopped.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import sys
from collections.abc import Iterator, Sequence
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt
from pymavlink.DFReader import FORMAT_TO_STRUCT, DFFormat, DFReader_binary, mavutil

from agpipe.errors import LogError
from agpipe.logs.ardupilot_units import (
    ARDUCOPTER_EVENTS,
    convert_unit,
    gps_to_unix_us,
    input_unit,
    legacy_unit,
    vehicle_facts,
)
from agpipe.logs.formats import LogPath
from agpipe.logs.topics import FloatArray, Int64Array, RawTopic, ReadResult, TopicInfo, TopicRequest
from agpipe.logs.ulog import VEHICLE_NOTE

__all__ = ["DataFlashSource"]

_HEADER = 3  # 0xA3 0x95 type
_CHUNK = 1 << 16  # messages gathered at once (bounds the index arrays' memory)
_NUMPY = {
    "b": "i1", "B": "u1", "M": "u1", "h": "<i2", "H": "<u2", "i": "<i4", "I": "<u4",
    "f": "<f4", "d": "<f8", "q": "<i8", "Q": "<u8", "g": "<f2",
    "c": "<i2", "C": "<u2", "e": "<i4", "E": "<u4", "L": "<i4",
    "n": "S4", "N": "S16", "Z": "S64", "a": "(32,)<i2",
}  # fmt: skip
_EVENT_TOPIC = "EV"


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """Silence what pymavlink's index prints for every damaged byte (its compiled indexer
    writes to file descriptor 2 itself): the damage is counted from the index instead. The
    descriptor is shared by the process, so this is kept to the index alone."""
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 2)
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


class _Indexed(DFReader_binary):  # type: ignore[misc]
    """pymavlink's reader, stopped after its index: agpipe reads the clock from the GPS
    messages itself, so the message-by-message clock search of ``init_clock`` is skipped."""

    def init_clock(self) -> None:
        self.clock = None


class _Field(NamedTuple):
    offset: int  # from the start of the message (after the 3-byte header)
    dtype: np.dtype[Any]
    format_char: str
    column: int  # its number among the FMT columns


def _layout(fmt: DFFormat) -> dict[str, _Field] | None:
    """Column -> where it lives in a message of ``fmt``; ``None`` when the FMT record does not
    add up to its stated length (a damaged FMT)."""
    fields: dict[str, _Field] = {}
    pos = _HEADER
    for i, char in enumerate(fmt.format):
        dtype = np.dtype(_NUMPY[char])
        if i < len(fmt.columns):
            fields[fmt.columns[i]] = _Field(pos, dtype, char, i)
        pos += dtype.itemsize
    return fields if pos == fmt.len else None


def _gather(buf: npt.NDArray[np.uint8], offsets: Int64Array, field: _Field) -> npt.NDArray[Any]:
    """One field of the messages at ``offsets``: a numpy column, read chunk by chunk."""
    size = field.dtype.itemsize
    span = np.arange(field.offset, field.offset + size, dtype=np.int64)
    parts = []
    for start in range(0, offsets.size, _CHUNK):
        rows = buf[offsets[start : start + _CHUNK, None] + span]
        parts.append(np.ascontiguousarray(rows).view(field.dtype).reshape(rows.shape[0], -1))
    if not parts:
        return np.empty((0,), dtype=field.dtype)
    out = np.concatenate(parts)
    return out[:, 0] if out.shape[1] == 1 and not field.dtype.shape else out


def _text(raw: npt.NDArray[Any]) -> list[str]:
    return [bytes(v).split(b"\0", 1)[0].decode("utf-8", "replace") for v in raw]


class DataFlashSource:
    """A ``.bin`` file indexed once by pymavlink; :meth:`read` gathers the requested fields."""

    def __init__(self, log: LogPath) -> None:
        self._log = log
        try:
            with _quiet():
                self._reader = _Indexed(str(log.path))
        except Exception as err:  # pymavlink raises bare Exceptions on a damaged FMT record
            raise LogError(f"{log.path}: not a readable DataFlash log ({err})") from err
        self._size = int(self._reader.data_len)
        if self._size:
            self._buf: npt.NDArray[np.uint8] = np.frombuffer(self._reader.data_map, np.uint8)
        else:
            self._buf = np.zeros(0, np.uint8)
        self._layouts: dict[str, tuple[int, DFFormat, dict[str, _Field]]] = {}
        self._bad_formats: list[str] = []
        for mtype, fmt in self._reader.formats.items():
            layout = _layout(fmt) if all(c in _NUMPY for c in fmt.format) else None
            if layout is None:
                self._bad_formats.append(fmt.name)
                continue
            self._layouts[fmt.name] = (mtype, fmt, layout)
        self._cut = ""
        self._offsets = {name: self._complete(name) for name in self._layouts}
        self._boot_us, self._clock_ofs = self._clock()
        self._params = self._read_params()
        self._messages = self._text_messages()
        self._offset_us, self._utc, self._time_note = self._utc_offset()

    # -- index ---------------------------------------------------------------------------

    def _complete(self, name: str) -> Int64Array:
        """Offsets of the messages of ``name`` that lie wholly inside the file."""
        mtype, fmt, _ = self._layouts[name]
        offsets: Int64Array = np.asarray(self._reader.offsets[mtype], dtype=np.int64)
        whole = offsets + fmt.len <= self._size
        if not whole.all():
            where = int(offsets[~whole][0])
            self._cut = f"the file ends inside the {name} message at byte {where} of {self._size}"
        kept: Int64Array = offsets[whole]
        return kept

    def _time_field(self, name: str) -> tuple[_Field, int] | None:
        """The boot-time field of a message type and its unit in us (``None``: untimed)."""
        _, _, layout = self._layouts[name]
        if "TimeUS" in layout:
            return layout["TimeUS"], 1
        if name.startswith("GPS") and "T" in layout and "Week" in layout:
            return layout["T"], 1000  # old GPS: TimeMS is the GPS time of week, T boot time
        if "TimeMS" in layout:
            return layout["TimeMS"], 1000
        return None

    def _times(self, name: str, offsets: Int64Array) -> Int64Array:
        timed = self._time_field(name)
        if timed is not None:
            field, unit = timed
            return _gather(self._buf, offsets, field).astype(np.int64) * unit
        # an untimed message takes the time of the timed message logged just before it
        before = np.searchsorted(self._clock_ofs, offsets, side="right") - 1
        out = np.where(before >= 0, self._boot_us[np.clip(before, 0, None)], 0)
        return out.astype(np.int64)

    def _clock(self) -> tuple[Int64Array, Int64Array]:
        """Boot time (us) and offset of every timed message, in file order."""
        offsets, times = [], []
        for name, offs in self._offsets.items():
            timed = self._time_field(name)
            if timed is not None and offs.size:
                offsets.append(offs)
                times.append(_gather(self._buf, offs, timed[0]).astype(np.int64) * timed[1])
        if not offsets:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        ofs, us = np.concatenate(offsets), np.concatenate(times)
        order = np.argsort(ofs, kind="stable")
        return us[order], ofs[order]

    def _column(self, name: str, column: str) -> npt.NDArray[Any] | None:
        layout = self._layouts.get(name)
        if layout is None or column not in layout[2]:
            return None
        return _gather(self._buf, self._offsets[name], layout[2][column])

    def _read_params(self) -> dict[str, float]:
        names, values = self._column("PARM", "Name"), self._column("PARM", "Value")
        if names is None or values is None:
            return {}
        return {n: float(v) for n, v in zip(_text(names), values, strict=True) if n}

    def _text_messages(self) -> list[str]:
        raw = self._column("MSG", "Message")
        return [] if raw is None else _text(raw)

    def _utc_offset(self) -> tuple[int, bool, str]:
        for name, week_col, ms_col in (("GPS", "GWk", "GMS"), ("GPS", "Week", "TimeMS")):
            week, week_ms = self._column(name, week_col), self._column(name, ms_col)
            status = self._column(name, "Status")
            if week is None or week_ms is None or status is None:
                continue
            boot = self._times(name, self._offsets[name])
            good = (status >= 3) & (week > 0)
            if good.any():
                utc = gps_to_unix_us(week[good], week_ms[good])
                offset = int(np.median(utc - boot[good]))
                note = (
                    f"DataFlash boot times moved to UTC by the {name}.{week_col}/{ms_col} GPS "
                    f"time (median over {int(good.sum())} samples with a 3D fix; leap seconds "
                    "of the date)"
                )
                return offset, True, note
        note = "no GPS time with a 3D fix in the DataFlash log: times count from boot, not UTC"
        return 0, False, note

    # -- LogSource -----------------------------------------------------------------------

    @property
    def log(self) -> LogPath:
        return self._log

    def topics(self) -> list[TopicInfo]:
        return [
            TopicInfo(name, name, int(offs.size))
            for name, offs in sorted(self._offsets.items())
            if offs.size
        ]

    def simulated(self) -> bool:
        """SITL builds log a ``SITL`` message type, the simulator's ``SIM_`` parameters, or say
        so in their boot text."""
        return (
            "SITL" in self._offsets
            or any(name.startswith("SIM_") for name in self._params)
            or any("SITL" in m for m in self._messages)
        )

    def vehicle(self) -> dict[str, Any]:
        """The vehicle facts (see :func:`~agpipe.logs.ardupilot_units.vehicle_facts`)."""
        return vehicle_facts(self._params, self._messages, None)

    def _events(self, request: TopicRequest) -> RawTopic:
        """``EV``: one row at the log's first time (ArduCopter boots landed and disarmed and
        logs changes only), then one per event that says landed or armed."""
        offsets = self._offsets.get(_EVENT_TOPIC, np.zeros(0, np.int64))
        ids = self._column(_EVENT_TOPIC, "Id")
        ids = np.zeros(0, np.int64) if ids is None else ids.astype(np.int64)
        keep = np.isin(ids, list(ARDUCOPTER_EVENTS))
        times = self._times(_EVENT_TOPIC, offsets[keep])
        first = self._boot_us[self._boot_us > 0][:1]
        landed = [1.0] + [ARDUCOPTER_EVENTS[int(i)][1] for i in ids[keep]]
        armed = [0.0] + [ARDUCOPTER_EVENTS[int(i)][2] for i in ids[keep]]
        log_ns = (np.concatenate([first, times]) + self._offset_us) * 1000
        if not first.size:
            log_ns, landed, armed = log_ns[:0], [], []
        columns = {"landed": np.asarray(landed, np.float64), "armed": np.asarray(armed)}
        values = {k: columns.get(k, np.full(log_ns.shape, np.nan)) for k in request.values}
        resolved = {k: f"EV.Id ({k})" if k in columns else "" for k in request.values}
        clock = f"DataFlash {self._clock_name()}, events at the time of the message before"
        return RawTopic(request.slot, _EVENT_TOPIC, "EV", log_ns, None, values, {}, resolved, clock)

    def _clock_name(self) -> str:
        return "boot time moved to UTC via GPS time" if self._utc else "boot time, not UTC"

    def _request(self, request: TopicRequest, notes: list[str], warnings: list[str]) -> RawTopic:
        name = request.topic
        _, fmt, layout = self._layouts[name]
        offsets = self._offsets[name]
        if fmt.instance_field is not None and fmt.instance_field in layout:
            instance = _gather(self._buf, offsets, layout[fmt.instance_field])
            if instance.size and np.unique(instance).size > 1:
                first = instance.min()
                notes.append(
                    f"{name}: {np.unique(instance).size} instances ({fmt.instance_field}) "
                    f"logged; used {fmt.instance_field} = {first}"
                )
                offsets = offsets[instance == first]
        log_ns = (self._times(name, offsets) + self._offset_us) * 1000
        values: dict[str, FloatArray] = {}
        resolved: dict[str, str] = {}
        units: list[str] = []
        for key, sources in request.values.items():
            values[key], resolved[key] = np.full(offsets.shape, np.nan), ""
            for source in sources:
                field = layout.get(source.path)
                if field is None:
                    continue
                mult = FORMAT_TO_STRUCT[field.format_char][1] or 1.0
                if fmt.units is not None:
                    logged = fmt.units[field.column]
                else:
                    logged = legacy_unit(name, source.path, field.format_char)
                factor = convert_unit(logged, input_unit(key))
                if factor is None:
                    warnings.append(
                        f"{name}.{source.path}: logged in {logged!r}, not a unit of {key} "
                        f"({input_unit(key)}); left NaN"
                    )
                    break
                raw = _gather(self._buf, offsets, field).astype(np.float64)
                values[key] = raw * (mult * factor * source.scale)
                resolved[key] = source.path
                if logged:
                    units.append(f"{source.path} {logged}")
                break
        if units:
            how = "FMTU" if fmt.units is not None else "no FMTU: the firmware's documented units"
            notes.append(f"{name} units ({how}): {', '.join(units)}; converted to SI")
        clock = f"DataFlash {self._clock_name()}"
        return RawTopic(request.slot, name, name, log_ns, None, values, {}, resolved, clock)

    def _damage(self) -> list[str]:
        """Where the index skipped bytes or stopped, in bytes and boot seconds."""
        out: list[str] = []
        name = self._log.path.name
        ends = [
            (int(offs[-1]) + self._layouts[n][1].len, n)
            for n, offs in self._offsets.items()
            if offs.size
        ]
        read_end = max(ends)[0] if ends else 0
        t_end = float(self._boot_us.max()) / 1e6 if self._boot_us.size else 0.0
        if self._cut:
            out.append(
                f"{name}: {self._cut}: the log was cut short; kept the messages up to "
                f"{t_end:.1f} s after boot, whatever was logged after is lost"
            )
        elif read_end < self._size - 528:  # DataFlash logs may end in up to 528 bytes of padding
            out.append(
                f"{name}: reading stopped at byte {read_end} of {self._size} ({t_end:.1f} s "
                f"after boot): the {self._size - read_end} bytes after it hold no message "
                "pymavlink could frame; whatever was logged there is lost"
            )
        if self._bad_formats:
            listed = ", ".join(sorted(self._bad_formats))
            out.append(f"{name}: damaged FMT records for {listed}: those messages were skipped")
        skipped, first = self._gaps()
        if skipped:
            out.append(
                f"{name}: {skipped} bytes that start no message were skipped by pymavlink's "
                f"index (the first at byte {first}): damaged data; the messages in them are lost"
            )
        return out

    def _gaps(self) -> tuple[int, int]:
        """Bytes between indexed messages (before the last one) and where the first such gap
        starts: the damage pymavlink's index stepped over byte by byte."""
        starts, ends = [], []
        for mtype, fmt in self._reader.formats.items():
            offs = np.asarray(self._reader.offsets[mtype], dtype=np.int64)
            starts.append(offs)
            ends.append(offs + fmt.len)
        if not starts:
            return 0, -1
        start, end = np.concatenate(starts), np.concatenate(ends)
        order = np.argsort(start, kind="stable")
        start, end = start[order], end[order]
        prev_end = np.concatenate([[0], np.maximum.accumulate(end)[:-1]])
        gap = np.clip(start - prev_end, 0, None)
        where = np.flatnonzero(gap)
        return int(gap.sum()), int(prev_end[where[0]]) if where.size else -1

    def read(self, requests: Sequence[TopicRequest]) -> ReadResult:
        warnings = self._damage()
        notes = [self._time_note]
        facts = self.vehicle()
        if facts:
            notes.append(VEHICLE_NOTE + json.dumps(facts, sort_keys=True))
        if not self._utc:
            warnings.append(self._time_note)
        modes = self._flight_modes()
        if modes:
            notes.append(f"ArduPilot flight modes: {modes}")
        topics: dict[str, RawTopic] = {}
        for request in requests:
            if request.topic == _EVENT_TOPIC:
                topics[request.slot] = self._events(request)
            elif request.topic in self._layouts:
                topics[request.slot] = self._request(request, notes, warnings)
        return ReadResult(topics, tuple(warnings), tuple(notes), self._utc)

    def _flight_modes(self) -> str:
        """The MODE changes as ``NAME at t s`` (boot time), named by pymavlink's mode table."""
        numbers = self._column("MODE", "ModeNum")
        if numbers is None:
            numbers = self._column("MODE", "Mode")
        if numbers is None or not numbers.size:
            return ""
        t = self._times("MODE", self._offsets["MODE"]) / 1e6
        kind = self.vehicle().get("kind", "multirotor")
        mapping = mavutil.mode_mapping_acm if kind == "multirotor" else mavutil.mode_mapping_rover
        return ", ".join(
            f"{mapping.get(int(n), f'mode {int(n)}')} at {s:.1f} s"
            for n, s in zip(numbers, t, strict=True)
        )

    def close(self) -> None:
        self._buf = np.zeros(0, np.uint8)
        with contextlib.suppress(Exception):  # closing twice, or a map numpy still views
            self._reader.data_map.close()
        with contextlib.suppress(OSError):
            self._reader.filehandle.close()
