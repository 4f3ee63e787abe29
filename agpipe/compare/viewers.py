"""``compare.mcap`` (Foxglove) and ``compare.rrd`` (Rerun): the plan and the run on one time line.

Both files reuse the plan writers' helpers (:mod:`agpipe.outputs.foxglove`,
:mod:`agpipe.outputs.rerun`): the plan's channels under ``/plan`` (``plan``), the run's under
``/real`` (``real``), each a path coloured by mode with SOC and cumulative energy series, plus
power (``/plan/power``, ``/real/power``; ``plots/power_w/*``) and the run's cross-track error
(``/real/cross_track``; ``plots/cross_track_m/real``). Time: MCAP log time is the run's UTC
clock, ``t0_ns + round(t_s * 1e9)`` with ``t0_ns`` the run time at which the plan starts; the
Rerun timeline ``time`` is ``t_s`` as a duration. Only the compared part of the run (plan
``t_s`` 0 to the run's end) is written, at most ``max_rate_hz`` samples per second.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from agpipe.compare.align import AlignedRun
from agpipe.compare.inputs import PlannedPath
from agpipe.compare.metrics import Comparison
from agpipe.types import FloatArray, Terrain

__all__ = [
    "COMPARE_PLOTS",
    "POWER_SCHEMA",
    "RealSamples",
    "real_samples",
    "write_compare_mcap",
    "write_compare_rrd",
]

POWER_SCHEMA: dict[str, Any] = {
    "title": "agpipe.Power",
    "type": "object",
    "properties": {"power_w": {"type": ["number", "null"], "description": "electrical power in W"}},
    "required": ["power_w"],
}
CROSS_TRACK_SCHEMA: dict[str, Any] = {
    "title": "agpipe.CrossTrack",
    "type": "object",
    "properties": {
        "cross_track_m": {
            "type": ["number", "null"],
            "description": "horizontal distance to the planned path in m",
        }
    },
    "required": ["cross_track_m"],
}
COMPARE_PLOTS: tuple[tuple[str, str], ...] = (
    ("plots/soc", "SOC: plan and real"),
    ("plots/power_w", "Power (W): plan and real"),
    ("plots/energy_j", "Energy (J): plan and real"),
    ("plots/cross_track_m", "Cross-track error (m)"),
)
_VERSIONED = ("agpipe", "foxglove-sdk", "rerun-sdk", "mcap")


@dataclass(frozen=True, eq=False)
class RealSamples:
    """The run's compared part at most ``max_rate_hz``: plan time (s), CRS metres, mode (True
    flying or folding), measured SOC and energy (J, from plan start; NaN without a battery) and
    cross-track (m), all interpolated onto the position samples."""

    t_s: FloatArray
    x: FloatArray
    y: FloatArray
    z: FloatArray
    fly: npt.NDArray[np.bool_]
    soc: FloatArray
    energy_j: FloatArray
    cross_track_m: FloatArray


def real_samples(run: AlignedRun, comparison: Comparison, max_rate_hz: float) -> RealSamples:
    """Position samples of the compared part, thinned to at most ``max_rate_hz``."""
    series = comparison.series
    keep = (run.t_s >= 0.0) & (run.t_s <= run.end_s)
    t = run.t_s[keep]
    grid = np.arange(t[0], t[-1], 1.0 / max_rate_hz)
    pick = np.unique(np.concatenate([np.searchsorted(t, grid), [len(t) - 1]]))
    ts = t[pick]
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
        x=run.x[keep][pick],
        y=run.y[keep][pick],
        z=run.z[keep][pick],
        fly=np.asarray(fly, dtype=bool),
        soc=battery(series.soc_measured),
        energy_j=battery(series.energy_measured_j),
        cross_track_m=np.interp(ts, series.t_s, series.cross_track_m),
    )


def _versions() -> dict[str, str]:
    out = {}
    for name in _VERSIONED:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "not installed"
    return out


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
        "time_convention": "log_time_ns = time_origin_ns + round(t_s * 1e9), t_s = plan time",
        "versions": json.dumps(_versions(), sort_keys=True),
        **extra,
    }


def _frame(plan: PlannedPath, terrain: Terrain | None) -> Any:
    from agpipe.outputs._scene import MapFrame

    if terrain is not None:
        return MapFrame.of_grid(terrain.grid)
    return MapFrame(math.floor(float(plan.x.min())), math.floor(float(plan.y.min())), plan.crs_wkt)


def _path_arrays(path: PlannedPath | RealSamples) -> dict[str, Any]:
    """The per-waypoint arrays both viewer writers take for a planned or a real path."""
    return {
        "t_s": path.t_s,
        "x": path.x,
        "y": path.y,
        "z": path.z,
        "fly": path.fly,
        "soc": path.soc,
        "energy_j": path.energy_j,
    }


def _marker_m(plan: PlannedPath) -> float:
    cell = plan.cell_size_m
    return 2.0 * cell if math.isfinite(cell) and cell > 0 else 2.0


def _power_steps(comparison: Comparison, plan: PlannedPath) -> tuple[FloatArray, FloatArray]:
    """The plan's power as points at each edge's start and just before its end (steps)."""
    t0 = comparison.series.plan_power_t_s
    p = comparison.series.plan_power_w
    t1 = np.append(t0[1:], plan.duration_s) - 1e-6
    t = np.column_stack([t0, np.maximum(t1, t0)]).ravel()
    return t, np.repeat(p, 2)


def write_compare_mcap(
    path: Path,
    *,
    plan: PlannedPath,
    run: AlignedRun,
    comparison: Comparison,
    terrain: Terrain | None,
    metadata: Mapping[str, str] = {},
    max_rate_hz: float = 10.0,
) -> Path:
    """Write the comparison as a Foxglove MCAP at ``path`` (atomically) and return ``path``."""
    from agpipe.outputs.foxglove import (
        add_path_channels,
        add_terrain_channels,
        build_terrain_scene,
        open_mcap_atomic,
    )

    real = real_samples(run, comparison, max_rate_hz)
    start_ns = run.time.t0_ns
    scene = build_terrain_scene(terrain) if terrain is not None else None
    frame = scene.frame if scene is not None else _frame(plan, None)
    marker = _marker_m(plan)
    with open_mcap_atomic(path) as target:
        if scene is not None:
            add_terrain_channels(target, scene, start_ns=start_ns)
        add_path_channels(
            target,
            "/plan",
            frame=frame,
            **_path_arrays(plan),
            marker_size_m=marker,
            switch_points=plan.switch_points,
            start_ns=start_ns,
        )
        add_path_channels(
            target,
            "/real",
            frame=frame,
            **_path_arrays(real),
            marker_size_m=marker,
            start_ns=start_ns,
        )
        series: list[tuple[str, dict[str, Any], str, FloatArray, FloatArray]] = [
            ("/plan/power", POWER_SCHEMA, "power_w", *_power_steps(comparison, plan)),
            (
                "/real/power",
                POWER_SCHEMA,
                "power_w",
                comparison.series.battery_t_s,
                comparison.series.power_measured_w,
            ),
            (
                "/real/cross_track",
                CROSS_TRACK_SCHEMA,
                "cross_track_m",
                real.t_s,
                real.cross_track_m,
            ),
        ]
        for topic, schema, key, t_s, values in series:
            channel = target.channel(topic, schema=schema)
            log_ns = (start_ns + np.rint(t_s * 1e9).astype(np.int64)).tolist()
            for tns, v in zip(log_ns, values.tolist(), strict=True):
                payload = {key: v if math.isfinite(v) else None}
                channel.log(json.dumps(payload).encode("utf-8"), log_time=tns)
        target.writer.write_metadata("agpipe", _record(plan, run, comparison, metadata))
    return path


def write_compare_rrd(
    path: Path,
    *,
    plan: PlannedPath,
    run: AlignedRun,
    comparison: Comparison,
    terrain: Terrain | None,
    metadata: Mapping[str, str] = {},
    max_rate_hz: float = 10.0,
) -> Path:
    """Write the comparison as a Rerun recording at ``path`` (atomically), with a blueprint of
    the 3D view beside SOC, power, energy and cross-track plots, and return ``path``."""
    import rerun as rr

    from agpipe.outputs.rerun import (
        TIMELINE,
        log_path_entities,
        log_terrain_entities,
        open_rrd_atomic,
        plan_blueprint,
    )

    real = real_samples(run, comparison, max_rate_hz)
    frame = _frame(plan, terrain)
    marker = _marker_m(plan)
    blueprint = plan_blueprint(plots=COMPARE_PLOTS)
    with open_rrd_atomic(
        path, recording_name=f"compare {plan.scenario_id}", blueprint=blueprint
    ) as rec:
        values = rr.AnyValues()
        for key, value in _record(plan, run, comparison, metadata).items():
            values.with_component_from_data(key, [value])
        rec.send_property("agpipe", values)
        if terrain is not None:
            log_terrain_entities(rec, terrain, frame=frame)
        log_path_entities(
            rec,
            "plan",
            frame=frame,
            **_path_arrays(plan),
            marker_size_m=marker,
            switch_points=plan.switch_points,
        )
        log_path_entities(
            rec,
            "real",
            frame=frame,
            **_path_arrays(real),
            marker_size_m=marker,
        )
        plan_t, plan_p = _power_steps(comparison, plan)
        for entity, t_s, scalars in (
            ("plots/power_w/plan", plan_t, plan_p),
            (
                "plots/power_w/real",
                comparison.series.battery_t_s,
                comparison.series.power_measured_w,
            ),
            ("plots/cross_track_m/real", real.t_s, real.cross_track_m),
        ):
            if len(t_s) == 0:
                continue
            offsets = np.rint(t_s * 1e9).astype(np.int64).astype("timedelta64[ns]")
            rec.send_columns(
                entity,
                indexes=[rr.TimeColumn(TIMELINE, duration=offsets)],
                columns=rr.Scalars.columns(scalars=np.asarray(scalars, np.float64)),
            )
    return path
