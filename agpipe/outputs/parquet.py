"""The plan output layout (shared by ``agpipe plan`` and ``agpipe plan-batch``).

* ``DIR/summary.parquet``: one row per scenario (schema ``summary``).
* ``DIR/waypoints/scenario_id=ID/part-0.parquet``: the waypoints (schema ``waypoints``), a hive
  partitioned dataset, so ``pyarrow.dataset.dataset(DIR/"waypoints", partitioning="hive")``
  reads all scenarios with a ``scenario_id`` column.
* ``DIR/switch_points.parquet``: take-off and landing points (schema ``switch_points``).

Every file is written to a temporary file in the same folder and renamed into place, so a crash
never leaves a half-written file and never damages the previous one.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from agpipe import __version__
from agpipe.errors import ScenarioError
from agpipe.files import atomic_path
from agpipe.outputs.schema import arrow_schema
from agpipe.planning.names import PlannerName
from agpipe.scenario import ScenarioResult

__all__ = [
    "atomic_write_bytes",
    "atomic_write_table",
    "safe_scenario_dir",
    "summary_row",
    "switch_point_rows",
    "waypoints_path",
    "waypoints_table",
    "write_results",
    "write_summary",
    "write_switch_points",
    "write_waypoints",
]


def atomic_write_table(table: pa.Table, path: Path) -> Path:
    """Write a Parquet file atomically (see :func:`agpipe.files.atomic_path`)."""
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)
    return path


def atomic_write_bytes(data: bytes, path: Path) -> Path:
    """Write bytes atomically (see :func:`agpipe.files.atomic_path`)."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return path


_UNSAFE = set('/\\:*?"<>|\0')


def safe_scenario_dir(out_dir: Path, scenario_id: str) -> str:
    """Check that ``scenario_id`` is a safe file name that stays inside ``out_dir``."""
    if (
        not scenario_id
        or scenario_id in {".", ".."}
        or any(ch in _UNSAFE or ord(ch) < 32 for ch in scenario_id)
        or scenario_id.startswith(".")
        or len(scenario_id) > 200
    ):
        raise ScenarioError(
            f"scenario id {scenario_id!r} is not a safe file name "
            "(no path separators, no leading dot, no control characters, at most 200 characters)"
        )
    target = (out_dir / "waypoints" / f"scenario_id={scenario_id}").resolve()
    if out_dir.resolve() not in target.parents:
        raise ScenarioError(f"scenario id {scenario_id!r} would write outside {out_dir}")
    return scenario_id


def waypoints_path(out_dir: Path, scenario_id: str) -> Path:
    safe_scenario_dir(out_dir, scenario_id)
    return out_dir / "waypoints" / f"scenario_id={scenario_id}" / "part-0.parquet"


def _finite(v: float) -> float:
    return float(v) if v is not None else math.nan


def _optimised(planner: str) -> bool:
    return planner in (PlannerName.HYBRID, PlannerName.HYBRID_ENERGY)


def summary_row(result: ScenarioResult) -> dict[str, Any]:
    sc = result.scenario
    plan = result.plan
    grid = result.grid
    return {
        "scenario_id": sc.scenario_id,
        "status": plan.status.value,
        "reason": plan.reason,
        # The planner that made the plan: "optimal" when hybrid-energy fell back to it (the
        # fallback column says why), else the one asked for.
        "planner": str(plan.planner or sc.planner),
        "fallback": str(plan.metadata.get("fallback", "")),
        # Switching-point optimisation applies to the paper-shaped planners' plans only.
        "optimizer": sc.optimizer if _optimised(plan.planner or sc.planner) else "none",
        "energy_j": _finite(plan.energy_j),
        "duration_s": _finite(plan.duration_s),
        "drive_distance_m": _finite(plan.drive_distance_m),
        "fly_distance_m": _finite(plan.fly_distance_m),
        "n_switches": int(plan.n_switches),
        "soc_final": _finite(plan.soc_final),
        "soc_min": _finite(plan.soc_min),
        "plan_time_s": _finite(plan.plan_time_s),
        "expansions": int(plan.stats.expansions),
        "seed": int(sc.seed),
        "dem": str(sc.dem),
        "crs_wkt": (grid.terrain.grid.crs or "") if grid is not None else "",
        "cell_size_m": grid.cell_size_m if grid is not None else math.nan,
        "start_x": result.start_xy[0],
        "start_y": result.start_xy[1],
        "goal_x": result.goal_xy[0],
        "goal_y": result.goal_xy[1],
        "robot": result.robot.name if result.robot is not None else "",
        "param_hash": result.robot.param_hash() if result.robot is not None else "",
        "input_hash": str(result.metadata.get("input_hash", "")),
        "agpipe_version": __version__,
    }


def _table(rows: Sequence[dict[str, Any]], schema_name: str) -> pa.Table:
    schema = arrow_schema(schema_name)
    columns = {f.name: [row[f.name] for row in rows] for f in schema}
    return pa.Table.from_pydict(columns, schema=schema)


def waypoints_table(result: ScenarioResult) -> pa.Table:
    wp = result.plan.waypoints
    if wp is None:
        raise ValueError(f"scenario {result.scenario.scenario_id} has no waypoints")
    schema = arrow_schema("waypoints")
    return pa.Table.from_pydict(
        {
            "seq": pa.array(range(len(wp)), pa.int64()),
            "t_s": wp.t_s,
            "x": wp.x,
            "y": wp.y,
            "z": wp.z,
            "mode": wp.modes,
            "energy_j": wp.energy_j,
            "soc": wp.soc,
        },
        schema=schema,
    )


def switch_point_rows(result: ScenarioResult) -> list[dict[str, Any]]:
    return [
        {
            "scenario_id": result.scenario.scenario_id,
            "seq": i,
            "kind": sp.kind,
            "x": sp.x,
            "y": sp.y,
            "z": sp.z,
            "initial_x": sp.initial_x,
            "initial_y": sp.initial_y,
            "initial_z": sp.initial_z,
            "r_value": sp.r_value,
            "fitness": sp.fitness,
            "initial_fitness": sp.initial_fitness,
        }
        for i, sp in enumerate(result.plan.switch_points)
    ]


def write_waypoints(out_dir: Path, result: ScenarioResult) -> Path | None:
    """Write (or, for a plan without waypoints, remove) the scenario's waypoints partition."""
    path = waypoints_path(out_dir, result.scenario.scenario_id)
    if result.plan.waypoints is None:
        path.unlink(missing_ok=True)
        return None
    return atomic_write_table(waypoints_table(result), path)


def write_summary(out_dir: Path, rows: Sequence[dict[str, Any]]) -> Path:
    return atomic_write_table(_table(rows, "summary"), out_dir / "summary.parquet")


def write_switch_points(out_dir: Path, rows: Sequence[dict[str, Any]]) -> Path:
    return atomic_write_table(_table(rows, "switch_points"), out_dir / "switch_points.parquet")


def write_results(out_dir: Path, results: Iterable[ScenarioResult]) -> None:
    """Write the whole layout for a set of results (waypoints, then summary and switch points)."""
    results = list(results)
    for r in results:
        write_waypoints(out_dir, r)
    write_summary(out_dir, [summary_row(r) for r in results])
    write_switch_points(out_dir, [row for r in results for row in switch_point_rows(r)])
