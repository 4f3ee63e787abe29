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

``E`` is exact on the planner's graph and cheap: with the other switching points fixed, the path
through a take-off candidate ``T`` is "previous anchor -> T on the ground" + "T -> the landing
in the air", so one forward ground Dijkstra from the anchor and one reverse flight Dijkstra to
the landing (:mod:`agpipe.planning.fields`) give ``E`` for every candidate; an evaluation is a
few look-ups. A landing candidate uses a forward flight field from its take-off and a reverse
ground field to the next anchor (the next take-off or the goal). The fields are computed once
per switching point and stop as soon as every cell of the search box is settled.

A candidate is penalised (``F = F_initial + penalty_j * (1 + distance/radius)``, never better than
the initial point) when its cell is not landable (slope over ``landing_max_slope_deg``, nodata or
next to nodata), when the path through it does not exist (no drivable way, M-index), when its
flight uses more than ``max(soc_ref * Q, the initial flight's energy)`` (the paper's SOC rule), or
when the whole path would take the SOC below the reserve.

The optimised plan is re-assembled with :func:`agpipe.planning.paths.assemble_plan` along the
fields' least-energy paths, so its waypoints, energy and SOC are consistent, and its energy is
the ``E`` the optimiser saw. Note that the segments between fixed points are therefore least
energy too: with ``optimizer="none"`` this function returns the plan re-routed through the
searches' own points, which is how an evaluation separates re-routing from moving the points.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from agpipe.config import RobotParams
from agpipe.energy.model import edge_energy, fly_coefficients, joules_per_soc
from agpipe.errors import PlanningError
from agpipe.planning.fields import flight_field, follow_links, ground_field
from agpipe.planning.graph import PlanningGrid, flight_levels
from agpipe.planning.names import OptimizerName
from agpipe.planning.optimise import make_optimizer, run_optimizer
from agpipe.planning.paths import assemble_plan, edge_costs, node_positions
from agpipe.terrain.grid import xy
from agpipe.types import FloatArray, Plan, PlanStats, SwitchPoint

__all__ = ["SwitchFitness", "Weights", "optimise_switch_points", "r_layer"]

IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]
Weights = tuple[float, float, float]
Cell = tuple[int, int]


def r_layer(grid: PlanningGrid, weights: Weights) -> FloatArray:
    """Flat per-cell terrain term ``R = a*|gx| + b*|gy| + c*roughness/cell`` (NaN on nodata)."""
    a, b, c = weights
    lay = grid.layers
    r = a * np.abs(lay.gx) + b * np.abs(lay.gy) + c * lay.roughness_m / grid.cell_size_m
    return np.asarray(r, dtype=np.float64).ravel()


