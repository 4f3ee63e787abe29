"""The DEM under a run's track: where the track lies on the grid, and the slopes there (pure).

The track is the pose position when it falls on the DEM (a pose in the ``map`` frame of the DEM's
CRS, as the simulator writes), else the GNSS fix projected into the DEM's CRS. Slopes use the
gradient layers of :func:`agpipe.terrain.derive_layers`, sampled bilinearly, with the planner's
edge definitions: along-track slope ``atan(|g.d|)`` and cross slope ``atan(|g x d|)`` for the
unit heading ``d``; the landing slope is the slope of the cell, as the planner's landable mask.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import map_coordinates

from agpipe.calibration.features.timeseries import interp_in_pieces
from agpipe.calibration.records import GnssSeries, PoseSeries
from agpipe.errors import DemError
from agpipe.terrain import TerrainLayers, contains, fractional_rowcol, rowcol, transform_points
from agpipe.types import FloatArray, GridSpec

__all__ = ["dem_slopes", "slope_at", "track_on_dem"]

_ON_DEM_FRACTION = 0.9


def _on_grid(grid: GridSpec, x: FloatArray, y: FloatArray) -> float:
    ok = np.isfinite(x) & np.isfinite(y)
    if not ok.any():
        return 0.0
    return float(np.mean(contains(grid, x[ok], y[ok])))


def track_on_dem(
    pose: PoseSeries, gnss: GnssSeries | None, grid: GridSpec, max_gap_s: float
) -> tuple[FloatArray, FloatArray, str] | None:
    """The track at the pose times in the DEM's CRS (x, y metres) and where it came from;
    ``None`` when neither the pose nor the GNSS puts it on the DEM."""
    if _on_grid(grid, pose.x_m, pose.y_m) >= _ON_DEM_FRACTION:
        return pose.x_m, pose.y_m, f"pose ({pose.frame or 'frame unnamed'}) in the DEM's CRS"
    if gnss is None or grid.crs is None:
        return None
    ok = np.isfinite(gnss.lat_deg) & np.isfinite(gnss.lon_deg)
    if ok.sum() < 2:
        return None
    try:
        gx, gy = transform_points("EPSG:4326", grid.crs, gnss.lon_deg[ok], gnss.lat_deg[ok])
    except DemError:
        return None
    x = interp_in_pieces(gnss.t_s[ok], gx, pose.t_s, max_gap_s)
    y = interp_in_pieces(gnss.t_s[ok], gy, pose.t_s, max_gap_s)
    if _on_grid(grid, x, y) < _ON_DEM_FRACTION:
        return None
    return x, y, "GNSS fixes projected into the DEM's CRS"


def _bilinear(grid: GridSpec, layer: FloatArray, x: FloatArray, y: FloatArray) -> FloatArray:
    rows, cols = fractional_rowcol(grid, x, y)
    coords = np.vstack([np.ravel(rows) - 0.5, np.ravel(cols) - 0.5])
    ok = np.isfinite(coords).all(axis=0)
    out = np.full(coords.shape[1], np.nan)
    if ok.any():
        out[ok] = map_coordinates(layer, coords[:, ok], order=1, mode="nearest")
    return out.reshape(np.shape(x))


def dem_slopes(
    layers: TerrainLayers, grid: GridSpec, x: FloatArray, y: FloatArray, heading_rad: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Along-track (pitch) and cross (roll) terrain slope in radians under the track, NaN off
    the DEM or on nodata."""
    inside = contains(grid, np.nan_to_num(x, nan=np.inf), np.nan_to_num(y, nan=np.inf))
    gx = np.where(inside, _bilinear(grid, np.nan_to_num(layers.gx), x, y), np.nan)
    gy = np.where(inside, _bilinear(grid, np.nan_to_num(layers.gy), x, y), np.nan)
    valid = np.where(inside, _bilinear(grid, layers.valid.astype(np.float64), x, y), 0.0)
    gx = np.where(valid > 0.999, gx, np.nan)
    gy = np.where(valid > 0.999, gy, np.nan)
    dx, dy = np.cos(heading_rad), np.sin(heading_rad)
    along = np.abs(gx * dx + gy * dy)
    cross = np.abs(-gx * dy + gy * dx)
    return np.arctan(along), np.arctan(cross)


def slope_at(layers: TerrainLayers, grid: GridSpec, x: float, y: float) -> float:
    """Terrain slope (degrees) of the cell holding ``(x, y)``; NaN off the DEM or on nodata."""
    if not (np.isfinite(x) and np.isfinite(y)) or not bool(contains(grid, x, y)):
        return float("nan")
    r, c = rowcol(grid, x, y)
    return float(layers.slope_deg[int(r), int(c)])
