"""The plan output layout (shared by ``agpipe plan`` and ``agpipe plan-batch``).

* ``DIR/summary.parquet``: one row per scenario (schema ``summary``).
* ``DIR/waypoints/scenario_id=ID/part-0.parquet``: the waypoints (schema ``waypoints``), a hive
  partitioned dataset, so ``pyarrow.dataset.dataset(DIR/"waypoints", partitioning="hive")``
  reads all scenarios with a ``scenario_id`` column.
* ``DIR/switch_points.parquet``: take-off and landing points (schema ``switch_points``).
* ``DIR/timings.parquet``: each scenario's wall-clock planning time (schema ``timings``).

The tables are sorted by scenario id (a scenario's switch points by ``seq``), and the one
column that differs between two runs of the same inputs, the planning time, lives in
``timings.parquet``. So ``summary.parquet``, ``switch_points.parquet`` and the waypoints are
byte-identical whatever the worker count, the order in which scenarios finished, or a resume.

Every file is written to a temporary file in the same folder and renamed into place, so a crash
never leaves a half-written file and never damages the previous one. :func:`read_plan` reads one
scenario back as a :class:`~agpipe.types.Plan`: the one reader of a plan folder (compare,
simulate, export-rerun and the pipelines' export step use it).
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from agpipe import __version__
from agpipe.errors import ScenarioError
from agpipe.files import atomic_path
from agpipe.outputs.columns import arrow_table
from agpipe.outputs.schema import arrow_schema
from agpipe.planning.names import PlannerName
from agpipe.scenario import ScenarioResult
from agpipe.types import (
    FloatArray,
    GridSpec,
    Plan,
    PlanStats,
    PlanStatus,
    SwitchKind,
    SwitchPoint,
    Waypoints,
)

__all__ = [
    "PLAN_FOLDER_FACTS",
    "PLAN_NUMBERS",
    "atomic_write_bytes",
    "atomic_write_table",
    "read_ok_plan",
    "read_plan",
    "safe_scenario_dir",
    "summary_row",
    "switch_point_rows",
    "timing_row",
    "waypoints_path",
    "waypoints_table",
    "write_results",
    "write_summary",
    "write_switch_points",
    "write_tables",
    "write_timings",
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


PLAN_NUMBERS = (
    "energy_j",
    "duration_s",
    "drive_distance_m",
    "fly_distance_m",
    "soc_final",
    "soc_min",
    "energy_j_p95",
    "reserve_breach_probability",
)
"""The float fields of a :class:`~agpipe.types.Plan` that are summary columns of the same name
(written by :func:`summary_row`, read back by :func:`read_plan`; NaN stays NaN). The planning
time, ``plan_time_s``, is in ``timings.parquet`` instead (:func:`write_timings`)."""


def _finite(v: float | None) -> float:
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
        **{key: _finite(getattr(plan, key)) for key in PLAN_NUMBERS},
        "risk": _finite(sc.risk),
        "uncertainty": str(plan.metadata.get("uncertainty", "")),
        "n_switches": int(plan.n_switches),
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
        "input_hash": result.input_hash,
        "agpipe_version": __version__,
    }


def _table(rows: Sequence[dict[str, Any]], schema_name: str) -> pa.Table:
    schema = arrow_schema(schema_name)
    columns = {f.name: [row[f.name] for row in rows] for f in schema}
    return arrow_table(columns, schema)


def waypoints_table(result: ScenarioResult) -> pa.Table:
    wp = result.plan.waypoints
    if wp is None:
        raise ValueError(f"scenario {result.scenario.scenario_id} has no waypoints")
    schema = arrow_schema("waypoints")
    return arrow_table(
        {
            "seq": np.arange(len(wp), dtype=np.int64),
            "t_s": wp.t_s,
            "x": wp.x,
            "y": wp.y,
            "z": wp.z,
            "mode": wp.modes,
            "energy_j": wp.energy_j,
            "soc": wp.soc,
            # Null without a band (a robot without [uncertainty]).
            "soc_p05": [None] * len(wp) if wp.soc_p05 is None else wp.soc_p05,
            "soc_p95": [None] * len(wp) if wp.soc_p95 is None else wp.soc_p95,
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


def _by_scenario(rows: Sequence[dict[str, Any]], *keys: str) -> list[dict[str, Any]]:
    # A stable sort: rows of one id (a duplicated id in a CSV) keep their given order.
    return sorted(rows, key=lambda r: tuple(r[k] for k in ("scenario_id", *keys)))


def write_summary(out_dir: Path, rows: Sequence[dict[str, Any]]) -> Path:
    """``DIR/summary.parquet``, its rows sorted by scenario id."""
    table = _table(_by_scenario(rows), "summary")
    return atomic_write_table(table, out_dir / "summary.parquet")


def write_switch_points(out_dir: Path, rows: Sequence[dict[str, Any]]) -> Path:
    """``DIR/switch_points.parquet``, sorted by scenario id, then ``seq``."""
    table = _table(_by_scenario(rows, "seq"), "switch_points")
    return atomic_write_table(table, out_dir / "switch_points.parquet")


def timing_row(result: ScenarioResult) -> dict[str, Any]:
    """The scenario's ``timings.parquet`` row."""
    sid = result.scenario.scenario_id
    return {"scenario_id": sid, "plan_time_s": _finite(result.plan.plan_time_s)}


