"""The robot's mode over time (drive / fly / transition): read from a topic or inferred.

A mode table holds one row per reported mode (a mode topic) or per change (inferred); the mode
holds from a row's time until the next row. Inference uses, best first: a land detector
(landed -> drive, else fly), the arming state (armed -> fly), or the motion (height above the
take-off point, vertical speed and the IMU: :func:`mode_from_motion`), so a ground robot that
never leaves the ground is ``drive`` throughout.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from agpipe.logs.topics import FloatArray, Int64Array
from agpipe.types import Mode

__all__ = [
    "MODE_ALIASES",
    "ModeInference",
    "ModeTrace",
    "mode_from_armed",
    "mode_from_labels",
    "mode_from_landed",
    "mode_from_motion",
    "off_the_ground",
    "still_rotors",
]

_DRIVE, _FLY, _TRANSITION = Mode.DRIVE.value, Mode.FLY.value, Mode.TRANSITION.value
MODE_ALIASES: Mapping[str, str] = {
    "drive": _DRIVE,
    "driving": _DRIVE,
    "ground": _DRIVE,
    "fly": _FLY,
    "flying": _FLY,
    "flight": _FLY,
    "air": _FLY,
    "transition": _TRANSITION,
    "transform": _TRANSITION,
    "transforming": _TRANSITION,
}
"""Mode topic labels (lower case) understood without a profile's ``modes`` table."""


@dataclass(frozen=True)
class ModeInference:
    """The thresholds of the airborne rule for logs without a mode topic, land detector or
    arming state (:func:`mode_from_motion`; docs/ingest.md, "Mode").

    - ``fly_height_m``: airborne while more than this above the take-off point (the height
      where the IMU last said the rotors were still, else the first position);
    - ``climb_speed_mps``, ``lift_off_height_m``: a flight reaches back to its lift-off, the
      last time before it that the robot climbed slower than this and was within this height of
      the take-off point (never before the IMU last said the rotors were still);
    - ``landed_height_m``, ``landed_speed_mps``, ``landed_time_s``: back within this height of
      the take-off point, slower than this vertically, for this long: landed (at the start of
      that time);
    - ``still_accel_std_mps2``: an IMU whose acceleration magnitude varies less than this
      (standard deviation over each whole second) says the rotors are still: on the ground,
      whatever the height says (a barometer drifts by metres on the ground). A noise-free IMU
      (a simulator's: no variation at all) says nothing and is not used;
    - ``min_flight_s``: a shorter "flight" is not one (a vehicle carried by hand, an EKF
      height reset on the ground).

    A ground robot climbing a hill by more than ``fly_height_m`` while moving is misread as
    flying; the run's notes say how the mode was inferred.
    """

    fly_height_m: float = 1.0
    climb_speed_mps: float = 0.3
    lift_off_height_m: float = 0.1
    landed_height_m: float = 0.5
    landed_speed_mps: float = 0.2
    landed_time_s: float = 2.0
    still_accel_std_mps2: float = 0.1
    min_flight_s: float = 2.0


class ModeTrace(NamedTuple):
    """Mode rows: time (ns, UTC), mode, and a note on where the modes came from."""

    t_ns: Int64Array
    modes: tuple[str, ...]
    note: str


def _changes(t_ns: Int64Array, modes: Sequence[str], note: str) -> ModeTrace:
    keep = [i for i in range(len(modes)) if i == 0 or modes[i] != modes[i - 1]]
    return ModeTrace(t_ns[keep], tuple(modes[i] for i in keep), note)


def mode_from_labels(
    t_ns: Int64Array, labels: Sequence[str], extra: Mapping[str, str] | None = None
) -> tuple[ModeTrace, dict[str, int]]:
    """Mode rows from the strings of a mode topic, and the count of each label not understood.

    Labels are matched case-insensitively against :data:`MODE_ALIASES` and ``extra`` (a
    profile's ``modes`` table, which wins); rows with other labels are dropped. Consecutive rows
    of one mode become one row (the first): a topic that repeats its mode at 1 Hz gives one
    episode per mode, not one per message.
    """
    table = {**MODE_ALIASES, **(extra or {})}
    keep: list[int] = []
    modes: list[str] = []
    unknown: dict[str, int] = {}
    for i, label in enumerate(labels):
        mode = table.get(label.strip().lower())
        if mode is None:
            unknown[label] = unknown.get(label, 0) + 1
            continue
        keep.append(i)
        modes.append(mode)
    return _changes(t_ns[keep], modes, "mode topic"), unknown


