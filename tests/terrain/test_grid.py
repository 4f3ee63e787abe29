"""World <-> row/col conversion (agpipe.terrain.grid)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from affine import Affine
from hypothesis import given
from hypothesis import strategies as st
from rasterio.transform import rowcol as rio_rowcol
from rasterio.transform import xy as rio_xy
from rasterio.windows import Window
from rasterio.windows import bounds as rio_window_bounds

from agpipe.errors import PlanningError
from agpipe.terrain.grid import (
    bounds,
    cell_of,
    contains,
    fractional_rowcol,
    rowcol,
    window_bounds,
    xy,
)
from agpipe.types import GridSpec

# 30 m north-up grid, 40 rows x 50 cols, north-west corner at (1000, 5000).
NORTH_UP = GridSpec((30.0, 0.0, 1000.0, 0.0, -30.0, 5000.0), (40, 50), None, 30.0)
# Rotated 30 degrees: the functions must not assume north-up.
_COS, _SIN = math.cos(math.radians(30.0)), math.sin(math.radians(30.0))
ROTATED = GridSpec(
    (10 * _COS, 10 * _SIN, 500.0, 10 * _SIN, -10 * _COS, 800.0), (20, 30), None, 10.0
)


def test_xy_gives_cell_centres_with_row0_north() -> None:
    xs, ys = xy(NORTH_UP, [0, 0, 39], [0, 49, 0])
    np.testing.assert_allclose(xs, [1015.0, 1000.0 + 49.5 * 30.0, 1015.0])
    np.testing.assert_allclose(ys, [4985.0, 4985.0, 5000.0 - 39.5 * 30.0])
    assert ys[2] < ys[0]  # a larger row is further south


def test_rowcol_floors_and_names_axes() -> None:
    rows, cols = rowcol(NORTH_UP, [1000.0, 1029.999, 1030.0], [5000.0, 4970.001, 4970.0])
    assert rows.dtype == np.int64 and cols.dtype == np.int64
    assert rows.tolist() == [0, 0, 1]
    assert cols.tolist() == [0, 0, 1]
    # West of / north of the grid: negative indices, not clipped.
    rows, cols = rowcol(NORTH_UP, 990.0, 5010.0)
    assert (int(rows), int(cols)) == (-1, -1)


def test_scalars_give_zero_d_arrays() -> None:
    x, y = xy(NORTH_UP, 3, 4)
    assert x.shape == () and float(x) == 1000.0 + 4.5 * 30.0 and float(y) == 5000.0 - 3.5 * 30
    r, c = rowcol(NORTH_UP, float(x), float(y))
    assert (int(r), int(c)) == (3, 4)
    assert bool(contains(NORTH_UP, float(x), float(y)))


def test_broadcasting() -> None:
    rows, cols = rowcol(NORTH_UP, np.array([[1001.0, 1031.0]]), 4999.0)
    assert rows.shape == (1, 2) and cols.tolist() == [[0, 1]]


def test_fractional_rowcol_centre_is_half() -> None:
    rows_f, cols_f = fractional_rowcol(NORTH_UP, 1015.0, 4985.0)
    assert float(rows_f) == pytest.approx(0.5) and float(cols_f) == pytest.approx(0.5)


@pytest.mark.parametrize("grid", [NORTH_UP, ROTATED], ids=["north-up", "rotated"])
def test_matches_rasterio(grid: GridSpec) -> None:
    rng = np.random.default_rng(1)
    rows = rng.integers(-5, grid.rows + 5, 200)
    cols = rng.integers(-5, grid.cols + 5, 200)
    t = Affine(*grid.transform)
    xs, ys = xy(grid, rows, cols)
    rx, ry = rio_xy(t, rows, cols, offset="center")
    np.testing.assert_allclose(xs, rx, atol=1e-9)
    np.testing.assert_allclose(ys, ry, atol=1e-9)
    px = xs + rng.uniform(-0.49, 0.49, 200) * grid.cell_size_m * 0.5
    py = ys + rng.uniform(-0.49, 0.49, 200) * grid.cell_size_m * 0.5
    r2, c2 = rowcol(grid, px, py)
    rr, rc = rio_rowcol(t, px, py)
    assert np.array_equal(r2, rr) and np.array_equal(c2, rc)


@given(
    row=st.integers(-100, 10_000),
    col=st.integers(-100, 10_000),
    cell=st.floats(0.01, 1000.0),
    x0=st.floats(-1e7, 1e7),
    y0=st.floats(-1e7, 1e7),
)
def test_round_trip_cell_centres(row: int, col: int, cell: float, x0: float, y0: float) -> None:
    grid = GridSpec((cell, 0.0, x0, 0.0, -cell, y0), (10_000, 10_000), None, cell)
    xs, ys = xy(grid, row, col)
    r, c = rowcol(grid, xs, ys)
    assert (int(r), int(c)) == (row, col)


@given(
    fx=st.floats(0.0, 1.0, exclude_max=True),
    fy=st.floats(0.0, 1.0, exclude_max=True),
    row=st.integers(0, 19),
    col=st.integers(0, 29),
)
def test_any_point_of_a_cell_maps_to_it(fx: float, fy: float, row: int, col: int) -> None:
    # Stay away from the exact edges, where float rounding may pick either neighbour.
    fx, fy = 0.001 + 0.998 * fx, 0.001 + 0.998 * fy
    xs, ys = xy(ROTATED, row + fy - 0.5, col + fx - 0.5)
    r, c = rowcol(ROTATED, xs, ys)
    assert (int(r), int(c)) == (row, col)
    assert bool(contains(ROTATED, xs, ys))


def test_bounds_and_contains_edges() -> None:
    assert bounds(NORTH_UP) == (1000.0, 5000.0 - 40 * 30.0, 1000.0 + 50 * 30.0, 5000.0)
    xmin, ymin, xmax, ymax = bounds(NORTH_UP)
    inside = contains(
        NORTH_UP,
        [xmin, xmax - 1e-6, xmax, xmin, (xmin + xmax) / 2, np.nan],
        [ymax, ymin + 1e-6, ymax, ymin, ymax + 1.0, 4000.0],
    )
    # West and north edges are in, east and south edges out (half-open cells), NaN out.
    assert inside.tolist() == [True, True, False, False, False, False]


def test_window_bounds_are_rasterios_window_edges_and_select_its_cells() -> None:
    t = Affine(*NORTH_UP.transform)
    edges = rio_window_bounds(Window(col_off=7, row_off=3, width=12, height=12), t)
    assert window_bounds(NORTH_UP, 3, 7, 12) == pytest.approx(edges)
    # A quarter-cell margin: exactly the window's cells have their centres inside.
    xmin, ymin, xmax, ymax = window_bounds(NORTH_UP, 3, 7, 12, margin_cells=0.25)
    rows, cols = np.mgrid[0:40, 0:50]
    xs, ys = xy(NORTH_UP, rows.ravel(), cols.ravel())
    inside = (xs >= xmin) & (xs <= xmax) & (ys >= ymin) & (ys <= ymax)
    expected = (rows.ravel() >= 3) & (rows.ravel() < 15) & (cols.ravel() >= 7) & (cols.ravel() < 19)
    np.testing.assert_array_equal(inside, expected)


def test_bounds_of_rotated_grid_holds_every_corner() -> None:
    t = Affine(*ROTATED.transform)
    corners = [(t.a * c + t.b * r + t.c, t.d * c + t.e * r + t.f) for r in (0, 20) for c in (0, 30)]
    xs, ys = [p[0] for p in corners], [p[1] for p in corners]
    assert bounds(ROTATED) == pytest.approx((min(xs), min(ys), max(xs), max(ys)))


def test_cell_of() -> None:
    assert cell_of(NORTH_UP, 1045.0, 4950.0) == (1, 1)
    with pytest.raises(PlanningError, match=r"\(999\.000, 4950\.000\).*x 1000\.000 \.\. 2500\.000"):
        cell_of(NORTH_UP, 999.0, 4950.0)
    with pytest.raises(PlanningError, match="outside the DEM bounds"):
        cell_of(NORTH_UP, float("nan"), 4950.0)


def test_rowcol_refuses_non_finite() -> None:
    with pytest.raises(ValueError, match="non-finite"):
        rowcol(NORTH_UP, [1000.0, np.inf], [4990.0, 4990.0])


def test_degenerate_transform_is_refused() -> None:
    flat = GridSpec((0.0, 0.0, 0.0, 0.0, 0.0, 0.0), (2, 2), None, 1.0)
    with pytest.raises(ValueError, match="not invertible"):
        fractional_rowcol(flat, 0.0, 0.0)
