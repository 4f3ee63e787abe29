"""The planner's numba kernels compiled once per install, before any timing starts.

numba compiles a ``cache=True`` kernel on its first call and stores the machine code beside the
module (``__pycache__``; :func:`agpipe.resources.ensure_numba_cache` moves it to a private
temporary folder where that is not writable). On a fresh install the first plan therefore
spends tens of seconds compiling. :func:`ensure_compiled` plans a tiny synthetic scenario (a
wall the robot must fly over, the switching-point optimiser and the smoother on) with the
planner asked for, which loads or compiles and caches every kernel that planner runs, and says
so in one line the moment numba starts compiling. ``agpipe plan`` calls it before planning, so
"planned in" is planning time only; ``agpipe plan-batch`` calls it before it starts its
workers, so they load the cache instead of each compiling for itself. :func:`cold_kernels`
lists the kernels with no cache entry for the current source.
"""

from __future__ import annotations

import importlib
import json
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["KERNEL_MODULES", "cold_kernels", "ensure_compiled", "kernel_cache_dir", "plan_tiny"]

# Every module that holds a cache=True kernel a plan may run.
KERNEL_MODULES = (
    "agpipe.terrain.surface",
    "agpipe.planning.search.neighbours",
    "agpipe.planning.search.energy",
    "agpipe.planning.search.edges",
    "agpipe.planning.search.heap",
    "agpipe.planning.search.buckets",
    "agpipe.planning.search.ground",
    "agpipe.planning.search.layered",
    "agpipe.planning.search.fields",
    "agpipe.planning.window",
)


def _kernels() -> Iterator[tuple[str, Any]]:
    """``(qualified name, dispatcher)`` of every cached kernel in :data:`KERNEL_MODULES`."""
    from numba.core.registry import CPUDispatcher

    seen: set[int] = set()
    for name in KERNEL_MODULES:
        module = importlib.import_module(name)
        for attr, value in vars(module).items():
            if not isinstance(value, CPUDispatcher) or id(value) in seen:
                continue
            if getattr(value.py_func, "__module__", name) != name:
                continue  # imported from another kernel module: listed there
            seen.add(id(value))
            cache = getattr(value, "_cache", None)
            if cache is None or type(cache).__name__ == "NullCache":
                continue  # not cached
            if value.targetoptions.get("inline") == "always":
                continue  # inlined: compiled inside its callers
            yield f"{name}.{attr}", value


def _has_entry(dispatcher: Any) -> bool:
    """Whether the dispatcher's cache index holds an entry for the current source (numba drops
    an index whose source stamp changed)."""
    try:
        overloads = dispatcher._cache._cache_file._load_index()
    except Exception:  # numba's private layout changed: assume cold, compile once more
        return False
    return bool(overloads)


def cold_kernels() -> list[str]:
    """Names of the kernels that would compile on their first call in this process."""
    return [name for name, d in _kernels() if not d.signatures and not _has_entry(d)]


def kernel_cache_dir() -> Path | None:
    """Folder the planner's kernels are cached in (None when numba cannot cache)."""
    for _, d in _kernels():
        try:
            return Path(d._cache._cache_path)
        except AttributeError:
            return None
    return None


def _tiny_terrain() -> Any:
    """A 20 x 24 cell grid at 10 m: flat ground split by a 60 m wall the robot must fly over."""
    from agpipe.types import GridSpec, Terrain

    rows, cols, cell = 20, 24, 10.0
    z = np.full((rows, cols), 100.0)
    z[:, 11:13] = 160.0
    grid = GridSpec((cell, 0.0, 0.0, 0.0, -cell, rows * cell), (rows, cols), "EPSG:32611", cell)
    return Terrain(z, grid, source="agpipe warm-up")


def plan_tiny(planner: str) -> Any:
    """The warm-up plan of ``planner`` (a :class:`~agpipe.types.Plan`)."""
    from agpipe.config import RobotParams
    from agpipe.planning import smoothing, switching
    from agpipe.planning.graph import prepare
    from agpipe.planning.names import PlannerName
    from agpipe.planning.planners import plan_path

    grid = prepare(_tiny_terrain())
    robot = RobotParams()
    start, goal = (10, 3), (10, 20)
    plan = plan_path(grid, start, goal, robot, planner)
    if plan.ok and plan.switch_points and PlannerName(plan.planner).optimises_switches:
        plan = switching.optimise_switch_points(grid, robot, plan, start, goal, evaluations=8)
    if plan.ok:
        plan = smoothing.smooth_plan(grid, robot, plan)
    return plan


_MARKER = "agpipe-warm-up.json"  # in the kernels' cache folder: planner -> kernels it ran


def _recorded_warm(planner: str) -> bool:
    """Whether an earlier warm-up of ``planner`` recorded the kernels it ran and every one of
    them still has a cache entry for the current source (then the tiny plan is skipped)."""
    where = kernel_cache_dir()
    if where is None:
        return False
    try:
        ran = json.loads((where / _MARKER).read_text(encoding="utf-8")).get(planner)
    except (OSError, ValueError, AttributeError):
        return False
    if not isinstance(ran, list) or not ran:
        return False
    kernels = dict(_kernels())
    return all(name in kernels and _has_entry(kernels[name]) for name in ran)


def _record_warm(planner: str) -> None:
    """Record the kernels the warm-up of ``planner`` ran (those with a signature now)."""
    where = kernel_cache_dir()
    if where is None:
        return
    path = where / _MARKER
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(data, dict):
            data = {}
    except (OSError, ValueError):
        data = {}
    data[planner] = sorted(name for name, d in _kernels() if d.signatures)
    try:
        from agpipe.files import atomic_path

        with atomic_path(path) as tmp:
            tmp.write_text(json.dumps(data, indent=1), encoding="utf-8")
    except OSError:
        return  # a read-only cache: the warm-up runs again next time, which is only slower


def ensure_compiled(
    planners: Iterable[str], say: Callable[[str], None] | None = None
) -> float | None:
    """Load or compile every kernel the ``planners`` run, by planning a tiny scenario with
    each (a few tens of milliseconds once the kernels are cached).

    Returns the seconds spent compiling, or None when nothing compiled. ``say`` gets one line
    the moment numba starts compiling (never when every kernel was cached). A planner name that
    does not exist is skipped (the caller reports it).
    """
    from numba.core import event

    from agpipe.planning.names import PlannerName

    names = []
    for planner in planners:
        try:
            names.append(PlannerName(planner).value)
        except ValueError:
            continue
    started: list[float] = []

    class _FirstCompile(event.Listener):  # type: ignore[misc]
        def on_start(self, ev: Any) -> None:
            if started:
                return
            started.append(time.perf_counter())
            if say is not None:
                where = kernel_cache_dir()
                place = f", cached in {where}" if where is not None else ""
                say(
                    f"compiling the planner's numba kernels once (about 20-40 s of one core{place})"
                )

        def on_end(self, ev: Any) -> None:
            return None

    todo = [name for name in dict.fromkeys(names) if not _recorded_warm(name)]
    if not todo:
        return None
    listener = _FirstCompile()
    event.register("numba:compile", listener)  # type: ignore[no-untyped-call]
    try:
        for name in todo:
            plan_tiny(name)
            _record_warm(name)
    finally:
        event.unregister("numba:compile", listener)  # type: ignore[no-untyped-call]
    return time.perf_counter() - started[0] if started else None
