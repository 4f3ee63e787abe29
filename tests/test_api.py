"""The public API: every re-exported name resolves to its one home, and the example runs."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

import agpipe

REPO = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("name", sorted(set(agpipe.__all__) - {"__version__"}))
def test_every_public_name_is_its_home_object(name: str) -> None:
    obj = getattr(agpipe, name)
    home = agpipe._HOMES[name]
    assert getattr(sys.modules[home], name) is obj


def test_import_agpipe_loads_no_numerics() -> None:
    heavy = "('numpy', 'numba', 'pyarrow')"
    code = f"import sys, agpipe; print(sorted(m for m in {heavy} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_all_lists_exactly_the_homes() -> None:
    assert set(agpipe.__all__) == {"__version__", *agpipe._HOMES}


def test_unknown_name_is_an_attribute_error() -> None:
    with pytest.raises(AttributeError, match="no attribute 'plann'"):
        agpipe.plann  # noqa: B018


def test_example_plans_writes_and_reads_back(tmp_path: Path) -> None:
    script = REPO / "examples" / "plan_and_read_back.py"
    out = subprocess.run(
        [sys.executable, str(script), str(tmp_path / "plan")],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    assert "energy equal True, waypoints equal True" in out.stdout
    assert (tmp_path / "plan" / "summary.parquet").is_file()
    again = agpipe.read_plan(tmp_path / "plan", "onto_plateau")
    assert again.ok and again.energy_j > 0


def test_planning_names_resolve_lazily() -> None:
    import agpipe.planning as planning

    for name in planning.__all__:
        assert getattr(planning, name) is getattr(sys.modules[planning._HOMES[name]], name)
    code = "import sys, agpipe.planning.names; print('numba' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_planning_from_python_matches_the_one_call_api() -> None:
    from agpipe.planning import PlannerName, plan_path, prepare
    from agpipe.terrain.grid import cell_of

    dem = REPO / "sample_data" / "dem.tif"
    robot_file = REPO / "sample_data" / "robots" / "paper.toml"
    robot = agpipe.load_robot(robot_file)
    start, goal = (396032.5, 3796697.5), (396202.5, 3796797.5)
    terrain = agpipe.load_dem(dem)
    grid = prepare(terrain)
    cells = cell_of(terrain.grid, *start), cell_of(terrain.grid, *goal)
    low = plan_path(grid, *cells, robot, PlannerName.OPTIMAL)
    high = agpipe.plan(dem, start, goal, robot=robot_file, planner="optimal")
    assert low.ok and high.plan.ok
    assert low.energy_j == pytest.approx(high.plan.energy_j, rel=1e-9)


def test_planning_unknown_name_is_an_attribute_error_naming_the_package() -> None:
    import agpipe.planning as planning

    message = "module 'agpipe.planning' has no attribute 'plan_pth'"
    with pytest.raises(AttributeError, match=re.escape(message)):
        planning.plan_pth  # noqa: B018


def test_energy_exports_exactly_the_models_names() -> None:
    import agpipe.energy as energy
    from agpipe.energy import model

    assert energy.__all__ == model.__all__
    for name in model.__all__:
        assert getattr(energy, name) is getattr(model, name)
