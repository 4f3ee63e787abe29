"""Generated inputs for the compare and pipeline tests: a GeoTIFF with a cliff wall, robot files,
plans made with agpipe's planner and runs made with agpipe's simulator, all in a temporary
folder."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import rasterio
from rasterio.transform import from_origin

from agpipe.config import RobotParams, load_robot, save_robot
from agpipe.outputs.parquet import waypoints_table, write_results
from agpipe.scenario import Scenario, ScenarioResult, plan_scenario
from agpipe.simulate import NoiseParams, SimulationResult, simulate_run

__all__ = [
    "CELL_M",
    "CRS",
    "GOAL",
    "START",
    "X0",
    "Y0",
    "cell_xy",
    "plan_into",
    "simulate",
    "wall_dem",
    "write_robot",
]

CELL_M = 10.0
CRS = "EPSG:32611"
X0, Y0 = 420_000.0, 3_790_000.0  # west and north edges
ROWS, COLS = 12, 30
WALL_COLS = (12, 13)
START = (6, 3)
GOAL = (6, 26)


def cell_xy(row: int, col: int) -> tuple[float, float]:
    return X0 + (col + 0.5) * CELL_M, Y0 - (row + 0.5) * CELL_M


def wall_dem(path: Path, wall_m: float = 60.0) -> Path:
    """Flat ground at 200 m, gently tilted, with a cliff wall across the middle that only a
    flight can cross (``wall_m`` high, two cells thick)."""
    _, cc = np.mgrid[0:ROWS, 0:COLS].astype(np.float64)
    z = 200.0 + 0.02 * cc * CELL_M
    z[:, WALL_COLS[0] : WALL_COLS[1] + 1] += wall_m
    with rasterio.open(
        path,
        "w",
        driver="GTiff",
        height=ROWS,
        width=COLS,
        count=1,
        dtype="float32",
        crs=CRS,
        transform=from_origin(X0, Y0, CELL_M, CELL_M),
        nodata=-9999.0,
    ) as ds:
        ds.write(z.astype(np.float32), 1)
    return path


def planning_robot() -> RobotParams:
    """The paper's robot, landing as soon as it is past the wall (so the run drives again)."""
    robot = load_robot(None)
    return robot.with_overrides(
        "planner",
        direct_flight_distance_m=30.0,
        c_landing_m=20.0,
        c_escape_m=10.0,
        takeoff_exclusion_m=20.0,
    )


def write_robot(path: Path, robot: RobotParams) -> Path:
    return save_robot(robot, path)


def plan_into(
    plan_dir: Path,
    dem: Path,
    robot_file: Path,
    scenario_id: str = "S1",
    start: tuple[int, int] = START,
    goal: tuple[int, int] = GOAL,
) -> ScenarioResult:
    sx, sy = cell_xy(*start)
    gx, gy = cell_xy(*goal)
    scenario = Scenario(scenario_id, dem, sx, sy, gx, gy, planner="hybrid", robot=robot_file)
    result = plan_scenario(scenario)
    assert result.plan.ok, result.plan.reason
    write_results(plan_dir, [result])
    return result


def simulate(
    result: ScenarioResult,
    robot: RobotParams,
    out: Path,
    *,
    fmt: str = "ros1",
    stop_fraction: float = 1.0,
    seed: int = 1,
) -> SimulationResult:
    assert result.grid is not None
    return simulate_run(
        waypoints_table(result).to_pandas(),
        robot,
        crs_wkt=result.grid.terrain.grid.crs,
        fmt=fmt,
        out=out,
        seed=seed,
        noise=NoiseParams(),
        stop_fraction=stop_fraction,
        scenario_id=result.scenario.scenario_id,
    )


def less_efficient(robot: RobotParams, factor: float = 0.8) -> RobotParams:
    """``robot`` with its motor efficiency multiplied by ``factor``."""
    energy = dataclasses.replace(
        robot.energy, motor_efficiency=robot.energy.motor_efficiency * factor
    )
    return dataclasses.replace(robot, energy=energy)
