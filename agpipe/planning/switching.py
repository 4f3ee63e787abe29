"""Switching-point optimisation (paper "Modal Switching Point Optimization", SPEC 3.5).

Each take-off and landing point of a plan is moved, one at a time in path order, to minimise

    F = E + alpha_eff * R,    R = a*|gx| + b*|gy| + c*gz,    gz = roughness_m / cell_size_m,

where ``E`` is the energy (J) of the whole path through the candidate and ``R`` the terrain term at
its ground cell (``gx``, ``gy`` the terrain gradients in m/m, ``roughness_m`` the local residual
height of :mod:`agpipe.terrain.layers`; absolute values, so R is a penalty for tilted or rough
ground whichever way it slopes). ``alpha_eff = alpha * (1 + alpha_soc_gain * SOC margin)`` at the
initial point (the paper raises alpha when the battery is ample).

The candidate is a 3-D point (k = 3): the ground cell (column and row index) where the robot
unfolds or folds its arms, and the flight level (index) at which the flight leaves (take-off) or
reaches (landing) that cell's column; the robot climbs or descends vertically between the ground
and that level. Every level keeps the planner's clearance above the terrain, so the clearance
cannot be broken by a candidate.

``E`` and the penalties are :mod:`agpipe.planning.switch_fitness`: one forward and one reverse
cost field per switching point give ``E`` for every candidate of its search box.

The optimised plan is re-assembled with :func:`agpipe.planning.paths.assemble_plan` along the
fields' least-energy paths, so its waypoints, energy and SOC are consistent, and its energy is
the ``E`` the optimiser saw. Note that the segments between fixed points are therefore least
energy too: with ``optimizer="none"`` this function returns the plan re-routed through the
searches' own points, which is how an evaluation separates re-routing from moving the points.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Any

import numpy as np
import numpy.typing as npt

from agpipe.config import RobotParams
from agpipe.errors import PlanningError
from agpipe.planning.graph import PlanningGrid, flight_levels
from agpipe.planning.names import OptimizerName
from agpipe.planning.optimise import make_optimizer, run_optimizer
from agpipe.planning.paths import assemble_plan, node_positions
from agpipe.planning.search.fields import follow_links
from agpipe.planning.switch_fitness import (
    FitnessContext,
    Switch,
    SwitchFitness,
    SwitchProblem,
    Weights,
    fitness_context,
    r_layer,
    switch_problem,
)
from agpipe.terrain.grid import xy
from agpipe.types import Plan, PlanStats, SwitchKind, SwitchPoint

__all__ = ["SwitchFitness", "Weights", "optimise_switch_points", "r_layer"]

IntArray = npt.NDArray[np.int64]
Cell = tuple[int, int]


def _nodes_of(grid: PlanningGrid, robot: RobotParams, plan: Plan) -> IntArray:
    """The layered-graph node path of a plan assembled from grid nodes."""
    wp = plan.waypoints
    if wp is None or len(wp) < 2:
        raise PlanningError("the plan has no path to optimise")
    levels = flight_levels(robot)
    nodes = np.where(
        wp.level < 0, wp.row * grid.cols + wp.col, grid.n + (wp.row * grid.cols + wp.col) * levels
        + wp.level,
    ).astype(np.int64)  # fmt: skip
    on_grid = bool((wp.row >= 0).all() and (wp.col >= 0).all())
    if on_grid:
        rows, cols, z, _, _ = node_positions(grid, robot, nodes)
        xs, ys = xy(grid.terrain.grid, rows, cols)
        on_grid = bool(
            np.allclose(xs, wp.x, rtol=0.0, atol=1e-6)
            and np.allclose(ys, wp.y, rtol=0.0, atol=1e-6)
            and np.allclose(z, wp.z, rtol=0.0, atol=1e-6)
        )
    if not on_grid:
        raise PlanningError(
            "the plan's waypoints are not grid nodes (already smoothed?): optimise the "
            "switching points before smoothing"
        )
    return nodes


def _switches(nodes: IntArray, n: int, levels: int) -> list[Switch]:
    fly = nodes >= n
    out: list[Switch] = []
    for i in np.flatnonzero(fly[1:] != fly[:-1]).tolist():
        if fly[i + 1]:  # take-off: ground i -> flight i+1; climb while the column stays
            top = i + 1
            while top + 1 < len(nodes) and nodes[top + 1] == nodes[top] + 1:
                if (nodes[top] - n) % levels == levels - 1:
                    break
                top += 1
            out.append(Switch(SwitchKind.TAKEOFF, i, top, int((nodes[top] - n) % levels)))
        else:  # landing: flight i -> ground i+1; the descent run ends at i
            top = i
            while top - 1 >= 0 and nodes[top - 1] == nodes[top] + 1:
                if (nodes[top] - n) % levels == levels - 1:
                    break
                top -= 1
            out.append(Switch(SwitchKind.LANDING, i + 1, top, int((nodes[top] - n) % levels)))
    return out


def _splice(
    ctx: FitnessContext,
    nodes: IntArray,
    switches: list[Switch],
    j: int,
    problem: SwitchProblem,
    chosen: tuple[int, int, int],
) -> IntArray:
    """``nodes`` with switch ``j`` moved to ``chosen`` along the problem's least-energy paths."""
    grid, levels, n = ctx.grid, ctx.levels, ctx.grid.n
    row, col, level = chosen
    cell = row * grid.cols + col
    sw = switches[j]
    if sw.kind == SwitchKind.TAKEOFF:
        anchor = switches[j - 1].ground if j > 0 else 0
        far = switches[j + 1]
        drive = follow_links(problem.ground_link, cell, problem.ground_source)[::-1]
        climb = n + cell * levels + np.arange(level + 1, dtype=np.int64)
        flight = n + follow_links(problem.flight_link, cell * levels + level, problem.flight_source)
        parts = [nodes[:anchor], drive, climb, flight[1:], nodes[far.top + 1 :]]
    else:
        near = switches[j - 1]
        anchor = switches[j + 1].ground if j + 1 < len(switches) else len(nodes) - 1
        flight = n + follow_links(problem.flight_link, cell * levels + level, problem.flight_source)
        descent = n + cell * levels + np.arange(level - 1, -1, -1, dtype=np.int64)
        drive = follow_links(problem.ground_link, cell, problem.ground_source)
        parts = [nodes[: near.top], flight[::-1], descent, drive, nodes[anchor + 1 :]]
    return np.concatenate(parts).astype(np.int64)


