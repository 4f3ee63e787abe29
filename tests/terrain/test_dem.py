"""DEM ingest (agpipe.terrain.dem): fixtures written with rasterio, then the shared real DEMs."""

from __future__ import annotations

import math
import time
import warnings
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
import rasterio
from affine import Affine
from rasterio.crs import CRS
from rasterio.errors import NotGeoreferencedWarning

import agpipe.terrain.dem as dem_module
from agpipe.errors import DemError
from agpipe.terrain.crs import to_lonlat, transform_points
from agpipe.terrain.dem import FOOT_M, US_SURVEY_FOOT_M, load_dem
from agpipe.terrain.grid import bounds as grid_bounds
from agpipe.terrain.grid import xy
from agpipe.types import Terrain

ORIGIN_X, ORIGIN_Y = 380_000.0, 3_800_000.0  # UTM 11N, near bigtujunga


def from_origin(west: float, north: float, xsize: float, ysize: float) -> Affine:
    """North-up transform (rasterio's own helper composes with the deprecated ``*``)."""
    return Affine(xsize, 0.0, west, 0.0, -ysize, north)


def write_tif(
    path: Path,
    z: np.ndarray[Any, Any],
    transform: Affine | None,
    crs: str | CRS | None,
    nodata: float | None = None,
    **extra: Any,
) -> Path:
    """Write ``z`` (rows, cols) as a one-band GeoTIFF; ``transform=None`` writes no geotransform."""
    profile: dict[str, Any] = {
        "driver": "GTiff",
        "height": z.shape[0],
        "width": z.shape[1],
        "count": 1,
        "dtype": z.dtype.name,
        "nodata": nodata,
    }
    if transform is not None:
        profile["transform"] = transform
    if crs is not None:
        profile["crs"] = crs
    profile.update(extra)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NotGeoreferencedWarning)  # no-geotransform fixtures
        with rasterio.open(path, "w", **profile) as dst:
            dst.write(z, 1)
    return path


def plane(xs: np.ndarray[Any, Any], ys: np.ndarray[Any, Any]) -> np.ndarray[Any, Any]:
    """A tilted plane in world metres (rises 0.1 m/m east, 0.05 m/m north)."""
    return 1000.0 + 0.1 * (xs - ORIGIN_X) + 0.05 * (ys - ORIGIN_Y)


def centres(terrain: Terrain) -> tuple[np.ndarray[Any, Any], np.ndarray[Any, Any]]:
    rows, cols = np.indices(terrain.grid.shape)
    return xy(terrain.grid, rows, cols)


@pytest.fixture
def metric_dem(tmp_path: Path) -> Path:
    """40 x 50 int16 DEM, 30 m, EPSG:32611, nodata 32767 with a 5 x 5 hole."""
    t = from_origin(ORIGIN_X, ORIGIN_Y, 30.0, 30.0)
    rows, cols = np.indices((40, 50))
    xs, ys = t.c + (cols + 0.5) * 30.0, t.f - (rows + 0.5) * 30.0
    z = np.round(plane(xs, ys)).astype(np.int16)
    z[10:15, 20:25] = 32767
    return write_tif(tmp_path / "metric.tif", z, t, "EPSG:32611", nodata=32767)


def test_metric_dem_is_read_as_is_with_nodata_nan(metric_dem: Path) -> None:
    terrain = load_dem(metric_dem)
    with rasterio.open(metric_dem) as ds:
        raw = ds.read(1)
    z = terrain.elevation_m
    assert z.dtype == np.float64 and z.shape == (40, 50)
    assert np.array_equal(np.isnan(z), raw == 32767)
    assert np.array_equal(z[raw != 32767], raw[raw != 32767].astype(np.float64))
    assert terrain.grid.transform == (30.0, 0.0, ORIGIN_X, 0.0, -30.0, ORIGIN_Y)
    assert terrain.grid.cell_size_m == 30.0
    assert terrain.grid.crs is not None and CRS.from_wkt(terrain.grid.crs).to_epsg() == 32611
    assert terrain.source == str(metric_dem)
    assert any("25 of 2000 cells are NaN" in n for n in terrain.notes)


