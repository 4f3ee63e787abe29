"""Put a recorded run on a plan's time line and into the plan's CRS (pure: tables in, arrays out).

Space: the run's position is odometry whose frame is ``map`` (the DEM's CRS, as agpipe's
simulator and a map-localised robot publish it), else GNSS fixes projected into the plan CRS with
:mod:`agpipe.terrain.crs`, else odometry in a local frame (``odom``), moved onto the plan by the
2D rotation and translation that fit it best to the plan at the same times (a note gives them:
its drift stays, its frame's heading and origin do not). GNSS altitude is shifted by one constant
so that the run starts at the plan's start elevation (ellipsoid versus DEM heights).

Time: plan time ``t_s = 0`` is put at a run time ``t0_ns`` (ns on the run's clock: UTC, or
sim time near 1970, see :attr:`TimeAlignment.clock`), and every run sample gets
``t_s = (t_ns - t0_ns) / 1e9``. ``start`` puts it at the first position sample, ``OFFSET`` (s)
that many seconds after it, and ``auto`` matches the motion onsets: the first time the run is
more than ``onset_distance_m`` (GNSS: ``gnss_onset_distance_m``, after a running median over
``gnss_smoothing_s``) from where it started, against the same for the plan.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import UTC, datetime
from enum import StrEnum

import numpy as np
import numpy.typing as npt
import pandas as pd

from agpipe.compare.inputs import PlannedPath, RunStreams
from agpipe.energy.measured import table_power_w
from agpipe.errors import ConfigError, LogError
from agpipe.ranges import TIME_OFFSET_S
from agpipe.types import FloatArray

__all__ = [
    "UTC_AFTER_NS",
    "AlignMode",
    "AlignParams",
    "AlignedRun",
    "PositionSource",
    "RunPositions",
    "TimeAlignment",
    "TimeRequest",
    "align_run",
    "motion_onset_s",
    "run_positions",
]

IntArray = npt.NDArray[np.int64]

UTC_AFTER_NS = 631_152_000 * 1_000_000_000
"""1990-01-01T00:00:00Z in ns: a run clock earlier than this is a simulator's clock or time
since boot (a ROS sim-time bag, a ULog without GPS time), not UTC."""


class AlignMode(StrEnum):
    AUTO = "auto"
    START = "start"
    OFFSET = "offset"


class PositionSource(StrEnum):
    """Where the run's position came from."""

    ODOMETRY = "odometry"  # pose in a map frame: the DEM's CRS
    GNSS = "gnss"  # fixes projected into the plan CRS
    LOCAL = "local-odometry"  # pose in a local frame, rigidly fitted to the plan


@dataclass(frozen=True)
class TimeRequest:
    """How to align in time: ``auto``, ``start`` or a fixed ``offset_s`` (seconds after the
    run's first position sample at which the plan starts)."""

    mode: AlignMode = AlignMode.AUTO
    offset_s: float = 0.0

    @classmethod
    def parse(cls, text: str) -> TimeRequest:
        """``auto``, ``start`` or a number of seconds (the ``--align`` option)."""
        value = text.strip().lower()
        if value in (AlignMode.AUTO, AlignMode.START):
            return cls(AlignMode(value))
        try:
            offset = float(value.removesuffix("s"))
        except ValueError:
            raise ConfigError(
                f"align {text!r}: expected auto, start or an offset in seconds"
            ) from None
        if not TIME_OFFSET_S.contains(offset):
            raise ConfigError(f"align {text!r}: the offset must be in {TIME_OFFSET_S.text()}")
        return cls(AlignMode.OFFSET, offset)

    def __str__(self) -> str:
        return f"{self.offset_s:g}" if self.mode is AlignMode.OFFSET else self.mode.value