def write_timings(out_dir: Path, rows: Sequence[dict[str, Any]]) -> Path:
    """``DIR/timings.parquet`` (schema ``timings``), sorted by scenario id."""
    table = _table(_by_scenario(rows), "timings")
    return atomic_write_table(table, out_dir / "timings.parquet")


def write_tables(
    out_dir: Path,
    summary_rows: Sequence[dict[str, Any]],
    switch_rows: Sequence[dict[str, Any]],
    timing_rows: Sequence[dict[str, Any]],
) -> None:
    """The three tables of a plan folder (the waypoints are written per scenario)."""
    write_summary(out_dir, summary_rows)
    write_switch_points(out_dir, switch_rows)
    write_timings(out_dir, timing_rows)


def write_results(out_dir: Path, results: Iterable[ScenarioResult]) -> None:
    """Write the whole layout for a set of results (waypoints, then the tables)."""
    results = list(results)
    for r in results:
        write_waypoints(out_dir, r)
    write_tables(
        out_dir,
        [summary_row(r) for r in results],
        [row for r in results for row in switch_point_rows(r)],
        [timing_row(r) for r in results],
    )


# --- reading a plan folder back (the one reader: compare, simulate, export-rerun, pipelines) ---

PLAN_FOLDER_FACTS = ("dem", "crs_wkt", "cell_size_m", "start_x", "start_y", "goal_x", "goal_y")
"""Summary columns :func:`read_plan` puts into ``Plan.metadata`` beside the run metadata
(``robot``, ``param_hash``, ``seed``, ``optimizer``, ``input_hash``)."""

_RUN_KEYS = ("robot", "param_hash", "seed", "optimizer", "input_hash", "risk", "uncertainty")
_WAYPOINT_COLUMNS = ("seq", "t_s", "x", "y", "z", "mode", "energy_j", "soc")
_SWITCH_NUMBERS: tuple[str, ...] = ("x", "y", "z", "initial_x", "initial_y", "initial_z")
_SWITCH_NUMBERS += ("r_value", "fitness", "initial_fitness")


def _read_parquet(path: Path) -> pa.Table:
    try:
        return pq.read_table(path)
    except (OSError, pa.ArrowException) as err:
        raise ScenarioError(f"could not read {path}: {err}") from err