def test_float_nan_nodata_and_internal_non_finite(tmp_path: Path) -> None:
    z = np.full((4, 5), 50.0, dtype=np.float32)
    z[0, 0] = np.nan
    z[1, 1] = np.inf
    path = write_tif(tmp_path / "f.tif", z, from_origin(0, 100, 10, 10), "EPSG:32611", np.nan)
    out = load_dem(path).elevation_m
    assert np.isnan(out[0, 0]) and np.isnan(out[1, 1]) and np.isfinite(out).sum() == 18


def test_band_scale_and_offset_are_applied(tmp_path: Path) -> None:
    z = np.array([[0, 10], [20, 30]], dtype=np.int16)
    path = tmp_path / "scaled.tif"
    profile = dict(driver="GTiff", height=2, width=2, count=1, dtype="int16", crs="EPSG:32611")
    with rasterio.open(path, "w", transform=from_origin(0, 20, 10, 10), **profile) as dst:
        dst.scales, dst.offsets = (0.5,), (100.0,)
        dst.write(z, 1)
    terrain = load_dem(path)
    np.testing.assert_array_equal(terrain.elevation_m, [[100.0, 105.0], [110.0, 115.0]])
    assert any("scale 0.5" in n for n in terrain.notes)


# ---------------------------------------------------------------- geographic -> UTM


@pytest.fixture
def geographic_dem(tmp_path: Path) -> Path:
    """60 x 80 px, 3 arc-second lon/lat grid near the Oetztal, linear in lon/lat, with a hole."""
    res = 1.0 / 1200.0
    t = from_origin(10.85, 46.9, res, res)
    rows, cols = np.indices((60, 80))
    lon, lat = t.c + (cols + 0.5) * res, t.f - (rows + 0.5) * res
    z = (2000.0 + 30000.0 * (lon - 10.85) + 20000.0 * (lat - 46.9)).astype(np.float32)
    z[20:35, 30:50] = -9999.0
    return write_tif(tmp_path / "geo.tif", z, t, "EPSG:4326", nodata=-9999.0)


def geo_value(lon: np.ndarray[Any, Any], lat: np.ndarray[Any, Any]) -> np.ndarray[Any, Any]:
    return 2000.0 + 30000.0 * (lon - 10.85) + 20000.0 * (lat - 46.9)


def test_geographic_dem_is_reprojected_to_its_utm_zone(geographic_dem: Path) -> None:
    terrain = load_dem(geographic_dem)
    grid = terrain.grid
    assert grid.crs is not None and CRS.from_wkt(grid.crs).to_epsg() == 32632
    a, b, _, d, e, _ = grid.transform
    assert b == 0.0 and d == 0.0 and a == -e == grid.cell_size_m  # north-up, square
    # 3 arc-seconds at 46.9 N: 63.3 m east-west, 92.6 m north-south; the cell lies between.
    assert 63.0 < grid.cell_size_m < 93.0
    assert any("EPSG:32632" in n and "UTM zone" in n for n in terrain.notes)
    xs, ys = centres(terrain)
    lon, lat = to_lonlat(grid, xs, ys)
    expected = geo_value(lon, lat)
    # Source pixel of every cell centre: compare only cells away from the hole and the edges,
    # where bilinear interpolation of a function linear in lon/lat is exact.
    src_col, src_row = (lon - 10.85) * 1200.0, (46.9 - lat) * 1200.0
    far_from_hole = (src_row < 18) | (src_row > 37) | (src_col < 28) | (src_col > 52)
    interior = (src_row > 1) & (src_row < 59) & (src_col > 1) & (src_col < 79)
    check = far_from_hole & interior
    assert check.sum() > 1000
    # GDAL's warper interpolates the lon/lat <-> UTM mapping along scanlines (rasterio sets its
    # error bound, 1/8 pixel); here it stays under 1/100 pixel, 0.25 m at 25 m per pixel.
    np.testing.assert_allclose(terrain.elevation_m[check], expected[check], atol=0.25)
    # Deep inside the hole the cells stay nodata; outside the lon/lat footprint too.
    deep_hole = (src_row > 22) & (src_row < 33) & (src_col > 32) & (src_col < 48)
    assert deep_hole.sum() > 20 and np.isnan(terrain.elevation_m[deep_hole]).all()
    # (0.1 pixel of slack for the warper's approximate projection, as above)
    outside = (src_row < -0.1) | (src_row > 60.1) | (src_col < -0.1) | (src_col > 80.1)
    assert np.isnan(terrain.elevation_m[outside]).all()


