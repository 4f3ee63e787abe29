"""User topic profiles in TOML: start from a built-in profile and change what differs.

::

    name = "field-rover"            # optional; default: the file name
    base = "ros"                    # ros | px4-ros2 | ulog | ardupilot (default ros)
    time = "auto"                   # auto | header | log
    max_stamp_skew_s = 3600.0       # auto: header stamps further from log time are ignored
    only = false                    # true: read only the slots given below

    [battery]                       # a slot of the base profile
    topic = "/bms/state"            # this topic only (ULog: the message name)
    type = "my_msgs/msg/Bms"        # accepted type (default: the base's types, or any type
                                    # when a topic is given)
    stamp = "header.stamp"          # "" for log time
    voltage_v = "pack.voltage"      # input = field path ...
    current_a = { path = "pack.current_ma", scale = 0.001 }   # ... or path and unit factor
    current_sign = "discharge_negative"
    soc_scale = "percent"

A table profile (``base = "table"``, CSV and Parquet telemetry) names columns instead of field
paths, and has two more tables::

    [time]
    column = "time"                 # the time column
    unit = "s"                      # s | ms | us | ns
    origin = "start"                # start (from the run's start) | epoch (Unix time, UTC)

    [runs]                          # per-run facts: the start time of each run (origin = start)
    file = "../parameters.csv"      # relative to each table's folder
    run_id = "flight"               # matched to the table's file name without suffix
    start_date = "date"
    start_time = "local_time"
    time_zone = "America/New_York"
    payload_kg = "payload:g"        # used by calibrate --runs with this profile

The slots and inputs of each base are listed in ``docs/ingest.md``. Every unknown table, key or
value is a :class:`~agpipe.errors.ConfigError` naming the file and the key.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import replace
from pathlib import Path
from typing import Any, TypedDict, cast

from agpipe.errors import ConfigError
from agpipe.logs.profiles import (
    MODE_LABELS,
    OPTION_CHOICES,
    Profile,
    SlotOptions,
    SlotSpec,
    builtin_profile,
    with_slots,
)
from agpipe.logs.table_spec import TIME_ORIGINS, TIME_UNITS, TableSpec, TableTime
from agpipe.logs.topics import FieldSource
from agpipe.run_facts import runs_map_from_table

__all__ = ["ProfileDocument", "SlotTable", "load_profile", "profile_from_dict"]


class SlotTable(TypedDict, total=False):
    """One slot table of a profile file. Input names of the slot (``voltage_v``, ``x_m``...)
    are further keys, each a field path or a ``{path, scale}`` table."""

    topic: str
    type: str
    stamp: str
    current_sign: str
    soc_scale: str
    unmeasured: float
    frame: str
    velocity_frame: str
    modes: dict[str, str]
    position: str
    direction: str


class ProfileDocument(TypedDict, total=False):
    """A parsed profile file, as TOML gives it (before any check)."""

    name: str
    base: str
    time: str
    max_stamp_skew_s: float
    only: bool
    battery: SlotTable
    pose: SlotTable
    attitude: SlotTable
    imu: SlotTable
    gnss: SlotTable
    mode: SlotTable
    land_detected: SlotTable
    vehicle_status: SlotTable
    wind: SlotTable
    runs: dict[str, Any]


_TOP_KEYS = ("name", "base", "time", "max_stamp_skew_s", "only")
_TABLE_TOP_KEYS = ("name", "base", "only", "time", "runs")
_TIME_KEYS = ("column", "unit", "origin")
_SLOT_KEYS = ("topic", "type", "stamp")
_TIME_POLICIES = ("auto", "header", "log")
_FRAMES = {"pose": ("enu", "ned"), "imu": ("flu", "frd")}  # world frames, body frames
_STREAM_OPTIONS = {
    "battery": ("current_sign", "soc_scale", "unmeasured"),
    "pose": ("frame", "velocity_frame", "position"),
    "imu": ("frame",),
    "gnss": (),
    "wind": ("direction",),
    "mode": ("modes",),
}


def _text(where: str, value: Any) -> str:
    if not isinstance(value, str):
        raise ConfigError(f"{where} = {value!r}: expected a string")
    return value


def _number(where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{where} = {value!r}: expected a number")
    if not math.isfinite(value):
        raise ConfigError(f"{where} = {value!r} is not finite")
    return float(value)


def _field(where: str, value: Any) -> FieldSource:
    if isinstance(value, str):
        path, scale = value, 1.0
    elif isinstance(value, dict):
        for key in value:
            if key not in ("path", "scale"):
                raise ConfigError(f"{where}: unknown key {key!r} (valid keys: path, scale)")
        if "path" not in value:
            raise ConfigError(f"{where}: a field table needs a path")
        path = _text(f"{where}.path", value["path"])
        scale = _number(f"{where}.scale", value.get("scale", 1.0))
    else:
        raise ConfigError(f"{where} = {value!r}: expected a field path or {{path, scale}}")
    parts = path.split(".")
    if not path or any(not p or p.strip() != p or " " in p for p in parts):
        raise ConfigError(f"{where} = {path!r}: not a field path such as 'pose.pose.position.x'")
    return FieldSource(path, scale)


def _options(
    where: str, stream: str, base: SlotOptions, table: dict[str, Any], allowed: tuple[str, ...]
) -> SlotOptions:
    changes: dict[str, Any] = {}
    for key in allowed:
        if key not in table:
            continue
        value = table[key]
        if key == "unmeasured":
            changes[key] = _number(f"{where} {key}", value)
        elif key == "modes":
            if not isinstance(value, dict):
                raise ConfigError(f"{where} modes: expected a table label = drive|fly|transition")
            modes: dict[str, str] = {}
            for label, mode in value.items():
                mode = _text(f"{where} modes.{label}", mode)
                if mode not in MODE_LABELS:
                    raise ConfigError(
                        f"{where} modes.{label} = {mode!r}: expected "
                        f"one of {', '.join(MODE_LABELS)}"
                    )
                modes[label.strip().lower()] = mode
            changes[key] = modes
        else:
            text = _text(f"{where} {key}", value)
            valid = _FRAMES[stream] if key == "frame" else OPTION_CHOICES[key]
            if text not in valid:
                choices = ", ".join(valid)
                raise ConfigError(f"{where} {key} = {text!r}: expected one of {choices}")
            changes[key] = text
    return replace(base, **changes)


def _slot(source: str, base: SlotSpec, table: Any, by_name: bool, tabular: bool) -> SlotSpec:
    where = f"{source}: [{base.name}]"
    if not isinstance(table, dict):
        raise ConfigError(f"{where} must be a table")
    inputs = (*base.values, *base.texts)
    options = _STREAM_OPTIONS[base.stream]
    keys: tuple[str, ...] = () if tabular else ("topic",) if by_name else _SLOT_KEYS
    valid = (*keys, *inputs, *options)
    for key in table:
        if key not in valid:
            raise ConfigError(f"{where}: unknown key {key!r} (valid keys: {', '.join(valid)})")
    slot = base
    if "topic" in table:
        topic = _text(f"{where} topic", table["topic"])
        if not topic:
            raise ConfigError(f"{where} topic: must not be empty")
        slot = replace(slot, topics=(topic,), exact=True, msgtypes=())
    if "type" in table:
        msgtype = _text(f"{where} type", table["type"])
        if msgtype.count("/") != 2 or "" in msgtype.split("/"):
            raise ConfigError(f"{where} type = {msgtype!r}: expected package/msg/Name")
        slot = replace(slot, msgtypes=(msgtype,))
    if "stamp" in table:
        stamp = _text(f"{where} stamp", table["stamp"])
        slot = replace(slot, stamp=stamp or None)
    values = dict(slot.values)
    texts = dict(slot.texts)
    for key in inputs:
        if key in table:
            target = values if key in base.values else texts
            target[key] = (_field(f"{where} {key}", table[key]),)
    slot = replace(slot, values=values, texts=texts)
    return replace(slot, options=_options(where, base.stream, slot.options, table, options))


def _table_time(source: str, value: Any) -> TableTime:
    where = f"{source}: [time]"
    if not isinstance(value, dict):
        raise ConfigError(f"{where}: a table profile's time is a table (column, unit, origin)")
    for key in value:
        if key not in _TIME_KEYS:
            raise ConfigError(f"{where}: unknown key {key!r} (valid keys: {', '.join(_TIME_KEYS)})")
    column = _text(f"{where} column", value.get("column", TableTime.column))
    unit = _text(f"{where} unit", value.get("unit", TableTime.unit))
    origin = _text(f"{where} origin", value.get("origin", TableTime.origin))
    if not column:
        raise ConfigError(f"{where} column: must not be empty")
    if unit not in TIME_UNITS:
        raise ConfigError(f"{where} unit = {unit!r}: expected one of {', '.join(TIME_UNITS)}")
    if origin not in TIME_ORIGINS:
        raise ConfigError(f"{where} origin = {origin!r}: expected one of {', '.join(TIME_ORIGINS)}")
    return TableTime(column, unit, origin)


def _table_spec(source: str, data: dict[str, Any], slots: list[SlotSpec]) -> TableSpec:
    time = _table_time(source, data.get("time", {}))
    runs, runs_file = None, ""
    if "runs" in data:
        table = data["runs"]
        if not isinstance(table, dict):
            raise ConfigError(f"{source}: [runs] must be a table")
        runs_file = _text(f"{source}: [runs] file", table.get("file", ""))
        rest = {k: v for k, v in table.items() if k != "file"}
        runs = runs_map_from_table(rest, f"{source}: [runs]")
    if time.origin == "epoch" and runs is not None and runs.has_start:
        raise ConfigError(f"{source}: [runs] gives start times but [time] origin = epoch")
    declared = frozenset(
        (slot.name, key)
        for slot in slots
        if isinstance(data.get(slot.name), dict)
        for key in data[slot.name]
        if key in slot.values or key in slot.texts
    )
    return TableSpec(time, runs, runs_file, declared)


def profile_from_dict(document: ProfileDocument, source: str = "<profile>") -> Profile:
    """A profile from a parsed TOML document (see the module docstring for the format).

    The document is checked key by key, whatever its static type says: it comes from a file.
    """
    if not isinstance(document, dict):
        raise ConfigError(f"{source}: a profile must be a TOML table")
    data = cast(dict[str, Any], document)
    base_name = _text(f"{source}: base", data.get("base", "ros"))
    try:
        base = builtin_profile(base_name)
    except ConfigError as err:
        raise ConfigError(f"{source}: base: {err}") from None
    slot_names = [s.name for s in base.slots]
    tabular = base.table is not None
    top_keys = _TABLE_TOP_KEYS if tabular else _TOP_KEYS
    for key in data:
        if key not in top_keys and key not in slot_names:
            valid = ", ".join((*top_keys, *(f"[{n}]" for n in slot_names)))
            raise ConfigError(
                f"{source}: unknown key {key!r} for base {base_name} (valid: {valid})"
            )
    name = _text(f"{source}: name", data.get("name", Path(source).stem))
    if tabular:
        return _table_profile(source, base, data, name)
    time = _text(f"{source}: time", data.get("time", base.time))
    if time not in _TIME_POLICIES:
        raise ConfigError(f"{source}: time = {time!r}: expected one of {', '.join(_TIME_POLICIES)}")
    skew = _number(
        f"{source}: max_stamp_skew_s", data.get("max_stamp_skew_s", base.max_stamp_skew_s)
    )
    if skew <= 0:
        raise ConfigError(f"{source}: max_stamp_skew_s = {skew}: must be positive")
    only = _only(source, data)
    slots = _slots(source, base, data, only)
    return with_slots(base, slots, name=name, time=time, max_stamp_skew_s=skew, source=source)


def _only(source: str, data: dict[str, Any]) -> bool:
    only = data.get("only", False)
    if not isinstance(only, bool):
        raise ConfigError(f"{source}: only = {only!r}: expected true or false")
    return only


def _slots(source: str, base: Profile, data: dict[str, Any], only: bool) -> list[SlotSpec]:
    tabular = base.table is not None
    slots = [
        _slot(source, s, data[s.name], base.by_message_name, tabular) if s.name in data else s
        for s in base.slots
        if not only or s.name in data
    ]
    if not slots:
        raise ConfigError(f"{source}: only = true but no slot table is given")
    return slots


def _table_profile(source: str, base: Profile, data: dict[str, Any], name: str) -> Profile:
    """A table profile: slots of column names, the [time] column and the [runs] facts."""
    slots = _slots(source, base, data, _only(source, data))
    spec = _table_spec(source, data, slots)
    return with_slots(base, slots, name=name, source=source, table=spec)


def load_profile(path: Path) -> Profile:
    """Read a user profile TOML file (errors name the file and the key)."""
    try:
        with path.open("rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError as err:
        raise ConfigError(f"profile file {path} does not exist") from err
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"profile file {path} is not valid TOML: {err}") from err
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"could not read profile file {path}: {err}") from err
    return profile_from_dict(cast(ProfileDocument, data), source=str(path))
