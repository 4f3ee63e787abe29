"""The real-world conventions of robot logs, made explicit: arrays in, arrays and notes out.

Battery current sign and state-of-charge scale, which time stamp to trust, time order, and the
frame conventions of ROS (ENU world, FLU body) and PX4 (NED world, FRD body). Every function
says what it did in plain sentences, which ingest writes to ``runs.parquet``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from agpipe.logs.topics import FloatArray, Int64Array

__all__ = [
    "TimeOrder",
    "choose_time",
    "interp_angle",
    "ned_to_enu_attitude",
    "normalise_current",
    "normalise_soc",
    "order_by_time",
    "quat_to_euler",
    "rotate_by_quat",
]

_DISCHARGING = 2  # sensor_msgs/BatteryState POWER_SUPPLY_STATUS_DISCHARGING
_SOC_TOLERANCE = 1e-6


def normalise_current(
    current: FloatArray,
    sign: str = "auto",
    status: FloatArray | None = None,
    unmeasured: float | None = None,
) -> tuple[FloatArray, list[str]]:
    """Battery current in amperes with positive meaning discharging, and what was done.

    ``sign`` is the convention of the input: ``discharge_positive``, ``discharge_negative``
    (sensor_msgs/BatteryState's), or ``auto``: the sign most non-zero samples have, taken
    over the samples whose ``status`` (BatteryState ``power_supply_status``) says discharging
    when there are any. ``unmeasured`` is a value meaning "not measured" (PX4: -1), made NaN.
    Non-finite input stays NaN.
    """
    out = np.where(np.isfinite(current), current, np.nan).astype(np.float64)
    notes: list[str] = []
    if unmeasured is not None:
        marked = out == unmeasured
        if marked.any():
            out[marked] = np.nan
            whole = "all" if marked.all() else f"{int(marked.sum())} of {out.size}"
            notes.append(f"current was {unmeasured:g} (not measured) in {whole} samples: NaN")
    if sign == "discharge_negative":
        notes.append("current sign from the profile: negative while discharging; negated")
        return -out, notes
    if sign == "discharge_positive":
        notes.append("current sign from the profile: positive while discharging; kept")
        return out, notes
    usable = np.isfinite(out) & (out != 0)
    basis = "sign of most samples"
    if status is not None:
        discharging = usable & (status == _DISCHARGING)
        if discharging.any():
            usable, basis = discharging, "samples with power_supply_status=DISCHARGING"
    if not usable.any():
        notes.append("current is zero or missing throughout: sign convention not determined")
        return out, notes
    if (out[usable] < 0).sum() > (out[usable] > 0).sum():
        notes.append(
            f"current was negative while discharging (ROS BatteryState convention, from the "
            f"{basis}); negated so that current_a > 0 means discharging"
        )
        return -out, notes
    notes.append(
        f"current was positive while discharging (from the {basis}); kept: current_a > 0 "
        "means discharging"
    )
    return out, notes


def normalise_soc(
    soc: FloatArray, scale: str = "auto", unmeasured: float | None = None
) -> tuple[FloatArray, list[str]]:
    """State of charge as a fraction in [0, 1] (NaN where unknown), and what was done.

    ``scale``: ``fraction`` (0-1), ``percent`` (0-100) or ``auto``: percent when any finite
    value exceeds 1. Negative and non-finite values, ``unmeasured`` and values above 100 % after
    scaling become NaN.
    """
    out = np.where(np.isfinite(soc), soc, np.nan).astype(np.float64)
    notes: list[str] = []
    marked = out == unmeasured if unmeasured is not None else np.zeros(out.shape, dtype=bool)
    if marked.any():
        notes.append(f"soc was {unmeasured:g} (not measured) in {int(marked.sum())} samples: NaN")
        out[marked] = np.nan
    negative = out < 0
    if negative.any():
        notes.append(f"{int(negative.sum())} negative soc values: NaN")
        out[negative] = np.nan
    finite = out[np.isfinite(out)]
    if finite.size == 0:
        notes.append("soc not reported (NaN or missing throughout)")
        return out, notes
    top = float(finite.max())
    if scale == "percent" or (scale == "auto" and top > 1 + _SOC_TOLERANCE):
        how = "from the profile" if scale == "percent" else f"auto: max {top:g}"
        notes.append(f"soc was on a 0-100 scale ({how}); divided by 100")
        out = out / 100.0
    else:
        how = "from the profile" if scale == "fraction" else f"auto: max {top:g}"
        notes.append(f"soc was on a 0-1 scale ({how}); kept")
    above = out > 1 + _SOC_TOLERANCE
    if above.any():
        notes.append(f"{int(above.sum())} soc values above 100 %: NaN")
        out[above] = np.nan
    return np.minimum(out, 1.0), notes


def choose_time(
    log_ns: Int64Array,
    stamp_ns: Int64Array | None,
    policy: str,
    max_skew_ns: int,
    clock: str = "log time",
) -> tuple[Int64Array, str]:
    """The time of every message (ns, UTC) and a note saying where it came from.

    ``policy``: ``log`` (log time), ``header`` (header stamps; unset ones stay 0, i.e. missing)
    or ``auto`` (header stamp where it is set and within ``max_skew_ns`` of the log time,
    otherwise log time). ``clock`` names what ``log_ns`` is in the note.
    """
    if stamp_ns is None:
        return log_ns, clock
    if policy == "log":
        return log_ns, clock
    if policy == "header":
        return stamp_ns, "header stamps"
    good = (stamp_ns > 0) & (np.abs(stamp_ns - log_ns) <= max_skew_ns)
    skew_s = max_skew_ns / 1e9
    if good.all():
        return stamp_ns, "header stamps"
    if not good.any():
        return log_ns, f"log time (header stamps unset or more than {skew_s:g} s from log time)"
    bad = int((~good).sum())
    note = f"header stamps (log time for {bad} messages, stamp unset or off by > {skew_s:g} s)"
    return np.where(good, stamp_ns, log_ns), note


class TimeOrder(NamedTuple):
    """Rows to keep, in time order, and how many were dropped or moved."""

    rows: npt.NDArray[np.intp]
    missing: int
    out_of_order: int
    duplicates: int

    def warnings(self, stream: str) -> list[str]:
        """One sentence per problem found, naming ``stream``."""
        out = []
        if self.missing:
            out.append(f"{stream}: {self.missing} samples without a time stamp dropped")
        if self.out_of_order:
            out.append(f"{stream}: {self.out_of_order} samples out of time order; sorted")
        if self.duplicates:
            out.append(f"{stream}: {self.duplicates} samples with a duplicate time stamp dropped")
        return out


def order_by_time(t_ns: Int64Array) -> TimeOrder:
    """Drop samples without a time (t <= 0), sort the rest stably, drop repeated times.

    Of samples sharing a time stamp the first in log order is kept.
    """
    valid = np.flatnonzero(t_ns > 0)
    missing = int(t_ns.size - valid.size)
    t = t_ns[valid]
    out_of_order = int((np.diff(t) < 0).sum())
    if out_of_order:
        valid = valid[np.argsort(t, kind="stable")]
        t = t_ns[valid]
    keep = np.ones(valid.size, dtype=bool)
    keep[1:] = np.diff(t) != 0
    return TimeOrder(valid[keep], missing, out_of_order, int((~keep).sum()))


def quat_to_euler(
    qw: FloatArray, qx: FloatArray, qy: FloatArray, qz: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Roll, pitch, yaw in radians (intrinsic Z-Y-X) of unit quaternions; NaN where the
    quaternion is not finite or has (near) zero norm. At pitch +-90 degrees (gimbal lock) roll
    is 0 and yaw carries the whole rotation about the vertical."""
    norm = np.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    bad = ~np.isfinite(norm) | (norm < 1e-6)
    safe = np.where(bad, 1.0, norm)
    w, x, y, z = (np.where(bad, np.nan, q / safe) for q in (qw, qx, qy, qz))
    sin_pitch = np.clip(2 * (w * y - z * x), -1.0, 1.0)
    locked = np.abs(sin_pitch) > 1 - 1e-12
    roll = np.where(locked, 0.0, np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)))
    pitch = np.arcsin(sin_pitch)
    yaw = np.where(
        locked,
        np.arctan2(-2 * (x * y - w * z), 1 - 2 * (x * x + z * z)),
        np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)),
    )
    return roll, pitch, yaw


