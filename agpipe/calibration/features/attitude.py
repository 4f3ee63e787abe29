"""The robot body's roll and pitch from the IMU (or the pose), with the IMU's mounting undone.

The tilt is taken from the world "up" direction expressed in the body frame, ``u``: from the IMU
orientation (``u = R^T z``), else from the accelerometer averaged over ``sustain_s`` (gravity
dominates the specific force of a ground robot), else from the pose attitude. Roll is
``atan2(u_y, u_z)`` and pitch ``atan2(-u_x, hypot(u_y, u_z))`` (ROS: nose up is negative).

An IMU mounted rotated in the robot (its frame is not base_link) is put back with the given
mounting (``imu_mount_rpy_deg``) or, when none is given and the median up direction is more than
``level_tolerance_deg`` from the sensor's z axis, automatically: the smallest rotation that
levels the median up direction, then the heading of the body's forward axis in the levelled
sensor, found by regressing the levelled horizontal specific force on the along-track and
centripetal accelerations of the pose track (``a_fwd + i*a_left ~ c*(f_x + i*f_y)``, forward
axis at ``arg c``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from agpipe.calibration.features.motion import MotionFeatures
from agpipe.calibration.features.timeseries import interp_in_pieces, piece_ids, window_mean
from agpipe.calibration.records import CalibrationOptions, ImuSeries, PoseSeries
from agpipe.types import FloatArray

__all__ = ["BodyAttitude", "body_attitude", "up_from_euler"]


@dataclass(frozen=True, eq=False)
class BodyAttitude:
    """Body roll and pitch (rad) at ``t_s``, where they came from, and what was done."""

    t_s: FloatArray
    roll_rad: FloatArray
    pitch_rad: FloatArray
    source: str
    notes: tuple[str, ...]


def up_from_euler(roll: FloatArray, pitch: FloatArray) -> FloatArray:
    """World up in the body frame, (n, 3), for ZYX Euler roll/pitch (yaw does not matter)."""
    return np.column_stack(
        [-np.sin(pitch), np.cos(pitch) * np.sin(roll), np.cos(pitch) * np.cos(roll)]
    )


def _rotate(rotation: Rotation, u: FloatArray) -> FloatArray:
    """``rotation`` applied to the finite rows of ``u`` (NaN rows stay NaN)."""
    out = np.full(u.shape, np.nan)
    ok = np.isfinite(u).all(axis=1)
    if ok.any():
        out[ok] = rotation.apply(u[ok])
    return out


def _tilt(u: FloatArray) -> tuple[FloatArray, FloatArray]:
    roll = np.arctan2(u[:, 1], u[:, 2])
    pitch = np.arctan2(-u[:, 0], np.hypot(u[:, 1], u[:, 2]))
    return roll, pitch


def _imu_up(imu: ImuSeries, options: CalibrationOptions) -> tuple[FloatArray, str] | None:
    orient = np.isfinite(imu.roll_rad) & np.isfinite(imu.pitch_rad)
    if orient.mean() >= 0.5:
        return up_from_euler(imu.roll_rad, imu.pitch_rad), "IMU orientation"
    acc = np.column_stack([imu.ax_mps2, imu.ay_mps2, imu.az_mps2])
    if not np.isfinite(acc).all(axis=1).mean() >= 0.5:
        return None
    pieces = piece_ids(imu.t_s, options.max_gap_s)
    half = 0.5 * options.sustain_s
    mean = np.column_stack(
        [window_mean(imu.t_s, acc[:, k], imu.t_s, half, pieces) for k in range(3)]
    )
    norm = np.linalg.norm(mean, axis=1)
    return mean / np.where(norm > 0, norm, np.nan)[:, None], "IMU accelerometer (gravity)"


def _forward_angle(
    imu: ImuSeries, level: Rotation, motion: MotionFeatures, options: CalibrationOptions
) -> tuple[float, float] | None:
    """Heading (rad) of the body's forward axis in the levelled sensor frame and the correlation
    that supports it, from the accelerations of the pose track; ``None`` without support."""
    acc = np.column_stack([imu.ax_mps2, imu.ay_mps2, imu.az_mps2])
    if np.isfinite(acc).all(axis=1).sum() < 10:
        return None
    f = _rotate(level, acc)
    dt = np.gradient(motion.t_s) if motion.t_s.size > 1 else np.ones(1)
    a_fwd = np.gradient(motion.hspeed_mps) / dt
    a_left = motion.hspeed_mps * np.gradient(motion.heading_rad) / dt
    pieces = piece_ids(imu.t_s, options.max_gap_s)
    half = 0.5 * options.sustain_s
    fx = window_mean(imu.t_s, f[:, 0], imu.t_s, half, pieces)
    fy = window_mean(imu.t_s, f[:, 1], imu.t_s, half, pieces)
    w_f = interp_in_pieces(motion.t_s, a_fwd, imu.t_s, motion.max_gap_s)
    w_l = interp_in_pieces(motion.t_s, a_left, imu.t_s, motion.max_gap_s)
    w_f = window_mean(imu.t_s, w_f, imu.t_s, half, pieces)
    w_l = window_mean(imu.t_s, w_l, imu.t_s, half, pieces)
    z = fx + 1j * fy
    w = w_f + 1j * w_l
    good = np.isfinite(z) & np.isfinite(w)
    if good.sum() < 10:
        return None
    z, w = z[good] - np.mean(z[good]), w[good] - np.mean(w[good])
    cross = np.sum(np.conj(w) * z)
    denom = math.sqrt(float(np.sum(np.abs(w) ** 2) * np.sum(np.abs(z) ** 2)))
    if denom <= 0.0:
        return None
    return float(np.angle(cross)), float(abs(cross) / denom)


def body_attitude(
    imu: ImuSeries | None,
    pose: PoseSeries | None,
    motion: MotionFeatures | None,
    options: CalibrationOptions,
) -> BodyAttitude | None:
    """Body roll and pitch from the best source the run has (``None`` when it has none)."""
    notes: list[str] = []
    if imu is not None and (found := _imu_up(imu, options)) is not None:
        u, source = found
        t = imu.t_s
        if options.imu_mount_rpy_deg is not None:
            r, p, y = options.imu_mount_rpy_deg
            mount = Rotation.from_euler("ZYX", [y, p, r], degrees=True)
            u = _rotate(mount, u)
            notes.append(f"IMU mounting roll, pitch, yaw = {r:g}, {p:g}, {y:g} deg undone")
        else:
            u, more = _auto_level(u, imu, motion, options)
            notes += more
        roll, pitch = _tilt(u)
        return BodyAttitude(t, roll, pitch, source, tuple(notes))
    if pose is not None and np.isfinite(pose.roll_rad).mean() >= 0.5:
        roll, pitch = _tilt(up_from_euler(pose.roll_rad, pose.pitch_rad))
        return BodyAttitude(pose.t_s, roll, pitch, "pose attitude", ())
    return None


def _auto_level(
    u: FloatArray, imu: ImuSeries, motion: MotionFeatures | None, options: CalibrationOptions
) -> tuple[FloatArray, list[str]]:
    finite = np.isfinite(u).all(axis=1)
    if not finite.any():
        return u, []
    median = np.median(u[finite], axis=0)
    median /= np.linalg.norm(median)
    off = math.degrees(math.acos(max(-1.0, min(1.0, float(median[2])))))
    if off <= options.level_tolerance_deg:
        return u, []
    level, _ = Rotation.align_vectors([[0.0, 0.0, 1.0]], [median])
    notes = [
        f"the IMU's median up axis is {off:.0f} deg from its z axis: the IMU is mounted rotated; "
        "levelled by the smallest rotation (tilts are relative to the run's median attitude)"
    ]
    found = _forward_angle(imu, level, motion, options) if motion is not None else None
    if found is None or found[1] < 0.3:
        support = f" (correlation {found[1]:.2f})" if found is not None else ""
        notes.append(
            "the IMU's forward axis could not be found from the track's accelerations"
            f"{support}: roll and pitch are about the levelled sensor axes"
        )
        return _rotate(level, u), notes
    alpha, corr = found
    body = Rotation.from_euler("z", -alpha) * level
    notes.append(
        f"the body's forward axis is {math.degrees(alpha):.0f} deg from the levelled sensor x "
        f"axis (from the track's accelerations, correlation {corr:.2f})"
    )
    return _rotate(body, u), notes
