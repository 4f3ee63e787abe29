"""Airborne without a mode topic (issue 19 part 4): from the height above the take-off point,
the vertical speed and the IMU, never from battery power; checked on generated motion and on
the real flights with their own land state hidden."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pytest

from agpipe.logs import LogFormat, RunRecord, discover_logs, ingest_log, read_run
from agpipe.logs.modes import ModeInference, mode_from_motion, still_rotors
from agpipe.logs.profiles import detect_profile, with_slots

RATE_NS = 100_000_000  # 10 Hz


def _imu(seconds: float, spread: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """An IMU at 100 Hz whose acceleration magnitude varies by ``spread`` (m/s2 std)."""
    t = np.arange(int(seconds * 100), dtype=np.int64) * 10_000_000
    return t, 9.81 + np.random.default_rng(seed).normal(0.0, spread, t.size)


def test_barometer_drift_with_still_rotors_is_no_flight() -> None:
    """The height rises 1.5 m in 3 s with the rotors still (the battery drew 0 W there): the
    height-only rule called it a flight; the IMU says the robot is on the ground."""
    t = np.arange(300, dtype=np.int64) * RATE_NS  # 30 s
    z = np.interp(t / 1e9, [0, 10, 13, 30], [0.0, 0.0, 1.5, 1.5])
    nan = np.full(t.size, np.nan)
    params = ModeInference()
    imu_t, accel = _imu(30.0, spread=0.01)  # motors off: a few mm/s2 of sensor noise
    still, note = still_rotors(t, imu_t, accel, params)
    assert still.all() and "IMU still below 0.1 m/s2" in note
    trace = mode_from_motion(t, z, nan, still, params, note)
    assert trace.modes == ("drive",) and "never airborne" in trace.note
    # the same height with the rotors spinning (1 m/s2 of vibration) is a flight
    imu_t, accel = _imu(30.0, spread=1.0)
    spinning, note = still_rotors(t, imu_t, accel, params)
    assert not spinning.any()
    assert mode_from_motion(t, z, nan, spinning, params, note).modes == ("drive", "fly")


def test_take_off_point_follows_the_ground_and_short_hops_are_dropped() -> None:
    """On the ground the height drifts 2 m with the rotors still; the flight is measured from
    where the rotors last stood still, with lift-off and touchdown from the vertical speed."""
    t = np.arange(600, dtype=np.int64) * RATE_NS  # 60 s
    s = t / 1e9
    z = np.interp(s, [0, 20, 25, 30, 40, 45, 60], [0.0, -2.0, -2.0, 8.0, 8.0, -2.0, -2.0])
    vz = np.gradient(z, s)
    still = s < 24.0  # the rotors start at 24 s and stop at 50 s
    still |= s > 50.0
    trace = mode_from_motion(t, z, vz, still, ModeInference())
    assert trace.modes == ("drive", "fly", "drive")
    assert list(trace.t_ns / 1e9) == pytest.approx([0.0, 25.0, 45.0], abs=0.15)
    # a 1.5 s hop above 1 m (a vehicle lifted by hand) is not a flight
    hop = np.interp(s, [0, 10, 10.3, 11.2, 11.5, 60], [0, 0, 1.5, 1.5, 0, 0])
    quiet = np.zeros(t.size, dtype=bool)
    assert mode_from_motion(t, hop, np.gradient(hop, s), quiet, ModeInference()).modes == ("drive",)


def _hidden(path: Path, out: Path) -> tuple[RunRecord, RunRecord, Path]:
    """The log ingested with its profile, and again with every mode slot left out."""
    (log,) = discover_logs([path]).logs
    profile = detect_profile(log.format, [])
    hidden = with_slots(profile, [s for s in profile.slots if s.stream != "mode"])
    own = ingest_log(log, out / "own")
    motion = ingest_log(log, out / "hidden", hidden)
    return own, motion, out


def _flying(mode: object, grid: np.ndarray) -> np.ndarray:
    t, modes = mode["t_ns"].to_numpy(), mode["mode"].to_numpy()  # type: ignore[index]
    idx = np.searchsorted(t, grid, side="right") - 1
    return np.where(idx >= 0, modes[np.clip(idx, 0, None)] == "fly", False)


@pytest.mark.parametrize(
    ("name", "agree"),
    [
        ("arducopter_4s_flight_243s.bin", 0.99),
        ("px4_x500_4s_mission_89s.ulg", 0.98),
        ("px4_quad_8s_flight_86s.ulg", 0.94),
    ],
)
def test_real_flights_with_the_land_state_hidden(
    shared_data: Path, name: str, agree: float
) -> None:
    with tempfile.TemporaryDirectory(prefix="agpipe-airborne-") as tmp:
        own, motion, out = _hidden(shared_data / "logs" / name, Path(tmp))
        assert motion.mode_inferred and any("inferred from the motion" in n for n in motion.notes)
        grid = np.arange(own.start_ns, own.end_ns, RATE_NS)
        a = _flying(read_run(out / "own", own.run_id)["mode"], grid)
        b = _flying(read_run(out / "hidden", motion.run_id)["mode"], grid)
        assert np.mean(a == b) >= agree


def test_a_land_detector_flight_that_never_left_the_ground_is_ground_time(
    shared_data: Path, tmp_path: Path
) -> None:
    """px4_quad_flight_9s.ulg: its land detector says airborne twice (1.9-3.6 s, 5.2-6.2 s)
    while the height never rose 0.1 m and the battery drew 0 W most of that time: those were
    the "3 s flight at 0 W" calibration predicted 440 W for."""
    (log,) = discover_logs([shared_data / "logs" / "px4_quad_flight_9s.ulg"]).logs
    assert log.format is LogFormat.ULOG
    run = ingest_log(log, tmp_path)
    assert list(read_run(tmp_path, run.run_id)["mode"]["mode"]) == ["drive"]
    (note,) = [n for n in run.notes if "taken as ground time" in n]
    assert "2 flight(s) of vehicle_land_detected" in note and "1.9 s to 3.6 s" in note
