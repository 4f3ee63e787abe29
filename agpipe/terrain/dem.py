"""DEM ingest: any raster rasterio opens -> a north-up, square-cell, metric :class:`Terrain`.

What :func:`load_dem` does, in order (each step that changes anything adds a line to
``Terrain.notes``; ``docs/terrain.md`` explains the choices):

1. Frame the file (:mod:`agpipe.terrain.frame`): a projected CRS in metres is kept; a projected
   CRS in feet (or any non-metre linear unit) keeps its projection with metre axes (coordinates
   scaled, no resampling); a geographic CRS (degrees) is reprojected to the WGS 84 UTM zone of
   the DEM centre; a raster with no usable CRS (none, LOCAL_CS, engineering) is refused unless
   ``cell_size_m`` is given.
2. Choose the output grid of a *full* load: the source pixels themselves when they are already
   north-up, square and metric; otherwise a north-up grid of square cells anchored at the
   north-west corner of the DEM's footprint. Anchoring on the full DEM (not on the window) makes a
   windowed load equal, cell for cell, the same cells of a full load.
3. With ``bounds``, keep only the output cells that meet the bounds plus ``margin_m`` and read only
   the source pixels they need (``rasterio.windows``), so a large DEM is never read whole.
4. Read band 1 as float64 with nodata (value or mask) as NaN, apply the band's scale/offset,
   warp when step 2 asked for it (nodata stays NaN), convert elevations to metres.
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
import rasterio
from affine import Affine
from rasterio.crs import CRS
from rasterio.enums import Resampling
from rasterio.errors import CRSError, NotGeoreferencedWarning, RasterioError
from rasterio.warp import reproject, transform_bounds
from rasterio.windows import Window

from agpipe.errors import DemError
from agpipe.resources import memory_shortfall
from agpipe.terrain.crs import parse_crs
from agpipe.terrain.frame import (
    Frame,
    affine_point,
    apply_affine,
    frame_raster,
    gridspec_coefficients,
    shift_affine,
)
from agpipe.terrain.grid import bounds as grid_bounds
from agpipe.terrain.grid import fractional_rowcol
from agpipe.types import FloatArray, GridSpec, Terrain

__all__ = ["ELEVATION_UNITS", "load_dem"]

FOOT_M = 0.3048
US_SURVEY_FOOT_M = 1200.0 / 3937.0
ELEVATION_UNITS: dict[str, float] = {"m": 1.0, "ft": FOOT_M, "us-ft": US_SURVEY_FOOT_M}
# Unit names seen in band metadata and vertical CRSs, lower-cased -> metres per unit.
_UNIT_NAMES: dict[str, float] = {
    "m": 1.0,
    "metre": 1.0,
    "metres": 1.0,
    "meter": 1.0,
    "meters": 1.0,
    "ft": FOOT_M,
    "foot": FOOT_M,
    "feet": FOOT_M,
    "international foot": FOOT_M,
    "us-ft": US_SURVEY_FOOT_M,
    "ftus": US_SURVEY_FOOT_M,
    "us survey foot": US_SURVEY_FOOT_M,
    "us survey feet": US_SURVEY_FOOT_M,
    "foot_us": US_SURVEY_FOOT_M,
}
# Pixel sides that differ by less than this (relative) are float noise, not a non-square grid.
_SQUARE_RTOL = 1e-6


@dataclass(frozen=True)
class _Target:
    """The output grid of a full load."""

    transform: Affine
    shape: tuple[int, int]
    cell_m: float
    warp: bool  # False: output cells are the source pixels, read without resampling
    resampling: Resampling


def load_dem(
    path: str | os.PathLike[str],
    *,
    cell_size_m: float | None = None,
    resolution_m: float | None = None,
    bounds: tuple[float, float, float, float] | None = None,
    bounds_crs: str | None = None,
    margin_m: float = 0.0,
    elevation_unit: str = "auto",
) -> Terrain:
    """Read band 1 of the raster at ``path`` as a :class:`~agpipe.types.Terrain` in metres.

    ``cell_size_m``: side in metres of a source pixel, required for a raster without a usable
    CRS (it then gets ``grid.crs = None``); on a georeferenced raster it must agree (within 1 %)
    with the ground resolution. ``resolution_m``: resample to square cells of this side in metres
    (average when coarsening, bilinear when refining). ``bounds``: ``(xmin, ymin, xmax, ymax)``
    to read, in the output grid's CRS (metres; for a geographic DEM that is its UTM zone) or in
    ``bounds_crs`` (e.g. ``"EPSG:4326"`` for lon/lat), widened by ``margin_m`` metres on every
    side and clipped to the DEM. ``elevation_unit``: ``"m"``, ``"ft"``, ``"us-ft"`` or ``"auto"``
    (the band's declared unit, else the unit of a compound CRS's vertical part, else feet when
    the horizontal unit is a foot, else metres).

    Raises :class:`~agpipe.errors.DemError` naming the file for an unreadable file, a raster
    without a usable CRS and no ``cell_size_m``, bounds that miss the DEM, and a result with no
    valid cell.
    """
    name = os.fspath(path)
    _check_arguments(name, cell_size_m, resolution_m, bounds, margin_m, elevation_unit)
    try:
        with warnings.catch_warnings():
            # A raster without a geotransform is handled explicitly in _frame_without_crs.
            warnings.simplefilter("ignore", NotGeoreferencedWarning)
            with rasterio.open(name) as ds:
                return _load(
                    ds,
                    name,
                    cell_size_m,
                    resolution_m,
                    bounds,
                    bounds_crs,
                    margin_m,
                    elevation_unit,
                )
    except RasterioError as err:
        # rasterio's read errors say "see previous exception": the GDAL message is the cause.
        cause = f" ({err.__cause__})" if err.__cause__ is not None else ""
        raise DemError(f"Could not read DEM {name}: {err}{cause}") from err


def _check_arguments(
    name: str,
    cell_size_m: float | None,
    resolution_m: float | None,
    bounds: tuple[float, float, float, float] | None,
    margin_m: float,
    elevation_unit: str,
) -> None:
    for key, value in (("cell_size_m", cell_size_m), ("resolution_m", resolution_m)):
        if value is not None and not (math.isfinite(value) and value > 0.0):
            what = key.removesuffix("_m").replace("_", " ")  # the option, not the argument
            raise DemError(f"DEM {name}: {what} must be a positive number of metres, got {value}")
    if not (math.isfinite(margin_m) and margin_m >= 0.0):
        raise DemError(f"DEM {name}: margin_m must be >= 0 metres, got {margin_m}")
    if elevation_unit != "auto" and elevation_unit not in ELEVATION_UNITS:
        raise DemError(
            f"DEM {name}: elevation_unit {elevation_unit!r} is not one of "
            f"'auto', {', '.join(repr(u) for u in ELEVATION_UNITS)}"
        )
    if bounds is not None:
        ok = len(bounds) == 4 and all(math.isfinite(v) for v in bounds)
        if not ok or bounds[0] > bounds[2] or bounds[1] > bounds[3]:
            raise DemError(
                f"DEM {name}: bounds {bounds} must be finite (xmin, ymin, xmax, ymax) with "
                "xmin <= xmax and ymin <= ymax"
            )


def _load(
    ds: Any,
    name: str,
    cell_size_m: float | None,
    resolution_m: float | None,
    bounds: tuple[float, float, float, float] | None,
    bounds_crs: str | None,
    margin_m: float,
    elevation_unit: str,
) -> Terrain:
    notes: list[str] = []
    if ds.count < 1:
        raise DemError(f"DEM {name} has no raster band")
    if ds.count > 1:
        notes.append(f"read band 1 of {ds.count}")
    horizontal, vertical_unit = _split_compound(ds.crs, notes)
    frame = frame_raster(ds, name, horizontal, cell_size_m, notes)
    target = _target(name, frame, ds, resolution_m, notes)
    rows, cols = (0, target.shape[0]), (0, target.shape[1])
    if bounds is not None:
        rows, cols = _window(name, frame, target, bounds, bounds_crs, margin_m, notes)
    out_transform = shift_affine(target.transform, cols[0], rows[0])
    out_shape = (rows[1] - rows[0], cols[1] - cols[0])
    _check_memory(name, ds, target, out_shape)
    if target.warp:
        z = _read_warped(ds, frame, target, out_transform, out_shape)
    else:
        z = _read_band(ds, Window(cols[0], rows[0], out_shape[1], out_shape[0]))
    n_nodata = int(np.count_nonzero(np.isnan(z)))
    if n_nodata == z.size:
        where = "" if bounds is None else f" inside bounds {bounds} (+ margin {margin_m} m)"
        raise DemError(f"DEM {name}{where} holds no valid cell (all nodata)")
    if n_nodata:
        why = f"nodata (file nodata value {ds.nodata})"
        if target.warp:
            why += " or outside the source footprint after warping"
        notes.append(f"{n_nodata} of {z.size} cells are NaN: {why}")
    scale, offset = float(ds.scales[0]), float(ds.offsets[0])
    if (scale, offset) != (1.0, 0.0):
        z = z * scale + offset
        notes.append(f"applied the band's scale {scale} and offset {offset}")
    factor = _elevation_factor(elevation_unit, ds, vertical_unit, frame.foot_m, notes)
    if factor != 1.0:
        z = z * factor
    grid = GridSpec(
        transform=gridspec_coefficients(out_transform),
        shape=out_shape,
        crs=frame.out_wkt,
        cell_size_m=target.cell_m,
    )
    return Terrain(elevation_m=z, grid=grid, source=name, notes=tuple(notes))


# Bytes per output cell while reading: the float64 elevations, plus a second float64 array
# (the data mask) while warping; each source pixel read costs its float64 copy and a mask byte.
_BYTES_PER_CELL = 8
_BYTES_PER_WARPED_CELL = 16
_BYTES_PER_SOURCE_PIXEL = 17


def _check_memory(name: str, ds: Any, target: _Target, out_shape: tuple[int, int]) -> None:
    """Refuse, with the numbers, a read whose arrays cannot fit in the available memory."""
    cells = out_shape[0] * out_shape[1]
    per_cell = _BYTES_PER_WARPED_CELL if target.warp else _BYTES_PER_CELL
    source = ds.width * ds.height if target.warp else 0
    need = cells * per_cell + source * _BYTES_PER_SOURCE_PIXEL
    problem = memory_shortfall(need)
    if problem is not None:
        raise DemError(
            f"DEM {name}: a grid of {out_shape[0]:,} x {out_shape[1]:,} cells of "
            f"{target.cell_m:.4g} m ({cells:.3g} cells, {per_cell} bytes per cell to read) "
            f"{problem}; choose a coarser resolution or smaller bounds"
        )


def _split_compound(crs: CRS | None, notes: list[str]) -> tuple[CRS | None, float | None]:
    """Horizontal part of a compound CRS and the metres per unit of its vertical part."""
    if crs is None:
        return None, None
    pj = crs.to_dict(projjson=True)
    if pj.get("type") != "CompoundCRS":
        return crs, None
    horizontal, vertical = pj["components"][0], pj["components"][1]
    axes = vertical.get("coordinate_system", {}).get("axis", [{}])
    unit = axes[0].get("unit", "metre")
    unit_name = unit if isinstance(unit, str) else str(unit.get("name", ""))
    factor = _UNIT_NAMES.get(unit_name.lower())
    if factor is None and isinstance(unit, dict) and "conversion_factor" in unit:
        factor = float(unit["conversion_factor"])
    notes.append(
        f"compound CRS: kept its horizontal part; vertical part {vertical.get('name')!r} "
        f"(unit {unit_name}) used only for the elevation unit"
    )
    return CRS.from_dict(horizontal), factor


def _target(
    name: str, frame: Frame, ds: Any, resolution_m: float | None, notes: list[str]
) -> _Target:
    t = frame.src_transform
    px, py = frame.pixel_m
    native = math.sqrt(px * py)
    north_up = t.b == 0.0 and t.d == 0.0 and t.a > 0.0 and t.e < 0.0
    square = abs(px - py) <= _SQUARE_RTOL * max(px, py)
    same_size = resolution_m is None or abs(resolution_m - native) <= _SQUARE_RTOL * native
    if not frame.geographic and north_up and square and same_size:
        return _Target(t, (ds.height, ds.width), (px + py) / 2.0, False, Resampling.nearest)
    if not frame.geographic and not north_up:
        notes.append(f"source grid is not north-up (transform {tuple(t)[:6]}): warped north-up")
    if not square and not frame.geographic:  # degrees are never square; said when reprojecting
        notes.append(f"source pixels are not square ({px:.4f} x {py:.4f} m): made square")
    # Same cell count as the source by default (area-preserving side), or the asked resolution.
    cell = native if resolution_m is None else resolution_m
    resampling = Resampling.average if cell > max(px, py) * (1.0 + 1e-9) else Resampling.bilinear
    why = "resolution_m" if resolution_m is not None else "about the source ground resolution"
    notes.append(
        f"resampled to {cell:.4g} m square cells ({why}) from {px:.4g} x {py:.4g} m pixels with "
        f"{resampling.name} resampling"
    )
    xmin, ymin, xmax, ymax = _footprint(frame, ds.width, ds.height)
    if resolution_m is not None and cell > min(xmax - xmin, ymax - ymin) / 2.0:
        # Fewer than 2 x 2 cells would have their centres off the DEM, i.e. all nodata.
        raise DemError(
            f"DEM {name}: a resolution of {cell:.6g} m is coarser than the DEM itself, which "
            f"covers {xmax - xmin:.6g} x {ymax - ymin:.6g} m; at most "
            f"{min(xmax - xmin, ymax - ymin) / 2.0:.6g} m gives a grid of 2 x 2 cells"
        )
    # Keep a partial cell at the far edges only when its centre lies on the DEM: a cell whose
    # centre is off the footprint would be NaN anyway.
    shape = (
        max(1, math.ceil((ymax - ymin) / cell - 0.5 - 1e-9)),
        max(1, math.ceil((xmax - xmin) / cell - 0.5 - 1e-9)),
    )
    return _Target(Affine(cell, 0.0, xmin, 0.0, -cell, ymax), shape, cell, True, resampling)


def _footprint(frame: Frame, width: float, height: float) -> tuple[float, float, float, float]:
    """Bounding box in the output CRS of the source pixels ``[0, width) x [0, height)``."""
    t = frame.src_transform
    xs, ys = apply_affine(
        t, np.array([0.0, width, 0.0, width]), np.array([0.0, 0.0, height, height])
    )
    if frame.geographic:
        # The edges of a lon/lat box curve in UTM; densify so the box covers all of them.
        box = transform_bounds(frame.src_crs, frame.out_crs, xs.min(), ys.min(), xs.max(), ys.max())
        return float(box[0]), float(box[1]), float(box[2]), float(box[3])
    return float(xs.min()), float(ys.min()), float(xs.max()), float(ys.max())


def _window(
    name: str,
    frame: Frame,
    target: _Target,
    bounds: tuple[float, float, float, float],
    bounds_crs: str | None,
    margin_m: float,
    notes: list[str],
) -> tuple[tuple[int, int], tuple[int, int]]:
    """Row and column ranges (half-open) of the target cells meeting ``bounds`` + margin."""
    box = bounds
    where = frame.out_label
    if bounds_crs is not None:
        if frame.out_wkt is None:
            raise DemError(
                f"DEM {name}: bounds are given in {bounds_crs} but the DEM has no CRS; give "
                "them in the DEM's own x/y metres"
            )
        try:
            moved = transform_bounds(parse_crs(bounds_crs), frame.out_crs, *bounds)
        except CRSError as err:
            raise DemError(
                f"DEM {name}: cannot move bounds {bounds} from {bounds_crs}: {err}"
            ) from err
        box = (float(moved[0]), float(moved[1]), float(moved[2]), float(moved[3]))
        if not all(math.isfinite(v) for v in box):
            raise DemError(f"DEM {name}: bounds {bounds} in {bounds_crs} have no place in {where}")
        where = bounds_crs
    xmin, ymin = box[0] - margin_m, box[1] - margin_m
    xmax, ymax = box[2] + margin_m, box[3] + margin_m
    full = GridSpec(gridspec_coefficients(target.transform), target.shape, None, target.cell_m)
    rows_f, cols_f = fractional_rowcol(full, [xmin, xmax, xmin, xmax], [ymin, ymin, ymax, ymax])
    r0, c0 = math.floor(rows_f.min()), math.floor(cols_f.min())
    # A point (zero-width) box still selects the cell that contains it.
    r1, c1 = max(math.ceil(rows_f.max()), r0 + 1), max(math.ceil(cols_f.max()), c0 + 1)
    rows = (max(r0, 0), min(r1, target.shape[0]))
    cols = (max(c0, 0), min(c1, target.shape[1]))
    if rows[0] >= rows[1] or cols[0] >= cols[1]:
        ext = grid_bounds(full)
        raise DemError(
            f"DEM {name}: bounds {bounds} (in {where}, + margin {margin_m} m) are outside the "
            f"DEM, which covers x {ext[0]:.3f} .. {ext[2]:.3f}, y {ext[1]:.3f} .. {ext[3]:.3f} "
            f"in {frame.out_label}"
        )
    clipped = (rows, cols) != ((r0, r1), (c0, c1))
    notes.append(
        f"windowed read: bounds {bounds} in {where} + margin {margin_m} m -> rows "
        f"{rows[0]}:{rows[1]}, cols {cols[0]}:{cols[1]} of the full {target.shape[0]} x "
        f"{target.shape[1]} grid" + (" (clipped to the DEM)" if clipped else "")
    )
    return rows, cols


def _read_band(ds: Any, window: Window) -> FloatArray:
    """Band 1 inside ``window`` as float64 with every masked or non-finite cell NaN."""
    data = ds.read(1, window=window, masked=True)
    z = np.ma.filled(data.astype(np.float64), np.nan)
    z[~np.isfinite(z)] = np.nan
    return np.asarray(z, dtype=np.float64)


def _read_warped(
    ds: Any, frame: Frame, target: _Target, out_transform: Affine, out_shape: tuple[int, int]
) -> FloatArray:
    """Warp the source pixels under the output cells onto them (nodata stays NaN)."""
    rows, cols = out_shape
    x0, y0 = affine_point(out_transform, 0.0, 0.0)
    x1, y1 = affine_point(out_transform, float(cols), float(rows))
    if frame.geographic:
        box = transform_bounds(frame.out_crs, frame.src_crs, x0, y1, x1, y0)
        corner_x = np.array([box[0], box[2], box[0], box[2]])
        corner_y = np.array([box[1], box[1], box[3], box[3]])
    else:
        corner_x, corner_y = np.array([x0, x1, x0, x1]), np.array([y0, y0, y1, y1])
    src_cols, src_rows = apply_affine(~frame.src_transform, corner_x, corner_y)
    # Bilinear needs one pixel beyond the cell centres, average one output cell's worth.
    pad = math.ceil(target.cell_m / min(frame.pixel_m)) + 2
    r0 = max(math.floor(float(np.min(src_rows))) - pad, 0)
    c0 = max(math.floor(float(np.min(src_cols))) - pad, 0)
    r1 = min(math.ceil(float(np.max(src_rows))) + pad, ds.height)
    c1 = min(math.ceil(float(np.max(src_cols))) + pad, ds.width)
    z = np.full(out_shape, np.nan, dtype=np.float64)
    if r0 >= r1 or c0 >= c1:
        return z
    src = _read_band(ds, Window(c0, r0, c1 - c0, r1 - r0))
    # GDAL widens the bilinear kernel along an axis it shrinks, which shifts a plane by up to a
    # fifth of a pixel; fixed scales make bilinear sample at each cell centre (a plane stays a
    # plane). Coarsening uses the average, which needs no such care.
    options = {"XSCALE": 1, "YSCALE": 1} if target.resampling is Resampling.bilinear else {}
    src_transform = shift_affine(frame.src_transform, c0, r0)
    reproject(
        source=src,
        destination=z,
        src_transform=src_transform,
        src_crs=frame.src_crs,
        src_nodata=np.nan,
        dst_transform=out_transform,
        dst_crs=frame.out_crs,
        dst_nodata=np.nan,
        resampling=target.resampling,
        **options,
    )
    if target.resampling is Resampling.average and np.isnan(src).any():
        # GDAL's average skips nodata, so a coarse cell over a lake shore would be valid as long
        # as one pixel under it is: keep a cell only when more than half of it has data.
        has_data = np.zeros(out_shape, dtype=np.float64)
        reproject(
            source=np.isfinite(src).astype(np.float64),
            destination=has_data,
            src_transform=src_transform,
            src_crs=frame.src_crs,
            dst_transform=out_transform,
            dst_crs=frame.out_crs,
            resampling=Resampling.average,
        )
        z[has_data <= 0.5 + 1e-9] = np.nan
    return z


def _elevation_factor(
    elevation_unit: str,
    ds: Any,
    vertical_m: float | None,
    foot_m: float | None,
    notes: list[str],
) -> float:
    """Metres per elevation unit: explicit unit, else band unit, vertical CRS, foot CRS, metres."""
    if elevation_unit != "auto":
        factor = ELEVATION_UNITS[elevation_unit]
        if factor != 1.0:
            notes.append(f"elevation converted from {elevation_unit} to m (x {factor:.12g})")
        elif foot_m is not None:
            notes.append("elevation kept in metres (elevation_unit='m') in a feet CRS")
        return factor
    band_unit = str(ds.units[0] or "").strip()
    if band_unit:
        known = _UNIT_NAMES.get(band_unit.lower())
        if known is not None:
            if known != 1.0:
                notes.append(f"elevation converted from the band's unit {band_unit!r} to m")
            return known
        notes.append(f"the band declares the unknown unit {band_unit!r}; ignored")
    if vertical_m is not None:
        if vertical_m != 1.0:
            notes.append(f"elevation converted to m (x {vertical_m:.12g}) by the vertical CRS")
        return vertical_m
    if foot_m is not None:
        notes.append(
            f"elevation converted from feet to m (x {foot_m:.12g}): elevation_unit='auto' "
            "follows a horizontal unit in feet (pass elevation_unit='m' if it is metres)"
        )
        return foot_m
    return 1.0
