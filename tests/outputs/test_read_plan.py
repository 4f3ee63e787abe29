"""agpipe.outputs.read_plan: the one reader of a plan folder gives back the Plan the writer
wrote, and every problem is one ScenarioError naming the file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from agpipe.errors import ScenarioError
from agpipe.outputs import read_plan
from agpipe.outputs.parquet import waypoints_path, write_results
from agpipe.scenario import Scenario, plan_scenario
from tests.compare import scenes


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object]:
    root = tmp_path_factory.mktemp("plan")
    dem = scenes.wall_dem(root / "dem.tif")
    robot_file = scenes.write_robot(root / "robot.toml", scenes.planning_robot())
    sx, sy = scenes.cell_xy(*scenes.START)
    gx, gy = scenes.cell_xy(*scenes.GOAL)
    result = plan_scenario(Scenario("S1", dem, sx, sy, gx, gy, planner="hybrid", robot=robot_file))
    write_results(root / "out", [result])
    return root / "out", result


def test_round_trip(folder: tuple[Path, object]) -> None:
    out, result = folder
    written = result.plan  # type: ignore[attr-defined]
    plan = read_plan(out, "S1", grid=result.grid.terrain.grid)  # type: ignore[attr-defined]
    assert plan.status is written.status and plan.planner == written.planner
    assert plan.energy_j == written.energy_j and plan.duration_s == written.duration_s
    for name in ("x", "y", "z", "t_s", "energy_j", "soc", "fly", "row", "col"):
        np.testing.assert_array_equal(
            getattr(plan.waypoints, name), getattr(written.waypoints, name)
        )
    assert plan.switch_points == written.switch_points
    assert plan.metadata["crs_wkt"] == result.grid.terrain.grid.crs  # type: ignore[attr-defined]
    assert plan.metadata["cell_size_m"] == 10.0 and plan.metadata["dem"].endswith("dem.tif")


def test_every_problem_is_one_scenario_error(folder: tuple[Path, object], tmp_path: Path) -> None:
    out, _ = folder
    with pytest.raises(ScenarioError, match="does not exist"):
        read_plan(tmp_path / "nowhere", "S1")
    with pytest.raises(ScenarioError, match=r"'S9' is not in .*summary.parquet \(has: S1\)"):
        read_plan(out, "S9")
    with pytest.raises(ScenarioError, match=r"'\.\./S1' is not in"):
        read_plan(out, "../S1")
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "summary.parquet").write_bytes(
        pq.read_table(out / "summary.parquet").to_pandas().to_parquet()
    )
    part = waypoints_path(broken, "S1")
    part.parent.mkdir(parents=True)
    table = pq.read_table(waypoints_path(out, "S1"))
    with pytest.raises(ScenarioError, match=r"part-0.parquet is missing"):
        read_plan(broken, "S1")
    mode = table.column("mode").to_pylist()
    mode[3] = "swim"
    pq.write_table(
        table.set_column(table.schema.get_field_index("mode"), "mode", pa.array(mode)), part
    )
    with pytest.raises(ScenarioError, match=r"part-0.parquet: waypoint 3 has mode 'swim'"):
        read_plan(broken, "S1")
