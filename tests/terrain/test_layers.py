"""Derived terrain layers (agpipe.terrain.layers) on synthetic grids and a real DEM."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage

from agpipe.config import LimitParams
from agpipe.errors import DemError
from agpipe.terrain.dem import load_dem
from agpipe.terrain.grid import xy
from agpipe.terrain.layers import derive_layers, fill_nodata_nearest, flight_base, landable_mask
from agpipe.types import FloatArray, GridSpec, Terrain

CELL_M = 10.0


def terrain_from(fn_or_z: FloatArray, cell: float = CELL_M) -> Terrain:
    rows, cols = fn_or_z.shape
    grid = GridSpec((cell, 0.0, 500.0, 0.0, -cell, 9000.0), (rows, cols), None, cell)
    return Terrain(elevation_m=fn_or_z.astype(np.float64), grid=grid, source="synthetic")


def plane_terrain(gx: float, gy: float, shape: tuple[int, int] = (20, 30)) -> Terrain:
    """z = gx * x + gy * y in world metres, sampled at the cell centres of a north-up grid."""
    empty = terrain_from(np.zeros(shape))
    rows, cols = np.indices(shape)
    xs, ys = xy(empty.grid, rows, cols)
    return terrain_from(gx * xs + gy * ys)


def test_slope_of_a_plane_is_atan_of_its_gradient() -> None:
    layers = derive_layers(plane_terrain(0.1, 0.2))
    np.testing.assert_allclose(layers.gx, 0.1, atol=1e-9)
    np.testing.assert_allclose(layers.gy, 0.2, atol=1e-9)
    expected = math.degrees(math.atan(math.hypot(0.1, 0.2)))
    np.testing.assert_allclose(layers.slope_deg, expected, atol=1e-9)
    # Downslope points to (-0.1, -0.2) east/north: a bearing between south and west.
    bearing = math.degrees(math.atan2(-0.1, -0.2)) % 360.0
    np.testing.assert_allclose(layers.aspect_deg, bearing, atol=1e-9)
    assert 180.0 < bearing < 270.0
    assert layers.cell_size_m == CELL_M


def test_gradient_signs_east_and_north() -> None:
    east = derive_layers(plane_terrain(0.5, 0.0))
    z = east.elevation_m
    assert (z[:, -1] > z[:, 0]).all()  # columns increase eastwards
    assert (east.gx > 0).all() and np.allclose(east.gy, 0.0)
    np.testing.assert_allclose(east.aspect_deg, 270.0)  # water runs west
    north = derive_layers(plane_terrain(0.0, 0.5))
    z = north.elevation_m
    assert (z[0, :] > z[-1, :]).all()  # row 0 is the north edge, the high one here
    assert (north.gy > 0).all() and np.allclose(north.gx, 0.0)
    np.testing.assert_allclose(north.aspect_deg, 180.0)  # water runs south


def test_roughness_is_zero_on_a_plane_and_not_on_noise() -> None:
    flat = derive_layers(plane_terrain(0.3, -0.2))
    np.testing.assert_allclose(flat.roughness_m[1:-1, 1:-1], 0.0, atol=1e-9)
    rng = np.random.default_rng(3)
    noisy = derive_layers(terrain_from(rng.normal(0.0, 2.0, (20, 20))))
    assert np.median(noisy.roughness_m[1:-1, 1:-1]) > 1.0


def test_nodata_stays_nan_in_every_layer_but_flight_base() -> None:
    z = plane_terrain(0.1, 0.0).elevation_m.copy()
    z[5:8, 10:14] = np.nan
    layers = derive_layers(terrain_from(z))
    hole = np.isnan(z)
    assert np.array_equal(layers.valid, ~hole)
    for layer in (layers.gx, layers.gy, layers.slope_deg, layers.aspect_deg, layers.roughness_m):
        assert np.isnan(layer[hole]).all() and np.isfinite(layer[~hole]).all()
    assert np.isfinite(layers.flight_base_m).all()


def test_flight_base_covers_holes_above_the_highest_neighbour() -> None:
    z = np.zeros((9, 9))
    z[2:7, 2:7] = np.nan  # a 5 x 5 hole
    z[1, 4] = 50.0  # one high cell on its north rim
    z[8, 0] = 7.0
    base = flight_base(z)
    assert np.isfinite(base).all()
    # Where a cell has valid neighbours, the base is the highest of them (the cell included).
    valid_max = ndimage.maximum_filter(np.where(np.isfinite(z), z, -np.inf), size=3, mode="nearest")
    has_valid = np.isfinite(valid_max)
    np.testing.assert_array_equal(base[has_valid], valid_max[has_valid])
    assert base[2, 4] == 50.0 and base[2, 2] == 0.0 and base[7, 1] == 7.0
    # Deeper in the hole, the nearest rim's highest terrain carries on inwards.
    assert base[3, 4] == 50.0 and base[4, 4] == 50.0
    assert (base >= np.where(np.isfinite(z), z, -np.inf)).all()


def test_flight_base_of_an_all_nodata_grid() -> None:
    with pytest.raises(DemError, match="no valid cell"):
        flight_base(np.full((3, 3), np.nan))


def test_landable_mask_excludes_steep_cells_and_hole_edges() -> None:
    z = np.zeros((20, 20))
    cols = np.arange(20)
    z[:, 12:] = 2.0 * CELL_M * (cols[12:] - 11)  # 63 degrees east of column 11
    z[5, 5] = np.nan
    layers = derive_layers(terrain_from(z))
    mask = landable_mask(layers, LimitParams(landing_max_slope_deg=15.0))
    assert mask.dtype == np.bool_ and mask.shape == z.shape
    assert mask[15, 3] and mask[10, 8]  # flat, valid, away from everything
    assert not mask[5, 5]  # nodata
    assert not mask[4:7, 4:7].any()  # next to nodata
    assert not mask[:, 13:-1].any()  # steep
    assert not mask[0, :].any() and not mask[:, 0].any()  # the DEM edge: neighbours unknown
    # Raising the limit above the slope makes the steep cells landable.
    steep_ok = landable_mask(layers, LimitParams(landing_max_slope_deg=70.0))
    assert steep_ok[10, 15]


def test_fill_nodata_nearest() -> None:
    z = np.array([[1.0, np.nan, np.nan, 4.0]])
    np.testing.assert_array_equal(fill_nodata_nearest(z), [[1.0, 1.0, 4.0, 4.0]])
    full = np.ones((2, 2))
    copy = fill_nodata_nearest(full)
    assert copy is not full and np.array_equal(copy, full)
    with pytest.raises(DemError):
        fill_nodata_nearest(np.full((2, 2), np.nan))


def test_derive_layers_refuses_empty_and_tiny_grids() -> None:
    with pytest.raises(DemError, match="no valid cell"):
        derive_layers(terrain_from(np.full((4, 4), np.nan)))
    with pytest.raises(DemError, match="1 x 5 cell grid is too small"):
        derive_layers(terrain_from(np.arange(5.0)[None, :]))


def test_layers_of_the_shared_bigtujunga_dem(shared_data: Path) -> None:
    terrain = load_dem(shared_data / "dem" / "bigtujunga_30m.tif")
    layers = derive_layers(terrain)
    # The data manifest gives a median slope of 22 degrees for this DEM.
    assert 21.0 < float(np.nanmedian(layers.slope_deg)) < 23.0
    assert float(np.nanmax(layers.slope_deg)) < 90.0
    assert (layers.flight_base_m >= terrain.elevation_m).all()
