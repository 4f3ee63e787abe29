"""Timeline messages built in bulk: every message of a channel as one layout (pure numpy, no I/O).

A timeline of N samples has N messages per channel that differ only in their values, so a
channel's messages are one *layout*: a list of segments, constant bytes (protobuf keys and
lengths, frame ids, JSON keys) or value columns (one entry per message). :func:`pack` lays the
segments of one or more layouts side by side in one structured array whose rows, viewed as bytes,
are the messages (the MCAP writer packs the Message records' headers into the same rows). Every
message of a channel has the same width:

- **protobuf** (the Foxglove schemas): doubles as wire type 1 (8 bytes), every field written
  even when it is zero (a proto3 parser reads an explicit zero as the default), integers as
  varints padded to a fixed width with continuation bytes (``0x80``), which protobuf parsers
  accept (protobufjs tests for it: google/protobuf#1530), so every submessage has one length;
- **JSON**: numbers in fixed-width scientific notation with 18 significant digits (enough for
  every double to parse back to itself, see :func:`json_numbers`), positive numbers and
  ``null`` padded with spaces, which JSON allows around any value.

Foxglove, the TypeScript reader and ``rerun mcap check`` decode these messages, and they decode
to the values of the SDK's own encoding (``tests/viewers``, ``tests/outputs/test_wire.py``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from agpipe.types import FloatArray

__all__ = [
    "NUMBER_WIDTH",
    "Layout",
    "Rows",
    "Segment",
    "Stamps",
    "frame_transforms",
    "json_choices",
    "json_number_layout",
    "json_numbers",
    "layout_width",
    "location_fixes",
    "pack",
    "padded_varints",
    "poses_in_frame",
    "poses_in_frame_list",
    "rows",
    "stamps",
]

Rows = npt.NDArray[np.uint8]
"""``(n, width)`` bytes: row ``i`` is message ``i``."""

Segment = bytes | npt.NDArray[Any]
"""Part of a message: constant bytes, or one value per message (a 1-D array of a fixed-size
dtype, or an ``(n, k)`` array whose rows are the parts)."""

Layout = list[Segment]
"""The segments of a channel's messages, in order: concatenated, row ``i`` is message ``i``."""

NUMBER_WIDTH = 25
"""Characters of one JSON number of :func:`json_numbers` (sign or space, 18 digits, point,
``e``, exponent sign and three exponent digits)."""

_SIGNIFICANT = 18
_SPACE = ord(" ")


def _width(segment: Segment) -> int:
    if isinstance(segment, bytes):
        return len(segment)
    return segment.dtype.itemsize * math.prod(segment.shape[1:])


def layout_width(layout: Sequence[Segment]) -> int:
    """Bytes of one message of ``layout``."""
    return sum(_width(s) for s in layout)


def pack(n: int, segments: Sequence[Segment]) -> npt.NDArray[np.void]:
    """``n`` packed rows (a structured array without padding) whose row ``i`` is the
    concatenation of the segments: constant bytes as they are, an array's row ``i`` in its own
    dtype (use explicit little-endian dtypes such as ``<f8``). ``.view(np.uint8)`` gives the
    bytes.

    The constants are written by filling every row from one template row, then each value
    column is copied into its field: one strided copy per column, none per constant."""
    formats: list[tuple[Any, ...]] = []
    values: list[tuple[str, npt.NDArray[Any]]] = []
    template = bytearray()
    for i, segment in enumerate(segments):
        name = f"s{i}"
        if isinstance(segment, bytes):
            if segment:
                formats.append((name, f"V{len(segment)}"))
                template += segment
            continue
        if segment.shape[0] != n:
            raise ValueError(f"segment {i} has {segment.shape[0]} rows, expected {n}")
        width = _width(segment)
        if segment.ndim == 1:
            formats.append((name, segment.dtype))
        else:
            # An (n, k) block as one opaque field: copied as whole rows of bytes.
            formats.append((name, f"V{width}"))
            segment = np.ascontiguousarray(segment).view(f"V{width}").reshape(n)
        values.append((name, segment))
        template += bytes(width)
    dtype = np.dtype(formats)  # packed: no alignment padding between fields
    out = np.empty(n, dtype)
    if dtype.itemsize:
        out.view(f"V{dtype.itemsize}")[:] = np.void(bytes(template))
    for name, value in values:
        out[name] = value
    return out


