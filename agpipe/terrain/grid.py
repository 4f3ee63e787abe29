"""World x/y <-> grid row/col: the one place agpipe converts between them (pure numpy).

The axis order is in each name, as in rasterio: ``xy(grid, rows, cols)`` and
``rowcol(grid, xs, ys)``. World coordinates are in the grid's CRS (metres for every grid that
:func:`agpipe.terrain.load_dem` returns). The affine ``GridSpec.transform`` maps *fractional*
pixel coordinates to the world: cell ``(r, c)`` covers the fractional indices ``[r, r+1) x
[c, c+1)`` and its centre is ``(r + 0.5, c + 0.5)``. Every function takes scalars or arrays
(broadcast against each other) and returns arrays of the broadcast shape (0-d for scalars,
which ``int()``/``float()`` and numpy indexing accept).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from agpipe.errors import PlanningError
from agpipe.types import FloatArray, GridSpec

__all__ = ["bounds", "cell_of", "contains", "fractional_rowcol", "rowcol", "window_bounds", "xy"]

IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]


def _as_pair(u: npt.ArrayLike, v: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    a, b = np.broadcast_arrays(np.asarray(u, dtype=np.float64), np.asarray(v, dtype=np.float64))
    return a, b


def xy(grid: GridSpec, rows: npt.ArrayLike, cols: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    """World ``(xs, ys)`` of the centres of cells ``(rows, cols)``.

    Indices outside the grid are extrapolated (no check), so a neighbour just beyond the edge
    still has a position.
    """
    r, c = _as_pair(rows, cols)
    a, b, c0, d, e, f = grid.transform
    rc, cc = r + 0.5, c + 0.5
    return a * cc + b * rc + c0, d * cc + e * rc + f


def fractional_rowcol(
    grid: GridSpec, xs: npt.ArrayLike, ys: npt.ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Fractional pixel coordinates ``(rows, cols)`` of world points (cell centres at +0.5).

    Non-finite inputs give NaN. Raises ValueError for a degenerate (non-invertible) transform.
    """
    x, y = _as_pair(xs, ys)
    a, b, c0, d, e, f = grid.transform
    det = a * e - b * d
    if det == 0.0 or not math.isfinite(det):
        raise ValueError(f"grid transform {grid.transform} is not invertible")
    dx, dy = x - c0, y - f
    with np.errstate(invalid="ignore"):  # inf * 0 for a non-finite input: NaN, as documented
        cols = (e * dx - b * dy) / det
        rows = (a * dy - d * dx) / det
    return rows, cols


def rowcol(grid: GridSpec, xs: npt.ArrayLike, ys: npt.ArrayLike) -> tuple[IntArray, IntArray]:
    """Integer ``(rows, cols)`` (int64) of the cells containing world points.

    The index is the floor of the fractional index, so points west of or above the grid get
    negative indices and points beyond the far edges get indices >= shape: check with
    :func:`contains`, or use :func:`cell_of` for one point that must be inside. Raises ValueError
    for non-finite coordinates (they have no cell, and casting NaN to int is undefined).
    """
    rows_f, cols_f = fractional_rowcol(grid, xs, ys)
    if not (np.isfinite(rows_f).all() and np.isfinite(cols_f).all()):
        raise ValueError("rowcol: non-finite coordinate has no cell")
    return np.floor(rows_f).astype(np.int64), np.floor(cols_f).astype(np.int64)


def contains(grid: GridSpec, xs: npt.ArrayLike, ys: npt.ArrayLike) -> BoolArray:
    """True where a world point lies in a cell of the grid (non-finite points: False).

    Cells are half-open, so a point exactly on the east or south edge of a north-up grid is
    outside, as :func:`rowcol` would give it index ``cols`` or ``rows``.
    """
    rows_f, cols_f = fractional_rowcol(grid, xs, ys)
    with np.errstate(invalid="ignore"):
        inside = (rows_f >= 0) & (rows_f < grid.rows) & (cols_f >= 0) & (cols_f < grid.cols)
    return np.asarray(inside, dtype=np.bool_)


def bounds(grid: GridSpec) -> tuple[float, float, float, float]:
    """``(xmin, ymin, xmax, ymax)`` of the grid's outer cell edges in world units."""
    rows = np.array([0.0, 0.0, grid.rows, grid.rows])
    cols = np.array([0.0, grid.cols, 0.0, grid.cols])
    # xy() returns centres; shift back by half a cell to get the corners.
    xs, ys = xy(grid, rows - 0.5, cols - 0.5)
    return float(xs.min()), float(ys.min()), float(xs.max()), float(ys.max())


def window_bounds(
    grid: GridSpec, row0: int, col0: int, size: int, margin_cells: float = 0.5
) -> tuple[float, float, float, float]:
    """``(xmin, ymin, xmax, ymax)`` (world units) of the ``size`` x ``size`` cells from
    ``(row0, col0)``: their centres' extent widened by ``margin_cells`` cells on each side
    (0.5: the window's outer cell edges; less: bounds that select exactly those cells)."""
    xs, ys = xy(grid, [row0, row0 + size - 1], [col0, col0 + size - 1])
    margin = margin_cells * grid.cell_size_m
    return (
        float(min(xs)) - margin,
        float(min(ys)) - margin,
        float(max(xs)) + margin,
        float(max(ys)) + margin,
    )


def cell_of(grid: GridSpec, x: float, y: float) -> tuple[int, int]:
    """``(row, col)`` of the cell containing the world point ``(x, y)``.

    Raises :class:`~agpipe.errors.PlanningError` naming the point and the DEM bounds when the
    point is not finite or lies outside the grid.
    """
    if not (math.isfinite(x) and math.isfinite(y)) or not bool(contains(grid, x, y)):
        xmin, ymin, xmax, ymax = bounds(grid)
        hint = ""
        looks_lonlat = abs(x) <= 180.0 and abs(y) <= 90.0
        if looks_lonlat and max(abs(xmin), abs(xmax), abs(ymin), abs(ymax)) > 1000.0:
            hint = "; the point looks like lon,lat: give it with --crs EPSG:4326"
        raise PlanningError(
            f"point ({x:.3f}, {y:.3f}) is outside the DEM bounds "
            f"x {xmin:.3f} .. {xmax:.3f}, y {ymin:.3f} .. {ymax:.3f}{hint}"
        )
    r, c = rowcol(grid, x, y)
    return int(r), int(c)
