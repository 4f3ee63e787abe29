"""The fitness of one switching point (paper "Modal Switching Point Optimization", SPEC 3.5):
its candidates, the cost fields that price them, and ``F = E + alpha_eff * R``.

``E`` is exact on the planner's graph and cheap: with the other switching points fixed, the path
through a take-off candidate ``T`` is "previous anchor -> T on the ground" + "T -> the landing
in the air", so one forward ground Dijkstra from the anchor and one reverse flight Dijkstra to
the landing (:mod:`agpipe.planning.search.fields`) give ``E`` for every candidate; an evaluation
is a few look-ups. A landing candidate uses a forward flight field from its take-off and a
reverse ground field to the next anchor (the next take-off or the goal). The fields are computed
once per switching point and stop as soon as every cell of the search box is settled.

A candidate is penalised (``F = F_initial + penalty_j * (1 + distance/radius)``, never better than
the initial point) when its cell is not landable (slope over ``landing_max_slope_deg``, nodata or
next to nodata), when the path through it does not exist (no drivable way, M-index), when its
flight uses more than ``max(soc_ref * Q, the initial flight's energy)`` (the paper's SOC rule), or
when the whole path would take the SOC below the reserve. The optimisation itself, one point at
a time along the plan, is :mod:`agpipe.planning.switching`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from agpipe.config import RobotParams
from agpipe.energy.model import edge_energy, fly_coefficients, joules_per_soc
from agpipe.errors import PlanningError
from agpipe.planning.graph import PlanningGrid, flight_levels, flight_params
from agpipe.planning.paths import edge_costs, node_positions
from agpipe.planning.search.fields import flight_field, ground_field
from agpipe.types import FloatArray, SwitchKind

__all__ = [
    "FitnessContext",
    "Switch",
    "SwitchFitness",
    "SwitchProblem",
    "Weights",
    "cumulative_energy",
    "fitness_context",
    "r_layer",
    "search_box",
    "switch_problem",
]

IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]
Weights = tuple[float, float, float]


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
class Switch:
    """A switch in a node path: ``ground`` index of its ground node, ``top`` index of the highest
    node of the vertical run in its column, ``level`` that node's level."""

    kind: SwitchKind
    ground: int
    top: int
    level: int


@dataclass(frozen=True, eq=False)
class FitnessContext:
    grid: PlanningGrid
    robot: RobotParams
    table: FloatArray
    least_edge_j: float  # of the table: > 0 runs its fields on the bucket queue
    levels: int
    r: FloatArray
    usable: BoolArray
    lift_j: FloatArray  # take-off edge per cell (transform + climb to level 0)
    drop_j: FloatArray  # landing edge per cell (transform + descent from level 0)
    climb_j: float  # per level climbed vertically
    descend_j: float  # per level descended vertically
    q_j: float


def fitness_context(grid: PlanningGrid, robot: RobotParams, weights: Weights) -> FitnessContext:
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
    return FitnessContext(
        grid=grid,
        robot=robot,
        table=grid.drive_table(energy_robot),
        least_edge_j=grid.least_drive_edge(energy_robot),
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


def cumulative_energy(grid: PlanningGrid, robot: RobotParams, nodes: IntArray) -> FloatArray:
    rows, cols, z, fly, _ = node_positions(grid, robot, nodes)
    costs = edge_costs(grid, robot, rows, cols, z, fly)
    return np.concatenate([[0.0], np.cumsum(costs.energy_j)])


@dataclass(frozen=True, eq=False)
class SwitchProblem:
    fitness: SwitchFitness
    ground_link: IntArray
    ground_source: int
    flight_link: IntArray
    flight_source: int
    expansions: int
    field_time_s: float


def search_box(grid: PlanningGrid, row: int, col: int, radius: int) -> tuple[slice, slice]:
    return (
        slice(max(row - radius, 0), min(row + radius, grid.rows - 1) + 1),
        slice(max(col - radius, 0), min(col + radius, grid.cols - 1) + 1),
    )


def switch_problem(
    ctx: FitnessContext,
    nodes: IntArray,
    switches: list[Switch],
    j: int,
    alpha: float,
) -> SwitchProblem:
    """Fields and fitness of switch ``j`` with every other switch where ``nodes`` has it."""
    t0 = time.perf_counter()
    grid, robot = ctx.grid, ctx.robot
    levels = ctx.levels
    opt = robot.optimiser
    sw = switches[j]
    cum = cumulative_energy(grid, robot, nodes)
    cell0 = int(nodes[sw.ground])
    row0, col0 = divmod(cell0, grid.cols)
    radius = math.floor(opt.search_radius_m / grid.cell_size_m)
    rs, cs = search_box(grid, row0, col0, radius)
    ground_targets = np.zeros((grid.rows, grid.cols), dtype=np.uint8)
    ground_targets[rs, cs] = 1
    flight_targets = np.zeros((grid.rows, grid.cols, levels), dtype=np.uint8)
    flight_targets[rs, cs, :] = 1
    max_exp = robot.planner.max_expansions
    p = robot.planner
    fp = flight_params(robot, grid.cell_size_m, trap=False, allow_drive=False)
    fargs = (grid.base, grid.rows, grid.cols, levels, grid.cell_size_m, fp)
    if sw.kind == SwitchKind.TAKEOFF:
        anchor = switches[j - 1].ground if j > 0 else 0
        far = switches[j + 1]  # the landing of this flight
        ground_source = int(nodes[anchor])
        gdist, glink, gexp = ground_field(
            ctx.table, grid.rows, grid.cols, ground_source, False,
            ground_targets.ravel(), int(ground_targets.sum()), max_exp, ctx.least_edge_j,
        )  # fmt: skip
        land_cell = int(nodes[far.ground])
        flight_source = land_cell * levels + far.level
        fdist, flink, fexp = flight_field(
            *fargs, flight_source,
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
            *fargs, flight_source,
            float(ctx.lift_j[off_cell] + near.level * ctx.climb_j), False,
            flight_targets.ravel(), int(flight_targets.sum()), max_exp,
        )  # fmt: skip
        ground_source = int(nodes[anchor])
        gdist, glink, gexp = ground_field(
            ctx.table, grid.rows, grid.cols, ground_source, True,
            ground_targets.ravel(), int(ground_targets.sum()), max_exp, ctx.least_edge_j,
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
    return SwitchProblem(
        fitness=fitness,
        ground_link=glink,
        ground_source=ground_source,
        flight_link=flink,
        flight_source=flight_source,
        expansions=int(gexp + fexp),
        field_time_s=time.perf_counter() - t0,
    )