def rows(n: int, layout: Sequence[Segment]) -> Rows:
    """:func:`pack` as ``(n, width)`` bytes."""
    table = pack(n, layout)
    return table.view(np.uint8).reshape(n, table.dtype.itemsize)


# --- protobuf -----------------------------------------------------------------------------


def varint(value: int) -> bytes:
    """The canonical (shortest) protobuf varint of a non-negative ``value``."""
    if value < 0:
        raise ValueError(f"varint of a negative value {value}")
    out = bytearray()
    while True:
        low = value & 0x7F
        value >>= 7
        if value:
            out.append(low | 0x80)
        else:
            out.append(low)
            return bytes(out)


def _key(field: int, wire_type: int) -> bytes:
    return varint(field << 3 | wire_type)


def padded_varints(values: npt.ArrayLike, width: int) -> Rows:
    """``(n, width)`` protobuf varints of non-negative integers, each padded to ``width`` bytes
    with continuation bytes (values must be below ``2 ** (7 * width)``)."""
    v = np.asarray(values, dtype=np.int64)
    if v.size and (int(v.min()) < 0 or int(v.max()) >= 2 ** (7 * width)):
        raise ValueError(f"varints of width {width} need values in [0, 2**{7 * width})")
    shifts = (7 * np.arange(width)).astype(np.uint64)
    out = ((v.astype(np.uint64)[:, None] >> shifts) & np.uint64(0x7F)).astype(np.uint8)
    out[:, :-1] |= 0x80
    return out


class Stamps(NamedTuple):
    """Header times as ``google.protobuf.Timestamp`` parts: padded varints of the seconds and
    nanoseconds (``(n, 5)`` each; 5 bytes hold seconds until the year 3058), built once and
    shared by every channel of a timeline (:func:`stamps`)."""

    seconds: Rows
    nanos: Rows

    def __len__(self) -> int:
        return int(self.seconds.shape[0])


def stamps(ns: npt.ArrayLike) -> Stamps:
    """The :class:`Stamps` of times ``ns`` (ns since the Unix epoch, non-negative)."""
    seconds, nanos = np.divmod(np.asarray(ns, np.int64).ravel(), 1_000_000_000)
    return Stamps(padded_varints(seconds, 5), padded_varints(nanos, 5))


def _double(field: int, values: npt.ArrayLike) -> Layout:
    return [_key(field, 1), np.ascontiguousarray(values, dtype="<f8")]


def _string(field: int, text: str) -> bytes:
    data = text.encode()
    return _key(field, 2) + varint(len(data)) + data


def _message(field: int, segments: Sequence[Segment]) -> Layout:
    return [_key(field, 2) + varint(layout_width(segments)), *segments]


def _timestamp(field: int, when: Stamps) -> Layout:
    return _message(field, [_key(1, 0), when.seconds, _key(2, 0), when.nanos])


def _vector3(xyz: FloatArray) -> Layout:
    return [*_double(1, xyz[:, 0]), *_double(2, xyz[:, 1]), *_double(3, xyz[:, 2])]


def _quaternion(q: FloatArray) -> Layout:
    return [*_double(1, q[:, 0]), *_double(2, q[:, 1]), *_double(3, q[:, 2]), *_double(4, q[:, 3])]


def _pose(xyz: FloatArray, quat: FloatArray) -> Layout:
    """``foxglove.Pose``: position (field 1) and orientation (field 2)."""
    return [*_message(1, _vector3(xyz)), *_message(2, _quaternion(quat))]


