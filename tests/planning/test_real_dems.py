"""Every planner on every real DEM in ../shared/data/dem (skipped when absent)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agpipe.config import RobotParams
from agpipe.planning.graph import PlanningGrid, prepare
from agpipe.planning.planners import plan_path
from agpipe.terrain import load_dem
from tests.planning.test_planners import check_plan_invariants

ROBOT = RobotParams()
DEMS = {
    "bigtujunga_30m.tif": None,
    "south_glacier_20m.tif": None,
    "oetztal_srtm_3arcsec.tif": None,
    "whitebox_localcs_DEM.tif": 90.0,
}


def pairs(
    grid: PlanningGrid, robot: RobotParams, count: int, distance_m: float
) -> list[tuple[tuple[int, int], tuple[int, int]]]:
    """Deterministic landable start/goal cells about ``distance_m`` apart."""
    landable = np.flatnonzero(grid.landable(robot))
    rows, cols = np.divmod(landable, grid.cols)
    rng = np.random.default_rng(11)
    out = []
    for a in rng.choice(len(landable), count, replace=False):
        dist = np.hypot(rows - rows[a], cols - cols[a]) * grid.cell_size_m
        b = int(np.argmin(np.abs(dist - distance_m)))
        out.append(((int(rows[a]), int(cols[a])), (int(rows[b]), int(cols[b]))))
    return out


@pytest.mark.parametrize("name", sorted(DEMS))
def test_planners_on_real_dem(shared_data: Path, name: str) -> None:
    grid = prepare(load_dem(shared_data / "dem" / name, cell_size_m=DEMS[name]))
    assert grid.terrain.grid.cell_size_m > 5.0
    ok_optimal = 0
    for start, goal in pairs(grid, ROBOT, 3, 1200.0):
        best = plan_path(grid, start, goal, ROBOT, "optimal")
        if not best.ok:
            assert best.reason
            continue
        ok_optimal += 1
        check_plan_invariants(grid, best)
        default = plan_path(grid, start, goal, ROBOT)
        assert default.ok and default.planner == "hybrid-energy", default.reason
        assert default.energy_j <= 1.10 * best.energy_j
        for planner in ("hybrid-energy", "hybrid", "ground", "air"):
            other = plan_path(grid, start, goal, ROBOT, planner)
            assert other.ok or other.reason, f"{planner} failed without a reason"
            if other.waypoints is not None:
                check_plan_invariants(grid, other)
                assert best.energy_j <= other.energy_j * (1 + 1e-9), (
                    f"{planner} beat optimal on {name}"
                )
    assert ok_optimal >= 2, f"optimal planned too few pairs on {name}"
