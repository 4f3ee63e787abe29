"""Held-out 90 % intervals and the robot file's ``[uncertainty]`` from held-out residuals."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from agpipe.calibration import calibrate_runs, load_ingested
from agpipe.calibration.report.results_json import write_calibration_json
from agpipe.calibration.validate.spread import heldout_spread, log_error, training_spread
from agpipe.config import load_robot, save_robot
from agpipe.energy.uncertainty import energy_interval
from tests.calibration.conftest import PAPER_ROBOT, SimulatedCampaign


def test_training_spread_is_a_regression_prediction_interval() -> None:
    # Fly errors of 8 runs, 2 parameters spent: s^2 = sum(e^2) / 6, scale s * sqrt(1 + 2/8),
    # Student-t with 6 dof; the 95 % quantile of the log factor is that scale times t_0.95(6).
    e = [0.1, -0.05, 0.02, -0.12, 0.07, 0.0, -0.03, 0.04]
    unc = training_spread(e, [], 2, 0, "test")
    assert unc is not None and unc.dof == 6 and unc.drive_log_sigma == 0.0
    scale = math.sqrt(sum(x * x for x in e) / 6) * math.sqrt(1 + 2 / 8)
    lo, mid, hi = energy_interval(1000.0, 0.0, unc)
    assert mid == pytest.approx(1000.0)
    assert math.log(hi / 1000.0) == pytest.approx(scale * stats.t.ppf(0.95, 6), rel=1e-9)
    assert math.log(lo / 1000.0) == pytest.approx(-scale * stats.t.ppf(0.95, 6), rel=1e-9)
    # Too few runs for the parameters spent: no interval rather than a made-up one.
    assert training_spread(e[:4], [], 2, 0, "test") is None
    assert training_spread(e, [0.1, 0.2], 0, 1, "test") is None


def test_heldout_spread_and_log_errors() -> None:
    assert log_error(110.0, 100.0) == pytest.approx(math.log(1.1))
    assert log_error(0.0, 100.0) is None and log_error(100.0, math.nan) is None
    unc = heldout_spread([0.1, -0.1, 0.2, -0.2], [], "held out")
    assert unc is not None and unc.dof == 4 and unc.runs == 4
    assert unc.fly_log_sigma == pytest.approx(math.sqrt(0.025) * math.sqrt(2.0))
    assert heldout_spread([0.1, 0.2], [], "x") is None
    assert heldout_spread([], [], "x") is None


def test_calibration_writes_intervals_and_uncertainty(
    campaign: SimulatedCampaign, tmp_path: Path
) -> None:
    runs = [r for seed in sorted(campaign.training) for r in load_ingested(campaign.training[seed])]
    held = load_ingested(campaign.held_out)
    result = calibrate_runs(runs, load_robot(PAPER_ROBOT), holdout=held)
    checks = [c for c in result.validation if c.role == "fit"]
    assert len(checks) == 6
    for c in (*checks, *(c for c in result.validation if c.role == "holdout")):
        assert c.held_out_p05_j < c.held_out_j < c.held_out_p95_j, c
        assert c.inside_interval is not None
    unc = result.uncertainty
    assert unc is not None and unc.runs == 6 and unc.dof == 6
    fly = [math.log(c.measured_fly_j / c.held_out_fly_j) for c in checks]
    assert unc.fly_log_sigma == pytest.approx(
        math.sqrt(np.mean(np.square(fly))) * math.sqrt(6 / 4), rel=1e-12
    )
    # The robot file carries it, read back by the config loader.
    path = save_robot(result.robot, tmp_path / "robot.toml")
    assert load_robot(path).uncertainty == unc
    doc = json.loads(write_calibration_json(result, tmp_path).read_text())
    assert doc["schema_version"] == 2 and doc["uncertainty"]["runs"] == 6
    for run in doc["runs"]:
        assert run["energy_heldout_p05_j"] < run["energy_heldout_j"] < run["energy_heldout_p95_j"]
