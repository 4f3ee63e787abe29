"""A plan as a playback timeline: samples at a fixed rate along the planned path (pure numpy).

A plan's waypoints are one per grid cell (or per smoothed point, where smoothing ran: the
waypoints *are* the smoothed path then), so on a DEM with 30-80 m cells a driving robot's
waypoints are tens of seconds apart. The viewers get samples at ``rate_hz`` instead
(:data:`DEFAULT_RATE_HZ`, 10 Hz): position interpolated along the path at the planned speeds
(each edge takes its planned time), mode and power of the edge being travelled, energy and SOC
linear in time along each edge (the planner's own model: constant power per edge), so all
series are continuous in playback.

Take-off and landing are drawn as the robot does them. A take-off edge (the first flown edge
after driving, or of the plan) first waits on the ground for the fold, then climbs vertically
to its flight height, then flies level to the edge's end; a landing edge (the last flown edge
before driving, or of the plan, going down) flies level to above its end, descends vertically,
then waits on the ground for the unfold. The fold time is not in the waypoint table: it is the
edge's time minus its length at the plan's flight speed (the median speed of its level or
climbing flight edges); a plan without such an edge gets no wait. Energy and SOC stay linear
in time over the whole edge (the planner charges the fold to the edge).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

from agpipe.errors import ConfigError
from agpipe.ranges import RATE_HZ
from agpipe.types import FloatArray, SwitchPoint

__all__ = [
    "DEFAULT_RATE_HZ",
    "PathDrawing",
    "PathLine",
    "PlanTrack",
    "TimedPath",
    "Track",
    "check_rate",
    "path_knots",
    "plan_drawing",
    "plan_line",
    "plan_track",
]

DEFAULT_RATE_HZ = 10.0
"""Playback rate (samples per second) of the plan and run timelines in the viewer files."""

MAX_RATE_HZ = RATE_HZ.high


def check_rate(rate_hz: float) -> float:
    """``rate_hz`` if it is a usable playback rate (0 < rate <= 1000 Hz), else ConfigError."""
    if not (math.isfinite(rate_hz) and 0.0 < rate_hz <= MAX_RATE_HZ):
        raise ConfigError(f"--rate {rate_hz!r}: expected a rate in Hz above 0 and at most 1000")
    return float(rate_hz)


class TimedPath(Protocol):
    """A path with times and battery series, one entry per point: a :class:`Track`,
    :class:`~agpipe.types.Waypoints` or a compare PlannedPath. ``t_s`` seconds from the start,
    ``x``/``y``/``z`` metres, ``fly`` the mode of each point, ``soc`` in [0, 1], ``energy_j``
    cumulative joules."""

    @property
    def t_s(self) -> FloatArray: ...
    @property
    def x(self) -> FloatArray: ...
    @property
    def y(self) -> FloatArray: ...
    @property
    def z(self) -> FloatArray: ...
    @property
    def fly(self) -> npt.NDArray[np.bool_]: ...
    @property
    def soc(self) -> FloatArray: ...
    @property
    def energy_j(self) -> FloatArray: ...


@dataclass(frozen=True, eq=False)
class Track:
    """A robot path sampled in time, the record the viewer writers draw: ``t_s`` seconds from
    the start, ``x``/``y`` metres (the holder says in which frame), ``z`` absolute metres,
    ``fly`` the mode of each sample, ``soc`` in [0, 1], ``energy_j`` cumulative joules."""

    t_s: FloatArray
    x: FloatArray
    y: FloatArray
    z: FloatArray
    fly: npt.NDArray[np.bool_]
    soc: FloatArray
    energy_j: FloatArray

    def __len__(self) -> int:
        return int(self.t_s.shape[0])


@dataclass(frozen=True, eq=False)
class PlanTrack(Track):
    """A plan's timeline (:func:`plan_track`): a :class:`Track` in the plan CRS whose ``fly``
    is the mode of the edge being travelled, plus ``power_w`` that edge's power (W) and, for a
    plan with a band, ``soc_p05``/``soc_p95`` the SOC's 5 % and 95 % quantiles (None without;
    ``agpipe.energy.band``)."""

    power_w: FloatArray
    soc_p05: FloatArray | None = None
    soc_p95: FloatArray | None = None


PathLine = tuple[FloatArray, FloatArray, FloatArray, npt.NDArray[np.bool_]]
"""A path's shape as drawn: x, y (CRS, m), z (m) and the mode of each corner."""


