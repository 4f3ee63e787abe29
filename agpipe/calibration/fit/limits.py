"""Fit the M-index (what the robot can drive, where it can land) from where it drove (pure).

A limit is what the robot was seen to do, not a guess at more: the ``limit_percentile`` of the
*sustained* value (running median over ``sustain_s``) of the body pitch and roll over every
moving-drive sample, time-weighted (each drive segment is resampled at ``10/sustain_s`` Hz).
With a DEM the along-track and cross slopes of the terrain under the track (the planner's
definitions: ``atan(|g.d|)`` and ``atan(|g x d|)``) give the written pitch and roll limits and
the body attitude is reported beside them. The turn limit is the same percentile of the heading
change over one grid step of travel (``max_turn_deg`` is per step between consecutive edges);
the smallest turn radius is reported. The landing slope limit is the steepest DEM slope at any
take-off or landing place.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from agpipe.calibration.records import CalibrationOptions, IntArray
from agpipe.config import LimitParams
from agpipe.types import FloatArray

__all__ = ["DriveTrack", "LimitEstimate", "LimitsFit", "SwitchPlace", "fit_limits"]

_MIN_ANGLE_DEG = 0.5


@dataclass(frozen=True, eq=False)
class DriveTrack:
    """One run's driving: per pose sample the time (s), whether it is moving on the ground, the
    3D speed (m/s), the continuous heading (rad), the body roll and pitch (rad; NaN without an
    attitude source), the DEM's cross and along-track slope under it (rad; NaN without a DEM),
    and the gap-free piece."""

    run_id: str
    t_s: FloatArray
    moving: np.ndarray
    speed_mps: FloatArray
    heading_rad: FloatArray
    body_roll_rad: FloatArray
    body_pitch_rad: FloatArray
    dem_roll_rad: FloatArray
    dem_pitch_rad: FloatArray
    piece: IntArray
    attitude_source: str = ""


@dataclass(frozen=True)
class SwitchPlace:
    """A take-off or landing: its run, kind, time (s) and the DEM slope there (degrees)."""

    run_id: str
    kind: str
    t_s: float
    slope_deg: float


@dataclass(frozen=True)
class LimitEstimate:
    """One limit: ``value`` is what the robot file gets; ``observed`` the percentile of the
    sustained values (``maximum`` their largest), from ``n_samples`` samples of ``source``."""

    name: str
    unit: str
    prior: float
    value: float
    observed: float
    maximum: float
    percentile: float
    n_samples: int
    source: str
    status: str  # "fitted" | "prior"
    reason: str


@dataclass(frozen=True, eq=False)
class LimitsFit:
    """The fitted limits, each limit's outcome (body attitude beside the DEM when both exist),
    the smallest turn radius (m; NaN when unknown) and notes."""

    limits: LimitParams
    estimates: tuple[LimitEstimate, ...]
    turn_radius: LimitEstimate
    notes: tuple[str, ...]

    def estimate(self, name: str) -> LimitEstimate:
        for e in (*self.estimates, self.turn_radius):
            if e.name == name:
                return e
        raise KeyError(name)


def _segments(track: DriveTrack, min_s: float) -> list[np.ndarray]:
    """Index arrays of the contiguous moving samples of one piece lasting at least ``min_s``."""
    moving = track.moving.astype(np.int8)
    breaks = np.flatnonzero(np.diff(moving) != 0) + 1
    breaks = np.union1d(breaks, np.flatnonzero(np.diff(track.piece) != 0) + 1)
    out = []
    for idx in np.split(np.arange(track.t_s.size), breaks):
        if (
            idx.size >= 2
            and track.moving[idx[0]]
            and track.t_s[idx[-1]] - track.t_s[idx[0]] >= min_s
        ):
            out.append(idx)
    return out


def _uniform(t: FloatArray, values: FloatArray, rate_hz: float) -> FloatArray:
    grid = np.arange(t[0], t[-1], 1.0 / rate_hz)
    ok = np.isfinite(values)
    if ok.sum() < 2:
        return np.full(grid.shape, np.nan)
    resampled: FloatArray = np.interp(grid, t[ok], values[ok])
    return resampled


def _sustained(tracks: Sequence[DriveTrack], field: str, options: CalibrationOptions) -> FloatArray:
    """The sustained |angle| (degrees) of every moving sample, resampled uniformly in time."""
    rate = 10.0 / options.sustain_s
    size = max(round(options.sustain_s * rate) | 1, 1)
    out = []
    for track in tracks:
        values = np.abs(getattr(track, field))
        for idx in _segments(track, options.sustain_s):
            u = _uniform(track.t_s[idx], values[idx], rate)
            if np.isfinite(u).all() and u.size >= size:
                out.append(ndimage.median_filter(u, size=size, mode="nearest"))
    return np.degrees(np.concatenate(out)) if out else np.zeros(0)


def _turns_per_step(
    tracks: Sequence[DriveTrack], step_m: float, options: CalibrationOptions
) -> FloatArray:
    """Heading change (degrees) over one grid step of travel, centred on each moving sample."""
    rate = 10.0 / options.sustain_s
    out = []
    for track in tracks:
        for idx in _segments(track, options.sustain_s):
            t = track.t_s[idx]
            speed = np.nan_to_num(track.speed_mps[idx])
            s = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(t))])
            heading = track.heading_rad[idx]
            if s[-1] < step_m or not np.isfinite(heading).all():
                continue
            grid_t = np.arange(t[0], t[-1], 1.0 / rate)
            sg = np.interp(grid_t, t, s)
            sg = sg[(sg >= 0.5 * step_m) & (sg <= s[-1] - 0.5 * step_m)]
            ahead = np.interp(sg + 0.5 * step_m, s, heading)
            behind = np.interp(sg - 0.5 * step_m, s, heading)
            out.append(np.degrees(np.abs(ahead - behind)))
    return np.concatenate(out) if out else np.zeros(0)


def _curvatures(tracks: Sequence[DriveTrack], options: CalibrationOptions) -> FloatArray:
    """Sustained path curvature |d heading / d s| (1/m) of every moving sample."""
    rate = 10.0 / options.sustain_s
    size = max(round(options.sustain_s * rate) | 1, 1)
    out = []
    for track in tracks:
        for idx in _segments(track, options.sustain_s):
            t = track.t_s[idx]
            h = _uniform(t, track.heading_rad[idx], rate)
            v = _uniform(t, track.speed_mps[idx], rate)
            if h.size < max(size, 3) or not np.isfinite(h).all():
                continue
            rate_radps = np.gradient(h) * rate
            kappa = np.abs(rate_radps) / np.maximum(v, options.min_drive_speed_mps)
            out.append(ndimage.median_filter(kappa, size=size, mode="nearest"))
    return np.concatenate(out) if out else np.zeros(0)


def _angle_limit(
    name: str,
    prior: float,
    values: FloatArray,
    source: str,
    options: CalibrationOptions,
    upper: float,
) -> LimitEstimate:
    p = options.limit_percentile
    need = options.min_samples
    n = int(values.size)
    if n < need:
        why = f"{n} sustained driving samples from {source} (at least {need})"
        return LimitEstimate(
            name, "deg", prior, prior, math.nan, math.nan, p, n, source, "prior", why
        )
    observed = float(np.percentile(values, p))
    maximum = float(values.max())
    if observed < _MIN_ANGLE_DEG:
        why = f"nothing to learn: p{p:g} = {observed:.2f} deg (level ground, straight lines)"
        return LimitEstimate(
            name, "deg", prior, prior, observed, maximum, p, n, source, "prior", why
        )
    value = min(observed, upper)
    why = f"p{p:g} of the sustained ({options.sustain_s:g} s) values over {n} samples"
    return LimitEstimate(name, "deg", prior, value, observed, maximum, p, n, source, "fitted", why)


def fit_limits(
    tracks: Sequence[DriveTrack],
    places: Sequence[SwitchPlace],
    prior: LimitParams,
    options: CalibrationOptions,
    step_m: float | None = None,
) -> LimitsFit:
    """The M-index limits supported by the driving of every run (see the module doc)."""
    notes: list[str] = []
    estimates: list[LimitEstimate] = []
    sources = sorted({t.attitude_source for t in tracks if t.attitude_source})
    body_source = " + ".join(sources) or "no attitude"
    for angle, key in (("pitch", "max_pitch_deg"), ("roll", "max_roll_deg")):
        prior_value = float(getattr(prior, key))
        body = _angle_limit(
            key,
            prior_value,
            _sustained(tracks, f"body_{angle}_rad", options),
            body_source,
            options,
            90.0,
        )
        dem_values = _sustained(tracks, f"dem_{angle}_rad", options)
        if dem_values.size:
            dem = _angle_limit(key, prior_value, dem_values, "DEM under the track", options, 90.0)
            estimates.append(dem)
            estimates.append(_as_report_only(body, f"{key} (body attitude)"))
        else:
            estimates.append(body)
    if step_m is None:
        estimates.append(
            LimitEstimate(
                "max_turn_deg",
                "deg",
                prior.max_turn_deg,
                prior.max_turn_deg,
                math.nan,
                math.nan,
                options.limit_percentile,
                0,
                "pose heading",
                "prior",
                "the heading change per grid step needs the step (give --dem or --drive-step)",
            )
        )
    else:
        turns = _turns_per_step(tracks, step_m, options)
        est = _angle_limit(
            "max_turn_deg",
            prior.max_turn_deg,
            turns,
            f"pose heading over {step_m:g} m steps",
            options,
            180.0,
        )
        estimates.append(est)
    kappa = _curvatures(tracks, options)
    turn_radius = _radius(kappa, options)
    estimates.append(_landing(places, prior, options))
    values = {e.name: e.value for e in estimates if e.status == "fitted" and " (" not in e.name}
    limits = LimitParams(**{**_as_dict(prior), **values})
    return LimitsFit(limits, tuple(estimates), turn_radius, tuple(notes))


def _as_dict(prior: LimitParams) -> dict[str, float]:
    return {k: float(getattr(prior, k)) for k in LimitParams.__dataclass_fields__}


def _as_report_only(e: LimitEstimate, name: str) -> LimitEstimate:
    return LimitEstimate(
        name,
        e.unit,
        e.prior,
        math.nan,
        e.observed,
        e.maximum,
        e.percentile,
        e.n_samples,
        e.source,
        "reported",
        "beside the DEM value, which the planner's edges are checked against",
    )


def _radius(kappa: FloatArray, options: CalibrationOptions) -> LimitEstimate:
    p = options.limit_percentile
    n = int(kappa.size)
    if n < options.min_samples:
        return LimitEstimate(
            "min_turn_radius_m",
            "m",
            math.nan,
            math.nan,
            math.nan,
            math.nan,
            p,
            n,
            "pose heading",
            "prior",
            f"{n} sustained driving samples",
        )
    k = float(np.percentile(kappa, p))
    radius = 1.0 / k if k > 0 else math.inf
    smallest = 1.0 / float(kappa.max()) if kappa.max() > 0 else math.inf
    return LimitEstimate(
        "min_turn_radius_m",
        "m",
        math.nan,
        radius,
        radius,
        smallest,
        p,
        n,
        "pose heading",
        "reported",
        f"1 / p{p:g} of the sustained curvature (reported; not a planner key)",
    )


def _landing(
    places: Sequence[SwitchPlace], prior: LimitParams, options: CalibrationOptions
) -> LimitEstimate:
    slopes = np.array([p.slope_deg for p in places if math.isfinite(p.slope_deg)])
    name, prior_value = "landing_max_slope_deg", prior.landing_max_slope_deg
    if slopes.size == 0:
        why = (
            "no take-off or landing on the DEM"
            if places
            else "no take-off or landing with a DEM under it"
        )
        return LimitEstimate(
            name,
            "deg",
            prior_value,
            prior_value,
            math.nan,
            math.nan,
            100.0,
            0,
            "DEM at switches",
            "prior",
            why,
        )
    steepest = float(slopes.max())
    keep_prior = ""
    if slopes.size < options.min_switch_places:
        keep_prior = (
            f"only {slopes.size} take-off/landing places; at least "
            f"{options.min_switch_places} are needed to fit the landing slope limit"
        )
    elif steepest < _MIN_ANGLE_DEG:
        keep_prior = "every take-off and landing was on level ground"
    if keep_prior:
        return LimitEstimate(
            name,
            "deg",
            prior_value,
            prior_value,
            steepest,
            steepest,
            100.0,
            int(slopes.size),
            "DEM at switches",
            "prior",
            keep_prior,
        )
    return LimitEstimate(
        name,
        "deg",
        prior_value,
        min(steepest, 90.0),
        steepest,
        steepest,
        100.0,
        int(slopes.size),
        "DEM at switches",
        "fitted",
        f"steepest of {slopes.size} take-off/landing places",
    )
