"""Viewer files for a finished batch, from its tables: ``agpipe export-rerun DIR``.

A plan is rebuilt from ``summary.parquet`` (status, totals), the scenario's waypoints partition
and ``switch_points.parquet``; its terrain is loaded again from the summary's ``dem`` column
through one :class:`~agpipe.scenario.TerrainCache` (each DEM read once for the whole export).
The load arguments are recovered from the summary: a DEM without a usable CRS is loaded with the
summary's ``cell_size_m``, and a DEM whose native cell size differs from it is resampled to it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq

from agpipe.batch.store import rrd_path
from agpipe.errors import AgpipeError, ScenarioError
from agpipe.outputs.parquet import waypoints_path
from agpipe.outputs.rerun import write_plan_rrd
from agpipe.planning.graph import PlanningGrid
from agpipe.scenario import TerrainCache
from agpipe.terrain.grid import contains, rowcol
from agpipe.types import GridSpec, Plan, PlanStats, PlanStatus, SwitchPoint, Waypoints

__all__ = ["ExportOutcome", "export_rerun", "load_grid", "plan_from_tables"]


@dataclass(frozen=True)
class ExportOutcome:
    """One summary row's export: ``path`` written, or ``skipped`` with a reason (an error row
    has no terrain to show), or ``error`` with what went wrong."""

    scenario_id: str
    path: Path | None
    skipped: str = ""
    error: str = ""


def plan_from_tables(
    summary: Mapping[str, Any],
    waypoints: Mapping[str, Sequence[Any]] | None,
    switch_points: Sequence[Mapping[str, Any]],
    grid: GridSpec | None = None,
) -> Plan:
    """The :class:`Plan` a summary row, its waypoints columns and its switch point rows describe.

    The tables do not hold the flight level of a waypoint, so ``level`` is -1 throughout;
    ``row``/``col`` are recomputed from ``grid`` when given (-1 outside it or without it).
    """
    wp = None
    if waypoints is not None and len(waypoints["x"]) > 0:
        order = np.argsort(np.asarray(waypoints["seq"], dtype=np.int64), kind="stable")

        def col(name: str) -> Any:
            return np.asarray(waypoints[name], dtype=np.float64)[order]

        x, y = col("x"), col("y")
        rows = np.full(x.shape, -1, dtype=np.int64)
        cols = np.full(x.shape, -1, dtype=np.int64)
        if grid is not None:
            inside = contains(grid, x, y)
            r, c = rowcol(grid, x[inside], y[inside])
            rows[inside], cols[inside] = r, c
        modes = np.asarray(waypoints["mode"], dtype=object)[order]
        wp = Waypoints(
            x=x,
            y=y,
            z=col("z"),
            fly=np.asarray(modes == "fly", dtype=np.bool_),
            t_s=col("t_s"),
            energy_j=col("energy_j"),
            soc=col("soc"),
            row=rows,
            col=cols,
            level=np.full(x.shape, -1, dtype=np.int64),
        )
    numbers: tuple[str, ...] = ("x", "y", "z", "initial_x", "initial_y", "initial_z")
    numbers += ("r_value", "fitness", "initial_fitness")
    points = tuple(
        SwitchPoint(kind=str(sp["kind"]), **{k: float(sp[k]) for k in numbers})
        for sp in sorted(switch_points, key=lambda sp: int(sp["seq"]))
    )
    return Plan(
        status=PlanStatus(str(summary["status"])),
        planner=str(summary["planner"]),
        reason=str(summary["reason"]),
        waypoints=wp,
        switch_points=points,
        stats=PlanStats(expansions=int(summary["expansions"])),
        energy_j=float(summary["energy_j"]),
        duration_s=float(summary["duration_s"]),
        drive_distance_m=float(summary["drive_distance_m"]),
        fly_distance_m=float(summary["fly_distance_m"]),
        soc_final=float(summary["soc_final"]),
        soc_min=float(summary["soc_min"]),
        plan_time_s=float(summary["plan_time_s"]),
        metadata={
            k: summary[k] for k in ("robot", "param_hash", "seed", "optimizer", "input_hash")
        },
    )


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
    out_dir: Path, on_row: Callable[[ExportOutcome], None] | None = None
) -> list[ExportOutcome]:
    """Write ``DIR/rerun/<id>.rrd`` for every summary row of ``out_dir`` that has a terrain
    (status ok or infeasible). Raises ScenarioError when ``DIR/summary.parquet`` is missing."""
    try:
        summary = pq.read_table(out_dir / "summary.parquet").to_pylist()
    except (OSError, ValueError) as err:
        raise ScenarioError(f"{out_dir} holds no readable summary.parquet: {err}") from err
    switch_file = out_dir / "switch_points.parquet"
    switch_rows = pq.read_table(switch_file).to_pylist() if switch_file.is_file() else []
    by_id: dict[str, list[dict[str, Any]]] = {}
    for sp in switch_rows:
        by_id.setdefault(str(sp["scenario_id"]), []).append(sp)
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
            outcome = _export_one(out_dir, row, by_id.get(sid, []), cache)
        outcomes.append(outcome)
        if on_row is not None:
            on_row(outcome)
    return outcomes


def _export_one(
    out_dir: Path, row: Mapping[str, Any], switch_rows: list[dict[str, Any]], cache: TerrainCache
) -> ExportOutcome:
    sid = str(row["scenario_id"])
    try:
        path = rrd_path(out_dir, sid)
        grid = load_grid(cache, Path(str(row["dem"])), float(row["cell_size_m"]))
        part = waypoints_path(out_dir, sid)
        columns = pq.read_table(part).to_pydict() if part.is_file() else None
        if row["status"] == "ok" and columns is None:
            raise ScenarioError(f"{part} is missing for the ok scenario {sid!r}")
        plan = plan_from_tables(row, columns, switch_rows, grid.terrain.grid)
        write_plan_rrd(
            path,
            scenario_id=sid,
            plan=plan,
            terrain=grid.terrain,
            layers=grid.layers,
            metadata={"input_hash": str(row["input_hash"]), "dem_path": str(row["dem"])},
        )
    except (AgpipeError, OSError, ValueError) as err:
        return ExportOutcome(sid, None, error=str(err))
    return ExportOutcome(sid, path)
