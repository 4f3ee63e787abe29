"""``compare.mcap`` (Foxglove) and ``compare.rrd`` (Rerun): the plan and the run on one time line.

Both files reuse the plan writers' helpers (:mod:`agpipe.outputs.foxglove`,
:mod:`agpipe.outputs.rerun`): the plan's channels under ``/plan`` (``plan``), the run's under
``/real`` (``real``), each a path coloured by mode with SOC, cumulative energy and mode series,
plus power (``/plan/power``, ``/real/power``; ``plots/power_w/*``), the run's cross-track error
(``/real/cross_track``) and the differences real minus plan at the same plan time
(``/diff/position``, ``/diff/soc``, ``/diff/energy``; ``plots/error/*``).

Both robots are on one playback grid: plan time ``k / rate_hz`` s. The plan is sampled along
its path (:mod:`agpipe.outputs.timeline`), the run interpolated between its aligned position
samples (so its pose rate is the plan's, whatever the log's rate; gaps of more than
:data:`MAX_GAP_S` are not bridged). Measured power stays at the battery samples.

Time: MCAP log time is the run's clock (UTC, or sim time near 1970:
``time_origin_clock`` in the metadata), ``t0_ns + round(t_s * 1e9)`` with ``t0_ns`` the run
time at which the plan starts; the Rerun timeline ``time`` is ``t_s`` as a duration. Only the
compared part of the run (plan ``t_s`` 0 to the run's end) is written.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from agpipe.compare.align import AlignedRun
from agpipe.compare.inputs import PlannedPath
from agpipe.compare.metrics import Comparison
from agpipe.outputs._files import package_versions
from agpipe.outputs._scene import MapFrame
from agpipe.outputs.timeline import DEFAULT_RATE_HZ, PathDrawing, TimedPath, Track, plan_drawing
from agpipe.outputs.viewers import ViewerKind
from agpipe.types import FloatArray, Terrain

__all__ = [
    "COMPARE_ERROR_PLOTS",
    "COMPARE_PLOTS",
    "Differences",
    "RealSamples",
    "differences",
    "real_samples",
    "write_compare_viewer",
]

SERIES_TITLES = {
    "power_w": "Power",
    "cross_track_m": "CrossTrack",
    "position_error_m": "PositionError",
    "soc_error": "SocError",
    "energy_error_j": "EnergyError",
}
SERIES_DOCS = {
    "power_w": "electrical power in W (positive discharging)",
    "cross_track_m": "horizontal distance to the planned path in m",
    "position_error_m": "distance from the real to the planned robot at the same plan time, m",
    "soc_error": "real minus planned SOC at the same plan time",
    "energy_error_j": "real minus planned cumulative energy at the same plan time, J",
}
COMPARE_PLOTS: tuple[tuple[str, str], ...] = (
    ("plots/soc", "SOC: plan and real"),
    ("plots/power_w", "Power (W): plan and real"),
    ("plots/mode", "Mode (1 = flying): plan and real"),
    ("plots/energy_j", "Energy (J): plan and real"),
)
COMPARE_ERROR_PLOTS: tuple[tuple[str, str], ...] = (
    ("plots/error/position_m", "Position error (m): real - plan"),
    ("plots/cross_track_m", "Cross-track error (m)"),
    ("plots/error/soc", "SOC error: real - plan"),
    ("plots/error/energy_j", "Energy error (J): real - plan"),
)
_VERSIONED = ("agpipe", "foxglove-sdk", "rerun-sdk", "mcap")


@dataclass(frozen=True, eq=False)
class RealSamples(Track):
    """The run's compared part on the playback grid (plan time ``k / rate_hz`` s): a
    :class:`~agpipe.outputs.timeline.Track` of CRS metres interpolated between position samples
    (grid points inside a gap of more than :data:`MAX_GAP_S` between samples are left out), mode
    (True flying or folding), measured SOC and energy (J, from plan start; NaN without a
    battery), plus the cross-track distance ``cross_track_m`` (m)."""

    cross_track_m: FloatArray


MAX_GAP_S = 2.0
"""Longest gap (s) between two run positions across which the playback grid interpolates."""


def real_samples(run: AlignedRun, comparison: Comparison, rate_hz: float) -> RealSamples:
    """The compared part of the run on the plan's playback grid at ``rate_hz``."""
    series = comparison.series
    keep = (run.t_s >= 0.0) & (run.t_s <= run.end_s)
    t = run.t_s[keep]
    k0, k1 = math.ceil(float(t[0]) * rate_hz - 1e-9), math.floor(float(t[-1]) * rate_hz + 1e-9)
    grid = np.arange(k0, k1 + 1, dtype=np.float64) / rate_hz
    after = np.clip(np.searchsorted(t, grid, side="left"), 1, len(t) - 1)
    gap = t[after] - t[after - 1]
    ts = grid[gap <= max(MAX_GAP_S, 2.0 / rate_hz)]
    if run.mode is not None and run.mode_t_s is not None:
        idx = np.clip(np.searchsorted(run.mode_t_s, ts, side="right") - 1, 0, len(run.mode) - 1)
        fly = np.isin(np.array(run.mode, dtype=object)[idx], ["fly", "transition"])
    else:
        fly = np.zeros(len(ts), dtype=bool)

    def battery(values: FloatArray) -> FloatArray:
        good = np.isfinite(values)
        if len(series.battery_t_s) == 0 or not np.any(good):
            return np.full(len(ts), np.nan)
        return np.asarray(np.interp(ts, series.battery_t_s[good], values[good]), np.float64)

    return RealSamples(
        t_s=ts,
        x=np.interp(ts, t, run.x[keep]),
        y=np.interp(ts, t, run.y[keep]),
        z=np.interp(ts, t, run.z[keep]),
        fly=np.asarray(fly, dtype=bool),
        soc=battery(series.soc_measured),
        energy_j=battery(series.energy_measured_j),
        cross_track_m=np.interp(ts, series.t_s, series.cross_track_m),
    )


