"""Motion features from the pose stream and the regime of every pose sample (pure).

Velocities come from the pose stream (finite differences of the position where it reports
none), averaged over ``CalibrationOptions.velocity_smooth_s`` inside gap-free pieces. The regime
of a pose sample follows from its mode and smoothed velocity (see :data:`REGIMES`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agpipe.calibration.features.timeseries import interp_in_pieces, piece_ids, window_mean
from agpipe.calibration.records import (
    REGIMES,
    CalibrationOptions,
    IntArray,
    ModeSeries,
    PoseSeries,
)
from agpipe.types import FloatArray, Mode

__all__ = ["MotionFeatures", "motion_features", "regime_code"]


@dataclass(frozen=True, eq=False)
class MotionFeatures:
    """Per pose sample: smoothed 3D speed, horizontal speed, vertical rate (m/s, up positive),
    cube of the 3D speed (m^3/s^3), course (rad, counter-clockwise from +x), the course
    unwrapped and held while standing (``heading_rad``, continuous in each piece), mode, regime code
    and gap-free piece number; ``change_s`` are the times where the regime or the mode changes
    or a piece ends (the places observations must keep clear of): ``regime_change_s`` where
    the regime changes within a mode or the stream has a gap, ``mode_change_s`` where the
    mode changes."""

    t_s: FloatArray
    speed_mps: FloatArray
    hspeed_mps: FloatArray
    vz_mps: FloatArray
    speed3: FloatArray
    course_rad: FloatArray
    heading_rad: FloatArray
    mode: IntArray
    regime: IntArray
    piece: IntArray
    regime_change_s: FloatArray
    mode_change_s: FloatArray
    max_gap_s: float
    mode_resolution_s: float = 0.0  # a mode change is known to this (the mode topic's interval)

    def at(self, name: str, t_s: FloatArray) -> FloatArray:
        """Feature ``name`` interpolated at ``t_s`` (NaN outside the pose stream and in gaps)."""
        values: FloatArray = getattr(self, name)
        return interp_in_pieces(self.t_s, values, t_s, self.max_gap_s)

    def mean_over(self, name: str, t0_s: FloatArray, t1_s: FloatArray) -> FloatArray:
        """Mean of feature ``name`` over ``[t0, t1]`` (interpolated at the middle when no pose
        sample falls inside)."""
        values: FloatArray = getattr(self, name)
        mid = 0.5 * (t0_s + t1_s)
        mean = window_mean(self.t_s, values, mid, 0.5 * (t1_s - t0_s), self.piece)
        point = self.at(name, mid)
        return np.where(np.isfinite(mean), mean, point)


def regime_code(name: str) -> int:
    return REGIMES.index(name)


def _velocity(pose: PoseSeries, pieces: IntArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Velocity per sample: the logged one, else the gradient of the position in its piece."""
    out = []
    for v, p in ((pose.vx_mps, pose.x_m), (pose.vy_mps, pose.y_m), (pose.vz_mps, pose.z_m)):
        grad = np.full(p.shape, np.nan)
        for piece in np.unique(pieces):
            idx = np.flatnonzero(pieces == piece)
            if idx.size >= 2:
                grad[idx] = np.gradient(p[idx], pose.t_s[idx])
            elif idx.size == 1:
                grad[idx] = 0.0
        out.append(np.where(np.isfinite(v), v, grad))
    return out[0], out[1], out[2]


def motion_features(
    pose: PoseSeries, modes: ModeSeries | None, options: CalibrationOptions
) -> MotionFeatures:
    """Smoothed motion and regimes of every pose sample. Without a mode table every sample is
    ``drive`` (the run is a ground robot's)."""
    t = pose.t_s
    pieces = piece_ids(t, options.max_gap_s)
    vx, vy, vz = _velocity(pose, pieces)
    half = 0.5 * options.velocity_smooth_s
    svx, svy, svz = (window_mean(t, v, t, half, pieces) for v in (vx, vy, vz))
    hspeed = np.hypot(svx, svy)
    speed = np.sqrt(svx**2 + svy**2 + svz**2)
    # The cube of the speed is averaged after cubing (drag power is not linear in speed).
    speed3 = window_mean(t, np.sqrt(vx**2 + vy**2 + vz**2) ** 3, t, half, pieces)
    course = np.arctan2(svy, svx)
    heading = _held_heading(course, hspeed >= options.min_drive_speed_mps, pieces)
    mode = modes.at(t) if modes is not None else np.full(t.shape, Mode.DRIVE.code, np.int64)
    regime = _regimes(mode, hspeed, speed, svz, options)
    same_mode = np.diff(mode) == 0
    changes = np.flatnonzero(((np.diff(regime) != 0) & same_mode) | (np.diff(pieces) != 0))
    regime_change_s = 0.5 * (t[changes] + t[changes + 1])
    mode_change_s = np.zeros(0)
    if modes is not None and modes.t_s.size > 1:
        switch = np.flatnonzero(np.diff(modes.codes) != 0) + 1
        mode_change_s = modes.t_s[switch]
    return MotionFeatures(
        t_s=t,
        speed_mps=speed,
        hspeed_mps=hspeed,
        vz_mps=svz,
        speed3=speed3,
        course_rad=course,
        heading_rad=heading,
        mode=mode,
        regime=regime,
        piece=pieces,
        regime_change_s=np.sort(regime_change_s),
        mode_change_s=np.sort(mode_change_s),
        max_gap_s=options.max_gap_s,
        mode_resolution_s=modes.resolution_s if modes is not None else 0.0,
    )


def _held_heading(course: FloatArray, moving: np.ndarray, pieces: IntArray) -> FloatArray:
    """The course where the robot moves, held (last value) where it stands, unwrapped per piece."""
    out = np.full(course.shape, np.nan)
    for piece in np.unique(pieces):
        idx = np.flatnonzero(pieces == piece)
        good = idx[moving[idx] & np.isfinite(course[idx])]
        if good.size == 0:
            continue
        src = np.searchsorted(good, idx, side="right") - 1
        src = np.where(src < 0, 0, src)
        out[idx] = np.unwrap(course[good])[src]
    return out


def _regimes(
    mode: IntArray,
    hspeed: FloatArray,
    speed: FloatArray,
    vz: FloatArray,
    options: CalibrationOptions,
) -> IntArray:
    code = np.full(mode.shape, regime_code("drive_level"), np.int64)
    fly = mode == Mode.FLY.code
    code[fly] = regime_code("forward")
    code[fly & (hspeed < options.hover_speed_mps)] = regime_code("hover")
    code[fly & (vz > options.climb_rate_mps)] = regime_code("climb")
    code[fly & (vz < -options.climb_rate_mps)] = regime_code("descent")
    drive = mode == Mode.DRIVE.code
    rise = np.divide(vz, speed, out=np.zeros_like(vz), where=speed > 0.0)
    level = math.sin(math.radians(options.level_slope_deg))
    code[drive & (rise > level)] = regime_code("drive_uphill")
    code[drive & (rise < -level)] = regime_code("drive_downhill")
    # A ground robot moves horizontally; vertical rate alone (a barometer's drift, a robot lifted
    # on a bench) is not driving.
    code[drive & ~(hspeed >= options.min_drive_speed_mps)] = regime_code("idle")
    code[mode == Mode.TRANSITION.code] = regime_code("transition")
    return code
