"""Frozen records of calibration: a run's streams as arrays, the options, and the fit results.

Times inside a :class:`RunStreams` are seconds from the run's ``t0_ns`` (UTC nanoseconds), so
float64 keeps sub-microsecond resolution over days. Angles are radians unless a name says
``_deg``; powers watts, energies joules.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
import numpy.typing as npt

from agpipe.errors import ConfigError
from agpipe.types import FloatArray

__all__ = [
    "REGIMES",
    "BatterySeries",
    "CalibrationOptions",
    "GnssSeries",
    "ImuSeries",
    "IntArray",
    "ModeSeries",
    "PoseSeries",
    "RunStreams",
]

IntArray = npt.NDArray[np.int64]

REGIMES = (
    "hover",
    "forward",
    "climb",
    "descent",
    "drive_level",
    "drive_uphill",
    "drive_downhill",
    "idle",
    "transition",
)
"""Regime labels, indexed by the integer codes the observations carry."""


@dataclass(frozen=True, eq=False)
class BatterySeries:
    """Battery samples: voltage (V), current (A, positive discharging), SOC (0-1); NaN = absent."""

    t_s: FloatArray
    voltage_v: FloatArray
    current_a: FloatArray
    soc: FloatArray


@dataclass(frozen=True, eq=False)
class PoseSeries:
    """Position (m), velocity (m/s) in the pose frame (ENU, z up) and attitude (rad, ROS ZYX)."""

    t_s: FloatArray
    x_m: FloatArray
    y_m: FloatArray
    z_m: FloatArray
    vx_mps: FloatArray
    vy_mps: FloatArray
    vz_mps: FloatArray
    roll_rad: FloatArray
    pitch_rad: FloatArray
    yaw_rad: FloatArray
    frame: str = ""


@dataclass(frozen=True, eq=False)
class ImuSeries:
    """IMU samples in the sensor's frame: orientation (rad; NaN when not measured), specific
    force (m/s^2, about +9.81 along up at rest) and angular velocity (rad/s)."""

    t_s: FloatArray
    roll_rad: FloatArray
    pitch_rad: FloatArray
    yaw_rad: FloatArray
    ax_mps2: FloatArray
    ay_mps2: FloatArray
    az_mps2: FloatArray
    wz_radps: FloatArray
    frame: str = ""


@dataclass(frozen=True, eq=False)
class GnssSeries:
    """GNSS fixes: WGS 84 latitude/longitude (degrees) and altitude (m); NaN without a fix."""

    t_s: FloatArray
    lat_deg: FloatArray
    lon_deg: FloatArray
    alt_m: FloatArray


@dataclass(frozen=True, eq=False)
class ModeSeries:
    """Mode rows: the mode ``codes[i]`` (:attr:`agpipe.types.Mode.code`) holds from ``t_s[i]``
    to the next row's time. A change is known only to ``resolution_s`` (the message interval
    of a topic that repeats its mode, e.g. 1 s for a 1 Hz String topic; 0 when it publishes on
    change)."""

    t_s: FloatArray
    codes: IntArray
    resolution_s: float = 0.0  # interval of a mode topic that repeats its mode (0: on change)

    def at(self, t_s: FloatArray) -> IntArray:
        """Mode code at each time (the first row's mode before the first row)."""
        idx = np.searchsorted(self.t_s, t_s, side="right") - 1
        return np.asarray(self.codes[np.clip(idx, 0, len(self.codes) - 1)], np.int64)


@dataclass(frozen=True, eq=False)
class RunStreams:
    """One ingested run's streams (``None`` where the run has no table) and its provenance."""

    run_id: str
    source: str
    sha256: str
    log_format: str
    simulated: bool
    t0_ns: int
    battery: BatterySeries | None
    pose: PoseSeries | None
    imu: ImuSeries | None
    gnss: GnssSeries | None
    modes: ModeSeries | None
    mode_inferred: bool = False
    notes: tuple[str, ...] = ()
    vehicle: dict[str, Any] = field(default_factory=dict)  # ULog facts (ULogSource.vehicle)
    mass_kg: float = float("nan")  # per-run mass from a runs CSV (NaN: the prior's)

    @property
    def px4_sitl(self) -> bool:
        """A PX4 SITL log: its battery is PX4's simulated one, not a measurement."""
        return self.simulated and self.log_format == "ulog"


@dataclass(frozen=True)
class CalibrationOptions:
    """Every setting of ``agpipe calibrate`` (see ``docs/calibration.md``).

    Segmentation: observations closer than ``mode_guard_s`` (s) to a mode change or
    ``regime_guard_s`` to a regime change are not fitted (the pose is smoothed there and the
    power steps); samples across a stream gap longer than ``max_gap_s`` are not interpolated.
    Velocities are averaged over ``velocity_smooth_s`` before the regime is chosen: flying,
    ``hover_speed_mps`` (horizontal) and ``climb_rate_mps`` (vertical) split hover, forward
    flight, climb and descent; driving, ``min_drive_speed_mps`` splits idle from moving and
    ``level_slope_deg`` level from uphill and downhill. Driving observations whose course changes
    by more than ``turn_guard_deg`` within ``regime_guard_s`` are not fitted (corners).

    Power: ``soc_window_s`` is the window of the SOC-slope power when no current is logged.

    Fit: ``loss`` (scipy ``least_squares`` robust loss) with ``f_scale`` in units of each mode's
    robust residual scale; a parameter is identified when it has at least ``min_samples``
    observations, its estimate is not on a bound and the half-width of its ``confidence``
    interval is at most ``max_relative_ci`` of its value; of two parameters correlated beyond
    ``max_correlation``, the worse determined one goes back to its prior when its interval is
    wider than ``confounded_relative_ci`` (so that it does not blur the other).
    ``drive_step_m`` is the planner's grid step (the DEM cell), needed to turn
    ``standby_mode = "per_step"`` (J per grid move) into power; ``None`` takes the DEM's cell
    size when a DEM is given.

    Limits: the sustained value of an angle is its running median over ``sustain_s``; limits are
    the ``limit_percentile`` of the sustained values over driving. The landing slope limit is
    fitted only from at least ``min_switch_places`` take-off/landing places with a DEM under
    them (the steepest of a few landings says little about what the robot could land on).
    ``imu_mount_rpy_deg`` is the
    IMU's orientation in the robot body (roll, pitch, yaw of a base_link -> imu static transform,
    degrees); ``None`` levels the IMU automatically when its median up axis is more than
    ``level_tolerance_deg`` away from z.
    """

    mode_guard_s: float = 0.25
    regime_guard_s: float = 1.0
    max_gap_s: float = 2.0
    velocity_smooth_s: float = 0.5
    hover_speed_mps: float = 0.5
    climb_rate_mps: float = 0.3
    min_drive_speed_mps: float = 0.1
    turn_guard_deg: float = 10.0
    level_slope_deg: float = 2.0
    soc_window_s: float = 10.0
    loss: str = "soft_l1"
    f_scale: float = 2.0
    confidence: float = 0.95
    max_relative_ci: float = 0.5
    max_correlation: float = 0.9
    confounded_relative_ci: float = 0.1
    min_samples: int = 5
    drive_step_m: float | None = None
    sustain_s: float = 1.0
    limit_percentile: float = 99.0
    min_switch_places: int = 3
    level_tolerance_deg: float = 20.0
    imu_mount_rpy_deg: tuple[float, float, float] | None = None
    bounds: dict[str, tuple[float, float]] = field(
        default_factory=lambda: {
            "motor_efficiency": (0.01, 10.0),  # > 1 is fitted to be reported, never written
            "drag_coefficient": (0.0, 10.0),
            "friction_coefficient": (0.0, 2.0),
            "standby_energy_j": (0.0, 1.0e5),
            "transform_energy_j": (0.0, 1.0e8),
        },
        hash=False,
    )

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float) and not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(f"calibration option {f.name} = {value}: expected >= 0")
        if self.loss not in ("linear", "soft_l1", "huber", "cauchy", "arctan"):
            raise ConfigError(f"calibration option loss = {self.loss!r}: unknown loss")
        if not 0.0 < self.confidence < 1.0:
            raise ConfigError(f"calibration option confidence = {self.confidence}: in (0, 1)")
        if not 0.0 < self.limit_percentile <= 100.0:
            raise ConfigError(
                f"calibration option limit_percentile = {self.limit_percentile}: in (0, 100]"
            )
        if self.min_samples < 2:
            raise ConfigError(f"calibration option min_samples = {self.min_samples}: >= 2")
        if self.drive_step_m is not None and not (
            math.isfinite(self.drive_step_m) and self.drive_step_m > 0.0
        ):
            raise ConfigError(f"calibration option drive_step_m = {self.drive_step_m}: > 0")
        if self.f_scale <= 0.0:
            raise ConfigError(f"calibration option f_scale = {self.f_scale}: > 0")
        for name, (low, high) in self.bounds.items():
            if not (math.isfinite(low) and math.isfinite(high) and low < high):
                raise ConfigError(f"calibration bounds for {name}: ({low}, {high}) is empty")