def test_geographic_with_resolution(geographic_dem: Path) -> None:
    terrain = load_dem(geographic_dem, resolution_m=200.0)
    assert terrain.grid.cell_size_m == 200.0
    assert any("average" in n for n in terrain.notes)  # coarser than both pixel sides


def test_geographic_window_equals_full_read(geographic_dem: Path) -> None:
    full = load_dem(geographic_dem)
    x0, y0 = xy(full.grid, 10, 12)
    win = load_dem(
        geographic_dem, bounds=(float(x0), float(y0) - 900.0, float(x0) + 1200.0, float(y0))
    )
    r0, c0 = _offset(full, win)
    part = full.elevation_m[r0 : r0 + win.grid.rows, c0 : c0 + win.grid.cols]
    # Equal up to GDAL's scanline approximation of the projection (see the test above).
    np.testing.assert_allclose(win.elevation_m, part, atol=0.25, equal_nan=True)


# ---------------------------------------------------------------- feet


@pytest.mark.parametrize(
    ("epsg", "foot"), [(2229, US_SURVEY_FOOT_M), (2222, FOOT_M)], ids=["us-ft", "ft"]
)
def test_feet_crs_is_converted_to_metres(tmp_path: Path, epsg: int, foot: float) -> None:
    # EPSG:2229 California zone 5 (US survey ft); EPSG:2222 Arizona East (international ft).
    x0, y0 = (6_500_000.0, 1_900_000.0) if epsg == 2229 else (700_000.0, 1_000_000.0)
    z_ft = np.linspace(3000.0, 4000.0, 30 * 40).reshape(30, 40).astype(np.float32)
    path = write_tif(tmp_path / "ft.tif", z_ft, from_origin(x0, y0, 100.0, 100.0), f"EPSG:{epsg}")
    terrain = load_dem(path)
    grid = terrain.grid
    assert grid.cell_size_m == pytest.approx(100.0 * foot, rel=1e-12)
    assert grid.transform == pytest.approx(
        (100 * foot, 0.0, x0 * foot, 0.0, -100 * foot, y0 * foot)
    )
    crs = CRS.from_wkt(grid.crs or "")
    assert crs.linear_units_factor[1] == 1.0
    # Same place on Earth: a cell centre in metres equals the file's centre in feet.
    lon, lat = to_lonlat(grid, *xy(grid, 7, 9))
    lon_ft, lat_ft = transform_points(f"EPSG:{epsg}", "EPSG:4326", x0 + 950.0, y0 - 750.0)
    assert float(lon) == pytest.approx(float(lon_ft), abs=1e-9)
    assert float(lat) == pytest.approx(float(lat_ft), abs=1e-9)
    # auto: elevation follows the horizontal unit (feet), and says so.
    np.testing.assert_allclose(terrain.elevation_m, z_ft.astype(np.float64) * foot, rtol=1e-12)
    assert any("elevation converted from feet" in n for n in terrain.notes)
    assert any("converted to metres" in n for n in terrain.notes)
    kept = load_dem(path, elevation_unit="m")
    np.testing.assert_allclose(kept.elevation_m, z_ft, rtol=1e-12)
    assert kept.grid == grid


def test_declared_band_unit_beats_the_feet_rule(tmp_path: Path) -> None:
    z = np.full((3, 3), 500.0, dtype=np.float32)
    path = tmp_path / "ft_m.tif"
    write_tif(path, z, from_origin(6_500_000.0, 1_900_000.0, 100.0, 100.0), "EPSG:2229")
    with rasterio.open(path, "r+") as ds:
        ds.set_band_unit(1, "metre")
    assert np.all(load_dem(path).elevation_m == 500.0)
    assert np.allclose(load_dem(path, elevation_unit="us-ft").elevation_m, 500 * US_SURVEY_FOOT_M)


def test_compound_crs_vertical_unit(tmp_path: Path) -> None:
    # UTM 11N + NAVD88 height in international feet: metres across, feet up.
    z = np.full((3, 4), 100.0, dtype=np.float32)
    crs = CRS.from_string("EPSG:32611+8228")
    terrain = load_dem(write_tif(tmp_path / "cmp.tif", z, from_origin(0, 30, 10, 10), crs))
    np.testing.assert_allclose(terrain.elevation_m, 100.0 * FOOT_M)
    assert CRS.from_wkt(terrain.grid.crs or "").to_epsg() == 32611  # horizontal part only
    assert terrain.grid.cell_size_m == 10.0
    assert any("compound CRS" in n for n in terrain.notes)