def plan_line(path: TimedPath) -> PathLine:
    """The corners of a plan's path as drawn: each waypoint, plus the top of a vertical
    take-off or landing (see the module docstring)."""
    _, knots, fly = path_knots(path.t_s, path.x, path.y, path.z, path.fly)
    return knots[:, 0].copy(), knots[:, 1].copy(), knots[:, 2].copy(), fly


def _fold_time_s(length: FloatArray, dt: FloatArray, edge_fly: npt.NDArray[np.bool_]) -> FloatArray:
    """Per edge, the time a take-off/landing edge spends folding (s): its time minus its
    length at the plan's flight speed; 0 for other edges or without a level flight edge."""
    level = edge_fly & (length > 0.0) & (dt > 0.0)
    switching = np.zeros(len(dt), dtype=bool)
    n = len(dt)
    for e in np.flatnonzero(edge_fly):
        before = e > 0 and edge_fly[e - 1]
        after = e < n - 1 and edge_fly[e + 1]
        switching[e] = not (before and after)
    plain = level & ~switching
    if not np.any(plain):
        return np.zeros(n)
    v = float(np.median(length[plain] / dt[plain]))
    fold = np.where(switching & (dt > 0.0), dt - length / v, 0.0)
    return np.clip(fold, 0.0, dt)


def path_knots(
    t_s: FloatArray,
    x: FloatArray,
    y: FloatArray,
    z: FloatArray,
    fly: npt.NDArray[np.bool_],
) -> tuple[FloatArray, FloatArray, npt.NDArray[np.bool_]]:
    """The corners of the path as drawn: times (s, strictly increasing), points ``(n, 3)``
    and the mode of the segment that arrives at each (see the module docstring)."""
    pts = np.column_stack([x, y, z]).astype(np.float64)
    dt = np.diff(t_s)
    d = np.diff(pts, axis=0)
    lxy = np.hypot(d[:, 0], d[:, 1])
    length = np.hypot(lxy, d[:, 2])
    edge_fly = np.asarray(fly[1:], dtype=bool)
    fold = _fold_time_s(length, dt, edge_fly)
    n = len(dt)
    times: list[float] = [float(t_s[0])]
    knots: list[FloatArray] = [pts[0]]
    modes: list[bool] = [bool(fly[0])]
    for e in range(n):
        t0, t1, p0, p1, f = float(t_s[e]), float(t_s[e + 1]), pts[e], pts[e + 1], bool(edge_fly[e])
        takeoff = f and (e == 0 or not edge_fly[e - 1]) and d[e, 2] > 0.0
        landing = f and (e == n - 1 or not edge_fly[e + 1]) and d[e, 2] < 0.0 and not takeoff
        inner: list[tuple[float, FloatArray]] = []
        if takeoff or landing:
            motion = (t1 - t0) - float(fold[e])
            vertical = abs(float(d[e, 2]))
            share = vertical / (vertical + float(lxy[e])) if vertical + lxy[e] > 0 else 1.0
            if takeoff:
                up = np.array([p0[0], p0[1], p1[2]])
                inner = [(t0 + float(fold[e]), p0), (t0 + float(fold[e]) + motion * share, up)]
            else:
                above = np.array([p1[0], p1[1], p0[2]])
                inner = [(t0 + motion * (1.0 - share), above), (t0 + motion, p1)]
        for tk, pk in [*inner, (t1, p1)]:
            if tk > times[-1]:
                times.append(tk)
                knots.append(pk)
                modes.append(f)
            else:  # a zero-length step in time: the later point wins
                knots[-1] = pk
    return np.asarray(times, np.float64), np.asarray(knots, np.float64), np.asarray(modes, bool)


