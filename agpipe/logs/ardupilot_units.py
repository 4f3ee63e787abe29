"""What ArduPilot logs mean: units of DataFlash fields, GPS time, frames, events and params.

Pure tables and functions shared by the DataFlash (``.bin``) and MAVLink (``.tlog``) readers.

- **Units**: a DataFlash log from ArduPilot 3.5 on describes every field with ``FMTU`` (a unit
  and a multiplier per column); pymavlink folds them into unit strings such as ``cV`` (a
  multiplier prefix and a base unit). Older logs have no ``FMTU``: their units are the
  documented ones of the firmware that wrote them (:data:`LEGACY_UNITS`; ArduCopter 3.3's
  ``CURR`` logs ``Volt`` in centivolts and ``Curr`` in centiamps as integers). A value is
  converted from its logged unit to the unit of the agpipe input it fills (the suffix of its
  name: ``voltage_v`` -> V, ``roll_rad`` -> rad, ``lat_deg`` -> deg).
- **GPS time**: week and milliseconds of the week since 1980-01-06, ahead of UTC by the leap
  seconds of the day (:func:`gps_to_unix_us`).
- **Vehicle**: ArduCopter's frame class and the ``Frame:`` line it logs, the pack's cells from
  the thrust-scaling voltage, the capacity from ``BATT_CAPACITY``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt

from agpipe.logs.topics import Int64Array

__all__ = [
    "ARDUCOPTER_EVENTS",
    "LEGACY_UNITS",
    "convert_unit",
    "frame_rotors",
    "gps_to_unix_us",
    "input_unit",
    "legacy_unit",
    "parse_unit",
    "vehicle_facts",
]

_GPS_EPOCH_UNIX_S = 315_964_800  # 1980-01-06T00:00:00Z
_WEEK_S = 604_800
# (first UTC second it applies, GPS - UTC in s): the leap seconds since GPS time began
_LEAP_S = (
    (915_148_800, 13),  # 1999-01-01
    (1_136_073_600, 14),  # 2006-01-01
    (1_230_768_000, 15),  # 2009-01-01
    (1_341_100_800, 16),  # 2012-07-01
    (1_435_708_800, 17),  # 2015-07-01
    (1_483_228_800, 18),  # 2017-01-01
)


def gps_to_unix_us(week: npt.ArrayLike, week_ms: npt.ArrayLike) -> Int64Array:
    """UTC microseconds since the Unix epoch of GPS weeks and milliseconds of the week, with
    the leap seconds of the date (13 s in 1999 ... 18 s since 2017). pymavlink's own clock
    subtracts 18 s whatever the date: 1 s off for a 2015-2016 log."""
    gps_us = (np.asarray(week, dtype=np.int64) * _WEEK_S + _GPS_EPOCH_UNIX_S) * 1_000_000
    gps_us = gps_us + np.asarray(week_ms, dtype=np.int64) * 1000
    leap_us = np.zeros_like(gps_us)
    for start, leap in _LEAP_S:  # ascending: the last one that applies wins
        leap_us = np.where(
            gps_us - leap * 1_000_000 >= start * 1_000_000, leap * 1_000_000, leap_us
        )
    out: Int64Array = gps_us - leap_us
    return out


# Units of the fields agpipe reads, for logs written before FMTU existed (ArduPilot < 3.5),
# after pymavlink's format-character multipliers (c, C, e, E: x0.01; L: x1e-7). Integer
# battery fields are centivolts/centiamps (ArduCopter 3.2-3.4 CURR), float ones volts/amps.
LEGACY_UNITS: Mapping[str, Mapping[str, str]] = {
    "CURR": {"Volt": "cV", "Curr": "cA", "Vcc": "mV", "CurrTot": "mAh"},
    "BAT": {"Volt": "V", "Curr": "A", "CurrTot": "mAh", "Temp": "degC"},
    "BATT": {"Volt": "V", "Curr": "A", "CurrTot": "mAh", "Temp": "degC"},
    "ATT": {"Roll": "deg", "Pitch": "deg", "Yaw": "deg"},
    **{
        name: {
            "Roll": "deg",
            "Pitch": "deg",
            "Yaw": "deg",
            **{f"V{a}": "m/s" for a in "NED"},
            **{f"P{a}": "m" for a in "NED"},
        }
        for name in ("EKF1", "NKF1", "XKF1")
    },
    "IMU": {
        **{f"Gyr{a}": "rad/s" for a in "XYZ"},
        **{f"Acc{a}": "m/s/s" for a in "XYZ"},
        "Temp": "degC",
    },
    "GPS": {"Lat": "deglatitude", "Lng": "deglongitude", "Alt": "m", "Spd": "m/s", "VZ": "m/s"},
}
_FLOAT_FORMATS = frozenset("fdg")

_PREFIX = {"d": 0.1, "c": 0.01, "m": 1e-3, "µ": 1e-6, "u": 1e-6, "n": 1e-9}
# base unit -> (agpipe unit, factor)
_BASE: Mapping[str, tuple[str, float]] = {
    "V": ("V", 1.0),
    "A": ("A", 1.0),
    "m": ("m", 1.0),
    "m/s": ("m/s", 1.0),
    "m/s/s": ("m/s/s", 1.0),
    "rad": ("rad", 1.0),
    "rad/s": ("rad/s", 1.0),
    "deg": ("rad", math.pi / 180.0),
    "deg/s": ("rad/s", math.pi / 180.0),
    "deglatitude": ("deg", 1.0),
    "deglongitude": ("deg", 1.0),
    "degC": ("degC", 1.0),
    "%": ("%", 1.0),
    "Ah": ("Ah", 1.0),
    "G": ("m/s/s", 9.80665),  # standard gravity (MAVLink's mG)
    "degE7": ("deg", 1e-7),  # MAVLink's integer latitude and longitude
    "degE5": ("deg", 1e-5),
}
# input-name suffix -> the unit it is in
_SUFFIX = (
    ("_radps", "rad/s"),
    ("_mps2", "m/s/s"),
    ("_mps", "m/s"),
    ("_rad", "rad"),
    ("_deg", "deg"),
    ("_m", "m"),
    ("_v", "V"),
    ("_a", "A"),
    ("_c", "degC"),
)


def input_unit(name: str) -> str:
    """The unit an agpipe input is in, from its name (``voltage_v`` -> ``V``); ``""`` for
    unitless inputs (``fix_type``, ``soc``, ``landed``)."""
    return next((unit for suffix, unit in _SUFFIX if name.endswith(suffix)), "")


def parse_unit(text: str) -> tuple[str, float] | None:
    """A logged unit string (``cV``, ``deg``, ``mAh``, ``0.001 V``) as (agpipe unit, factor to
    it), or ``None`` when it is not a unit agpipe knows."""
    text = text.strip()
    if text in _BASE:
        return _BASE[text]
    number, _, rest = text.partition(" ")
    if rest in _BASE:
        try:
            unit, factor = _BASE[rest]
            return unit, float(number) * factor
        except ValueError:
            return None
    if len(text) > 1 and text[0] in _PREFIX and text[1:] in _BASE:
        unit, factor = _BASE[text[1:]]
        return unit, _PREFIX[text[0]] * factor
    return None


def legacy_unit(message: str, column: str, format_char: str) -> str:
    """The documented unit of ``message.column`` in a log without FMTU ("" when unknown)."""
    unit = LEGACY_UNITS.get(message, {}).get(column, "")
    if message == "CURR" and column in ("Volt", "Curr") and format_char in _FLOAT_FORMATS:
        return unit[1:]  # a float CURR logs volts and amps
    return unit


def convert_unit(logged: str, wanted: str) -> float | None:
    """The factor from ``logged`` (a unit string) to ``wanted`` (an :func:`input_unit`);
    ``1.0`` when nothing is wanted or nothing was logged (the input's unit is assumed),
    ``None`` when the two are different quantities."""
    if not wanted or not logged:
        return 1.0
    parsed = parse_unit(logged)
    if parsed is None or parsed[0] != wanted:
        return None
    return parsed[1]


ARDUCOPTER_EVENTS: Mapping[int, tuple[str, float, float]] = {
    # EV.Id -> (name, landed, armed); NaN: the event says nothing about it
    10: ("ARMED", math.nan, 1.0),
    11: ("DISARMED", 1.0, 0.0),
    16: ("TAKEOFF", 0.0, math.nan),
    18: ("LAND_COMPLETE", 1.0, math.nan),
    28: ("NOT_LANDED", 0.0, math.nan),
}
"""ArduCopter's ``EV`` ids (``AP_Logger`` LogEvent) that say whether it is landed or armed."""

# ArduCopter FRAME_CLASS (3.5 on) and the "Frame: X" line of older firmware -> rotors
_FRAME_CLASS_ROTORS = {1: 4, 2: 6, 3: 8, 4: 8, 5: 6, 7: 3, 10: 2, 12: 12, 13: 4, 14: 10}
_FRAME_NAME_ROTORS = {
    "QUAD": 4,
    "HEXA": 6,
    "OCTA": 8,
    "OCTA_QUAD": 8,
    "OCTAQUAD": 8,
    "Y6": 6,
    "TRI": 3,
    "BICOPTER": 2,
    "DODECAHEXA": 12,
    "DECA": 10,
}
_FULL_CELL_V = 4.2  # LiPo full charge: MOT_BAT_VOLT_MAX is set to cells x 4.2 V


def frame_rotors(frame_class: float | None, frame_line: str | None) -> int | None:
    """The rotor count of an ArduCopter frame: ``FRAME_CLASS`` (ArduCopter 3.5 on), else the
    ``Frame: QUAD`` message older firmware logs at boot (its ``FRAME`` parameter is only the
    orientation: 0 plus, 1 X, ...)."""
    if frame_class is not None and int(frame_class) in _FRAME_CLASS_ROTORS:
        return _FRAME_CLASS_ROTORS[int(frame_class)]
    if frame_line:
        name = frame_line.split(":", 1)[-1].strip().split(" ")[0].upper()
        return _FRAME_NAME_ROTORS.get(name)
    return None


def vehicle_facts(
    params: Mapping[str, float], messages: list[str], mav_type_kind: tuple[str, int] | None
) -> dict[str, Any]:
    """What an ArduPilot log says about the vehicle, with the keys ULog's facts use (``kind``,
    ``rotors``, ``cells``, ``hover_thrust``) plus ``capacity_mah``, ``frame`` and ``firmware``.

    ``messages``: the log's text lines (``APM:Copter V3.3``, ``Frame: QUAD``);
    ``mav_type_kind``: (kind, rotors) from a MAVLink HEARTBEAT type, when there is one.
    Cells come from the thrust-scaling full-pack voltage (``MOT_BAT_VOLT_MAX``, called
    ``MOT_THST_BAT_MAX`` before 3.5) over 4.2 V; ArduPilot has no cell-count parameter.
    """
    facts: dict[str, Any] = {}
    firmware = next((m for m in messages if "Copter" in m or "Rover" in m or "Plane" in m), "")
    if firmware:
        facts["firmware"] = firmware
    frame_line = next((m for m in messages if m.startswith("Frame:")), None)
    if mav_type_kind is not None and mav_type_kind[0]:
        facts["kind"] = mav_type_kind[0]
        if mav_type_kind[1]:
            facts["rotors"] = mav_type_kind[1]
    rover = "Rover" in firmware or facts.get("kind") == "rover"
    if rover:
        facts["kind"] = "rover"  # Rover has a FRAME_CLASS too (rover, boat, balance bot)
    elif "Copter" in firmware or frame_line is not None or "FRAME_CLASS" in params:
        facts["kind"] = "multirotor"
    rotors = None if rover else frame_rotors(params.get("FRAME_CLASS"), frame_line)
    if rotors:
        facts["rotors"] = rotors
    frame = [frame_line.split(":", 1)[1].strip()] if frame_line else []
    if "FRAME" in params:
        frame.append(f"FRAME={int(params['FRAME'])}")
    if "FRAME_CLASS" in params:
        frame.append(f"FRAME_CLASS={int(params['FRAME_CLASS'])}")
    if "FRAME_TYPE" in params:
        frame.append(f"FRAME_TYPE={int(params['FRAME_TYPE'])}")
    if frame:
        facts["frame"] = " ".join(frame)
    for key in ("MOT_BAT_VOLT_MAX", "MOT_THST_BAT_MAX"):
        full = params.get(key, 0.0)
        if full and full > 0:
            facts["cells"] = round(full / _FULL_CELL_V)
            break
    capacity = params.get("BATT_CAPACITY", 0.0)
    if capacity and capacity > 0:
        facts["capacity_mah"] = float(capacity)
    hover = params.get("MOT_THST_HOVER", 0.0)
    if hover and 0 < hover < 1:
        facts["hover_thrust"] = float(hover)
    return facts
