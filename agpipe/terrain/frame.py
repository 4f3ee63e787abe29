"""How a raster's pixels map into the output CRS, from its header alone (step 1 of
:func:`agpipe.terrain.dem.load_dem`; ``docs/terrain.md`` explains the choices).

A projected CRS in metres is kept; a projected CRS in feet (or any non-metre linear unit) keeps
its projection with metre axes (coordinates scaled, no resampling); a geographic CRS (degrees)
is reprojected to the WGS 84 UTM zone of the raster centre; a raster with no usable CRS (none,
LOCAL_CS, engineering) is refused unless ``cell_size_m`` is given. Also the affine helpers the
loader shares (written out, as affine 2 and 3 disagree on composition).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from affine import Affine
from rasterio.crs import CRS
from rasterio.warp import transform as warp_transform

from agpipe.errors import DemError
from agpipe.terrain.crs import parse_crs, utm_crs_for
from agpipe.types import FloatArray

__all__ = [
    "Frame",
    "affine_point",
    "apply_affine",
    "crs_label",
    "frame_raster",
    "gridspec_coefficients",
    "shift_affine",
]

# An explicit cell_size_m on a georeferenced DEM must agree this well with its ground resolution.
_CELL_SIZE_RTOL = 0.01
# Lets GDAL warp a raster without a CRS: source and target share it, so only the affine changes.
_PLACEHOLDER_CRS = CRS.from_wkt(
    'LOCAL_CS["agpipe metric grid",UNIT["metre",1],AXIS["Easting",EAST],AXIS["Northing",NORTH]]'
)


@dataclass(frozen=True)
class Frame:
    """How source pixels map into the output CRS (read from the header only)."""

    src_crs: CRS  # CRS of src_transform's coordinates
    src_transform: Affine  # source pixel -> src_crs coordinates (metres unless geographic)
    out_crs: CRS  # CRS of the output grid
    out_wkt: str | None  # None for a raster loaded with an explicit cell size
    out_label: str
    geographic: bool
    pixel_m: tuple[float, float]  # ground size of a source pixel along columns and rows
    foot_m: float | None  # metres per horizontal unit when that unit is a foot


def apply_affine(t: Affine, u: FloatArray, v: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``t * (u, v)`` for arrays (pixel col/row -> x/y, or back with ``~t``)."""
    return t.a * u + t.b * v + t.c, t.d * u + t.e * v + t.f


def gridspec_coefficients(t: Affine) -> tuple[float, float, float, float, float, float]:
    """The ``(a, b, c, d, e, f)`` that :class:`GridSpec` stores."""
    return float(t.a), float(t.b), float(t.c), float(t.d), float(t.e), float(t.f)


def affine_point(t: Affine, col: float, row: float) -> tuple[float, float]:
    """World x/y of the fractional pixel position ``(row, col)``."""
    return t.a * col + t.b * row + t.c, t.d * col + t.e * row + t.f


def shift_affine(t: Affine, col: int, row: int) -> Affine:
    """Transform of the window whose top-left pixel is ``(row, col)`` of ``t``'s grid."""
    # Written out rather than composed, as affine 2 and 3 disagree on the composition operator.
    return Affine(t.a, t.b, t.c + t.a * col + t.b * row, t.d, t.e, t.f + t.d * col + t.e * row)


def crs_label(crs: CRS) -> str:
    """``EPSG:n`` when the CRS carries that id, else its name (no database search: those take
    ~60 ms each for a CRS without an id)."""
    pj = crs.to_dict(projjson=True)
    ident = pj.get("id")
    if isinstance(ident, dict) and "authority" in ident and "code" in ident:
        return f"{ident['authority']}:{ident['code']}"
    return str(pj.get("name", "unnamed CRS"))


def frame_raster(
    ds: Any, name: str, crs: CRS | None, cell_size_m: float | None, notes: list[str]
) -> Frame:
    """The :class:`Frame` of the open rasterio dataset ``ds`` (``name`` for messages) in its
    horizontal CRS ``crs``; a line per change goes to ``notes``. Raises :class:`DemError` for a
    raster without a usable CRS and no ``cell_size_m``, or a ``cell_size_m`` that contradicts a
    georeferenced raster."""
    if crs is None or not (crs.is_geographic or crs.is_projected):
        return _frame_without_crs(ds, name, crs, cell_size_m, notes)
    t: Affine = ds.transform
    if crs.is_geographic:
        frame = _frame_geographic(ds, crs, t, notes)
    else:
        unit_name, factor = crs.linear_units_factor
        if factor == 1.0:
            out_crs = crs
            src_t = t
        else:
            out_crs = _metre_axes(crs)
            src_t = Affine(*(factor * v for v in tuple(t)[:6]))
            equivalent = out_crs.to_epsg()
            notes.append(
                f"horizontal unit {unit_name} converted to metres (x {factor:.12g}); output CRS "
                f"is {crs_label(crs)} with metre axes"
                + (f" (equivalent to EPSG:{equivalent})" if equivalent else "")
            )
        is_foot = "foot" in unit_name.lower() or "feet" in unit_name.lower()
        frame = Frame(
            src_crs=out_crs,
            src_transform=src_t,
            out_crs=out_crs,
            out_wkt=out_crs.to_wkt(),
            out_label=crs_label(out_crs),
            geographic=False,
            pixel_m=(math.hypot(src_t.a, src_t.d), math.hypot(src_t.b, src_t.e)),
            foot_m=float(factor) if is_foot else None,
        )
    if cell_size_m is not None:
        native = math.sqrt(frame.pixel_m[0] * frame.pixel_m[1])
        if abs(cell_size_m - native) > _CELL_SIZE_RTOL * native:
            raise DemError(
                f"DEM {name} has CRS {crs_label(crs)} with {native:.3f} m cells; cell_size_m="
                f"{cell_size_m} is only for rasters without a usable CRS (use resolution_m to "
                "resample)"
            )
        notes.append(f"cell_size_m={cell_size_m} agrees with the file's {native:.3f} m cells")
    return frame