def plan_track(path: TimedPath, rate_hz: float = DEFAULT_RATE_HZ) -> PlanTrack:
    """The plan's waypoints ``path`` (one entry each, edge ``i-1 -> i`` in mode ``fly[i]``)
    sampled every ``1 / rate_hz`` s from 0 to the plan's end (the end included); see the module
    docstring. A plan of one waypoint gives that one sample."""
    rate = check_rate(rate_hz)
    t = np.asarray(path.t_s, np.float64)
    xa, ya, za = (np.asarray(a, np.float64) for a in (path.x, path.y, path.z))
    f = np.asarray(path.fly, dtype=bool)
    s = np.asarray(path.soc, np.float64)
    e = np.asarray(path.energy_j, np.float64)
    band = [_series(path, "soc_p05"), _series(path, "soc_p95")]  # Waypoints' band, if any
    if len(t) < 2 or not t[-1] > t[0]:
        zero = np.zeros(min(len(t), 1))
        lo, hi = (None if b is None else b[:1] for b in band)
        return PlanTrack(t[:1], xa[:1], ya[:1], za[:1], f[:1], s[:1], e[:1], zero, lo, hi)
    kt, kp, kf = path_knots(t, xa, ya, za, f)
    n = math.floor((t[-1] - t[0]) * rate + 1e-9)
    grid = t[0] + np.arange(n + 1, dtype=np.float64) / rate
    if grid[-1] < t[-1] - 1e-9:
        grid = np.append(grid, t[-1])
    seg = np.clip(np.searchsorted(kt, grid, side="right") - 1, 0, len(kt) - 2)
    dt = np.diff(t)
    power = np.divide(np.diff(e), dt, out=np.zeros(len(dt)), where=dt > 0.0)
    edge = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, len(dt) - 1)
    return PlanTrack(
        t_s=grid,
        x=np.interp(grid, kt, kp[:, 0]),
        y=np.interp(grid, kt, kp[:, 1]),
        z=np.interp(grid, kt, kp[:, 2]),
        fly=kf[seg + 1],
        soc=np.interp(grid, t, s),
        energy_j=np.interp(grid, t, e),
        power_w=np.asarray(power[edge], np.float64),
        soc_p05=None if band[0] is None else np.interp(grid, t, band[0]),
        soc_p95=None if band[1] is None else np.interp(grid, t, band[1]),
    )


def _series(path: TimedPath, name: str) -> FloatArray | None:
    """An optional per-point series of ``path`` (e.g. the band of Waypoints), or None."""
    values = getattr(path, name, None)
    return None if values is None else np.asarray(values, np.float64)


@dataclass(frozen=True, eq=False)
class PathDrawing:
    """One path as both viewer writers draw it (:func:`agpipe.outputs.foxglove.add_path_channels`,
    :func:`agpipe.outputs.rerun.log_path_entities`).

    ``samples`` the robot's timeline (``x``/``y`` metres in the terrain CRS), ``marker_size_m``
    the diameter of the switch-point markers and the robot (m), ``switch_points`` the take-offs
    and landings to mark, ``power_w`` watts per sample (None: no power series) and ``line`` the
    path's shape as drawn (None: the samples).
    """

    samples: TimedPath
    marker_size_m: float
    switch_points: Sequence[SwitchPoint] = ()
    power_w: FloatArray | None = None
    line: PathLine | None = None


def plan_drawing(
    path: TimedPath,
    switch_points: Sequence[SwitchPoint],
    marker_size_m: float,
    rate_hz: float = DEFAULT_RATE_HZ,
) -> PathDrawing:
    """A plan's waypoints ``path`` drawn: its timeline at ``rate_hz`` (:func:`plan_track`) with
    the edges' power, its corners (:func:`plan_line`) and its switch points."""
    track = plan_track(path, rate_hz)
    return PathDrawing(track, marker_size_m, switch_points, track.power_w, plan_line(path))
