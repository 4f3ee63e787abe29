"""``agpipe plan --risk`` end to end (issue 20, "Risk"): the band in every output, a plan whose
median SOC clears the reserve but whose 95 % energy does not is infeasible at ``--risk 0.05``
with the reason, and where a longer path keeps the risk under 0.05 the planner takes it.

The terrain: a 30 m wall across the plain with a gap at its south end, and a plateau 30 m up
east of it. The robot flies at 10 m/s (about 470 J/m) and drives with a 1.5 kJ standby per move
(about 150 J/m), so flying over the wall is the cheapest way east by the model; its flight energy
is uncertain (``fly_log_sigma`` 0.6), its drive energy nearly exact (0.02), and a 72 Wh battery
with a 0.1 reserve leaves 233 kJ to spend.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import rasterio
from click.testing import Result
from rasterio.transform import from_origin
from typer.testing import CliRunner

from agpipe.cli.main import app
from agpipe.config import RobotParams, save_robot
from agpipe.energy.uncertainty import EnergyUncertainty
from agpipe.outputs.parquet import read_plan
from agpipe.outputs.schema import check_table

runner = CliRunner()
X0, Y0, CELL, N = 400_000.0, 3_800_800.0, 10.0, 80
START, ACROSS_WALL, ON_PLATEAU = (10, 25), (10, 52), (25, 65)
UNCERTAINTY = EnergyUncertainty(0.6, 0.02, source="test residuals", runs=20)


def write_wall_tif(path: Path) -> Path:
    z = np.full((N, N), 100.0, dtype=np.float32)
    z[0:65, 38:41] = 130.0  # the wall, open south of row 65
    z[20:31, 60:71] = 130.0  # the plateau
    with rasterio.open(
        path, "w", driver="GTiff", height=N, width=N, count=1, dtype="float32",
        crs="EPSG:32611", transform=from_origin(X0, Y0, CELL, CELL), nodata=-9999.0,
    ) as dst:  # fmt: skip
        dst.write(z, 1)
    return path


def xy(cell: tuple[int, int]) -> str:
    row, col = cell
    return f"{X0 + (col + 0.5) * CELL},{Y0 - (row + 0.5) * CELL}"


def robot() -> RobotParams:
    return RobotParams().with_overrides(
        "energy", v_fly_mps=10.0, standby_energy_j=1500.0, battery_capacity_wh=72.0
    )


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("risk")
    write_wall_tif(root / "wall.tif")
    save_robot(robot().with_uncertainty(UNCERTAINTY), root / "robot.toml")
    save_robot(robot(), root / "plain.toml")
    return root


def plan(
    site: Path, goal: tuple[int, int], out: str, *extra: str, robot_file: str = "robot.toml"
) -> Result:
    args = ["plan", "--dem", str(site / "wall.tif"), "--start", xy(START), "--goal", xy(goal)]
    args += ["--robot", str(site / robot_file), "--out", str(site / out), "--id", out, *extra]
    return runner.invoke(app, args)


def summary(site: Path, out: str) -> dict[str, object]:
    table = pq.read_table(site / out / "summary.parquet")
    assert check_table(table, "summary") == []
    row: dict[str, object] = table.to_pylist()[0]
    return row


def breach_oracle(row: dict[str, object], site: Path, out: str) -> float:
    """P(E > budget) by a seeded Monte Carlo of the two mode factors on the plan's own
    waypoints (read back from Parquet): an oracle independent of the quadrature."""
    part = pq.read_table(site / out / "waypoints" / f"scenario_id={out}" / "part-0.parquet")
    e = part.column("energy_j").to_numpy()
    fly = np.asarray([m == "fly" for m in part.column("mode").to_pylist()])
    step = np.diff(e, prepend=0.0)
    e_fly, e_drive = float(step[fly].sum()), float(step[~fly].sum())
    rng = np.random.default_rng(11)
    draws = e_fly * np.exp(0.6 * rng.standard_normal(400_000))
    draws += e_drive * np.exp(0.02 * rng.standard_normal(400_000))
    budget = 0.9 * 72.0 * 3600.0
    return float(np.mean(draws > budget))


def test_the_band_is_written_and_reads_back_from_parquet(site: Path) -> None:
    result = plan(site, ACROSS_WALL, "band")
    assert result.exit_code == 0, result.stderr
    row = summary(site, "band")
    assert "SOC p05" in result.stdout and "E p95" in result.stdout and "breach" in result.stdout
    assert row["uncertainty"] == "test residuals" and math.isnan(float(row["risk"]))  # type: ignore[arg-type]
    part = pq.read_table(site / "band" / "waypoints" / "scenario_id=band" / "part-0.parquet")
    assert check_table(part, "waypoints") == []
    soc, lo, hi = (part.column(c).to_numpy() for c in ("soc", "soc_p05", "soc_p95"))
    assert np.all(lo <= soc + 1e-12) and np.all(soc <= hi + 1e-12) and lo[-1] < soc[-1] < hi[-1]
    # The low end of the band is the SOC at the energy's 95 % quantile.
    q = 72.0 * 3600.0
    assert float(row["energy_j_p95"]) == pytest.approx((1.0 - lo[-1]) * q)  # type: ignore[arg-type]
    back = read_plan(site / "band", "band")
    assert back.waypoints is not None and back.waypoints.soc_p05 is not None
    assert np.array_equal(back.waypoints.soc_p05, lo) and back.energy_j_p95 == row["energy_j_p95"]
    assert back.reserve_breach_probability == row["reserve_breach_probability"]
    # The short path flies over the wall; by the model it clears the reserve easily, but its
    # flight is uncertain: more than 5 % of runs would end below the reserve.
    breach = float(row["reserve_breach_probability"])  # type: ignore[arg-type]
    assert float(row["fly_distance_m"]) > 0.0 and float(row["soc_final"]) > 0.5  # type: ignore[arg-type]
    assert breach > 0.05 and breach == pytest.approx(breach_oracle(row, site, "band"), abs=5e-3)
    assert f"breach {100 * breach:.1f} %" in result.stdout


def test_a_longer_path_under_the_risk_is_taken(site: Path) -> None:
    short = summary(site, "band") if (site / "band").is_dir() else None
    result = plan(site, ACROSS_WALL, "risk_ok", "--risk", "0.05")
    assert result.exit_code == 0, result.stdout + result.stderr
    row = summary(site, "risk_ok")
    breach = float(row["reserve_breach_probability"])  # type: ignore[arg-type]
    assert row["status"] == "ok" and row["risk"] == 0.05 and breach < 0.05
    assert breach == pytest.approx(breach_oracle(row, site, "risk_ok"), abs=5e-3)
    # It drives round the wall: longer and dearer by the model, but nearly certain.
    assert float(row["fly_distance_m"]) == 0.0 and float(row["drive_distance_m"]) > 1000.0  # type: ignore[arg-type]
    if short is not None:
        assert float(row["energy_j"]) > float(short["energy_j"])  # type: ignore[arg-type]
        assert float(row["drive_distance_m"]) > 3 * float(short["drive_distance_m"])  # type: ignore[arg-type]
    assert f"breach {100 * breach:.1f} %" in result.stdout


def test_median_clears_the_reserve_but_the_95_percent_energy_does_not(site: Path) -> None:
    free = plan(site, ON_PLATEAU, "plateau")
    assert free.exit_code == 0, free.stderr
    ok_row = summary(site, "plateau")
    assert float(ok_row["soc_final"]) > 0.1  # type: ignore[arg-type]  # the median clears
    assert float(ok_row["energy_j_p95"]) > 0.9 * 72.0 * 3600.0  # type: ignore[arg-type]
    result = plan(site, ON_PLATEAU, "plateau_risk", "--risk", "0.05")
    assert result.exit_code == 1
    row = summary(site, "plateau_risk")
    assert row["status"] == "infeasible" and str(row["reason"]).startswith(
        "reserve breach probability"
    )
    assert "exceeds --risk 0.05" in str(row["reason"]) and "below the reserve 0.10" in str(
        row["reason"]
    )
    assert "plateau_risk: infeasible: reserve breach probability" in result.stderr
    assert float(row["reserve_breach_probability"]) > 0.05 and float(row["soc_final"]) > 0.1  # type: ignore[arg-type]


def test_without_uncertainty_there_is_no_band_and_risk_is_refused(site: Path) -> None:
    result = plan(site, ACROSS_WALL, "plain", robot_file="plain.toml")
    assert result.exit_code == 0, result.stderr
    assert "no uncertainty calibrated" in result.stdout
    row = summary(site, "plain")
    assert math.isnan(float(row["energy_j_p95"])) and row["uncertainty"] == ""  # type: ignore[arg-type]
    assert math.isnan(float(row["reserve_breach_probability"]))  # type: ignore[arg-type]
    part = pq.read_table(site / "plain" / "waypoints" / "scenario_id=plain" / "part-0.parquet")
    assert check_table(part, "waypoints") == [] and part.column("soc_p05").null_count == len(part)
    refused = plan(site, ACROSS_WALL, "plain_risk", "--risk", "0.05", robot_file="plain.toml")
    assert refused.exit_code == 2
    assert "has no [uncertainty] table" in refused.stderr and "plain.toml" in refused.stderr
    bad = plan(site, ACROSS_WALL, "bad_risk", "--risk", "1.5")
    assert bad.exit_code == 2 and "--risk" in bad.stderr


def test_plan_batch_judges_each_row_at_its_risk(site: Path) -> None:
    """--risk for rows with an empty risk cell, a row's own cell otherwise; the band in the
    summary and on the last line, the breach reason on stderr."""
    (sx, sy), (ax, ay), (px, py) = (xy(c).split(",") for c in (START, ACROSS_WALL, ON_PLATEAU))
    csv = site / "scenarios.csv"
    csv.write_text(
        "scenario_id,dem,start_x,start_y,goal_x,goal_y,robot,risk\n"
        f"wall,wall.tif,{sx},{sy},{ax},{ay},robot.toml,\n"
        f"wall_loose,wall.tif,{sx},{sy},{ax},{ay},robot.toml,0.5\n"
        f"plateau,wall.tif,{sx},{sy},{px},{py},robot.toml,\n"
        f"bad,wall.tif,{sx},{sy},{px},{py},robot.toml,2\n"
    )
    out = site / "batch"
    args = ["plan-batch", str(csv), "--out", str(out), "--workers", "1", "--no-mcap"]
    result = runner.invoke(app, [*args, "--risk", "0.05"])
    assert result.exit_code == 1, result.output
    table = pq.read_table(out / "summary.parquet")
    assert check_table(table, "summary") == []
    rows = {r["scenario_id"]: r for r in table.to_pylist()}
    assert [rows[k]["status"] for k in ("wall", "wall_loose", "plateau", "bad")] == [
        "ok", "ok", "infeasible", "error",
    ]  # fmt: skip
    assert (rows["wall"]["risk"], rows["wall_loose"]["risk"]) == (0.05, 0.5)
    assert rows["wall"]["fly_distance_m"] == 0.0 < rows["wall_loose"]["fly_distance_m"]
    assert rows["plateau"]["reason"].startswith("reserve breach probability")
    assert "risk: expected a probability above 0 and below 1" in rows["bad"]["reason"]
    assert "plateau: infeasible: line 4: reserve breach probability" in result.stderr
    worst = max(rows[k]["reserve_breach_probability"] for k in ("wall", "wall_loose", "plateau"))
    assert f"; band: 3 plans, breach up to {100 * worst:.1f} % (plateau)" in result.stdout
