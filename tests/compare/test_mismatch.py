"""Compare refuses to lie: a run from another continent, from another valley of the same DEM,
or outside the plan's time is a ``mismatch`` with its reason and exit status 1 (a runs CSV
goes on with the other pairs); a run that stops halfway is compared, incomplete, with one
consistent set of notes; a sim-time run is not called UTC."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
import rasterio
from rasterio.transform import from_origin
from typer.testing import CliRunner

from agpipe.cli.main import app
from agpipe.compare.inputs import _ingest_without_imu
from agpipe.outputs.schema import check_table
from agpipe.scenario import Scenario, plan_scenario
from tests.compare import scenes
from tests.compare.conftest import Compared, Scene

runner = CliRunner()


@pytest.fixture(scope="module")
def ingested(same_robot: Compared, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The same-robot run ingested once (pose in frame map, /fix, battery, mode)."""
    out = tmp_path_factory.mktemp("ingested")
    record = _ingest_without_imu(same_robot.run, out, "auto")
    return Path(out / record.run_id)


def _moved_run(ingested: Path, dest: Path, *, dlon: float = 0.0, dt_s: float = 0.0) -> Path:
    """A copy of the ingested run with its GNSS fixes moved ``dlon`` degrees east (and its
    odometry dropped, so positions come from GNSS) and every clock shifted by ``dt_s``."""
    shutil.copytree(ingested, dest)
    for name in ("pose", "gnss", "battery", "mode"):
        path = dest / f"{name}.parquet"
        if not path.is_file():
            continue
        table = pq.read_table(path).to_pandas()
        table["t_ns"] = table["t_ns"] + round(dt_s * 1e9)
        if name == "gnss":
            table["lon_deg"] = table["lon_deg"] + dlon
        pq.write_table(pa_table(table), path)
    if dlon:
        (dest / "pose.parquet").unlink()
    return dest


def pa_table(frame: pd.DataFrame) -> object:
    import pyarrow as pa

    return pa.Table.from_pandas(frame, preserve_index=False)


def _compare(scene: Scene, run: Path, out: Path, *extra: str) -> tuple[int, str, dict[str, object]]:
    args = ["compare", "--plan", str(scene.plan_dir), "--scenario", "S1", "--run", str(run)]
    result = runner.invoke(app, [*args, "--out", str(out), "--no-rrd", *extra])
    table = pq.read_table(out / "metrics.parquet")
    assert check_table(table, "compare_metrics") == []
    return result.exit_code, result.stdout, table.to_pylist()[0]


def test_a_run_from_another_continent_is_a_mismatch(
    scene: Scene, ingested: Path, tmp_path: Path
) -> None:
    run = _moved_run(ingested, tmp_path / "far", dlon=60.0)  # California to the Atlantic
    code, out, row = _compare(scene, run, tmp_path / "out")
    print(out)
    assert code == 1
    assert row["status"] == "mismatch" and row["position_source"] == "gnss"
    assert row["reason"].startswith("mismatch in space: it starts ")
    assert " km from the plan" in row["reason"]
    assert "S1: mismatch: mismatch in space" in out
    # No metric pretends to describe the pair: no completion, no energy.
    assert row["complete"] is False
    for key in ("completed_fraction", "energy_predicted_j", "energy_error_pct"):
        assert np.isnan(row[key]), key
    report = (tmp_path / "out" / "report.md").read_text()
    assert "Status: **mismatch**" in report and "incomplete" not in report
    assert not (tmp_path / "out" / "compare.mcap").exists()


def valleys_dem(path: Path) -> Path:
    """Two flat valleys (rows 2-10 and 29-37 of 40, 10 m cells) with a 150 m ridge between."""
    rows, cols = 40, 40
    z = np.full((rows, cols), 300.0)
    z[12:28, :] += 150.0
    with rasterio.open(
        path, "w", driver="GTiff", height=rows, width=cols, count=1, dtype="float32",
        crs=scenes.CRS, transform=from_origin(scenes.X0, scenes.Y0, 10.0, 10.0), nodata=-9999.0,
    ) as ds:  # fmt: skip
        ds.write(z.astype(np.float32), 1)
    return path


def test_a_run_from_another_valley_of_the_same_dem_is_a_mismatch(
    scene: Scene, tmp_path: Path
) -> None:
    dem = valleys_dem(tmp_path / "valleys.tif")
    north = scenes.plan_into(tmp_path / "plan", dem, scene.robot_file, "N", (6, 3), (6, 30))
    south = scenes.plan_into(tmp_path / "plan_s", dem, scene.robot_file, "S", (33, 3), (33, 30))
    run = tmp_path / "south.bag"
    scenes.simulate(south, scene.robot, run)
    args = ["compare", "--plan", str(tmp_path / "plan"), "--scenario", "N", "--run", str(run)]
    result = runner.invoke(app, [*args, "--out", str(tmp_path / "out"), "--no-rrd", "--no-mcap"])
    print(result.stdout)
    assert result.exit_code == 1
    row = pq.read_table(tmp_path / "out" / "metrics.parquet").to_pylist()[0]
    assert row["status"] == "mismatch" and row["position_source"] == "odometry"
    # 27 cells apart, in the plan's CRS; the tolerance is 5 cells.
    assert "it starts 270 m from the plan" in row["reason"]
    assert "0% of its track is within 50 m" in row["reason"]
    assert north.plan.ok


def test_a_run_outside_the_plan_time_is_a_mismatch(scene: Scene, same_robot: Compared) -> None:
    out = Path(str(same_robot.result.out_dir) + "-late")
    code, _, row = _compare(scene, same_robot.run, out, "--align", "5000")
    assert code == 1
    assert row["status"] == "mismatch"
    assert row["reason"].startswith("mismatch in time: the run's positions end at plan time")


