"""The robot's mode over time (drive / fly / transition): read from a topic or inferred.

A mode table holds one row per reported mode (a mode topic) or per change (inferred); the mode
holds from a row's time until the next row. Inference uses, best first: the PX4 land detector
(landed -> drive, else fly), the PX4 arming state (armed -> fly), or the height above the start
(above :attr:`ModeInference.fly_height_m` -> fly, so a ground robot that never leaves the ground
is ``drive`` throughout).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from agpipe.logs.topics import FloatArray, Int64Array
from agpipe.types import Mode

__all__ = [
    "MODE_ALIASES",
    "ModeInference",
    "ModeTrace",
    "mode_from_armed",
    "mode_from_height",
    "mode_from_labels",
    "mode_from_landed",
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
    """Parameters of mode inference from the height above the start position.

    ``fly_height_m``: the robot flies while it is more than this above its start height (pose z,
    up). A ground robot climbing a hill by more than this is misread as flying; the run's notes
    say the mode was inferred, and calibration can use the DEM to tell the two apart.
    """

    fly_height_m: float = 1.0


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


def mode_from_height(t_ns: Int64Array, z_up_m: FloatArray, params: ModeInference) -> ModeTrace:
    """Change rows from the height above the first position (``z_up_m``, metres, up)."""
    finite = np.isfinite(z_up_m)
    t, z = t_ns[finite], z_up_m[finite]
    if t.size == 0:
        return ModeTrace(t, (), "no finite height to infer the mode from")
    flying = (z - z[0]) > params.fly_height_m
    if not flying.any():
        note = (
            f"inferred drive throughout: the height stayed within {params.fly_height_m:g} m "
            "of the start"
        )
        return ModeTrace(t[:1], (_DRIVE,), note)
    modes = [_FLY if f else _DRIVE for f in flying]
    note = f"inferred from the height above the start (fly above {params.fly_height_m:g} m)"
    return _changes(t, modes, note)
