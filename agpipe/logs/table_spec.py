"""What a table profile says about a telemetry table besides its columns: the time column and
its unit, and the per-run facts table that gives the start time of rows that count from it.

Part of :class:`~agpipe.logs.profiles.Profile` (``Profile.table``); read by
:mod:`agpipe.logs.tables`; written in a profile file as ``[time]`` and ``[runs]``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from agpipe.run_facts import RunsMap

__all__ = ["TIME_ORIGINS", "TIME_UNITS", "TableSpec", "TableTime"]

TIME_UNITS: Mapping[str, int] = {"s": 1_000_000_000, "ms": 1_000_000, "us": 1_000, "ns": 1}
"""Units of a time column, in nanoseconds."""

TIME_ORIGINS = ("start", "epoch")
"""``start``: the times count from the run's start; ``epoch``: from the Unix epoch (UTC)."""


@dataclass(frozen=True)
class TableTime:
    """The time column of a telemetry table (``column``), its ``unit`` (a key of
    :data:`TIME_UNITS`) and ``origin`` (``start`` or ``epoch``, see :data:`TIME_ORIGINS`)."""

    column: str = "time"
    unit: str = "s"
    origin: str = "start"


@dataclass(frozen=True)
class TableSpec:
    """A table profile's time column and facts table.

    ``runs`` maps the facts table's columns; ``runs_file`` is its path, relative to each
    telemetry file's folder when not absolute ("" : none). ``declared`` holds the
    ``(slot, input)`` pairs the profile file named, whose columns a table must have (a named
    column the table lacks is a warning; an input left at its default column is not).
    """

    time: TableTime = TableTime()
    runs: RunsMap | None = None
    runs_file: str = ""
    declared: frozenset[tuple[str, str]] = field(default_factory=frozenset)