@dataclass(frozen=True, eq=False)
class SwitchFitness:
    """The fitness of one switching point's candidates ``x = (col, row, level)`` (grid units,
    cell centres and levels at integers), callable by the optimisers.

    ``ground_j`` (per cell) and ``flight_j`` (per flight node ``cell*levels + level``) are the
    two fields, ``switch_j`` (per cell) the take-off or landing edge with its transform energy,
    ``level_j`` the energy of one level climbed (take-off) or descended (landing) at the switch
    cell, ``fixed_j`` the energy of the rest of the path.
    """

    kind: str
    cols: int
    levels: int
    lower: FloatArray
    upper: FloatArray
    initial: tuple[int, int, int]  # (row, col, level)
    fixed_j: float
    ground_j: FloatArray
    flight_j: FloatArray
    switch_j: FloatArray
    level_j: float
    r: FloatArray
    usable: BoolArray
    alpha: float
    flight_limit_j: float
    energy_limit_j: float
    penalty_j: float
    radius_cells: float
    f_initial: float

    @property
    def x0(self) -> FloatArray:
        row, col, level = self.initial
        return np.array([col, row, level], dtype=np.float64)

    def decode(self, x: FloatArray) -> tuple[int, int, int]:
        """``(row, col, level)`` of the point ``x``: the nearest cell centre and level."""
        lo, hi = self.lower, self.upper
        col = math.floor(min(max(float(x[0]), lo[0]), hi[0]) + 0.5)
        row = math.floor(min(max(float(x[1]), lo[1]), hi[1]) + 0.5)
        level = math.floor(min(max(float(x[2]), lo[2]), hi[2]) + 0.5)
        return row, col, level

    def parts(self, row: int, col: int, level: int) -> tuple[float, float, float]:
        """``(E, flight energy, R)`` of the candidate: energy of the whole path, of its flight
        (take-off or landing edge included), and the terrain term (J, J, dimensionless)."""
        cell = row * self.cols + col
        flight = (
            self.switch_j[cell] + level * self.level_j + self.flight_j[cell * self.levels + level]
        )
        return (
            float(self.fixed_j + self.ground_j[cell] + flight),
            float(flight),
            float(self.r[cell]),
        )

    def raw(self, row: int, col: int, level: int) -> float:
        """``E + alpha*R`` without any penalty (inf where the path does not exist)."""
        energy, _, r = self.parts(row, col, level)
        return energy + self.alpha * r

    def feasible(self, row: int, col: int, level: int) -> bool:
        cell = row * self.cols + col
        energy, flight, _ = self.parts(row, col, level)
        return bool(
            self.usable[cell]
            and math.isfinite(energy)
            and flight <= self.flight_limit_j
            and energy <= self.energy_limit_j
        )

    def __call__(self, x: FloatArray) -> float:
        row, col, level = self.decode(x)
        if self.feasible(row, col, level):
            return self.raw(row, col, level)
        r0, c0, k0 = self.initial
        dist = math.sqrt((row - r0) ** 2 + (col - c0) ** 2 + (level - k0) ** 2)
        return self.f_initial + self.penalty_j * (1.0 + dist / max(self.radius_cells, 1.0))

    def many(self, xs: FloatArray) -> FloatArray:
        """:meth:`__call__` of each row of ``xs`` (shape ``(m, 3)``), vectorised."""
        idx = np.floor(np.clip(xs, self.lower, self.upper) + 0.5).astype(np.int64)
        col, row, level = idx[:, 0], idx[:, 1], idx[:, 2]
        cell = row * self.cols + col
        flight = (
            self.switch_j[cell] + level * self.level_j + self.flight_j[cell * self.levels + level]
        )
        energy = self.fixed_j + self.ground_j[cell] + flight
        with np.errstate(invalid="ignore"):
            f = energy + self.alpha * self.r[cell]
            ok = (
                self.usable[cell]
                & np.isfinite(energy)
                & (flight <= self.flight_limit_j)
                & (energy <= self.energy_limit_j)
            )
        r0, c0, k0 = self.initial
        dist = np.sqrt((row - r0) ** 2 + (col - c0) ** 2 + (level - k0) ** 2)
        penalised = self.f_initial + self.penalty_j * (1.0 + dist / max(self.radius_cells, 1.0))
        return np.asarray(np.where(ok, f, penalised), dtype=np.float64)


@dataclass(frozen=True)
class _Switch:
    """A switch in a node path: ``ground`` index of its ground node, ``top`` index of the highest
    node of the vertical run in its column, ``level`` that node's level."""

    kind: str
    ground: int
    top: int
    level: int


@dataclass(frozen=True, eq=False)
class _Context:
    grid: PlanningGrid
    robot: RobotParams
    table: FloatArray
    levels: int
    r: FloatArray
    usable: BoolArray
    lift_j: FloatArray  # take-off edge per cell (transform + climb to level 0)
    drop_j: FloatArray  # landing edge per cell (transform + descent from level 0)
    climb_j: float  # per level climbed vertically
    descend_j: float  # per level descended vertically
    q_j: float


def _context(grid: PlanningGrid, robot: RobotParams, weights: Weights) -> _Context:
    p = robot.planner
    f = fly_coefficients(robot.energy)
    levels = flight_levels(robot)
    # The fitness is pure energy, as the assembled plan's energy is (no distance weight).
    energy_robot = (
        robot
        if robot.planner.distance_weight_j_per_m == 0.0
        else robot.with_overrides("planner", distance_weight_j_per_m=0.0)
    )
    height = grid.base + p.clearance_m - grid.elev  # level 0 above the ground (NaN on nodata)
    transform = robot.energy.transform_energy_j
    r = r_layer(grid, weights)
    return _Context(
        grid=grid,
        robot=robot,
        table=grid.drive_table(energy_robot),
        levels=levels,
        r=r,
        usable=(grid.landable(robot) > 0) & np.isfinite(r),
        # Vertical flight edges: 3D length = |rise|.
        lift_j=transform + edge_energy(f, height, height),
        drop_j=transform + edge_energy(f, height, -height),
        climb_j=float(edge_energy(f, p.dz_m, p.dz_m)),
        descend_j=float(edge_energy(f, p.dz_m, -p.dz_m)),
        q_j=joules_per_soc(robot.energy),
    )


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