def poses_in_frame(when: Stamps, frame_id: str, xyz: FloatArray, quat: FloatArray) -> Layout:
    """``foxglove.PoseInFrame`` messages: header times ``when``, position ``xyz`` ``(n, 3)`` (m)
    and orientation ``quat`` ``(n, 4)`` (x, y, z, w)."""
    return [*_timestamp(1, when), _string(2, frame_id), *_message(3, _pose(xyz, quat))]


def poses_in_frame_list(when_ns: int, frame_id: str, xyz: FloatArray, quat: FloatArray) -> bytes:
    """One ``foxglove.PosesInFrame`` message: header time ``when_ns`` (ns since the Unix epoch)
    and one pose per row of ``xyz`` ``(n, 3)`` (m) and ``quat`` ``(n, 4)``."""
    head = rows(1, [*_timestamp(1, stamps([when_ns])), _string(2, frame_id)])
    poses = rows(int(xyz.shape[0]), _message(3, _pose(xyz, quat)))
    return head.tobytes() + poses.tobytes()


def frame_transforms(
    when: Stamps, parent_frame_id: str, child_frame_id: str, xyz: FloatArray, quat: FloatArray
) -> Layout:
    """``foxglove.FrameTransform`` messages ``parent -> child``: translation ``xyz`` ``(n, 3)``
    (m) and rotation ``quat`` ``(n, 4)`` (x, y, z, w), header times ``when``."""
    return [
        *_timestamp(1, when),
        _string(2, parent_frame_id),
        _string(3, child_frame_id),
        *_message(4, _vector3(xyz)),
        *_message(5, _quaternion(quat)),
    ]


def location_fixes(
    when: Stamps,
    frame_id: str,
    lat_deg: FloatArray,
    lon_deg: FloatArray,
    altitude_m: FloatArray,
    rgba: FloatArray,
) -> Layout:
    """``foxglove.LocationFix`` messages (WGS 84 degrees, altitude m, colour ``rgba``
    ``(n, 4)`` in [0, 1]); no covariance (type unknown)."""
    return [
        *_double(1, lat_deg),
        *_double(2, lon_deg),
        *_double(3, altitude_m),
        *_timestamp(6, when),
        _string(7, frame_id),
        *_message(8, _quaternion(rgba)),  # foxglove.Color: doubles r, g, b, a = fields 1-4
    ]


# --- JSON ---------------------------------------------------------------------------------


def _exact_enough() -> bool:
    """True where numpy's long double has a 64-bit mantissa (x86 extended precision), which
    :func:`json_numbers` needs for 18 correct digits."""
    return int(np.finfo(np.longdouble).nmant) >= 63


_POW10_MIN = -400
_POW10 = np.power(np.longdouble(10), np.arange(_POW10_MIN, 401).astype(np.longdouble))
"""``10**p`` in extended precision for ``p`` in [-400, 400], looked up instead of computed."""


def _scaled(a: FloatArray, k: npt.NDArray[np.int64]) -> npt.NDArray[np.longdouble]:
    """``rint(a * 10**(17 - k))`` in extended precision."""
    scale = _POW10[np.clip(17 - k - _POW10_MIN, 0, len(_POW10) - 1)]
    return np.rint(a.astype(np.longdouble) * scale)


_FOUR_DIGITS = np.frombuffer(b"".join(f"{i:04d}".encode() for i in range(10_000)), "<u4")
"""The ASCII of ``0000`` to ``9999``, each as the 4 bytes of one ``<u4``: a lookup of 4-byte
elements is a fast gather (a table of 3-byte rows is not)."""

_ZERO = ord("0")


