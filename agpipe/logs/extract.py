"""Pull the requested fields out of deserialised ROS messages with as little Python as possible.

A :class:`TopicRequest` is compiled once per topic against the message definition into one
:func:`operator.attrgetter` over every distinct attribute path; per message the reader only calls
that getter and appends the tuple. :func:`assemble` turns the collected tuples into numpy columns
with one ``zip``. Paths the definition does not have resolve to nothing and give NaN columns.
"""

from __future__ import annotations

import operator
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from rosbags.interfaces import Nodetype

from agpipe.logs.topics import FieldSource, FloatArray, Int64Array, TopicRequest

__all__ = [
    "ColumnBuffer",
    "CompiledRequest",
    "assemble",
    "compile_request",
    "field_kind",
]

_PART = re.compile(r"^(?P<name>[A-Za-z_][A-Za-z0-9_]*)(?:\[(?P<index>\d+)\])?$")
_TIME = "builtin_interfaces/msg/Time"

FieldDefs = Mapping[str, Any]


def field_kind(fielddefs: FieldDefs, msgtype: str, path: str) -> str | None:
    """What ``path`` names in ``msgtype``: ``"number"``, ``"text"``, ``"time"`` or ``None``.

    ``fielddefs`` is a rosbags typestore's ``fielddefs`` (message type -> constants and fields).
    A trailing ``[i]`` indexes a fixed array or sequence of numbers.
    """
    parts = path.split(".")
    current = msgtype
    for pos, part in enumerate(parts):
        match = _PART.match(part)
        if match is None or current not in fielddefs:
            return None
        fields = dict(fielddefs[current][1])
        name, index = match["name"], match["index"]
        if name not in fields:
            return None
        nodetype, spec = fields[name]
        last = pos == len(parts) - 1
        if index is not None:
            if not last or nodetype not in (Nodetype.ARRAY, Nodetype.SEQUENCE):
                return None
            sub_type, sub_spec = spec[0]
            if sub_type != Nodetype.BASE or sub_spec[0] == "string":
                return None
            if nodetype == Nodetype.ARRAY and int(index) >= spec[1]:
                return None
            return "number"
        if nodetype == Nodetype.NAME:
            if last:
                return "time" if spec == _TIME else None
            current = spec
            continue
        if nodetype == Nodetype.BASE and last:
            return "text" if spec[0] == "string" else "number"
        return None
    return None


@dataclass(frozen=True)
class _Column:
    name: str
    base: int  # index into the getter's tuple
    index: int | None  # element of an array field
    scale: float


@dataclass(frozen=True)
class CompiledRequest:
    """A request bound to one message definition: the getter and where each input lands."""

    request: TopicRequest
    getter: Callable[[Any], tuple[Any, ...]]
    values: tuple[_Column, ...]
    texts: tuple[_Column, ...]
    stamp: tuple[int, int] | None
    resolved: Mapping[str, str]
    paths: tuple[str, ...] = ()  # the attribute path of each element of the getter's tuple


def _split(path: str) -> tuple[str, int | None]:
    if path.endswith("]"):
        base, _, index = path[:-1].rpartition("[")
        return base, int(index)
    return path, None


def compile_request(request: TopicRequest, fielddefs: FieldDefs) -> CompiledRequest:
    """Bind ``request`` to its message definition in ``fielddefs`` (see :func:`field_kind`)."""
    bases: list[str] = []

    def base_of(path: str) -> int:
        if path not in bases:
            bases.append(path)
        return bases.index(path)

    resolved: dict[str, str] = {}

    def bind(inputs: Mapping[str, tuple[FieldSource, ...]], want: str) -> tuple[_Column, ...]:
        columns: list[_Column] = []
        for name, sources in inputs.items():
            resolved[name] = ""
            for source in sources:
                if field_kind(fielddefs, request.msgtype, source.path) == want:
                    base, index = _split(source.path)
                    columns.append(_Column(name, base_of(base), index, source.scale))
                    resolved[name] = source.path
                    break
        return tuple(columns)

    values = bind(request.values, "number")
    texts = bind(request.texts, "text")
    stamp = None
    if request.stamp and field_kind(fielddefs, request.msgtype, request.stamp) == "time":
        stamp = (base_of(f"{request.stamp}.sec"), base_of(f"{request.stamp}.nanosec"))
    if not bases:
        getter: Callable[[Any], tuple[Any, ...]] = lambda _msg: ()  # noqa: E731
    elif len(bases) == 1:
        single = operator.attrgetter(bases[0])
        getter = lambda msg: (single(msg),)  # noqa: E731
    else:
        getter = operator.attrgetter(*bases)
    return CompiledRequest(request, getter, values, texts, stamp, resolved, tuple(bases))


