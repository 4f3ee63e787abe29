"""The planners: ``hybrid-energy`` (the default), ``hybrid`` (the paper's method), ``optimal``
(exact), ``ground``, ``air``.

Every planner takes a :class:`PlanningGrid`, start and goal cells ``(row, col)`` and the robot,
and returns a :class:`Plan`; failure is a plan with status ``infeasible`` and a reason.
:func:`plan_path` plans only the modes the robot's kind has (a rover never takes off, a
multirotor flies the whole way) and falls back from ``hybrid-energy`` to ``optimal`` when the
former fails where the latter does not (the plan's metadata says so).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np
import numpy.typing as npt

from agpipe.config import RobotKind, RobotParams
from agpipe.energy.model import joules_per_soc
from agpipe.errors import PlanningError
from agpipe.planning.graph import PlanningGrid, flight_params, ground_params
from agpipe.planning.hybrid_energy import plan_hybrid_energy
from agpipe.planning.names import DEFAULT_PLANNER, PlannerName
from agpipe.planning.paths import assemble_plan, failed_plan
from agpipe.planning.search import params
from agpipe.planning.search.calls import ParentArray, ground_search, layered_search
from agpipe.planning.search.compiled import ground, neighbours
from agpipe.types import Plan, PlanStats, SwitchKind

__all__ = [
    "PLANNERS",
    "check_endpoints",
    "plan_air",
    "plan_ground",
    "plan_hybrid",
    "plan_hybrid_energy",
    "plan_optimal",
    "plan_path",
    "trap_landing_mask",
]

Cell = tuple[int, int]
IntArray = npt.NDArray[np.int64]


def _drivable_edges(table: npt.NDArray[np.float64], node: int, cols: int, outgoing: bool) -> int:
    """How many drive edges out of (or into) ``node`` the M-index allows."""
    if outgoing:
        return int(np.sum(table[node * 8 : node * 8 + 8] >= 0.0))
    count = 0
    for k in range(8):
        if np.isnan(table[node * 8 + k]):  # off the grid or nodata: no neighbour there
            continue
        # The edge into ``node`` from its neighbour in direction k runs in direction 7 - k.
        v = node + int(neighbours.DR8[k]) * cols + int(neighbours.DC8[k])
        count += bool(table[v * 8 + (7 - k)] >= 0.0)
    return count


def check_endpoints(
    grid: PlanningGrid, start: Cell, goal: Cell, robot: RobotParams, planner: str
) -> str:
    """Reason why start or goal cannot be used by ``planner`` (empty string when both can)."""
    for name, (r, c) in (("start", start), ("goal", goal)):
        if not (0 <= r < grid.rows and 0 <= c < grid.cols):
            raise PlanningError(
                f"{name} cell ({r}, {c}) is outside the DEM grid {grid.rows}x{grid.cols}"
            )
        if math.isnan(grid.elev[r * grid.cols + c]):
            return f"{name} is on a nodata cell (row {r}, col {c})"
    table = grid.drive_table(robot)
    landable = grid.landable(robot)
    limit = robot.limits.landing_max_slope_deg
    # (name, cell, can it be driven from/to, verb of the drive edge, the switch it would need)
    ends = (
        (
            "start",
            start,
            _drivable_edges(table, grid.node(*start), grid.cols, True),
            "leaves",
            "take-off",
        ),
        (
            "goal",
            goal,
            _drivable_edges(table, grid.node(*goal), grid.cols, False),
            "reaches",
            SwitchKind.LANDING,
        ),
    )
    for name, cell, drivable, verb, switch in ends:
        node = grid.node(*cell)
        slope = float(grid.layers.slope_deg[cell])
        if planner == PlannerName.AIR:
            if not landable[node]:
                return (
                    f"{name} is not a {switch} place: slope {slope:.1f} deg exceeds "
                    f"{limit:.1f} deg or borders nodata"
                )
            continue
        if start == goal or drivable > 0:
            continue
        if planner == PlannerName.GROUND:
            return f"{name} is on a cliff: no drivable edge {verb} it within the M-index"
        if not landable[node]:
            return (
                f"{name} is on a cliff: no drivable edge {verb} it and its slope {slope:.1f} deg "
                f"exceeds the {switch} limit {limit:.1f} deg"
            )
    return ""


def _stats(expansions: int, phases: list[tuple[str, float]], **extra: float) -> PlanStats:
    return PlanStats(
        expansions=expansions,
        phase_times_s=tuple(phases),
        n_phases=len(phases),
        extra=tuple(sorted(extra.items())),
    )


def plan_ground(grid: PlanningGrid, start: Cell, goal: Cell, robot: RobotParams) -> Plan:
    """Drive only: A* with the M-index; infeasible (with the reason) when the goal is cut off."""
    t0 = time.perf_counter()
    s, g = grid.node(*start), grid.node(*goal)
    gp = ground_params(robot, grid.cell_size_m, takeoff_decision=False)
    landable = grid.landable(robot)
    status, end, _, parent, exp = ground_search(grid, robot, s, g, gp, landable, -1, 0.0)
    stats = _stats(exp, [("ground", time.perf_counter() - t0)])
    if status != params.GROUND_GOAL:
        budget = status == params.GROUND_BUDGET
        what = "the search budget ran out" if budget else "no drivable path exists"
        return failed_plan(
            PlannerName.GROUND,
            f"goal unreachable on the ground: {what} within the M-index "
            f"(pitch {robot.limits.max_pitch_deg} deg, roll {robot.limits.max_roll_deg} deg, "
            f"step {robot.limits.max_step_m} m); {exp} cells explored",
            stats=stats,
        )
    return assemble_plan(
        grid, robot, ground.reconstruct_path(parent, end), planner=PlannerName.GROUND, stats=stats
    )


def plan_optimal(grid: PlanningGrid, start: Cell, goal: Cell, robot: RobotParams) -> Plan:
    """Exact minimum-energy path over the layered ground + flight graph (the lower bound)."""
    t0 = time.perf_counter()
    s, g = grid.node(*start), grid.node(*goal)
    landable = grid.landable(robot)
    fp = flight_params(robot, grid.cell_size_m, trap=False, allow_drive=True)
    status, end, parent, exp = layered_search(grid, robot, s, g, fp, landable, landable)
    stats = _stats(exp, [("layered", time.perf_counter() - t0)])
    if status != params.LAYER_FOUND:
        why = (
            "search budget exhausted"
            if status == params.LAYER_BUDGET
            else "no path in the layered graph"
        )
        reason = f"goal unreachable: {why}; {exp} nodes expanded"
        return failed_plan(PlannerName.OPTIMAL, reason, stats=stats)
    return assemble_plan(
        grid, robot, ground.reconstruct_path(parent, end), planner=PlannerName.OPTIMAL, stats=stats
    )


def plan_air(grid: PlanningGrid, start: Cell, goal: Cell, robot: RobotParams) -> Plan:
    """Fly only: take off at the start, the minimum-energy flight, land at the goal."""
    t0 = time.perf_counter()
    s, g = grid.node(*start), grid.node(*goal)
    takeoff = np.zeros(grid.n, dtype=np.uint8)
    landing = np.zeros(grid.n, dtype=np.uint8)
    takeoff[s] = 1
    landing[g] = 1
    fp = flight_params(robot, grid.cell_size_m, trap=False, allow_drive=False)
    status, end, parent, exp = layered_search(grid, robot, s, g, fp, takeoff, landing)
    stats = _stats(exp, [("flight", time.perf_counter() - t0)])
    if status != params.LAYER_FOUND:
        return failed_plan(
            PlannerName.AIR,
            f"no flight from start to goal under the ceiling; {exp} nodes expanded",
            stats=stats,
        )
    nodes = ground.reconstruct_path(parent, end)
    return assemble_plan(grid, robot, nodes, planner=PlannerName.AIR, stats=stats)


def _walk_back_to_landable(parent: ParentArray, node: int, landable: npt.NDArray[np.uint8]) -> int:
    while node >= 0 and not landable[node]:
        node = int(parent[node])
    return node


def plan_hybrid(grid: PlanningGrid, start: Cell, goal: Cell, robot: RobotParams) -> Plan:
    """The paper's alternating ground A* / flight search.

    Ground phase: A* with the take-off decision function; the take-off point is the node being
    expanded when the counter fires, moved back along its search parents to the nearest
    landable cell (take-off needs a landable place); when the open list empties, the closed
    landable cell nearest the goal. Flight phase: when the goal is within
    ``direct_flight_distance_m`` and landable, the minimum-energy flight to it; otherwise the
    trap-escape search, which lands at the first landable cell of its landing stage. Guards:
    the take-off decision is not armed within ``takeoff_exclusion_m`` of the last landing, each
    trap-escape landing is closer to the goal (H2D) than its take-off, and at most
    ``max_switches`` switches.
    """
    p = robot.planner
    cell = grid.cell_size_m
    s, g = grid.node(*start), grid.node(*goal)
    landable = grid.landable(robot)
    gp = ground_params(robot, cell, takeoff_decision=True)
    q = joules_per_soc(robot.energy)
    path: list[IntArray] = []
    phases: list[tuple[str, float]] = []
    expansions = 0
    switches = 0
    current = s
    exclusion = -1
    gr, gc = goal
    while True:
        tp = time.perf_counter()
        status, end, best, parent, exp = ground_search(
            grid, robot, current, g, gp, landable, exclusion, p.takeoff_exclusion_m / cell
        )
        expansions += exp
        phases.append(("ground", time.perf_counter() - tp))
        stats = _stats(expansions, phases, switches=switches)
        if status == params.GROUND_GOAL:
            part = ground.reconstruct_path(parent, end)
            path.append(part if not path else part[1:])
            break
        if status == params.GROUND_BUDGET:
            return failed_plan(
                PlannerName.HYBRID,
                f"ground search budget of {p.max_expansions} expansions exhausted",
                stats=stats,
            )
        takeoff = -1
        if status == params.GROUND_TAKEOFF:
            takeoff = _walk_back_to_landable(parent, end, landable)
        if takeoff < 0:
            takeoff = best
        if takeoff < 0:
            return failed_plan(
                PlannerName.HYBRID,
                "no landable cell is reachable on the ground from "
                f"row {current // grid.cols}, col {current % grid.cols} to take off from",
                stats=stats,
            )
        if switches + 2 > p.max_switches:
            return failed_plan(
                PlannerName.HYBRID,
                f"switch cap of {p.max_switches} mode switches reached",
                stats=stats,
            )
        part = ground.reconstruct_path(parent, takeoff)
        path.append(part if not path else part[1:])
        tr, tc = divmod(takeoff, grid.cols)
        direct = landable[g] and math.hypot(tr - gr, tc - gc) * cell <= p.direct_flight_distance_m
        tf = time.perf_counter()
        flight = _flight_phase(grid, robot, takeoff, g, landable, direct, p.soc_ref * q)
        if flight is None and direct:
            flight = _flight_phase(grid, robot, takeoff, g, landable, False, p.soc_ref * q)
        phases.append(("flight", time.perf_counter() - tf))
        if flight is None:
            return failed_plan(
                PlannerName.HYBRID,
                f"the flight phase from row {tr}, col {tc} found no landing place under the "
                f"ceiling ({p.ceiling_agl_m} m above terrain)",
                stats=_stats(expansions, phases, switches=switches),
            )
        fnodes, fexp = flight
        expansions += fexp
        path.append(fnodes[1:])
        switches += 2
        landing = int(fnodes[-1])
        if landing == g:
            break
        current = landing
        exclusion = landing
    nodes = np.concatenate(path)
    stats = _stats(expansions, phases, switches=switches)
    return assemble_plan(grid, robot, nodes, planner=PlannerName.HYBRID, stats=stats)


def trap_landing_mask(
    grid: PlanningGrid, robot: RobotParams, landable: npt.NDArray[np.uint8], goal: int
) -> npt.NDArray[np.uint8]:
    """Where the trap escape may land: landable cells with at least one drivable edge out, and
    the goal if landable. A landable cell ringed by undrivable edges (a one-cell pit looks flat
    to central-difference slopes) would only force the next take-off on the spot."""
    mask: npt.NDArray[np.uint8] = (landable.astype(bool) & grid.drivable_exit(robot)).astype(
        np.uint8
    )
    mask[goal] = landable[goal]
    return mask


def _flight_phase(
    grid: PlanningGrid,
    robot: RobotParams,
    takeoff: int,
    goal: int,
    landable: npt.NDArray[np.uint8],
    direct: bool,
    soc_ref_j: float,
) -> tuple[IntArray, int] | None:
    """One flight from the ground node ``takeoff``: nodes from it to the landing ground node."""
    cell = grid.cell_size_m
    tr, tc = divmod(takeoff, grid.cols)
    gr, gc = divmod(goal, grid.cols)
    takeoff_mask = np.zeros(grid.n, dtype=np.uint8)
    takeoff_mask[takeoff] = 1
    if direct:
        landing_mask = np.zeros(grid.n, dtype=np.uint8)
        landing_mask[goal] = 1
        fp = flight_params(robot, cell, trap=False, allow_drive=False)
    else:
        landing_mask = trap_landing_mask(grid, robot, landable, goal)
        kind = params.H_MANHATTAN if robot.planner.heuristic == "manhattan" else params.H_OCTILE
        h2d = cell * neighbours.h2d_cells(tr - gr, tc - gc, kind)
        fp = flight_params(
            robot, cell, trap=True, allow_drive=False, h2d_takeoff_m=h2d, soc_ref_j=soc_ref_j
        )
    status, end, parent, exp = layered_search(
        grid, robot, takeoff, goal, fp, takeoff_mask, landing_mask
    )
    if status != params.LAYER_FOUND:
        return None
    return ground.reconstruct_path(parent, end), exp


PlannerFn = Callable[[PlanningGrid, Cell, Cell, RobotParams], Plan]

PLANNERS: dict[PlannerName, PlannerFn] = {
    PlannerName.HYBRID_ENERGY: plan_hybrid_energy,
    PlannerName.HYBRID: plan_hybrid,
    PlannerName.OPTIMAL: plan_optimal,
    PlannerName.GROUND: plan_ground,
    PlannerName.AIR: plan_air,
}


def planner_name(planner: str) -> PlannerName:
    """The :class:`PlannerName` called ``planner``; :class:`PlanningError` naming the choices."""
    try:
        return PlannerName(planner)
    except ValueError:
        choices = ", ".join(PLANNERS)
        raise PlanningError(f"unknown planner {planner!r} (choose from {choices})") from None


def _for_kind(name: PlannerName, kind: RobotKind) -> tuple[PlannerName, str]:
    """The planner that plans only ``kind``'s modes in place of ``name`` and a note (empty when
    ``name`` runs as it is), or ``name`` and the reason it cannot serve this kind."""
    if kind is RobotKind.ROVER:
        if name is PlannerName.AIR:
            return name, "robot kind rover drives only: the air planner needs a robot that flies"
        if name is not PlannerName.GROUND:
            return PlannerName.GROUND, "robot kind rover: drive only (never takes off)"
    if kind is RobotKind.MULTIROTOR:
        if name is PlannerName.GROUND:
            return name, (
                "robot kind multirotor flies only: the ground planner needs a robot that drives"
            )
        if name is not PlannerName.AIR:
            return PlannerName.AIR, "robot kind multirotor: flies the whole way"
    return name, ""


def _run(
    grid: PlanningGrid, start: Cell, goal: Cell, robot: RobotParams, name: PlannerName
) -> Plan:
    reason = check_endpoints(grid, start, goal, robot, name)
    return failed_plan(name, reason) if reason else PLANNERS[name](grid, start, goal, robot)


def plan_path(
    grid: PlanningGrid,
    start: Cell,
    goal: Cell,
    robot: RobotParams,
    planner: str = DEFAULT_PLANNER,
) -> Plan:
    """Plan with the named planner in the modes the robot's kind has; bad endpoints give an
    ``infeasible`` plan with the reason.

    A rover's paper-shaped and optimal planners run as ``ground`` (exact for a robot that only
    drives), a multirotor's as ``air``; ``metadata["modes"]`` says so and the plan keeps the
    asked name. When ``hybrid-energy`` is not ok, ``optimal`` runs; if that is ok, it is the
    plan (``planner`` "optimal") and ``metadata["fallback"]`` holds why.
    """
    name = planner_name(planner)
    t0 = time.perf_counter()
    effective, note = _for_kind(name, robot.kind)
    if effective is name and note:
        plan = failed_plan(name, note)
    else:
        plan = _run(grid, start, goal, robot, effective)
        if note:
            reason = f"{note}; {plan.reason}" if plan.reason else ""
            meta = {**plan.metadata, "modes": note}
            plan = replace(plan, planner=name, reason=reason, metadata=meta)
        elif name is PlannerName.HYBRID_ENERGY and not plan.ok:
            exact = _run(grid, start, goal, robot, PlannerName.OPTIMAL)
            if exact.ok:
                why = f"hybrid-energy was {plan.status.value}: {plan.reason}; planned by optimal"
                plan = replace(exact, metadata={**exact.metadata, "fallback": why})
    return replace(plan, plan_time_s=time.perf_counter() - t0)