@dataclass(frozen=True, eq=False)
class Differences:
    """Real minus planned at the same plan time, on the real samples inside the plan's time:
    ``position_m`` the distance between the two robots (3D for map odometry, else horizontal),
    ``soc`` and ``energy_j`` (NaN without a battery)."""

    t_s: FloatArray
    position_m: FloatArray
    soc: FloatArray
    energy_j: FloatArray


def differences(plan: TimedPath, real: RealSamples, use_z: bool) -> Differences:
    """The difference series of the real samples within the plan's time span."""
    inside = real.t_s <= plan.t_s[-1] + 1e-9
    t = real.t_s[inside]
    dx = real.x[inside] - np.interp(t, plan.t_s, plan.x)
    dy = real.y[inside] - np.interp(t, plan.t_s, plan.y)
    dz = real.z[inside] - np.interp(t, plan.t_s, plan.z) if use_z else np.zeros(len(t))
    return Differences(
        t_s=t,
        position_m=np.sqrt(dx**2 + dy**2 + dz**2),
        soc=real.soc[inside] - np.interp(t, plan.t_s, plan.soc),
        energy_j=real.energy_j[inside] - np.interp(t, plan.t_s, plan.energy_j),
    )


def _num(value: float) -> float | None:
    return value if math.isfinite(value) else None


def _record(
    plan: PlannedPath, run: AlignedRun, comparison: Comparison, extra: Mapping[str, str]
) -> dict[str, str]:
    metrics = {
        k: (_num(v) if isinstance(v, float) else v) for k, v in comparison.metrics.scalars().items()
    }
    return {
        "kind": "compare",
        "scenario_id": plan.scenario_id,
        "metrics": json.dumps(metrics, sort_keys=True),
        "notes": json.dumps(list(comparison.metrics.notes)),
        "align_mode": run.time.mode.value,
        "align_offset_s": repr(run.time.offset_s),
        "position_source": run.source.value,
        "time_origin_ns": str(run.time.t0_ns),
        "time_origin_clock": run.time.clock,
        "time_origin_utc": run.time.t0_iso,
        "time_convention": "log_time_ns = time_origin_ns + round(t_s * 1e9), t_s = plan time",
        "versions": json.dumps(package_versions(_VERSIONED), sort_keys=True),
        **extra,
    }


def _frame(plan: PlannedPath, terrain: Terrain | None) -> MapFrame:
    """The terrain's map frame, or without one a frame at the plan's south-west corner."""
    if terrain is not None:
        return MapFrame.of_grid(terrain.grid)
    return MapFrame(math.floor(float(plan.x.min())), math.floor(float(plan.y.min())), plan.crs_wkt)


def _paths(
    plan: PlannedPath, run: AlignedRun, comparison: Comparison, rate_hz: float
) -> tuple[dict[str, PathDrawing], RealSamples, Differences]:
    """The two paths both files draw, ``plan`` and ``real`` (markers two plan cells wide), the
    real samples and the differences, on the playback grid at ``rate_hz``."""
    cell = plan.cell_size_m
    marker = 2.0 * cell if math.isfinite(cell) and cell > 0 else 2.0
    planned = plan_drawing(plan, plan.switch_points, marker, rate_hz)
    real = real_samples(run, comparison, rate_hz)
    diff = differences(planned.samples, real, run.z_reliable)
    return {"plan": planned, "real": PathDrawing(real, marker)}, real, diff


