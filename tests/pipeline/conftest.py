"""Inputs of the pipeline tests, generated once: a DEM, a prior robot, a scenario CSV, one run
simulated from a plan of it by a robot with weaker motors, and the runs CSV pairing them."""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.compare import scenes


@dataclass(frozen=True)
class Inputs:
    """The generated inputs (``root``) and a writer of pipeline files over a copy of them."""

    root: Path

    def copy_to(self, folder: Path) -> Path:
        shutil.copytree(self.root, folder)
        return folder


@pytest.fixture(scope="session")
def pipeline_inputs(tmp_path_factory: pytest.TempPathFactory) -> Inputs:
    root = tmp_path_factory.mktemp("pipeline_inputs") / "data"
    root.mkdir()
    dem = scenes.wall_dem(root / "dem.tif")
    robot = scenes.planning_robot()
    prior = scenes.write_robot(root / "prior.toml", robot)
    sx, sy = scenes.cell_xy(*scenes.START)
    gx, gy = scenes.cell_xy(*scenes.GOAL)
    (root / "scenarios.csv").write_text(
        "scenario_id,dem,start_x,start_y,goal_x,goal_y,planner,seed,robot\n"
        f"S1,dem.tif,{sx},{sy},{gx},{gy},hybrid,0,prior.toml\n"
    )
    planned = scenes.plan_into(root / ".plan", dem, prior)
    (root / "runs").mkdir()
    scenes.simulate(planned, scenes.less_efficient(robot, 0.9), root / "runs" / "s1.bag")
    shutil.rmtree(root / ".plan")
    (root / "runs.csv").write_text("scenario_id,run\nS1,runs/s1.bag\n")
    return Inputs(root)