def mode_from_landed(t_ns: Int64Array, landed: FloatArray, where: str) -> ModeTrace:
    """Change rows from a land detector (``landed`` 1 or 0, NaN where a message says nothing
    about it): landed -> drive, airborne -> fly. ``where`` names the field, for the note."""
    finite = np.isfinite(landed)
    modes = [_DRIVE if v > 0.5 else _FLY for v in landed[finite]]
    return _changes(t_ns[finite], modes, f"inferred from the land detector ({where})")


def mode_from_armed(t_ns: Int64Array, armed: FloatArray, where: str) -> ModeTrace:
    """Change rows from the arming state (``armed`` 1 or 0, NaN: not said): armed -> fly,
    otherwise drive. ``where`` names the field, for the note.

    Time spent armed on the ground counts as flying; the land detector is better when logged.
    """
    finite = np.isfinite(armed)
    modes = [_FLY if v > 0.5 else _DRIVE for v in armed[finite]]
    return _changes(t_ns[finite], modes, f"inferred from the arming state ({where}; armed = fly)")


_MIN_BIN_SAMPLES = 5  # IMU samples a second needs for its spread to count
_NOISE_FREE = 1e-6  # m/s2: an IMU that never varies more than this is a simulator's


def still_rotors(
    t_ns: Int64Array, imu_t_ns: Int64Array, accel_mps2: FloatArray, params: ModeInference
) -> tuple[npt.NDArray[np.bool_], str]:
    """Per time of ``t_ns``: True where the IMU says the rotors are still (the standard
    deviation of the acceleration magnitude ``accel_mps2`` over that whole second is below
    ``params.still_accel_std_mps2``), and how the IMU was used, in words."""
    still = np.zeros(t_ns.shape, dtype=bool)
    finite = np.isfinite(accel_mps2)
    if imu_t_ns.size == 0 or not finite.any():
        return still, "no IMU"
    sec = (imu_t_ns[finite] - imu_t_ns[finite][0]) // 1_000_000_000
    bins, first, n = np.unique(sec, return_index=True, return_counts=True)
    a = accel_mps2[finite]
    spread = np.array([a[i : i + k].std() for i, k in zip(first, n, strict=True)])
    spread[n < _MIN_BIN_SAMPLES] = np.nan
    if not np.nanmax(spread, initial=0.0) > _NOISE_FREE:
        return still, "the IMU has no noise at all (a simulator's): not used"
    where = np.searchsorted(bins, (t_ns - imu_t_ns[finite][0]) // 1_000_000_000)
    inside = (where < bins.size) & (t_ns >= imu_t_ns[finite][0])
    idx = np.clip(where, 0, bins.size - 1)
    still = inside & (bins[idx] == (t_ns - imu_t_ns[finite][0]) // 1_000_000_000)
    still &= spread[idx] < params.still_accel_std_mps2
    return still, f"IMU still below {params.still_accel_std_mps2:g} m/s2 std over 1 s"


def mode_from_motion(
    t_ns: Int64Array,
    z_up_m: FloatArray,
    vz_up_mps: FloatArray,
    still: npt.NDArray[np.bool_],
    params: ModeInference,
    imu_note: str = "no IMU",
) -> ModeTrace:
    """Change rows from the motion: height above the take-off point, vertical speed and the
    IMU's rotor state (``still``, see :func:`still_rotors`); never from battery power.

    ``z_up_m``: pose height (m, up); ``vz_up_mps``: vertical speed (m/s, up; NaN where not
    logged: the height's derivative is used). See :class:`ModeInference` for the rule.
    """
    finite = np.isfinite(z_up_m)
    t, z, still = t_ns[finite], z_up_m[finite], still[finite]
    if t.size == 0:
        return ModeTrace(t, (), "no finite height to infer the mode from")
    vz = vz_up_mps[finite]
    if t.size > 1:
        slope = np.gradient(z, t / 1e9)
        vz = np.where(np.isfinite(vz), vz, slope)
    else:
        vz = np.where(np.isfinite(vz), vz, 0.0)
    flying = np.zeros(t.size, dtype=bool)
    ref, start, settled, landed_at = float(z[0]), -1, -1, 0
    for i in range(t.size):
        if still[i]:
            if start >= 0:
                flying[start : (settled if settled >= 0 else i)] = True
            start, settled, landed_at, ref = -1, -1, i, float(z[i])
            continue
        above = z[i] - ref
        if start < 0:
            if above > params.fly_height_m:
                j = i
                while j > landed_at and (
                    vz[j - 1] > params.climb_speed_mps or z[j - 1] - ref > params.lift_off_height_m
                ):
                    j -= 1
                start, settled = j, -1
            continue
        calm = above < params.landed_height_m and abs(vz[i]) < params.landed_speed_mps
        if not calm:
            settled = -1
        elif settled < 0:
            settled = i
        elif (t[i] - t[settled]) / 1e9 >= params.landed_time_s:
            flying[start:settled] = True
            ref = float(np.median(z[settled : i + 1]))
            start, landed_at, settled = -1, i, -1
    if start >= 0:  # a log that ends calm near the take-off point ends landed
        flying[start : (settled if settled >= 0 else t.size)] = True
    edges = np.flatnonzero(np.diff(np.concatenate([[0], flying.astype(np.int8), [0]])))
    for begin, end in zip(edges[::2], edges[1::2], strict=True):
        if (t[end - 1] - t[begin]) / 1e9 < params.min_flight_s:
            flying[begin:end] = False
    rule = (
        f"above {params.fly_height_m:g} m over the take-off point, from lift-off (climbing "
        f"{params.climb_speed_mps:g} m/s or {params.lift_off_height_m:g} m up), landed within "
        f"{params.landed_height_m:g} m and {params.landed_speed_mps:g} m/s for "
        f"{params.landed_time_s:g} s, at least {params.min_flight_s:g} s long; {imu_note}"
    )
    if not flying.any():
        return ModeTrace(t[:1], (_DRIVE,), f"inferred drive throughout: never airborne ({rule})")
    modes = [_FLY if f else _DRIVE for f in flying]
    return _changes(t, modes, f"inferred from the motion: airborne {rule}")


def _fly_spans(trace: ModeTrace) -> list[tuple[int, int]]:
    """(start, end) ns of each fly row of a change trace; the last one ends never."""
    ends = [*trace.t_ns[1:].tolist(), np.iinfo(np.int64).max]
    return [
        (int(start), int(end))
        for start, end, mode in zip(trace.t_ns.tolist(), ends, trace.modes, strict=True)
        if mode == _FLY
    ]


def off_the_ground(
    reported: ModeTrace, motion: ModeTrace, ground_ns: int | None
) -> tuple[ModeTrace, list[str]]:
    """``reported`` (from a land detector or the arming state) without the flights in which
    the motion rule (:func:`mode_from_motion`) never has the robot airborne: a land detector
    that says "airborne" on a bench, with the height never above the take-off point, is
    wrong. Only flights after ``ground_ns`` (the first time the IMU said the rotors were still,
    so the take-off point is known; ``None``: never) are judged: a log may start in the air.
    Returns the trace and one line per flight dropped (times from its first row)."""
    airborne = _fly_spans(motion)
    keep = list(reported.modes)
    dropped: list[str] = []
    t0 = int(reported.t_ns[0]) if reported.t_ns.size else 0
    for i, (start, end) in enumerate(_fly_spans(reported)):
        if (
            ground_ns is None
            or start < ground_ns
            or any(a < end and start < b for a, b in airborne)
        ):
            continue
        row = [j for j, m in enumerate(reported.modes) if m == _FLY][i]
        keep[row] = _DRIVE
        until = "the end" if end == np.iinfo(np.int64).max else f"{(end - t0) / 1e9:.1f} s"
        dropped.append(f"{(start - t0) / 1e9:.1f} s to {until}")
    if not dropped:
        return reported, []
    trace = _changes(reported.t_ns, keep, reported.note)
    return trace, dropped
