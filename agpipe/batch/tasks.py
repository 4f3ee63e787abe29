"""The worker side of a batch: one task plans one scenario and writes its files.

:func:`run_scenario_task` is the single function every executor runs (process pool or Dask). It
plans with the worker's :class:`WorkerState` (one :class:`~agpipe.scenario.TerrainCache` and one
Foxglove terrain scene per DEM, kept for the life of the worker process, so a DEM is read and its
layers derived once per worker), writes the waypoints partition and the viewer files atomically,
and returns a small picklable :class:`TaskOutcome`; the batch's process records it.

Workers write into the output folder directly, so with a Dask cluster the DEMs, robot files and
the output folder must be reachable by the workers at the same paths as on the client.
"""

from __future__ import annotations

import os
import resource
import signal
import socket
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

from agpipe.batch.results import StoredResult, viewer_path
from agpipe.errors import AgpipeError
from agpipe.lazy import lazy_module
from agpipe.outputs._scene import MapFrame
from agpipe.outputs.parquet import write_waypoints
from agpipe.outputs.timeline import DEFAULT_RATE_HZ
from agpipe.outputs.viewers import PlanView, ViewerKind, plan_view, write_plan_viewer
from agpipe.planning.graph import PlanningGrid
from agpipe.scenario import Scenario, ScenarioResult, TerrainCache, error_result, plan_scenario

if TYPE_CHECKING:
    from agpipe.outputs import foxglove, rerun
    from agpipe.outputs.foxglove import TerrainScene
    from agpipe.outputs.rerun import TerrainMeshes
else:  # imported by the first task that writes a viewer file: the batch's own process never does
    foxglove = lazy_module("agpipe.outputs.foxglove")
    rerun = lazy_module("agpipe.outputs.rerun")

__all__ = [
    "ScenarioTask",
    "TaskOutcome",
    "TaskTiming",
    "WorkerState",
    "init_worker",
    "run_scenario_task",
    "worker_state",
    "write_result_viewer",
]


@dataclass(frozen=True)
class ScenarioTask:
    """One scenario to plan into ``out_dir`` (an absolute path), with its input hash and which
    viewer files to write."""

    scenario: Scenario
    input_hash: str
    out_dir: Path
    write_mcap: bool = True
    write_rrd: bool = False
    rate_hz: float = DEFAULT_RATE_HZ  # playback rate of the viewer files (Hz)


@dataclass(frozen=True)
class TaskTiming:
    """Where a task's time went, in seconds; ``cpu_s`` is the worker's CPU time for the task,
    which a busy machine does not inflate as it does the wall-clock times.

    ``worker`` is ``host:pid``; ``loaded_terrain`` is True when this task read a DEM and derived
    its layers (the worker had not seen it); ``task_index`` counts the tasks this worker ran
    before this one; ``started_at_s`` is the wall-clock start (Unix time); ``rss_mb`` and
    ``peak_rss_mb`` are the worker process's resident memory after the task and its peak so far
    (MiB; NaN where the system does not say).
    """

    worker: str
    task_index: int
    started_at_s: float
    loaded_terrain: bool
    task_s: float
    cpu_s: float
    plan_s: float
    waypoints_s: float
    mcap_s: float
    rrd_s: float
    rss_mb: float
    peak_rss_mb: float


@dataclass(frozen=True)
class TaskOutcome:
    """A finished task: the record to store and the timing."""

    result: StoredResult
    timing: TaskTiming


@dataclass
class WorkerState:
    """What a worker process keeps between tasks."""

    cache: TerrainCache = field(default_factory=TerrainCache)
    scenes: dict[int, TerrainScene] = field(default_factory=dict)
    rrd_meshes: dict[int, TerrainMeshes] = field(default_factory=dict)
    tasks_run: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)

    def scene(self, grid: PlanningGrid) -> TerrainScene:
        """The Foxglove terrain messages of ``grid``, encoded once per DEM."""
        # The cache keeps every grid alive, so its id() is stable for the worker's life.
        key = id(grid)
        with self.lock:
            if key not in self.scenes:
                self.scenes[key] = foxglove.build_terrain_scene(grid.terrain, grid.layers)
            return self.scenes[key]

    def meshes(self, grid: PlanningGrid) -> TerrainMeshes:
        """The Rerun terrain meshes of ``grid``, built once per DEM."""
        key = id(grid)
        with self.lock:
            if key not in self.rrd_meshes:
                frame = MapFrame.of_grid(grid.terrain.grid)
                self.rrd_meshes[key] = rerun.build_terrain_meshes(
                    grid.terrain, frame=frame, layers=grid.layers
                )
            return self.rrd_meshes[key]

    def next_index(self) -> int:
        with self.lock:
            self.tasks_run += 1
            return self.tasks_run - 1


# One state per worker process: a process pool's initializer can only reach workers through
# module state, and a Dask worker creates it on its first task.
_state: WorkerState | None = None
_state_lock = threading.Lock()