def _switches(nodes: IntArray, n: int, levels: int) -> list[_Switch]:
    fly = nodes >= n
    out: list[_Switch] = []
    for i in np.flatnonzero(fly[1:] != fly[:-1]).tolist():
        if fly[i + 1]:  # take-off: ground i -> flight i+1; climb while the column stays
            top = i + 1
            while top + 1 < len(nodes) and nodes[top + 1] == nodes[top] + 1:
                if (nodes[top] - n) % levels == levels - 1:
                    break
                top += 1
            out.append(_Switch("takeoff", i, top, int((nodes[top] - n) % levels)))
        else:  # landing: flight i -> ground i+1; the descent run ends at i
            top = i
            while top - 1 >= 0 and nodes[top - 1] == nodes[top] + 1:
                if (nodes[top] - n) % levels == levels - 1:
                    break
                top -= 1
            out.append(_Switch("landing", i + 1, top, int((nodes[top] - n) % levels)))
    return out


def _cumulative_energy(grid: PlanningGrid, robot: RobotParams, nodes: IntArray) -> FloatArray:
    rows, cols, z, fly, _ = node_positions(grid, robot, nodes)
    costs = edge_costs(grid, robot, rows, cols, z, fly)
    return np.concatenate([[0.0], np.cumsum(costs.energy_j)])


@dataclass(frozen=True, eq=False)
class _Problem:
    fitness: SwitchFitness
    ground_link: IntArray
    ground_source: int
    flight_link: IntArray
    flight_source: int
    expansions: int
    field_time_s: float


def _box(grid: PlanningGrid, row: int, col: int, radius: int) -> tuple[slice, slice]:
    return (
        slice(max(row - radius, 0), min(row + radius, grid.rows - 1) + 1),
        slice(max(col - radius, 0), min(col + radius, grid.cols - 1) + 1),
    )


