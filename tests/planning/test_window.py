"""The windowed optimal planner finds the whole grid's exact optimum."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agpipe.config import RobotParams
from agpipe.planning.graph import prepare
from agpipe.planning.planners import plan_path
from agpipe.planning.window import lower_bound_box, plan_optimal_windowed, window_grid
from agpipe.terrain.dem import load_dem
from tests.planning.terrains import lake, rough_hills

SHARED = Path(__file__).resolve().parents[2].parent / "shared" / "data"


def test_window_layers_equal_the_whole_grids() -> None:
    terrain = rough_hills(70, 90, seed=3)
    whole = prepare(terrain)
    box = (10, 50, 20, 75)
    part = window_grid(terrain, box)
    assert part is not None
    for name in ("gx", "gy", "slope_deg", "flight_base_m"):
        np.testing.assert_array_equal(
            getattr(part.layers, name), getattr(whole.layers, name)[10:50, 20:75]
        )
    robot = RobotParams()
    inner = whole.drive_table(robot).reshape(70, 90, 8)[11:49, 21:74]
    np.testing.assert_array_equal(part.drive_table(robot).reshape(40, 55, 8)[1:-1, 1:-1], inner)
    # x, y of the window's cells are those of the same cells of the whole grid.
    assert part.terrain.grid.transform[2] == whole.terrain.grid.transform[2] + 20 * 10.0
    assert part.terrain.grid.transform[5] == whole.terrain.grid.transform[5] - 10 * 10.0


def test_nodata_near_the_window_declines() -> None:
    assert window_grid(lake(), (0, 40, 20, 40)) is None


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_windowed_optimal_equals_whole_grid_optimal(seed: int) -> None:
    terrain = rough_hills(90, 110, seed=seed)
    robot = RobotParams()
    rng = np.random.default_rng(seed)
    a = (int(rng.integers(5, 30)), int(rng.integers(5, 30)))
    b = (int(rng.integers(60, 85)), int(rng.integers(70, 105)))
    whole = plan_path(prepare(terrain), a, b, robot, "optimal")
    got = plan_optimal_windowed(terrain, a, b, robot)
    assert got is not None
    plan, grid, origin = got
    assert origin[0] <= min(a[0], b[0]) and origin[1] <= min(a[1], b[1])
    assert plan.ok and whole.ok
    assert plan.energy_j == pytest.approx(whole.energy_j, rel=1e-9)
    assert grid.n == dict(plan.stats.extra)["window_cells"] <= 90 * 110
    # The bound holds: the whole grid's optimum path stays in the box of LB <= its cost.
    box, count = lower_bound_box(terrain, a, b, robot, whole.energy_j * (1 + 1e-9))
    assert count > 0 and box[0] <= min(a[0], b[0]) and box[3] >= max(a[1], b[1]) + 1


@pytest.mark.skipif(not (SHARED / "dem").is_dir(), reason="../shared/data absent")
def test_windowed_optimal_on_bigtujunga_equals_whole_grid() -> None:
    terrain = load_dem(SHARED / "dem" / "bigtujunga_30m.tif")
    robot = RobotParams()
    a, b = (356, 781), (285, 1038)
    whole = plan_path(prepare(terrain), a, b, robot, "optimal")
    got = plan_optimal_windowed(terrain, a, b, robot)
    assert got is not None and whole.ok
    assert got[0].energy_j == pytest.approx(whole.energy_j, rel=1e-9)
    assert dict(got[0].stats.extra)["window_share"] < 0.5
