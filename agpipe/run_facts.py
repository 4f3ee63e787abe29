"""Per-run facts tables: one row per run with its id and some of its mass, payload and start time.

Public data sets publish these in their own layout (the CMU M100 fleet's ``parameters.csv`` has
``flight``, ``payload`` in grams, ``date`` and ``local_time`` in America/New_York). A
:class:`RunsMap` says which column holds what, and in which unit, so such a table is used as it
is: by ``agpipe calibrate --runs FILE --runs-map run_id=flight,payload_kg=payload:g`` (masses)
and by a table profile's ``[runs]`` section (start times of runs whose rows count from the start).

The map's keys: ``run_id`` (the column of run ids, matched to a log's run id or file name),
``mass_kg`` or ``payload_kg`` (a column and a mass unit: ``payload:g``), ``start`` (a column of
ISO 8601 date-times) or ``start_date`` + ``start_time`` (two columns, ``2019-04-07`` and
``10:13``), and ``time_zone`` (an IANA name, the zone of start times without an offset; default
UTC). The table is read with the one CSV reader, :func:`agpipe.csvfile.read_csv_table`.
"""

from __future__ import annotations

import datetime as dt
import math
import re
import zoneinfo
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

from agpipe.csvfile import read_csv_table
from agpipe.errors import AgpipeError, ConfigError

__all__ = [
    "MAP_KEYS",
    "MASS_UNITS",
    "ColumnUnit",
    "RunFacts",
    "RunsMap",
    "parse_runs_map",
    "read_run_facts",
    "runs_map_from_table",
]

MASS_UNITS: Mapping[str, float] = {"kg": 1.0, "g": 1e-3, "lb": 0.45359237, "oz": 0.028349523125}
"""Mass units of a facts table's mass and payload columns, in kilograms."""

_MASS_KEYS = ("mass_kg", "payload_kg")
_START_KEYS = ("start", "start_date", "start_time")
MAP_KEYS = ("run_id", *_MASS_KEYS, *_START_KEYS, "time_zone")
"""The keys of a runs map (``--runs-map`` and a profile's ``[runs]``, which also has ``file``)."""
_CLOCK = re.compile(r"^(\d{1,2}):(\d{2})(?::(\d{2})(\.\d+)?)?$")


@dataclass(frozen=True)
class ColumnUnit:
    """A facts column and the unit its numbers are in (a key of :data:`MASS_UNITS`)."""

    column: str
    unit: str = "kg"

    @property
    def factor(self) -> float:
        """Kilograms per unit."""
        return MASS_UNITS[self.unit]


@dataclass(frozen=True)
class RunsMap:
    """Which column of a facts table holds what. The default is agpipe's own layout:
    ``run_id``, and ``mass_kg`` (take-off mass) or ``payload_kg`` (added to the prior's mass).
    ``None`` or ``""``: the table has no such column."""

    run_id: str = "run_id"
    mass_kg: ColumnUnit | None = ColumnUnit("mass_kg")
    payload_kg: ColumnUnit | None = ColumnUnit("payload_kg")
    start: str = ""
    start_date: str = ""
    start_time: str = ""
    time_zone: str = "UTC"

    @property
    def has_start(self) -> bool:
        return bool(self.start or self.start_date)

    def describe(self) -> str:
        """The map as ``--runs-map`` text."""
        parts = [f"run_id={self.run_id}"]
        for key in _MASS_KEYS:
            value = getattr(self, key)
            if value is not None:
                parts.append(f"{key}={value.column}:{value.unit}")
        for key in _START_KEYS:
            if getattr(self, key):
                parts.append(f"{key}={getattr(self, key)}")
        if self.has_start:
            parts.append(f"time_zone={self.time_zone}")
        return ",".join(parts)


@dataclass(frozen=True)
class RunFacts:
    """One run's facts: the file line they came from, the take-off mass or the payload (kg),
    and the start time (ns since the Unix epoch, UTC); ``None`` where the table has none."""

    run_id: str
    line: int
    mass_kg: float | None = None
    payload_kg: float | None = None
    start_ns: int | None = None


