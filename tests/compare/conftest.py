"""Session fixtures: one plan over a cliff wall, runs of it simulated with the planning robot,
with a robot whose motor efficiency is 20% lower, and one that stops halfway, each compared
once."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest

from agpipe.compare.comparison import CompareResult, compare_run
from agpipe.config import RobotParams
from agpipe.scenario import ScenarioResult
from agpipe.simulate import SimulationResult
from tests.compare import scenes


@dataclass(frozen=True)
class Scene:
    root: Path
    dem: Path
    robot_file: Path
    robot: RobotParams
    plan_dir: Path
    planned: ScenarioResult


@dataclass(frozen=True)
class Compared:
    run: Path
    sim: SimulationResult
    result: CompareResult


@pytest.fixture(scope="session")
def scene(tmp_path_factory: pytest.TempPathFactory) -> Scene:
    root = tmp_path_factory.mktemp("scene")
    dem = scenes.wall_dem(root / "dem.tif")
    robot = scenes.planning_robot()
    robot_file = scenes.write_robot(root / "robot.toml", robot)
    plan_dir = root / "plan"
    planned = scenes.plan_into(plan_dir, dem, robot_file)
    return Scene(root, dem, robot_file, robot, plan_dir, planned)


def _compared(scene: Scene, name: str, robot: RobotParams, fmt: str, stop: float) -> Compared:
    suffix = ".bag" if fmt == "ros1" else ""
    run = scene.root / "runs" / f"{name}{suffix}"
    sim = scenes.simulate(scene.planned, robot, run, fmt=fmt, stop_fraction=stop)
    result = compare_run(scene.plan_dir, "S1", run, scene.root / "compare" / name, dem=scene.dem)
    return Compared(run, sim, result)


@pytest.fixture(scope="session")
def same_robot(scene: Scene) -> Compared:
    return _compared(scene, "same", scene.robot, "ros1", 1.0)


@pytest.fixture(scope="session")
def weaker_motors(scene: Scene) -> Compared:
    return _compared(scene, "eta80", scenes.less_efficient(scene.robot), "ros2-sqlite", 1.0)


@pytest.fixture(scope="session")
def halfway(scene: Scene) -> Compared:
    return _compared(scene, "half", scene.robot, "ros2-mcap", 0.5)
