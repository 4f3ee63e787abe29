"""CRS helpers (agpipe.terrain.crs)."""

from __future__ import annotations

import numpy as np
import pytest

from agpipe.errors import DemError
from agpipe.terrain.crs import (
    from_lonlat,
    points_to_grid_crs,
    to_lonlat,
    track_to_lonlat,
    transform_points,
    utm_crs_for,
)
from agpipe.types import GridSpec

UTM11 = GridSpec((30.0, 0.0, 376000.0, 0.0, -30.0, 3808000.0), (10, 10), "EPSG:32611", 30.0)
NO_CRS = GridSpec((1.0, 0.0, 0.0, 0.0, -1.0, 10.0), (10, 10), None, 1.0)


@pytest.mark.parametrize(
    ("lon", "lat", "expected"),
    [
        (-118.2, 34.3, "EPSG:32611"),  # San Gabriel Mountains (bigtujunga)
        (10.87, 46.84, "EPSG:32632"),  # Oetztal
        (-70.6, -33.4, "EPSG:32719"),  # Santiago: southern hemisphere
        (0.0, 0.0, "EPSG:32631"),  # equator belongs to the north
        (-180.0, 10.0, "EPSG:32601"),
        (179.999, 10.0, "EPSG:32660"),
        (180.0, 10.0, "EPSG:32601"),  # wrapped to -180
        (5.99, 60.0, "EPSG:32631"),  # plain zones: no Norway exception
        (6.0, 60.0, "EPSG:32632"),
    ],
)
def test_utm_crs_for(lon: float, lat: float, expected: str) -> None:
    assert utm_crs_for(lon, lat) == expected


@pytest.mark.parametrize(("lon", "lat"), [(0.0, 85.0), (0.0, -80.5), (float("nan"), 0.0)])
def test_utm_crs_for_refuses_points_outside_utm(lon: float, lat: float) -> None:
    with pytest.raises(DemError):
        utm_crs_for(lon, lat)


def test_transform_points_known_values() -> None:
    # The central meridian of zone 11 (-117) on the equator is easting 500 000 m, northing 0.
    xs, ys = transform_points("EPSG:4326", "EPSG:32611", [-117.0, -117.0], [0.0, 10.0])
    assert xs[0] == pytest.approx(500_000.0, abs=1e-6)
    assert ys[0] == pytest.approx(0.0, abs=1e-6)
    assert xs[1] == pytest.approx(500_000.0, abs=1e-6)
    # WGS 84 meridian arc from the equator to 10 N (1 105 854.83 m) times k0 = 0.9996.
    assert ys[1] == pytest.approx(1_105_854.83 * 0.9996, abs=0.1)


def test_transform_points_keeps_shape_and_round_trips() -> None:
    rng = np.random.default_rng(0)
    lon = rng.uniform(-119.0, -117.5, (3, 4))
    lat = rng.uniform(33.0, 35.0, (3, 4))
    xs, ys = transform_points("EPSG:4326", "EPSG:32611", lon, lat)
    assert xs.shape == (3, 4) and xs.dtype == np.float64
    lon2, lat2 = transform_points("EPSG:32611", "EPSG:4326", xs, ys)
    np.testing.assert_allclose(lon2, lon, atol=1e-9)
    np.testing.assert_allclose(lat2, lat, atol=1e-9)


def test_transform_points_scalar_and_identity() -> None:
    x, y = transform_points("EPSG:32611", "EPSG:32611", 1.0, 2.0)
    assert x.shape == () and float(x) == 1.0 and float(y) == 2.0


def test_unknown_crs_is_a_dem_error_naming_it() -> None:
    with pytest.raises(DemError, match="EPSG:999999"):
        transform_points("EPSG:999999", "EPSG:4326", [0.0], [0.0])


def test_lonlat_round_trip_on_a_grid() -> None:
    lons, lats = to_lonlat(UTM11, [376015.0, 376285.0], [3807985.0, 3807715.0])
    assert np.all((lons > -119) & (lons < -118)) and np.all((lats > 34) & (lats < 35))
    xs, ys = from_lonlat(UTM11, lons, lats)
    np.testing.assert_allclose(xs, [376015.0, 376285.0], atol=1e-6)
    np.testing.assert_allclose(ys, [3807985.0, 3807715.0], atol=1e-6)


def test_lonlat_needs_a_crs() -> None:
    with pytest.raises(DemError, match="no CRS"):
        to_lonlat(NO_CRS, 1.0, 1.0)
    with pytest.raises(DemError, match="no CRS"):
        from_lonlat(NO_CRS, 1.0, 1.0)
    with pytest.raises(DemError, match="no CRS"):
        points_to_grid_crs(NO_CRS, 1.0, 1.0, "EPSG:4326")


def test_points_to_grid_crs() -> None:
    xs, ys = points_to_grid_crs(NO_CRS, [1, 2], [3, 4], None)
    assert xs.dtype == np.float64 and xs.tolist() == [1.0, 2.0] and ys.tolist() == [3.0, 4.0]
    lon, lat = -118.25, 34.4
    xs, ys = points_to_grid_crs(UTM11, lon, lat, "EPSG:4326")
    ex, ey = from_lonlat(UTM11, lon, lat)
    assert float(xs) == float(ex) and float(ys) == float(ey)


@pytest.mark.parametrize("extent_m", [50.0, 5_000.0, 60_000.0])
def test_track_to_lonlat_is_within_a_nanodegree_of_proj(extent_m: float) -> None:
    # A winding 36,000-sample track (an hour at 10 Hz) in UTM 11N: the fitted polynomial
    # against PROJ's per-point transform.
    t = np.linspace(0.0, 1.0, 36_000)
    xs = 400_000.0 + extent_m * (t + 0.3 * np.sin(25.0 * t))
    ys = 3_780_000.0 + 0.6 * extent_m * np.cos(9.0 * t)
    lon, lat = track_to_lonlat("EPSG:32611", xs, ys)
    exact_lon, exact_lat = transform_points("EPSG:32611", "EPSG:4326", xs, ys)
    assert np.max(np.abs(lon - exact_lon)) < 1e-11
    assert np.max(np.abs(lat - exact_lat)) < 1e-11


def test_track_to_lonlat_falls_back_to_proj_where_the_fit_fails() -> None:
    # A track across the antimeridian (UTM zone 60 run far east): longitudes jump by 360.
    xs = np.linspace(700_000.0, 1_400_000.0, 5_000)
    ys = np.full(5_000, 7_000_000.0)
    lon, lat = track_to_lonlat("EPSG:32660", xs, ys)
    exact_lon, exact_lat = transform_points("EPSG:32660", "EPSG:4326", xs, ys)
    assert np.array_equal(lon, exact_lon) and np.array_equal(lat, exact_lat)
    few_lon, _ = track_to_lonlat("EPSG:32611", xs[:10], ys[:10])
    assert np.array_equal(few_lon, transform_points("EPSG:32611", "EPSG:4326", xs[:10], ys[:10])[0])