def test_explicit_elevation_unit_on_a_metric_crs(metric_dem: Path) -> None:
    metres = load_dem(metric_dem)
    feet = load_dem(metric_dem, elevation_unit="ft")
    np.testing.assert_allclose(feet.elevation_m, metres.elevation_m * FOOT_M, equal_nan=True)
    assert any("from ft to m" in n for n in feet.notes)


# ---------------------------------------------------------------- no usable CRS


def test_no_crs_is_refused_without_cell_size(tmp_path: Path) -> None:
    path = write_tif(tmp_path / "nocrs.tif", np.ones((6, 8), np.float32), None, None)
    with pytest.raises(DemError, match=r"nocrs\.tif has no usable CRS.*cell_size_m"):
        load_dem(path)


def test_no_crs_no_geotransform_with_cell_size(tmp_path: Path) -> None:
    z = np.arange(48, dtype=np.float32).reshape(6, 8)
    path = write_tif(tmp_path / "nocrs.tif", z, None, None)
    terrain = load_dem(path, cell_size_m=5.0)
    assert terrain.grid.crs is None and terrain.grid.cell_size_m == 5.0
    assert terrain.grid.transform == (5.0, 0.0, 0.0, 0.0, -5.0, 30.0)
    assert grid_bounds(terrain.grid) == (0.0, 0.0, 40.0, 30.0)
    np.testing.assert_array_equal(terrain.elevation_m, z)
    (note,) = [n for n in terrain.notes if "given explicitly" in n]
    assert "no CRS" in note and "no geotransform" in note


def test_no_crs_with_geotransform_keeps_its_origin(tmp_path: Path) -> None:
    z = np.ones((6, 8), np.float32)
    path = write_tif(tmp_path / "g.tif", z, from_origin(1000.0, 2000.0, 2.0, 2.5), None)
    terrain = load_dem(path, cell_size_m=3.0)
    assert terrain.grid.transform == (3.0, 0.0, 1000.0, 0.0, -3.0, 2000.0)
    assert any("pixel 2 x 2.5 file units" in n for n in terrain.notes)
    with pytest.raises(DemError, match="no CRS"):
        load_dem(path, cell_size_m=3.0, bounds=(0, 0, 1, 1), bounds_crs="EPSG:4326")


def test_no_crs_can_be_resampled(tmp_path: Path) -> None:
    rows, cols = np.indices((20, 20))
    z = (10.0 * cols + 3.0 * rows).astype(np.float64)
    path = write_tif(tmp_path / "r.tif", z, None, None)
    terrain = load_dem(path, cell_size_m=10.0, resolution_m=20.0)
    assert terrain.grid.shape == (10, 10) and terrain.grid.crs is None
    # Average of each 2 x 2 block of a plane is the plane at the block centre.
    np.testing.assert_allclose(terrain.elevation_m, z.reshape(10, 2, 10, 2).mean(axis=(1, 3)))


def test_cell_size_on_a_georeferenced_dem(metric_dem: Path) -> None:
    assert any("agrees" in n for n in load_dem(metric_dem, cell_size_m=30.1).notes)
    with pytest.raises(DemError, match="only for rasters without a usable CRS"):
        load_dem(metric_dem, cell_size_m=10.0)


# ---------------------------------------------------------------- resampling


