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
    "track_to_lonlat",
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


def _chebyshev_rows(u: FloatArray) -> FloatArray:
    """``T_0(u) .. T_d(u)`` (``d`` = the track fit's degree) as rows, by the recurrence: one
    table shared by both coordinates, cheaper than ``chebval2d``'s per-call Clenshaw."""
    out = np.empty((_TRACK_DEGREE + 1, u.shape[0]))
    out[0] = 1.0
    out[1] = u
    for k in range(2, _TRACK_DEGREE + 1):
        out[k] = 2.0 * u * out[k - 1] - out[k - 2]
    return out


def _chebyshev_sum(tu: FloatArray, coef: FloatArray, tv: FloatArray) -> FloatArray:
    """``sum_ij coef[i, j] T_i(u) T_j(v)`` per point, one row of ``coef`` at a time (faster
    than one einsum over all three)."""
    total = np.zeros(tu.shape[1])
    for i in range(coef.shape[0]):
        total += tu[i] * (coef[i] @ tv)
    return total


_TRACK_MIN_POINTS = 2048
_TRACK_DEGREE = 7
_TRACK_CHECKS = 64


def track_to_lonlat(
    crs: str, xs: npt.ArrayLike, ys: npt.ArrayLike, *, tolerance_deg: float = 1e-9
) -> tuple[FloatArray, FloatArray]:
    """WGS 84 longitude and latitude (degrees) of the many points of one track given in ``crs``
    (metres), within ``tolerance_deg`` of :func:`transform_points`'s.

    A projection is smooth over a track's extent, so instead of transforming each of tens of
    thousands of samples (0.7 us each through PROJ), a Chebyshev polynomial of degree 7 in x
    and y is fitted to the exact transform of 9 x 9 Chebyshev nodes over the points' bounding
    box, and evaluated at every point. Its error is far below the tolerance (about 1e-9 m over
    tens of kilometres in UTM; ``tests/terrain``): checked against the exact transform of 64
    points spread over the track and the box's extremes, and where it is not within
    ``tolerance_deg`` (a track across the antimeridian, a pole, a wild CRS) every point is
    transformed exactly. Fewer than 2048 points are always transformed exactly.
    """
    x = np.asarray(xs, dtype=np.float64).ravel()
    y = np.asarray(ys, dtype=np.float64).ravel()
    n = x.shape[0]
    if n < _TRACK_MIN_POINTS or not (np.isfinite(x).all() and np.isfinite(y).all()):
        return transform_points(crs, LONLAT, x, y)
    lo = np.array([x.min(), y.min()]) - 1.0  # a margin keeps a straight track's box 2-D
    hi = np.array([x.max(), y.max()]) + 1.0
    m = _TRACK_DEGREE + 2
    nodes = np.cos(np.pi * (np.arange(m) + 0.5) / m)
    gu, gv = (a.ravel() for a in np.meshgrid(nodes, nodes, indexing="ij"))
    mid, half = (lo + hi) / 2.0, (hi - lo) / 2.0
    glon, glat = transform_points(crs, LONLAT, mid[0] + half[0] * gu, mid[1] + half[1] * gv)
    if not (np.isfinite(glon).all() and np.isfinite(glat).all()):
        return transform_points(crs, LONLAT, x, y)
    degrees = [_TRACK_DEGREE, _TRACK_DEGREE]
    basis = np.polynomial.chebyshev.chebvander2d(gu, gv, degrees)
    coef, *_ = np.linalg.lstsq(basis, np.column_stack([glon, glat]), rcond=None)
    shape = (_TRACK_DEGREE + 1, _TRACK_DEGREE + 1)
    tu = _chebyshev_rows((x - mid[0]) / half[0])
    tv = _chebyshev_rows((y - mid[1]) / half[1])
    lon, lat = (_chebyshev_sum(tu, coef[:, k].reshape(shape), tv) for k in (0, 1))
    extremes = [int(np.argmin(x)), int(np.argmax(x)), int(np.argmin(y)), int(np.argmax(y))]
    check = np.unique(np.concatenate([np.linspace(0, n - 1, _TRACK_CHECKS).astype(int), extremes]))
    clon, clat = transform_points(crs, LONLAT, x[check], y[check])
    error = max(float(np.max(np.abs(lon[check] - clon))), float(np.max(np.abs(lat[check] - clat))))
    if not error <= tolerance_deg:
        return transform_points(crs, LONLAT, x, y)
    return np.asarray(lon, np.float64), np.asarray(lat, np.float64)
