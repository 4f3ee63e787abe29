"""``agpipe plan`` end to end: files, schemas, exit codes and error lines."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.dataset as ds
import pyarrow.parquet as pq
import pytest
import rasterio
from rasterio.transform import from_origin
from typer.testing import CliRunner

from agpipe.cli.main import app
from agpipe.outputs.schema import check_table, schema_names

runner = CliRunner()
X0, Y0, CELL = 400_000.0, 3_800_600.0, 10.0


def write_plateau_tif(path: Path, *, nodata_corner: bool = True) -> Path:
    """A 60 x 60 DEM (10 m cells): a plain with a round plateau 80 m up, and a nodata corner
    unless ``nodata_corner=False``."""
    z = np.full((60, 60), 100.0, dtype=np.float32)
    rr, cc = np.mgrid[0:60, 0:60]
    z[np.hypot(rr - 30, cc - 30) <= 10] = 180.0
    if nodata_corner:
        z[0:3, 0:3] = -9999.0
    with rasterio.open(
        path,
        "w",
        driver="GTiff",
        height=60,
        width=60,
        count=1,
        dtype="float32",
        crs="EPSG:32611",
        transform=from_origin(X0, Y0, CELL, CELL),
        nodata=-9999.0,
    ) as dst:
        dst.write(z, 1)
    return path


def xy(row: int, col: int) -> str:
    return f"{X0 + (col + 0.5) * CELL},{Y0 - (row + 0.5) * CELL}"


@pytest.fixture()
def dem(tmp_path: Path) -> Path:
    return write_plateau_tif(tmp_path / "plateau.tif")


def test_plan_writes_the_layout_with_the_schemas(dem: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    result = runner.invoke(
        app,
        [
            "plan",
            "--dem",
            str(dem),
            "--start",
            xy(30, 5),
            "--goal",
            xy(30, 30),
            "--out",
            str(out),
            "--id",
            "s1",
        ],
    )
    assert result.exit_code == 0, result.stderr
    assert "s1: ok" in result.stdout
    summary = pq.read_table(out / "summary.parquet")
    assert check_table(summary, "summary") == []
    row = summary.to_pylist()[0]
    assert row["status"] == "ok" and row["scenario_id"] == "s1" and row["n_switches"] >= 2
    waypoints = ds.dataset(out / "waypoints", partitioning="hive").to_table()
    part = pq.read_table(out / "waypoints" / "scenario_id=s1" / "part-0.parquet")
    assert check_table(part, "waypoints") == []
    assert waypoints.column("scenario_id").unique().to_pylist() == ["s1"]
    energy = part.column("energy_j").to_numpy()
    assert row["energy_j"] == pytest.approx(energy[-1])
    assert set(part.column("mode").to_pylist()) == {"drive", "fly"}
    switches = pq.read_table(out / "switch_points.parquet")
    assert check_table(switches, "switch_points") == []
    kinds = switches.column("kind").to_pylist()
    assert kinds[-1] == "landing" and switches.column("z").to_pylist()[-1] == pytest.approx(180.0)


def test_infeasible_plan_exits_1_with_the_reason(dem: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    result = runner.invoke(
        app,
        [
            "plan",
            "--dem",
            str(dem),
            "--start",
            xy(30, 5),
            "--goal",
            xy(30, 30),
            "--out",
            str(out),
            "--planner",
            "ground",
        ],
    )
    assert result.exit_code == 1
    assert "infeasible" in result.stderr and "unreachable on the ground" in result.stderr
    row = pq.read_table(out / "summary.parquet").to_pylist()[0]
    assert row["status"] == "infeasible" and "unreachable" in row["reason"]


def test_bad_input_is_one_error_line(dem: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    result = runner.invoke(
        app,
        ["plan", "--dem", str(dem), "--start", "100,200", "--goal", xy(30, 30), "--out", str(out)],
    )
    assert result.exit_code == 2
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert (
        len(lines) == 1 and lines[0].startswith("error: start:") and "outside the DEM" in lines[0]
    )
    assert not (out / "summary.parquet").exists()
    result = runner.invoke(
        app,
        [
            "plan",
            "--dem",
            str(tmp_path / "nope.tif"),
            "--start",
            "1,2",
            "--goal",
            "3,4",
            "--out",
            str(out),
        ],
    )
    assert result.exit_code == 2 and "nope.tif" in result.stderr
    result = runner.invoke(
        app, ["plan", "--dem", str(dem), "--start", "1;2", "--goal", "3,4", "--out", str(out)]
    )
    assert result.exit_code == 2 and "--start" in result.stderr
    result = runner.invoke(
        app,
        [
            "plan",
            "--dem",
            str(dem),
            "--start",
            xy(30, 5),
            "--goal",
            xy(30, 8),
            "--out",
            str(out),
            "--id",
            "../escape",
        ],
    )
    assert result.exit_code == 2 and "safe file name" in result.stderr
    assert not (tmp_path / "escape").exists()
    # Start on the nodata corner: a plan row with the reason, not a crash.
    result = runner.invoke(
        app,
        ["plan", "--dem", str(dem), "--start", xy(1, 1), "--goal", xy(30, 8), "--out", str(out)],
    )
    assert result.exit_code == 1 and "nodata" in result.stderr


def test_whitebox_needs_a_cell_size(shared_data: Path, tmp_path: Path) -> None:
    dem = shared_data / "dem" / "whitebox_localcs_DEM.tif"
    with rasterio.open(dem) as src:
        b = src.bounds
    cx, cy = (b.left + b.right) / 2, (b.bottom + b.top) / 2
    args = [
        "plan",
        "--dem",
        str(dem),
        "--start",
        f"{cx},{cy}",
        "--goal",
        f"{cx + 400},{cy + 300}",
        "--planner",
        "optimal",
    ]
    refused = runner.invoke(app, [*args, "--out", str(tmp_path / "a")])
    assert refused.exit_code == 2
    assert "cell size" in refused.stderr.replace("-", " ").replace("_", " ")
    assert not (tmp_path / "a" / "summary.parquet").exists()
    ok = runner.invoke(app, [*args, "--out", str(tmp_path / "b"), "--cell-size", "90"])
    assert ok.exit_code == 0, ok.stderr
    row = pq.read_table(tmp_path / "b" / "summary.parquet").to_pylist()[0]
    assert row["crs_wkt"] == "" and row["cell_size_m"] == 90.0


def test_oetztal_plans_in_metres_from_lonlat(shared_data: Path, tmp_path: Path) -> None:
    from agpipe.config import RobotParams
    from agpipe.planning.graph import prepare
    from agpipe.terrain import load_dem
    from agpipe.terrain.crs import to_lonlat
    from agpipe.terrain.grid import xy as cell_xy

    dem = shared_data / "dem" / "oetztal_srtm_3arcsec.tif"
    grid = prepare(load_dem(dem))
    landable = np.flatnonzero(grid.landable(RobotParams()))
    # Two landable cells about 1.5 km apart, as lon,lat.
    a = int(landable[len(landable) // 2])
    ar, ac = divmod(a, grid.cols)
    rows, cols = np.divmod(landable, grid.cols)
    dist = np.hypot(rows - ar, cols - ac) * grid.cell_size_m
    b = int(landable[np.argmin(np.abs(dist - 1500.0))])
    br, bc = divmod(b, grid.cols)
    xs, ys = cell_xy(grid.terrain.grid, [ar, br], [ac, bc])
    lons, lats = to_lonlat(grid.terrain.grid, xs, ys)
    out = tmp_path / "o"
    result = runner.invoke(
        app,
        [
            "plan",
            "--dem",
            str(dem),
            "--crs",
            "EPSG:4326",
            "--start",
            f"{lons[0]},{lats[0]}",
            "--goal",
            f"{lons[1]},{lats[1]}",
            "--out",
            str(out),
            "--planner",
            "optimal",
        ],
    )
    assert result.exit_code == 0, result.stderr
    row = pq.read_table(out / "summary.parquet").to_pylist()[0]
    assert "32632" in row["crs_wkt"] or "zone 32N" in row["crs_wkt"]
    assert 60.0 < row["cell_size_m"] < 95.0
    # Coordinates are metres of UTM 32N, not degrees, and the path is about as long as the gap.
    assert row["start_x"] == pytest.approx(float(xs[0]), abs=1e-3)
    assert 600_000 < row["start_x"] < 700_000 and 5_150_000 < row["start_y"] < 5_250_000
    assert row["drive_distance_m"] + row["fly_distance_m"] >= 1400.0


def test_every_table_schema_is_loadable() -> None:
    from agpipe.outputs.schema import arrow_schema

    names = schema_names()
    assert {"summary", "waypoints", "switch_points"} <= set(names)
    for name in names:
        assert len(arrow_schema(name)) > 0


def _listed_files(out: Path) -> tuple[set[str], set[str]]:
    """Scenario ids in summary.parquet, and ids with any per-scenario file on disk."""
    listed = set(pq.read_table(out / "summary.parquet")["scenario_id"].to_pylist())
    on_disk = {p.name.removeprefix("scenario_id=") for p in (out / "waypoints").iterdir()}
    on_disk |= {p.stem for p in out.glob("mcap/*.mcap")}
    return listed, on_disk


def test_plans_into_one_folder_add_to_its_summary(dem: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    base = ["plan", "--dem", str(dem), "--out", str(out), "--goal", xy(30, 30)]
    for sid, col in (("a", 5), ("b", 8), ("a", 6)):  # the second "a" replaces the first
        args = [*base, "--start", xy(30, col), "--id", sid, *(["--mcap"] if sid == "b" else [])]
        result = runner.invoke(app, args)
        assert result.exit_code == 0, result.stderr
    summary = pq.read_table(out / "summary.parquet").to_pylist()
    assert [r["scenario_id"] for r in summary] == ["a", "b"]
    assert summary[0]["start_x"] == pytest.approx(X0 + 6.5 * CELL)
    listed, on_disk = _listed_files(out)
    assert listed == on_disk == {"a", "b"}
    timings = pq.read_table(out / "timings.parquet")["scenario_id"].to_pylist()
    assert timings == ["a", "b"]


def test_plan_into_a_batch_folder_adds_its_row(dem: Path, tmp_path: Path) -> None:
    from tests.batch.files import COLUMNS, write_csv

    out = tmp_path / "out"
    start_x, start_y = (float(v) for v in xy(30, 5).split(","))
    goal_x, goal_y = (float(v) for v in xy(30, 30).split(","))
    row = {"dem": str(dem), "start_x": start_x, "start_y": start_y}
    row |= {"goal_x": goal_x, "goal_y": goal_y}
    csv = write_csv(tmp_path / "b.csv", [row | {"scenario_id": "z"}], COLUMNS)
    result = runner.invoke(app, ["plan-batch", str(csv), "--out", str(out), "--workers", "1"])
    assert result.exit_code == 0, result.stderr
    args = ["plan", "--dem", str(dem), "--start", xy(30, 8), "--goal", xy(30, 30)]
    result = runner.invoke(app, [*args, "--out", str(out), "--id", "p"])
    assert result.exit_code == 0, result.stderr
    listed, on_disk = _listed_files(out)
    assert listed == on_disk == {"p", "z"}


def test_plan_refuses_a_folder_listing_scenarios_it_cannot_keep(dem: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    args = ["plan", "--dem", str(dem), "--start", xy(30, 5), "--goal", xy(30, 30)]
    assert runner.invoke(app, [*args, "--out", str(out), "--id", "old"]).exit_code == 0
    # As an older agpipe left it: the tables, no records.
    for record in (out / ".agpipe" / "results").glob("*.json"):
        record.unlink()
    before = (out / "summary.parquet").read_bytes()
    result = runner.invoke(app, [*args, "--out", str(out), "--id", "new"])
    assert result.exit_code == 2
    (line,) = [x for x in result.stderr.splitlines() if x.startswith("error: ")]
    assert "lists 1 scenario(s) without their records (old)" in line
    assert (out / "summary.parquet").read_bytes() == before
    assert not (out / "waypoints" / "scenario_id=new").exists()
