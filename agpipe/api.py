"""The library's face: plan a scenario from Python in one call.

Re-exported from :mod:`agpipe` (``from agpipe import plan, load_dem, read_plan``); the CLI
commands are thin wrappers around the same functions.
"""

from __future__ import annotations

import os
from pathlib import Path

from agpipe.outputs.parquet import write_results
from agpipe.planning.names import DEFAULT_PLANNER
from agpipe.scenario import Scenario, ScenarioResult, TerrainCache, plan_scenario

__all__ = ["plan", "write_plan"]


def plan(
    dem: str | os.PathLike[str],
    start: tuple[float, float],
    goal: tuple[float, float],
    *,
    robot: str | os.PathLike[str] | None = None,
    planner: str = DEFAULT_PLANNER,
    crs: str | None = None,
    scenario_id: str = "plan",
    cell_size: float | None = None,
    resolution: float | None = None,
    smooth: bool = False,
    seed: int = 0,
    cache: TerrainCache | None = None,
) -> ScenarioResult:
    """Plan from ``start`` to ``goal`` (x, y in the DEM's CRS, or in ``crs``, e.g.
    ``"EPSG:4326"`` for lon, lat) over the DEM file ``dem`` for the robot file ``robot`` (the
    paper's robot when ``None``), with the named planner (``hybrid-energy`` by default).

    The same as one row of ``agpipe plan-batch``: an impossible plan is a result whose
    ``plan.ok`` is false with ``plan.reason``; bad input raises an
    :class:`~agpipe.errors.AgpipeError` naming the file or point. Pass one ``cache`` to plan
    many scenarios over the same DEM without reading it again.
    """
    scenario = Scenario(
        scenario_id=scenario_id,
        dem=Path(dem),
        start_x=float(start[0]),
        start_y=float(start[1]),
        goal_x=float(goal[0]),
        goal_y=float(goal[1]),
        crs=crs,
        planner=planner,
        seed=seed,
        robot=Path(robot) if robot is not None else None,
        cell_size=cell_size,
        resolution=resolution,
        smooth=smooth,
    )
    return plan_scenario(scenario, cache)


def write_plan(out_dir: str | os.PathLike[str], *results: ScenarioResult) -> Path:
    """Write results as a plan folder (summary, waypoints, switch points; the layout
    ``agpipe plan`` writes and :func:`~agpipe.outputs.read_plan` reads), atomically."""
    folder = Path(out_dir)
    folder.mkdir(parents=True, exist_ok=True)
    write_results(folder, results)
    return folder
