"""Regenerate everything in sample_data/ (reproducible; the files are committed, < 5 MB in all).

    .venv/bin/python sample_data/make_sample_data.py      (or: make sample-data)

* ``dem.tif``: a 120x120 synthetic DEM, 5 m cells, EPSG:32611 (UTM 11N, in the San Gabriel
  Mountains' zone), float32 with a nodata pond: rolling hills, a flat-topped plateau ringed by
  cliffs, and a ridge. Made here, not copied from any real DEM.
* ``scenarios.csv``: start/goal sets over it for ``agpipe plan-batch`` (every row plans ``ok``
  with the paper's robot).
* ``robots/paper.toml`` (the paper's robot, the planning prior) and ``robots/true_robot.toml``
  (the robot the runs were simulated with: motor efficiency 0.52, friction 0.075).
* ``runs/``: three scenarios planned with the paper's robot and executed by the simulator with
  the true robot, one per bag format (ROS1, ROS2 sqlite3, ROS2 MCAP), compressed.
* ``runs.csv``: which run replays which scenario (for ``agpipe compare --batch``).
"""

from __future__ import annotations

import csv
import shutil
import tempfile
from pathlib import Path

import numpy as np
import rasterio
from rasterio.transform import from_origin

from agpipe.config import load_robot
from agpipe.outputs.parquet import waypoints_table
from agpipe.scenario import Scenario, TerrainCache, plan_scenario
from agpipe.simulate import NoiseParams, simulate_run

HERE = Path(__file__).resolve().parent
X0, Y0, CELL, SIZE = 396_000.0, 3_797_000.0, 5.0, 120
NODATA = -9999.0

SCENARIOS = [
    # id, start (row, col), goal (row, col), planner, seed
    ("drive_valley", (100, 8), (100, 70), "hybrid", 0),
    ("onto_plateau", (60, 6), (40, 40), "hybrid", 1),
    ("around_pond", (20, 95), (105, 100), "hybrid", 2),
    ("ridge_optimal", (8, 10), (60, 110), "optimal", 3),
    ("ridge_hybrid", (8, 10), (60, 110), "hybrid", 4),
    ("air_hop", (100, 8), (40, 40), "air", 5),
    # Short scenarios that were executed as the recorded runs (kept short: bags are big).
    ("run_drive", (110, 20), (106, 26), "hybrid", 6),
    ("run_hop", (40, 25), (40, 31), "hybrid", 7),
    ("run_pond", (57, 96), (59, 106), "hybrid", 8),
]
RUNS = [("run_drive", "ros1"), ("run_hop", "ros2-sqlite"), ("run_pond", "ros2-mcap")]


def make_dem() -> np.ndarray:
    rr, cc = np.mgrid[0:SIZE, 0:SIZE].astype(np.float64)
    z = 500.0 + 4.0 * np.sin(rr / 11.0) * np.cos(cc / 17.0) + 0.05 * rr
    # A ridge running north-east, steep enough to stop the rover on its crest.
    ridge = np.exp(-(((rr - 0.45 * cc) - 20.0) ** 2) / 18.0)
    z += 25.0 * ridge * (cc > 50)
    # A plateau 30 m up with vertical cliffs (the rover must fly onto it).
    plateau = np.hypot(rr - 40, cc - 40) <= 12
    z[plateau] += 30.0
    # A nodata pond in the south-east.
    pond = np.hypot((rr - 75) / 1.6, cc - 100) <= 9
    z[pond] = NODATA
    return z.astype(np.float32)


def write_dem(path: Path) -> None:
    z = make_dem()
    with rasterio.open(
        path,
        "w",
        driver="GTiff",
        height=SIZE,
        width=SIZE,
        count=1,
        dtype="float32",
        crs="EPSG:32611",
        transform=from_origin(X0, Y0, CELL, CELL),
        nodata=NODATA,
        compress="deflate",
        predictor=3,
    ) as dst:
        dst.write(z, 1)
        dst.update_tags(source="agpipe sample_data/make_sample_data.py (synthetic)")


def cell_xy(row: int, col: int) -> tuple[float, float]:
    return X0 + (col + 0.5) * CELL, Y0 - (row + 0.5) * CELL


def write_scenarios(path: Path) -> list[Scenario]:
    rows = []
    scenarios = []
    for sid, start, goal, planner, seed in SCENARIOS:
        sx, sy = cell_xy(*start)
        gx, gy = cell_xy(*goal)
        rows.append(
            {
                "scenario_id": sid,
                "dem": "dem.tif",
                "start_x": sx,
                "start_y": sy,
                "goal_x": gx,
                "goal_y": gy,
                "planner": planner,
                "seed": seed,
                "robot": "robots/paper.toml",
            }
        )
        scenarios.append(
            Scenario(
                sid,
                HERE / "dem.tif",
                sx,
                sy,
                gx,
                gy,
                planner=planner,
                seed=seed,
                robot=HERE / "robots" / "paper.toml",
            )
        )
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return scenarios


def main() -> None:
    write_dem(HERE / "dem.tif")
    scenarios = write_scenarios(HERE / "scenarios.csv")
    cache = TerrainCache()
    results = {s.scenario_id: plan_scenario(s, cache) for s in scenarios}
    for sid, result in results.items():
        if not result.plan.ok:
            raise SystemExit(f"sample scenario {sid} does not plan: {result.plan.reason}")
    true_robot = load_robot(HERE / "robots" / "true_robot.toml")
    runs_dir = HERE / "runs"
    shutil.rmtree(runs_dir, ignore_errors=True)
    runs_dir.mkdir()
    index = []
    with tempfile.TemporaryDirectory():
        for i, (sid, fmt) in enumerate(RUNS):
            result = results[sid]
            assert result.grid is not None
            name = f"{sid}.bag" if fmt == "ros1" else f"{sid}_{fmt.replace('-', '_')}"
            sim = simulate_run(
                waypoints_table(result).to_pandas(),
                true_robot,
                crs_wkt=result.grid.terrain.grid.crs,
                fmt=fmt,
                out=runs_dir / name,
                seed=100 + i,
                noise=NoiseParams(),
                scenario_id=sid,
                compress=True,
            )
            index.append(
                {
                    "scenario_id": sid,
                    "run": f"runs/{name}",
                    "format": fmt,
                    "duration_s": round(sim.duration_s, 1),
                }
            )
    with (HERE / "runs.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(index[0]))
        writer.writeheader()
        writer.writerows(index)
    total = sum(p.stat().st_size for p in HERE.rglob("*") if p.is_file())
    print(f"sample_data: {len(scenarios)} scenarios, {len(index)} runs, {total / 1e6:.2f} MB")


if __name__ == "__main__":
    main()
