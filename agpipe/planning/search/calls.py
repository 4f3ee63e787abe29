"""The planners' calls of the workspace search kernels (one place for their argument order).

The ``*_ws`` kernels take the grid's flat views, the search's own arguments, then the node
budget and the workspace buffers (``g``, ``parent``, ``stamp``, ``pos``) with a fresh
generation stamp. Both searches here use the grid's one workspace sized for the full layered
graph, so ``parent`` is only valid until the next search: read the path first.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from agpipe.config import RobotParams
from agpipe.planning.graph import PlanningGrid, Workspace, flight_levels, ground_params
from agpipe.planning.search import params
from agpipe.planning.search.compiled import ground, layered

__all__ = ["ParentArray", "ground_search", "layered_search"]

ParentArray = npt.NDArray[np.signedinteger[Any]]  # a workspace's parent links (int32)
Mask = npt.NDArray[np.uint8]
Params = npt.NDArray[np.float64]
_NO_TARGETS = np.zeros(1, dtype=np.uint8)  # the planners' searches stop at their goal


def _workspace(grid: PlanningGrid, robot: RobotParams) -> Workspace:
    return grid.workspace(grid.n * (flight_levels(robot) + 1))


def _budget_and_buffers(robot: RobotParams, ws: Workspace) -> tuple[Any, ...]:
    """The kernels' trailing arguments: node budget, workspace buffers, a new generation."""
    return robot.planner.max_expansions, ws.buffers, ws.next_gen()


def layered_search(
    grid: PlanningGrid,
    robot: RobotParams,
    start: int,
    goal: int,
    fp: Params,
    takeoff: Mask,
    landing: Mask,
    levels: int | None = None,
) -> tuple[int, int, ParentArray, int]:
    """A* over the ground grid plus ``levels`` flight layers (all of the robot's when
    ``None``), taking off and landing only where the masks are 1: ``(status, end, parent,
    expansions)``."""
    ws = _workspace(grid, robot)
    status, end, exp = layered.layered_search_ws(
        grid.drive_table(robot),
        grid.elev,
        grid.base,
        takeoff,
        landing,
        np.zeros(1),
        grid.rows,
        grid.cols,
        flight_levels(robot) if levels is None else levels,
        start,
        goal,
        ground_params(robot, grid.cell_size_m, takeoff_decision=False),
        fp,
        False,  # forward
        _NO_TARGETS,
        0,
        0.0,  # the start costs nothing
        *_budget_and_buffers(robot, ws),
    )
    return status, end, ws.parent, exp


def ground_search(
    grid: PlanningGrid,
    robot: RobotParams,
    start: int,
    goal: int,
    gp: Params,
    landable: Mask,
    exclusion: int,
    exclusion_cells: float,
) -> tuple[int, int, int, ParentArray, int]:
    """Ground A* (with the take-off decision ``gp`` asks for; on the bucket queue when no edge
    is free and neither the counter nor the turn limit is armed): ``(status, end,
    best_landable, parent, expansions)``."""
    ws = _workspace(grid, robot)
    if gp[params.G_LEAST_EDGE] <= 0.0:  # the bucket queue where it is exact
        gp = gp.copy()
        gp[params.G_LEAST_EDGE] = grid.least_drive_edge(robot)
    status, end, best, exp = ground.ground_search_ws(
        grid.drive_table(robot),
        landable,
        grid.rows,
        grid.cols,
        start,
        goal,
        gp,
        exclusion,
        exclusion_cells,
        *_budget_and_buffers(robot, ws),
    )
    return status, end, best, ws.parent, exp
