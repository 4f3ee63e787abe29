"""Positions in degrees: tell longitude/latitude from metres, and convert them to UTM metres.

GNSS/INS drivers often publish longitude, latitude and altitude in a pose's position fields (the
CMU M100's ``nav/odom``), which read as metres give a robot that moves millimetres per second.
:func:`position_units` decides what the x/y values are, from two pieces of evidence:

- **value range**: degrees lie within |x| <= 180, |y| <= 90;
- **velocity**: over a run that moved (the horizontal velocities integrate to at least
  :data:`MIN_PATH_M`), the path of the positions divided by that distance is about 1 for metres
  and about 1e-5 for degrees (a degree of latitude is 111 km).

Without velocities the range alone cannot tell degrees from a robot standing still in a metric
frame: positions away from (0, 0) spanning less than :data:`RANGE_ONLY_SPAN` (5 km as degrees,
5 cm as metres) are kept as metres with a warning that asks for a declaration.
:func:`lonlat_to_utm` converts with rasterio's transforms (:mod:`agpipe.terrain.crs`) to the WGS
84 UTM zone of the first fix. Pure: arrays in, arrays and sentences out.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from agpipe.logs.topics import FloatArray, Int64Array

__all__ = ["MIN_PATH_M", "RANGE_ONLY_SPAN", "PositionVerdict", "lonlat_to_utm", "position_units"]

MIN_PATH_M = 5.0
"""Distance (m) the velocities must integrate to before they are evidence of the unit."""
RANGE_ONLY_SPAN = 0.05
"""Largest span of x and y (in the values' unit) for which the value range alone warns."""
_DEGREE_RATIO = 1e-3  # position path / velocity path below this: not metres (degrees: ~1e-5)
_METRE_RATIO = (0.2, 5.0)  # position path / velocity path for metres
_STEP_NS = 1_000_000_000  # positions compared 1 s apart, so sensor noise does not add path


class PositionVerdict(NamedTuple):
    """What the x/y values are: ``degrees`` (x longitude, y latitude), and the sentences that
    say how this was decided (``note``) or what is doubtful (``warning``, "" when nothing)."""

    degrees: bool
    note: str
    warning: str = ""


def _paths(
    t_ns: Int64Array, x: FloatArray, y: FloatArray, vx: FloatArray, vy: FloatArray
) -> tuple[float, float]:
    """The horizontal path of the positions (their unit; samples about 1 s apart) and the
    distance the horizontal velocities integrate to (m)."""
    ok = np.isfinite(x) & np.isfinite(y)
    t, px, py = t_ns[ok], x[ok], y[ok]
    path_pos = 0.0
    if t.size > 1:
        marks = np.searchsorted(t, np.arange(t[0], t[-1] + 1, _STEP_NS))
        marks = np.unique(np.append(np.clip(marks, 0, t.size - 1), t.size - 1))
        path_pos = float(np.hypot(np.diff(px[marks]), np.diff(py[marks])).sum())
    okv = np.isfinite(vx) & np.isfinite(vy)
    path_vel = 0.0
    if okv.sum() > 1:
        speed = np.hypot(vx[okv], vy[okv])
        tv = t_ns[okv].astype(np.float64) / 1e9
        path_vel = float(np.sum(0.5 * (speed[1:] + speed[:-1]) * np.diff(tv)))
    return path_pos, path_vel


def position_units(
    t_ns: Int64Array,
    x: FloatArray,
    y: FloatArray,
    vx: FloatArray,
    vy: FloatArray,
    declared: str = "auto",
) -> PositionVerdict:
    """Whether the pose x/y are longitude/latitude degrees (see the module doc).

    ``declared`` is the profile's ``position`` (``auto``, ``metres`` or ``lonlat``); a
    declaration is obeyed, and contradicted evidence is a warning. ``vx``/``vy`` are the
    horizontal velocities in m/s (NaN where unknown), in any horizontal frame.
    """
    finite = np.isfinite(x) & np.isfinite(y)
    if not finite.any():
        return PositionVerdict(declared == "lonlat", "")
    ax, ay = np.abs(x[finite]), np.abs(y[finite])
    in_range = bool(ax.max() <= 180.0 and ay.max() <= 90.0)
    path_pos, path_vel = _paths(t_ns, x, y, vx, vy)
    ratio = path_pos / path_vel if path_vel >= MIN_PATH_M else float("nan")
    span = max(float(np.ptp(x[finite])), float(np.ptp(y[finite])))
    moved = (
        f"the positions moved {path_pos:.4g} units while the velocities integrate to "
        f"{path_vel:.4g} m"
    )
    if declared == "lonlat":
        doubt = ""
        if not in_range:
            doubt = "pose: position = lonlat, but the values exceed +-180/+-90: not degrees?"
        elif np.isfinite(ratio) and ratio > _DEGREE_RATIO:
            doubt = f"pose: position = lonlat, but {moved}: metres?"
        return PositionVerdict(True, "declared lon/lat degrees by the profile", doubt)
    degrees_by_velocity = in_range and np.isfinite(ratio) and ratio < _DEGREE_RATIO
    if declared == "metres":
        doubt = f"pose: position = metres, but {moved}: degrees?" if degrees_by_velocity else ""
        return PositionVerdict(False, "", doubt)
    if degrees_by_velocity:
        return PositionVerdict(
            True, f"detected lon/lat degrees by value range and velocity ({moved})"
        )
    if np.isfinite(ratio) and not _METRE_RATIO[0] <= ratio <= _METRE_RATIO[1]:
        return PositionVerdict(
            False, "", f"pose: {moved} (ratio {ratio:.3g}): check the position unit; kept as metres"
        )
    far = bool(max(ax.max(), ay.max()) > 1.0)
    if in_range and not np.isfinite(ratio) and far and span < RANGE_ONLY_SPAN:
        # a robot standing still in a metric frame looks the same: say so, convert nothing
        return PositionVerdict(
            False,
            "",
            f"pose: the positions could be lon/lat degrees by their range (x {x[finite][0]:.6g}, "
            f"y {y[finite][0]:.6g}, span {span:.3g}) and no velocity tells; taken as metres: "
            'declare position = "lonlat" or "metres" in the profile\'s [pose]',
        )
    return PositionVerdict(False, "")


def lonlat_to_utm(lon: FloatArray, lat: FloatArray) -> tuple[FloatArray, FloatArray, str]:
    """Easting and northing (m) in the WGS 84 UTM zone of the first finite fix, and that zone's
    CRS (``EPSG:326xx`` north, ``EPSG:327xx`` south). NaN stays NaN."""
    from agpipe.terrain.crs import LONLAT, transform_points, utm_crs_for  # rasterio: only here

    ok = np.isfinite(lon) & np.isfinite(lat)
    first = int(np.flatnonzero(ok)[0])
    crs = utm_crs_for(float(lon[first]), float(lat[first]))
    east = np.full(lon.shape, np.nan)
    north = np.full(lat.shape, np.nan)
    east[ok], north[ok] = transform_points(LONLAT, crs, lon[ok], lat[ok])
    return east, north, crs
