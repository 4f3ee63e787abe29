"""From a node path of the layered graph to a time-parametrised, costed :class:`Plan`.

The energy of every edge is recomputed here with :func:`agpipe.energy.model.edge_energy`, the
formula the drive-edge table and the kernels' affine coefficients come from, so the
waypoints' cumulative energy is the search cost (without the optional distance weight), and the
summary energy is by construction the sum along the waypoints.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from agpipe.config import RobotParams
from agpipe.energy.model import (
    drive_coefficients,
    edge_energy,
    fly_coefficients,
    joules_per_soc,
)
from agpipe.planning.graph import PlanningGrid, flight_levels
from agpipe.terrain.grid import xy
from agpipe.types import FloatArray, Plan, PlanStats, PlanStatus, SwitchKind, SwitchPoint, Waypoints

__all__ = [
    "EdgeCosts",
    "assemble_plan",
    "edge_costs",
    "failed_plan",
    "node_positions",
    "reserve_status",
]

IntArray = npt.NDArray[np.int64]


def node_positions(
    grid: PlanningGrid, robot: RobotParams, nodes: IntArray
) -> tuple[IntArray, IntArray, FloatArray, npt.NDArray[np.bool_], IntArray]:
    """Rows, cols, absolute z (m), fly flag and level (-1 on the ground) of layered nodes."""
    n = grid.n
    levels = flight_levels(robot)
    fly = nodes >= n
    cell = np.where(fly, (nodes - n) // levels, nodes)
    level = np.where(fly, (nodes - n) % levels, -1)
    rows = cell // grid.cols
    cols = cell % grid.cols
    p = robot.planner
    z = np.where(
        fly, grid.base[cell] + p.clearance_m + np.maximum(level, 0) * p.dz_m, grid.elev[cell]
    )
    return rows, cols, z, fly, level


class EdgeCosts:
    """Per-edge energy (J), time (s), horizontal length (m) and kind of a node path."""

    DRIVE = 0
    TAKEOFF = 1
    FLY = 2
    LANDING = 3

    def __init__(self, energy_j: FloatArray, time_s: FloatArray, lxy_m: FloatArray, kind: IntArray):
        self.energy_j = energy_j
        self.time_s = time_s
        self.lxy_m = lxy_m
        self.kind = kind


def edge_costs(
    grid: PlanningGrid,
    robot: RobotParams,
    rows: IntArray,
    cols: IntArray,
    z: FloatArray,
    fly: npt.NDArray[np.bool_],
) -> EdgeCosts:
    """Energy and time of each edge between consecutive nodes (vectorised kernel formulas)."""
    e = robot.energy
    cell = grid.cell_size_m
    dr = np.diff(rows).astype(np.float64)
    dc = np.diff(cols).astype(np.float64)
    lxy = cell * np.hypot(dr, dc)
    dz = np.diff(z)
    length = np.hypot(lxy, dz)
    a, b = fly[:-1], fly[1:]
    kind = np.full(dz.shape, EdgeCosts.FLY, dtype=np.int64)
    kind[~a & ~b] = EdgeCosts.DRIVE
    kind[~a & b] = EdgeCosts.TAKEOFF
    kind[a & ~b] = EdgeCosts.LANDING
    d = drive_coefficients(e)
    f = fly_coefficients(e)
    drive_e = edge_energy(d, length, dz)
    fly_e = edge_energy(f, length, dz)
    energy = np.where(kind == EdgeCosts.DRIVE, drive_e, fly_e)
    switching = (kind == EdgeCosts.TAKEOFF) | (kind == EdgeCosts.LANDING)
    energy = energy + np.where(switching, e.transform_energy_j, 0.0)
    time = np.where(kind == EdgeCosts.DRIVE, length / e.v_drive_mps, length / e.v_fly_mps)
    time = time + np.where(switching, e.transform_time_s, 0.0)
    return EdgeCosts(energy, time, lxy, kind)


def reserve_status(
    robot: RobotParams,
    t_s: FloatArray,
    xs: FloatArray,
    ys: FloatArray,
    energy_j: FloatArray,
    soc: FloatArray,
) -> tuple[PlanStatus, str]:
    """``ok``, or ``infeasible`` with the reason when the SOC falls below the battery reserve
    (shared by every function that builds a plan's waypoints)."""
    if not float(soc.min()) < robot.battery.soc_reserve:  # NaN (no energy) is not a failure
        return PlanStatus.OK, ""
    q = joules_per_soc(robot.energy)
    at = int(np.argmax(soc < robot.battery.soc_reserve))
    return PlanStatus.INFEASIBLE, (
        f"SOC falls below the reserve {robot.battery.soc_reserve:.2f} at t={t_s[at]:.0f} s "
        f"(x={xs[at]:.1f}, y={ys[at]:.1f}); the plan needs {energy_j[-1] / q:.2f} of the battery "
        f"from SOC {robot.battery.soc0:.2f}"
    )


def failed_plan(
    planner: str,
    reason: str,
    *,
    status: PlanStatus = PlanStatus.INFEASIBLE,
    stats: PlanStats | None = None,
    metadata: dict[str, Any] | None = None,
) -> Plan:
    return Plan(
        status=status,
        planner=planner,
        reason=reason,
        stats=stats or PlanStats(),
        metadata=dict(metadata or {}),
    )


def assemble_plan(
    grid: PlanningGrid,
    robot: RobotParams,
    nodes: IntArray,
    *,
    planner: str,
    stats: PlanStats,
    initial_switches: Sequence[tuple[float, float, float]] | None = None,
    metadata: dict[str, Any] | None = None,
) -> Plan:
    """Build the :class:`Plan` of a complete node path from start to goal.

    ``initial_switches`` optionally gives, per switch in path order, the point the searches found
    before switching-point optimisation. The plan is ``infeasible`` when the SOC along it falls
    below the battery reserve (the reason says where).
    """
    rows, cols, z, fly, level = node_positions(grid, robot, nodes)
    xs, ys = xy(grid.terrain.grid, rows, cols)
    xs = np.asarray(xs, dtype=np.float64)
    ys = np.asarray(ys, dtype=np.float64)
    if len(nodes) > 1:
        costs = edge_costs(grid, robot, rows, cols, z, fly)
        energy = np.concatenate([[0.0], np.cumsum(costs.energy_j)])
        t = np.concatenate([[0.0], np.cumsum(costs.time_s)])
        wp_fly = np.concatenate([[costs.kind[0] != EdgeCosts.DRIVE], costs.kind != EdgeCosts.DRIVE])
        drive_m = float(costs.lxy_m[costs.kind == EdgeCosts.DRIVE].sum())
        fly_m = float(costs.lxy_m[costs.kind != EdgeCosts.DRIVE].sum())
        kinds = costs.kind
    else:
        energy = np.zeros(1)
        t = np.zeros(1)
        wp_fly = np.zeros(1, dtype=bool)
        drive_m = fly_m = 0.0
        kinds = np.zeros(0, dtype=np.int64)
    q = joules_per_soc(robot.energy)
    soc = robot.battery.soc0 - energy / q
    # Ground elevation under each switch: the ground node of the take-off / landing edge.
    switches: list[SwitchPoint] = []
    initial = list(initial_switches or [])
    for idx, kind in enumerate(kinds):
        if kind not in (EdgeCosts.TAKEOFF, EdgeCosts.LANDING):
            continue
        g = idx if kind == EdgeCosts.TAKEOFF else idx + 1
        name = SwitchKind.TAKEOFF if kind == EdgeCosts.TAKEOFF else SwitchKind.LANDING
        pt = (float(xs[g]), float(ys[g]), float(z[g]))
        ini = initial[len(switches)] if len(switches) < len(initial) else pt
        switches.append(SwitchPoint(name, *pt, *ini))
    waypoints = Waypoints(
        x=xs,
        y=ys,
        z=np.asarray(z, dtype=np.float64),
        fly=np.asarray(wp_fly, dtype=bool),
        t_s=t,
        energy_j=energy,
        soc=soc,
        row=rows.astype(np.int64),
        col=cols.astype(np.int64),
        level=level.astype(np.int64),
    )
    soc_min = float(soc.min())
    status, reason = reserve_status(robot, t, xs, ys, energy, soc)
    return Plan(
        status=status,
        planner=planner,
        reason=reason,
        waypoints=waypoints,
        switch_points=tuple(switches),
        stats=stats,
        energy_j=float(energy[-1]),
        duration_s=float(t[-1]),
        drive_distance_m=drive_m,
        fly_distance_m=fly_m,
        soc_final=float(soc[-1]),
        soc_min=soc_min if math.isfinite(soc_min) else float("nan"),
        metadata=dict(metadata or {}),
    )