def _frame_geographic(ds: Any, crs: CRS, t: Affine, notes: list[str]) -> Frame:
    lon, lat = affine_point(t, ds.width / 2.0, ds.height / 2.0)
    out_crs = parse_crs(utm_crs_for(float(lon), float(lat)))
    # Ground size of the centre pixel, measured in the UTM zone itself.
    cols = np.array([ds.width / 2.0, ds.width / 2.0 + 1.0, ds.width / 2.0])
    rows = np.array([ds.height / 2.0, ds.height / 2.0, ds.height / 2.0 + 1.0])
    lons, lats = apply_affine(t, cols, rows)
    xs, ys = warp_transform(crs, out_crs, list(lons), list(lats))
    pixel_m = (
        math.hypot(xs[1] - xs[0], ys[1] - ys[0]),
        math.hypot(xs[2] - xs[0], ys[2] - ys[0]),
    )
    label = crs_label(out_crs)
    notes.append(
        f"reprojected from {crs_label(crs)} (geographic, degrees) to {label}, the UTM zone of "
        f"the DEM centre ({float(lon):.4f} E, {float(lat):.4f} N); source pixels are "
        f"{pixel_m[0]:.2f} x {pixel_m[1]:.2f} m on the ground there"
    )
    return Frame(
        src_crs=crs,
        src_transform=t,
        out_crs=out_crs,
        out_wkt=out_crs.to_wkt(),
        out_label=label,
        geographic=True,
        pixel_m=pixel_m,
        foot_m=None,
    )


def _frame_without_crs(
    ds: Any, name: str, crs: CRS | None, cell_size_m: float | None, notes: list[str]
) -> Frame:
    t: Affine = ds.transform
    claim = "no CRS" if crs is None else f"CRS {crs.to_wkt()}"
    if t.is_identity:
        claim += ", no geotransform"
    else:
        claim += f", pixel {math.hypot(t.a, t.d):.6g} x {math.hypot(t.b, t.e):.6g} file units"
    if cell_size_m is None:
        raise DemError(
            f"DEM {name} has no usable CRS ({claim}); its units are unknown, so pass "
            "cell_size_m (--cell-size) to load it with square cells of that many metres"
        )
    if t.is_identity:
        # No geotransform at all: row 0 is the image top, the grid's south-west corner is (0, 0).
        src_t = Affine(cell_size_m, 0.0, 0.0, 0.0, -cell_size_m, ds.height * cell_size_m)
        origin = "south-west corner placed at (0, 0)"
    elif t.b == 0.0 and t.d == 0.0 and t.a > 0.0 and t.e < 0.0:
        src_t = Affine(cell_size_m, 0.0, t.c, 0.0, -cell_size_m, t.f)
        origin = f"north-west corner kept at the file's ({t.c:.3f}, {t.f:.3f})"
    else:
        raise DemError(
            f"DEM {name} has no usable CRS and a rotated or flipped geotransform {tuple(t)[:6]}; "
            "agpipe cannot orient it"
        )
    notes.append(
        f"no usable CRS: cell size {cell_size_m} m given explicitly; the file claimed {claim}; "
        f"{origin}; grid.crs is None"
    )
    return Frame(
        src_crs=_PLACEHOLDER_CRS,
        src_transform=src_t,
        out_crs=_PLACEHOLDER_CRS,
        out_wkt=None,
        out_label="the DEM's own x/y metres",
        geographic=False,
        pixel_m=(cell_size_m, cell_size_m),
        foot_m=None,
    )


def _metre_axes(crs: CRS) -> CRS:
    """The same projected CRS with metre axes (its projection parameters carry their own units,
    so only the axes change and coordinates scale by the unit's factor)."""
    pj = crs.to_dict(projjson=True)
    cs = pj["coordinate_system"]
    cs["axis"] = [{**axis, "unit": "metre"} for axis in cs["axis"]]
    pj.pop("id", None)
    pj.pop("ids", None)
    pj["name"] = f"{pj.get('name', 'unnamed')} (metre axes)"
    return CRS.from_dict(pj)
