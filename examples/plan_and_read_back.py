"""Plan one scenario from Python, write the plan folder, read it back, and check it.

Run from the project root (``python examples/plan_and_read_back.py [OUT_DIR]``); it uses the
generated ``sample_data/`` (a synthetic DEM and the paper's robot) and writes to a temporary
folder unless OUT_DIR is given.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import agpipe

SAMPLE = Path(__file__).resolve().parent.parent / "sample_data"


def main(out_dir: Path) -> int:
    robot = agpipe.load_robot(SAMPLE / "robots" / "paper.toml")
    terrain = agpipe.load_dem(SAMPLE / "dem.tif")
    rows, cols = terrain.grid.shape
    print(f"DEM {rows}x{cols} cells of {terrain.grid.cell_size_m} m")

    # From the valley floor onto the plateau (coordinates in the DEM's UTM CRS, metres).
    result = agpipe.plan(
        SAMPLE / "dem.tif",
        start=(396032.5, 3796697.5),
        goal=(396202.5, 3796797.5),
        robot=SAMPLE / "robots" / "paper.toml",
        scenario_id="onto_plateau",
    )
    plan = result.plan
    if not plan.ok:
        print(f"infeasible: {plan.reason}")
        return 1
    assert plan.waypoints is not None
    print(
        f"{robot.name} ({robot.kind.value}), planner {plan.planner}: {plan.energy_j / 1e3:.1f} kJ,"
        f" {len(plan.waypoints)} waypoints, {len(plan.switch_points)} switch points"
    )

    folder = agpipe.write_plan(out_dir, result)
    again = agpipe.read_plan(folder, "onto_plateau")
    assert again.waypoints is not None
    same_energy = abs(again.energy_j - plan.energy_j) <= 1e-6 * max(1.0, plan.energy_j)
    same_length = len(again.waypoints) == len(plan.waypoints)
    print(f"read back from {folder}: energy equal {same_energy}, waypoints equal {same_length}")
    return 0 if same_energy and same_length else 3


if __name__ == "__main__":
    if len(sys.argv) > 1:
        sys.exit(main(Path(sys.argv[1])))
    with tempfile.TemporaryDirectory() as tmp:
        sys.exit(main(Path(tmp)))