def _nine_digits(part: npt.NDArray[np.int64]) -> Layout:
    """The 9 ASCII digits of integers below ``10**9``: one byte and two lookups of four."""
    lead, rest = np.divmod(part, 100_000_000)
    middle, tail = np.divmod(rest, 10_000)
    return [(lead + _ZERO).astype(np.uint8), _FOUR_DIGITS[middle], _FOUR_DIGITS[tail]]


def json_numbers(values: npt.ArrayLike) -> Rows:
    """``(n, NUMBER_WIDTH)`` JSON numbers: ``-d.ddddddddddddddddde+xxx`` (a space for the sign
    of positive numbers), non-finite values as ``null`` padded with spaces.

    The 18 digits are ``rint(|v| * 10**(17 - k))`` in extended precision (one rounding of
    ``2**-64``, so at most 0.66 units of the last digit from ``|v|``, a relative error of
    ``7e-18``, far inside half a double's spacing, ``1.1e-16``): every number parses back to
    the double it came from. Where long doubles are no wider than doubles, Python formats each
    number, correctly rounded.
    """
    v = np.asarray(values, dtype=np.float64).ravel()
    n = v.shape[0]
    finite = np.isfinite(v)
    if not _exact_enough():
        return _python_numbers(v, finite, np.full((n, NUMBER_WIDTH), _SPACE, dtype=np.uint8))
    a = np.where(finite, np.abs(v), 0.0)
    zero = a == 0.0
    k = np.floor(np.log10(np.where(zero, 1.0, a))).astype(np.int64)
    d = _scaled(a, k)
    for _ in range(2):  # log10 may be off by one next to a power of ten
        high, low = d >= np.longdouble(10**18), (d < np.longdouble(10**17)) & ~zero
        if not (high.any() or low.any()):
            break
        k = k + high - low
        d = np.where(high | low, _scaled(a, k), d)
    upper, lower = np.divmod(np.where(zero, 0, d).astype(np.int64), 1_000_000_000)
    first, *upper_rest = _nine_digits(upper)
    k = np.where(zero, 0, k)
    e = np.abs(k)
    layout: Layout = [
        np.where(np.signbit(v), ord("-"), _SPACE).astype(np.uint8),
        first,
        b".",
        *upper_rest,
        *_nine_digits(lower),
        b"e",
        np.where(k < 0, ord("-"), ord("+")).astype(np.uint8),
        (e // 100 + _ZERO).astype(np.uint8),
        (e // 10 % 10 + _ZERO).astype(np.uint8),
        (e % 10 + _ZERO).astype(np.uint8),
    ]
    out = rows(n, layout)
    if not finite.all():
        out[~finite] = _NULL
    return out


_NULL = np.frombuffer(b"null".ljust(NUMBER_WIDTH), np.uint8)


def _python_numbers(v: FloatArray, finite: npt.NDArray[np.bool_], out: Rows) -> Rows:
    for i, x in enumerate(v.tolist()):
        if not finite[i]:
            out[i] = _NULL
            continue
        mantissa, exponent = f"{x:.17e}".split("e")
        sign = "" if mantissa.startswith("-") else " "
        text = f"{sign}{mantissa}e{exponent[0]}{abs(int(exponent)):03d}"
        out[i] = np.frombuffer(text.encode(), np.uint8)
    return out


def json_number_layout(key: str, values: npt.ArrayLike) -> Layout:
    """``{"key": number}`` per value (:func:`json_numbers`; non-finite as ``null``)."""
    return [f'{{"{key}": '.encode(), json_numbers(values), b"}"]


def json_choices(choices: Sequence[bytes], index: npt.ArrayLike) -> Layout:
    """Message ``i`` is ``choices[index[i]]``, every choice padded with spaces before its
    closing brace to the longest (all must be JSON objects)."""
    width = max(len(c) for c in choices)
    table = np.stack(
        [np.frombuffer(c[:-1] + b" " * (width - len(c)) + c[-1:], np.uint8) for c in choices]
    )
    return [table[np.asarray(index, dtype=np.intp)]]