def test_resample_to_12_m_refines_bilinear(metric_dem: Path) -> None:
    full = load_dem(metric_dem)
    fine = load_dem(metric_dem, resolution_m=12.0)
    assert fine.grid.cell_size_m == 12.0 and fine.grid.shape == (100, 125)
    assert grid_bounds(fine.grid) == grid_bounds(full.grid)  # same footprint: 1200 x 1500 m
    assert any("bilinear" in n and "resolution_m" in n for n in fine.notes)
    lo, hi = np.nanmin(full.elevation_m), np.nanmax(full.elevation_m)
    assert lo - 1.0 <= np.nanmin(fine.elevation_m) and np.nanmax(fine.elevation_m) <= hi + 1.0
    assert np.nanmax(fine.elevation_m) - np.nanmin(fine.elevation_m) > 0.95 * (hi - lo)
    # Between source pixel centres and away from the hole, bilinear reproduces the plane (the
    # fixture rounds it to whole metres).
    xs, ys = centres(fine)
    dx, dy = xs - ORIGIN_X, ORIGIN_Y - ys
    inside = (dx > 15) & (dx < 1485) & (dy > 15) & (dy < 1185)
    near_hole = (dx > 570) & (dx < 780) & (dy > 270) & (dy < 480)
    check = inside & ~near_hole
    assert np.isfinite(fine.elevation_m[check]).all()
    np.testing.assert_allclose(fine.elevation_m[check], plane(xs, ys)[check], atol=0.5)
    hole = (dx > 630) & (dx < 720) & (dy > 330) & (dy < 420)
    assert np.isnan(fine.elevation_m[hole]).all()


