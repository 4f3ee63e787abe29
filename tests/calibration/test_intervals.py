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
    # Fly errors of 8 runs, 2 parameters and the bias spent: bias = mean(e),
    # s^2 = sum((e - bias)^2) / 5, scale s * sqrt(1 + 3/8), Student-t with 5 dof; the 95 %
    # quantile of the log factor is bias + scale * t_0.95(5).
    e = [0.1, -0.05, 0.02, -0.12, 0.07, 0.0, -0.03, 0.09]
    unc = training_spread(e, [], 2, 0, "test")
    assert unc is not None and unc.dof == 5 and unc.drive_log_sigma == 0.0
    bias = float(np.mean(e))
    assert unc.fly_log_bias == pytest.approx(bias)
    scale = math.sqrt(sum((x - bias) ** 2 for x in e) / 5) * math.sqrt(1 + 3 / 8)
    lo, mid, hi = energy_interval(1000.0, 0.0, unc)
    assert math.log(mid / 1000.0) == pytest.approx(bias, rel=1e-9)
    assert math.log(hi / 1000.0) == pytest.approx(bias + scale * stats.t.ppf(0.95, 5), rel=1e-9)
    assert math.log(lo / 1000.0) == pytest.approx(bias - scale * stats.t.ppf(0.95, 5), rel=1e-9)
    # Too few runs for the parameters spent: no interval rather than a made-up one.
    assert training_spread(e[:5], [], 2, 0, "test") is None
    assert training_spread(e, [0.1, 0.2, 0.3], 0, 1, "test") is None


def test_heldout_spread_and_log_errors() -> None:
    assert log_error(110.0, 100.0) == pytest.approx(math.log(1.1))
    assert log_error(0.0, 100.0) is None and log_error(100.0, math.nan) is None
    e = [0.1, -0.1, 0.2, -0.2, 0.05]
    unc = heldout_spread(e, [], "held out")
    assert unc is not None and unc.dof == 4 and unc.runs == 5
    sd = float(np.std(e, ddof=1)) * math.sqrt(1 + 1 / 5) * math.sqrt(4 / 2)
    assert unc.fly_log_bias == pytest.approx(0.01) and unc.fly_log_sigma == pytest.approx(sd)
    assert heldout_spread([0.1, 0.2, 0.3], [], "x") is None
    assert heldout_spread([], [], "x") is None


def test_calibration_writes_intervals_and_uncertainty(
    campaign: SimulatedCampaign, tmp_path: Path
) -> None:
    runs = [r for seed in sorted(campaign.training) for r in load_ingested(campaign.training[seed])]
    held = load_ingested(campaign.held_out)
    result = calibrate_runs(runs, load_robot(PAPER_ROBOT), holdout=held)
    checks = [c for c in result.validation if c.role == "fit"]
    assert len(checks) == 6
    # A fold of five training runs may have too few degrees of freedom for a spread (the bias
    # and the fitted parameters spend them): then no interval, the model's energy as the
    # prediction; else an interval around the model times exp(bias).
    assert any(c.inside_interval is None for c in checks)
    for c in checks:
        if c.inside_interval is None:
            assert math.isnan(c.held_out_p05_j) and math.isnan(c.held_out_p95_j)
            assert c.held_out_j == pytest.approx(c.held_out_fly_j + c.held_out_drive_j)
        else:
            assert c.held_out_p05_j < c.held_out_j < c.held_out_p95_j
    # The fold of all six has one, around the model times exp(bias).
    (held_check,) = (c for c in result.validation if c.role == "holdout")
    assert held_check.held_out_p05_j < held_check.held_out_j < held_check.held_out_p95_j
    assert held_check.inside_interval is not None
    unc = result.uncertainty
    assert unc is not None and unc.runs == 6 and unc.dof == 5
    fly = [math.log(c.measured_fly_j / c.held_out_fly_j) for c in checks]
    assert unc.fly_log_bias == pytest.approx(np.mean(fly), rel=1e-12)
    sd = float(np.std(fly, ddof=1)) * math.sqrt(1 + 1 / 6) * math.sqrt(5 / 3)
    assert unc.fly_log_sigma == pytest.approx(sd, rel=1e-12)
    # The robot file carries it, read back by the config loader.
    path = save_robot(result.robot, tmp_path / "robot.toml")
    assert load_robot(path).uncertainty == unc
    doc = json.loads(write_calibration_json(result, tmp_path).read_text())
    assert doc["schema_version"] == 2 and doc["uncertainty"]["runs"] == 6
    (held_run,) = (r for r in doc["runs"] if r["role"] == "holdout")
    assert held_run["energy_heldout_p05_j"] == held_check.held_out_p05_j
    assert held_run["energy_heldout_p95_j"] == held_check.held_out_p95_j
