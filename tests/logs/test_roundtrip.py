"""A generated run written in every format ingests to the same tables, equal to the truth."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from agpipe.logs import LogFormat, detect_format, ingest_paths, read_run, read_runs
from agpipe.outputs.schema import check_table
from tests.logs.conftest import FORMATS, write_run
from tests.logs.synthetic import LATENCY_NS, Truth, px4_messages, px4_store, write_log


@pytest.fixture(scope="module")
def ingested(tmp_path_factory: pytest.TempPathFactory, synthetic_logs: dict[str, Path]) -> Path:
    out = tmp_path_factory.mktemp("ingested")
    result = ingest_paths(list(synthetic_logs.values()), out)
    assert not result.failures
    return out


def _run_id(out: Path, fmt: str) -> str:
    runs = read_runs(out)
    return str(runs.loc[runs["format"] == fmt, "run_id"].iloc[0])


def test_every_format_is_detected(synthetic_logs: dict[str, Path]) -> None:
    for fmt, path in synthetic_logs.items():
        assert detect_format(path) is LogFormat(fmt)


def test_every_written_file_matches_its_schema(ingested: Path) -> None:
    assert not check_table(pq.read_table(ingested / "runs.parquet"), "runs")
    for run_id in read_runs(ingested)["run_id"]:
        for path in (ingested / run_id).glob("*.parquet"):
            assert not check_table(pq.read_table(path), path.stem), path


def test_formats_give_identical_tables(ingested: Path) -> None:
    reference = read_run(ingested, _run_id(ingested, "ros1"))
    assert set(reference) == {"battery", "pose", "imu", "gnss", "mode"}
    for fmt in FORMATS[1:]:
        tables = read_run(ingested, _run_id(ingested, fmt))
        assert set(tables) == set(reference), fmt
        for stream, frame in reference.items():
            pd.testing.assert_frame_equal(tables[stream], frame, check_exact=True, obj=fmt)


def test_tables_hold_the_truth(ingested: Path, truth: Truth) -> None:
    tables = read_run(ingested, _run_id(ingested, "mcap"))
    battery, pose, imu, gnss, mode = (tables[s] for s in ("battery", "pose", "imu", "gnss", "mode"))
    # header stamps, not the 2 ms later log time
    np.testing.assert_array_equal(battery["t_ns"], truth.battery_t)
    np.testing.assert_array_equal(pose["t_ns"], truth.pose_t)
    # written negative while discharging (ROS convention); positive = discharging in the table
    np.testing.assert_allclose(battery["current_a"], truth.current_a, rtol=1e-6)
    np.testing.assert_allclose(battery["voltage_v"], truth.voltage_v, rtol=1e-6)
    np.testing.assert_allclose(battery["soc"], truth.soc, rtol=1e-6)
    np.testing.assert_allclose(battery["power_w"], battery["voltage_v"] * battery["current_a"])
    np.testing.assert_allclose(pose["z_m"], truth.z_m)
    np.testing.assert_allclose(pose["yaw_rad"], truth.yaw_rad, atol=1e-12)
    # twist (body frame, forward 1.5 m/s) rotated into the map frame by the yaw
    np.testing.assert_allclose(pose["vx_mps"], 1.5 * np.cos(truth.yaw_rad), atol=1e-12)
    np.testing.assert_allclose(pose["vy_mps"], 1.5 * np.sin(truth.yaw_rad), atol=1e-12)
    assert set(pose["frame"]) == {"map"}
    assert len(imu) == truth.imu_t.size
    np.testing.assert_allclose(imu["wz_radps"], truth.gyro_z)
    np.testing.assert_allclose(imu["az_mps2"], 9.81)
    np.testing.assert_allclose(gnss["lat_deg"], truth.lat_deg)
    assert list(mode["mode"]) == list(truth.modes)
    assert not mode["inferred"].any()


def test_run_index_describes_each_run(ingested: Path, truth: Truth) -> None:
    runs = read_runs(ingested)
    assert sorted(runs["format"]) == sorted(FORMATS)
    for _, run in runs.iterrows():
        assert run["profile"] == "ros"
        assert run["simulated"], run["format"]
        assert run["n_imu"] == truth.imu_t.size and run["n_battery"] == truth.battery_t.size
        assert run["streams_missing"] == ""
        assert run["streams_written"] == "battery,pose,imu,gnss,mode"
        assert run["start_ns"] == truth.mode_t[0]
        assert run["end_ns"] == truth.imu_t[-1]
        assert len(run["content_sha256"]) == 64
        topics = json.loads(run["topics"])
        assert topics["battery"] == ["/battery"] and topics["pose"] == ["/odom"]
        assert json.loads(run["time_sources"])["imu"] == "header stamps"
        notes = " ".join(json.loads(run["notes"]))
        assert "negative while discharging" in notes and "0-1 scale" in notes
        assert json.loads(run["warnings"]) == []


def test_unmarked_logs_are_not_simulated(tmp_path: Path, truth: Truth) -> None:
    logs = [write_run(tmp_path, fmt, truth) for fmt in FORMATS]
    ingest_paths(logs, tmp_path / "out")
    assert not read_runs(tmp_path / "out")["simulated"].any()


def test_percent_and_positive_current_are_normalised(tmp_path: Path, truth: Truth) -> None:
    log = write_run(tmp_path, "ros2-sqlite3", truth, current_sign=1.0, percent=True)
    run = ingest_paths([log], tmp_path / "out").runs[0]
    battery = read_run(tmp_path / "out", run.run_id)["battery"]
    np.testing.assert_allclose(battery["soc"], truth.soc, rtol=1e-6)
    np.testing.assert_allclose(battery["current_a"], truth.current_a, rtol=1e-6)
    notes = " ".join(run.notes)
    assert "0-100 scale" in notes and "positive while discharging" in notes


def test_mode_is_inferred_from_height_without_a_mode_topic(tmp_path: Path, truth: Truth) -> None:
    log = write_run(tmp_path, "ros1", truth, with_mode=False)
    run = ingest_paths([log], tmp_path / "out").runs[0]
    mode = read_run(tmp_path / "out", run.run_id)["mode"]
    assert list(mode["mode"]) == ["drive", "fly", "drive"]
    assert mode["inferred"].all() and run.mode_inferred
    assert run.streams_missing == ("mode",)
    # lifts off at 1 s (z ramps 0-5 m in 0.5 s) and touches down at 3.5 s; the generated
    # twist has no vertical speed, so the flight reaches back to where the height passes 0.1 m
    # and ends where it is back under 0.5 m. The generated IMU has no noise at all: not used.
    takeoff_s, landing_s = (mode["t_ns"].iloc[1:] - truth.pose_t[0]) / 1e9
    assert takeoff_s == pytest.approx(1.0, abs=0.05)
    assert landing_s == pytest.approx(3.45, abs=0.05)
    assert any("no noise at all" in n for n in run.notes)


def test_px4_over_ros2_is_detected_and_converted_to_enu(tmp_path: Path) -> None:
    store = px4_store()
    log = write_log(tmp_path / "px4_run", "ros2-mcap", px4_messages(store), store)
    run = ingest_paths([log], tmp_path / "out").runs[0]
    assert run.profile == "px4-ros2"
    tables = read_run(tmp_path / "out", run.run_id)
    pose, battery, imu, mode = tables["pose"], tables["battery"], tables["imu"], tables["mode"]
    # NED (1, 2, -2) -> ENU (2, 1, 2); velocity north 0.5, up 0.1
    assert (pose["x_m"].iloc[0], pose["y_m"].iloc[0], pose["z_m"].iloc[0]) == (2.0, 1.0, 2.0)
    np.testing.assert_allclose(pose[["vx_mps", "vy_mps"]].iloc[0], [0.0, 0.5], atol=1e-7)
    assert pose["vz_mps"].iloc[0] == pytest.approx(0.1)
    # heading 30 deg east of north is 60 deg from east, counter-clockwise
    np.testing.assert_allclose(pose["yaw_rad"], np.pi / 3, atol=1e-6)
    # the IMU's attitude is interpolated; its last sample is past the last attitude sample
    np.testing.assert_allclose(imu["yaw_rad"].iloc[:-1], np.pi / 3, atol=1e-6)
    assert np.isnan(imu["yaw_rad"].iloc[-1])
    np.testing.assert_allclose(
        imu[["wx_radps", "wy_radps", "wz_radps"]].iloc[0], [0.1, -0.2, -0.3], rtol=1e-6
    )
    np.testing.assert_allclose(imu["az_mps2"], 9.81, rtol=1e-6)
    assert battery["current_a"].isna().sum() == len(battery) // 2
    assert battery["current_a"].dropna().eq(10.0).all()
    assert list(mode["mode"]) == ["drive", "fly", "drive"] and mode["inferred"].all()
    assert "gnss" in tables and run.streams_missing == ("mode",)
    assert json.loads(read_runs(tmp_path / "out")["time_sources"].iloc[0])["pose"].startswith(
        "log time"
    )


def test_log_time_is_used_when_stamps_are_from_another_clock(tmp_path: Path, truth: Truth) -> None:
    # stamps counting from zero (simulation time): more than an hour from the log time
    log = write_run(tmp_path, "ros2-mcap", truth, stamp=lambda topic, i, t: t - truth.pose_t[0] + 1)
    run = ingest_paths([log], tmp_path / "out").runs[0]
    battery = read_run(tmp_path / "out", run.run_id)["battery"]
    np.testing.assert_array_equal(battery["t_ns"], truth.battery_t + LATENCY_NS)
    assert run.time_sources["battery"].startswith("log time (header stamps unset or more than")