def test_resample_coarser_averages(metric_dem: Path) -> None:
    full = load_dem(metric_dem).elevation_m
    coarse = load_dem(metric_dem, resolution_m=60.0)
    assert coarse.grid.shape == (20, 25)
    assert any("average" in n for n in coarse.notes)
    blocks = full.reshape(20, 2, 25, 2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # mean of all-nodata blocks
        means = np.nanmean(blocks, axis=(1, 3))  # the average of the valid pixels
    # A coarse cell is nodata unless more than half of it has data. The 5 x 5 pixel hole
    # (rows 10-14, cols 20-24) covers 2 x 2 blocks fully, 4 by half (nodata too) and 1 by a
    # quarter (kept, the average of its 3 valid pixels).
    data_fraction = np.isfinite(blocks).mean(axis=(1, 3))
    means[data_fraction <= 0.5] = np.nan
    assert np.isnan(means).sum() == 8
    np.testing.assert_allclose(coarse.elevation_m, means, atol=1e-6, equal_nan=True)


def test_resolution_equal_to_source_changes_nothing(metric_dem: Path) -> None:
    same = load_dem(metric_dem, resolution_m=30.0)
    np.testing.assert_array_equal(same.elevation_m, load_dem(metric_dem).elevation_m)
    assert not any("resampled" in n for n in same.notes)


def test_non_square_pixels_are_made_square(tmp_path: Path) -> None:
    t = from_origin(ORIGIN_X, ORIGIN_Y, 20.0, 30.0)
    rows, cols = np.indices((40, 60))
    z = plane(t.c + (cols + 0.5) * 20.0, t.f - (rows + 0.5) * 30.0)
    terrain = load_dem(write_tif(tmp_path / "ns.tif", z, t, "EPSG:32611"))
    assert terrain.grid.cell_size_m == pytest.approx(math.sqrt(600.0))
    assert terrain.grid.transform[0] == -terrain.grid.transform[4]
    assert any("not square" in n for n in terrain.notes)
    xs, ys = centres(terrain)
    dx, dy = xs - ORIGIN_X, ORIGIN_Y - ys
    between = (dx > 10) & (dx < 1190) & (dy > 15) & (dy < 1185)  # of source pixel centres
    assert np.isfinite(terrain.elevation_m).all() and between.mean() > 0.9
    np.testing.assert_allclose(terrain.elevation_m[between], plane(xs, ys)[between], atol=1e-6)


def test_rotated_grid_is_warped_north_up(tmp_path: Path) -> None:
    c, s = math.cos(math.radians(20.0)), math.sin(math.radians(20.0))
    t = Affine(10 * c, 10 * s, ORIGIN_X, 10 * s, -10 * c, ORIGIN_Y)
    rows, cols = np.indices((50, 50))
    z = plane(
        t.a * (cols + 0.5) + t.b * (rows + 0.5) + t.c, t.d * (cols + 0.5) + t.e * (rows + 0.5) + t.f
    )
    terrain = load_dem(write_tif(tmp_path / "rot.tif", z, t, "EPSG:32611"))
    a, b, _, d, e, _ = terrain.grid.transform
    assert (b, d) == (0.0, 0.0) and a == -e == pytest.approx(10.0)
    assert any("not north-up" in n for n in terrain.notes)
    xs, ys = centres(terrain)
    ok = np.isfinite(terrain.elevation_m)
    assert 0.5 < ok.mean() < 0.95  # a rotated square fills part of its bounding box
    # Cells whose centre lies between source pixel centres reproduce the plane exactly.
    inv = ~t
    src_col, src_row = inv.a * xs + inv.b * ys + inv.c, inv.d * xs + inv.e * ys + inv.f
    between = (src_col > 0.5) & (src_col < 49.5) & (src_row > 0.5) & (src_row < 49.5)
    assert ok[between].all() and between.sum() > 0.8 * ok.sum()
    np.testing.assert_allclose(terrain.elevation_m[between], plane(xs, ys)[between], atol=1e-6)


# ---------------------------------------------------------------- windows


def _offset(full: Terrain, part: Terrain) -> tuple[int, int]:
    """Row/col of ``part``'s first cell in ``full`` (the grids must be aligned)."""
    r = (full.grid.transform[5] - part.grid.transform[5]) / full.grid.cell_size_m
    c = (part.grid.transform[2] - full.grid.transform[2]) / full.grid.cell_size_m
    assert abs(r - round(r)) < 1e-6 and abs(c - round(c)) < 1e-6, "window is not aligned"
    return round(r), round(c)


def test_window_equals_the_same_cells_of_a_full_read(metric_dem: Path) -> None:
    full = load_dem(metric_dem)
    box = (ORIGIN_X + 400.0, ORIGIN_Y - 700.0, ORIGIN_X + 800.0, ORIGIN_Y - 250.0)
    win = load_dem(metric_dem, bounds=box)
    # Cells meeting the box: cols 13..26, rows 8..23.
    assert win.grid.shape == (16, 14)
    np.testing.assert_array_equal(win.elevation_m, full.elevation_m[8:24, 13:27])
    assert win.grid.transform == (30.0, 0.0, ORIGIN_X + 390.0, 0.0, -30.0, ORIGIN_Y - 240.0)
    assert any("windowed read" in n for n in win.notes)
    wider = load_dem(metric_dem, bounds=box, margin_m=60.0)
    assert wider.grid.shape == (20, 18)
    np.testing.assert_array_equal(wider.elevation_m, full.elevation_m[6:26, 11:29])


def test_window_is_clipped_to_the_dem(metric_dem: Path) -> None:
    full = load_dem(metric_dem)
    win = load_dem(
        metric_dem, bounds=(ORIGIN_X - 500.0, ORIGIN_Y - 100.0, ORIGIN_X + 50.0, ORIGIN_Y + 500.0)
    )
    assert win.grid.shape == (4, 2)
    np.testing.assert_array_equal(win.elevation_m, full.elevation_m[:4, :2])
    assert any("clipped" in n for n in win.notes)


def test_point_bounds_with_margin(metric_dem: Path) -> None:
    x, y = ORIGIN_X + 615.0, ORIGIN_Y - 615.0  # centre of cell (20, 20)
    win = load_dem(metric_dem, bounds=(x, y, x, y), margin_m=30.0)
    assert win.grid.shape == (3, 3)
    assert load_dem(metric_dem, bounds=(x, y, x, y)).grid.shape == (1, 1)


def test_window_in_lonlat(metric_dem: Path) -> None:
    full = load_dem(metric_dem)
    lon, lat = to_lonlat(full.grid, *xy(full.grid, [5, 30], [5, 40]))
    box = (float(lon.min()), float(lat.min()), float(lon.max()), float(lat.max()))
    win = load_dem(metric_dem, bounds=box, bounds_crs="EPSG:4326")
    r0, c0 = _offset(full, win)
    assert r0 <= 5 and c0 <= 5 and r0 + win.grid.rows > 30 and c0 + win.grid.cols > 40
    part = full.elevation_m[r0 : r0 + win.grid.rows, c0 : c0 + win.grid.cols]
    np.testing.assert_array_equal(win.elevation_m, part)


def test_resampled_window_equals_full_resample(metric_dem: Path) -> None:
    full = load_dem(metric_dem, resolution_m=12.0)
    box = (ORIGIN_X + 300.0, ORIGIN_Y - 900.0, ORIGIN_X + 700.0, ORIGIN_Y - 500.0)
    win = load_dem(metric_dem, resolution_m=12.0, bounds=box)
    r0, c0 = _offset(full, win)
    part = full.elevation_m[r0 : r0 + win.grid.rows, c0 : c0 + win.grid.cols]
    np.testing.assert_allclose(win.elevation_m, part, atol=1e-9, equal_nan=True)


def test_window_outside_the_dem(metric_dem: Path) -> None:
    box = (0.0, 0.0, 10.0, 10.0)
    with pytest.raises(DemError, match=r"metric\.tif.*\(0\.0, 0\.0, 10\.0, 10\.0\).*outside"):
        load_dem(metric_dem, bounds=box)
    with pytest.raises(DemError, match=r"metric\.tif.*outside"):
        load_dem(metric_dem, bounds=(100.0, 0.0, 101.0, 1.0), bounds_crs="EPSG:4326")


def test_window_with_no_valid_cell(metric_dem: Path) -> None:
    # Cells (10..14, 20..24) are the nodata hole.
    box = (ORIGIN_X + 605.0, ORIGIN_Y - 445.0, ORIGIN_X + 745.0, ORIGIN_Y - 305.0)
    with pytest.raises(DemError, match=r"metric\.tif inside bounds .*holds no valid cell"):
        load_dem(metric_dem, bounds=box)


def test_window_reads_only_the_window(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    z = np.arange(1000 * 1000, dtype=np.int32).reshape(1000, 1000)
    path = write_tif(
        tmp_path / "big.tif", z, from_origin(0.0, 10_000.0, 10.0, 10.0), "EPSG:32611",
        tiled=True, blockxsize=256, blockysize=256,
    )  # fmt: skip
    windows: list[Any] = []

    class SpyDataset:
        def __init__(self, ds: Any) -> None:
            self._ds = ds

        def __getattr__(self, name: str) -> Any:
            return getattr(self._ds, name)

        def read(self, *args: Any, **kwargs: Any) -> Any:
            windows.append(kwargs.get("window"))
            return self._ds.read(*args, **kwargs)

        def __enter__(self) -> SpyDataset:
            return self

        def __exit__(self, *exc: object) -> None:
            self._ds.close()

    monkeypatch.setattr(
        dem_module, "rasterio", SimpleNamespace(open=lambda p: SpyDataset(rasterio.open(p)))
    )
    win = load_dem(path, bounds=(5000.0, 5000.0, 5500.0, 5300.0))
    assert win.grid.shape == (30, 50)
    assert len(windows) == 1 and windows[0] is not None
    assert windows[0].width * windows[0].height == 30 * 50
    np.testing.assert_array_equal(win.elevation_m, z[470:500, 500:550])


# ---------------------------------------------------------------- bad input


def test_unreadable_files_name_the_file(tmp_path: Path, metric_dem: Path) -> None:
    garbage = tmp_path / "garbage.tif"
    garbage.write_bytes(b"this is not a raster\n" * 10)
    with pytest.raises(DemError, match=r"garbage\.tif"):
        load_dem(garbage)
    with pytest.raises(DemError, match=r"missing\.tif"):
        load_dem(tmp_path / "missing.tif")
    truncated = tmp_path / "truncated.tif"
    truncated.write_bytes(metric_dem.read_bytes()[:2000])
    with pytest.raises(DemError, match=r"truncated\.tif"):
        load_dem(truncated)


def test_all_nodata_dem(tmp_path: Path) -> None:
    path = write_tif(
        tmp_path / "empty.tif", np.full((3, 3), -1.0, np.float32), from_origin(0, 30, 10, 10),
        "EPSG:32611", nodata=-1.0,
    )  # fmt: skip
    with pytest.raises(DemError, match=r"empty\.tif holds no valid cell"):
        load_dem(path)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"elevation_unit": "yards"}, "elevation_unit 'yards'"),
        ({"resolution_m": -1.0}, "resolution must be a positive"),
        ({"cell_size_m": float("nan")}, "cell size must be a positive"),
        ({"margin_m": -5.0}, "margin_m"),
        ({"bounds": (10.0, 0.0, 0.0, 10.0)}, "bounds"),
        ({"bounds": (0.0, 0.0, float("inf"), 10.0)}, "bounds"),
    ],
)
def test_bad_arguments(metric_dem: Path, kwargs: dict[str, Any], match: str) -> None:
    with pytest.raises(DemError, match=match):
        load_dem(metric_dem, **kwargs)


