"""agpipe.planning: the planners over a prepared grid (pure: arrays and typed records in,
:class:`~agpipe.types.Plan` out).

Planning from Python in three steps::

    from agpipe.planning import PlannerName, plan_path, prepare
    grid = prepare(load_dem("dem.tif"))   # or TerrainCache.grid(...) to reuse it
    plan = plan_path(grid, start_cell, goal_cell, robot, PlannerName.HYBRID_ENERGY)

Names are loaded on first use, so importing :mod:`agpipe.planning.names` does not compile the
numba kernels.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from agpipe.lazy import lazy_getattr

if TYPE_CHECKING:
    from agpipe.planning.graph import PlanningGrid, flight_levels, prepare
    from agpipe.planning.names import DEFAULT_PLANNER, OptimizerName, PlannerName
    from agpipe.planning.planners import PLANNERS, plan_path
    from agpipe.planning.smoothing import smooth_plan
    from agpipe.planning.switching import optimise_switch_points

_HOMES = {
    "DEFAULT_PLANNER": "agpipe.planning.names",
    "OptimizerName": "agpipe.planning.names",
    "PLANNERS": "agpipe.planning.planners",
    "PlannerName": "agpipe.planning.names",
    "PlanningGrid": "agpipe.planning.graph",
    "flight_levels": "agpipe.planning.graph",
    "optimise_switch_points": "agpipe.planning.switching",
    "plan_path": "agpipe.planning.planners",
    "prepare": "agpipe.planning.graph",
    "smooth_plan": "agpipe.planning.smoothing",
}

__all__ = [
    "DEFAULT_PLANNER",
    "PLANNERS",
    "OptimizerName",
    "PlannerName",
    "PlanningGrid",
    "flight_levels",
    "optimise_switch_points",
    "plan_path",
    "prepare",
    "smooth_plan",
]


__getattr__ = lazy_getattr(__name__, _HOMES)
