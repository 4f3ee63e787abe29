"""The shared Husky bag (real GNSS, odometry in a local frame, no battery) against a plan laid
along its own GNSS track on a flat synthetic DEM around it."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import rasterio
from rasterio.crs import CRS
from rasterio.transform import from_origin

from agpipe.compare import AlignParams, CompareOptions, compare_pair, compare_run
from agpipe.compare.inputs import load_run_streams
from agpipe.config import load_robot
from agpipe.energy.model import drive_coefficients, joules_per_soc
from agpipe.outputs.schema import arrow_schema
from agpipe.terrain.crs import transform_points, utm_crs_for

SPACING_M = 5.0
CELL_M = 5.0
GROUND_M = 10.0


def write_track_plan(root: Path, gnss: Any) -> tuple[Path, Path]:
    """A plan folder whose waypoints are the run's fixes every ``SPACING_M`` metres (time from
    the fixes, drive energy from the paper's robot), and a flat DEM around them."""
    lon, lat = gnss["lon_deg"].to_numpy(), gnss["lat_deg"].to_numpy()
    crs = utm_crs_for(float(np.median(lon)), float(np.median(lat)))
    x, y = transform_points("EPSG:4326", crs, lon, lat)
    t = (gnss["t_ns"].to_numpy() - int(gnss["t_ns"].iloc[0])) / 1e9
    keep = [0]
    for i in range(1, len(x)):
        if math.hypot(x[i] - x[keep[-1]], y[i] - y[keep[-1]]) >= SPACING_M:
            keep.append(i)
    keep[-1] = len(x) - 1  # end where the run ends
    x, y, t = x[keep], y[keep], t[keep]
    robot = load_robot(None)
    c = drive_coefficients(robot.energy)
    step = np.hypot(np.diff(x), np.diff(y))
    energy = np.concatenate([[0.0], np.cumsum(c.step_j + c.per_m_j * step)])
    wkt = CRS.from_user_input(crs).to_wkt()
    plan_dir = root / "plan"
    part = plan_dir / "waypoints" / "scenario_id=husky"
    part.mkdir(parents=True)
    columns = {
        "seq": np.arange(len(x), dtype=np.int64),
        "t_s": t,
        "x": x,
        "y": y,
        "z": np.full(len(x), GROUND_M),
        "mode": ["drive"] * len(x),
        "energy_j": energy,
        "soc": 1.0 - energy / joules_per_soc(robot.energy),
        "soc_p05": [None] * len(x),  # no band: the robot has no [uncertainty]
        "soc_p95": [None] * len(x),
    }
    pq.write_table(pa.table(columns, schema=arrow_schema("waypoints")), part / "part-0.parquet")
    summary: dict[str, list[Any]] = {}
    for f in arrow_schema("summary"):
        default: Any = (
            "" if pa.types.is_string(f.type) else 0 if pa.types.is_integer(f.type) else 0.0
        )
        summary[f.name] = [default]
    summary.update(scenario_id=["husky"], status=["ok"], crs_wkt=[wkt], cell_size_m=[CELL_M])
    pq.write_table(pa.table(summary, schema=arrow_schema("summary")), plan_dir / "summary.parquet")
    west, north = math.floor(x.min()) - 100.0, math.ceil(y.max()) + 100.0
    cols = int((x.max() - west + 100.0) // CELL_M) + 1
    rows = int((north - y.min() + 100.0) // CELL_M) + 1
    dem = root / "flat.tif"
    with rasterio.open(
        dem,
        "w",
        driver="GTiff",
        height=rows,
        width=cols,
        count=1,
        dtype="float32",
        crs=crs,
        transform=from_origin(west, north, CELL_M, CELL_M),
    ) as ds:
        ds.write(np.full((rows, cols), GROUND_M, dtype=np.float32), 1)
    return plan_dir, dem


def test_husky_against_its_own_gnss_track(shared_data: Path, tmp_path: Path) -> None:
    bag = shared_data / "logs" / "husky_outdoor_drive.bag"
    streams = load_run_streams(bag)
    assert streams.gnss is not None and streams.battery is None
    plan_dir, dem = write_track_plan(tmp_path, streams.gnss)
    result = compare_run(plan_dir, "husky", bag, tmp_path / "out", dem=dem)
    m = result.metrics
    print(f"husky gnss: {m.scalars()}")
    assert result.row["position_source"] == "gnss"
    assert m.complete
    # The fixes against a polyline through every 5 m of themselves: the corners it cuts and the
    # fixes' own scatter, well under one 5 m cell on average.
    assert 0.05 < m.cross_track_rmse_m < 1.0
    assert m.cross_track_max_m < 2 * CELL_M
    # The plan keeps the fixes' times, the last seconds of which the robot stood still; the
    # comparison ends when it stopped.
    assert any("stands still" in n for n in m.notes)
    assert -10.0 < m.duration_error_s < 0.0
    assert math.isnan(m.energy_error_pct) and math.isnan(m.soc_rmse)
    assert any("no battery" in n for n in m.notes)
    assert (tmp_path / "out" / "compare.mcap").stat().st_size > 0
    # Its wheel odometry (frame odom), moved onto the plan's start, drifts away from the track.
    odom = compare_pair(
        plan_dir,
        "husky",
        bag,
        options=CompareOptions(align_params=AlignParams(position="odometry")),
    ).comparison.metrics
    print(
        f"husky odometry: cross-track rmse {odom.cross_track_rmse_m:.2f} m, "
        f"max {odom.cross_track_max_m:.2f} m"
    )
    assert odom.cross_track_rmse_m > 2 * m.cross_track_rmse_m
    assert math.isfinite(odom.cross_track_max_m)


def test_husky_ingested_folder_is_read_directly(shared_data: Path, tmp_path: Path) -> None:
    from agpipe.logs import ingest_paths

    bag = shared_data / "logs" / "husky_outdoor_drive.bag"
    ingested = ingest_paths([bag], tmp_path / "ingested")
    run_dir = tmp_path / "ingested" / ingested.runs[0].run_id
    from_folder = load_run_streams(run_dir)
    via_index = load_run_streams(bag, ingested=tmp_path / "ingested")
    assert from_folder.pose is not None and via_index.pose is not None
    assert len(from_folder.pose) == len(via_index.pose) == ingested.runs[0].counts["pose"]
    assert any("run read from" in n for n in via_index.notes)
    with pytest.raises(Exception, match="does not exist"):
        load_run_streams(tmp_path / "missing.bag")