def test_unknown_bounds_crs(metric_dem: Path) -> None:
    with pytest.raises(DemError, match="EPSG:999999"):
        load_dem(metric_dem, bounds=(0, 0, 1, 1), bounds_crs="EPSG:999999")


# ---------------------------------------------------------------- the shared real DEMs


def _timed(path: Path, **kwargs: Any) -> Terrain:
    start = time.perf_counter()
    terrain = load_dem(path, **kwargs)
    # Loose bound: these are small files and must never take seconds to ingest.
    assert time.perf_counter() - start < 5.0
    return terrain


def test_shared_bigtujunga(shared_data: Path) -> None:
    path = shared_data / "dem" / "bigtujunga_30m.tif"
    terrain = _timed(path)
    with rasterio.open(path) as ds:
        assert ds.nodata == 32767
        raw = ds.read(1)
    assert terrain.grid.shape == (643, 1197) and terrain.grid.cell_size_m == 30.0
    assert CRS.from_wkt(terrain.grid.crs or "").to_epsg() == 32611
    assert np.array_equal(np.isnan(terrain.elevation_m), raw == 32767)
    assert np.nanmin(terrain.elevation_m) == 315.0 and np.nanmax(terrain.elevation_m) == 2295.0
    fine = _timed(path, resolution_m=12.0)
    assert fine.grid.cell_size_m == 12.0
    # 1607.5 x 2992.5 cells of 12 m: the half cells at the far edges would be centred on the
    # edge of the data and are left out, so no cell is NaN.
    assert fine.grid.shape == (1607, 2992)
    assert not np.isnan(fine.elevation_m).any()
    assert 315.0 <= np.nanmin(fine.elevation_m) < 330.0
    assert 2280.0 < np.nanmax(fine.elevation_m) <= 2295.0