def read_summary(plan_dir: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The rows of ``plan_dir/summary.parquet`` (every column; at least ``scenario_id`` and
    ``status``), in file order. Every problem (no folder, no file, unreadable, a column missing)
    is one ScenarioError naming the path. The one reader of a plan folder's summary."""
    plan_dir = Path(plan_dir)
    if not plan_dir.is_dir():
        raise ScenarioError(f"plan folder {plan_dir} does not exist")
    path = plan_dir / "summary.parquet"
    if not path.is_file():
        raise ScenarioError(f"plan folder {plan_dir} has no summary.parquet")
    table = _read_parquet(path)
    missing = [c for c in ("scenario_id", "status") if c not in table.column_names]
    if missing:
        raise ScenarioError(f"{path} lacks the column(s) {', '.join(missing)}")
    rows: list[dict[str, Any]] = table.to_pylist()
    return rows


def _summary_row(plan_dir: Path, scenario_id: str) -> dict[str, Any]:
    rows = read_summary(plan_dir)
    found = [r for r in rows if str(r.get("scenario_id")) == scenario_id]
    if not found:
        path = plan_dir / "summary.parquet"
        known = ", ".join(str(r.get("scenario_id")) for r in rows[:10]) or "none"
        raise ScenarioError(f"scenario {scenario_id!r} is not in {path} (has: {known})")
    return found[0]


def _read_waypoints(path: Path, grid: GridSpec | None) -> Waypoints:
    table = _read_parquet(path)
    missing = [c for c in _WAYPOINT_COLUMNS if c not in table.column_names]
    if missing:
        raise ScenarioError(f"{path} lacks the column(s) {', '.join(missing)}")
    cols = table.to_pydict()
    order = np.argsort(np.asarray(cols["seq"], dtype=np.int64), kind="stable")

    def num(name: str) -> FloatArray:
        values = np.asarray(cols[name], dtype=np.float64)[order]
        if name in ("t_s", "x", "y", "z") and not np.all(np.isfinite(values)):
            bad = int(np.flatnonzero(~np.isfinite(values))[0])
            raise ScenarioError(f"{path}: column {name} is not finite at waypoint {bad}")
        return values

    def band(name: str) -> FloatArray | None:
        # Absent (a folder written before the band) or all null (no [uncertainty]): no band.
        values = cols.get(name)
        if values is None or all(v is None for v in values):
            return None
        return np.asarray([math.nan if v is None else v for v in values], np.float64)[order]

    modes = [str(m) for m in np.asarray(cols["mode"], dtype=object)[order]]
    bad_modes = [i for i, m in enumerate(modes) if m not in ("drive", "fly")]
    if bad_modes:
        i = bad_modes[0]
        raise ScenarioError(f"{path}: waypoint {i} has mode {modes[i]!r} (expected drive or fly)")
    t_s = num("t_s")
    if np.any(np.diff(t_s) < 0.0):
        raise ScenarioError(f"{path}: t_s decreases along seq")
    x, y = num("x"), num("y")
    rows = np.full(x.shape, -1, dtype=np.int64)
    cells = np.full(x.shape, -1, dtype=np.int64)
    if grid is not None:
        from agpipe.terrain.grid import contains, rowcol

        inside = contains(grid, x, y)
        rows[inside], cells[inside] = rowcol(grid, x[inside], y[inside])
    return Waypoints(
        x=x,
        y=y,
        z=num("z"),
        fly=np.asarray([m == "fly" for m in modes], dtype=np.bool_),
        t_s=t_s,
        energy_j=num("energy_j"),
        soc=num("soc"),
        row=rows,
        col=cells,
        level=np.full(x.shape, -1, dtype=np.int64),
        soc_p05=band("soc_p05"),
        soc_p95=band("soc_p95"),
    )


def _float(row: Mapping[str, Any], key: str) -> float:
    value = row.get(key)
    return float(value) if value is not None else math.nan


def read_plan(
    plan_dir: str | os.PathLike[str], scenario_id: str, *, grid: GridSpec | None = None
) -> Plan:
    """Scenario ``scenario_id`` of the plan folder ``plan_dir`` (the layout this module writes)
    as the :class:`~agpipe.types.Plan` it was written from.

    The tables do not hold a waypoint's flight level, so ``level`` is -1 throughout, and
    ``row``/``col`` are -1 unless ``grid`` is given (then recomputed, -1 outside it). A plan
    without waypoints (infeasible, error) has ``waypoints`` None; an ``ok`` plan must have
    them. ``Plan.metadata`` holds the run metadata and the folder facts
    :data:`PLAN_FOLDER_FACTS` (``crs_wkt`` ``None`` when empty). Every problem (missing folder,
    file, scenario or column, unsafe id, non-finite or unordered waypoints) is one
    :class:`~agpipe.errors.ScenarioError` naming the file.
    """
    plan_dir = Path(plan_dir)
    row = _summary_row(plan_dir, scenario_id)
    status = str(row["status"])
    try:
        plan_status = PlanStatus(status)
    except ValueError:
        raise ScenarioError(
            f"{plan_dir / 'summary.parquet'}: scenario {scenario_id!r} has an unknown status "
            f"{status!r}"
        ) from None
    part = waypoints_path(plan_dir, scenario_id)
    wp = _read_waypoints(part, grid) if part.is_file() else None
    if plan_status is PlanStatus.OK and wp is None:
        raise ScenarioError(f"{part} is missing for the ok scenario {scenario_id!r}")
    if plan_status is PlanStatus.OK and wp is not None and len(wp) < 2:
        raise ScenarioError(f"{part}: an ok plan needs at least 2 waypoints, has {len(wp)}")
    switch_file = plan_dir / "switch_points.parquet"
    points: list[SwitchPoint] = []
    if switch_file.is_file():
        mine = [
            r for r in _read_parquet(switch_file).to_pylist() if r["scenario_id"] == scenario_id
        ]
        for r in sorted(mine, key=lambda r: int(r["seq"])):
            values = {k: float(r[k]) for k in _SWITCH_NUMBERS}
            try:
                kind = SwitchKind(str(r["kind"]))
            except ValueError:
                raise ScenarioError(
                    f"{switch_file}: scenario {scenario_id!r} has a switch point of unknown kind "
                    f"{r['kind']!r} (expected takeoff or landing)"
                ) from None
            points.append(SwitchPoint(kind=kind, **values))
    metadata: dict[str, Any] = {k: row.get(k) for k in _RUN_KEYS}
    metadata |= {k: row.get(k) for k in PLAN_FOLDER_FACTS}
    metadata["crs_wkt"] = str(row.get("crs_wkt") or "") or None
    metadata["dem"] = str(row.get("dem") or "")
    metadata["cell_size_m"] = _float(row, "cell_size_m")
    return Plan(
        plan_time_s=_plan_time(plan_dir, scenario_id),
        status=plan_status,
        planner=str(row.get("planner") or ""),
        reason=str(row.get("reason") or ""),
        waypoints=wp,
        switch_points=tuple(points),
        stats=PlanStats(expansions=int(row.get("expansions") or 0)),
        metadata=metadata,
        **{key: _float(row, key) for key in PLAN_NUMBERS},
    )


def _plan_time(plan_dir: Path, scenario_id: str) -> float:
    """The scenario's planning time from ``timings.parquet``; NaN when the folder has none."""
    path = plan_dir / "timings.parquet"
    if not path.is_file():
        return math.nan
    for r in _read_parquet(path).to_pylist():
        if r.get("scenario_id") == scenario_id:
            return _float(r, "plan_time_s")
    return math.nan


def read_ok_plan(
    plan_dir: str | os.PathLike[str], scenario_id: str, use: str
) -> tuple[Plan, Waypoints]:
    """:func:`read_plan` of a scenario that must have status ok, and its waypoints. ``use``
    says what the plan is for (``"compared"``, ``"simulated"``): another status is a
    ScenarioError naming the summary file, the status, the plan's reason and ``use``."""
    plan = read_plan(plan_dir, scenario_id)
    wp = plan.waypoints
    if plan.status is not PlanStatus.OK or wp is None:
        raise ScenarioError(
            f"scenario {scenario_id!r} in {Path(plan_dir) / 'summary.parquet'} has status "
            f"{plan.status.value} ({plan.reason or 'no reason given'}); only ok plans can be "
            f"{use}"
        )
    return plan, wp
