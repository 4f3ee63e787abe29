"""Calibration on the real logs of ../shared/data/logs (skipped when the folder is absent)."""

from __future__ import annotations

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


def test_zero_power_flight_is_excluded_with_its_reason(
    outputs: dict[str, CalibrationOutput],
) -> None:
    """The 9 s log's "flights" are two short land-detector spans with the motors near idle
    (median 0 W): screened out for energy, with the reason, and the prior kept."""
    out = outputs["px4_quad_flight_9s.ulg"]
    run = out.result.runs[0]
    assert run.screen is not None and not run.screen.used_for_energy
    assert "energy" not in run.used_for and run.screen.reason
    assert "1 excluded" in out.result.screen_summary
    eta = out.result.energy.estimate("motor_efficiency")
    assert eta.status == "prior"
    prior = load_robot(PX4_PRIOR)
    robot = load_robot(out.robot_path)
    assert robot.energy.motor_efficiency == prior.energy.motor_efficiency
    assert run.screen.reason in report(out)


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
    assert bench.runs[0].screen is not None
    assert bench.runs[0].screen.reason.startswith("bench log")
    assert "bench log" in bench.energy.estimate("motor_efficiency").reason
