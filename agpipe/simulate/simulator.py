"""Run simulator: execute a planned path with a "true" robot and write it as a real ROS bag.

The path is re-timed at the true robot's speeds, the electrical power is the true robot's energy
model (:mod:`agpipe.energy.model`) turned into an instantaneous power, and the run is written with
the ``ros`` profile's topics (/battery, /odom, /imu/data, /fix, /mode) plus /agpipe/meta, which
says the run is simulated. See ``docs/simulate.md`` for every modelling choice.

Layers: :func:`build_timeline` and :func:`sample_kinematics` (in :mod:`agpipe.simulate.kinematics`,
re-exported here) are pure (arrays in, records out);
:func:`simulate_run` adds noise, serialises messages with rosbags and writes the bag atomically;
:func:`read_planned_run` reads one scenario of a plan folder. Sensors and messages are in
:mod:`agpipe.simulate.sensors`, the bag writers in :mod:`agpipe.simulate.bags`, the DEM sampler
in :mod:`agpipe.terrain.sampling`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt
import pandas as pd

from agpipe.config import RobotParams, robot_to_dict
from agpipe.energy.model import (
    joules_per_soc,
)
from agpipe.errors import ConfigError, LogError
from agpipe.simulate.bags import BagFormat, write_bag
from agpipe.simulate.battery import BatteryModel
from agpipe.simulate.kinematics import (
    MotionParams,
    TerrainSampler,
    build_timeline,
    path_arrays,
    sample_kinematics,
)
from agpipe.simulate.sensors import (
    NoiseParams,
    RosTypes,
    SensorRates,
    battery_stream,
    battery_trace,
    fix_stream,
    imu_stream,
    mode_changes,
    odom_stream,
    string_stream,
)
from agpipe.terrain.sampling import terrain_sampler
from agpipe.types import FloatArray, Mode, Waypoints

__all__ = [
    "BagFormat",
    "NoiseParams",
    "PlannedRun",
    "SensorRates",
    "SimulationResult",
    "read_planned_run",
    "simulate_run",
    "start_time_ns",
    "terrain_sampler",
]


IntArray = npt.NDArray[np.int64]


_BASE_EPOCH_S = 1_717_243_200  # 2024-06-01T12:00:00Z


@dataclass(frozen=True)
class SimulationResult:
    """What :func:`simulate_run` wrote.

    ``energy_j`` is the electrical energy the true robot used until the run ended,
    ``model_energy_j`` the true robot's model energy of the whole planned path, and
    ``planned_energy_j`` the plan's own final energy (NaN when the waypoints had none), joules.
    Times ``start_ns``/``end_ns`` are UTC nanoseconds of the first and last message stamps.
    """

    path: Path
    format: BagFormat
    message_counts: dict[str, int]
    start_ns: int
    end_ns: int
    duration_s: float
    energy_j: float
    model_energy_j: float
    planned_energy_j: float
    soc_final: float
    stopped_early: bool
    battery_depleted: bool
    n_switches: int
    warnings: tuple[str, ...] = field(default=())

    @property
    def n_messages(self) -> int:
        return sum(self.message_counts.values())


def start_time_ns(seed: int) -> int:
    """UTC start of a simulated run in nanoseconds: 2024-06-01T12:00:00Z plus (seed mod 8760)
    hours, so runs made with different seeds do not overlap in time."""
    return (_BASE_EPOCH_S + (seed % 8760) * 3600) * 1_000_000_000


def simulate_run(
    waypoints: pd.DataFrame | Waypoints | Mapping[str, Any],
    robot: RobotParams,
    *,
    crs_wkt: str | None,
    fmt: BagFormat | str,
    out: str | os.PathLike[str],
    seed: int,
    noise: NoiseParams = NoiseParams(),
    stop_fraction: float = 1.0,
    scenario_id: str = "",
    rates: SensorRates = SensorRates(),
    battery: BatteryModel | None = None,
    motion: MotionParams = MotionParams(),
    terrain: TerrainSampler | None = None,
    start_ns: int | None = None,
    overwrite: bool = False,
    compress: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> SimulationResult:
    """Execute ``waypoints`` with the true ``robot`` and write the run as a ``fmt`` bag at ``out``.

    ``waypoints`` is a plan's waypoint table (columns x, y, z in metres of the plan CRS, mode
    drive|fly per arriving edge, optional seq and energy_j), a :class:`~agpipe.types.Waypoints`,
    or a mapping of those columns. ``crs_wkt`` is the plan CRS (``None`` or empty: no /fix, with a
    warning). ``stop_fraction`` in (0, 1] ends the run after that fraction of its duration.
    ``start_ns`` defaults to :func:`start_time_ns` of ``seed``; ``battery`` to a 12S
    :class:`~agpipe.simulate.battery.BatteryModel`. The same inputs and seed give the same
    message payloads byte for byte. ``compress`` writes LZ4 chunks (ROS1), zstd MCAP chunks or
    zstd messages (sqlite3); ``overwrite`` replaces an existing ``out`` once the new bag is
    complete; ``progress(done, total)`` is called as messages are written.
    """
    battery = BatteryModel() if battery is None else battery
    try:
        fmt = BagFormat(fmt)
    except ValueError:
        choices = ", ".join(f.value for f in BagFormat)
        raise ConfigError(f"unknown bag format {fmt!r}: expected one of {choices}") from None
    if not (0.0 < stop_fraction <= 1.0):
        raise ConfigError(f"stop fraction = {stop_fraction}: expected > 0 and <= 1")
    if seed < 0:
        raise ConfigError(f"seed = {seed}: expected >= 0")
    out_path = Path(out)
    if (out_path.exists() or out_path.is_symlink()) and not overwrite:
        raise LogError(f"{out_path} already exists; not overwriting (use overwrite)")
    x, y, z, fly, planned_energy = path_arrays(waypoints)
    timeline = build_timeline(x, y, z, fly, robot.energy, motion)
    notes: list[str] = []
    end_s = stop_fraction * timeline.duration_s
    available_j = robot.battery.soc0 * joules_per_soc(robot.energy)
    depleted = float(timeline.energy_at(np.array([end_s]))[0]) > available_j
    if depleted:
        seg_end = timeline.energy0_j + timeline.power_w * (timeline.t1_s - timeline.t0_s)
        i = int(np.searchsorted(seg_end, available_j))
        end_s = float(
            timeline.t0_s[i] + (available_j - timeline.energy0_j[i]) / timeline.power_w[i]
        )
        notes.append(f"battery empty after {end_s:.1f} s of {timeline.duration_s:.1f} s")
    t0_ns = start_time_ns(seed) if start_ns is None else start_ns
    ros = RosTypes(ros1=fmt is BagFormat.ROS1)
    rng_imu, rng_odom, rng_bat, rng_fix = (
        np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(4)
    )
    base_hz = max(rates.imu_hz, rates.odom_hz, rates.battery_hz, rates.gnss_hz)
    kin = sample_kinematics(timeline, robot.energy, base_hz, end_s, motion, terrain)

    def grid(rate_hz: float) -> FloatArray:
        return np.arange(math.floor(end_s * rate_hz + 1e-9) + 1, dtype=np.float64) / rate_hz

    trace = battery_trace(timeline, robot, battery, grid(rates.battery_hz))
    meta = {
        "simulated": True,
        "robot": robot.name,
        "scenario": scenario_id,
        "seed": seed,
        "format": fmt.value,
        "start_ns": t0_ns,
        "stop_fraction": stop_fraction,
        "true_params": robot_to_dict(robot),
        "battery_model": dataclasses.asdict(battery),
        "noise": dataclasses.asdict(noise),
        "rates": dataclasses.asdict(rates),
        "motion": dataclasses.asdict(motion),
    }
    mode_t, mode_names = mode_changes(timeline, end_s)
    if rates.mode_hz > 0.0:
        at = grid(rates.mode_hz)
        codes = timeline.mode[timeline.segment_at(at)]
        mode_t, mode_names = at.tolist(), [Mode.from_code(int(c)).value for c in codes]
    meta_json = json.dumps(meta, default=str)
    streams = [
        string_stream(ros, "/agpipe/meta", [0.0], [meta_json], t0_ns),
        battery_stream(ros, trace, robot, battery, t0_ns, noise, rng_bat),
        odom_stream(ros, kin, grid(rates.odom_hz), t0_ns, noise, rng_odom),
        imu_stream(ros, kin, grid(rates.imu_hz), t0_ns, noise, rng_imu),
        string_stream(ros, "/mode", mode_t, mode_names, t0_ns),
    ]
    if crs_wkt:
        streams.append(fix_stream(ros, kin, grid(rates.gnss_hz), crs_wkt, t0_ns, noise, rng_fix))
    else:
        notes.append("the plan has no CRS: /fix (NavSatFix) was not written")
    custom = {
        "agpipe.simulated": "true",
        "agpipe.robot": robot.name,
        "agpipe.scenario": scenario_id,
        "agpipe.seed": str(seed),
    }
    write_bag(fmt, out_path, ros, streams, custom, overwrite, compress, progress)
    for note in notes:
        warnings.warn(f"simulate {out_path}: {note}", stacklevel=2)
    all_stamps = np.concatenate([s.stamps for s in streams])
    return SimulationResult(
        path=out_path,
        format=fmt,
        message_counts={s.topic: len(s.stamps) for s in streams},
        start_ns=int(all_stamps.min()),
        end_ns=int(all_stamps.max()),
        duration_s=end_s,
        energy_j=float(timeline.energy_at(np.array([end_s]))[0]),
        model_energy_j=timeline.total_energy_j,
        planned_energy_j=planned_energy,
        soc_final=float(
            robot.battery.soc0
            - timeline.energy_at(np.array([end_s]))[0] / joules_per_soc(robot.energy)
        ),
        stopped_early=stop_fraction < 1.0 or depleted,
        battery_depleted=depleted,
        n_switches=int(
            np.count_nonzero(timeline.mode[timeline.t0_s <= end_s] == Mode.TRANSITION.code)
        ),
        warnings=tuple(notes),
    )


class PlannedRun(NamedTuple):
    """One scenario of a plan folder: its waypoints (what :func:`simulate_run` executes) and
    where it lies."""

    scenario_id: str
    waypoints: Waypoints
    crs_wkt: str | None
    cell_size_m: float
    dem: str


def read_planned_run(plan_dir: str | os.PathLike[str], scenario_id: str) -> PlannedRun:
    """Scenario ``scenario_id`` of a plan folder, read with :func:`agpipe.outputs.read_plan`
    (every problem is one ScenarioError naming the file). Only plans with status ok can be
    run."""
    from agpipe.outputs.parquet import read_ok_plan

    plan, wp = read_ok_plan(plan_dir, scenario_id, "simulated")
    meta = plan.metadata
    return PlannedRun(
        scenario_id, wp, meta["crs_wkt"], float(meta["cell_size_m"]), str(meta["dem"])
    )
