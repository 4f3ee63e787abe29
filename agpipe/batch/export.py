"""Viewer files for a finished batch, from its tables: ``agpipe export-rerun DIR``.

A plan is read back with :func:`agpipe.outputs.read_plan` (``summary.parquet``, the scenario's
waypoints partition and ``switch_points.parquet``); its terrain is loaded again from the
summary's ``dem`` column through one :class:`~agpipe.scenario.TerrainCache` (each DEM read once
for the whole export). Each plan's timeline is sampled at the playback ``rate_hz``.
The load arguments are recovered from the summary: a DEM without a usable CRS is loaded with the
summary's ``cell_size_m``, and a DEM whose native cell size differs from it is resampled to it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

from agpipe.batch.results import rrd_path
from agpipe.errors import AgpipeError, OutputError
from agpipe.outputs.parquet import read_plan, read_summary
from agpipe.outputs.timeline import DEFAULT_RATE_HZ
from agpipe.outputs.viewers import ViewerKind, write_plan_viewer
from agpipe.planning.graph import PlanningGrid
from agpipe.scenario import TerrainCache

__all__ = ["ExportOutcome", "export_rerun", "load_grid", "write_stored_viewers"]


@dataclass(frozen=True)
class ExportOutcome:
    """One summary row's export: ``path`` written, or ``skipped`` with a reason (an error row
    has no terrain to show), or ``error`` with what went wrong."""

    scenario_id: str
    path: Path | None
    skipped: str = ""
    error: str = ""


def load_grid(cache: TerrainCache, dem: Path, cell_size_m: float) -> PlanningGrid:
    """The planning grid a summary row was planned on (see the module docstring)."""
    try:
        grid = cache.grid(dem, None, None)
    except AgpipeError as err:
        if not math.isfinite(cell_size_m):
            raise
        try:
            return cache.grid(dem, cell_size_m, None)
        except AgpipeError:
            raise err from None
    if math.isfinite(cell_size_m) and not math.isclose(grid.cell_size_m, cell_size_m, rel_tol=1e-6):
        return cache.grid(dem, None, cell_size_m)
    return grid


def export_rerun(
    out_dir: Path,
    on_row: Callable[[ExportOutcome], None] | None = None,
    *,
    rate_hz: float = DEFAULT_RATE_HZ,
) -> list[ExportOutcome]:
    """Write ``DIR/rerun/<id>.rrd`` for every summary row of ``out_dir`` that has a terrain
    (status ok or infeasible), the plan's timeline at ``rate_hz``. Raises ScenarioError when
    ``DIR/summary.parquet`` is missing, and OutputError (after ``on_row`` has seen the rows
    written before it) when a file cannot be written for want of space or of a usable path."""
    summary = read_summary(out_dir)
    cache = TerrainCache()
    outcomes = []
    seen: set[str] = set()
    for row in summary:
        sid = str(row["scenario_id"])
        if row["status"] == "error" or sid in seen:
            reason = "error row" if row["status"] == "error" else "duplicate id"
            outcome = ExportOutcome(sid, None, skipped=reason)
        else:
            seen.add(sid)
            outcome = _export_one(out_dir, sid, cache, rate_hz)
        outcomes.append(outcome)
        if on_row is not None:
            on_row(outcome)
    return outcomes


def write_stored_viewers(
    plan_dir: Path,
    scenario_id: str,
    paths: Mapping[ViewerKind, Path],
    cache: TerrainCache,
    rate_hz: float = DEFAULT_RATE_HZ,
) -> None:
    """Write the viewer files ``paths`` (one per kind) of scenario ``scenario_id`` of the plan
    folder ``plan_dir``: the plan read back, its terrain loaded again through ``cache`` (see
    the module docstring). Errors of the plan folder, the DEM or the writers propagate."""
    plan = read_plan(plan_dir, scenario_id)
    dem = str(plan.metadata["dem"])
    grid = load_grid(cache, Path(dem), float(plan.metadata["cell_size_m"]))
    meta = {"input_hash": str(plan.metadata["input_hash"]), "dem_path": dem}
    for kind, path in paths.items():
        write_plan_viewer(
            kind, path, plan, grid, scenario_id=scenario_id, metadata=meta, rate_hz=rate_hz
        )


def _export_one(out_dir: Path, sid: str, cache: TerrainCache, rate_hz: float) -> ExportOutcome:
    try:
        path = rrd_path(out_dir, sid)
        write_stored_viewers(out_dir, sid, {ViewerKind.RRD: path}, cache, rate_hz)
    except OutputError:  # a full disk or an unusable folder fails every row after it: stop
        raise
    except (AgpipeError, OSError, ValueError) as err:
        return ExportOutcome(sid, None, error=str(err))
    return ExportOutcome(sid, path)
