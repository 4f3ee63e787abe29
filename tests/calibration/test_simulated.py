"""Calibration recovers the true robot from runs simulated with it (noise, three seeds)."""

from __future__ import annotations

import math

import numpy as np
import pyarrow.parquet as pq
import pytest

from agpipe.calibration import CalibrationOptions, CalibrationResult, calibrate_runs, load_ingested
from agpipe.config import RobotParams, load_robot
from agpipe.energy.model import drive_edge_energy, fly_edge_energy
from agpipe.terrain import load_dem
from tests.calibration.conftest import PAPER_ROBOT, SEEDS, SimulatedCampaign
from tests.calibration.simulated import GX, GY, PATH_A, PATH_B, PATH_C, drive_truth, waypoints


def calibrate(campaign: SimulatedCampaign, seed: int, **options: object) -> CalibrationResult:
    runs = load_ingested(campaign.training[seed])
    return calibrate_runs(
        runs,
        load_robot(PAPER_ROBOT),
        CalibrationOptions(**options),  # type: ignore[arg-type]
        terrain=load_dem(campaign.dem),
    )


@pytest.fixture(scope="module")
def fits(campaign: SimulatedCampaign) -> dict[int, CalibrationResult]:
    return {seed: calibrate(campaign, seed) for seed in SEEDS}


@pytest.mark.parametrize("seed", SEEDS)
def test_motor_efficiency_and_friction_are_recovered(
    fits: dict[int, CalibrationResult], true_robot: RobotParams, seed: int
) -> None:
    result = fits[seed]
    prior, truth = result.prior.energy, true_robot.energy
    # The prior is far enough from the truth for the test to mean something.
    assert abs(prior.motor_efficiency / truth.motor_efficiency - 1) > 0.1
    assert abs(prior.friction_coefficient / truth.friction_coefficient - 1) > 0.15
    eta = result.energy.estimate("motor_efficiency")
    mu = result.energy.estimate("friction_coefficient")
    assert eta.status == "fitted" and mu.status == "fitted"
    assert abs(eta.value / truth.motor_efficiency - 1) < 0.03
    assert abs(mu.value / truth.friction_coefficient - 1) < 0.05
    assert result.robot.energy.motor_efficiency == eta.value
    assert result.robot.energy.friction_coefficient == mu.value
    for e in (eta, mu):
        assert e.ci_low < e.value < e.ci_high and e.n_samples > 100
    # Constant flight speed cannot separate drag from hover power: drag stays at its prior,
    # and says so.
    drag = result.energy.estimate("drag_coefficient")
    assert drag.status == "prior" and drag.value == prior.drag_coefficient
    assert "not identifiable" in drag.reason
    transform = result.energy.estimate("transform_energy_j")
    assert transform.status == "fitted" and transform.n_samples == 4
    assert abs(transform.value / truth.transform_energy_j - 1) < 0.05


@pytest.mark.parametrize("seed", SEEDS)
def test_m_index_limits_match_what_the_robot_drove(
    fits: dict[int, CalibrationResult], seed: int
) -> None:
    truth = drive_truth([PATH_A, PATH_B])
    limits = fits[seed].robot.limits
    assert abs(limits.max_pitch_deg - truth.max_pitch_deg) < 2.0
    assert abs(limits.max_roll_deg - truth.max_roll_deg) < 2.0
    assert abs(limits.max_turn_deg - truth.max_turn_deg) < 2.0
    plane_slope = math.degrees(math.atan(math.hypot(GX, GY)))
    assert abs(limits.landing_max_slope_deg - plane_slope) < 2.0
    estimates = fits[seed].limits
    assert estimates.estimate("max_pitch_deg").source == "DEM under the track"
    body = estimates.estimate("max_pitch_deg (body attitude)")
    assert body.source == "IMU orientation"
    assert abs(body.observed - truth.max_pitch_deg) < 2.0
    assert estimates.estimate("landing_max_slope_deg").n_samples == 4


def planner_energy_j(robot: RobotParams, legs: object) -> float:
    """The planner's energy model of a path (edge energies plus a transform per switch)."""
    df = waypoints(legs)  # type: ignore[arg-type]
    xyz = df[["x", "y", "z"]].to_numpy()
    d = np.diff(xyz, axis=0)
    length, dh = np.linalg.norm(d, axis=1), d[:, 2]
    fly = (df["mode"] == "fly").to_numpy()[1:]
    p = robot.energy
    edges = np.where(fly, fly_edge_energy(p, length, dh), drive_edge_energy(p, length, dh))
    switches = int(np.count_nonzero(fly[1:] != fly[:-1]))
    return float(edges.sum() + switches * p.transform_energy_j)


def test_calibration_reduces_the_error_on_a_held_out_run(
    fits: dict[int, CalibrationResult], campaign: SimulatedCampaign
) -> None:
    battery = pq.read_table(next(campaign.held_out.glob("*/battery.parquet"))).to_pandas()
    t = battery["t_ns"].to_numpy() / 1e9
    measured = float(np.sum(battery["power_w"].to_numpy()[1:] * np.diff(t)))
    assert measured == pytest.approx(campaign.results["c"].energy_j, rel=1e-3)
    for result in fits.values():
        prior_error = planner_energy_j(result.prior, PATH_C) / measured - 1
        calibrated_error = planner_energy_j(result.robot, PATH_C) / measured - 1
        assert abs(prior_error) > 0.05
        assert abs(calibrated_error) < 0.2 * abs(prior_error)
        assert abs(calibrated_error) < 0.01


def test_leave_one_run_out_check_beats_the_prior(fits: dict[int, CalibrationResult]) -> None:
    for result in fits.values():
        assert len(result.validation) == 2
        for check in result.validation:
            assert math.isfinite(check.held_out_j)
            assert abs(check.held_out_error) < abs(check.prior_error) / 5


def test_power_from_the_soc_slope_when_no_current(
    campaign: SimulatedCampaign, true_robot: RobotParams
) -> None:
    import dataclasses

    runs = load_ingested(campaign.training[1])
    stripped = []
    for run in runs:
        assert run.battery is not None
        no_current = dataclasses.replace(
            run.battery, current_a=np.full_like(run.battery.t_s, np.nan)
        )
        stripped.append(dataclasses.replace(run, battery=no_current))
    result = calibrate_runs(stripped, load_robot(PAPER_ROBOT), terrain=load_dem(campaign.dem))
    assert all(
        p.observations is not None and p.observations.source == "SOC slope" for p in result.runs
    )
    assert any("SOC slope" in n for p in result.runs for n in p.notes)
    eta = result.energy.estimate("motor_efficiency")
    assert eta.status == "fitted"
    assert abs(eta.value / true_robot.energy.motor_efficiency - 1) < 0.03
    transform = result.energy.estimate("transform_energy_j")
    assert abs(transform.value / true_robot.energy.transform_energy_j - 1) < 0.02