def _turns_ok(grid: PlanningGrid, robot: RobotParams, nodes: IntArray) -> bool:
    """Whether consecutive drive edges respect ``max_turn_deg`` (the fields do not apply it)."""
    limit = robot.limits.max_turn_deg
    if limit >= 180.0:
        return True
    ground = nodes < grid.n
    r, c = np.divmod(np.where(ground, nodes, 0), grid.cols)
    dr, dc = np.diff(r), np.diff(c)
    drive = ground[1:] & ground[:-1]
    pairs = drive[1:] & drive[:-1]
    dot = dr[1:] * dr[:-1] + dc[1:] * dc[:-1]
    lens = np.hypot(dr[1:], dc[1:]) * np.hypot(dr[:-1], dc[:-1])
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.where(lens > 0, dot / np.where(lens > 0, lens, 1.0), 1.0)
    return bool(np.all(cos[pairs] >= math.cos(math.radians(limit)) - 1e-9))


def optimise_switch_points(
    grid: PlanningGrid,
    robot: RobotParams,
    plan: Plan,
    start_cell: Cell,
    goal_cell: Cell,
    *,
    optimizer: str = OptimizerName.BAS,
    evaluations: int = 200,
    seed: int = 0,
    alpha: float | None = None,
    weights: Weights | None = None,
) -> Plan:
    """A new plan whose take-off and landing points are optimised by ``optimizer``.

    ``evaluations`` is the fitness budget of each switching point (every optimiser uses exactly
    that many); ``seed`` fixes the run (point ``j`` uses the seed sequence ``[seed, j]``).
    ``alpha`` and ``weights`` (a, b, c) default to the robot's ``[optimiser]`` section. A point
    moves only when the optimiser found a strictly lower fitness than the initial point's; its
    :class:`SwitchPoint` carries the searches' point (``initial_*``), the chosen one, ``R`` and
    ``F`` at both. ``optimizer="none"`` keeps every point (and re-routes between them).

    Raises :class:`PlanningError` for a plan without a grid path from ``start_cell`` to
    ``goal_cell``, an unknown optimiser or a budget below 1.
    """
    t_start = time.perf_counter()
    opt_params = robot.optimiser
    alpha_v = opt_params.alpha if alpha is None else float(alpha)
    w: Weights = (
        (opt_params.weight_gx, opt_params.weight_gy, opt_params.weight_gz)
        if weights is None
        else (float(weights[0]), float(weights[1]), float(weights[2]))
    )
    if not (math.isfinite(alpha_v) and alpha_v >= 0.0) or not all(
        math.isfinite(v) and v >= 0.0 for v in w
    ):
        raise PlanningError(f"alpha and weights must be finite and >= 0, got {alpha_v}, {w}")
    method = None if optimizer == OptimizerName.NONE else make_optimizer(optimizer, opt_params)
    if method is not None and evaluations < 1:
        raise PlanningError(f"evaluations must be at least 1, got {evaluations}")
    nodes = _nodes_of(grid, robot, plan)
    if (int(nodes[0]), int(nodes[-1])) != (grid.node(*start_cell), grid.node(*goal_cell)):
        raise PlanningError("the plan does not run from start_cell to goal_cell")
    ctx = fitness_context(grid, robot, w)
    initial_points = [(sp.initial_x, sp.initial_y, sp.initial_z) for sp in plan.switch_points]
    n_switches = len(_switches(nodes, grid.n, ctx.levels))
    if n_switches != len(plan.switch_points) or n_switches % 2:
        raise PlanningError("the plan's switch points do not match its path")
    records: list[dict[str, Any]] = []
    totals = {"evaluations": 0.0, "fitness_s": 0.0, "overhead_s": 0.0, "fields_s": 0.0}
    expansions = 0
    for j in range(n_switches):
        switches = _switches(nodes, grid.n, ctx.levels)
        problem = switch_problem(ctx, nodes, switches, j, alpha_v)
        fit = problem.fitness
        chosen, f_chosen = fit.initial, fit.f_initial
        record: dict[str, Any] = {"kind": fit.kind, "evaluations": 0, "restarts": 0}
        if method is not None:
            result, _ = run_optimizer(
                method, fit, fit.x0, fit.lower, fit.upper, evaluations, [seed, j],
                resolution=np.ones(3), fn_many=fit.many,
            )  # fmt: skip
            if result.f < fit.f_initial:
                chosen, f_chosen = fit.decode(result.x), result.f
            record.update(
                evaluations=result.evaluations,
                restarts=result.restarts,
                optimiser_time_s=result.time_total_s,
                fitness_time_s=result.time_fitness_s,
                overhead_s=result.overhead_s,
            )
            totals["evaluations"] += result.evaluations
            totals["fitness_s"] += result.time_fitness_s
            totals["overhead_s"] += result.overhead_s
        totals["fields_s"] += problem.field_time_s
        expansions += problem.expansions
        energy, _, r_chosen = fit.parts(*chosen)
        record.update(
            initial_cell=list(fit.initial),
            cell=list(chosen),
            initial_fitness=fit.f_initial,
            fitness=f_chosen,
            r_value=r_chosen,
            initial_r=fit.parts(*fit.initial)[2],
            energy_j=energy,
            alpha=fit.alpha,
            moved=chosen != fit.initial,
            field_time_s=problem.field_time_s,
        )
        records.append(record)
        nodes = _splice(ctx, nodes, switches, j, problem, chosen)
        if len(_switches(nodes, grid.n, ctx.levels)) != n_switches:
            raise RuntimeError("splicing changed the number of switches")  # a bug, not input
    elapsed = time.perf_counter() - t_start
    metadata = {
        **plan.metadata,
        "optimizer": optimizer,
        "evaluations_per_point": evaluations if method is not None else 0,
        "optimizer_seed": seed,
        "alpha": alpha_v,
        "r_weights": list(w),
        "energy_searched_j": plan.energy_j,
        "switch_optimisation": records,
    }
    if not _turns_ok(grid, robot, nodes):
        metadata["switch_optimisation_skipped"] = (
            "the re-routed ground segments break max_turn_deg; the searched plan is kept"
        )
        return replace(plan, metadata=metadata)
    extra = dict(plan.stats.extra)
    extra.update(
        optimiser_evaluations=totals["evaluations"],
        optimiser_fitness_s=totals["fitness_s"],
        optimiser_overhead_s=totals["overhead_s"],
        optimiser_fields_s=totals["fields_s"],
        optimiser_time_s=elapsed,
    )
    stats = PlanStats(
        expansions=plan.stats.expansions + expansions,
        phase_times_s=(*plan.stats.phase_times_s, ("optimise", elapsed)),
        n_phases=plan.stats.n_phases + 1,
        extra=tuple(sorted(extra.items())),
    )
    new = assemble_plan(
        grid,
        robot,
        nodes,
        planner=plan.planner,
        stats=stats,
        initial_switches=initial_points,
        metadata=metadata,
    )
    points = tuple(_annotated(sp, rec) for sp, rec in zip(new.switch_points, records, strict=True))
    return replace(new, switch_points=points, plan_time_s=plan.plan_time_s)


def _annotated(sp: SwitchPoint, record: dict[str, Any]) -> SwitchPoint:
    return replace(
        sp,
        r_value=float(record["r_value"]),
        fitness=float(record["fitness"]),
        initial_fitness=float(record["initial_fitness"]),
    )
