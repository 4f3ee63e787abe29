"""Tabular telemetry: one CSV or Parquet file per run, one row per sample, one column per value.

A table profile (base ``table``, see :mod:`agpipe.logs.profile_file`) says which column holds
each canonical value (its slots' inputs are column names, with a unit factor where needed), which
column holds the time and in what unit, and where the start time comes from when the times count
from the run's start: a facts table with one row per run (``[runs]``, read with
:mod:`agpipe.run_facts`). Each slot whose columns the file has becomes one "topic" of the source,
so the stream builders treat a table like any other log.

Nothing is dropped without a word: a row the CSV reader cannot read or with the wrong number of
cells, a cell that is not a number (NaN), a time that is not a number (row dropped), a column the
profile names that the file lacks, a time column whose span does not fit its unit: each is a
warning naming the file, the column and the lines. CSV files are read with the one CSV reader,
:func:`agpipe.csvfile.read_csv_table`.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from agpipe.csvfile import read_csv_table
from agpipe.errors import LogError
from agpipe.logs.formats import LogFormat, LogPath
from agpipe.logs.profiles import Profile
from agpipe.logs.table_spec import TIME_UNITS, TableSpec
from agpipe.logs.topics import FloatArray, Int64Array, RawTopic, ReadResult, TopicInfo, TopicRequest
from agpipe.run_facts import RunFacts, read_run_facts

__all__ = ["NOMINAL_START_NS", "TableSource"]

NOMINAL_START_NS = 946_684_800 * 1_000_000_000
"""2000-01-01T00:00:00Z: where a run whose rows count from an unknown start is placed (its
``time_is_utc`` is False)."""
_UTC_FLOOR_NS = NOMINAL_START_NS  # an epoch time before 2000 is not a plausible log time
_MISSING = frozenset({"", "na", "nan", "null", "none", "-"})
_LISTED = 5  # lines listed in a warning
_MAX_SPAN_NS = 7 * 86_400 * 10**9  # one run over a week long: the time unit is likely wrong
_MIN_SPAN_NS = 10**9  # hundreds of rows within a second: likewise
_INT64_NS = 9.2e18  # int64 nanoseconds end in 2262


def _lines(lines: Sequence[int]) -> str:
    shown = ", ".join(str(n) for n in lines[:_LISTED])
    return shown + (f" and {len(lines) - _LISTED} more" if len(lines) > _LISTED else "")


class _Cells:
    """The columns of a telemetry file: strings (CSV) or arrays (Parquet), with the file line
    of every row (CSV; row numbers for Parquet)."""

    def __init__(
        self,
        names: list[str],
        columns: Mapping[str, Any],
        lines: list[int],
        instants: Mapping[str, Int64Array] | None = None,
    ) -> None:
        self.names = names
        self.columns = columns
        self.lines = lines
        self.instants = instants or {}  # Parquet timestamp columns: ns since the epoch, UTC

    def __len__(self) -> int:
        return len(self.lines)

    def numbers(self, name: str) -> tuple[FloatArray, list[int], list[int]]:
        """Column ``name`` as float64: the values (NaN where not a number), the lines of cells
        that were text, and the lines of cells that were empty or NA."""
        column = self.columns[name]
        if not isinstance(column, list):
            return np.asarray(column, dtype=np.float64), [], []
        try:
            return np.asarray(column, dtype=np.float64), [], []
        except ValueError:
            pass
        out = np.full(len(column), np.nan)
        bad: list[int] = []
        empty: list[int] = []
        for i, cell in enumerate(column):
            try:
                out[i] = float(cell)
            except ValueError:
                (empty if cell.strip().lower() in _MISSING else bad).append(self.lines[i])
        return out, bad, empty

    def texts(self, name: str) -> tuple[str, ...]:
        column = self.columns[name]
        return (
            tuple(str(c) for c in column)
            if isinstance(column, list)
            else tuple("" if c is None else str(c) for c in column)
        )


def _read_csv(path: Path, warnings: list[str]) -> _Cells:
    table = read_csv_table(path, "telemetry table", LogError)
    width = len(table.columns)
    kept: list[list[str]] = []
    lines: list[int] = []
    unreadable: list[str] = []
    short: list[int] = []
    for record in table.records:
        if record.problem:
            unreadable.append(record.problem)
        elif not any(c.strip() for c in record.cells):
            continue
        elif len(record.cells) != width:
            short.append(record.line)
        else:
            kept.append(record.cells)
            lines.append(record.line)
    if unreadable:
        more = f" (and {len(unreadable) - 1} more)" if len(unreadable) > 1 else ""
        warnings.append(f"{path.name}: {unreadable[0]}{more}; those rows dropped")
    if short:
        warnings.append(
            f"{path.name}: {len(short)} rows without the header's {width} cells dropped "
            f"(line {_lines(short)})"
        )
    columns = {name: [row[i].strip() for row in kept] for i, name in enumerate(table.columns)}
    return _Cells(table.columns, columns, lines)


def _read_parquet(path: Path) -> _Cells:
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowException) as err:
        raise LogError(f"{path}: not a readable Parquet file ({err})") from err
    columns: dict[str, Any] = {}
    instants: dict[str, Int64Array] = {}
    for name in table.column_names:
        column = table.column(name)
        if pa.types.is_timestamp(column.type):
            if column.type.tz is None:  # a naive timestamp: taken as UTC
                column = column.cast(pa.timestamp(column.type.unit, tz="UTC"))
            column = column.cast(pa.timestamp("ns", tz="UTC")).cast(pa.int64())
            instants[name] = column.fill_null(0).to_numpy(zero_copy_only=False)
        if pa.types.is_integer(column.type) or pa.types.is_floating(column.type):
            columns[name] = column.to_numpy(zero_copy_only=False).astype(np.float64)
        elif pa.types.is_boolean(column.type):
            columns[name] = column.cast(pa.int8()).to_numpy(zero_copy_only=False)
        else:
            columns[name] = column.to_pylist()
    rows = list(range(1, table.num_rows + 1))
    return _Cells(list(table.column_names), columns, rows, instants)


class TableSource:
    """A CSV or Parquet telemetry file read whole, through a table profile."""

    def __init__(self, log: LogPath, profile: Profile) -> None:
        if profile.table is None:
            raise LogError(f"{log.path}: profile {profile.name} does not read tables")
        self._log = log
        self._profile = profile
        self._spec: TableSpec = profile.table
        self._warnings: list[str] = []
        self._notes: list[str] = []
        if log.format is LogFormat.PARQUET:
            self._cells = _read_parquet(log.path)
        else:
            self._cells = _read_csv(log.path, self._warnings)
        time = self._spec.time.column
        if time not in self._cells.columns:
            raise LogError(
                f"{log.path}: no time column {time!r} (the profile's [time] column); the file "
                f"has {', '.join(self._cells.names) or 'no columns'}"
            )
        self._log_ns, self._utc, self._clock = self._times()
        self._found = self._slot_columns()

    @property
    def log(self) -> LogPath:
        return self._log

    def _facts(self) -> tuple[RunFacts | None, str]:
        spec = self._spec
        if spec.runs is None or not spec.runs_file:
            return None, "the profile names no facts table ([runs] file)"
        file = Path(spec.runs_file)
        path = file if file.is_absolute() else self._log.path.parent / file
        facts = read_run_facts(path, spec.runs, LogError)
        run = self._log.path.stem
        fact = facts.get(run) or facts.get(self._log.path.name)
        if fact is None:
            return None, f"run {run!r} is not in {path} (column {spec.runs.run_id})"
        if fact.start_ns is None:
            return None, f"{path} line {fact.line} gives no start time"
        return fact, str(path)

    def _times(self) -> tuple[Int64Array, bool, str]:
        spec = self._spec.time
        name = self._log.path.name
        if spec.column in self._cells.instants:
            t = self._cells.instants[spec.column].astype(np.int64)
            if spec.origin != "epoch" or spec.unit != "s":
                self._notes.append(
                    f"{spec.column} is a Parquet timestamp: read as UTC instants, whatever "
                    "[time] unit and origin say"
                )
            if (t <= 0).any():
                self._warnings.append(f"{name}: {int((t <= 0).sum())} rows without a time dropped")
            return t, True, f"time column {spec.column} (Parquet timestamps, UTC)"
        values, bad, empty = self._cells.numbers(spec.column)
        missing = sorted(bad + empty)
        if missing:
            self._warnings.append(
                f"{name}: {len(missing)} rows whose {spec.column} is not a number dropped "
                f"(line {_lines(missing)})"
            )
        per_unit = TIME_UNITS[spec.unit]
        finite = np.isfinite(values) & (np.abs(values) * per_unit < _INT64_NS)
        beyond = np.isfinite(values) & ~finite
        if beyond.any():
            lines = [self._cells.lines[i] for i in np.flatnonzero(beyond)]
            self._warnings.append(
                f"{name}: {len(lines)} rows whose {spec.column} is beyond the year 2262 in ns "
                f"dropped (line {_lines(lines)})"
            )
        offsets = np.zeros(values.shape, dtype=np.int64)
        offsets[finite] = np.round(values[finite] * per_unit).astype(np.int64)
        if finite.any():
            self._check_span(offsets[finite], spec.column, spec.unit)
        if spec.origin == "epoch":
            t = offsets
            utc = bool(finite.any()) and int(offsets[finite].min()) >= _UTC_FLOOR_NS
            clock = f"time column {spec.column} ({spec.unit} since the Unix epoch, UTC)"
            if finite.any() and not utc:
                first = dt.datetime.fromtimestamp(offsets[finite].min() / 1e9, dt.UTC)
                self._warnings.append(
                    f"{name}: {spec.column} is said to count from the Unix epoch but starts at "
                    f'{first:%Y-%m-%d %H:%M:%S} UTC: times are not UTC (origin = "start"?)'
                )
        else:
            fact, where = self._facts()
            if fact is not None and fact.start_ns is not None:
                start, utc = fact.start_ns, True
                when = dt.datetime.fromtimestamp(start / 1e9, dt.UTC)
                assert self._spec.runs is not None
                self._notes.append(
                    f"start time {when:%Y-%m-%dT%H:%M:%SZ} from {Path(where).name} line "
                    f"{fact.line} ({self._spec.runs.describe()})"
                )
                clock = f"time column {spec.column} ({spec.unit} from the start) + start time"
            else:
                start, utc = NOMINAL_START_NS, False
                self._warnings.append(
                    f"{name}: times count from the run's start and no start time is known "
                    f"({where}): placed at 2000-01-01T00:00:00 (nominal, not UTC)"
                )
                clock = f"time column {spec.column} ({spec.unit} from the start), nominal start"
            t = offsets + start
        t[~finite] = 0  # no time: dropped (and counted) by the stream builders
        return t, utc, clock

    def _check_span(self, offsets: Int64Array, column: str, unit: str) -> None:
        span = int(offsets.max() - offsets.min())
        hint = f"is [time] unit = {unit!r} right?"
        if span > _MAX_SPAN_NS:
            self._warnings.append(
                f"{self._log.path.name}: {column} spans {span / 86_400e9:.1f} days over "
                f"{offsets.size} rows: {hint}"
            )
        elif offsets.size >= 100 and span < _MIN_SPAN_NS:
            self._warnings.append(
                f"{self._log.path.name}: {column} spans {span / 1e9:.3g} s over "
                f"{offsets.size} rows: {hint}"
            )

    def _slot_columns(self) -> dict[str, dict[str, str]]:
        """Per slot, input -> the column it is read from (only the inputs the file has)."""
        have = set(self._cells.columns)
        found: dict[str, dict[str, str]] = {}
        absent: list[str] = []
        for slot in self._profile.slots:
            columns: dict[str, str] = {}
            for key, sources in (*slot.values.items(), *slot.texts.items()):
                column = next((s.path for s in sources if s.path in have), None)
                if column is not None:
                    columns[key] = column
                elif (slot.name, key) in self._spec.declared:
                    absent.append(f"{sources[0].path} ([{slot.name}] {key})")
            if columns:
                found[slot.name] = columns
        if absent:
            self._warnings.append(
                f"{self._log.path.name}: columns named by profile {self._profile.name} are "
                f"not in the file, their values are NaN: {', '.join(absent)}"
            )
        used = {c for cols in found.values() for c in cols.values()} | {self._spec.time.column}
        unused = [n for n in self._cells.names if n not in used]
        if unused:
            self._notes.append(
                f"columns not used by profile {self._profile.name}: {', '.join(unused)}"
            )
        return found

    def topics(self) -> list[TopicInfo]:
        """One topic per slot whose columns the file has, named by the file and its columns."""
        return [
            TopicInfo(self._topic(slot), f"table/{slot}", len(self._cells)) for slot in self._found
        ]

    def _topic(self, slot: str) -> str:
        return f"{self._log.path.name}: {', '.join(dict.fromkeys(self._found[slot].values()))}"

    def simulated(self) -> bool:
        return False

    def read(self, requests: Sequence[TopicRequest]) -> ReadResult:
        name = self._log.path.name
        warnings = list(self._warnings)
        topics: dict[str, RawTopic] = {}
        bad_cells: dict[str, list[int]] = {}
        for request in requests:
            columns = self._found.get(request.slot, {})
            values: dict[str, FloatArray] = {}
            resolved: dict[str, str] = {}
            for key, sources in request.values.items():
                column = columns.get(key)
                values[key] = np.full(len(self._cells), np.nan)
                resolved[key] = ""
                if column is None:
                    continue
                scale = next(s.scale for s in sources if s.path == column)
                numbers, bad, _ = self._cells.numbers(column)
                if bad:
                    bad_cells[column] = bad
                values[key] = numbers * scale
                resolved[key] = column
            texts: dict[str, tuple[str, ...]] = {}
            for key in request.texts:
                column = columns.get(key)
                if column is not None:
                    texts[key] = self._cells.texts(column)
                    resolved[key] = column
            topics[request.slot] = RawTopic(
                request.slot,
                request.topic,
                request.msgtype,
                self._log_ns.copy(),
                None,
                values,
                texts,
                resolved,
                self._clock,
            )
        for column, lines in bad_cells.items():
            warnings.append(
                f"{name}: {len(lines)} cells of {column} are not numbers: NaN (line "
                f"{_lines(lines)})"
            )
        return ReadResult(topics, tuple(warnings), tuple(self._notes), self._utc)

    def close(self) -> None:
        self._cells = _Cells([], {}, [])