def _zone(where: str, name: str) -> str:
    try:
        zoneinfo.ZoneInfo(name)
    except (zoneinfo.ZoneInfoNotFoundError, ValueError) as err:
        raise ConfigError(
            f"{where}: unknown time zone {name!r} (an IANA name such as UTC or America/New_York)"
        ) from err
    return name


def _mass_column(where: str, text: str) -> ColumnUnit:
    column, _, unit = text.partition(":")
    column, unit = column.strip(), (unit.strip() or "kg")
    if not column:
        raise ConfigError(f"{where}: expected COLUMN or COLUMN:UNIT, got {text!r}")
    if unit not in MASS_UNITS:
        raise ConfigError(f"{where}: unknown mass unit {unit!r} (valid: {', '.join(MASS_UNITS)})")
    return ColumnUnit(column, unit)


def _build(where: str, items: Mapping[str, Any]) -> RunsMap:
    """A map from key -> value (text, or a ``{column, unit}`` table for the masses)."""
    for key in items:
        if key not in MAP_KEYS:
            raise ConfigError(f"{where}: unknown key {key!r} (valid keys: {', '.join(MAP_KEYS)})")
    changes: dict[str, Any] = {}
    if any(k in items for k in _MASS_KEYS):  # naming one mass column means only those named
        changes = dict.fromkeys(_MASS_KEYS)
    for key, value in items.items():
        at = f"{where} {key}"
        if key in _MASS_KEYS:
            if isinstance(value, dict):
                unknown = set(value) - {"column", "unit"}
                if unknown or not isinstance(value.get("column"), str):
                    raise ConfigError(f"{at}: expected {{column = NAME, unit = kg|g|lb|oz}}")
                text = f"{value['column']}:{value.get('unit', 'kg')}"
            elif isinstance(value, str):
                text = value
            else:
                raise ConfigError(f"{at} = {value!r}: expected COLUMN or COLUMN:UNIT")
            changes[key] = _mass_column(at, text)
            continue
        if not isinstance(value, str) or not value.strip():
            raise ConfigError(f"{at} = {value!r}: expected a column name")
        changes[key] = _zone(at, value.strip()) if key == "time_zone" else value.strip()
    runs_map = replace(RunsMap(), **changes)
    if runs_map.start and (runs_map.start_date or runs_map.start_time):
        raise ConfigError(f"{where}: give start, or start_date and start_time, not both")
    if bool(runs_map.start_date) != bool(runs_map.start_time):
        raise ConfigError(f"{where}: start_date and start_time go together")
    return runs_map


def parse_runs_map(text: str, where: str = "--runs-map") -> RunsMap:
    """A map from ``key=value`` pairs separated by commas, e.g.
    ``run_id=flight,payload_kg=payload:g,start_date=date,start_time=local_time,
    time_zone=America/New_York``. Raises :class:`ConfigError` naming the key."""
    items: dict[str, str] = {}
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        key, sep, value = part.partition("=")
        if not sep:
            raise ConfigError(f"{where}: expected KEY=VALUE, got {part!r}")
        if key.strip() in items:
            raise ConfigError(f"{where}: {key.strip()} is given twice")
        items[key.strip()] = value.strip()
    if not items:
        raise ConfigError(f"{where}: empty (expected e.g. run_id=flight,payload_kg=payload:g)")
    return _build(where, items)


def runs_map_from_table(table: Mapping[str, Any], where: str) -> RunsMap:
    """A map from a TOML table (a profile's ``[runs]`` section, without its ``file`` key)."""
    return _build(where, table)


def _number(path: Path, line: int, column: str, cell: str, error: type[AgpipeError]) -> float:
    try:
        value = float(cell)
    except ValueError:
        raise error(f"{path}: line {line}: {column} = {cell!r} is not a number") from None
    if not math.isfinite(value):
        raise error(f"{path}: line {line}: {column} = {cell!r} is not finite")
    return value


