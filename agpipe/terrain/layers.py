"""Layers derived from a DEM: gradients, slope, aspect, roughness, the flight base surface.

Conventions: ``gx`` is dz/dx towards east and ``gy`` is dz/dy towards north, both in m/m;
grids are ``[row, col]`` with row 0 at the north edge, so a step of +1 row is a step of
-cell_size in y. All layers are NaN on nodata cells except ``flight_base_m``, which is defined
everywhere (see :func:`flight_base`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agpipe.config import LimitParams
from agpipe.errors import DemError
from agpipe.types import FloatArray, Terrain

__all__ = ["TerrainLayers", "derive_layers", "fill_nodata_nearest", "flight_base", "landable_mask"]

# scipy.ndimage is imported only where a DEM has holes: importing it costs about 0.5 s of CPU,
# more than the rest of `agpipe plan`'s start-up (the 3x3 filters below are numpy, equal to
# ndimage's maximum_filter / minimum_filter with these modes; tested against them).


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


# The layers of terrain/surface.py's one pass, in the order it returns them.
SURFACE_LAYERS = ("gx", "gy", "slope_deg", "aspect_deg", "roughness_m")


def fill_nodata_nearest(z: FloatArray) -> FloatArray:
    """Copy of ``z`` with each NaN replaced by the value of the nearest valid cell."""
    invalid = ~np.isfinite(z)
    if not invalid.any():
        return z.copy()
    if invalid.all():
        raise DemError("the DEM window holds no valid cell")
    from scipy import ndimage

    idx = ndimage.distance_transform_edt(invalid, return_distances=False, return_indices=True)
    return np.asarray(z[tuple(idx)], dtype=np.float64)


def max3x3(a: np.ndarray) -> np.ndarray:
    """Maximum over each cell's 3x3 neighbourhood, the edge cells repeated outwards
    (``scipy.ndimage.maximum_filter(a, size=3, mode="nearest")`` for arrays without NaN)."""
    p = np.pad(a, 1, mode="edge")
    rows = np.maximum(np.maximum(p[:-2], p[1:-1]), p[2:])
    return np.asarray(np.maximum(np.maximum(rows[:, :-2], rows[:, 1:-1]), rows[:, 2:]))


def all3x3(mask: np.ndarray) -> np.ndarray:
    """True where the cell and its eight neighbours are all True, outside the grid counting as
    False (``scipy.ndimage.minimum_filter(mask, size=3, mode="constant") > 0``)."""
    p = np.pad(mask.astype(bool), 1, mode="constant", constant_values=False)
    rows = p[:-2] & p[1:-1] & p[2:]
    return np.asarray(rows[:, :-2] & rows[:, 1:-1] & rows[:, 2:])


def flight_base(z: FloatArray) -> FloatArray:
    """Highest valid terrain in each cell's 3x3 neighbourhood; over nodata holes wider than one
    cell, the highest valid terrain around the hole's nearest edge (found by repeated dilation)."""
    valid = np.isfinite(z)
    if not valid.any():
        raise DemError("the DEM window holds no valid cell")
    work = np.where(valid, z, -np.inf)
    base = max3x3(work)
    missing = ~np.isfinite(base)
    while missing.any():
        grown = max3x3(base)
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
    from agpipe.terrain.surface import surface_layers  # numba: only where layers are derived

    surface = dict(zip(SURFACE_LAYERS, surface_layers(filled, valid, float(cell)), strict=True))
    return TerrainLayers(
        elevation_m=z, valid=valid, flight_base_m=flight_base(z), cell_size_m=cell, **surface
    )


def landable_mask(layers: TerrainLayers, limits: LimitParams) -> np.ndarray:
    """Cells where the robot may take off or land: valid, with valid 3x3 neighbours (not the edge of
    a hole), and terrain slope at most ``landing_max_slope_deg``."""
    valid = layers.valid
    neighbours_valid = all3x3(valid)
    slope_ok = np.where(valid, layers.slope_deg, np.inf) <= limits.landing_max_slope_deg
    return np.asarray(valid & neighbours_valid & slope_ok)
