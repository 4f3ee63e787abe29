"""The real logs in ../shared/data/logs: the Husky ROS1 bag (and its ROS2 conversions) and three
PX4 ULogs ingest with the streams they really have and report the ones they lack."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from agpipe.logs import RunRecord, ingest_paths, read_run

HUSKY_COUNTS = {"pose": 3952, "imu": 11865, "gnss": 989}


@pytest.fixture(scope="module")
def husky_runs(
    tmp_path_factory: pytest.TempPathFactory, husky_formats: dict[str, Path]
) -> tuple[Path, dict[str, RunRecord]]:
    out = tmp_path_factory.mktemp("husky_out")
    result = ingest_paths(list(husky_formats.values()), out)
    assert not result.failures
    return out, {str(r.format): r for r in result.runs}


@pytest.fixture(scope="module")
def ulog_runs(
    tmp_path_factory: pytest.TempPathFactory, shared_data: Path
) -> tuple[Path, dict[str, RunRecord]]:
    out = tmp_path_factory.mktemp("ulog_out")
    names = ("px4_quad_flight_9s.ulg", "px4_sitl_takeoff_land.ulg", "px4_bench_small.ulg")
    logs = [shared_data / "logs" / name for name in names]
    assert all(p.is_file() for p in logs)
    result = ingest_paths(logs, out)
    assert not result.failures
    return out, {r.run_id: r for r in result.runs}


def test_husky_streams_and_missing(husky_runs: tuple[Path, dict[str, RunRecord]]) -> None:
    out, runs = husky_runs
    run = runs["ros1"]
    assert run.profile == "ros"
    assert run.counts == {**HUSKY_COUNTS, "mode": 1}
    assert run.streams_missing == ("battery", "mode")
    assert run.topics["pose"] == ("/husky_velocity_controller/odom",)
    assert run.duration_s == pytest.approx(395.3, abs=0.1)
    assert not run.simulated and run.time_is_utc
    mode = read_run(out, run.run_id)["mode"]
    assert list(mode["mode"]) == ["drive"] and mode["inferred"].all()
    assert any("drive throughout" in n for n in run.notes)
    assert not (out / run.run_id / "battery.parquet").exists()


def test_husky_values_are_plausible(husky_runs: tuple[Path, dict[str, RunRecord]]) -> None:
    out, runs = husky_runs
    tables = read_run(out, runs["ros1"].run_id)
    gnss, pose, imu = tables["gnss"], tables["pose"], tables["imu"]
    # Clearpath's test drive near Boston (42.37 N, 71.15 W)
    assert gnss["lat_deg"].between(42.37, 42.38).all()
    assert gnss["lon_deg"].between(-71.15, -71.14).all()
    assert set(pose["frame"]) == {"odom"}
    # a ground robot: driving forward about 1 m/s, the world-frame speed is that of the twist
    speed = np.hypot(pose["vx_mps"], pose["vy_mps"])
    assert 0.5 < speed.median() < 1.5
    assert imu["az_mps2"].abs().max() < 30 and set(imu["frame"]) == {"imu_link"}
    # header stamps (the IMU's lag the log time by about 25 ms)
    assert runs["ros1"].time_sources["imu"] == "header stamps"


def test_husky_conversions_give_the_same_tables(
    husky_runs: tuple[Path, dict[str, RunRecord]],
) -> None:
    out, runs = husky_runs
    reference = read_run(out, runs["ros1"].run_id)
    for fmt in ("ros2-sqlite3", "ros2-mcap"):
        run = runs[fmt]
        assert run.counts == runs["ros1"].counts and run.streams_missing == ("battery", "mode")
        tables = read_run(out, run.run_id)
        for stream, frame in reference.items():
            pd.testing.assert_frame_equal(tables[stream], frame, check_exact=True, obj=fmt)


def test_px4_quad_flight(ulog_runs: tuple[Path, dict[str, RunRecord]]) -> None:
    out, runs = ulog_runs
    run = runs["px4_quad_flight_9s"]
    assert run.streams == ("battery", "pose", "imu", "gnss", "mode")
    assert run.streams_missing == ("mode",) and run.mode_inferred
    battery = read_run(out, run.run_id)["battery"]
    assert battery["voltage_v"].min() == pytest.approx(12.95, abs=0.01)
    assert battery["voltage_v"].max() == pytest.approx(14.31, abs=0.01)
    assert battery["current_a"].min() == pytest.approx(0.0, abs=1e-6)
    assert battery["current_a"].max() == pytest.approx(12.19, abs=0.01)
    assert run.time_is_utc and pd.Timestamp(run.start_ns).year == 2023
    mode = read_run(out, run.run_id)["mode"]
    # its land detector's two short "flights" never left the ground (tests/logs/test_airborne.py)
    assert list(mode["mode"]) == ["drive"]


def test_px4_sitl_current_not_measured(ulog_runs: tuple[Path, dict[str, RunRecord]]) -> None:
    out, runs = ulog_runs
    run = runs["px4_sitl_takeoff_land"]
    battery = read_run(out, run.run_id)["battery"]
    assert battery["current_a"].isna().all() and battery["power_w"].isna().all()
    assert battery["voltage_v"].between(15.7, 16.21).all()
    assert any("-1 (not measured) in all samples" in n for n in run.notes)
    assert run.simulated  # PX4_SITL hardware
    mode = read_run(out, run.run_id)["mode"]
    assert list(mode["mode"]) == ["drive", "fly", "drive"]  # take-off and landing
    flight_s = (mode["t_ns"].iloc[2] - mode["t_ns"].iloc[1]) / 1e9
    assert 5 < flight_s < 20


def test_px4_bench_log(ulog_runs: tuple[Path, dict[str, RunRecord]]) -> None:
    out, runs = ulog_runs
    run = runs["px4_bench_small"]
    battery = read_run(out, run.run_id)["battery"]
    assert battery["voltage_v"].between(23.3, 23.5).all()
    assert any("battery_status: 2 instances logged; used instance 0" in n for n in run.notes)
    assert any("dropped data" in w for w in run.warnings)
    assert not run.simulated


def test_ulog_topics_are_reported(ulog_runs: tuple[Path, dict[str, RunRecord]]) -> None:
    out, runs = ulog_runs
    for run in runs.values():
        assert run.topics["pose"] == ("vehicle_local_position", "vehicle_attitude")
        assert run.topics["mode"] == ("vehicle_land_detected",)
        assert set(run.time_sources.values()) == {"ULog timestamp (UTC via GPS time)"}
        assert (out / run.run_id / "gnss.parquet").exists()


def test_cut_short_ulog_keeps_what_was_logged(tmp_path: Path, shared_data: Path) -> None:
    raw = (shared_data / "logs" / "px4_quad_flight_9s.ulg").read_bytes()
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(raw[: len(raw) // 2])
    [run] = ingest_paths([cut], tmp_path / "out").runs
    assert {"battery", "pose", "imu"} <= set(run.streams)
    assert 0 < run.counts["imu"] < 1737 and run.duration_s < 9.2
