"""ROS messages read straight from their bytes, ROS1 and ROS2 (CDR) alike.

rosbags' deserialiser builds every message as nested objects with a numpy array per covariance,
most of which ingest never reads. The reader generated here for one message type and the getter
paths a profile asks for walks the same bytes in the same order with the same checks (strings
decoded and terminated, sequence lengths checked, the CDR alignment and trailing-size rule, one
struct per fixed-size run) and returns only the getter's tuple. :func:`message_reader` uses it
for a topic once the first message read both ways gave the same tuple, else rosbags' own
deserialiser; a message that is not little-endian CDR goes to rosbags too.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.serde import SerdeError
from rosbags.serde.utils import align, check_sequence, check_string, ndtype

from agpipe.logs.extract import CompiledRequest

__all__ = ["compile_byte_reader", "compile_ros1_reader", "message_reader", "same_row"]

FieldDefs = Mapping[str, Any]
Reader = Callable[[bytes | memoryview], tuple[Any, ...]]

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
_SIZE = {name: struct.calcsize(char) for name, char in _STRUCT.items()}


def _lowbit(n: int) -> int:
    return n & -n


class _Codegen:
    """Python source of ``read(raw) -> tuple`` for one message type and getter paths.

    ROS1 packs fields with no padding. CDR aligns every primitive to its size (strings and
    sequence lengths to 4) relative to the first byte after the 4-byte encapsulation header:
    the generated code slices that header off, as rosbags does. ``aligned`` is what is known at
    code-generation time of the current position's alignment (8 at the start, 1 after a
    string); within a fixed-size run the padding is static where the run's start alignment
    allows, else the run ends and the position is aligned at run time.
    """

    def __init__(self, fielddefs: FieldDefs, wanted: Sequence[str], typestore: Any, cdr: bool):
        self.fielddefs = fielddefs
        self.typestore = typestore
        self.cdr = cdr
        self.wanted = {path: i for i, path in enumerate(wanted)}
        self.lines: list[str] = []
        self.names: dict[str, Any] = {}  # names in the generated code: structs and dtypes
        self.fmt = ""  # the fixed-size run being collected: struct format, targets
        self.targets: list[str] = []
        self.found: set[str] = set()
        self.aligned = 8  # known alignment of the position when no run is open
        self.run_align = 8  # known alignment of the open run's start
        self.rel = 0  # bytes in the open run

    # -- fixed-size runs -------------------------------------------------------------------
    def flush(self) -> None:
        if not self.fmt:
            return
        name = f"S{len(self.names)}"
        self.names[name] = struct.Struct("<" + self.fmt)
        size = self.names[name].size
        if self.targets:
            lhs = ", ".join(self.targets) + ","
            self.lines.append(f"    {lhs} = {name}.unpack_from(raw, pos)")
        else:  # only skipped bytes: still read, so a short message fails as rosbags' would
            self.lines.append(f"    {name}.unpack_from(raw, pos)")
        self.lines.append(f"    pos += {size}")
        self.aligned = min(self.run_align, _lowbit(self.rel)) if self.rel else self.run_align
        self.fmt, self.targets, self.rel = "", [], 0

    def align_to(self, need: int) -> None:
        """Pad to ``need`` (CDR only): statically inside a run whose start alignment allows
        it, else at run time once the run is written."""
        if not self.cdr or need <= 1:
            return
        if self.fmt and self.run_align >= need:
            pad = -self.rel % need
            if pad:
                self.fmt += f"{pad}x"
                self.rel += pad
            return
        self.flush()
        if self.aligned < need:
            self.lines.append(f"    pos = (pos + {need - 1}) & -{need}")
            self.aligned = need

    def fixed(self, piece: str, size: int, target: str | None) -> None:
        """Append ``size`` bytes (``piece`` of a struct format) to the open run."""
        if not self.fmt:
            self.run_align, self.rel = self.aligned, 0
        self.fmt += piece
        self.rel += size
        if target is not None:
            self.targets.append(target)

    # -- fields ----------------------------------------------------------------------------
    def dtype(self, typename: str) -> str:
        """Name of the numpy type rosbags gives an array of ``typename``."""
        name = f"D_{typename}"
        self.names[name] = getattr(np, ndtype(typename))
        return name

    def target(self, path: str) -> str | None:
        if path in self.wanted:
            self.found.add(path)
            return f"v{self.wanted[path]}"
        return None

    def string(self, path: str) -> None:
        self.align_to(4)
        self.flush()
        var = self.target(path) or "_s"
        end = "n - 1" if self.cdr else "n"
        self.lines += [
            "    n = U32(raw, pos)[0]",
            f"    check_string(raw, pos, n, cdr={self.cdr})",
            f"    {var} = bytes(raw[pos + 4 : pos + 4 + {end}]).decode()",
            "    pos += 4 + n",
        ]
        self.aligned = 1

    def primitive(self, path: str, typename: str) -> None:
        size = _SIZE[typename]
        self.align_to(size)
        var = self.target(path)
        self.fixed(_STRUCT[typename] if var else f"{size}x", size, var)

    def message(self, msgtype: str, prefix: str) -> None:
        for name, (nodetype, spec) in self.fielddefs[msgtype][1]:
            if name == "structure_needs_at_least_one_member" and not self.cdr:
                continue
            path = f"{prefix}{name}"
            if nodetype == Nodetype.NAME:
                self.message(spec, f"{path}.")
            elif nodetype == Nodetype.BASE:
                if spec[0] == "string":
                    self.string(path)
                else:
                    self.primitive(path, spec[0])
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
        item = _SIZE[subspec[0]]
        size = length * item
        self.align_to(item)
        var = self.target(path)
        if var is None:
            self.fixed(f"{size}x", size, None)
            return
        self.flush()
        self.lines += [
            f"    {var} = frombuffer(raw, dtype={self.dtype(subspec[0])}, count={length}, "
            "offset=pos)",
            f"    pos += {size}",
        ]
        self.aligned = min(8, _lowbit(size)) if self.cdr and size else self.aligned

    def sequence(self, path: str, sub: tuple[Any, Any]) -> None:
        self.align_to(4)
        self.flush()
        subtype, subspec = sub
        self.lines += ["    size = U32(raw, pos)[0]", "    pos += 4"]
        self.aligned = 4
        if subtype == Nodetype.NAME:  # no getter path reaches inside: rosbags reads it
            self.lines += [
                f"    check_sequence(raw, pos, size, {1 if self.cdr else 0}, MAX_SEQ)",
                f"    msgdef = typestore.get_msgdef({subspec!r})",
                "    for _ in range(size):",
            ]
            if self.cdr:
                need = align(sub, self.typestore)
                self.lines += [
                    f"        pos = (pos + {need - 1}) & -{need}",
                    "        _, pos = msgdef.deserialize_cdr_le(raw, pos, msgdef.cls, typestore)",
                ]
                self.aligned = 1  # the elements' own layout: nothing known after them
            else:
                self.lines.append(
                    "        _, pos = msgdef.deserialize_ros1(raw, pos, msgdef.cls, typestore)"
                )
            return
        if subspec[0] == "string":
            self.lines += [
                f"    check_sequence(raw, pos, size, {5 if self.cdr else 4}, MAX_SEQ)",
                "    for _ in range(size):",
            ]
            if self.cdr:
                self.lines.append("        pos = (pos + 3) & -4")
            end = "n - 1" if self.cdr else "n"
            self.lines += [
                "        n = U32(raw, pos)[0]",
                f"        check_string(raw, pos, n, cdr={self.cdr})",
                f"        bytes(raw[pos + 4 : pos + 4 + {end}]).decode()",
                "        pos += 4 + n",
            ]
            self.aligned = 1
            return
        item = _SIZE[subspec[0]]
        self.lines.append(f"    check_sequence(raw, pos, size, {item}, MAX_SEQ)")
        if self.cdr and item > 4:
            self.lines += ["    if size:", f"        pos = (pos + {item - 1}) & -{item}"]
        var = self.target(path) or "_a"
        self.lines += [
            f"    {var} = frombuffer(raw, dtype={self.dtype(subspec[0])}, count=size, offset=pos)",
            f"    pos += size * {item}",
        ]
        self.aligned = min(4, item) if self.cdr else 1


def compile_byte_reader(compiled: CompiledRequest, typestore: Any, *, cdr: bool) -> Reader | None:
    """``raw -> tuple``: what ``compiled.getter`` of rosbags' deserialised message returns, read
    from the ROS1 or CDR bytes without building the message; ``None`` when some path is not a
    plain field of the definition (the caller then deserialises)."""
    bases = list(compiled.paths)
    msgtype = compiled.request.msgtype
    fielddefs = typestore.fielddefs
    if msgtype not in fielddefs:
        return None
    gen = _Codegen(fielddefs, bases, typestore, cdr)
    gen.message(msgtype, "")
    gen.flush()
    if gen.found != set(bases):
        return None
    values = ", ".join(f"v{i}" for i in range(len(bases)))
    if cdr:
        head = [
            "def read(raw0):",
            "    if len(raw0) < 4 or raw0[0] != 0 or raw0[1] != 1:",
            "        return full(raw0)  # big-endian or not CDR: rosbags decides",
            "    raw = memoryview(raw0)[4:]",
            "    pos = 0",
        ]
        tail = [
            "    if pos + 3 < len(raw):",
            "        raise SerdeError(MISMATCH)",
        ]
    else:
        head, tail = ["def read(raw):", "    pos = 0"], []
    source = "\n".join([*head, *gen.lines, *tail, f"    return ({values}{',' if bases else ''})"])
    getter = compiled.getter
    namespace: dict[str, Any] = {
        **gen.names,
        "U32": struct.Struct("<I").unpack_from,
        "check_string": check_string,
        "check_sequence": check_sequence,
        "frombuffer": np.frombuffer,
        "MAX_SEQ": typestore.max_sequence_length,
        "typestore": typestore,
        "SerdeError": SerdeError,
        "MISMATCH": f"CDR message size mismatch for {msgtype!r}.",
        "full": lambda raw: getter(typestore.deserialize_cdr(raw, msgtype)),
    }
    kind = "cdr" if cdr else "ros1"
    exec(compile(source, f"<agpipe {kind} reader {msgtype}>", "exec"), namespace)
    read: Reader = namespace["read"]
    return read


def compile_ros1_reader(compiled: CompiledRequest, typestore: Any) -> Reader | None:
    """:func:`compile_byte_reader` of ROS1 bytes."""
    return compile_byte_reader(compiled, typestore, cdr=False)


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


# Definitions whose generated reader agreed with rosbags on a first message in this process:
# a later bag of the same definition and paths skips the check (and rosbags' generation of its
# deserialiser, which costs more than reading a small bag).
_VERIFIED: set[tuple[Any, ...]] = set()


def _definition(fielddefs: FieldDefs, msgtype: str) -> tuple[Any, ...]:
    """The full field tree of ``msgtype`` (nested types expanded), hashable."""
    fields: list[tuple[Any, ...]] = []
    for name, (nodetype, spec) in fielddefs[msgtype][1]:
        if nodetype == Nodetype.NAME:
            fields.append((name, _definition(fielddefs, spec)))
        elif nodetype in (Nodetype.ARRAY, Nodetype.SEQUENCE) and spec[0][0] == Nodetype.NAME:
            fields.append((name, nodetype, repr(spec[1:]), _definition(fielddefs, spec[0][1])))
        else:
            fields.append((name, nodetype, repr(spec)))
    return (msgtype, tuple(fields))


def message_reader(compiled: CompiledRequest, typestore: Any, ros1: bool) -> Reader:
    """``raw -> getter tuple`` for one topic: the message read from its bytes
    (:func:`compile_byte_reader`) once the first message read both ways gave the same tuple
    (in this process, for this definition and these paths), else rosbags' deserialiser and the
    getter. Raises what either raises on a bad message."""
    msgtype = compiled.request.msgtype
    deserialize = typestore.deserialize_ros1 if ros1 else typestore.deserialize_cdr
    getter = compiled.getter

    def full(raw: bytes | memoryview) -> tuple[Any, ...]:
        return getter(deserialize(raw, msgtype))

    fast = compile_byte_reader(compiled, typestore, cdr=not ros1)
    if fast is None:
        return full
    key = (ros1, compiled.paths, _definition(typestore.fielddefs, msgtype))
    if key in _VERIFIED:
        return fast
    chosen: Reader = full

    def first(raw: bytes | memoryview) -> tuple[Any, ...]:
        nonlocal chosen
        row = full(raw)  # a bad first message raises here, and the next one is checked
        try:
            agree = same_row(fast(raw), row)
        except Exception:  # the generated reader must never be the one that fails
            agree = False
        chosen = fast if agree else full
        if agree:
            _VERIFIED.add(key)
        return row

    chosen = first

    def read(raw: bytes | memoryview) -> tuple[Any, ...]:
        return chosen(raw)

    return read
