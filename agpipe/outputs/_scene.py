"""Geometry and colours shared by the Foxglove and Rerun writers (pure numpy, no I/O).

Both viewers render in single precision, so nothing is drawn at raw projected coordinates
(hundreds of kilometres): the ``map`` frame is the terrain CRS shifted by a fixed origin, the
lower-left (south-west) corner of the DEM (see :class:`MapFrame`). Heights are not shifted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from agpipe.outputs.timeline import (
    DEFAULT_RATE_HZ,
    PathDrawing,
    PathLine,
    TimedPath,
    Track,
    plan_drawing,
)
from agpipe.types import FloatArray, GridSpec, Plan, Terrain

__all__ = [
    "DRIVE_RGBA",
    "FLY_RGBA",
    "INITIAL_RGBA",
    "LANDING_RGBA",
    "ROBOT_RGBA",
    "TAKEOFF_RGBA",
    "DrawnSamples",
    "MapFrame",
    "PathArrays",
    "PlanView",
    "Rgba",
    "TerrainSurface",
    "checked_view",
    "elevation_colors",
    "headings_rad",
    "mode_runs",
    "plan_view",
    "slope_colors",
    "surface_mesh",
    "terrain_surface",
    "yaw_quaternions",
]

Rgba = tuple[float, float, float, float]

DRIVE_RGBA: Rgba = (0.18, 0.72, 0.30, 1.0)  # green-ish: driven edges
FLY_RGBA: Rgba = (1.0, 0.55, 0.10, 1.0)  # orange-ish: flown edges
TAKEOFF_RGBA: Rgba = (0.15, 0.45, 1.0, 1.0)
LANDING_RGBA: Rgba = (0.85, 0.20, 0.65, 1.0)
INITIAL_RGBA: Rgba = (0.55, 0.55, 0.55, 0.8)  # switch point before optimisation
ROBOT_RGBA: Rgba = (0.95, 0.95, 0.20, 1.0)

# Elevation colour ramp from low to high, as (fraction of the range, RGB in [0, 1]).
_TERRAIN_STOPS: tuple[tuple[float, tuple[float, float, float]], ...] = (
    (0.0, (0.13, 0.33, 0.18)),
    (0.35, (0.45, 0.60, 0.30)),
    (0.70, (0.58, 0.47, 0.33)),
    (1.0, (0.95, 0.95, 0.95)),
)


@dataclass(frozen=True)
class MapFrame:
    """The ``map`` frame of the viewers: ``map = CRS - (origin_x_m, origin_y_m)``, z unchanged.

    ``crs`` is the WKT of the terrain CRS (``None`` for a grid without one); ``frame_id`` the
    frame name written into every message.
    """

    origin_x_m: float
    origin_y_m: float
    crs: str | None
    frame_id: str = "map"

    @classmethod
    def of_grid(cls, grid: GridSpec) -> MapFrame:
        """The frame whose origin is the south-west corner of ``grid``."""
        west, south = _south_west_corner(grid)
        return cls(origin_x_m=west, origin_y_m=south, crs=grid.crs)

    def to_map(self, x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray]:
        """CRS coordinates (m) to map-frame coordinates (m)."""
        return x - self.origin_x_m, y - self.origin_y_m


def _south_west_corner(grid: GridSpec) -> tuple[float, float]:
    a, b, c, d, e, f = grid.transform
    if b != 0.0 or d != 0.0:
        raise ValueError(f"rotated grid transforms are not supported: {grid.transform}")
    xs = (c, c + a * grid.cols)
    ys = (f, f + e * grid.rows)
    return min(xs), min(ys)


@dataclass(frozen=True, eq=False)
class TerrainSurface:
    """A DEM resampled for display, in the map frame.

    ``elevation_m`` is ``[row, col]`` with row 0 at the **south** edge (so rows grow along +y,
    as viewers expect), NaN where no source cell had data. Cell ``(0, 0)`` has its south-west
    corner at ``(origin_x_m, origin_y_m)``; cells are ``cell_x_m`` by ``cell_y_m``. ``factor`` is
    the number of source cells averaged along each side of one cell (1 = not downsampled);
    the last row/column of blocks may extend past the DEM's north/east edge by less than one
    display cell.
    """

    elevation_m: FloatArray
    origin_x_m: float
    origin_y_m: float
    cell_x_m: float
    cell_y_m: float
    factor: int
    source_shape: tuple[int, int]

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.elevation_m.shape[0]), int(self.elevation_m.shape[1]))


def terrain_surface(terrain: Terrain, frame: MapFrame, max_side: int) -> TerrainSurface:
    """``terrain`` block-averaged (NaN-aware) so neither side exceeds ``max_side`` cells."""
    if max_side < 2:
        raise ValueError(f"max_side must be at least 2, got {max_side}")
    grid = terrain.grid
    a, _, _, _, e, _ = grid.transform
    z = np.asarray(terrain.elevation_m, dtype=np.float64)
    if e < 0:  # north-up: row 0 is north; flip so row 0 is south
        z = z[::-1, :]
    if a < 0:
        z = z[:, ::-1]
    factor = max(1, math.ceil(max(z.shape) / max_side))
    west, south = _south_west_corner(grid)
    return TerrainSurface(
        elevation_m=_block_nanmean(z, factor),
        origin_x_m=west - frame.origin_x_m,
        origin_y_m=south - frame.origin_y_m,
        cell_x_m=abs(a) * factor,
        cell_y_m=abs(e) * factor,
        factor=factor,
        source_shape=grid.shape,
    )


def _block_nanmean(z: FloatArray, factor: int) -> FloatArray:
    if factor == 1:
        return z.copy()
    rows = -(-z.shape[0] // factor)
    cols = -(-z.shape[1] // factor)
    padded = np.full((rows * factor, cols * factor), np.nan)
    padded[: z.shape[0], : z.shape[1]] = z
    blocks = padded.reshape(rows, factor, cols, factor)
    valid = np.isfinite(blocks)
    total = np.where(valid, blocks, 0.0).sum(axis=(1, 3))
    count = valid.sum(axis=(1, 3))
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = total / count
    return np.where(count > 0, mean, np.nan)


def elevation_colors(z: FloatArray) -> FloatArray:
    """RGBA in [0, 1] (shape ``(*z.shape, 4)``) from a low-green to high-white ramp over the
    finite range of ``z`` (m); NaN cells are transparent grey."""
    finite = np.isfinite(z)
    lo = float(np.min(z[finite])) if finite.any() else 0.0
    hi = float(np.max(z[finite])) if finite.any() else 1.0
    frac = (np.where(finite, z, lo) - lo) / (hi - lo) if hi > lo else np.zeros_like(z)
    stops = np.array([s for s, _ in _TERRAIN_STOPS])
    rgb = np.array([c for _, c in _TERRAIN_STOPS])
    out = np.empty((*z.shape, 4))
    for channel in range(3):
        out[..., channel] = np.interp(frac, stops, rgb[:, channel])
    out[..., 3] = np.where(finite, 1.0, 0.0)
    return out


def slope_colors(slope_deg: FloatArray, max_deg: float = 45.0) -> FloatArray:
    """RGBA in [0, 1] (shape ``(*slope_deg.shape, 4)``) from green (flat) through yellow to red
    (``max_deg`` degrees and steeper); NaN cells are transparent."""
    finite = np.isfinite(slope_deg)
    frac = np.clip(np.where(finite, slope_deg, 0.0) / max_deg, 0.0, 1.0)
    out = np.empty((*slope_deg.shape, 4))
    out[..., 0] = np.clip(2.0 * frac, 0.0, 1.0)
    out[..., 1] = np.clip(2.0 * (1.0 - frac), 0.0, 1.0) * 0.8
    out[..., 2] = 0.1
    out[..., 3] = np.where(finite, 1.0, 0.0)
    return out


def surface_mesh(
    surface: TerrainSurface,
) -> tuple[FloatArray, npt.NDArray[np.uint32], FloatArray]:
    """A triangle mesh through the cell centres of ``surface``.

    Returns ``(vertices, triangles, colors)``: vertices ``(N, 3)`` in the map frame (m), one per
    cell, row-major; triangles ``(M, 3)`` vertex indices, counter-clockwise seen from above, two
    per quad of four valid cells (quads touching a NaN cell are left out, and NaN vertices get
    the lowest valid height so every coordinate is finite); colors ``(N, 4)`` RGBA in [0, 1].
    """
    z = surface.elevation_m
    rows, cols = z.shape
    finite = np.isfinite(z)
    floor = float(np.min(z[finite])) if finite.any() else 0.0
    xs = surface.origin_x_m + (np.arange(cols) + 0.5) * surface.cell_x_m
    ys = surface.origin_y_m + (np.arange(rows) + 0.5) * surface.cell_y_m
    gx, gy = np.meshgrid(xs, ys)
    vertices = np.column_stack([gx.ravel(), gy.ravel(), np.where(finite, z, floor).ravel()])
    idx = np.arange(rows * cols, dtype=np.uint32).reshape(rows, cols)
    sw, se = idx[:-1, :-1], idx[:-1, 1:]
    nw, ne = idx[1:, :-1], idx[1:, 1:]
    quad_ok = (finite[:-1, :-1] & finite[:-1, 1:] & finite[1:, :-1] & finite[1:, 1:]).ravel()
    lower = np.stack([sw, se, ne], axis=-1).reshape(-1, 3)[quad_ok]
    upper = np.stack([sw, ne, nw], axis=-1).reshape(-1, 3)[quad_ok]
    triangles = np.concatenate([lower, upper]).astype(np.uint32)
    return vertices, triangles, elevation_colors(z).reshape(-1, 4)


_SERIES = ("t_s", "x", "y", "z", "soc", "energy_j")
"""The float series of a :class:`~agpipe.outputs.timeline.TimedPath` (``fly`` is the other)."""


@dataclass(frozen=True, eq=False)
class PathArrays(Track):
    """One time-parametrised path ready to draw: a :class:`~agpipe.outputs.timeline.Track`
    whose ``x``/``y`` are metres in the map frame, checked to be 1-D of one length."""

    @classmethod
    def build(cls, frame: MapFrame, path: TimedPath) -> PathArrays:
        """Check lengths and finiteness, and shift the CRS ``x``/``y`` (m) of ``path`` into
        ``frame``."""
        arrays = {k: np.asarray(getattr(path, k), dtype=np.float64) for k in _SERIES}
        fly_arr = np.asarray(path.fly, dtype=np.bool_)
        n = fly_arr.shape[0] if fly_arr.ndim == 1 else -1
        bad = [k for k, v in arrays.items() if v.ndim != 1 or v.shape[0] != n]
        if n < 0 or bad:
            shapes = {k: v.shape for k, v in arrays.items()} | {"fly": fly_arr.shape}
            raise ValueError(f"path arrays must be 1-D of one length, got shapes {shapes}")
        for key in ("t_s", "x", "y", "z"):
            nonfinite = np.flatnonzero(~np.isfinite(arrays[key]))
            if nonfinite.size:
                raise ValueError(f"path {key} is not finite at sample {int(nonfinite[0])}")
        mx, my = frame.to_map(arrays["x"], arrays["y"])
        t, z, soc, energy = (arrays[k] for k in ("t_s", "z", "soc", "energy_j"))
        return cls(t, mx, my, z, fly_arr, soc, energy)

    @classmethod
    def of_line(cls, frame: MapFrame, line: PathLine) -> PathArrays:
        """The corners of a path as drawn (no times or series: those are NaN / 0)."""
        x, y, z, fly = line
        nan = np.full(np.shape(fly), np.nan)
        zero = np.zeros(np.shape(fly))
        return cls.build(frame, Track(t_s=zero, x=x, y=y, z=z, fly=fly, soc=nan, energy_j=nan))

    def points(self) -> FloatArray:
        """``(N, 3)`` positions in the map frame (m)."""
        return np.column_stack([self.x, self.y, self.z])


def mode_runs(fly: npt.NDArray[np.bool_]) -> list[tuple[int, int, bool]]:
    """Maximal runs of edges with one mode, as ``(first, last, fly)`` waypoint indices.

    Edge ``i-1 -> i`` has the mode of waypoint ``i``, so a run covers waypoints
    ``first..last`` inclusive and consecutive runs share their boundary waypoint. A single
    waypoint gives one degenerate run ``(0, 0, fly[0])``; no waypoint gives none.
    """
    n = int(fly.shape[0])
    if n == 0:
        return []
    if n == 1:
        return [(0, 0, bool(fly[0]))]
    runs: list[tuple[int, int, bool]] = []
    start = 0
    for i in range(2, n):
        if fly[i] != fly[i - 1]:
            runs.append((start, i - 1, bool(fly[i - 1])))
            start = i - 1
    runs.append((start, n - 1, bool(fly[n - 1])))
    return runs


def headings_rad(x: FloatArray, y: FloatArray) -> FloatArray:
    """Heading of travel at each sample (rad, counter-clockwise from +x): the direction of the
    next horizontal move, held over stationary samples (and 0 when the path never moves)."""
    n = int(x.shape[0])
    yaw = np.zeros(n)
    if n < 2:
        return yaw
    dx = np.diff(x)
    dy = np.diff(y)
    moving = np.hypot(dx, dy) > 1e-9
    step_yaw = np.where(moving, np.arctan2(dy, dx), np.nan)
    # Forward-fill over stationary steps, then back-fill the leading ones.
    idx = np.where(moving, np.arange(n - 1), -1)
    np.maximum.accumulate(idx, out=idx)
    filled = np.where(idx >= 0, step_yaw[np.maximum(idx, 0)], np.nan)
    if not moving.any():
        return yaw
    first = step_yaw[int(np.argmax(moving))]
    filled = np.where(np.isnan(filled), first, filled)
    yaw[:-1] = filled
    yaw[-1] = filled[-1]
    return yaw


def yaw_quaternions(yaw_rad: FloatArray) -> FloatArray:
    """``(N, 4)`` unit quaternions ``(x, y, z, w)`` for rotations of ``yaw_rad`` about +z."""
    half = 0.5 * yaw_rad
    zeros = np.zeros_like(half)
    return np.column_stack([zeros, zeros, np.sin(half), np.cos(half)])


@dataclass(frozen=True, eq=False)
class DrawnSamples:
    """A path's samples as both viewer files draw them, computed once for the two: ``path`` in
    the map frame, ``quats`` the ``(N, 4)`` heading quaternions (:func:`headings_rad`) and
    ``lon_lat`` the WGS 84 longitudes and latitudes (degrees; None without a CRS or samples)."""

    path: PathArrays
    quats: FloatArray
    lon_lat: tuple[FloatArray, FloatArray] | None

    @classmethod
    def of(cls, frame: MapFrame, samples: TimedPath) -> DrawnSamples:
        """``samples`` (CRS metres) in ``frame``; lon/lat by
        :func:`agpipe.terrain.crs.track_to_lonlat` (within 1e-9 degrees of PROJ's per point)."""
        path = PathArrays.build(frame, samples)
        quats = yaw_quaternions(headings_rad(path.x, path.y))
        lon_lat = None
        if frame.crs is not None and len(path) > 0:
            from agpipe.terrain.crs import track_to_lonlat

            lon_lat = track_to_lonlat(
                frame.crs, path.x + frame.origin_x_m, path.y + frame.origin_y_m
            )
        return cls(path, quats, lon_lat)


@dataclass(frozen=True, eq=False)
class PlanView:
    """A plan's path as both viewer files draw it, computed once when a plan gets both: its
    drawing (timeline at ``rate_hz``, corners, switch points; :func:`plan_drawing`) and the
    samples in the map ``frame`` (:class:`~agpipe.outputs._scene.DrawnSamples`)."""

    rate_hz: float
    frame: MapFrame
    drawing: PathDrawing
    drawn: DrawnSamples


def plan_view(plan: Plan, grid: GridSpec, rate_hz: float = DEFAULT_RATE_HZ) -> PlanView | None:
    """The :class:`PlanView` of ``plan`` on a DEM of ``grid`` (markers two cells wide), or None
    for a plan without waypoints."""
    wp = plan.waypoints
    if wp is None or len(wp) == 0:
        return None
    frame = MapFrame.of_grid(grid)
    drawing = plan_drawing(wp, plan.switch_points, 2.0 * grid.cell_size_m, rate_hz=rate_hz)
    return PlanView(rate_hz, frame, drawing, DrawnSamples.of(frame, drawing.samples))


def checked_view(
    view: PlanView | None, plan: Plan, terrain: Terrain, rate_hz: float
) -> PlanView | None:
    """``view`` if it was drawn on ``terrain``'s frame at ``rate_hz`` (ValueError otherwise),
    or, without one, :func:`plan_view` of ``plan``."""
    if view is None:
        return plan_view(plan, terrain.grid, rate_hz)
    frame = MapFrame.of_grid(terrain.grid)
    if view.rate_hz != rate_hz or view.frame != frame:
        raise ValueError(
            f"the plan view was drawn at {view.rate_hz!r} Hz in {view.frame}, "
            f"not at {rate_hz!r} Hz in {frame}"
        )
    return view