def test_shared_bigtujunga_window_in_lonlat(shared_data: Path) -> None:
    path = shared_data / "dem" / "bigtujunga_30m.tif"
    full = load_dem(path)
    win = load_dem(path, bounds=(-118.2, 34.3, -118.15, 34.33), bounds_crs="EPSG:4326", margin_m=90)
    r0, c0 = _offset(full, win)
    assert win.grid.rows < 200 and win.grid.cols < 200
    part = full.elevation_m[r0 : r0 + win.grid.rows, c0 : c0 + win.grid.cols]
    np.testing.assert_array_equal(win.elevation_m, part)


def test_shared_south_glacier(shared_data: Path) -> None:
    terrain = _timed(shared_data / "dem" / "south_glacier_20m.tif")
    assert terrain.grid.shape == (300, 248) and terrain.grid.cell_size_m == 20.0
    assert CRS.from_wkt(terrain.grid.crs or "").to_epsg() == 32607
    assert terrain.elevation_m.dtype == np.float64
    assert 1684.0 < np.nanmin(terrain.elevation_m) < 1685.0
    assert 3165.0 < np.nanmax(terrain.elevation_m) < 3166.0


def test_shared_oetztal_comes_out_in_utm(shared_data: Path) -> None:
    terrain = _timed(shared_data / "dem" / "oetztal_srtm_3arcsec.tif")
    assert CRS.from_wkt(terrain.grid.crs or "").to_epsg() == 32632
    assert 60.0 < terrain.grid.cell_size_m < 95.0
    z = terrain.elevation_m
    assert 387.0 - 1.0 <= np.nanmin(z) < 400.0
    assert 3650.0 < np.nanmax(z) <= 3727.0 + 1.0
    assert np.isfinite(z).mean() > 0.9  # only the corners of the rotated footprint are NaN
    assert any("reprojected from EPSG:4326" in n for n in terrain.notes)


def test_shared_whitebox_needs_a_cell_size(shared_data: Path) -> None:
    path = shared_data / "dem" / "whitebox_localcs_DEM.tif"
    with pytest.raises(DemError, match=r"whitebox_localcs_DEM\.tif has no usable CRS.*LOCAL_CS"):
        load_dem(path)
    terrain = _timed(path, cell_size_m=90.0)
    assert terrain.grid.crs is None and terrain.grid.cell_size_m == 90.0
    assert terrain.grid.shape == (188, 237)
    (note,) = [n for n in terrain.notes if "given explicitly" in n]
    assert "LOCAL_CS" in note and "89.98" in note
    assert np.nanmin(terrain.elevation_m) > 212.0 and np.nanmax(terrain.elevation_m) < 1234.0
