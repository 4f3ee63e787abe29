"""Logs that lack what calibration needs: each gives a clear message, never a bad robot file."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path
from typing import TypeVar

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from agpipe.calibration import (
    BatterySeries,
    CalibrationResult,
    ImuSeries,
    ModeSeries,
    PoseSeries,
    calibrate_runs,
)
from agpipe.cli.main import app
from agpipe.config import EnergyParams, RobotParams, robot_from_dict, robot_to_dict
from agpipe.errors import CalibrationError
from tests.calibration.conftest import PAPER_ROBOT
from tests.calibration.synthetic import Seg, synthetic_run

PRIOR = RobotParams(energy=EnergyParams(standby_mode="per_second", standby_energy_j=20.0))
TRUTH = dataclasses.replace(PRIOR.energy, motor_efficiency=0.5, friction_coefficient=0.08)
LEGS = (
    Seg("drive", 20.0, (1.0, 0.0, 0.0)),
    Seg("transition", 5.0, power_w=150.0),
    Seg("fly", 5.0, (0.0, 0.0, 2.0)),
    Seg("fly", 20.0, (2.0, 0.0, 0.0)),
    Seg("fly", 5.0, (0.0, 0.0, -2.0)),
    Seg("transition", 5.0, power_w=150.0),
    Seg("drive", 20.0, (0.0, 0.5, 0.0)),
)
runner = CliRunner()


def fit(*runs: object) -> CalibrationResult:
    return calibrate_runs(list(runs), PRIOR)  # type: ignore[arg-type]


def notes(result: CalibrationResult) -> str:
    return " | ".join(n for p in result.runs for n in p.notes)


def assert_valid_robot(result: CalibrationResult) -> None:
    """The robot round-trips through the TOML checks with every number finite."""
    again = robot_from_dict(robot_to_dict(result.robot))
    for section in (again.energy, again.limits):
        for value in dataclasses.asdict(section).values():
            assert not isinstance(value, float) or math.isfinite(value)


def test_the_synthetic_run_itself_calibrates() -> None:
    """Two driving speeds separate a standby power (per_second) from rolling friction."""
    result = fit(synthetic_run(LEGS, TRUTH))
    assert result.energy.estimate("motor_efficiency").value == pytest.approx(0.5, rel=0.01)
    assert result.energy.estimate("friction_coefficient").value == pytest.approx(0.08, rel=0.02)
    standby = result.energy.estimate("standby_energy_j")
    assert standby.status == "fitted" and standby.value == pytest.approx(20.0, rel=0.05)
    assert result.energy.estimate("transform_energy_j").value == pytest.approx(750.0, rel=0.02)
    assert result.energy.estimate("transform_time_s").value == pytest.approx(5.0, rel=0.02)


def test_no_battery_stream_keeps_every_energy_parameter() -> None:
    run = dataclasses.replace(synthetic_run(LEGS, TRUTH), battery=None)
    result = fit(run)
    assert "no battery stream" in notes(result)
    for e in result.energy.estimates:
        assert e.status == "prior" and e.value == e.prior
        assert "no run has a measured power" in e.reason and "no battery stream" in e.reason
    assert result.robot.energy == PRIOR.energy
    assert_valid_robot(result)


def test_all_nan_current_without_soc_says_so() -> None:
    run = synthetic_run(LEGS, TRUTH)
    assert run.battery is not None
    nan = np.full_like(run.battery.t_s, np.nan)
    battery = dataclasses.replace(run.battery, current_a=nan, soc=nan)
    result = fit(dataclasses.replace(run, battery=battery))
    assert "current is NaN in every sample" in notes(result)
    assert "SOC does not resolve a power" in notes(result)
    assert all(e.status == "prior" for e in result.energy.estimates)


def test_a_single_battery_sample() -> None:
    run = synthetic_run(LEGS, TRUTH)
    assert run.battery is not None
    b = run.battery
    one = BatterySeries(b.t_s[:1], b.voltage_v[:1], b.current_a[:1], b.soc[:1])
    result = fit(dataclasses.replace(run, battery=one))
    assert "battery stream has 1 sample(s): at least 2 are needed" in notes(result)
    assert all(e.status == "prior" for e in result.energy.estimates)


def test_a_single_pose_sample() -> None:
    run = synthetic_run(LEGS, TRUTH)
    assert run.pose is not None
    pose = dataclasses.replace(
        run.pose,
        **{
            f.name: getattr(run.pose, f.name)[:1]
            for f in dataclasses.fields(run.pose)
            if f.name != "frame"
        },
    )
    result = fit(dataclasses.replace(run, pose=pose))
    assert "pose stream has 1 sample(s)" in notes(result)
    assert result.runs[0].used_for == ()


S = TypeVar("S", BatterySeries, PoseSeries, ImuSeries, ModeSeries)


def _shifted(series: S | None, after_s: float, jump_s: float) -> S:
    assert series is not None
    t = series.t_s
    return dataclasses.replace(series, t_s=np.where(t > after_s, t + jump_s, t))


def test_a_clock_jump_is_reported_and_not_bridged() -> None:
    run = synthetic_run(LEGS, TRUTH)
    jumped = dataclasses.replace(
        run,
        battery=_shifted(run.battery, 40.0, 3600.0),
        pose=_shifted(run.pose, 40.0, 3600.0),
        imu=_shifted(run.imu, 40.0, 3600.0),
        modes=_shifted(run.modes, 40.0, 3600.0),
    )
    result = fit(jumped)
    text = notes(result)
    assert re.search(
        r"pose: 1 gap\(s\) or clock jump\(s\) longer than 2 s \(largest 3600\.\d s", text
    )
    eta = result.energy.estimate("motor_efficiency")
    assert eta.status == "fitted" and eta.value == pytest.approx(0.5, rel=0.01)
    obs = result.runs[0].observations
    assert obs is not None
    inside_gap = (obs.t_s > 40.0) & (obs.t_s < 3640.0)
    assert not obs.used[inside_gap].any()


def test_power_and_pose_that_never_overlap() -> None:
    run = synthetic_run(LEGS, TRUTH)
    result = fit(dataclasses.replace(run, battery=_shifted(run.battery, -1.0, 1e5)))
    assert "do not overlap in time" in notes(result)
    assert all(e.status == "prior" for e in result.energy.estimates[:4])


def test_no_run_at_all_is_an_error() -> None:
    with pytest.raises(CalibrationError, match="no run"):
        calibrate_runs([], PRIOR)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    scale=st.sampled_from([0.0, 1e-6, 0.3, 1.0, 50.0, 1e6]),
    sign=st.sampled_from([1.0, -1.0]),
    noise=st.sampled_from([0.0, 5.0, 5000.0]),
    spikes=st.booleans(),
)
def test_never_a_robot_file_out_of_range(
    scale: float, sign: float, noise: float, spikes: bool
) -> None:
    run = synthetic_run(LEGS, TRUTH, power_noise_w=noise, seed=3)
    assert run.battery is not None
    current = run.battery.current_a * scale * sign
    if spikes:
        current = current.copy()
        current[::17] = np.inf
        current[5::23] = np.nan
    battery = dataclasses.replace(run.battery, current_a=current)
    result = fit(dataclasses.replace(run, battery=battery))
    assert_valid_robot(result)
    for e in result.energy.estimates:
        assert math.isfinite(e.value)


def test_prior_with_an_unknown_key_is_a_clear_error(tmp_path: Path) -> None:
    prior = tmp_path / "prior.toml"
    prior.write_text(PAPER_ROBOT.read_text().replace("[energy]\n", "[energy]\nmotor_eff = 0.5\n"))
    result = runner.invoke(
        app, ["calibrate", str(tmp_path), "--prior", str(prior), "--out", str(tmp_path / "o.toml")]
    )
    assert result.exit_code == 2
    assert "unknown key [energy] motor_eff" in result.output
    assert "Traceback" not in result.output
    assert not (tmp_path / "o.toml").exists()


def test_a_folder_without_logs_is_a_clear_error(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    result = runner.invoke(
        app, ["calibrate", str(tmp_path / "empty"), "--out", str(tmp_path / "o.toml")]
    )
    assert result.exit_code == 2
    assert "no robot logs found" in result.output
    assert not (tmp_path / "o.toml").exists()