def test_a_run_that_stops_halfway_is_compared_as_incomplete(
    scene: Scene, halfway: Compared, tmp_path: Path
) -> None:
    code, out, row = _compare(scene, halfway.run, tmp_path / "half")
    assert code == 0, out
    assert row["status"] == "ok" and row["complete"] is False
    assert 0.3 < row["completed_fraction"] < 0.7
    assert row["reason"].startswith("incomplete: the run ends ")
    pct = int(np.floor(100 * row["completed_fraction"]))
    assert f"after {pct}% of the planned path" in row["reason"]
    assert f"incomplete ({pct}%)" in out
    # One story: the predicted energy is the plan's at the matched end, and no note claims
    # the run complete or contradicts the fraction.
    notes = json.loads(row["notes"])
    assert sum(n.startswith("incomplete") for n in notes) == 1
    assert not any("100%" in n for n in notes)
    assert row["duration_plan_s"] < 0.8 * scene.planned.plan.duration_s


def test_batch_marks_the_mismatch_and_compares_the_rest(
    scene: Scene, same_robot: Compared, ingested: Path, tmp_path: Path
) -> None:
    far = _moved_run(ingested, tmp_path / "far", dlon=60.0)
    runs = tmp_path / "runs.csv"
    runs.write_text(f"scenario_id,run\nS1,{far}\nS1,{same_robot.run}\n")
    out = tmp_path / "batch"
    args = ["compare", "--batch", str(scene.plan_dir), "--runs", str(runs), "--out", str(out)]
    result = runner.invoke(app, [*args, "--no-mcap", "--no-rrd"])
    assert result.exit_code == 1
    assert "compared 1 of 2 pairs (1 mismatched, 0 failed)" in result.stdout
    rows = pq.read_table(out / "metrics.parquet").to_pylist()
    assert [r["status"] for r in rows] == ["mismatch", "ok"]
    assert rows[1]["complete"] is True
    assert "| mismatch: mismatch in space" in (out / "report.md").read_text()


def test_a_sim_time_run_is_not_marked_utc(
    scene: Scene, same_robot: Compared, ingested: Path, tmp_path: Path
) -> None:
    first = int(pq.read_table(ingested / "pose.parquet")["t_ns"][0].as_py())
    assert first > 1_500_000_000 * 10**9  # the simulator's clock is UTC
    sim = _moved_run(ingested, tmp_path / "sim", dt_s=-(first / 1e9) + 12.5)
    code, _, row = _compare(scene, sim, tmp_path / "out")
    assert code == 0 and row["status"] == "ok"
    assert row["run_clock"] == "sim-time"
    report = (tmp_path / "out" / "report.md").read_text()
    assert "Run clock: sim-time, not a date" in report and "UTC" not in report
    from mcap.reader import make_reader

    with (tmp_path / "out" / "compare.mcap").open("rb") as fh:
        (meta,) = [m for m in make_reader(fh).iter_metadata() if m.name == "agpipe"]
    assert meta.metadata["time_origin_clock"] == "sim-time"
    assert meta.metadata["time_origin_utc"] == ""
    same = pq.read_table(same_robot.result.out_dir / "metrics.parquet").to_pylist()[0]
    assert same["run_clock"] == "utc"


SHARED = Path(__file__).resolve().parents[3] / "shared" / "data" / "logs"


@pytest.mark.skipif(not SHARED.is_dir(), reason=f"shared real logs not found at {SHARED}")
def test_real_logs_against_a_plan_elsewhere_are_mismatches(tmp_path: Path) -> None:
    """The Husky bag (real GNSS in Canada), a PX4 flight whose GPS never got a fix (its local
    position, rigidly fitted, and a clock since boot) and the ArduCopter DataFlash flight
    against the sample plan in California: all mismatches, with the distance and the clock
    said as they are."""
    from agpipe.compare import compare_pair
    from agpipe.outputs.parquet import write_results

    repo = Path(__file__).resolve().parents[2]
    sample = repo / "sample_data"
    scenario = Scenario(
        "drive_valley", sample / "dem.tif", 396042.5, 3796497.5, 396352.5, 3796497.5,
        robot=sample / "robots" / "paper.toml",
    )  # fmt: skip
    write_results(tmp_path / "plan", [plan_scenario(scenario)])
    husky = compare_pair(tmp_path / "plan", "drive_valley", SHARED / "husky_outdoor_drive.bag")
    assert husky.status == "mismatch" and husky.comparison is None
    assert husky.overlap.reason.startswith("mismatch in space: it starts 4,37")
    assert husky.run.source.value == "gnss" and husky.run.time.clock == "utc"
    quad = compare_pair(tmp_path / "plan", "drive_valley", SHARED / "px4_quad_8s_flight_86s.ulg")
    assert quad.status == "mismatch" and quad.run.source.value == "local-odometry"
    assert any("GNSS not used" in n for n in quad.run.notes)
    assert quad.run.time.clock == "sim-time"
    # an ArduPilot DataFlash flight (GPS fix in Australia, UTC from the GPS week) is read alike
    ardu = compare_pair(tmp_path / "plan", "drive_valley", SHARED / "arducopter_4s_flight_243s.bin")
    assert ardu.status == "mismatch" and ardu.comparison is None
    assert ardu.overlap.reason.startswith("mismatch in space")
    assert ardu.run.source.value == "gnss" and ardu.run.time.clock == "utc"
