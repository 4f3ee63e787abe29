"""Ground elevation sampled at arbitrary points of a plan CRS (bilinear, NaN off the grid)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from agpipe.types import FloatArray, Terrain

__all__ = ["TerrainSampler", "terrain_sampler"]

TerrainSampler = Callable[[FloatArray, FloatArray], FloatArray]


def terrain_sampler(terrain: Terrain, crs_wkt: str | None) -> TerrainSampler:
    """Bilinear ground elevation (metres) of ``terrain`` at points in the plan CRS ``crs_wkt``.

    Points are moved into the terrain's CRS when the two differ; nodata and points outside the
    grid give NaN. Load the DEM with :func:`agpipe.terrain.load_dem` (as the planner does).
    """
    from scipy.ndimage import map_coordinates

    from agpipe.terrain.crs import parse_crs, transform_points
    from agpipe.terrain.grid import fractional_rowcol

    grid, band = terrain.grid, terrain.elevation_m
    move: tuple[str, str] | None = None
    if crs_wkt and grid.crs is not None and parse_crs(crs_wkt) != parse_crs(grid.crs):
        move = (crs_wkt, grid.crs)

    def sample(x: FloatArray, y: FloatArray) -> FloatArray:
        xs, ys = (x, y) if move is None else transform_points(move[0], move[1], x, y)
        rows, cols = fractional_rowcol(grid, xs, ys)
        coords = np.vstack([np.ravel(rows) - 0.5, np.ravel(cols) - 0.5])
        values = map_coordinates(band, coords, order=1, mode="constant", cval=np.nan)
        return np.asarray(values, np.float64).reshape(np.shape(rows))

    return sample