def _problem(
    ctx: _Context,
    nodes: IntArray,
    switches: list[_Switch],
    j: int,
    alpha: float,
) -> _Problem:
    """Fields and fitness of switch ``j`` with every other switch where ``nodes`` has it."""
    t0 = time.perf_counter()
    grid, robot = ctx.grid, ctx.robot
    levels = ctx.levels
    opt = robot.optimiser
    sw = switches[j]
    cum = _cumulative_energy(grid, robot, nodes)
    cell0 = int(nodes[sw.ground])
    row0, col0 = divmod(cell0, grid.cols)
    radius = math.floor(opt.search_radius_m / grid.cell_size_m)
    rs, cs = _box(grid, row0, col0, radius)
    ground_targets = np.zeros((grid.rows, grid.cols), dtype=np.uint8)
    ground_targets[rs, cs] = 1
    flight_targets = np.zeros((grid.rows, grid.cols, levels), dtype=np.uint8)
    flight_targets[rs, cs, :] = 1
    max_exp = robot.planner.max_expansions
    p = robot.planner
    f = fly_coefficients(robot.energy)
    fargs = (grid.base, grid.rows, grid.cols, levels, grid.cell_size_m, p.clearance_m, p.dz_m)
    if sw.kind == "takeoff":
        anchor = switches[j - 1].ground if j > 0 else 0
        far = switches[j + 1]  # the landing of this flight
        ground_source = int(nodes[anchor])
        gdist, glink, gexp = ground_field(
            ctx.table, grid.rows, grid.cols, ground_source, False,
            ground_targets.ravel(), int(ground_targets.sum()), max_exp,
        )  # fmt: skip
        land_cell = int(nodes[far.ground])
        flight_source = land_cell * levels + far.level
        fdist, flink, fexp = flight_field(
            *fargs, f.per_m_j, f.up_per_m_j, flight_source,
            float(far.level * ctx.descend_j + ctx.drop_j[land_cell]), True,
            flight_targets.ravel(), int(flight_targets.sum()), max_exp,
        )  # fmt: skip
        fixed = float(cum[anchor] + cum[-1] - cum[far.ground])
        switch_j, level_j = ctx.lift_j, ctx.climb_j
        flight_energy0 = float(cum[far.ground] - cum[sw.ground])
    else:
        near = switches[j - 1]  # the take-off of this flight
        anchor = switches[j + 1].ground if j + 1 < len(switches) else len(nodes) - 1
        off_cell = int(nodes[near.ground])
        flight_source = off_cell * levels + near.level
        fdist, flink, fexp = flight_field(
            *fargs, f.per_m_j, f.up_per_m_j, flight_source,
            float(ctx.lift_j[off_cell] + near.level * ctx.climb_j), False,
            flight_targets.ravel(), int(flight_targets.sum()), max_exp,
        )  # fmt: skip
        ground_source = int(nodes[anchor])
        gdist, glink, gexp = ground_field(
            ctx.table, grid.rows, grid.cols, ground_source, True,
            ground_targets.ravel(), int(ground_targets.sum()), max_exp,
        )  # fmt: skip
        fixed = float(cum[near.ground] + cum[-1] - cum[anchor])
        switch_j, level_j = ctx.drop_j, ctx.descend_j
        flight_energy0 = float(cum[sw.ground] - cum[near.ground])
    soc_here = robot.battery.soc0 - float(cum[sw.ground]) / ctx.q_j
    alpha_eff = alpha * (1.0 + opt.alpha_soc_gain * max(soc_here - robot.battery.soc_reserve, 0.0))
    lower = np.array([cs.start, rs.start, 0.0])
    upper = np.array([cs.stop - 1, rs.stop - 1, levels - 1.0])
    initial = (row0, col0, sw.level)
    fitness = SwitchFitness(
        kind=sw.kind,
        cols=grid.cols,
        levels=levels,
        lower=lower,
        upper=upper,
        initial=initial,
        fixed_j=fixed,
        ground_j=gdist,
        flight_j=fdist,
        switch_j=switch_j,
        level_j=level_j,
        r=ctx.r,
        usable=ctx.usable,
        alpha=alpha_eff,
        flight_limit_j=max(p.soc_ref * ctx.q_j, flight_energy0),
        energy_limit_j=max((robot.battery.soc0 - robot.battery.soc_reserve) * ctx.q_j, cum[-1]),
        penalty_j=opt.penalty_j,
        radius_cells=float(radius),
        f_initial=0.0,
    )
    fitness = replace(fitness, f_initial=fitness.raw(*initial))
    if not math.isfinite(fitness.f_initial):
        raise PlanningError(
            f"the {sw.kind} at row {row0}, col {col0} is not connected to its neighbours "
            "in the planning graph (is the plan from this grid and robot?)"
        )
    return _Problem(
        fitness=fitness,
        ground_link=glink,
        ground_source=ground_source,
        flight_link=flink,
        flight_source=flight_source,
        expansions=int(gexp + fexp),
        field_time_s=time.perf_counter() - t0,
    )


def _splice(
    ctx: _Context,
    nodes: IntArray,
    switches: list[_Switch],
    j: int,
    problem: _Problem,
    chosen: tuple[int, int, int],
) -> IntArray:
    """``nodes`` with switch ``j`` moved to ``chosen`` along the problem's least-energy paths."""
    grid, levels, n = ctx.grid, ctx.levels, ctx.grid.n
    row, col, level = chosen
    cell = row * grid.cols + col
    sw = switches[j]
    if sw.kind == "takeoff":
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
    ctx = _context(grid, robot, w)
    initial_points = [(sp.initial_x, sp.initial_y, sp.initial_z) for sp in plan.switch_points]
    n_switches = len(_switches(nodes, grid.n, ctx.levels))
    if n_switches != len(plan.switch_points) or n_switches % 2:
        raise PlanningError("the plan's switch points do not match its path")
    records: list[dict[str, Any]] = []
    totals = {"evaluations": 0.0, "fitness_s": 0.0, "overhead_s": 0.0, "fields_s": 0.0}
    expansions = 0
    for j in range(n_switches):
        switches = _switches(nodes, grid.n, ctx.levels)
        problem = _problem(ctx, nodes, switches, j, alpha_v)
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
