"""agpipe: energy-aware drive/fly path planning and log analysis for air-ground robots.

The public API, in the style of rosbags' re-exports (each name is loaded on first use, so that
``import agpipe`` stays cheap)::

    from agpipe import load_dem, load_robot, plan, write_plan, read_plan

    result = plan("dem.tif", start=(x0, y0), goal=(x1, y1), robot="robot.toml")
    write_plan("out", result)
    again = read_plan("out", "plan")

See ``examples/plan_and_read_back.py``.
"""

from __future__ import annotations

# Before numba is imported anywhere: a read-only install without a writable home still plans.
from pathlib import Path as _Path
from typing import TYPE_CHECKING

from agpipe.lazy import lazy_getattr
from agpipe.resources import ensure_numba_cache as _ensure_numba_cache

_ensure_numba_cache(_Path(__file__).parent / "planning")

if TYPE_CHECKING:
    from agpipe._version import __version__
    from agpipe.api import plan, write_plan
    from agpipe.config import RobotKind, RobotParams, load_robot, save_robot
    from agpipe.errors import AgpipeError
    from agpipe.logs.parallel import ingest_paths
    from agpipe.outputs.parquet import read_plan
    from agpipe.planning.names import OptimizerName, PlannerName
    from agpipe.scenario import Scenario, ScenarioResult, TerrainCache, plan_scenario
    from agpipe.terrain.dem import load_dem
    from agpipe.types import Mode, Plan, PlanStatus, Terrain, Waypoints

# Public name -> the module that is its one home.
_HOMES = {
    # importlib.metadata is a tenth of a second to import: the console script's start-up.
    "__version__": "agpipe._version",
    "AgpipeError": "agpipe.errors",
    "Mode": "agpipe.types",
    "OptimizerName": "agpipe.planning.names",
    "Plan": "agpipe.types",
    "PlanStatus": "agpipe.types",
    "PlannerName": "agpipe.planning.names",
    "RobotKind": "agpipe.config",
    "RobotParams": "agpipe.config",
    "Scenario": "agpipe.scenario",
    "ScenarioResult": "agpipe.scenario",
    "Terrain": "agpipe.types",
    "TerrainCache": "agpipe.scenario",
    "Waypoints": "agpipe.types",
    "ingest_paths": "agpipe.logs.parallel",
    "load_dem": "agpipe.terrain.dem",
    "load_robot": "agpipe.config",
    "plan": "agpipe.api",
    "plan_scenario": "agpipe.scenario",
    "read_plan": "agpipe.outputs.parquet",
    "save_robot": "agpipe.config",
    "write_plan": "agpipe.api",
}

__all__ = [
    "AgpipeError",
    "Mode",
    "OptimizerName",
    "Plan",
    "PlanStatus",
    "PlannerName",
    "RobotKind",
    "RobotParams",
    "Scenario",
    "ScenarioResult",
    "Terrain",
    "TerrainCache",
    "Waypoints",
    "__version__",
    "ingest_paths",
    "load_dem",
    "load_robot",
    "plan",
    "plan_scenario",
    "read_plan",
    "save_robot",
    "write_plan",
]


__getattr__ = lazy_getattr(__name__, _HOMES)


def __dir__() -> list[str]:
    return sorted(__all__)
