"""What a comparison reads: one planned scenario of a plan folder, and one recorded run.

A plan folder is the layout ``agpipe plan`` and ``agpipe plan-batch`` write
(``summary.parquet``, ``waypoints/scenario_id=ID/part-0.parquet``, ``switch_points.parquet``).
A run is anything ``agpipe ingest`` reads (ROS1 bag, ROS2 bag folder, MCAP, ULog), which is
ingested into a temporary folder, or a run that was already ingested: a run folder
``INGESTED/<run_id>/`` or an ingest output folder holding exactly one run.
"""

from __future__ import annotations

import json
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from agpipe.errors import AgpipeError, LogError
from agpipe.types import FloatArray, SwitchPoint

__all__ = [
    "PlannedPath",
    "RunStreams",
    "find_ingested_run",
    "load_run_streams",
    "read_planned_path",
]

_STREAM_NAMES = ("pose", "gnss", "battery", "mode", "imu")


@dataclass(frozen=True, eq=False)
class PlannedPath:
    """One ok scenario of a plan folder, as arrays with one entry per waypoint.

    ``x``/``y`` metres in the plan CRS (``crs_wkt``, ``None`` for a DEM without a CRS), ``z``
    absolute elevation in metres, ``fly`` the mode of the edge arriving at each waypoint,
    ``t_s`` seconds from the start, ``energy_j`` cumulative joules, ``soc`` in [0, 1].
    ``switch_points`` are the rows of ``switch_points.parquet`` (for the viewers);
    ``cell_size_m`` is the planning cell and ``dem`` the DEM path the plan was made on.
    ``soc_p05``/``soc_p95``: the plan's SOC band per waypoint (None for a plan without one).
    """

    scenario_id: str
    t_s: FloatArray
    x: FloatArray
    y: FloatArray
    z: FloatArray
    fly: npt.NDArray[np.bool_]
    energy_j: FloatArray
    soc: FloatArray
    switch_points: tuple[SwitchPoint, ...]
    crs_wkt: str | None
    cell_size_m: float
    dem: str
    robot: str = ""
    soc_p05: FloatArray | None = None
    soc_p95: FloatArray | None = None

    def __len__(self) -> int:
        return int(self.t_s.shape[0])

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1])

    @property
    def battery_j(self) -> float:
        """Battery capacity Q in joules implied by the plan (SOC = SOC0 - E/Q); NaN when the
        plan uses no energy."""
        d_soc = float(self.soc[0] - self.soc[-1])
        d_e = float(self.energy_j[-1] - self.energy_j[0])
        return d_e / d_soc if d_soc > 0.0 and d_e > 0.0 else math.nan


@dataclass(frozen=True, eq=False)
class RunStreams:
    """The canonical tables of one run (schemas ``pose``, ``gnss``, ``battery``, ``mode``);
    a stream the run lacks is ``None``. ``source`` is the recorded file or folder."""

    run_id: str
    source: str
    pose: pd.DataFrame | None
    gnss: pd.DataFrame | None
    battery: pd.DataFrame | None
    mode: pd.DataFrame | None
    simulated: bool = False
    notes: tuple[str, ...] = ()


def read_planned_path(plan_dir: Path, scenario_id: str) -> PlannedPath:
    """Scenario ``scenario_id`` of the plan folder ``plan_dir``, read with
    :func:`agpipe.outputs.read_plan`; only an ok plan can be compared. Errors name the file
    and the scenario."""
    from agpipe.outputs.parquet import read_ok_plan

    plan, wp = read_ok_plan(plan_dir, scenario_id, "compared")
    meta = plan.metadata
    return PlannedPath(
        scenario_id=scenario_id,
        t_s=wp.t_s,
        x=wp.x,
        y=wp.y,
        z=wp.z,
        fly=wp.fly,
        energy_j=wp.energy_j,
        soc=wp.soc,
        switch_points=plan.switch_points,
        crs_wkt=meta["crs_wkt"],
        cell_size_m=float(meta["cell_size_m"]),
        dem=str(meta["dem"]),
        robot=str(meta.get("robot") or ""),
        soc_p05=wp.soc_p05,
        soc_p95=wp.soc_p95,
    )


