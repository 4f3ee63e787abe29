"""The ranges of the numbers a user types: command-line options, scenario CSV cells and
pipeline parameters take each from here, so one fact has one home.

A number outside its range is refused where it is read, before any work, with a message that
names the range (``1e-30 is not in the range 0.001 to 100000 m``): a cell size of 1e-30 m or
1e308 m, a seed of 2**70 or a noise scale of 1e300 would otherwise fail deep inside a library.
The bounds are generous; they only keep values where the arithmetic stays finite and exact.
"""

from __future__ import annotations

import math
from typing import NamedTuple

__all__ = [
    "CELL_SIZE_M",
    "DISTANCE_M",
    "EVALUATIONS",
    "FLY_HEIGHT_M",
    "MODE_RATE_HZ",
    "NOISE_SCALE",
    "PERCENTILE",
    "RATE_HZ",
    "REGION_SIZE_M",
    "RISK",
    "SEED",
    "SEEDS",
    "STOP_FRACTION",
    "SWITCHES",
    "TASK_TIMEOUT_S",
    "TIME_OFFSET_S",
    "WORKERS",
    "Range",
]


class Range(NamedTuple):
    """Numbers from ``low`` to ``high`` (both included; ``low`` excluded when ``low_open``,
    ``high`` when ``high_open``), integers only when ``integer``; ``unit`` is shown after the
    range."""

    low: float
    high: float
    unit: str = ""
    low_open: bool = False
    integer: bool = False
    high_open: bool = False

    def text(self) -> str:
        """The range as a user reads it: ``0.001 to 100000 m``, ``above 0 and at most 1000 Hz``."""
        unit = f" {self.unit}" if self.unit else ""
        low, high = _number(self.low, self.integer), _number(self.high, self.integer)
        if self.low_open or self.high_open:
            above = f"above {low}" if self.low_open else f"at least {low}"
            below = f"below {high}" if self.high_open else f"at most {high}"
            return f"{above} and {below}{unit}"
        return f"{low} to {high}{unit}"

    def contains(self, value: float) -> bool:
        """Whether ``value`` (finite, an integer when ``integer``) is in the range."""
        if isinstance(value, bool) or (self.integer and not isinstance(value, int)):
            return False
        if not self.integer and not math.isfinite(value):
            return False
        above = value > self.low if self.low_open else value >= self.low
        below = value < self.high if self.high_open else value <= self.high
        return above and below

    def parse(self, text: str | float) -> float:
        """``text`` (or a number) as an ``int`` or ``float`` inside the range; ValueError that
        names the range otherwise."""
        value: float
        if isinstance(text, (int, float)) and not isinstance(text, bool):
            value = text
        else:
            try:
                value = int(str(text), 10) if self.integer else float(text)
            except (TypeError, ValueError):
                kind = "an integer" if self.integer else "a number"
                raise ValueError(f"{text!r} is not {kind} ({self.text()})") from None
        if self.integer and isinstance(value, float) and value.is_integer():
            value = int(value)
        if self.integer and not isinstance(value, int):
            raise ValueError(f"{text} is not an integer ({self.text()})")
        if not self.contains(value):
            raise ValueError(f"{text} is not in the range {self.text()}")
        return int(value) if self.integer else float(value)


def _number(value: float, integer: bool) -> str:
    if integer:
        return str(int(value))
    if abs(value) < 1e6:
        return f"{value:g}"
    return f"{value:.0e}".replace("e+0", "e").replace("e+", "e")


CELL_SIZE_M = Range(0.001, 100_000.0, "m")
"""A DEM cell, given or resampled to (``--cell-size``, ``--resolution``, ``--drive-step``)."""
DISTANCE_M = Range(0.0, 1_000_000.0, "m")
"""A distance on the ground (``--goal-tolerance``)."""
FLY_HEIGHT_M = Range(0.0, 10_000.0, "m")
REGION_SIZE_M = Range(1.0, 1_000_000.0, "m")
SEED = Range(0, 2**32 - 1, integer=True)
"""A random seed: what NumPy's legacy seeding and every stream derived from it accept."""
SEEDS = Range(1, 10_000, integer=True)
EVALUATIONS = Range(1, 1_000_000, integer=True)
SWITCHES = Range(0, 10_000, integer=True)
WORKERS = Range(1, 1024, integer=True)
RATE_HZ = Range(0.0, 1000.0, "Hz", low_open=True)
"""A viewer file's playback rate (``--rate``)."""
MODE_RATE_HZ = Range(0.0, 1000.0, "Hz")
NOISE_SCALE = Range(0.0, 1000.0)
STOP_FRACTION = Range(0.0, 1.0, low_open=True)
PERCENTILE = Range(0.0, 100.0)
TASK_TIMEOUT_S = Range(1.0, 7 * 24 * 3600.0, "s")
"""``plan-batch --task-timeout``: how long a handed-out scenario may go without a result."""
RISK = Range(0.0, 1.0, low_open=True, high_open=True)
"""``--risk P``: the accepted probability of falling below the battery reserve."""
TIME_OFFSET_S = Range(-1_000_000.0, 1_000_000.0, "s")
"""``--align OFFSET``: seconds into the run at which the plan starts."""
