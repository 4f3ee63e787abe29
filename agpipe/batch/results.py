"""Per-scenario results of a batch on disk, resume by input hash, and the summary rebuild.

Layout under the output folder ``DIR`` (the tables are those of :mod:`agpipe.outputs.parquet`):

* ``DIR/.agpipe/results/<id>.json``: one record per finished scenario (its summary row, its switch
  points, the input hash and which viewer files were written). It is written last, atomically,
  after the scenario's waypoints and MCAP/rrd files, so its presence means "finished".
* ``DIR/summary.parquet``, ``DIR/switch_points.parquet`` and ``DIR/timings.parquet``: rebuilt
  atomically from the records, sorted by scenario id (so the first two are byte-identical after
  any resume, on any number of workers).
* ``DIR/mcap/<id>.mcap`` and ``DIR/rerun/<id>.rrd``: the viewer files.
* ``DIR/.agpipe/lock``: held (``flock``, :func:`agpipe.files.folder_lock`) while a batch or a
  ``plan`` writes ``DIR``, so two writers never interleave their files; the kernel releases it
  when the process dies.

The record format is JSON as Python writes it, with ``NaN`` for missing numbers.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agpipe.errors import ScenarioError
from agpipe.files import folder_lock
from agpipe.outputs.parquet import (
    atomic_write_bytes,
    safe_scenario_dir,
    summary_row,
    switch_point_rows,
    waypoints_path,
    write_tables,
)
from agpipe.outputs.schema import arrow_schema
from agpipe.outputs.viewers import ViewerKind
from agpipe.scenario import Scenario, ScenarioResult, file_digest

__all__ = [
    "InputHasher",
    "ResultStore",
    "StoredResult",
    "mcap_path",
    "rrd_path",
    "viewer_path",
]

_RECORD_FORMAT = 1


def mcap_path(out_dir: Path, scenario_id: str) -> Path:
    """``DIR/mcap/<id>.mcap`` (the id is checked to be a safe file name)."""
    return out_dir / "mcap" / f"{safe_scenario_dir(out_dir, scenario_id)}.mcap"


def rrd_path(out_dir: Path, scenario_id: str) -> Path:
    """``DIR/rerun/<id>.rrd`` (the id is checked to be a safe file name)."""
    return out_dir / "rerun" / f"{safe_scenario_dir(out_dir, scenario_id)}.rrd"


def viewer_path(out_dir: Path, scenario_id: str, kind: ViewerKind) -> Path:
    """:func:`mcap_path` or :func:`rrd_path`, by ``kind``."""
    return (mcap_path if kind is ViewerKind.MCAP else rrd_path)(out_dir, scenario_id)


@dataclass(frozen=True)
class StoredResult:
    """What a finished scenario left in ``DIR``: its summary row (schema ``summary``), its
    switch point rows (schema ``switch_points``) and which files it wrote. ``final`` is False
    for an error that may not happen again (its worker died, or the task raised something other
    than an agpipe error), so ``--resume`` plans it again. ``plan_time_s``: the wall-clock
    planning time (its ``timings.parquet`` row; NaN when not planned)."""

    scenario_id: str
    input_hash: str
    summary: dict[str, Any]
    switch_points: tuple[dict[str, Any], ...]
    has_waypoints: bool
    has_mcap: bool
    has_rrd: bool
    final: bool = True
    plan_time_s: float = math.nan

    @property
    def status(self) -> str:
        return str(self.summary["status"])

    @classmethod
    def of(
        cls, result: ScenarioResult, *, has_waypoints: bool, has_mcap: bool, has_rrd: bool
    ) -> StoredResult:
        """The record of a planned ``result`` (its ``input_hash`` set) and the files written."""
        return cls(
            scenario_id=result.scenario.scenario_id,
            input_hash=result.input_hash,
            summary=summary_row(result),
            switch_points=tuple(switch_point_rows(result)),
            has_waypoints=has_waypoints,
            has_mcap=has_mcap,
            has_rrd=has_rrd,
            plan_time_s=float(result.plan.plan_time_s),
        )

    def timing_row(self) -> dict[str, Any]:
        return {"scenario_id": self.scenario_id, "plan_time_s": self.plan_time_s}


class InputHasher:
    """:meth:`Scenario.input_hash`, with each file's digest computed once per batch.

    A batch of hundreds of scenarios on one DEM would otherwise read the DEM once per scenario.
    The digest is remembered per (path, size, modification time), so a file changed during the
    batch is hashed again. ``tests/batch`` checks that both hashes agree.
    """

    def __init__(self) -> None:
        self._digests: dict[tuple[str, int, int], str] = {}

    def __call__(self, scenario: Scenario) -> str:
        return scenario.input_hash(self.digest)

    def digest(self, path: Path) -> str:
        """SHA-256 hex digest of the file's bytes (:func:`~agpipe.scenario.file_digest`), read
        once per (path, size, modification time)."""
        st = path.stat()
        key = (str(path.absolute()), st.st_size, st.st_mtime_ns)
        if key not in self._digests:
            self._digests[key] = file_digest(path)
        return self._digests[key]


class ResultStore:
    """The finished scenarios of the batch writing ``out_dir``."""

    def __init__(self, out_dir: Path) -> None:
        self.out_dir = out_dir
        self.results_dir = out_dir / ".agpipe" / "results"

    @contextlib.contextmanager
    def locked(self) -> Iterator[None]:
        """Hold ``DIR/.agpipe/lock`` for the body; a second writer of ``DIR`` is an OutputError."""
        with folder_lock(self.out_dir):
            yield

    def record_path(self, scenario_id: str) -> Path:
        return self.results_dir / f"{safe_scenario_dir(self.out_dir, scenario_id)}.json"

    def load(self, scenario_id: str) -> StoredResult | None:
        """The stored record of ``scenario_id``, or None when there is none, it is unreadable,
        or its rows do not have the columns of today's schemas (each only means the scenario is
        planned again)."""
        try:
            data = json.loads(self.record_path(scenario_id).read_text(encoding="utf-8"))
            if data.get("format") != _RECORD_FORMAT or data["scenario_id"] != scenario_id:
                return None
            summary_columns = set(arrow_schema("summary").names)
            switch_columns = set(arrow_schema("switch_points").names)
            if set(data["summary"]) != summary_columns or any(
                set(row) != switch_columns for row in data["switch_points"]
            ):
                return None
            return StoredResult(
                scenario_id=data["scenario_id"],
                input_hash=data["input_hash"],
                summary=dict(data["summary"]),
                switch_points=tuple(dict(r) for r in data["switch_points"]),
                has_waypoints=bool(data["has_waypoints"]),
                has_mcap=bool(data["has_mcap"]),
                has_rrd=bool(data["has_rrd"]),
                final=bool(data["final"]),
                plan_time_s=float(data.get("plan_time_s", math.nan)),
            )
        except (OSError, ValueError, KeyError, TypeError):
            return None

    def save(self, result: StoredResult) -> Path:
        """Write the record atomically (after the scenario's other files)."""
        record = {"format": _RECORD_FORMAT} | dataclasses.asdict(result)
        data = json.dumps(record, sort_keys=True).encode()
        return atomic_write_bytes(data, self.record_path(result.scenario_id))

    def is_current(
        self, stored: StoredResult | None, input_hash: str, *, mcap: bool, rrd: bool
    ) -> bool:
        """True when ``stored`` can stand for a fresh run: same inputs, a final result, and every
        file it should have is there."""
        if stored is None or stored.input_hash != input_hash or not stored.final:
            return False
        sid = stored.scenario_id
        return (
            (not stored.has_waypoints or waypoints_path(self.out_dir, sid).is_file())
            and (not mcap or (stored.has_mcap and mcap_path(self.out_dir, sid).is_file()))
            and (not rrd or (stored.has_rrd and rrd_path(self.out_dir, sid).is_file()))
        )

    def write_tables(self, results: Sequence[StoredResult]) -> None:
        """Atomically replace ``summary.parquet``, ``switch_points.parquet`` and
        ``timings.parquet`` with the rows of ``results`` (sorted by scenario id)."""
        write_tables(
            self.out_dir,
            [r.summary for r in results],
            [sp for r in results for sp in r.switch_points],
            [r.timing_row() for r in results],
        )

    def remove_outputs(self, scenario_id: str) -> None:
        """Delete every file of ``scenario_id`` (record first, so a crash midway re-plans it)."""
        self.record_path(scenario_id).unlink(missing_ok=True)
        part = waypoints_path(self.out_dir, scenario_id)
        part.unlink(missing_ok=True)
        with contextlib.suppress(OSError):
            part.parent.rmdir()
        mcap_path(self.out_dir, scenario_id).unlink(missing_ok=True)
        rrd_path(self.out_dir, scenario_id).unlink(missing_ok=True)

    def recorded(self) -> list[StoredResult]:
        """Every readable record in ``DIR``, sorted by scenario id."""
        ids = sorted(
            p.stem for p in _files(self.results_dir, "*.json") if not p.stem.startswith(".")
        )
        return [r for r in (self.load(i) for i in ids) if r is not None]

    def stored_ids(self) -> set[str]:
        """Ids with any per-scenario file in ``DIR`` (record, waypoints, MCAP or rrd)."""
        ids = {p.stem for p in _files(self.results_dir, "*.json")}
        ids |= {p.stem for p in _files(self.out_dir / "mcap", "*.mcap")}
        ids |= {p.stem for p in _files(self.out_dir / "rerun", "*.rrd")}
        ids |= {
            p.name.removeprefix("scenario_id=")
            for p in _files(self.out_dir / "waypoints", "scenario_id=*")
        }
        return {i for i in ids if not i.startswith(".")}

    def prune(self, keep: Iterable[str]) -> list[str]:
        """Remove the files of every stored scenario not in ``keep``; return their ids."""
        stale = sorted(self.stored_ids() - set(keep))
        for sid in stale:
            with contextlib.suppress(ScenarioError):
                self.remove_outputs(sid)
        return stale

    def sweep_temporaries(self) -> int:
        """Delete temporary files a killed batch left behind (``.NAME.*.tmp``); return how many."""
        folders = [self.out_dir, self.results_dir, self.out_dir / "mcap", self.out_dir / "rerun"]
        folders += list(_files(self.out_dir / "waypoints", "scenario_id=*"))
        removed = 0
        for folder in folders:
            for tmp in _files(folder, ".*.tmp"):
                tmp.unlink(missing_ok=True)
                removed += 1
        return removed


def _files(folder: Path, pattern: str) -> Iterator[Path]:
    if folder.is_dir():
        yield from folder.glob(pattern)