def _wrap(angle: FloatArray) -> FloatArray:
    wrapped: FloatArray = (angle + np.pi) % (2 * np.pi) - np.pi
    return wrapped


def ned_to_enu_attitude(
    roll: FloatArray, pitch: FloatArray, yaw: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Euler angles of an FRD body in a NED world (PX4) as FLU body in ENU world (ROS REP 103)."""
    return roll, -pitch, _wrap(np.pi / 2 - yaw)


def rotate_by_quat(
    q: tuple[FloatArray, FloatArray, FloatArray, FloatArray],
    v: tuple[FloatArray, FloatArray, FloatArray],
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Vectors ``v`` (body frame) expressed in the world frame by the rotations ``q`` (w, x, y,
    z; body to world). NaN where the quaternion has no direction."""
    qw, qx, qy, qz = q
    norm = np.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    norm = np.where(norm < 1e-6, np.nan, norm)
    w, x, y, z = qw / norm, qx / norm, qy / norm, qz / norm
    vx, vy, vz = v
    # v' = v + 2w (u x v) + 2 u x (u x v), u = (x, y, z)
    cx, cy, cz = y * vz - z * vy, z * vx - x * vz, x * vy - y * vx
    ccx, ccy, ccz = y * cz - z * cy, z * cx - x * cz, x * cy - y * cx
    return vx + 2 * (w * cx + ccx), vy + 2 * (w * cy + ccy), vz + 2 * (w * cz + ccz)


def interp_angle(
    t_src: Int64Array, angle: FloatArray, t_dst: Int64Array, periodic: bool
) -> FloatArray:
    """``angle`` (rad) sampled at ``t_src`` interpolated linearly at ``t_dst``; NaN outside
    the source's time span. ``periodic`` angles (yaw) are unwrapped first and wrapped after."""
    finite = np.isfinite(angle)
    if finite.sum() < 1:
        return np.full(t_dst.shape, np.nan)
    ts, a = t_src[finite], angle[finite]
    if periodic:
        a = np.unwrap(a)
    base = ts[0]
    out = np.interp((t_dst - base).astype(np.float64), (ts - base).astype(np.float64), a)
    out[(t_dst < ts[0]) | (t_dst > ts[-1])] = np.nan
    return _wrap(out) if periodic else out
