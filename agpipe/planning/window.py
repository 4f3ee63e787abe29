"""Exact ``optimal`` plans on large DEMs inside a proven window of the grid.

Every edge of the layered graph costs at least ``s * L + U * rise`` (``L`` horizontal metres,
``rise`` metres climbed): ``s`` is the admissible heuristic scale of the optimal search (the
least drive or flight energy per metre) and ``U`` the least climb energy per metre of either mode
(take-off edges climb at the flight rate). So any path from start ``a`` through column ``i``
(ground cell or flight node above it, altitude ``z >= elev[i]``) to goal ``b`` costs at least

    LB(i) = s * (d(a, i) + d(i, b)) + U * (max(0, z' - z_a) + max(0, z_b - z'))
    with z' = max(elev[i], min(z_a, z_b))   (the smallest the climb term gets for z >= elev[i])

with ``d`` the octile distance in metres. Given the cost ``C`` of any feasible path, the optimal
path (cost <= C) stays in the columns with ``LB(i) <= C``; searching the bounding box of those
columns, padded by two cells, finds it: the result is the exact optimum of the whole grid.

:func:`plan_optimal_windowed` takes ``C`` from a first search in the box of ``LB <= 1.5 * LB(a)``
(any path found there is a feasible path of the whole graph: the window's graph is a subgraph
with the same edge costs); if the box of ``LB <= C`` is not inside that first window, it
searches that box. The window's layers are derived from the DEM cropped with a two-cell margin,
so they equal the whole grid's layers inside the window; when the crop holds nodata (nodata
filling and the flight base over holes look beyond any margin) it plans on the whole grid.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import NamedTuple

import numpy as np
from numba import njit

from agpipe.config import RobotParams
from agpipe.energy.model import drive_coefficients, fly_coefficients
from agpipe.planning.graph import PlanningGrid, flight_levels, flight_params, prepare
from agpipe.planning.memory import check_plan_fits
from agpipe.planning.planners import plan_path
from agpipe.planning.search import params
from agpipe.terrain.layers import TerrainLayers, derive_layers
from agpipe.types import GridSpec, Plan, Terrain

__all__ = [
    "WINDOW_MIN_CELLS",
    "WindowedPlan",
    "lower_bound_box",
    "plan_optimal_windowed",
    "window_grid",
]

WINDOW_MIN_CELLS = 2_000_000  # below this, the whole grid is prepared once and reused
_MARGIN = 2  # cells of DEM beyond the window for its layers (3x3 stencils of stencils)
_PAD = 2  # cells between the LB <= C columns and the window's edge
_FIRST_GUESS = 1.5  # first window: LB <= 1.5 x LB(start)

_LAYER_ARRAYS = ("valid", "gx", "gy", "slope_deg", "aspect_deg", "roughness_m", "flight_base_m")
Box = tuple[int, int, int, int]  # r0, r1, c0, c1 (half-open)


@njit(cache=True)
def _box(
    z: np.ndarray, a: tuple[int, int], b: tuple[int, int], cell: float, s: float, u: float,
    bound: float,
) -> tuple[int, int, int, int, int]:  # fmt: skip
    rows, cols = z.shape
    za = z[a[0], a[1]]
    zb = z[b[0], b[1]]
    zlo = min(za, zb)
    sq2 = math.sqrt(2.0)
    r0, r1, c0, c1, count = rows, -1, cols, -1, 0
    for r in range(rows):
        for c in range(cols):
            d = 0.0
            for p in (a, b):
                x = abs(r - p[0])
                y = abs(c - p[1])
                lo = min(x, y)
                d += max(x, y) - lo + sq2 * lo
            zi = z[r, c]
            climb = abs(zb - za)
            if zi == zi:  # nodata cells (flown over) keep the smallest climb term
                zz = max(zi, zlo)
                climb = max(0.0, zz - za) + max(0.0, zb - zz)
            if s * cell * d + u * climb <= bound:
                count += 1
                r0 = min(r0, r)
                r1 = max(r1, r)
                c0 = min(c0, c)
                c1 = max(c1, c)
    return r0, r1 + 1, c0, c1 + 1, count


def _scales(robot: RobotParams, cell: float) -> tuple[float, float]:
    s = float(flight_params(robot, cell, trap=False, allow_drive=True)[params.F_H_SCALE])
    u = min(drive_coefficients(robot.energy).up_per_m_j, fly_coefficients(robot.energy).up_per_m_j)
    return s, max(float(u), 0.0)


def lower_bound_box(
    terrain: Terrain, a: tuple[int, int], b: tuple[int, int], robot: RobotParams, bound_j: float
) -> tuple[Box, int]:
    """Bounding box (padded, clipped to the grid) of the columns with ``LB <= bound_j`` and how
    many columns that is."""
    s, u = _scales(robot, terrain.grid.cell_size_m)
    z = np.ascontiguousarray(terrain.elevation_m, dtype=np.float64)
    r0, r1, c0, c1, count = _box(z, a, b, terrain.grid.cell_size_m, s, u, bound_j)
    rows, cols = z.shape
    box = (max(r0 - _PAD, 0), min(r1 + _PAD, rows), max(c0 - _PAD, 0), min(c1 + _PAD, cols))
    return box, count


def _crop(terrain: Terrain, box: Box, margin: int) -> Terrain:
    r0, r1, c0, c1 = box
    rows, cols = terrain.grid.shape
    r0, r1 = max(r0 - margin, 0), min(r1 + margin, rows)
    c0, c1 = max(c0 - margin, 0), min(c1 + margin, cols)
    a, b, c, d, e, f = terrain.grid.transform
    spec = GridSpec(
        transform=(a, b, c + a * c0 + b * r0, d, e, f + d * c0 + e * r0),
        shape=(r1 - r0, c1 - c0),
        crs=terrain.grid.crs,
        cell_size_m=terrain.grid.cell_size_m,
    )
    return Terrain(terrain.elevation_m[r0:r1, c0:c1], spec, terrain.source, terrain.notes)


def window_grid(terrain: Terrain, box: Box) -> PlanningGrid | None:
    """The planning grid of ``box`` with the whole grid's layers there (None when the DEM around
    the box holds nodata, where a crop's layers could differ)."""
    outer = _crop(terrain, box, _MARGIN)
    if not np.isfinite(outer.elevation_m).all():
        return None
    lay = derive_layers(outer)
    r0, r1, c0, c1 = box
    orow = max(r0 - _MARGIN, 0)
    ocol = max(c0 - _MARGIN, 0)
    inner = (slice(r0 - orow, r1 - orow), slice(c0 - ocol, c1 - ocol))
    sliced = {name: np.ascontiguousarray(getattr(lay, name)[inner]) for name in _LAYER_ARRAYS}
    inner_terrain = _crop(terrain, box, 0)
    layers = TerrainLayers(
        elevation_m=inner_terrain.elevation_m, **sliced, cell_size_m=lay.cell_size_m
    )
    return prepare(inner_terrain, layers)


