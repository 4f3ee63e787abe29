"""``hybrid-energy``: the paper's alternation of searches with energy-aware decisions (default).

The paper's planner (``hybrid``) drives until eight M-index rejections in a row fire its take-off
decision, escapes by a staged 3D search and lands at the first landable cell of its landing
stage. On real terrain that takes off wherever the ground search is merely hemmed in, and lands
wherever the stage opens. ``hybrid-energy`` keeps the same four parts and makes each decision by
energy:

1. *Ground search with the take-off decision*: an A* on the ground grid in which every landable
   cell also offers a take-off, priced as a terrain-following flight at the lowest flight level
   (one extra layer: ``2N`` nodes instead of ``N*(K+1)``). The search takes off where that flight
   and the drive after it cost less than driving on, or where it is the only way (the ground is
   cut off), and it lands where landing and driving on is cheapest: every take-off and landing is
   an energy comparison, none is a count of rejected neighbours.
2. *Flight search with the trap-escape stages*: each flight of step 1 is searched again in the
   full flight layers by the paper's trap-escape search (dummy altitude, take-off / escape /
   landing stages, SOC rule), aimed at the landing cell step 1 chose, with the stage distances
   clipped to the flight's length (the paper's 100 m / 300 m would otherwise never open the
   landing stage of a short hop over a cliff). The 3D flight replaces the lowest-level one when
   it costs less, so the plan never costs more than step 1's.
3. *Landing*: at the cell of step 1; the ground search's path continues from there.
4. *Switching-point optimisation*: the pipeline's BAS (as for ``hybrid``) moves the switches.

Because the lowest flight level joins every pair of cells, step 1 finds a path whenever the full
layered graph has one (the take-off and landing places are the same landable cells); its plan is
a path of that graph, so ``optimal <= hybrid-energy <= the step-1 relaxation``.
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


def _relaxed_search(
    grid: PlanningGrid, robot: RobotParams, start: int, goal: int
) -> tuple[int, IntArray, int]:
    """Step 1: A* over the ground grid plus the lowest flight level; ``(status, nodes in the
    full layered numbering, expansions)``."""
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
    """Energy-aware ground search with take-off decisions, staged flights, landings (see the
    module docstring); infeasible only when the layered graph has no path at all."""
    t0 = time.perf_counter()
    s, g = grid.node(*start), grid.node(*goal)
    status, nodes, expansions = _relaxed_search(grid, robot, s, g)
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
