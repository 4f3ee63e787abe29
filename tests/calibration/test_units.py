"""The pure parts of calibration on hand-made arrays: the power model against the planner's
energy model, time series helpers, regimes, IMU mounting, and the limit statistics."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from agpipe.calibration import (
    CalibrationOptions,
    DriveTrack,
    ImuSeries,
    ModeSeries,
    PoseSeries,
    PowerObservations,
    SwitchPlace,
    fit_limits,
    fly_power_w,
    predicted_power_w,
)
from agpipe.calibration.features.attitude import body_attitude
from agpipe.calibration.features.motion import motion_features
from agpipe.calibration.features.timeseries import interp_in_pieces, piece_ids, window_mean
from agpipe.calibration.records import REGIMES
from agpipe.config import EnergyParams, LimitParams
from agpipe.energy.model import drive_edge_energy, fly_edge_energy

OPTIONS = CalibrationOptions()


def drive_observations(speed: float, course: float, vz: float) -> PowerObservations:
    one = np.ones(1)
    hspeed = math.sqrt(speed**2 - vz**2)
    factor = max(abs(math.cos(course)), abs(math.sin(course)))
    return PowerObservations(
        "r",
        "V*I",
        one * 0,
        one,
        one * 0,
        one * speed,
        one * hspeed,
        one * vz,
        one * speed**3,
        one * factor,
        np.zeros(1, np.int64),
        np.zeros(1, np.int64),
        np.ones(1, bool),
        one * np.nan,
    )


@pytest.mark.parametrize("dh", [0.0, 0.8, 3.0])
def test_flight_power_times_time_is_the_planner_energy(dh: float) -> None:
    p = EnergyParams()
    length = math.hypot(12.0, dh)
    t = length / p.v_fly_mps
    power = fly_power_w(p, np.array([p.v_fly_mps**3]), np.array([dh / t]))
    assert float(power[0]) * t == pytest.approx(float(fly_edge_energy(p, length, dh)), rel=1e-9)


@pytest.mark.parametrize(
    ("diagonal", "dh"), [(False, 0.0), (True, 0.0), (False, 1.5), (True, -1.0)]
)
def test_per_step_standby_power_times_time_is_the_planner_energy(diagonal: bool, dh: float) -> None:
    """A drive edge of one grid step (axis) or sqrt(2) steps (diagonal) at v_drive."""
    p = EnergyParams(standby_mode="per_step", standby_energy_j=100.0)
    step = 10.0
    lxy = step * (math.sqrt(2.0) if diagonal else 1.0)
    length = math.hypot(lxy, dh)
    t = length / p.v_drive_mps
    obs = drive_observations(p.v_drive_mps, math.pi / 4 if diagonal else 0.0, dh / t)
    power = float(predicted_power_w(p, obs, step_m=step)[0])
    assert power * t == pytest.approx(float(drive_edge_energy(p, length, dh)), rel=1e-9)
    assert math.isnan(float(predicted_power_w(p, obs, step_m=None)[0]))


def test_interpolation_and_windows_stop_at_gaps() -> None:
    t = np.array([0.0, 1.0, 2.0, 10.0, 11.0])
    v = np.array([0.0, 1.0, 2.0, 10.0, 11.0])
    out = interp_in_pieces(t, v, np.array([0.5, 5.0, 10.5, 12.0]), max_gap_s=2.0)
    assert out[0] == 0.5 and math.isnan(out[1]) and out[2] == 10.5 and math.isnan(out[3])
    pieces = piece_ids(t, 2.0)
    assert pieces.tolist() == [0, 0, 0, 1, 1]
    mean = window_mean(t, v, np.array([2.0, 10.0]), 100.0, pieces)
    assert mean.tolist() == [1.0, 10.5]


def test_regimes_follow_mode_and_velocity() -> None:
    t = np.arange(0.0, 40.0, 0.1)
    vx = np.select([t < 10, t < 20, t < 30], [1.0, 0.0, 2.0], 0.0)
    vz = np.select([t < 10, t < 20, t < 30], [0.2, 0.0, 0.0], -1.0)
    nan = np.full(t.size, np.nan)
    pose = PoseSeries(
        t, np.cumsum(vx) * 0.1, nan * 0 + 0.0, np.cumsum(vz) * 0.1, vx, vx * 0, vz, nan, nan, nan
    )
    modes = ModeSeries(np.array([0.0, 20.0]), np.array([0, 1], np.int64))
    m = motion_features(pose, modes, OPTIONS)

    def at(s: float) -> str:
        return REGIMES[int(m.regime[int(s * 10)])]

    assert at(5) == "drive_uphill" and at(15) == "idle" and at(25) == "forward"
    assert at(35) == "descent"
    assert m.mode_change_s.tolist() == [20.0]


def imu_from_body(roll: float, pitch: float, mount: Rotation, n: int = 200) -> ImuSeries:
    t = np.arange(n, dtype=np.float64) * 0.01
    yaw = np.linspace(0.0, 0.5, n)
    body = Rotation.from_euler("ZYX", np.column_stack([yaw, np.full(n, pitch), np.full(n, roll)]))
    sensor = np.asarray((body * mount).as_euler("ZYX"), np.float64)
    nan = np.full(n, np.nan)
    return ImuSeries(t, sensor[:, 2], sensor[:, 1], sensor[:, 0], nan, nan, nan, nan, "imu")


def test_a_given_imu_mounting_is_undone() -> None:
    roll, pitch = math.radians(4.0), math.radians(-7.0)
    mount = Rotation.from_euler("ZYX", [-90.0, 0.0, 90.0], degrees=True)
    imu = imu_from_body(roll, pitch, mount)
    options = CalibrationOptions(imu_mount_rpy_deg=(90.0, 0.0, -90.0))
    attitude = body_attitude(imu, None, None, options)
    assert attitude is not None
    assert np.allclose(attitude.roll_rad, roll, atol=1e-9)
    assert np.allclose(attitude.pitch_rad, pitch, atol=1e-9)
    level = body_attitude(imu_from_body(roll, pitch, Rotation.identity()), None, None, OPTIONS)
    assert level is not None and level.notes == ()
    assert np.allclose(level.pitch_rad, pitch, atol=1e-9)


def test_a_rotated_imu_is_levelled_automatically() -> None:
    mount = Rotation.from_euler("ZYX", [0.0, 0.0, 90.0], degrees=True)
    attitude = body_attitude(imu_from_body(0.0, 0.0, mount), None, None, OPTIONS)
    assert attitude is not None
    assert "mounted rotated" in attitude.notes[0]
    assert np.allclose(attitude.roll_rad, 0.0, atol=1e-9)
    assert np.allclose(attitude.pitch_rad, 0.0, atol=1e-9)


def track(pitch_deg: np.ndarray, heading: np.ndarray, rate_hz: float = 10.0) -> DriveTrack:
    n = pitch_deg.size
    t = np.arange(n) / rate_hz
    nan = np.full(n, np.nan)
    return DriveTrack(
        "r",
        t,
        np.ones(n, bool),
        np.ones(n),
        heading,
        np.zeros(n),
        np.radians(pitch_deg),
        nan,
        nan,
        np.zeros(n, np.int64),
        "IMU orientation",
    )


def test_limits_are_sustained_percentiles_not_spikes() -> None:
    pitch = np.full(400, 10.0)
    pitch[200:202] = 30.0  # a 0.2 s bump
    heading = np.zeros(400)
    heading[200:] = math.radians(45.0)  # one 45 degree corner
    places = [
        SwitchPlace("r", "takeoff", 0.5, 3.0),
        SwitchPlace("r", "landing", 1.0, 6.5),
        SwitchPlace("r", "takeoff", 1.5, 4.0),
    ]
    fit = fit_limits([track(pitch, heading)], places, LimitParams(), OPTIONS, step_m=5.0)
    assert fit.limits.max_pitch_deg == pytest.approx(10.0, abs=0.01)
    assert fit.estimate("max_pitch_deg").maximum == pytest.approx(10.0, abs=0.01)
    assert fit.limits.max_roll_deg == LimitParams().max_roll_deg  # only level roll: prior
    assert "nothing to learn" in fit.estimate("max_roll_deg").reason
    assert fit.limits.max_turn_deg == pytest.approx(45.0, abs=0.5)
    assert fit.limits.landing_max_slope_deg == 6.5
    # The steepest of too few landings says little: the prior stays, and the reason says why.
    few = fit_limits([track(pitch, heading)], places[1:], LimitParams(), OPTIONS, step_m=5.0)
    assert few.limits.landing_max_slope_deg == LimitParams().landing_max_slope_deg
    assert "only 2 take-off/landing places" in few.estimate("landing_max_slope_deg").reason
    no_step = fit_limits([track(pitch, heading)], [], LimitParams(), OPTIONS)
    assert no_step.estimate("max_turn_deg").status == "prior"
    assert no_step.estimate("landing_max_slope_deg").status == "prior"


def test_percentile_is_honoured() -> None:
    pitch = np.concatenate([np.full(900, 5.0), np.full(100, 12.0)])
    heading = np.zeros(pitch.size)
    options = dataclasses.replace(OPTIONS, limit_percentile=50.0)
    fit = fit_limits([track(pitch, heading)], [], LimitParams(), options)
    assert fit.limits.max_pitch_deg == pytest.approx(5.0, abs=0.01)
    assert fit.estimate("max_pitch_deg").percentile == 50.0
    fit99 = fit_limits([track(pitch, heading)], [], LimitParams(), OPTIONS)
    assert fit99.limits.max_pitch_deg == pytest.approx(12.0, abs=0.01)