def _series(
    comparison: Comparison, real: RealSamples, diff: Differences
) -> list[tuple[str, str, str, FloatArray, FloatArray]]:
    """(MCAP topic, Rerun entity, JSON key, plan time s, values) of the series beyond the
    paths: measured power, cross-track and the three differences."""
    s = comparison.series
    return [
        ("/real/power", "plots/power_w/real", "power_w", s.battery_t_s, s.power_measured_w),
        (
            "/real/cross_track",
            "plots/cross_track_m/real",
            "cross_track_m",
            real.t_s,
            real.cross_track_m,
        ),
        ("/diff/position", "plots/error/position_m", "position_error_m", diff.t_s, diff.position_m),
        ("/diff/soc", "plots/error/soc", "soc_error", diff.t_s, diff.soc),
        ("/diff/energy", "plots/error/energy_j", "energy_error_j", diff.t_s, diff.energy_j),
    ]


def _schema(key: str) -> dict[str, Any]:
    return {
        "title": f"agpipe.{SERIES_TITLES[key]}",
        "type": "object",
        "properties": {key: {"type": ["number", "null"], "description": SERIES_DOCS[key]}},
        "required": [key],
    }


class _Shown(NamedTuple):
    """What both files show, computed once: the two paths, the series beyond them and the
    ``agpipe`` metadata record."""

    drawings: dict[str, PathDrawing]
    series: list[tuple[str, str, str, FloatArray, FloatArray]]
    record: dict[str, str]


def write_compare_viewer(
    kind: ViewerKind,
    path: Path,
    *,
    plan: PlannedPath,
    run: AlignedRun,
    comparison: Comparison,
    terrain: Terrain | None,
    metadata: Mapping[str, str] = {},
    rate_hz: float = DEFAULT_RATE_HZ,
) -> Path:
    """Write the comparison at ``path`` (atomically) and return ``path``: ``compare.mcap``
    (Foxglove) for ``kind`` mcap, ``compare.rrd`` (Rerun, with a blueprint of the 3D view beside
    the SOC, power, mode and energy plots and the error plots) for rrd. ``terrain`` None: no
    terrain drawn."""
    drawings, real, diff = _paths(plan, run, comparison, rate_hz)
    record = _record(plan, run, comparison, metadata) | {"rate_hz": repr(rate_hz)}
    shown = _Shown(drawings, _series(comparison, real, diff), record)
    if kind is ViewerKind.MCAP:
        _write_mcap(path, shown, _frame(plan, terrain), terrain, run.time.t0_ns)
    else:
        _write_rrd(path, shown, _frame(plan, terrain), terrain, plan.scenario_id)
    return path


def _write_mcap(
    path: Path, shown: _Shown, frame: MapFrame, terrain: Terrain | None, start_ns: int
) -> None:
    from agpipe.outputs.foxglove import (
        add_number_channel,
        add_path_channels,
        add_terrain_channels,
        build_terrain_scene,
        open_mcap_atomic,
    )

    with open_mcap_atomic(path) as target:
        if terrain is not None:
            add_terrain_channels(target, build_terrain_scene(terrain), start_ns=start_ns)
        for name, drawing in shown.drawings.items():
            add_path_channels(target, f"/{name}", drawing, frame=frame, start_ns=start_ns)
        for topic, _, key, t_s, values in shown.series:
            add_number_channel(target, topic, _schema(key), t_s, values, start_ns=start_ns)
        target.write_metadata("agpipe", shown.record)


def _write_rrd(
    path: Path, shown: _Shown, frame: MapFrame, terrain: Terrain | None, scenario_id: str
) -> None:
    import rerun as rr

    from agpipe.outputs.rerun import (
        TIMELINE,
        log_path_entities,
        log_terrain_entities,
        open_rrd_atomic,
        plan_blueprint,
    )

    blueprint = plan_blueprint(plots=COMPARE_PLOTS, errors=COMPARE_ERROR_PLOTS)
    with open_rrd_atomic(path, recording_name=f"compare {scenario_id}", blueprint=blueprint) as rec:
        values = rr.AnyValues()
        for key, value in shown.record.items():
            values.with_component_from_data(key, [value])
        rec.send_property("agpipe", values)
        if terrain is not None:
            log_terrain_entities(rec, terrain, frame=frame)
        for name, drawing in shown.drawings.items():
            log_path_entities(rec, name, drawing, frame=frame)
        for _, entity, _, t_s, scalars in shown.series:
            if len(t_s) == 0:
                continue
            offsets = np.rint(t_s * 1e9).astype(np.int64).astype("timedelta64[ns]")
            rec.send_columns(
                entity,
                indexes=[rr.TimeColumn(TIMELINE, duration=offsets)],
                columns=rr.Scalars.columns(scalars=np.asarray(scalars, np.float64)),
            )
