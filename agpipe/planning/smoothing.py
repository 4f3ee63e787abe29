"""Bezier smoothing of a plan, one mode segment at a time, re-checked on the DEM (SPEC 3.6).

A plan's path is split into its mode segments: runs of ground waypoints (driving) and runs of
flight waypoints, joined by the take-off and landing edges, which are kept as they are (so the
switching points do not move). Each run with at least three waypoints is replaced by the chain
of quadratic Bezier curves of its control polygon (the quadratic B-spline: straight from the
first point to the first edge midpoint, one Bezier ``(M_{i-1}, P_i, M_i)`` around every inner
vertex, straight to the last point), which keeps both end points, cuts every grid corner and
stays inside the triangles of consecutive waypoints. The curve is sampled at most
``spacing_cells`` cells apart, so consecutive waypoints never skip a cell.

The smoothed segment is accepted only if it passes the checks the planner applies, on the DEM
under it (bilinear elevation and gradients between cell centres):

* drive: every step's pitch ``atan(|dz|/l)``, its cross slope (roll) at the step's middle, its
  elevation step, and the heading change between steps within the M-index; no nodata under any
  point;
* flight: every point at least ``clearance_m`` above the flight base of its cell (the highest
  terrain of the 3x3 neighbourhood, the planner's level 0) and at most ``ceiling_agl_m`` above
  it. The levels follow the terrain cell by cell (a step floor), so a curve through level-0
  waypoints cuts below the next cell's floor wherever the terrain rises: the curve is lifted
  to the floor there (the lift is climbing energy, which the energy check below weighs);
* energy: a smoothed piece must not cost more than ``1 + max_energy_increase`` times the
  original waypoints it replaces (the default 0 keeps smoothing from undoing the planner's
  energy optimisation).

A rejected run is bisected at its middle waypoint and each half tried again (``max_depth``
times); what still fails keeps the original waypoints. Energy of a smoothed step: driving,
``per_m*L + up*max(dz,0) + down*max(-dz,0)`` plus the run's standby energy spread by length
(standby is per grid move in the paper's model, so a run keeps ``moves * step_j`` scaled by its
length ratio); flying, ``per_m*L + up*max(dz,0)``. Energy before and after are reported in
``Plan.metadata["smoothing"]`` and ``Plan.stats.extra``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from agpipe.config import RobotParams
from agpipe.energy.model import drive_coefficients, edge_energy, fly_coefficients, joules_per_soc
from agpipe.planning.graph import PlanningGrid, flight_levels
from agpipe.planning.paths import reserve_status
from agpipe.planning.search.edges import mindex_ok
from agpipe.terrain.grid import fractional_rowcol, rowcol
from agpipe.types import FloatArray, Plan, PlanStats, Waypoints

__all__ = ["SmoothingParams", "bezier_chain", "smooth_plan"]

BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class SmoothingParams:
    """``spacing_cells``: largest distance between smoothed waypoints, in cells (<= 1 keeps the
    path continuous cell by cell); ``max_depth``: bisections of a rejected segment;
    ``max_energy_increase``: accepted energy increase of a smoothed piece (fraction)."""

    spacing_cells: float = 0.5
    max_depth: int = 4
    max_energy_increase: float = 0.0


def bezier_chain(points: FloatArray, spacing: float) -> FloatArray:
    """The quadratic Bezier chain of the polygon ``points`` (shape ``(m, d)``, m >= 3), sampled
    at most ``spacing`` apart (same units), first and last point kept exactly."""
    p = np.asarray(points, dtype=np.float64)
    mid = 0.5 * (p[1:] + p[:-1])
    pieces: list[FloatArray] = []
    # (start, control, end) per piece; the straight end pieces have the control at a midpoint.
    triples = [(p[0], 0.5 * (p[0] + mid[0]), mid[0])]
    triples += [(mid[i - 1], p[i], mid[i]) for i in range(1, len(p) - 1)]
    triples.append((mid[-1], 0.5 * (mid[-1] + p[-1]), p[-1]))
    for k, (a, c, b) in enumerate(triples):
        length = float(np.linalg.norm(c - a) + np.linalg.norm(b - c))
        steps = max(1, math.ceil(length / spacing))
        t = np.linspace(0.0, 1.0, steps + 1)[(1 if k else 0) :, None]
        pieces.append((1 - t) ** 2 * a + 2 * (1 - t) * t * c + t**2 * b)
    return np.concatenate(pieces)


def _bilinear(grid: PlanningGrid, layer: FloatArray, xs: FloatArray, ys: FloatArray) -> FloatArray:
    """``layer`` (``[row, col]``) interpolated between cell centres at world points; NaN where a
    corner is nodata. Points beyond the outer centres use the edge cells."""
    rows_f, cols_f = fractional_rowcol(grid.terrain.grid, xs, ys)
    rr = np.clip(rows_f - 0.5, 0.0, grid.rows - 1.0)
    cc = np.clip(cols_f - 0.5, 0.0, grid.cols - 1.0)
    r0 = np.minimum(np.floor(rr).astype(np.int64), max(grid.rows - 2, 0))
    c0 = np.minimum(np.floor(cc).astype(np.int64), max(grid.cols - 2, 0))
    r1 = np.minimum(r0 + 1, grid.rows - 1)
    c1 = np.minimum(c0 + 1, grid.cols - 1)
    fr, fc = rr - r0, cc - c0
    out = (
        layer[r0, c0] * (1 - fr) * (1 - fc)
        + layer[r0, c1] * (1 - fr) * fc
        + layer[r1, c0] * fr * (1 - fc)
        + layer[r1, c1] * fr * fc
    )
    return np.asarray(out, dtype=np.float64)


@dataclass(frozen=True)
class _Piece:
    """Waypoints replacing original indices ``start..end`` (both kept), with per-step costs."""

    start: int
    end: int
    xyz: FloatArray  # (m, 3), first and last equal to the original points
    energy_j: FloatArray  # (m-1,)
    time_s: FloatArray  # (m-1,)


def _drive_piece(
    grid: PlanningGrid, robot: RobotParams, wp: Waypoints, a: int, b: int, spacing: float
) -> _Piece | None:
    """The smoothed drive run ``a..b``, or None when it breaks the M-index or crosses nodata."""
    ctrl = np.column_stack([wp.x[a : b + 1], wp.y[a : b + 1]])
    xy2 = bezier_chain(ctrl, spacing)
    xs, ys = xy2[:, 0], xy2[:, 1]
    z = _bilinear(grid, grid.terrain.elevation_m, xs, ys)
    z[0], z[-1] = wp.z[a], wp.z[b]  # the run's ends stay on their cell centres exactly
    if not np.isfinite(z).all():
        return None
    dx, dy, dz = np.diff(xs), np.diff(ys), np.diff(z)
    lxy = np.hypot(dx, dy)
    if (lxy <= 0).any():
        return None
    lim = robot.limits
    mx, my = 0.5 * (xs[1:] + xs[:-1]), 0.5 * (ys[1:] + ys[:-1])
    gxm = _bilinear(grid, grid.layers.gx, mx, my)
    gym = _bilinear(grid, grid.layers.gy, mx, my)
    roll = np.abs(gxm * (dy / lxy) - gym * (dx / lxy))
    ok = mindex_ok(
        lxy,
        dz,
        roll,
        tan_pitch=math.tan(math.radians(lim.max_pitch_deg)),
        tan_roll=math.tan(math.radians(lim.max_roll_deg)),
        max_step_m=lim.max_step_m,
        step_span_m=lim.step_span_m,
    )
    if not ok.all():
        return None
    if not _turns_ok(dx, dy, lim.max_turn_deg):
        return None
    e = robot.energy
    c = drive_coefficients(e)
    length = np.hypot(lxy, dz)
    moves = b - a
    orig_lxy = float(np.hypot(np.diff(wp.x[a : b + 1]), np.diff(wp.y[a : b + 1])).sum())
    # The run's per-move standby, spread over the curve's pieces by length.
    energy = edge_energy(c, length, dz, steps=moves * lxy / orig_lxy)
    xyz = np.column_stack([xs, ys, z])
    return _Piece(a, b, xyz, energy, length / e.v_drive_mps)


def _turns_ok(dx: FloatArray, dy: FloatArray, max_turn_deg: float) -> bool:
    if max_turn_deg >= 180.0 or len(dx) < 2:
        return True
    dot = dx[1:] * dx[:-1] + dy[1:] * dy[:-1]
    lens = np.hypot(dx[1:], dy[1:]) * np.hypot(dx[:-1], dy[:-1])
    return bool((dot >= math.cos(math.radians(max_turn_deg)) * lens - 1e-9).all())


def _flight_piece(
    grid: PlanningGrid, robot: RobotParams, wp: Waypoints, a: int, b: int, spacing: float
) -> _Piece | None:
    """The smoothed flight run ``a..b``, lifted to the clearance where it would dip below it;
    None when a point would pass the ceiling of its cell or leave the grid."""
    ctrl = np.column_stack([wp.x[a : b + 1], wp.y[a : b + 1], wp.z[a : b + 1]])
    pts = bezier_chain(ctrl, spacing)
    rows, cols = rowcol(grid.terrain.grid, pts[:, 0], pts[:, 1])
    inside = (rows >= 0) & (rows < grid.rows) & (cols >= 0) & (cols < grid.cols)
    if not inside.all():
        return None
    base = grid.layers.flight_base_m[rows, cols]
    p = robot.planner
    # The planner's levels follow the terrain cell by cell (a step floor), so a curve through
    # them cuts below the next level wherever the terrain rises; lift it there to the floor.
    pts[:, 2] = np.maximum(pts[:, 2], base + p.clearance_m)
    if (pts[:, 2] > base + p.ceiling_agl_m + 1e-9).any():
        return None
    d = np.diff(pts, axis=0)
    length = np.sqrt((d**2).sum(axis=1))
    energy = edge_energy(fly_coefficients(robot.energy), length, d[:, 2])
    return _Piece(a, b, pts, energy, length / robot.energy.v_fly_mps)


def _runs(wp: Waypoints) -> list[tuple[bool, int, int]]:
    """``(fly, start, end)`` of each maximal run of ground or flight waypoints."""
    air = wp.level >= 0
    cuts = np.flatnonzero(air[1:] != air[:-1]) + 1
    starts = np.concatenate([[0], cuts])
    ends = np.concatenate([cuts - 1, [len(wp) - 1]])
    return [(bool(air[s]), int(s), int(e)) for s, e in zip(starts, ends, strict=True)]


def _smooth_run(
    grid: PlanningGrid,
    robot: RobotParams,
    wp: Waypoints,
    fly: bool,
    a: int,
    b: int,
    prm: SmoothingParams,
    depth: int,
) -> list[_Piece]:
    """Accepted smoothed pieces covering parts of ``a..b`` (bisecting rejected ones)."""
    if b - a < 2:
        return []
    make = _flight_piece if fly else _drive_piece
    piece = make(grid, robot, wp, a, b, prm.spacing_cells * grid.cell_size_m)
    original_j = float(wp.energy_j[b] - wp.energy_j[a])
    if piece is not None and piece.energy_j.sum() <= original_j * (1 + prm.max_energy_increase):
        return [piece]
    if depth <= 0:
        return []
    m = (a + b) // 2
    return _smooth_run(grid, robot, wp, fly, a, m, prm, depth - 1) + _smooth_run(
        grid, robot, wp, fly, m, b, prm, depth - 1
    )


def smooth_plan(
    grid: PlanningGrid, robot: RobotParams, plan: Plan, params: SmoothingParams | None = None
) -> Plan:
    """The plan with each mode segment Bezier-smoothed where that stays feasible.

    Waypoints keep their time, cumulative energy and SOC consistent (re-derived), each point's
    containing cell (``row``/``col``) and, in flight, the highest level at or below it
    (``level``, -1 on the ground). A plan without waypoints is returned unchanged.
    """
    wp = plan.waypoints
    if wp is None or len(wp) < 3:
        return plan
    prm = params or SmoothingParams()
    step_e = np.diff(wp.energy_j)
    step_t = np.diff(wp.t_s)
    pieces: list[_Piece] = []
    segments: list[dict[str, Any]] = []
    for fly, a, b in _runs(wp):
        got = _smooth_run(grid, robot, wp, fly, a, b, prm, prm.max_depth)
        pieces.extend(got)
        if b - a >= 2:
            smoothed = int(sum(pc.end - pc.start for pc in got))
            segments.append(
                {
                    "mode": "fly" if fly else "drive",
                    "start": a,
                    "end": b,
                    "smoothed_moves": smoothed,
                    "accepted": smoothed == b - a,
                }
            )
    by_start = {pc.start: pc for pc in pieces}
    xyz = [np.array([[wp.x[0], wp.y[0], wp.z[0]]])]
    fly_flags = [wp.fly[:1]]
    energy_steps: list[FloatArray] = []
    time_steps: list[FloatArray] = []
    i = 0
    last = len(wp) - 1
    while i < last:
        pc = by_start.get(i)
        if pc is not None:
            xyz.append(pc.xyz[1:])
            energy_steps.append(pc.energy_j)
            time_steps.append(pc.time_s)
            fly_flags.append(np.full(len(pc.xyz) - 1, bool(wp.level[i] >= 0)))
            i = pc.end
            continue
        xyz.append(np.array([[wp.x[i + 1], wp.y[i + 1], wp.z[i + 1]]]))
        energy_steps.append(step_e[i : i + 1])
        time_steps.append(step_t[i : i + 1])
        fly_flags.append(wp.fly[i + 1 : i + 2])
        i += 1
    pts = np.concatenate(xyz)
    energy = np.concatenate([[0.0], np.cumsum(np.concatenate(energy_steps))])
    t = np.concatenate([[0.0], np.cumsum(np.concatenate(time_steps))])
    flags = np.concatenate(fly_flags).astype(bool)
    new_wp = _waypoints(grid, robot, pts, flags, energy, t, _on_ground(wp, pieces, len(pts)))
    status, reason = reserve_status(robot, t, new_wp.x, new_wp.y, energy, new_wp.soc)
    dxy = np.hypot(np.diff(new_wp.x), np.diff(new_wp.y))
    drive_step = (new_wp.level[1:] < 0) & (new_wp.level[:-1] < 0)
    before, after = float(plan.energy_j), float(energy[-1])
    accepted = sum(1 for s in segments if s["accepted"])
    extra = dict(plan.stats.extra)
    extra.update(
        smoothing_energy_before_j=before,
        smoothing_energy_after_j=after,
        smoothing_segments=float(len(segments)),
        smoothing_segments_accepted=float(accepted),
    )
    stats = PlanStats(
        expansions=plan.stats.expansions,
        phase_times_s=plan.stats.phase_times_s,
        n_phases=plan.stats.n_phases,
        extra=tuple(sorted(extra.items())),
    )
    metadata = {
        **plan.metadata,
        "smoothing": {
            "energy_before_j": before,
            "energy_after_j": after,
            "spacing_cells": prm.spacing_cells,
            "segments": segments,
        },
    }
    return replace(
        plan,
        status=status if plan.ok else plan.status,
        reason=reason if plan.ok else plan.reason,
        waypoints=new_wp,
        stats=stats,
        energy_j=after,
        duration_s=float(t[-1]),
        drive_distance_m=float(dxy[drive_step].sum()),
        fly_distance_m=float(dxy[~drive_step].sum()),
        soc_final=float(new_wp.soc[-1]),
        soc_min=float(new_wp.soc.min()),
        metadata=metadata,
    )


def _on_ground(wp: Waypoints, pieces: list[_Piece], n_out: int) -> BoolArray:
    """Whether each output waypoint is on the ground (same walk as :func:`smooth_plan`)."""
    by_start = {pc.start: pc for pc in pieces}
    out = [bool(wp.level[0] < 0)]
    i = 0
    while i < len(wp) - 1:
        pc = by_start.get(i)
        if pc is not None:
            out.extend([bool(wp.level[i] < 0)] * (len(pc.xyz) - 1))
            i = pc.end
            continue
        out.append(bool(wp.level[i + 1] < 0))
        i += 1
    if len(out) != n_out:
        raise RuntimeError("smoothing walk out of step")  # a bug, not bad input
    return np.asarray(out, dtype=bool)


def _waypoints(
    grid: PlanningGrid,
    robot: RobotParams,
    pts: FloatArray,
    fly: BoolArray,
    energy: FloatArray,
    t: FloatArray,
    ground: BoolArray,
) -> Waypoints:
    rows, cols = rowcol(grid.terrain.grid, pts[:, 0], pts[:, 1])
    rows = np.clip(rows, 0, grid.rows - 1)
    cols = np.clip(cols, 0, grid.cols - 1)
    p = robot.planner
    above = pts[:, 2] - grid.layers.flight_base_m[rows, cols] - p.clearance_m
    level = np.clip(np.floor(above / p.dz_m + 1e-9), 0, flight_levels(robot) - 1).astype(np.int64)
    level = np.where(ground, -1, level)
    q = joules_per_soc(robot.energy)
    return Waypoints(
        x=pts[:, 0].copy(),
        y=pts[:, 1].copy(),
        z=pts[:, 2].copy(),
        fly=fly,
        t_s=t,
        energy_j=energy,
        soc=robot.battery.soc0 - energy / q,
        row=rows.astype(np.int64),
        col=cols.astype(np.int64),
        level=level,
    )
