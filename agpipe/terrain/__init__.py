"""Terrain: DEM ingest, world <-> grid conversion, CRS helpers and derived layers."""

from agpipe.terrain.crs import (
    from_lonlat,
    points_to_grid_crs,
    to_lonlat,
    transform_points,
    utm_crs_for,
)
from agpipe.terrain.dem import ELEVATION_UNITS, load_dem
from agpipe.terrain.grid import bounds, cell_of, contains, fractional_rowcol, rowcol, xy
from agpipe.terrain.layers import (
    TerrainLayers,
    derive_layers,
    fill_nodata_nearest,
    flight_base,
    landable_mask,
)

__all__ = [
    "ELEVATION_UNITS",
    "TerrainLayers",
    "bounds",
    "cell_of",
    "contains",
    "derive_layers",
    "fill_nodata_nearest",
    "flight_base",
    "fractional_rowcol",
    "from_lonlat",
    "landable_mask",
    "load_dem",
    "points_to_grid_crs",
    "rowcol",
    "to_lonlat",
    "transform_points",
    "utm_crs_for",
    "xy",
]
