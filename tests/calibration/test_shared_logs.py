"""Calibration on the real logs of ../shared/data/logs (skipped when the folder is absent)."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from agpipe.calibration import CalibrationOptions, CalibrationOutput, calibrate_paths
from agpipe.config import load_robot
from tests.calibration.conftest import PAPER_ROBOT, PX4_PRIOR

PRIORS = {
    "px4_quad_flight_9s.ulg": PX4_PRIOR,
    "px4_bench_small.ulg": PX4_PRIOR,
    "px4_sitl_takeoff_land.ulg": PX4_PRIOR,
    "husky_outdoor_drive.bag": PAPER_ROBOT,
}


@pytest.fixture(scope="module")
def outputs(
    shared_data: Path, tmp_path_factory: pytest.TempPathFactory
) -> dict[str, CalibrationOutput]:
    root = tmp_path_factory.mktemp("shared-calibration")
    out = {}
    for name, prior in PRIORS.items():
        folder = root / Path(name).stem
        out[name] = calibrate_paths(
            [shared_data / "logs" / name],
            folder / "robot.toml",
            prior=prior,
            report=folder / "report",
        )
    return out


def report(output: CalibrationOutput) -> str:
    assert output.report_path is not None
    return output.report_path.read_text()


def row(text: str, first_cell: str) -> list[str]:
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if cells and cells[0] == first_cell:
            return cells
    raise AssertionError(f"no table row {first_cell!r}")


def test_px4_flight_gives_an_efficiency_with_an_interval_and_r2(
    outputs: dict[str, CalibrationOutput],
) -> None:
    out = outputs["px4_quad_flight_9s.ulg"]
    eta = out.result.energy.estimate("motor_efficiency")
    assert math.isfinite(eta.estimate) and eta.n_samples >= 5
    assert math.isfinite(eta.ci_low) and math.isfinite(eta.ci_high)
    assert eta.ci_low <= eta.estimate <= eta.ci_high
    text = report(out)
    cells = row(text, "motor_efficiency")
    assert re.fullmatch(r"\[[\d.e+-]+, [\d.e+-]+\]", cells[3])
    hover = row(text, "hover")
    assert math.isfinite(float(hover[2])) and int(hover[1]) == eta.n_samples
    # Its "flight" segments draw far less than the ideal hover power of any F450: the estimate
    # runs to the bound, so the robot file keeps the prior and the report says why.
    assert "ideal induced (hover) power" in text
    prior = load_robot(PX4_PRIOR)
    robot = load_robot(out.robot_path)
    assert eta.status == "prior" and "bound" in eta.reason
    assert robot.energy.motor_efficiency == prior.energy.motor_efficiency
    assert robot.energy.mass_kg == prior.energy.mass_kg == 1.4
    assert (out.report_path.parent / "power_px4_quad_flight_9s.png").is_file()  # type: ignore[union-attr]


def test_husky_gives_pitch_and_roll_from_its_imu_and_keeps_the_energy_prior(
    outputs: dict[str, CalibrationOutput], shared_data: Path, tmp_path: Path
) -> None:
    out = outputs["husky_outdoor_drive.bag"]
    limits = out.result.limits
    for key in ("max_pitch_deg", "max_roll_deg"):
        e = limits.estimate(key)
        assert e.status == "fitted" and e.source == "IMU orientation"
        assert 0.5 < e.value < 10.0 and e.n_samples > 1000 and e.percentile == 99.0
    for estimate in out.result.energy.estimates:
        assert estimate.status == "prior" and "no battery stream" in estimate.reason
    robot, prior = load_robot(out.robot_path), load_robot(PAPER_ROBOT)
    assert robot.energy == prior.energy
    text = report(out)
    assert "no battery stream" in text
    # The IMU of this bag is mounted rotated (robot_localization's test launch file: +90 deg
    # about x, then -90 deg about z); calibration levels it and finds the forward axis at 90 deg.
    notes = " ".join(out.result.runs[0].notes)
    assert "mounted rotated" in notes and "forward axis is 90 deg" in notes
    mounted = calibrate_paths(
        [shared_data / "logs" / "husky_outdoor_drive.bag"],
        tmp_path / "r.toml",
        options=CalibrationOptions(imu_mount_rpy_deg=(90.0, 0.0, -90.0)),
    )
    for key in ("max_pitch_deg", "max_roll_deg"):
        given = mounted.result.limits.estimate(key).value
        assert abs(given - limits.estimate(key).value) < 2.0


def test_bench_and_sitl_logs_say_why_nothing_is_learned(
    outputs: dict[str, CalibrationOutput],
) -> None:
    prior = load_robot(PX4_PRIOR)
    for name in ("px4_bench_small.ulg", "px4_sitl_takeoff_land.ulg"):
        out = outputs[name]
        assert load_robot(out.robot_path).energy == prior.energy
        assert all(e.status == "prior" and e.reason for e in out.result.energy.estimates)
    sitl = report(outputs["px4_sitl_takeoff_land.ulg"])
    assert "PX4 SITL log: its battery is PX4's simulated one" in sitl
    bench = outputs["px4_bench_small.ulg"].result
    assert "usable flight observations" in bench.energy.estimate("motor_efficiency").reason
    assert any("cannot have been carrying the robot's weight" in n for n in bench.notes)
