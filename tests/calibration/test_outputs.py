"""``agpipe calibrate`` end to end: the robot TOML and the report, read back."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import pandas as pd
import pytest
from matplotlib.image import imread
from typer.testing import CliRunner

from agpipe.cli.main import app
from agpipe.config import load_robot
from tests.calibration.conftest import PAPER_ROBOT, SimulatedCampaign

runner = CliRunner()


@pytest.fixture(scope="module")
def calibrated(campaign: SimulatedCampaign, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("calibrated")
    result = runner.invoke(app, campaign.calibrate_args(2, out))
    assert result.exit_code == 0, result.output
    assert "motor_efficiency = 0.52" in result.output
    return out


def test_robot_file_reads_back_with_its_provenance(
    calibrated: Path, campaign: SimulatedCampaign
) -> None:
    robot = load_robot(calibrated / "robot.toml")
    prior = load_robot(PAPER_ROBOT)
    assert robot.energy.motor_efficiency != prior.energy.motor_efficiency
    assert robot.energy.mass_kg == prior.energy.mass_kg
    assert robot.planner == prior.planner
    table = robot.calibration
    index = pd.read_parquet(campaign.training[2] / "runs.parquet")
    assert sorted(table["runs"]) == sorted(index["run_id"])
    for row in index.itertuples():
        source = table["sources"][row.run_id]
        assert source["sha256"] == row.content_sha256
        assert source["used_for"] == ["energy", "limits"]
    assert table["agpipe_version"]
    assert table["date"].endswith("+00:00")
    eta = table["parameters"]["motor_efficiency"]
    assert eta["status"] == "fitted"
    assert eta["ci_low"] < eta["value"] == robot.energy.motor_efficiency < eta["ci_high"]
    assert table["parameters"]["drag_coefficient"]["status"] == "prior"
    assert table["limits"]["max_pitch_deg"]["value"] == robot.limits.max_pitch_deg
    with (calibrated / "robot.toml").open("rb") as fh:
        raw = tomllib.load(fh)
    numbers = [
        v for section in ("energy", "limits") for v in raw[section].values() if isinstance(v, float)
    ]
    assert numbers and all(math.isfinite(v) for v in numbers)


def test_report_has_every_table_and_the_plots(calibrated: Path) -> None:
    text = (calibrated / "report" / "report.md").read_text()
    for heading in (
        "## Runs",
        "## Energy model parameters",
        "## Fit quality per regime",
        "## Leave-one-run-out energy check",
        "## M-index limits",
    ):
        assert heading in text
    assert "| motor_efficiency | 0.58 | 0.52" in text
    assert "| forward |" in text and "| climb |" in text and "| drive_uphill |" in text
    pngs = sorted(p.name for p in (calibrated / "report").glob("*.png"))
    assert pngs == ["power_a2.png", "power_b2.png", "scatter_a2.png", "scatter_b2.png"]
    for name in pngs:
        assert f"({name})" in text
        image = imread(calibrated / "report" / name)
        assert image.shape[0] > 100 and image.shape[1] > 100
    assert not list((calibrated / "report").glob(".*"))


def test_raw_bags_are_ingested_on_the_fly(campaign: SimulatedCampaign, tmp_path: Path) -> None:
    bags = sorted(campaign.training[3].parent.glob("*.bag"))
    out = tmp_path / "robot.toml"
    result = runner.invoke(
        app, ["calibrate", *map(str, bags), "--dem", str(campaign.dem), "--out", str(out), "-q"]
    )
    assert result.exit_code == 0, result.output
    robot = load_robot(out)
    assert abs(robot.energy.motor_efficiency / 0.52 - 1) < 0.03
    assert sorted(robot.calibration["runs"]) == ["a3", "b3"]
