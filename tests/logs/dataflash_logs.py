"""A small DataFlash log as ArduPilot 3.5 and later write it, units in FMTU/UNIT/MULT records
(pymavlink has no DataFlash writer: the records are packed here as the format defines them)."""

from __future__ import annotations

import struct
from pathlib import Path

_STRUCT = {"B": "B", "b": "b", "c": "h", "f": "f", "n": "4s", "N": "16s", "Z": "64s", "Q": "Q"}
# name -> (type id, format, columns, unit ids, mult ids); FMT itself is type 0x80
_TYPES = {
    "UNIT": (129, "QbZ", "TimeUS,Id,Label", "s--", "F--"),
    "MULT": (130, "Qbd", "TimeUS,Id,Mult", "s--", "F--"),
    "FMTU": (131, "QBNN", "TimeUS,FmtType,UnitIds,MultIds", "s---", "F---"),
    # two packs (Inst 0 and 1); Curr in milliamps, Temp in centidegrees (format c)
    "BAT": (132, "QBffcB", "TimeUS,Inst,Volt,Curr,Temp,RemPct", "s#vAO%", "F-0C-0"),
    "PARM": (133, "QNf", "TimeUS,Name,Value", "s--", "F--"),
    "MSG": (134, "QZ", "TimeUS,Message", "s-", "F-"),
}
_UNITS = {"s": "s", "v": "V", "A": "A", "O": "degC", "%": "%", "-": ""}
_MULTS = {"-": 0.0, "0": 1.0, "F": 1e-6, "C": 1e-3}


def _fmt_of(fmt: str) -> str:
    return "<" + "".join("d" if c == "d" else _STRUCT[c] for c in fmt)


def _record(type_id: int, fmt: str, *values: object) -> bytes:
    return b"\xa3\x95" + bytes([type_id]) + struct.pack(_fmt_of(fmt), *values)


def write_dataflash(path: Path, seconds: float = 20.0) -> int:
    """A log of two battery packs at 10 Hz (pack 0: 16.0 V, 14 A, 25 degC, 80 %), a capacity
    parameter and a firmware line; returns the number of BAT messages of pack 0."""
    out = bytearray(
        _record(0x80, "BBnNZ", 0x80, 89, b"FMT", b"BBnNZ", b"Type,Length,Name,Format,Columns")
    )
    for name, (type_id, fmt, columns, _, _) in _TYPES.items():
        length = 3 + struct.calcsize(_fmt_of(fmt))
        out += _record(
            0x80, "BBnNZ", type_id, length, name.encode(), fmt.encode(), columns.encode()
        )
    for unit_id, label in _UNITS.items():
        out += _record(129, "QbZ", 0, ord(unit_id), label.encode())
    for mult_id, mult in _MULTS.items():
        out += _record(130, "Qbd", 0, ord(mult_id), mult)
    for type_id, _, _, units, mults in _TYPES.values():
        out += _record(131, "QBNN", 0, type_id, units.encode(), mults.encode())
    out += _record(134, "QZ", 1000, b"ArduCopter V4.3.7 (abcdef12)")
    out += _record(134, "QZ", 1000, b"Frame: QUAD/X")
    for name, value in (
        ("BATT_CAPACITY", 5200.0),
        ("FRAME_CLASS", 1.0),
        ("MOT_BAT_VOLT_MAX", 16.8),
    ):
        out += _record(133, "QNf", 2000, name.encode(), value)
    n = int(seconds * 10)
    for k in range(n):
        t_us = 1_000_000 + k * 100_000
        out += _record(132, "QBffcB", t_us, 0, 16.0, 14000.0, 2500, 80)
        out += _record(132, "QBffcB", t_us + 10, 1, 12.0, 1000.0, 2000, 50)
    path.write_bytes(bytes(out))
    return n