@dataclass(frozen=True)
class AlignParams:
    """Alignment settings. Distances in metres, times in seconds.

    ``position``: ``auto`` (map odometry, else GNSS, else local odometry), ``odometry``
    (pose, map frame or translated), ``gnss``. ``map_frames``: pose frames taken to be the
    DEM's CRS.
    """

    onset_distance_m: float = 1.0
    gnss_onset_distance_m: float = 3.0
    gnss_smoothing_s: float = 2.0
    idle_end_s: float = 5.0
    position: str = "auto"
    map_frames: tuple[str, ...] = ("map",)

    def __post_init__(self) -> None:
        names = ("onset_distance_m", "gnss_onset_distance_m", "gnss_smoothing_s", "idle_end_s")
        for name in names:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"AlignParams.{name} = {value!r}: expected > 0")
        if self.position not in ("auto", "odometry", "gnss"):
            raise ConfigError(f"position source {self.position!r}: expected auto, odometry or gnss")


@dataclass(frozen=True, eq=False)
class RunPositions:
    """Run positions before time alignment: ns on the run's clock and metres in the plan CRS
    (``z`` up)."""

    t_ns: IntArray
    x: FloatArray
    y: FloatArray
    z: FloatArray
    source: PositionSource
    notes: tuple[str, ...] = ()


