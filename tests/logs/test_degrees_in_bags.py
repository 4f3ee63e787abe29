"""Positions in degrees in a bag: a few real CMU M100 flights written back (with rosbags' writer)
as the raw ROS1 bags had them, ``nav/odom`` (nav_msgs/Odometry) carrying longitude, latitude and
altitude in ``pose.pose.position``; ingest must give metric positions and say so."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag1 import Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore
from typer.testing import CliRunner

from agpipe.cli.main import app
from agpipe.logs import read_run, read_runs
from agpipe.logs.geodetic import lonlat_to_utm
from agpipe.terrain.crs import LONLAT, transform_points
from tests.logs.synthetic import make_msg

FLIGHTS = ("1", "14", "76")
START_NS = 1_554_646_380_000_000_000  # 2019-04-07 14:13 UTC, flight 1's start
ANEMOMETER = "anemometer/msg/Anemometer"
runner = CliRunner()


def _store() -> Typestore:
    store = get_typestore(Stores.ROS1_NOETIC)
    store.register(get_types_from_msg("float64 speed\nfloat64 angle\n", ANEMOMETER))
    return store


def _stamp(t_ns: int) -> dict[str, int]:
    return {"sec": t_ns // 1_000_000_000, "nanosec": t_ns % 1_000_000_000}


def write_raw_bag(flight_csv: Path, path: Path) -> list[dict[str, float]]:
    """The flight as the raw bag had it: battery (current negative while discharging), imu/data,
    nav/odom with lon/lat/alt in the pose position and the body-frame velocity, anemometer."""
    with flight_csv.open(newline="", encoding="utf-8") as fh:
        rows = [{k: float(v) for k, v in row.items()} for row in csv.DictReader(fh)]
    store = _store()
    topics = {
        "/battery": "sensor_msgs/msg/BatteryState",
        "/imu/data": "sensor_msgs/msg/Imu",
        "/nav/odom": "nav_msgs/msg/Odometry",
        "/anemometer": ANEMOMETER,
    }
    with Writer(path) as writer:
        conns = {t: writer.add_connection(t, m, typestore=store) for t, m in topics.items()}
        for row in rows:
            t = START_NS + round(row["time"] * 1e9)
            header = {"stamp": _stamp(t), "frame_id": "base_link"}
            q = {a: row[f"orientation_{a}"] for a in "xyzw"}
            messages = {
                "/battery": make_msg(
                    store,
                    topics["/battery"],
                    header=header,
                    voltage=row["battery_voltage"],
                    current=-row["battery_current"],
                ),
                "/imu/data": make_msg(
                    store,
                    topics["/imu/data"],
                    header=header,
                    orientation=q,
                    angular_velocity={a: row[f"angular_{a}"] for a in "xyz"},
                    linear_acceleration={a: row[f"linear_acceleration_{a}"] for a in "xyz"},
                ),
                "/nav/odom": make_msg(
                    store,
                    topics["/nav/odom"],
                    header={**header, "frame_id": "odom"},
                    child_frame_id="base_link",
                    pose={
                        "pose": {
                            "position": {
                                "x": row["position_x"],
                                "y": row["position_y"],
                                "z": row["position_z"],
                            },
                            "orientation": q,
                        }
                    },
                    twist={"twist": {"linear": {a: row[f"velocity_{a}"] for a in "xyz"}}},
                ),
                "/anemometer": make_msg(
                    store, ANEMOMETER, speed=row["wind_speed"], angle=row["wind_angle"]
                ),
            }
            for topic, msg in messages.items():
                writer.write(conns[topic], t + 1_000_000, store.serialize_ros1(msg, topics[topic]))
    return rows


@pytest.fixture(scope="module")
def fleet(shared_data: Path) -> Path:
    folder = shared_data / "fleets" / "cmu_m100" / "flights"
    if not folder.is_dir():
        pytest.skip(f"{folder} is absent")
    return folder


def test_lonlat_odometry_ingests_to_metric_positions_with_a_note(
    fleet: Path, tmp_path: Path
) -> None:
    bags = tmp_path / "bags"
    bags.mkdir()
    rows = {f: write_raw_bag(fleet / f"{f}.csv", bags / f"{f}.bag") for f in FLIGHTS}
    out = tmp_path / "out"
    result = runner.invoke(app, ["ingest", str(bags), "--out", str(out), "--workers", "1"])
    assert result.exit_code == 0, result.output
    runs = read_runs(out).set_index("run_id")
    assert sorted(runs.index) == sorted(FLIGHTS)
    for flight in FLIGHTS:
        line = next(x for x in result.output.splitlines() if x.startswith(f"{flight}: ros1"))
        assert "positions were lon/lat degrees (detected lon/lat degrees by value range and " in (
            line
        )
        assert line.endswith("converted to UTM metres, EPSG:32617")
        notes = json.loads(runs.loc[flight, "notes"])
        assert any(n.startswith("pose: positions were lon/lat degrees") for n in notes)
        wind = read_run(out, flight)["wind"]  # the custom anemometer message, by field name
        np.testing.assert_allclose(wind["speed_mps"], [r["wind_speed"] for r in rows[flight]])
        np.testing.assert_allclose(wind["direction_deg"], [r["wind_angle"] for r in rows[flight]])
        assert json.loads(runs.loc[flight, "topics"])["wind"] == ["/anemometer"]
        pose = read_run(out, flight)["pose"]
        assert (pose["frame"] == "EPSG:32617").all()
        # against rasterio's transform of the raw values, row by row
        lon = np.array([r["position_x"] for r in rows[flight]])
        lat = np.array([r["position_y"] for r in rows[flight]])
        east, north = transform_points(LONLAT, "EPSG:32617", lon, lat)
        np.testing.assert_allclose(pose["x_m"], east, atol=1e-6)
        np.testing.assert_allclose(pose["y_m"], north, atol=1e-6)
        # metric speeds: the cruise speed of the flight, not millimetres per second
        t = pose["t_ns"].to_numpy() / 1e9
        speed = np.hypot(np.gradient(pose["x_m"], t), np.gradient(pose["y_m"], t))
        assert 3.0 < np.percentile(speed, 75) < 13.0
        battery = read_run(out, flight)["battery"]
        assert battery["current_a"].median() > 5  # the ROS sign, negated


def test_utm_distances_match_the_ellipsoid() -> None:
    # an oracle independent of the transform: short distances on the WGS 84 ellipsoid from its
    # radii of curvature; UTM distances are true to within the zone's scale factor (0.9996 at
    # the central meridian, about 0.9997 at Pittsburgh)
    lon = np.array([-79.7824, -79.7724, -79.7824])
    lat = np.array([40.4580, 40.4580, 40.4680])
    east, north, crs = lonlat_to_utm(lon, lat)
    assert crs == "EPSG:32617"
    a, f = 6_378_137.0, 1 / 298.257223563
    e2 = f * (2 - f)
    phi = math.radians(float(lat.mean()))
    prime = a / math.sqrt(1 - e2 * math.sin(phi) ** 2)  # east-west radius
    meridian = a * (1 - e2) / (1 - e2 * math.sin(phi) ** 2) ** 1.5
    expected = [prime * math.cos(phi) * math.radians(0.01), meridian * math.radians(0.01)]
    for j, want in zip((1, 2), expected, strict=True):
        utm = math.hypot(east[j] - east[0], north[j] - north[0])
        assert utm == pytest.approx(want, rel=6e-4)


def test_lonlat_declared_in_a_bag_profile(fleet: Path, tmp_path: Path) -> None:
    bag = tmp_path / "14.bag"
    write_raw_bag(fleet / "14.csv", bag)
    profile = tmp_path / "gx5.toml"
    profile.write_text('base = "ros"\n[pose]\ntopic = "/nav/odom"\nposition = "lonlat"\n')
    out = tmp_path / "out"
    args = ["ingest", str(bag), "--out", str(out), "--profile", str(profile), "--workers", "1"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "positions were lon/lat degrees (declared lon/lat degrees by the profile)" in (
        result.output
    )
    assert "warning" not in result.output  # the velocities agree with the declaration
    assert (read_run(out, "14")["pose"]["frame"] == "EPSG:32617").all()
