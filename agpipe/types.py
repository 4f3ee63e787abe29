"""Frozen records shared by every layer: the grid, the terrain, and a plan.

Grids are numpy arrays indexed ``[row, col]``; row 0 is the north edge of a north-up raster.
World coordinates are metres in the terrain's projected CRS (``GridSpec.crs``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = [
    "FloatArray",
    "GridSpec",
    "Mode",
    "Plan",
    "PlanStats",
    "PlanStatus",
    "SwitchKind",
    "SwitchPoint",
    "Terrain",
    "Waypoints",
]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class GridSpec:
    """Georeferencing of a north-up raster grid in a metric CRS.

    ``transform`` holds the affine coefficients ``(a, b, c, d, e, f)`` in rasterio/GDAL order:
    ``x = a*col + b*row + c`` and ``y = d*col + e*row + f`` for pixel corners.
    ``crs`` is the WKT of the projected CRS, or ``None`` for a grid with no real CRS
    (accepted only with an explicit cell size). ``cell_size_m`` is the side of a square cell.
    """

    transform: tuple[float, float, float, float, float, float]
    shape: tuple[int, int]
    crs: str | None
    cell_size_m: float

    @property
    def rows(self) -> int:
        return self.shape[0]

    @property
    def cols(self) -> int:
        return self.shape[1]


@dataclass(frozen=True, eq=False)
class Terrain:
    """A DEM ready for planning: elevation in metres with NaN for nodata, on a metric grid.

    ``notes`` records what ingest did to the source (reprojection, unit conversion, resampling).
    """

    elevation_m: FloatArray
    grid: GridSpec
    source: str = ""
    notes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.elevation_m.shape != self.grid.shape:
            raise ValueError(
                f"elevation shape {self.elevation_m.shape} does not match grid {self.grid.shape}"
            )


class SwitchKind(StrEnum):
    """A switch between the modes: the one home of the switch kind names (a StrEnum, so it is
    the plain string in every table and file)."""

    TAKEOFF = "takeoff"  # drive -> fly
    LANDING = "landing"  # fly -> drive


class Mode(StrEnum):
    """A robot's mode: the one home of the mode names and of their integer codes (the order of
    the members: drive 0, fly 1, transition 2), which arrays of modes carry."""

    DRIVE = "drive"
    FLY = "fly"
    TRANSITION = "transition"  # folding or unfolding between drive and fly

    @property
    def code(self) -> int:
        """The integer code of this mode in mode arrays."""
        return list(Mode).index(self)

    @classmethod
    def from_code(cls, code: int) -> Mode:
        """The mode of an integer code (``IndexError`` for an unknown code)."""
        return list(cls)[int(code)]


class PlanStatus(StrEnum):
    OK = "ok"
    INFEASIBLE = "infeasible"
    ERROR = "error"


@dataclass(frozen=True, eq=False)
class Waypoints:
    """A time-parametrised path. All arrays have one entry per waypoint.

    ``x``/``y`` are metres in the terrain CRS, ``z`` absolute elevation in metres (the ground
    when driving), ``fly`` is True for waypoints flown (a waypoint's mode is the mode of the
    edge that arrives at it; the first waypoint has the mode of the first edge), ``t_s`` seconds
    from the start, ``energy_j`` cumulative energy, ``soc`` state of charge in [0, 1].
    ``row``/``col`` are the grid cell of each waypoint (-1 where a smoothed point has none),
    ``level`` the flight level index (-1 on the ground). ``soc_p05``/``soc_p95``: the SOC's 5 %
    and 95 % quantiles at each waypoint (the plan's band, ``agpipe.energy.band``; None without).
    """

    x: FloatArray
    y: FloatArray
    z: FloatArray
    fly: npt.NDArray[np.bool_]
    t_s: FloatArray
    energy_j: FloatArray
    soc: FloatArray
    row: npt.NDArray[np.int64]
    col: npt.NDArray[np.int64]
    level: npt.NDArray[np.int64]
    soc_p05: FloatArray | None = None
    soc_p95: FloatArray | None = None

    def __len__(self) -> int:
        return int(self.x.shape[0])

    @property
    def modes(self) -> list[str]:
        return [Mode.FLY.value if f else Mode.DRIVE.value for f in self.fly]


@dataclass(frozen=True)
class SwitchPoint:
    """A take-off or landing place.

    ``x``/``y``/``z`` are where the switch happens (``z`` the ground elevation); the ``initial_*``
    fields are the point the searches found before switching-point optimisation (equal to the
    final point when no optimiser ran). ``r_value`` and ``fitness`` are the optimiser's terrain
    term R and fitness F at the chosen point (NaN without an optimiser).
    """

    kind: SwitchKind
    x: float
    y: float
    z: float
    initial_x: float
    initial_y: float
    initial_z: float
    r_value: float = float("nan")
    fitness: float = float("nan")
    initial_fitness: float = float("nan")


@dataclass(frozen=True)
class PlanStats:
    """What a planner did: node expansions per phase and time per phase in seconds."""

    expansions: int = 0
    phase_times_s: tuple[tuple[str, float], ...] = ()
    n_phases: int = 0
    extra: tuple[tuple[str, float], ...] = ()


@dataclass(frozen=True, eq=False)
class Plan:
    """The one result type of every planner.

    A failed plan has ``status`` ``infeasible`` (the request was fine; no path within the limits)
    or ``error`` and a ``reason``; its ``waypoints`` may hold the part planned before failing,
    or ``None``. Energies in joules, times in seconds, SOC in [0, 1]. ``energy_j_p95``: the 95 %
    quantile of the energy; ``reserve_breach_probability``: the probability that the SOC falls
    below the battery reserve (both NaN without a band; ``agpipe.energy.band``).
    """

    status: PlanStatus
    planner: str
    reason: str = ""
    waypoints: Waypoints | None = None
    switch_points: tuple[SwitchPoint, ...] = ()
    stats: PlanStats = field(default_factory=PlanStats)
    energy_j: float = float("nan")
    duration_s: float = float("nan")
    drive_distance_m: float = float("nan")
    fly_distance_m: float = float("nan")
    soc_final: float = float("nan")
    soc_min: float = float("nan")
    plan_time_s: float = float("nan")
    energy_j_p95: float = float("nan")
    reserve_breach_probability: float = float("nan")
    metadata: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status is PlanStatus.OK

    @property
    def n_switches(self) -> int:
        return len(self.switch_points)
