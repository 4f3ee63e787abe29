"""``agpipe compare`` says whether the real run stayed inside the plan's band: the plan over the
cliff wall made with a robot file carrying ``[uncertainty]`` (flight and drive energy 10 % each),
a run simulated with that robot stays inside, a run with 20 % weaker motors (its flight energy
25 % higher, beyond the 95 % factor exp(1.645 * 0.1) = 1.18) is above it; and a plan without a
band says so."""

from __future__ import annotations

import json
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from agpipe.cli.main import app
from agpipe.compare.band import band_verdict
from agpipe.energy.uncertainty import EnergyUncertainty
from agpipe.outputs.schema import check_table
from tests.compare import scenes
from tests.compare.conftest import Compared, Scene

runner = CliRunner()
UNC = EnergyUncertainty(0.1, 0.1, source="ten percent", runs=30)


@pytest.fixture(scope="module")
def banded(tmp_path_factory: pytest.TempPathFactory, scene: Scene) -> tuple[Path, Path]:
    """A plan folder with the band, and the simulated run folder beside it."""
    root = tmp_path_factory.mktemp("band")
    robot_file = scenes.write_robot(root / "robot.toml", scene.robot.with_uncertainty(UNC))
    planned = scenes.plan_into(root / "plan", scene.dem, robot_file)
    assert planned.plan.waypoints is not None and planned.plan.waypoints.soc_p05 is not None
    for name, robot in (("same", scene.robot), ("weak", scenes.less_efficient(scene.robot))):
        scenes.simulate(planned, robot, root / "runs" / f"{name}.bag")
    return root / "plan", root / "runs"


def compare(plan_dir: Path, run: Path, out: Path) -> tuple[str, dict[str, object]]:
    args = ["compare", "--plan", str(plan_dir), "--scenario", "S1", "--run", str(run)]
    result = runner.invoke(app, [*args, "--out", str(out), "--align", "start", "--no-rrd"])
    assert result.exit_code == 0, result.output
    table = pq.read_table(out / "metrics.parquet")
    assert check_table(table, "compare_metrics") == []
    row: dict[str, object] = table.to_pylist()[0]
    pair = json.loads((out / "metrics.json").read_text())["pairs"][0]
    assert pair["energy_in_band"] == row["energy_in_band"]
    return result.stdout, row


def test_a_run_of_the_planning_robot_stays_inside_the_band(
    banded: tuple[Path, Path], tmp_path: Path
) -> None:
    plan_dir, runs = banded
    stdout, row = compare(plan_dir, runs / "same.bag", tmp_path / "same")
    lo, hi = float(row["energy_predicted_p05_j"]), float(row["energy_predicted_p95_j"])  # type: ignore[arg-type]
    assert lo < float(row["energy_predicted_j"]) < hi  # type: ignore[arg-type]
    assert lo < float(row["energy_measured_j"]) < hi and row["energy_in_band"] == "inside"  # type: ignore[arg-type]
    assert row["soc_final_in_band"] == "inside" and float(row["soc_in_band_fraction"]) > 0.9  # type: ignore[arg-type]
    assert f"band: energy inside {lo / 1000:.1f}..{hi / 1000:.1f} kJ" in stdout
    assert "90 % band | energy inside" in (tmp_path / "same" / "report.md").read_text()
    # The plan's band is in compare.mcap beside the plan's SOC.
    from tests.outputs.test_foxglove import read_mcap

    channels = read_mcap(tmp_path / "same" / "compare.mcap")["channels"]
    assert {"/plan/soc", "/plan/soc_p05", "/plan/soc_p95"} <= set(channels)


def test_a_run_with_weaker_motors_is_above_the_band(
    banded: tuple[Path, Path], tmp_path: Path
) -> None:
    plan_dir, runs = banded
    stdout, row = compare(plan_dir, runs / "weak.bag", tmp_path / "weak")
    assert float(row["energy_measured_j"]) > float(row["energy_predicted_p95_j"])  # type: ignore[arg-type]
    assert row["energy_in_band"] == "above" and row["soc_final_in_band"] == "below"
    assert "band: energy above" in stdout


def test_a_plan_without_a_band_says_so(scene: Scene, same_robot: Compared) -> None:
    m = same_robot.result
    row = pq.read_table(m.out_dir / "metrics.parquet").to_pylist()[0]
    assert row["energy_in_band"] == "" and row["soc_final_in_band"] == ""
    stdout = runner.invoke(
        app,
        ["compare", "--plan", str(scene.plan_dir), "--scenario", "S1", "--run", str(same_robot.run),
         "--out", str(m.out_dir.parent / "again"), "--align", "start", "--no-rrd", "--no-mcap"],
    ).stdout  # fmt: skip
    assert "band: the plan has no band (no uncertainty calibrated)" in stdout


def test_band_verdicts() -> None:
    assert [band_verdict(v, 1.0, 2.0) for v in (0.5, 1.0, 1.5, 2.0, 2.5)] == [
        "below", "inside", "inside", "inside", "above",
    ]  # fmt: skip
    assert band_verdict(float("nan"), 1.0, 2.0) == ""