def _start_ns(
    path: Path, line: int, row: Mapping[str, str], runs_map: RunsMap, error: type[AgpipeError]
) -> int | None:
    if runs_map.start:
        text, column = row.get(runs_map.start, ""), runs_map.start
    elif runs_map.start_date:
        date, clock = row.get(runs_map.start_date, ""), row.get(runs_map.start_time, "")
        if not date and not clock:
            return None
        match = _CLOCK.match(clock)
        if match is None:
            raise error(
                f"{path}: line {line}: {runs_map.start_time} = {clock!r} is not a time of day "
                "(H:MM or H:MM:SS)"
            )
        hh, mm, ss, frac = match.groups()
        text = f"{date}T{int(hh):02d}:{mm}:{ss or '00'}{frac or ''}"
        column = f"{runs_map.start_date} + {runs_map.start_time}"
    else:
        return None
    if not text:
        return None
    try:
        when = dt.datetime.fromisoformat(text)
    except ValueError:
        raise error(
            f"{path}: line {line}: {column} = {text!r} is not an ISO 8601 date and time"
        ) from None
    if when.tzinfo is None:
        when = when.replace(tzinfo=zoneinfo.ZoneInfo(runs_map.time_zone))
    return round(when.timestamp() * 1e6) * 1000


def read_run_facts(path: Path, runs_map: RunsMap, error: type[AgpipeError]) -> dict[str, RunFacts]:
    """The facts of every run in the table at ``path``, by run id, read through ``runs_map``.

    Every problem is one ``error`` naming the file and the line: a column the map names that
    the header lacks, a record the CSV reader could not read, a run id given twice, a number
    or date that does not parse, a mass that is not positive.
    """
    table = read_csv_table(path, "runs table", error)
    named = [runs_map.run_id]
    named += [m.column for m in (runs_map.mass_kg, runs_map.payload_kg) if m is not None]
    named += [c for c in (runs_map.start, runs_map.start_date, runs_map.start_time) if c]
    default_masses = {
        f.default.column for f in fields(RunsMap) if isinstance(f.default, ColumnUnit)
    }
    absent = [c for c in named if c not in table.columns]
    # agpipe's default layout needs mass_kg or payload_kg, not both
    optional = default_masses if runs_map == RunsMap() else set()
    missing = [c for c in absent if c not in optional]
    if runs_map == RunsMap() and default_masses <= set(absent):
        missing = [*missing, "mass_kg or payload_kg"]
    if missing:
        hint = "" if runs_map != RunsMap() else " (another layout: --runs-map, see docs)"
        raise error(
            f"{path}: the runs table has no column {', '.join(missing)} (its columns: "
            f"{', '.join(table.columns)}){hint}"
        )
    problems = [r.problem for r in table.records if r.problem]
    if problems:
        raise error(f"{path}: {problems[0]}")
    out: dict[str, RunFacts] = {}
    for line, row in table.rows():
        run_id = row.get(runs_map.run_id, "")
        if not run_id:
            raise error(f"{path}: line {line}: no run id in column {runs_map.run_id}")
        if run_id in out:
            raise error(f"{path}: line {line}: run {run_id!r} is also on line {out[run_id].line}")
        masses: dict[str, float | None] = {}
        for key in _MASS_KEYS:
            spec: ColumnUnit | None = getattr(runs_map, key)
            cell = row.get(spec.column, "") if spec is not None else ""
            if spec is None or not cell:
                masses[key] = None
                continue
            value = _number(path, line, spec.column, cell, error) * spec.factor
            must = "be positive" if key == "mass_kg" else "not be negative"
            if (key == "mass_kg" and value <= 0) or value < 0:
                raise error(f"{path}: line {line}: {spec.column} = {cell!r} must {must}")
            masses[key] = value
        start = _start_ns(path, line, row, runs_map, error)
        out[run_id] = RunFacts(run_id, line, masses["mass_kg"], masses["payload_kg"], start)
    return out
