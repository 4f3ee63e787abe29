"""Generated terrains for the planner tests (metric grids, EPSG:32611)."""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from agpipe.types import FloatArray, GridSpec, Terrain

Cell = tuple[int, int]

__all__ = [
    "canyon",
    "closed_lake",
    "fault_scarp",
    "flat",
    "lake",
    "make_terrain",
    "plane",
    "plateau",
    "ridges",
    "rough_hills",
    "smooth_costs",
]


def make_terrain(z: FloatArray, cell: float = 10.0, name: str = "synthetic") -> Terrain:
    rows, cols = z.shape
    # Origin at an arbitrary UTM 11N place; north-up grid.
    x0, y0 = 400_000.0, 3_800_000.0
    grid = GridSpec((cell, 0.0, x0, 0.0, -cell, y0 + rows * cell), (rows, cols), "EPSG:32611", cell)
    return Terrain(np.asarray(z, dtype=np.float64), grid, source=name)


def flat(rows: int = 40, cols: int = 60, z0: float = 100.0) -> Terrain:
    return make_terrain(np.full((rows, cols), z0), name="flat")


def plateau(rows: int = 60, cols: int = 60, height: float = 80.0, radius: int = 10) -> Terrain:
    """Flat ground at 100 m with a flat-topped plateau ``height`` m higher ringed by vertical
    cliffs (one-cell wall), centred in the grid."""
    z = np.full((rows, cols), 100.0)
    rr, cc = np.mgrid[0:rows, 0:cols]
    d = np.hypot(rr - rows // 2, cc - cols // 2)
    z[d <= radius] = 100.0 + height
    return make_terrain(z, name="plateau")


def lake(rows: int = 40, cols: int = 60) -> Terrain:
    """Flat ground with a nodata lake across the middle, open at the north edge."""
    z = np.full((rows, cols), 100.0)
    z[8:, 25:35] = np.nan
    return make_terrain(z, name="lake")


def rough_hills(rows: int = 80, cols: int = 100, seed: int = 0) -> Terrain:
    rng = np.random.default_rng(seed)
    rr, cc = np.mgrid[0:rows, 0:cols]
    z = (
        200.0
        + 40.0 * np.sin(rr / 9.0) * np.cos(cc / 13.0)
        + 25.0 * np.exp(-((rr - rows / 2) ** 2 + (cc - cols / 2) ** 2) / 150.0)
    )
    z += rng.normal(0.0, 1.5, size=z.shape)
    return make_terrain(z, name="rough_hills")


def canyon(rows: int = 60, cols: int = 60, depth: float = 100.0, length: int = 45) -> Terrain:
    """Flat ground at 100 m cut by a north-south canyon ``depth`` m deep with vertical walls,
    from the north edge down ``length`` rows (its head is open ground: one can drive round)."""
    z = np.full((rows, cols), 100.0)
    z[:length, cols // 2 - 3 : cols // 2 + 3] = 100.0 - depth
    return make_terrain(z, name="canyon")


def closed_lake(rows: int = 40, cols: int = 60) -> Terrain:
    """Flat ground with a nodata lake from the north to the south edge: no way round."""
    z = np.full((rows, cols), 100.0)
    z[:, 25:35] = np.nan
    return make_terrain(z, name="closed_lake")


def fault_scarp(rows: int = 50, cols: int = 70, throw: float = 60.0) -> Terrain:
    """A gently tilted surface (2 % towards the east) broken by a north-south fault scarp of
    ``throw`` m across the whole grid: the east block is up."""
    rr, cc = np.mgrid[0:rows, 0:cols]
    z = 100.0 + 0.2 * cc + np.where(cc >= cols // 2, throw, 0.0) + 0.0 * rr
    return make_terrain(z, name="fault_scarp")


def plane(slope_deg: float, cell: float, size_m: float = 1000.0) -> Terrain:
    """A plane rising towards the east at ``slope_deg`` sampled at ``cell`` m."""
    n = round(size_m / cell)
    _, cc = np.mgrid[0:n, 0:n]
    z = 100.0 + np.tan(np.radians(slope_deg)) * cc * cell
    return make_terrain(z, cell=cell, name=f"plane_{slope_deg}deg_{cell}m")


def smooth_costs(n: int, contrast: float, seed: int) -> FloatArray:
    """An ``n x n`` per-cell cost surface in ``[1, 1 + contrast]`` from smoothed noise (the
    kernel comparisons with other libraries)."""
    rng = np.random.default_rng(seed)
    f = ndimage.gaussian_filter(rng.random((n, n)), 3)
    return 1.0 + (f - f.min()) / (f.max() - f.min()) * contrast


def ridges(
    rows: int = 30, cols: int = 80, height: float = 40.0, period: int = 8, span: Cell = (20, 60)
) -> Terrain:
    """Two plains at 100 m joined by a range of parallel sawtooth ridges ``height`` m high, one
    every ``period`` cells across columns ``span`` and the whole map's rows: too steep to drive
    (faces of ``atan(2 height / (period cell))``, 45 deg by default), so the way across is a
    flight, and a flight that follows the terrain climbs every ridge (no energy comes back
    downhill) where one that holds its altitude above them climbs once."""
    c = np.arange(cols, dtype=np.float64)
    phase = ((c - span[0]) % period) / period
    saw = np.where(phase < 0.5, 2.0 * phase, 2.0 - 2.0 * phase)
    z = np.where((c >= span[0]) & (c <= span[1]), 100.0 + height * saw, 100.0)
    return make_terrain(np.tile(z, (rows, 1)), name="ridges")
