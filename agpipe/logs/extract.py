"""Pull the requested fields out of deserialised ROS messages with as little Python as possible.

A :class:`TopicRequest` is compiled once per topic against the message definition into one
:func:`operator.attrgetter` over every distinct attribute path; per message the reader only calls
that getter and appends the tuple. :func:`assemble` turns the collected tuples into numpy columns
with one ``zip``. Paths the definition does not have resolve to nothing and give NaN columns.
"""

from __future__ import annotations

import operator
import re
import struct
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.serde.utils import check_sequence, check_string, ndtype

from agpipe.logs.topics import FieldSource, FloatArray, Int64Array, TopicRequest

__all__ = [
    "ColumnBuffer",
    "CompiledRequest",
    "assemble",
    "compile_request",
    "compile_ros1_reader",
    "field_kind",
    "same_row",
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


# ROS1 messages read straight from their bytes. rosbags' deserialiser builds every message as
# nested objects with a numpy array per covariance, most of which ingest never reads; the reader
# generated here walks the same bytes in the same order with the same checks (strings decoded,
# sequence lengths checked, one struct per fixed-size run) and returns only the getter's tuple.

_STRUCT = {
    "bool": "?",
    "byte": "b",
    "char": "B",
    "int8": "b",
    "uint8": "B",
    "int16": "h",
    "uint16": "H",
    "int32": "i",
    "uint32": "I",
    "int64": "q",
    "uint64": "Q",
    "float32": "f",
    "float64": "d",
}


class _Ros1Codegen:
    """Python source of ``read(raw) -> tuple`` for one message type and getter paths."""

    def __init__(self, fielddefs: FieldDefs, wanted: Sequence[str]) -> None:
        self.fielddefs = fielddefs
        self.wanted = {path: i for i, path in enumerate(wanted)}
        self.lines: list[str] = []
        self.structs: dict[str, Any] = {}  # names in the generated code: structs and dtypes
        self.fmt = ""  # the fixed-size run being collected: struct format, targets
        self.targets: list[str] = []
        self.found: set[str] = set()

    def flush(self) -> None:
        if not self.fmt:
            return
        name = f"S{len(self.structs)}"
        self.structs[name] = struct.Struct("<" + self.fmt)
        size = self.structs[name].size
        if self.targets:
            lhs = ", ".join(self.targets) + ","
            self.lines.append(f"    {lhs} = {name}.unpack_from(raw, pos)")
        else:  # only skipped bytes: still read, so a short message fails as rosbags' would
            self.lines.append(f"    {name}.unpack_from(raw, pos)")
        self.lines.append(f"    pos += {size}")
        self.fmt, self.targets = "", []

    def dtype(self, typename: str) -> str:
        """Name of the numpy type rosbags gives an array of ``typename``."""
        name = f"D_{typename}"
        self.structs[name] = getattr(np, ndtype(typename))
        return name

    def target(self, path: str) -> str | None:
        if path in self.wanted:
            self.found.add(path)
            return f"v{self.wanted[path]}"
        return None

    def string(self, path: str) -> None:
        self.flush()
        var = self.target(path) or "_s"
        self.lines += [
            "    n = U32(raw, pos)[0]",
            "    check_string(raw, pos, n, cdr=False)",
            f"    {var} = bytes(raw[pos + 4 : pos + 4 + n]).decode()",
            "    pos += 4 + n",
        ]

    def message(self, msgtype: str, prefix: str) -> None:
        for name, (nodetype, spec) in self.fielddefs[msgtype][1]:
            if name == "structure_needs_at_least_one_member":
                continue
            path = f"{prefix}{name}"
            if nodetype == Nodetype.NAME:
                self.message(spec, f"{path}.")
            elif nodetype == Nodetype.BASE:
                if spec[0] == "string":
                    self.string(path)
                    continue
                var = self.target(path)
                char = _STRUCT[spec[0]]
                if var is None:
                    self.fmt += f"{struct.calcsize(char)}x"
                else:
                    self.fmt += char
                    self.targets.append(var)
            elif nodetype == Nodetype.ARRAY:
                self.array(path, spec[0], spec[1])
            else:
                self.sequence(path, spec[0])

    def array(self, path: str, sub: tuple[Any, Any], length: int) -> None:
        subtype, subspec = sub
        if subtype == Nodetype.NAME:
            for _ in range(length):
                self.message(subspec, f"{path}[].")  # no getter path reaches inside
            return
        if subspec[0] == "string":
            for _ in range(length):
                self.string(f"{path}[]")
            return
        var = self.target(path)
        size = length * struct.calcsize(_STRUCT[subspec[0]])
        if var is None:
            self.fmt += f"{size}x"
            return
        self.flush()
        self.lines += [
            f"    {var} = frombuffer(raw, dtype={self.dtype(subspec[0])}, count={length}, "
            "offset=pos)",
            f"    pos += {size}",
        ]

    def sequence(self, path: str, sub: tuple[Any, Any]) -> None:
        self.flush()
        subtype, subspec = sub
        self.lines += ["    size = U32(raw, pos)[0]", "    pos += 4"]
        if subtype == Nodetype.NAME:  # no getter path reaches inside: rosbags reads it
            self.lines += [
                "    check_sequence(raw, pos, size, 0, MAX_SEQ)",
                f"    msgdef = typestore.get_msgdef({subspec!r})",
                "    for _ in range(size):",
                "        _, pos = msgdef.deserialize_ros1(raw, pos, msgdef.cls, typestore)",
            ]
            return
        if subspec[0] == "string":
            self.lines += [
                "    check_sequence(raw, pos, size, 4, MAX_SEQ)",
                "    for _ in range(size):",
                "        n = U32(raw, pos)[0]",
                "        check_string(raw, pos, n, cdr=False)",
                "        bytes(raw[pos + 4 : pos + 4 + n]).decode()",
                "        pos += 4 + n",
            ]
            return
        item = struct.calcsize(_STRUCT[subspec[0]])
        self.lines.append(f"    check_sequence(raw, pos, size, {item}, MAX_SEQ)")
        var = self.target(path) or "_a"
        self.lines += [
            f"    {var} = frombuffer(raw, dtype={self.dtype(subspec[0])}, count=size, offset=pos)",
            f"    pos += size * {item}",
        ]


def compile_ros1_reader(
    compiled: CompiledRequest, typestore: Any
) -> Callable[[bytes | memoryview], tuple[Any, ...]] | None:
    """``raw -> tuple``: what ``compiled.getter(typestore.deserialize_ros1(raw, msgtype))``
    returns, read from the ROS1 bytes without building the message; ``None`` when some path is
    not a plain field of the definition (the caller then deserialises)."""
    bases = list(compiled.paths)
    msgtype = compiled.request.msgtype
    fielddefs = typestore.fielddefs
    if msgtype not in fielddefs:
        return None
    gen = _Ros1Codegen(fielddefs, bases)
    gen.message(msgtype, "")
    gen.flush()
    if gen.found != set(bases):
        return None
    values = ", ".join(f"v{i}" for i in range(len(bases)))
    source = "\n".join(
        [
            "def read(raw):",
            "    pos = 0",
            *gen.lines,
            f"    return ({values}{',' if bases else ''})",
        ]
    )
    namespace: dict[str, Any] = {
        **gen.structs,
        "U32": struct.Struct("<I").unpack_from,
        "check_string": check_string,
        "check_sequence": check_sequence,
        "frombuffer": np.frombuffer,
        "MAX_SEQ": typestore.max_sequence_length,
        "typestore": typestore,
    }
    exec(compile(source, f"<agpipe ros1 reader {msgtype}>", "exec"), namespace)
    read: Callable[[bytes | memoryview], tuple[Any, ...]] = namespace["read"]
    return read


def same_row(a: tuple[Any, ...], b: tuple[Any, ...]) -> bool:
    """Whether two getter tuples hold the same values (arrays element by element, NaN equal)."""
    if len(a) != len(b):
        return False
    for x, y in zip(a, b, strict=True):
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            xa, ya = np.asarray(x), np.asarray(y)
            if xa.dtype != ya.dtype or not np.array_equal(xa, ya, equal_nan=True):
                return False
        elif type(x) is not type(y) or (x != y and not (x != x and y != y)):
            return False
    return True


def message_reader(
    compiled: CompiledRequest, typestore: Any, ros1: bool
) -> Callable[[bytes | memoryview], tuple[Any, ...]]:
    """``raw -> getter tuple`` for one topic: a ROS1 message read from its bytes
    (:func:`compile_ros1_reader`) once the first message read both ways gave the same tuple,
    else rosbags' deserialiser and the getter. Raises what either raises on a bad message."""
    msgtype = compiled.request.msgtype
    deserialize = typestore.deserialize_ros1 if ros1 else typestore.deserialize_cdr
    getter = compiled.getter

    def full(raw: bytes | memoryview) -> tuple[Any, ...]:
        return getter(deserialize(raw, msgtype))

    fast = compile_ros1_reader(compiled, typestore) if ros1 else None
    if fast is None:
        return full
    chosen: Callable[[bytes | memoryview], tuple[Any, ...]] = full

    def first(raw: bytes | memoryview) -> tuple[Any, ...]:
        nonlocal chosen
        row = full(raw)  # a bad first message raises here, and the next one is checked
        try:
            agree = same_row(fast(raw), row)
        except Exception:  # the generated reader must never be the one that fails
            agree = False
        chosen = fast if agree else full
        return row

    chosen = first

    def read(raw: bytes | memoryview) -> tuple[Any, ...]:
        return chosen(raw)

    return read