@dataclass(frozen=True)
class TimeAlignment:
    """Plan ``t_s = 0`` is at run time ``t0_ns`` (ns on the run's clock), ``offset_s``
    seconds after the run's first position sample. ``run_onset_s``/``plan_onset_s``: motion
    onsets found (``auto``), seconds from the run's first sample and from the plan's start."""

    mode: AlignMode
    t0_ns: int
    offset_s: float
    run_onset_s: float = math.nan
    plan_onset_s: float = math.nan

    @property
    def clock(self) -> str:
        """``utc`` when the run's clock reads a date (after :data:`UTC_AFTER_NS`), else
        ``sim-time``: a simulator's clock or time since boot, which starts near 1970 and
        must not be shown as a date."""
        return "utc" if self.t0_ns >= UTC_AFTER_NS else "sim-time"

    @property
    def t0_iso(self) -> str:
        """``t0_ns`` as an ISO 8601 UTC time, or '' on a sim-time clock."""
        if self.clock != "utc":
            return ""
        stamp = datetime.fromtimestamp(self.t0_ns // 1_000_000_000, tz=UTC)
        return stamp.strftime("%Y-%m-%dT%H:%M:%S") + f".{self.t0_ns % 1_000_000_000:09d}Z"


@dataclass(frozen=True, eq=False)
class AlignedRun:
    """A run on the plan's time line (``*_t_s``: seconds, plan ``t_s``; negative before the plan
    starts) and in the plan CRS (metres).

    ``power_w`` is the battery power (positive discharging, NaN where not measured), ``soc`` in
    [0, 1] (NaN where not reported); ``mode_t_s``/``mode`` the mode changes (drive, fly,
    transition). ``end_s`` is where the comparison ends: the last position sample, or when the
    run stopped moving if it then stood still for more than ``idle_end_s``. ``z_reliable`` is
    False when z is a GNSS altitude or unknown (then distances are horizontal).
    """

    time: TimeAlignment
    end_s: float
    source: PositionSource
    t_s: FloatArray
    x: FloatArray
    y: FloatArray
    z: FloatArray
    z_reliable: bool
    battery_t_s: FloatArray | None
    power_w: FloatArray | None
    soc: FloatArray | None
    mode_t_s: FloatArray | None
    mode: tuple[str, ...] | None
    mode_inferred: bool
    notes: tuple[str, ...]

    @property
    def has_battery(self) -> bool:
        return self.battery_t_s is not None and len(self.battery_t_s) > 0


def _clean(frame: pd.DataFrame, cols: tuple[str, ...]) -> pd.DataFrame:
    good = np.ones(len(frame), dtype=bool)
    for c in cols:
        good &= np.isfinite(frame[c].to_numpy(dtype=np.float64))
    return frame.loc[good].sort_values("t_ns", kind="stable")


def _from_pose(pose: pd.DataFrame, source: PositionSource, note: str) -> RunPositions:
    p = _clean(pose, ("x_m", "y_m", "z_m"))
    return RunPositions(
        p["t_ns"].to_numpy(np.int64),
        p["x_m"].to_numpy(np.float64),
        p["y_m"].to_numpy(np.float64),
        p["z_m"].to_numpy(np.float64),
        source,
        (note,),
    )


def _from_gnss(gnss: pd.DataFrame, crs_wkt: str) -> RunPositions:
    from agpipe.terrain.crs import transform_points

    g = _clean(gnss, ("lat_deg", "lon_deg"))
    if "status" in g:
        g = g[g["status"].to_numpy() >= 0]
    if len(g) < 2:
        raise LogError("the run's GNSS stream has fewer than 2 valid fixes")
    x, y = transform_points(
        "EPSG:4326", crs_wkt, g["lon_deg"].to_numpy(np.float64), g["lat_deg"].to_numpy(np.float64)
    )
    alt = g["alt_m"].to_numpy(np.float64)
    alt = np.where(np.isfinite(alt), alt, np.nan)
    note = f"position: {len(g)} GNSS fixes projected into the plan CRS"
    return RunPositions(g["t_ns"].to_numpy(np.int64), x, y, alt, PositionSource.GNSS, (note,))


def run_positions(run: RunStreams, crs_wkt: str | None, params: AlignParams) -> RunPositions:
    """The run's positions in the plan CRS (see the module docstring for the choice)."""
    pose = run.pose if run.pose is not None and len(run.pose) >= 2 else None
    gnss = run.gnss if run.gnss is not None and len(run.gnss) >= 2 else None
    frame = ""
    if pose is not None and "frame" in pose:
        frames = pose["frame"].astype(str).unique().tolist()
        frame = frames[0] if len(frames) == 1 else ""
    in_map = pose is not None and frame in params.map_frames
    if params.position in ("auto", "odometry") and in_map and pose is not None:
        return _from_pose(
            pose, PositionSource.ODOMETRY, f"position: odometry in frame {frame} (the DEM's CRS)"
        )
    no_fix = ""
    if params.position in ("auto", "gnss") and gnss is not None:
        if not crs_wkt:
            if params.position == "gnss":
                raise LogError("GNSS positions need a plan with a CRS; this plan has none")
        else:
            try:
                return _from_gnss(gnss, crs_wkt)
            except LogError as err:
                # A receiver that never got a fix (status < 0): use the odometry instead.
                if params.position == "gnss" or pose is None:
                    raise
                no_fix = f" ({err}: GNSS not used)"
    if params.position in ("auto", "odometry") and pose is not None:
        return _from_pose(
            pose,
            PositionSource.LOCAL,
            f"position: odometry in the local frame {frame or '(mixed frames)'}{no_fix}",
        )
    wanted = {"auto": "pose or GNSS", "odometry": "pose", "gnss": "GNSS"}[params.position]
    raise LogError(f"run {run.source}: no {wanted} stream to take positions from")


def _running_median(values: FloatArray, window: int) -> FloatArray:
    if window <= 1:
        return values
    series = pd.Series(values).rolling(window, center=True, min_periods=1).median()
    return np.asarray(series.to_numpy(dtype=np.float64), np.float64)


def motion_onset_s(t_s: FloatArray, points: FloatArray, distance_m: float) -> float:
    """First time (s, interpolated) at which ``points`` (n, k) is more than ``distance_m`` from
    ``points[0]``; NaN when it never is."""
    d = np.linalg.norm(points - points[0], axis=1)
    beyond = np.flatnonzero(d > distance_m)
    if beyond.size == 0:
        return math.nan
    i = int(beyond[0])
    if i == 0:
        return float(t_s[0])
    frac = (distance_m - d[i - 1]) / (d[i] - d[i - 1]) if d[i] > d[i - 1] else 1.0
    return float(t_s[i - 1] + frac * (t_s[i] - t_s[i - 1]))


def _plan_onset_s(plan: PlannedPath, distance_m: float, use_z: bool) -> float:
    step = 0.05
    t = np.arange(0.0, plan.duration_s + step, step)
    cols = [
        np.interp(t, plan.t_s, a) for a in ((plan.x, plan.y, plan.z) if use_z else (plan.x, plan.y))
    ]
    return motion_onset_s(t, np.column_stack(cols), distance_m)


def _motion_points(pos: RunPositions, params: AlignParams) -> tuple[FloatArray, FloatArray, float]:
    """Seconds from the first sample, the points motion is judged on (GNSS: horizontal, after a
    running median) and the distance that counts as moving."""
    gnss = pos.source is PositionSource.GNSS
    t_run = np.asarray((pos.t_ns - pos.t_ns[0]) / 1e9, np.float64)
    cols = [pos.x, pos.y] if gnss else [pos.x, pos.y, pos.z]
    if gnss:
        rate = (len(t_run) - 1) / max(float(t_run[-1]), 1e-9)
        window = max(1, round(params.gnss_smoothing_s * rate))
        cols = [_running_median(c, window) for c in cols]
    distance = params.gnss_onset_distance_m if gnss else params.onset_distance_m
    return t_run, np.column_stack(cols), distance


def _time_alignment(
    plan: PlannedPath, pos: RunPositions, request: TimeRequest, params: AlignParams
) -> tuple[TimeAlignment, list[str]]:
    first_ns = int(pos.t_ns[0])
    notes: list[str] = []
    if request.mode is AlignMode.START:
        return TimeAlignment(AlignMode.START, first_ns, 0.0), notes
    if request.mode is AlignMode.OFFSET:
        t0 = first_ns + round(request.offset_s * 1e9)
        return TimeAlignment(AlignMode.OFFSET, t0, request.offset_s), notes
    use_z = pos.source is not PositionSource.GNSS
    t_run, points, distance = _motion_points(pos, params)
    run_onset = motion_onset_s(t_run, points, distance)
    plan_onset = _plan_onset_s(plan, distance, use_z)
    if not (math.isfinite(run_onset) and math.isfinite(plan_onset)):
        who = "run" if not math.isfinite(run_onset) else "plan"
        notes.append(
            f"align auto: the {who} never moves {distance:g} m from its start; aligned at the "
            "run's first sample instead"
        )
        return TimeAlignment(AlignMode.START, first_ns, 0.0, run_onset, plan_onset), notes
    offset = run_onset - plan_onset
    notes.append(
        f"align auto: motion onset at {run_onset:.2f} s into the run and {plan_onset:.2f} s into "
        f"the plan ({distance:g} m from the start); plan starts {offset:.2f} s into the run"
    )
    return (
        TimeAlignment(
            AlignMode.AUTO, first_ns + round(offset * 1e9), offset, run_onset, plan_onset
        ),
        notes,
    )


def _fit_local(
    plan: PlannedPath, t_s: FloatArray, x: FloatArray, y: FloatArray, z: FloatArray, end_s: float
) -> tuple[FloatArray, FloatArray, FloatArray, str]:
    """Local odometry moved onto the plan: the 2D rotation and translation that best fit its
    positions (from the plan's start to ``end_s``) to the plan's at the same times (least
    squares), and a vertical shift that puts it at the plan's start elevation."""
    part = (t_s >= 0.0) & (t_s <= end_s)
    if np.count_nonzero(part) < 2:
        part = np.ones(len(t_s), dtype=bool)
    tp = np.clip(t_s[part], 0.0, plan.duration_s)
    run_xy = np.column_stack([x[part], y[part]])
    plan_xy = np.column_stack([np.interp(tp, plan.t_s, plan.x), np.interp(tp, plan.t_s, plan.y)])
    mr, mp = run_xy.mean(axis=0), plan_xy.mean(axis=0)
    u, _, vt = np.linalg.svd((run_xy - mr).T @ (plan_xy - mp))
    rot = (u @ vt).T
    if np.linalg.det(rot) < 0.0:  # a reflection is not a frame change
        vt[-1] *= -1.0
        rot = (u @ vt).T
    moved = (np.column_stack([x, y]) - mr) @ rot.T + mp
    dz = float(plan.z[0] - np.interp(0.0, t_s, z))
    angle = math.degrees(math.atan2(rot[1, 0], rot[0, 0]))
    note = (
        f"position: local odometry rotated by {angle:.1f} deg and moved onto the plan (the 2D "
        f"rigid fit to the plan at the same times), z shifted by {dz:+.1f} m"
    )
    return moved[:, 0].copy(), moved[:, 1].copy(), z + dz, note


def _mode_series(
    run: RunStreams, t0_ns: int
) -> tuple[FloatArray | None, tuple[str, ...] | None, bool]:
    if run.mode is None or len(run.mode) == 0:
        return None, None, False
    m = run.mode.sort_values("t_ns", kind="stable")
    inferred = bool(m["inferred"].any()) if "inferred" in m else False
    t = (m["t_ns"].to_numpy(np.int64) - t0_ns) / 1e9
    return np.asarray(t, np.float64), tuple(m["mode"].astype(str).tolist()), inferred


def align_run(
    plan: PlannedPath,
    run: RunStreams,
    request: TimeRequest = TimeRequest(),
    params: AlignParams = AlignParams(),
) -> AlignedRun:
    """``run`` on ``plan``'s time line and in its CRS (see the module docstring)."""
    pos = run_positions(run, plan.crs_wkt, params)
    if len(pos.t_ns) < 2:
        raise LogError(f"run {run.source}: fewer than 2 position samples")
    timing, notes = _time_alignment(plan, pos, request, params)
    notes = [*run.notes, *pos.notes, *notes]
    t_s = (pos.t_ns - timing.t0_ns) / 1e9
    end_s = float(t_s[-1])
    t_run, points, distance = _motion_points(pos, params)
    stand = motion_onset_s(t_run[::-1], points[::-1], distance)
    if math.isfinite(stand) and float(t_run[-1]) - stand > params.idle_end_s:
        end_s = float(stand - (timing.t0_ns - pos.t_ns[0]) / 1e9)
        notes.append(
            f"the run stands still for its last {float(t_run[-1]) - stand:.1f} s; compared up "
            f"to when it stopped (plan time {end_s:.1f} s)"
        )
    x, y, z = pos.x.copy(), pos.y.copy(), pos.z.copy()
    z_reliable = pos.source is PositionSource.ODOMETRY
    start = np.array([plan.x[0], plan.y[0], plan.z[0]])
    if pos.source is PositionSource.LOCAL:
        x, y, z, note = _fit_local(plan, t_s, x, y, z, end_s)
        notes.append(note)
    elif pos.source is PositionSource.GNSS:
        first = t_s <= max(float(t_s[0]), 0.0) + 1.0
        alt0 = float(np.nanmedian(z[first])) if np.any(np.isfinite(z[first])) else math.nan
        if math.isfinite(alt0):
            z = z + (start[2] - alt0)
            notes.append(
                f"position: GNSS altitude shifted by {start[2] - alt0:+.1f} m to the plan's "
                "start elevation; distances are horizontal"
            )
        else:
            z = np.interp(t_s, plan.t_s, plan.z)
            notes.append("position: GNSS has no altitude; z follows the plan")
    bat_t: FloatArray | None = None
    power: FloatArray | None = None
    soc: FloatArray | None = None
    if run.battery is not None and len(run.battery) > 0:
        b = run.battery.sort_values("t_ns", kind="stable")
        bat_t = np.asarray((b["t_ns"].to_numpy(np.int64) - timing.t0_ns) / 1e9, np.float64)
        power = table_power_w(b)
        soc = b["soc"].to_numpy(np.float64) if "soc" in b else np.full(len(b), np.nan)
    else:
        notes.append("the run has no battery stream: energy and SOC metrics are NaN")
    mode_t, mode, inferred = _mode_series(run, timing.t0_ns)
    if mode is None:
        notes.append("the run has no mode stream: per-mode energies and switches are NaN")
    elif inferred:
        notes.append("the run's mode was inferred at ingest, not logged")
    return AlignedRun(
        time=timing,
        end_s=end_s,
        source=pos.source,
        t_s=np.asarray(t_s, np.float64),
        x=x,
        y=y,
        z=z,
        z_reliable=z_reliable,
        battery_t_s=bat_t,
        power_w=power,
        soc=soc,
        mode_t_s=mode_t,
        mode=mode,
        mode_inferred=inferred,
        notes=tuple(notes),
    )
