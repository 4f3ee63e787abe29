"""sample_data/ is what make_sample_data.py makes, and it is usable as the demo's input."""

from __future__ import annotations

import csv
import importlib.util
import json
from pathlib import Path

import numpy as np
import rasterio
from rosbags.highlevel import AnyReader

from agpipe.scenario import Scenario, TerrainCache, plan_scenario

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data"


def _generator():  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location(
        "make_sample_data", SAMPLE / "make_sample_data.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_dem_is_the_generated_one() -> None:
    gen = _generator()
    with rasterio.open(SAMPLE / "dem.tif") as src:
        z = src.read(1)
        assert src.crs.to_epsg() == 32611 and src.res == (gen.CELL, gen.CELL)
        assert src.nodata == gen.NODATA
    np.testing.assert_array_equal(z, gen.make_dem())
    assert (z == gen.NODATA).any(), "the DEM has its nodata pond"


def test_sample_data_is_small() -> None:
    total = sum(p.stat().st_size for p in SAMPLE.rglob("*") if p.is_file())
    assert total < 5_000_000


def test_every_scenario_plans_ok() -> None:
    cache = TerrainCache()
    with (SAMPLE / "scenarios.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) >= 6
    for row in rows:
        sc = Scenario(
            row["scenario_id"],
            SAMPLE / row["dem"],
            float(row["start_x"]),
            float(row["start_y"]),
            float(row["goal_x"]),
            float(row["goal_y"]),
            planner=row["planner"],
            seed=int(row["seed"]),
            robot=SAMPLE / row["robot"],
        )
        result = plan_scenario(sc, cache)
        assert result.plan.ok, f"{sc.scenario_id}: {result.plan.reason}"


def test_runs_are_simulated_bags_of_each_format() -> None:
    with (SAMPLE / "runs.csv").open() as fh:
        runs = list(csv.DictReader(fh))
    assert {r["format"] for r in runs} == {"ros1", "ros2-sqlite", "ros2-mcap"}
    for run in runs:
        with AnyReader([SAMPLE / run["run"]]) as reader:
            topics = {c.topic for c in reader.connections}
            assert {"/battery", "/odom", "/imu/data", "/fix", "/mode", "/agpipe/meta"} <= topics
            meta = [c for c in reader.connections if c.topic == "/agpipe/meta"]
            _, _, raw = next(iter(reader.messages(connections=meta)))
            msg = reader.deserialize(raw, meta[0].msgtype)
            info = json.loads(msg.data)
            assert info["simulated"] is True and info["scenario"] == run["scenario_id"]