def _numbers(column: Sequence[Any], index: int | None) -> FloatArray:
    if index is None:
        return np.asarray(column, dtype=np.float64)
    try:
        return np.array([v[index] for v in column], dtype=np.float64)
    except IndexError:  # a sequence shorter than the index in some messages
        return np.array([float(v[index]) if len(v) > index else np.nan for v in column])


def assemble(
    compiled: CompiledRequest, rows: Sequence[tuple[Any, ...]]
) -> tuple[dict[str, FloatArray], dict[str, tuple[str, ...]], Int64Array | None]:
    """Columns from the getter tuples of every message: values, texts and the stamp in ns."""
    n = len(rows)
    columns: list[Sequence[Any]] = list(zip(*rows, strict=True)) if n else []
    values: dict[str, FloatArray] = {}
    for name in compiled.request.values:
        values[name] = np.full(n, np.nan)
    for col in compiled.values:
        data = _numbers(columns[col.base], col.index) if n else np.empty(0)
        values[col.name] = data * col.scale if col.scale != 1.0 else data
    texts: dict[str, tuple[str, ...]] = {name: ("",) * n for name in compiled.request.texts}
    for col in compiled.texts if n else ():  # a topic with no message has no columns at all
        seen: dict[str, str] = {}  # one string object per distinct value (frame ids repeat)
        texts[col.name] = tuple(seen.setdefault(str(v), str(v)) for v in columns[col.base])
    stamp = None
    if compiled.stamp is not None:
        if n:
            sec = np.asarray(columns[compiled.stamp[0]], dtype=np.int64)
            nsec = np.asarray(columns[compiled.stamp[1]], dtype=np.int64)
            stamp = sec * 1_000_000_000 + nsec
        else:
            stamp = np.empty(0, dtype=np.int64)
    return values, texts, stamp


class ColumnBuffer:
    """The messages of one topic being read: getter tuples and log times, turned into numpy
    columns by :meth:`flush` so that memory holds 8 bytes per value, not Python objects."""

    def __init__(self, compiled: CompiledRequest) -> None:
        self.compiled = compiled
        self.times: list[int] = []
        self.rows: list[tuple[Any, ...]] = []
        self.failed = 0
        self._parts: list[
            tuple[Int64Array, dict[str, FloatArray], dict[str, tuple[str, ...]], Int64Array | None]
        ] = []
        self._flushed = 0

    def __len__(self) -> int:
        return self._flushed + len(self.rows)

    def flush(self) -> None:
        """Move the collected rows into numpy columns (lists are cleared in place)."""
        if not self.rows:
            return
        values, texts, stamp = assemble(self.compiled, self.rows)
        self._parts.append((np.asarray(self.times, dtype=np.int64), values, texts, stamp))
        self._flushed += len(self.rows)
        self.rows.clear()
        self.times.clear()

    def finish(
        self,
    ) -> tuple[Int64Array, dict[str, FloatArray], dict[str, tuple[str, ...]], Int64Array | None]:
        """Log times, value columns, text columns and stamps of every message read."""
        self.flush()
        if not self._parts:
            values, texts, stamp = assemble(self.compiled, [])
            return np.empty(0, dtype=np.int64), values, texts, stamp
        times = np.concatenate([p[0] for p in self._parts])
        values = {k: np.concatenate([p[1][k] for p in self._parts]) for k in self._parts[0][1]}
        texts = {k: tuple(v for p in self._parts for v in p[2][k]) for k in self._parts[0][2]}
        stamps = [p[3] for p in self._parts]
        stamp = np.concatenate(stamps) if stamps[0] is not None else None  # type: ignore[arg-type]
        return times, values, texts, stamp
