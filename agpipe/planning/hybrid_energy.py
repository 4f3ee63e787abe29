"""``hybrid-energy`` (the default planner): the exact minimum energy over the ground grid and one
terrain-following flight level, then each flight refined by the paper's staged 3D search.

1. *Ground grid plus the lowest flight level*: one exact A* (the layered loop with one level:
   ``2N`` nodes instead of ``N*(K+1)``) in which every landable cell offers a take-off to, and
   a landing from, a flight that follows the terrain at the clearance. It is ``optimal``
   restricted to that level, so every take-off and landing it makes is an energy comparison
   (nothing fires on a count of rejected neighbours), and it finds a path whenever the full
   layered graph has one (the lowest level joins every pair of cells).
2. *Each flight refined in 3D*: the flight between step 1's take-off and landing cells is
   searched again in all the flight levels by the paper's trap-escape search (Algorithm 2:
   dummy altitude, take-off / escape / landing stages, SOC rule), aimed at step 1's landing
   cell, with the stage distances clipped to the hop (the paper's 100 m / 300 m would otherwise
   never open the landing stage of a short hop over a cliff). The staged flight replaces the
   terrain-following one when it costs less (over a range of ridges it holds its altitude where
   the lowest level climbs every ridge), so the plan never costs more than step 1's.
3. The take-off and landing cells stay step 1's; BAS (the pipeline's, as for ``hybrid``) may
   move them afterwards.

So ``optimal <= hybrid-energy <= step 1``: the staged search is not exact (``optimal`` is the
exact search over all levels), and the take-off and landing cells are chosen for the lowest
level. ``plan_path`` runs ``optimal`` when this plan is not ok (the SOC reserve, the budget).
"""

from __future__ import annotations

import time

import numpy as np
import numpy.typing as npt

from agpipe.config import RobotParams
from agpipe.energy.model import joules_per_soc
from agpipe.planning.graph import PlanningGrid, flight_levels, flight_params
from agpipe.planning.names import PlannerName
from agpipe.planning.paths import assemble_plan, edge_costs, failed_plan, node_positions
from agpipe.planning.search import params
from agpipe.planning.search.calls import layered_search
from agpipe.planning.search.compiled import ground, neighbours
from agpipe.types import Plan, PlanStats

__all__ = ["flight_runs", "path_energy", "plan_hybrid_energy"]

Cell = tuple[int, int]
IntArray = npt.NDArray[np.int64]
NAME = PlannerName.HYBRID_ENERGY


def path_energy(grid: PlanningGrid, robot: RobotParams, nodes: IntArray) -> float:
    """Energy (J) of a node path of the full layered graph (the plan's own edge costs)."""
    if len(nodes) < 2:
        return 0.0
    rows, cols, z, fly, _ = node_positions(grid, robot, nodes)
    return float(edge_costs(grid, robot, rows, cols, z, fly).energy_j.sum())


def flight_runs(nodes: IntArray, n: int) -> list[tuple[int, int]]:
    """``(a, b)`` index pairs of each flight: ``nodes[a]`` the take-off cell, ``nodes[b]`` the
    landing cell, everything between them flight nodes (``>= n``)."""
    air = nodes >= n
    runs: list[tuple[int, int]] = []
    i = 0
    while i < len(nodes):
        if air[i]:
            j = i
            while j < len(nodes) and air[j]:
                j += 1
            runs.append((i - 1, j))
            i = j
        else:
            i += 1
    return runs


def _lowest_level_search(
    grid: PlanningGrid, robot: RobotParams, start: int, goal: int
) -> tuple[int, IntArray, int]:
    """Step 1: exact A* over the ground grid plus the lowest flight level (``optimal``
    restricted to that level); ``(status, nodes in the full layered numbering, expansions)``."""
    levels = flight_levels(robot)
    landable = grid.landable(robot)
    fp = flight_params(robot, grid.cell_size_m, trap=False, allow_drive=True)
    status, end, parent, exp = layered_search(grid, robot, start, goal, fp, landable, landable, 1)
    if status != params.LAYER_FOUND:
        return status, np.zeros(0, dtype=np.int64), exp
    nodes = ground.reconstruct_path(parent, end).astype(np.int64)
    n = grid.n
    # One layer: flight node of cell i is n + i; in the full numbering level 0 is n + i*levels.
    nodes = np.where(nodes >= n, n + (nodes - n) * levels, nodes)
    return status, nodes, exp


