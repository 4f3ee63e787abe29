"""Layers derived from a DEM: gradients, slope, aspect, roughness, the flight base surface.

Conventions: ``gx`` is dz/dx towards east and ``gy`` is dz/dy towards north, both in m/m;
grids are ``[row, col]`` with row 0 at the north edge, so a step of +1 row is a step of
-cell_size in y. All layers are NaN on nodata cells except ``flight_base_m``, which is defined
everywhere (see :func:`flight_base`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy import ndimage

from agpipe.config import LimitParams
from agpipe.errors import DemError
from agpipe.types import FloatArray, Terrain

__all__ = ["TerrainLayers", "derive_layers", "fill_nodata_nearest", "flight_base", "landable_mask"]


@dataclass(frozen=True, eq=False)
class TerrainLayers:
    elevation_m: FloatArray
    valid: np.ndarray  # bool [row, col]: cell has data
    gx: FloatArray
    gy: FloatArray
    slope_deg: FloatArray
    aspect_deg: FloatArray  # compass bearing of the downslope direction, 0 = north
    roughness_m: FloatArray  # std of the 3x3 residual after removing the local plane
    flight_base_m: FloatArray  # highest valid terrain in the 3x3 neighbourhood (filled over holes)
    cell_size_m: float


def fill_nodata_nearest(z: FloatArray) -> FloatArray:
    """Copy of ``z`` with each NaN replaced by the value of the nearest valid cell."""
    invalid = ~np.isfinite(z)
    if not invalid.any():
        return z.copy()
    if invalid.all():
        raise DemError("the DEM window holds no valid cell")
    idx = ndimage.distance_transform_edt(invalid, return_distances=False, return_indices=True)
    return np.asarray(z[tuple(idx)], dtype=np.float64)


def flight_base(z: FloatArray) -> FloatArray:
    """Highest valid terrain in each cell's 3x3 neighbourhood; over nodata holes wider than one
    cell, the highest valid terrain around the hole's nearest edge (found by repeated dilation)."""
    valid = np.isfinite(z)
    if not valid.any():
        raise DemError("the DEM window holds no valid cell")
    work = np.where(valid, z, -np.inf)
    base = ndimage.maximum_filter(work, size=3, mode="nearest")
    missing = ~np.isfinite(base)
    while missing.any():
        grown = ndimage.maximum_filter(base, size=3, mode="nearest")
        base = np.where(missing, grown, base)
        still = ~np.isfinite(base)
        if still.sum() == missing.sum():
            raise DemError("could not extend the flight surface over the nodata area")
        missing = still
    return np.asarray(base, dtype=np.float64)


def derive_layers(terrain: Terrain) -> TerrainLayers:
    """Compute every derived layer of ``terrain`` once (pure; keep the result to reuse it)."""
    z = terrain.elevation_m
    cell = terrain.grid.cell_size_m
    valid = np.isfinite(z)
    if not valid.any():
        raise DemError(f"{terrain.source or 'DEM'}: the DEM window holds no valid cell")
    if min(z.shape) < 2:
        # np.gradient needs two cells per axis; say so instead of numpy's ValueError.
        raise DemError(
            f"{terrain.source or 'DEM'}: a {z.shape[0]} x {z.shape[1]} cell grid is too small for "
            "slopes (at least 2 x 2 cells; widen the bounds or the margin)"
        )
    filled = fill_nodata_nearest(z)
    gx, gy, slope, aspect, roughness = _surface_layers(filled, valid, float(cell))
    return TerrainLayers(
        elevation_m=z,
        valid=valid,
        gx=gx,
        gy=gy,
        slope_deg=slope,
        aspect_deg=aspect,
        roughness_m=roughness,
        flight_base_m=flight_base(z),
        cell_size_m=cell,
    )


@njit(cache=True)
def _surface_layers(
    f: np.ndarray, valid: np.ndarray, cell: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Gradients, slope, aspect and roughness of the filled grid ``f`` in one pass (NaN where
    not ``valid``). The gradients are ``np.gradient``'s (central differences inside, one-sided
    at the edges); the roughness is the RMS over the 3x3 neighbourhood (edge cells repeated)
    of each neighbour's height above the plane through the centre with the local gradient."""
    rows, cols = f.shape
    gx = np.empty((rows, cols))
    gy = np.empty((rows, cols))
    slope = np.empty((rows, cols))
    aspect = np.empty((rows, cols))
    rough = np.empty((rows, cols))
    to_deg = 180.0 / np.pi
    for r in range(rows):
        r0 = max(r - 1, 0)
        r1 = min(r + 1, rows - 1)
        for c in range(cols):
            c0 = max(c - 1, 0)
            c1 = min(c + 1, cols - 1)
            if 0 < c < cols - 1:
                ddc = (f[r, c + 1] - f[r, c - 1]) / (2.0 * cell)
            else:
                ddc = (f[r, c1] - f[r, c0]) / cell
            if 0 < r < rows - 1:
                ddr = (f[r + 1, c] - f[r - 1, c]) / (2.0 * cell)
            else:
                ddr = (f[r1, c] - f[r0, c]) / cell
            x = ddc
            y = -ddr
            res = 0.0
            for dr in range(-1, 2):
                rr = min(max(r + dr, 0), rows - 1)
                for dc in range(-1, 2):
                    cc = min(max(c + dc, 0), cols - 1)
                    plane = f[r, c] + x * (dc * cell) + y * (-dr * cell)
                    d = f[rr, cc] - plane
                    res += d * d
            if valid[r, c]:
                gx[r, c] = x
                gy[r, c] = y
                slope[r, c] = np.arctan(np.hypot(x, y)) * to_deg
                aspect[r, c] = (np.arctan2(-x, -y) * to_deg) % 360.0
                rough[r, c] = np.sqrt(res / 9.0)
            else:
                gx[r, c] = gy[r, c] = slope[r, c] = aspect[r, c] = rough[r, c] = np.nan
    return gx, gy, slope, aspect, rough


def landable_mask(layers: TerrainLayers, limits: LimitParams) -> np.ndarray:
    """Cells where the robot may take off or land: valid, with valid 3x3 neighbours (not the edge of
    a hole), and terrain slope at most ``landing_max_slope_deg``."""
    valid = layers.valid
    neighbours_valid = ndimage.minimum_filter(valid.astype(np.uint8), size=3, mode="constant") > 0
    slope_ok = np.where(valid, layers.slope_deg, np.inf) <= limits.landing_max_slope_deg
    return np.asarray(valid & neighbours_valid & slope_ok)
