"""Coordinate reference system helpers: UTM zone choice and point transforms.

CRSs are passed as strings (``"EPSG:32611"``, WKT, PROJ JSON; anything rasterio's
``CRS.from_user_input`` accepts) so callers never handle rasterio objects. Coordinates follow the
GIS axis order: x/easting/longitude first, y/northing/latitude second, for every CRS (EPSG:4326
included). A CRS string rasterio cannot parse is a :class:`~agpipe.errors.DemError` naming it.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import numpy.typing as npt
from rasterio.crs import CRS
from rasterio.errors import CRSError
from rasterio.warp import transform as _warp_transform

from agpipe.errors import DemError
from agpipe.types import FloatArray, GridSpec

__all__ = [
    "from_lonlat",
    "parse_crs",
    "points_to_grid_crs",
    "to_lonlat",
    "transform_points",
    "utm_crs_for",
]

LONLAT = "EPSG:4326"
# UTM is defined from 80 S to 84 N; beyond that the polar stereographic (UPS) systems take over.
_UTM_SOUTH_LIMIT_DEG = -80.0
_UTM_NORTH_LIMIT_DEG = 84.0


def utm_crs_for(lon: float, lat: float) -> str:
    """EPSG code string of the WGS 84 UTM zone containing ``lon``, ``lat`` (degrees).

    Plain 6-degree zones: 32601-32660 north of the equator (``lat >= 0``), 32701-32760 south.
    The Norway/Svalbard zone exceptions are not applied: they exist to keep map sheets in one
    zone, and a DEM is as accurate in the plain zone. ``lon`` is wrapped into [-180, 180).
    Raises DemError for non-finite input or a latitude outside UTM's 80 S - 84 N.
    """
    if not (math.isfinite(lon) and math.isfinite(lat)):
        raise DemError(f"cannot choose a UTM zone for the non-finite point ({lon}, {lat})")
    if not _UTM_SOUTH_LIMIT_DEG <= lat <= _UTM_NORTH_LIMIT_DEG:
        raise DemError(
            f"latitude {lat:.4f} is outside the UTM range (80 S to 84 N); reproject the DEM to a "
            "polar stereographic CRS first"
        )
    wrapped = (lon + 180.0) % 360.0 - 180.0
    zone = min(int((wrapped + 180.0) // 6.0) + 1, 60)
    return f"EPSG:{(32600 if lat >= 0.0 else 32700) + zone}"


@lru_cache(maxsize=64)
def parse_crs(crs: str) -> CRS:
    """The rasterio CRS for ``crs``; cached because WKT parsing costs ~0.1 ms per call."""
    try:
        return CRS.from_user_input(crs)
    except CRSError as err:
        raise DemError(f"unknown CRS {crs!r}: {err}") from err


def transform_points(
    src_crs: str, dst_crs: str, xs: npt.ArrayLike, ys: npt.ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Transform points from ``src_crs`` to ``dst_crs``.

    ``xs``/``ys`` are scalars or arrays of one broadcastable shape, in the units of ``src_crs``
    (degrees for a geographic CRS, x = longitude). Returns float64 arrays of that shape in the
    units of ``dst_crs``; points outside the target projection's domain come back as inf.
    """
    x_arr, y_arr = np.broadcast_arrays(
        np.asarray(xs, dtype=np.float64), np.asarray(ys, dtype=np.float64)
    )
    shape = x_arr.shape
    if src_crs == dst_crs or x_arr.size == 0:
        return x_arr.astype(np.float64, copy=True), y_arr.astype(np.float64, copy=True)
    src, dst = parse_crs(src_crs), parse_crs(dst_crs)
    out_x, out_y = _warp_transform(src, dst, x_arr.ravel(), y_arr.ravel())
    return (
        np.asarray(out_x, dtype=np.float64).reshape(shape),
        np.asarray(out_y, dtype=np.float64).reshape(shape),
    )


def _grid_crs(grid: GridSpec, what: str) -> str:
    if grid.crs is None:
        raise DemError(
            f"cannot {what}: the DEM has no CRS (it was loaded with an explicit cell size); "
            "give coordinates in the DEM's own x/y metres"
        )
    return grid.crs


def to_lonlat(
    grid: GridSpec, xs: npt.ArrayLike, ys: npt.ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Longitude and latitude (WGS 84 degrees) of points given in the grid's CRS (metres)."""
    return transform_points(_grid_crs(grid, "convert to lon/lat"), LONLAT, xs, ys)


def from_lonlat(
    grid: GridSpec, lons: npt.ArrayLike, lats: npt.ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Grid-CRS x/y (metres) of points given as WGS 84 longitude and latitude (degrees)."""
    return transform_points(LONLAT, _grid_crs(grid, "convert from lon/lat"), lons, lats)


def points_to_grid_crs(
    grid: GridSpec, xs: npt.ArrayLike, ys: npt.ArrayLike, crs: str | None
) -> tuple[FloatArray, FloatArray]:
    """Points given in ``crs`` (``None``: already in the grid's CRS) as grid-CRS x/y (metres).

    This is how a scenario's start and goal reach the grid: ``crs=None`` is the identity (the
    values are only converted to float64 arrays), ``crs="EPSG:4326"`` reads them as lon, lat.
    """
    if crs is None:
        x_arr, y_arr = np.broadcast_arrays(
            np.asarray(xs, dtype=np.float64), np.asarray(ys, dtype=np.float64)
        )
        return x_arr.astype(np.float64, copy=True), y_arr.astype(np.float64, copy=True)
    return transform_points(crs, _grid_crs(grid, f"convert points from {crs}"), xs, ys)