def init_worker() -> None:
    """Process-pool initializer: create the worker's state, and leave Ctrl-C to the batch's
    process (it stops submitting and lets running scenarios finish)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    worker_state()


def worker_state() -> WorkerState:
    """This process's :class:`WorkerState`, created on first use."""
    global _state
    with _state_lock:
        if _state is None:
            _state = WorkerState()
        return _state


def run_scenario_task(task: ScenarioTask) -> TaskOutcome:
    """Plan ``task.scenario`` and write its waypoints partition and viewer files (stale ones
    from an earlier run are removed). A domain error becomes an ``error`` result."""
    started_at = time.time()
    cpu0 = time.process_time()
    t0 = time.perf_counter()
    state = worker_state()
    index = state.next_index()
    n_grids = len(state.cache.grids)
    try:
        result = plan_scenario(task.scenario, state.cache)
    except AgpipeError as err:
        result = error_result(task.scenario, err)
    result = replace(result, input_hash=task.input_hash)
    loaded = len(state.cache.grids) > n_grids
    t1 = time.perf_counter()
    has_waypoints = write_waypoints(task.out_dir, result) is not None
    t2 = time.perf_counter()
    # The drawn path both files share is computed once (and timed with the MCAP).
    view = _plan_view(task, result)
    has_mcap = _viewer_file(task, result, ViewerKind.MCAP, state, view)
    t3 = time.perf_counter()
    has_rrd = _viewer_file(task, result, ViewerKind.RRD, state, view)
    t4 = time.perf_counter()
    stored = StoredResult.of(
        result, has_waypoints=has_waypoints, has_mcap=has_mcap, has_rrd=has_rrd
    )
    timing = TaskTiming(
        worker=f"{socket.gethostname()}:{os.getpid()}",
        task_index=index,
        started_at_s=started_at,
        loaded_terrain=loaded,
        task_s=t4 - t0,
        cpu_s=time.process_time() - cpu0,
        plan_s=t1 - t0,
        waypoints_s=t2 - t1,
        mcap_s=t3 - t2,
        rrd_s=t4 - t3,
        rss_mb=_resident_mb(),
        # ru_maxrss is in KiB on Linux.
        peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    )
    return TaskOutcome(stored, timing)


def _resident_mb() -> float:
    """This process's resident memory now, in MiB (Linux ``/proc``; NaN elsewhere)."""
    try:
        pages = int(Path("/proc/self/statm").read_text().split()[1])
    except (OSError, ValueError, IndexError):
        return float("nan")
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def viewer_metadata(result: ScenarioResult) -> dict[str, str]:
    """The scenario facts added to the viewer files' ``agpipe`` metadata record."""
    sc = result.scenario
    return {
        "input_hash": result.input_hash,
        "param_hash": result.robot.param_hash() if result.robot is not None else "",
        "robot": result.robot.name if result.robot is not None else "",
        "optimizer": sc.optimizer,
        "seed": str(sc.seed),
        "evaluations": str(sc.evaluations),
        "dem_path": str(sc.dem),
    }


def write_result_viewer(
    out_dir: Path,
    result: ScenarioResult,
    kind: ViewerKind,
    *,
    rate_hz: float,
    scene: TerrainScene | None = None,
    view: PlanView | None = None,
    meshes: TerrainMeshes | None = None,
) -> Path:
    """Write ``DIR/mcap/ID.mcap`` or ``DIR/rerun/ID.rrd`` of a planned ``result`` (one with a
    grid), as ``agpipe plan`` and ``plan-batch`` lay them out, and return the path; ``view`` is
    the plan's drawn path at ``rate_hz`` when the caller has it."""
    grid = result.grid
    if grid is None:
        raise ValueError(f"scenario {result.scenario.scenario_id} has no terrain to show")
    sid = result.scenario.scenario_id
    path = viewer_path(out_dir, sid, kind)
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_plan_viewer(
        kind,
        path,
        result.plan,
        grid,
        scenario_id=sid,
        metadata=viewer_metadata(result),
        rate_hz=rate_hz,
        scene=scene,
        view=view,
        meshes=meshes,
    )


def _plan_view(task: ScenarioTask, result: ScenarioResult) -> PlanView | None:
    """The drawn path of the task's viewer files, when it writes any."""
    if not (task.write_mcap or task.write_rrd) or result.grid is None:
        return None
    return plan_view(result.plan, result.grid.terrain.grid, task.rate_hz)


def _viewer_file(
    task: ScenarioTask,
    result: ScenarioResult,
    kind: ViewerKind,
    state: WorkerState,
    view: PlanView | None,
) -> bool:
    """Write (or remove a stale) MCAP or rrd file; True when one was written."""
    wanted = task.write_mcap if kind is ViewerKind.MCAP else task.write_rrd
    grid = result.grid
    if not wanted or grid is None:
        # No terrain (the scenario failed before loading it) means nothing to show.
        viewer_path(task.out_dir, task.scenario.scenario_id, kind).unlink(missing_ok=True)
        return False
    mcap = kind is ViewerKind.MCAP
    scene = state.scene(grid) if mcap else None
    meshes = None if mcap else state.meshes(grid)
    write_result_viewer(
        task.out_dir, result, kind, rate_hz=task.rate_hz, scene=scene, view=view, meshes=meshes
    )
    return True