def _plan_in(
    terrain: Terrain, box: Box, a: tuple[int, int], b: tuple[int, int], robot: RobotParams
) -> tuple[Plan, PlanningGrid] | None:
    r0, r1, c0, c1 = box
    check_plan_fits(r1 - r0, c1 - c0, flight_levels(robot), terrain.source or "DEM window")
    grid = window_grid(terrain, box)
    if grid is None:
        return None
    plan = plan_path(grid, (a[0] - r0, a[1] - c0), (b[0] - r0, b[1] - c0), robot, "optimal")
    return plan, grid


def _search_cost(grid: PlanningGrid, robot: RobotParams, goal: tuple[int, int]) -> float:
    """Cost to come of ``goal`` in the last search on ``grid`` (this thread's workspace)."""
    ws = grid.workspace(grid.n * (flight_levels(robot) + 1))
    node = grid.node(*goal)
    if ws.stamp[node] < 2 * ws.gen:
        raise RuntimeError("the window search did not reach the goal it reported")
    return float(ws.g[node])


class WindowedPlan(NamedTuple):
    plan: Plan
    grid: PlanningGrid  # the window's grid (the plan's cells are cells of it)
    origin: tuple[int, int]  # row, col of the window's first cell in the whole grid


def plan_optimal_windowed(
    terrain: Terrain, a: tuple[int, int], b: tuple[int, int], robot: RobotParams
) -> WindowedPlan | None:
    """The exact ``optimal`` plan from cell ``a`` to ``b`` searched inside a proven window, with
    the window's grid; None when the window approach does not apply (nodata near the window, no
    path in the first window): plan on the whole grid then."""
    rows, cols = terrain.grid.shape
    cell = terrain.grid.cell_size_m
    s, u = _scales(robot, cell)
    dr, dc = abs(a[0] - b[0]), abs(a[1] - b[1])
    za, zb = float(terrain.elevation_m[a]), float(terrain.elevation_m[b])
    lb_start = s * cell * (max(dr, dc) + (math.sqrt(2.0) - 1.0) * min(dr, dc))
    lb_start += u * max(0.0, zb - za)
    first, _ = lower_bound_box(terrain, a, b, robot, _FIRST_GUESS * lb_start)
    found = _plan_in(terrain, first, a, b, robot)
    if found is None or not found[0].ok:
        return None
    plan, grid = found
    # The bound is the search's own cost of the path found (what LB bounds), not the plan's
    # reported energy (which leaves out planner weights such as distance_weight_j_per_m).
    cost = _search_cost(grid, robot, (b[0] - first[0], b[1] - first[2]))
    second, _ = lower_bound_box(terrain, a, b, robot, cost * (1.0 + 1e-12))
    inside = (
        second[0] >= first[0]
        and second[1] <= first[1]
        and second[2] >= first[2]
        and second[3] <= first[3]
    )
    windows = 1
    if not inside:
        found = _plan_in(terrain, second, a, b, robot)
        if found is None:
            return None
        plan, grid = found
        windows = 2
    box = second if not inside else first
    cells = (box[1] - box[0]) * (box[3] - box[2])
    extra = dict(plan.stats.extra)
    extra.update(
        window_cells=float(cells), window_share=cells / float(rows * cols), windows=float(windows)
    )
    stats = replace(plan.stats, extra=tuple(sorted(extra.items())))
    return WindowedPlan(replace(plan, stats=stats), grid, (box[0], box[2]))
