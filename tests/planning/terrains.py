"""Generated terrains for the planner tests (metric grids, EPSG:32611)."""

from __future__ import annotations

import numpy as np

from agpipe.types import FloatArray, GridSpec, Terrain

__all__ = ["flat", "lake", "make_terrain", "plateau", "rough_hills"]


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