def _streams_from_folder(folder: Path, source: str, notes: tuple[str, ...]) -> RunStreams:
    tables: dict[str, pd.DataFrame] = {}
    for name in _STREAM_NAMES:
        path = folder / f"{name}.parquet"
        if path.is_file():
            try:
                tables[name] = pq.read_table(path).to_pandas()
            except (OSError, pa.ArrowException) as err:
                raise LogError(f"could not read {path}: {err}") from err
    if not tables:
        raise LogError(f"{folder} holds none of the ingested tables {', '.join(_STREAM_NAMES)}")
    simulated = False
    index = folder.parent / "runs.parquet"
    if index.is_file():
        runs = pq.read_table(index).to_pylist()
        for r in runs:
            if r.get("run_id") == folder.name:
                simulated = bool(r.get("simulated", False))
                source = source or str(r.get("source", ""))
                warnings = json.loads(str(r.get("warnings") or "[]"))
                notes = (*notes, *(f"ingest: {w}" for w in warnings))
    return RunStreams(
        run_id=folder.name,
        source=source or str(folder),
        pose=tables.get("pose"),
        gnss=tables.get("gnss"),
        battery=tables.get("battery"),
        mode=tables.get("mode"),
        simulated=simulated,
        notes=notes,
    )


def find_ingested_run(ingested: Path, source: Path) -> Path | None:
    """The run folder in the ingest output ``ingested`` whose source is ``source`` (same
    resolved path), or ``None``."""
    index = ingested / "runs.parquet"
    if not index.is_file():
        return None
    wanted = str(source.resolve())
    for r in pq.read_table(index, columns=["run_id", "source"]).to_pylist():
        if str(r["source"]) == wanted and (ingested / str(r["run_id"])).is_dir():
            return ingested / str(r["run_id"])
    return None


def load_run_streams(
    path: Path, *, profile: str = "auto", ingested: Path | None = None
) -> RunStreams:
    """The run at ``path``: an ingested run folder, an ingest output folder with one run, or a
    recorded log ingested into a temporary folder with ``profile``. With ``ingested``, a log
    already ingested there (same source path) is read from there instead."""
    if path.is_dir() and any((path / f"{s}.parquet").is_file() for s in _STREAM_NAMES):
        return _streams_from_folder(path, "", ())
    if path.is_dir() and (path / "runs.parquet").is_file():
        ids = [str(r) for r in pq.read_table(path / "runs.parquet", columns=["run_id"])["run_id"]]
        if len(ids) != 1:
            raise LogError(
                f"{path} is an ingest folder with {len(ids)} runs; give one run folder "
                f"({', '.join(ids[:5])})"
            )
        return _streams_from_folder(path / ids[0], "", ())
    if not path.exists():
        raise LogError(f"run {path} does not exist")
    if ingested is not None:
        found = find_ingested_run(ingested, path)
        if found is not None:
            return _streams_from_folder(found, str(path), (f"run read from {found}",))
    with tempfile.TemporaryDirectory(prefix="agpipe-compare-") as tmp:
        try:
            record = _ingest_without_imu(path, Path(tmp), profile)
        except AgpipeError as err:
            raise LogError(f"could not ingest the run {path}: {err}") from err
        notes = tuple(f"ingest: {w}" for w in record.warnings)
        streams = _streams_from_folder(Path(tmp) / record.run_id, str(path), notes)
    return streams


def _ingest_without_imu(path: Path, out_dir: Path, profile: str) -> Any:
    """Ingest the one log at ``path`` with ``profile`` (``auto``: detected), leaving out the IMU
    stream, which a comparison does not use (it is most of a bag's messages)."""
    from agpipe.logs.formats import discover_logs
    from agpipe.logs.ingest import ingest_log, resolve_profile
    from agpipe.logs.profiles import detect_profile, with_slots
    from agpipe.logs.sources import open_log

    found = discover_logs([path])
    if len(found.logs) != 1:
        raise LogError(f"{path} holds {len(found.logs)} logs; compare takes one run")
    log = found.logs[0]
    chosen = resolve_profile(profile)
    if chosen is None:
        if not log.format.is_bag:
            chosen = detect_profile(log.format, ())
        else:
            source = open_log(log)
            try:
                chosen = detect_profile(log.format, source.topics())
            finally:
                source.close()
    return ingest_log(
        log, out_dir, with_slots(chosen, [s for s in chosen.slots if s.name != "imu"])
    )
