"""A constant 50 W standby and a 1 Hz std_msgs/String mode topic, calibrated with no flags (the
paper's per-step prior, no --dem, no --drive-step): the structure chosen is a constant standby
power, and friction, standby and the transform energy are recovered."""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader

from agpipe.calibration import CalibrationOutput, calibrate_paths
from agpipe.config import RobotParams
from agpipe.simulate import SensorRates
from tests.calibration.simulated import PATH_A, PATH_B, simulate_and_ingest, write_dem


@pytest.fixture(scope="module")
def calibrated(
    tmp_path_factory: pytest.TempPathFactory, true_robot: RobotParams
) -> tuple[CalibrationOutput, RobotParams, Path]:
    root = tmp_path_factory.mktemp("standby-1hz")
    energy = dataclasses.replace(
        true_robot.energy, standby_mode="per_second", standby_energy_j=50.0
    )
    fast = dataclasses.replace(true_robot, energy=energy)
    # Two driving speeds: a constant standby and friction * speed are told apart only so.
    slow = dataclasses.replace(fast, energy=dataclasses.replace(energy, v_drive_mps=0.5))
    dem = write_dem(root / "plane.tif")
    folder, _ = simulate_and_ingest(
        [("fast", PATH_A, 1), ("slow", PATH_B, 2)],
        [fast, slow],
        dem,
        root,
        SensorRates(mode_hz=1.0),
    )
    out = calibrate_paths([folder], root / "robot.toml")
    return out, fast, root / "fast.bag"


def test_the_mode_topic_repeats_at_1hz(
    calibrated: tuple[CalibrationOutput, RobotParams, Path],
) -> None:
    _, _, bag = calibrated
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == "/mode"]
        stamps = [t for _, t, _ in reader.messages(connections=conns)]
    assert conns[0].msgtype == "std_msgs/msg/String"
    assert len(stamps) > 60
    gaps = {round((b - a) / 1e9, 6) for a, b in itertools.pairwise(stamps[1:])}
    assert gaps == {1.0}


def test_constant_standby_friction_and_transform_energy_are_recovered(
    calibrated: tuple[CalibrationOutput, RobotParams, Path],
) -> None:
    out, truth, _ = calibrated
    result = out.result
    assert result.structure is not None
    assert "drive: constant standby power (per_second)" in result.structure.summary
    assert result.robot.energy.standby_mode == "per_second"
    mu = result.energy.estimate("friction_coefficient")
    standby = result.energy.estimate("standby_energy_j")
    transform = result.energy.estimate("transform_energy_j")
    for e in (mu, standby, transform):
        assert e.status == "fitted", e
    assert abs(mu.value / truth.energy.friction_coefficient - 1.0) <= 0.05
    assert abs(standby.value / 50.0 - 1.0) <= 0.10
    assert abs(transform.value / truth.energy.transform_energy_j - 1.0) <= 0.10
    # Two runs, two transitions each: 4 episodes, not one per 1 Hz message.
    assert transform.n_samples == 4