def _staged_flight(
    grid: PlanningGrid, robot: RobotParams, takeoff: int, landing: int
) -> tuple[IntArray | None, int]:
    """Step 2: the trap-escape search from ``takeoff`` aimed at ``landing`` (stage distances
    clipped to the hop); ``(nodes or None, expansions)``."""
    p = robot.planner
    cell = grid.cell_size_m
    tr, tc = divmod(takeoff, grid.cols)
    lr, lc = divmod(landing, grid.cols)
    hkind = params.H_MANHATTAN if p.heuristic == "manhattan" else params.H_OCTILE
    hop_m = cell * neighbours.h2d_cells(tr - lr, tc - lc, hkind)
    fp = flight_params(
        robot,
        cell,
        trap=True,
        allow_drive=False,
        h2d_takeoff_m=hop_m,
        soc_ref_j=p.soc_ref * joules_per_soc(robot.energy),
    )
    c_landing = min(p.c_landing_m, hop_m)
    fp[params.F_C_LANDING] = c_landing
    fp[params.F_C_ESCAPE] = min(p.c_escape_m, c_landing * p.c_escape_m / p.c_landing_m)
    takeoff_mask = np.zeros(grid.n, dtype=np.uint8)
    landing_mask = np.zeros(grid.n, dtype=np.uint8)
    takeoff_mask[takeoff] = 1
    landing_mask[landing] = 1
    status, end, parent, exp = layered_search(
        grid, robot, takeoff, landing, fp, takeoff_mask, landing_mask
    )
    if status != params.LAYER_FOUND or end != landing:
        return None, exp
    return ground.reconstruct_path(parent, end).astype(np.int64), exp


def plan_hybrid_energy(grid: PlanningGrid, start: Cell, goal: Cell, robot: RobotParams) -> Plan:
    """The exact plan over the ground and the lowest flight level, each flight refined by the
    staged 3D search when that costs less (see the module docstring); infeasible when the
    layered graph has no path, the budget runs out or the SOC falls below the reserve."""
    t0 = time.perf_counter()
    s, g = grid.node(*start), grid.node(*goal)
    status, nodes, expansions = _lowest_level_search(grid, robot, s, g)
    t1 = time.perf_counter()
    phases = [("ground+takeoff", t1 - t0)]
    if status != params.LAYER_FOUND:
        why = "search budget exhausted" if status == params.LAYER_BUDGET else "no path exists"
        return failed_plan(
            NAME,
            f"goal unreachable by driving or flying: {why}; {expansions} nodes expanded",
            stats=PlanStats(expansions=expansions, phase_times_s=tuple(phases), n_phases=1),
        )
    pieces: list[IntArray] = []
    last = 0
    kept_3d = 0
    runs = flight_runs(nodes, grid.n)
    for a, b in runs:
        staged, exp = _staged_flight(grid, robot, int(nodes[a]), int(nodes[b]))
        expansions += exp
        pieces.append(nodes[last:a])
        lowest = nodes[a : b + 1]
        if staged is not None and path_energy(grid, robot, staged) < path_energy(
            grid, robot, lowest
        ):
            pieces.append(staged[:-1])
            kept_3d += 1
        else:
            pieces.append(lowest[:-1])
        last = b
    pieces.append(nodes[last:])
    path = np.concatenate(pieces)
    phases.append(("flight", time.perf_counter() - t1))
    stats = PlanStats(
        expansions=expansions,
        phase_times_s=tuple(phases),
        n_phases=len(phases),
        extra=(("flights", float(len(runs))), ("flights_3d", float(kept_3d))),
    )
    return assemble_plan(grid, robot, path, planner=NAME, stats=stats)
