"""The run simulator: bags in every format read back with the right topics, rates, energy and
metadata; determinism; part-runs; bad inputs; the CLI."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from rasterio.crs import CRS
from rosbags.highlevel import AnyReader
from ruamel.yaml import YAML
from typer.testing import CliRunner

from agpipe.cli.main import app
from agpipe.config import RobotParams, load_robot
from agpipe.energy.model import drive_edge_energy, fly_edge_energy, hover_power_w
from agpipe.errors import ConfigError, LogError, ScenarioError
from agpipe.outputs.schema import arrow_schema
from agpipe.simulate import (
    NoiseParams,
    build_timeline,
    read_planned_run,
    sample_kinematics,
    simulate_run,
    terrain_sampler,
)
from agpipe.types import GridSpec, Terrain

REPO = Path(__file__).resolve().parents[2]
TRUE_ROBOT = REPO / "sample_data" / "robots" / "true_robot.toml"
PAPER_ROBOT = REPO / "sample_data" / "robots" / "paper.toml"
X0, Y0, Z0 = 500_000.0, 4_100_000.0, 1_000.0
CRS_WKT = CRS.from_epsg(32611).to_wkt()
NO_NOISE = NoiseParams().scaled(0.0)
RATES = {"/imu/data": 100.0, "/odom": 50.0, "/battery": 10.0, "/fix": 5.0}
TYPES = {
    "/imu/data": "sensor_msgs/msg/Imu",
    "/odom": "nav_msgs/msg/Odometry",
    "/battery": "sensor_msgs/msg/BatteryState",
    "/fix": "sensor_msgs/msg/NavSatFix",
    "/mode": "std_msgs/msg/String",
    "/agpipe/meta": "std_msgs/msg/String",
}
SUFFIX = {"ros1": ".bag", "ros2-sqlite": "", "ros2-mcap": ""}
CLIMB_M = 10.0

# Drive 20 m up a gentle slope, take off (vertical 10 m), fly 40 m, land, drive 10 m.
PATH = [
    (0.0, 0.0, 0.0, "drive"),
    (10.0, 0.0, 0.5, "drive"),
    (20.0, 0.0, 1.0, "drive"),
    (20.0, 0.0, 1.0 + CLIMB_M, "fly"),
    (40.0, 0.0, 1.0 + CLIMB_M, "fly"),
    (60.0, 0.0, 1.0 + CLIMB_M, "fly"),
    (60.0, 0.0, 2.0, "fly"),
    (70.0, 0.0, 2.0, "drive"),
]


def waypoints() -> pd.DataFrame:
    df = pd.DataFrame(PATH, columns=["x", "y", "z", "mode"])
    df["x"] += X0
    df["y"] += Y0
    df["z"] += Z0
    return df


def true_model_energy_j(robot: RobotParams, df: pd.DataFrame) -> float:
    """The true robot's model energy of the path, straight from agpipe.energy.model."""
    p = robot.energy
    xyz = df[["x", "y", "z"]].to_numpy()
    d = np.diff(xyz, axis=0)
    length, dh = np.linalg.norm(d, axis=1), d[:, 2]
    fly = (df["mode"] == "fly").to_numpy()[1:]
    edges = np.where(fly, fly_edge_energy(p, length, dh), drive_edge_energy(p, length, dh))
    switches = int(np.count_nonzero(fly[1:] != fly[:-1]))
    return float(edges.sum() + switches * p.transform_energy_j)


def write_plan(root: Path, scenario_id: str = "S1", crs_wkt: str = CRS_WKT) -> Path:
    """A plan folder in the planner's layout, written with pyarrow against the schemas."""
    df = waypoints()
    wp_schema = arrow_schema("waypoints")
    columns: dict[str, Any] = {
        "seq": np.arange(len(df), dtype=np.int64),
        "t_s": np.arange(len(df), dtype=np.float64) * 10.0,
        "x": df["x"].to_numpy(),
        "y": df["y"].to_numpy(),
        "z": df["z"].to_numpy(),
        "mode": df["mode"].tolist(),
        "energy_j": np.linspace(0.0, 2.0e5, len(df)),
        "soc": np.linspace(1.0, 0.97, len(df)),
        "soc_p05": [None] * len(df),  # no band
        "soc_p95": [None] * len(df),
    }
    part = root / "waypoints" / f"scenario_id={scenario_id}"
    part.mkdir(parents=True)
    pq.write_table(pa.table(columns, schema=wp_schema), part / "part-0.parquet")
    summary_schema = arrow_schema("summary")
    row: dict[str, Any] = {}
    for f in summary_schema:
        if pa.types.is_string(f.type):
            row[f.name] = [""]
        elif pa.types.is_integer(f.type):
            row[f.name] = [0]
        else:
            row[f.name] = [0.0]
    row.update(scenario_id=[scenario_id], status=["ok"], crs_wkt=[crs_wkt], cell_size_m=[10.0])
    pq.write_table(pa.table(row, schema=summary_schema), root / "summary.parquet")
    return root


def read_bag(path: Path) -> dict[str, list[tuple[int, Any, bytes]]]:
    """topic -> [(log time ns, message, raw bytes)] and the connections' message types."""
    out: dict[str, list[tuple[int, Any, bytes]]] = {}
    with AnyReader([path]) as reader:
        for conn in reader.connections:
            assert conn.msgtype == TYPES[conn.topic], conn.topic
        for conn, stamp, raw in reader.messages():
            out.setdefault(conn.topic, []).append(
                (stamp, reader.deserialize(raw, conn.msgtype), bytes(raw))
            )
    return out


def stamp_s(msg: Any) -> float:
    return float(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)


def battery_energy_j(messages: list[tuple[int, Any, bytes]]) -> float:
    """Integral of V*|I| over the battery messages' header stamps, joules."""
    t = np.array([stamp_s(m) for _, m, _ in messages])
    p = np.array([m.voltage * abs(m.current) for _, m, _ in messages])
    return float(np.sum(p[1:] * np.diff(t)))


@pytest.fixture(scope="module")
def true_robot() -> RobotParams:
    return load_robot(TRUE_ROBOT)


@pytest.fixture(scope="module", params=["ros1", "ros2-sqlite", "ros2-mcap"])
def noisy_bag(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory, true_robot: Any
) -> tuple[str, Path, Any]:
    fmt = request.param
    out = tmp_path_factory.mktemp(fmt) / f"run{SUFFIX[fmt]}"
    result = simulate_run(
        waypoints(), true_robot, crs_wkt=CRS_WKT, fmt=fmt, out=out, seed=7, scenario_id="S1"
    )
    return fmt, out, result


def test_robot_files_differ_from_the_paper_as_documented(true_robot: RobotParams) -> None:
    paper = load_robot(PAPER_ROBOT)
    table = {
        "mass_kg": 39.5,
        "prop_radius_m": 0.4191,
        "n_props": 6,
        "motor_efficiency": 0.58,
        "friction_coefficient": 0.06,
        "drag_coefficient": 1.5,
        "v_fly_mps": 2.0,
        "v_drive_mps": 1.0,
        "area_fly_m2": 0.6,
        "area_drive_m2": 0.05,
        "standby_energy_j": 100.0,
        "air_density_kgpm3": 1.2,
        "gravity_mps2": 9.81,
    }
    assert {k: getattr(paper.energy, k) for k in table} == table  # the paper's parameter table
    assert true_robot.energy.motor_efficiency == 0.52
    assert true_robot.energy.friction_coefficient == 0.075
    same = dataclasses.replace(true_robot.energy, motor_efficiency=0.58, friction_coefficient=0.06)
    assert same == paper.energy


def test_bag_reads_back_with_topics_types_rates_and_marker(
    noisy_bag: tuple[str, Path, Any], true_robot: RobotParams
) -> None:
    fmt, out, result = noisy_bag
    assert out.is_file() if fmt == "ros1" else (out / "metadata.yaml").is_file()
    topics = read_bag(out)
    assert set(topics) == set(TYPES)
    assert {t: len(m) for t, m in topics.items()} == result.message_counts
    duration = result.duration_s
    assert duration == pytest.approx(true_model_timeline_s(true_robot), rel=1e-9)
    for topic, rate in RATES.items():
        stamps = np.array([stamp_s(m) for _, m, _ in topics[topic]])
        assert len(stamps) == pytest.approx(rate * duration, rel=0.01), topic
        assert np.diff(stamps) == pytest.approx(1.0 / rate, abs=1e-6), topic
        # Log time equals the header stamp.
        assert [s for s, _, _ in topics[topic]] == [
            m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for _, m, _ in topics[topic]
        ]
    modes = [m.data for _, m, _ in topics["/mode"]]
    assert modes == ["drive", "transition", "fly", "transition", "drive"]
    meta = json.loads(topics["/agpipe/meta"][0][1].data)
    assert meta["simulated"] is True
    assert meta["robot"] == "true-hexacopter"
    assert meta["scenario"] == "S1"
    assert meta["seed"] == 7
    assert meta["true_params"]["energy"]["motor_efficiency"] == 0.52
    if fmt != "ros1":
        info = YAML(typ="safe").load((out / "metadata.yaml").read_text())
        custom = info["rosbag2_bagfile_information"]["custom_data"]
        assert custom["agpipe.simulated"] == "true"
        assert custom["agpipe.robot"] == "true-hexacopter"
        assert custom["agpipe.scenario"] == "S1"


def true_model_timeline_s(robot: RobotParams) -> float:
    df = waypoints()
    d = np.diff(df[["x", "y", "z"]].to_numpy(), axis=0)
    length = np.linalg.norm(d, axis=1)
    fly = (df["mode"] == "fly").to_numpy()[1:]
    p = robot.energy
    moving = np.sum(np.where(fly, length / p.v_fly_mps, length / p.v_drive_mps))
    return float(moving + 2 * p.transform_time_s)


def test_odom_imu_fix_are_physical(noisy_bag: tuple[str, Path, Any]) -> None:
    _, out, result = noisy_bag
    topics = read_bag(out)
    odom = [m for _, m, _ in topics["/odom"]]
    assert {m.header.frame_id for m in odom} == {"map"}
    assert {m.child_frame_id for m in odom} == {"base_link"}
    pos = np.array(
        [[m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z] for m in odom]
    )
    # Positions are in the plan CRS (absolute metres), within noise of the path.
    assert np.abs(pos[0] - [X0, Y0, Z0]).max() < 0.5
    assert np.abs(pos[-1] - [X0 + 70.0, Y0, Z0 + 2.0]).max() < 0.5
    assert pos[:, 2].max() == pytest.approx(Z0 + 1.0 + CLIMB_M, abs=0.2)
    speed = np.array([math.hypot(m.twist.twist.linear.x, m.twist.twist.linear.y) for m in odom])
    t = np.array([stamp_s(m) for m in odom]) - stamp_s(odom[0])
    assert np.median(speed[(t > 3) & (t < 18)]) == pytest.approx(1.0, abs=0.05)  # driving
    assert np.median(speed[(t > 38) & (t < 52)]) == pytest.approx(2.0, abs=0.05)  # level flight
    imu = [m for _, m, _ in topics["/imu/data"]]
    q = np.array(
        [[m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w] for m in imu]
    )
    assert np.linalg.norm(q, axis=1) == pytest.approx(1.0, abs=1e-9)
    acc = np.array(
        [[m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z] for m in imu]
    )
    assert np.median(np.linalg.norm(acc, axis=1)) == pytest.approx(9.81, abs=0.05)
    # Driving up a 2.86 degree slope: the accelerometer sees g*sin(slope) forwards, nose up.
    t_imu = np.array([stamp_s(m) for m in imu]) - stamp_s(imu[0])
    up = (t_imu > 3) & (t_imu < 18)
    assert np.median(acc[up, 0]) == pytest.approx(9.81 * math.sin(math.atan(0.05)), abs=0.02)
    fix = [m for _, m, _ in topics["/fix"]]
    lon0, lat0 = -117.0, 37.04  # EPSG:32611 at easting 500 km, northing 4100 km
    assert fix[0].longitude == pytest.approx(lon0, abs=1e-3)
    assert fix[0].latitude == pytest.approx(lat0, abs=1e-2)
    assert result.n_switches == 2


def test_battery_energy_matches_true_model(tmp_path: Path, true_robot: RobotParams) -> None:
    out = tmp_path / "run"
    result = simulate_run(
        waypoints(), true_robot, crs_wkt=CRS_WKT, fmt="ros2-mcap", out=out, seed=1, noise=NO_NOISE
    )
    measured = battery_energy_j(read_bag(out)["/battery"])
    expected = true_model_energy_j(true_robot, waypoints())
    assert measured == pytest.approx(expected, rel=0.005)
    assert result.model_energy_j == pytest.approx(expected, rel=1e-9)
    # The paper's robot would use visibly less: the test can tell the two robots apart.
    paper_energy = true_model_energy_j(RobotParams(), waypoints())
    assert abs(measured - paper_energy) / paper_energy > 0.05


def battery_series(
    path: Path,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[tuple[float, str]]]:
    topics = read_bag(path)
    bat = [m for _, m, _ in topics["/battery"]]
    t0 = stamp_s(bat[0])
    t = np.array([stamp_s(m) for m in bat]) - t0
    v = np.array([m.voltage for m in bat])
    i = np.array([m.current for m in bat])
    modes = [(log_ns * 1e-9 - t0, m.data) for log_ns, m, _ in topics["/mode"]]
    return t, v, i, modes


def level_flight_power_w(path: Path, robot: RobotParams) -> float:
    t, v, i, modes = battery_series(path)
    fly_start = next(ts for ts, name in modes if name == "fly")
    level_start = fly_start + CLIMB_M / robot.energy.v_fly_mps
    window = (t > level_start + 1.0) & (t < level_start + 40.0 / robot.energy.v_fly_mps - 1.0)
    assert np.count_nonzero(window) > 100
    return float(np.mean(v[window] * -i[window]))


def test_flight_power_scales_as_inverse_motor_efficiency(
    tmp_path: Path, true_robot: RobotParams
) -> None:
    powers = {}
    for eta in (0.52, 0.58):
        robot = true_robot.with_overrides("energy", motor_efficiency=eta)
        out = tmp_path / f"eta{eta}"
        simulate_run(
            waypoints(), robot, crs_wkt=CRS_WKT, fmt="ros2-mcap", out=out, seed=2, noise=NO_NOISE
        )
        p = robot.energy
        drag_w = 0.5 * p.air_density_kgpm3 * p.area_fly_m2 * p.drag_coefficient * p.v_fly_mps**3
        powers[eta] = level_flight_power_w(out, robot) - drag_w
        assert powers[eta] == pytest.approx(hover_power_w(p), rel=1e-6)
    assert powers[0.52] / powers[0.58] == pytest.approx(0.58 / 0.52, rel=0.005)


def test_voltage_sags_under_load_and_current_is_negative(
    tmp_path: Path, true_robot: RobotParams
) -> None:
    out = tmp_path / "run"
    simulate_run(
        waypoints(), true_robot, crs_wkt=CRS_WKT, fmt="ros2-mcap", out=out, seed=3, noise=NO_NOISE
    )
    t, v, i, modes = battery_series(out)
    assert np.all(i < 0.0)
    assert v[0] == pytest.approx(50.4, abs=0.1)  # full 12S pack, light load
    fly_start = next(ts for ts, name in modes if name == "fly")
    before = v[(t > fly_start - 2.0) & (t < fly_start - 0.5)].mean()
    during = v[(t > fly_start + 1.0) & (t < fly_start + 3.0)].mean()
    current = -i[(t > fly_start + 1.0) & (t < fly_start + 3.0)].mean()
    assert before - during == pytest.approx(current * 0.04, rel=0.1)  # I*R, R = 0.04 ohm
    assert v[-1] > during  # recovers after landing


def test_same_seed_same_payloads(tmp_path: Path, true_robot: RobotParams) -> None:
    runs = []
    for name, seed in (("a", 5), ("b", 5), ("c", 6)):
        out = tmp_path / f"{name}.bag"
        simulate_run(waypoints(), true_robot, crs_wkt=CRS_WKT, fmt="ros1", out=out, seed=seed)
        runs.append({t: [(s, raw) for s, _, raw in msgs] for t, msgs in read_bag(out).items()})
    assert runs[0] == runs[1]
    assert runs[0]["/imu/data"] != runs[2]["/imu/data"]


def test_stop_fraction_ends_about_halfway(tmp_path: Path, true_robot: RobotParams) -> None:
    full = true_model_timeline_s(true_robot)
    out = tmp_path / "half"
    result = simulate_run(
        waypoints(),
        true_robot,
        crs_wkt=CRS_WKT,
        fmt="ros2-sqlite",
        out=out,
        seed=4,
        stop_fraction=0.5,
    )
    odom = read_bag(out)["/odom"]
    span = stamp_s(odom[-1][1]) - stamp_s(odom[0][1])
    assert span == pytest.approx(0.5 * full, abs=0.05)
    assert result.stopped_early and not result.battery_depleted
    assert result.energy_j < 0.9 * result.model_energy_j


def test_plan_without_crs_writes_no_fix_and_warns(tmp_path: Path, true_robot: RobotParams) -> None:
    out = tmp_path / "nocrs"
    with pytest.warns(UserWarning, match="no CRS"):
        result = simulate_run(
            waypoints(),
            true_robot,
            crs_wkt=None,
            fmt="ros2-mcap",
            out=out,
            seed=0,
            stop_fraction=0.2,
        )
    assert "/fix" not in read_bag(out)
    assert "/fix" not in result.message_counts


def test_terrain_cross_slope_gives_roll(true_robot: RobotParams) -> None:
    # Ground rising 10% to the north; an eastward drive has it rising on its left: roll +5.7 deg.
    shape = (40, 40)
    rows = np.arange(shape[0], dtype=np.float64)[:, None] * np.ones(shape)
    grid = GridSpec((5.0, 0.0, X0 - 50.0, 0.0, -5.0, Y0 + 100.0), shape, CRS_WKT, 5.0)
    elevation = Z0 + 0.1 * (100.0 - 5.0 * (rows + 0.5))  # z = Z0 + 0.1 * (y - Y0)
    sampler = terrain_sampler(Terrain(elevation, grid), CRS_WKT)
    assert sampler(np.array([X0]), np.array([Y0 + 10.0]))[0] == pytest.approx(Z0 + 1.0)
    x = X0 + np.array([0.0, 30.0])
    tl = build_timeline(x, np.full(2, Y0), np.full(2, Z0), np.zeros(2, bool), true_robot.energy)
    kin = sample_kinematics(tl, true_robot.energy, 50.0, tl.duration_s, terrain=sampler)
    mid = slice(len(kin.t_s) // 4, 3 * len(kin.t_s) // 4)
    assert np.degrees(kin.roll_rad[mid]) == pytest.approx(math.degrees(math.atan(0.1)), abs=0.05)
    flat = sample_kinematics(tl, true_robot.energy, 50.0, tl.duration_s)
    assert np.all(flat.roll_rad == 0.0)


def test_failure_while_writing_leaves_nothing(tmp_path: Path, true_robot: RobotParams) -> None:
    def explode(done: int, total: int) -> None:
        raise RuntimeError("disk gone")

    out = tmp_path / "sub" / "run"
    with pytest.raises(RuntimeError, match="disk gone"):
        simulate_run(
            waypoints(),
            true_robot,
            crs_wkt=CRS_WKT,
            fmt="ros2-sqlite",
            out=out,
            seed=0,
            stop_fraction=0.3,
            progress=explode,
        )
    assert list((tmp_path / "sub").iterdir()) == []


def test_existing_output_is_kept(tmp_path: Path, true_robot: RobotParams) -> None:
    out = tmp_path / "run.bag"
    out.write_bytes(b"precious")
    with pytest.raises(LogError, match="already exists"):
        simulate_run(waypoints(), true_robot, crs_wkt=CRS_WKT, fmt="ros1", out=out, seed=0)
    assert out.read_bytes() == b"precious"
    simulate_run(
        waypoints(),
        true_robot,
        crs_wkt=CRS_WKT,
        fmt="ros1",
        out=out,
        seed=0,
        stop_fraction=0.1,
        overwrite=True,
    )
    assert "/odom" in read_bag(out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.bag"]


def test_bad_inputs_name_what_is_wrong(tmp_path: Path, true_robot: RobotParams) -> None:
    plan = write_plan(tmp_path / "plan")
    with pytest.raises(ScenarioError, match="nowhere"):
        read_planned_run(tmp_path / "nowhere", "S1")
    with pytest.raises(ScenarioError, match=r"'S9'.*S1"):
        read_planned_run(plan, "S9")
    with pytest.raises(ConfigError, match="'bogus'"):
        simulate_run(
            waypoints(), true_robot, crs_wkt=CRS_WKT, fmt="bogus", out=tmp_path / "x", seed=0
        )
    bad = waypoints()
    bad.loc[3, "mode"] = "swim"
    with pytest.raises(ConfigError, match="waypoint 3 has mode 'swim'"):
        simulate_run(bad, true_robot, crs_wkt=CRS_WKT, fmt="ros1", out=tmp_path / "y", seed=0)
    with pytest.raises(ConfigError, match="stop fraction"):
        simulate_run(
            waypoints(),
            true_robot,
            crs_wkt=CRS_WKT,
            fmt="ros1",
            out=tmp_path / "z",
            seed=0,
            stop_fraction=0.0,
        )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan"]


def test_read_plan_gives_waypoints_and_crs(tmp_path: Path) -> None:
    planned = read_planned_run(write_plan(tmp_path / "plan"), "S1")
    assert planned.crs_wkt == CRS_WKT
    assert planned.waypoints.modes == [m for *_, m in PATH]
    empty = read_planned_run(write_plan(tmp_path / "plan2", crs_wkt=""), "S1")
    assert empty.crs_wkt is None


def test_cli_writes_a_bag(tmp_path: Path) -> None:
    plan = write_plan(tmp_path / "plan")
    out = tmp_path / "run"
    args = [
        "simulate",
        "--plan",
        str(plan),
        "--scenario",
        "S1",
        "--robot",
        str(TRUE_ROBOT),
        "--format",
        "ros2-mcap",
        "--out",
        str(out),
        "--seed",
        "3",
        "--stop-at",
        "0.3",
        "--noise-scale",
        "0",
    ]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "wrote" in result.output
    topics = read_bag(out)
    assert set(topics) == set(TYPES)
    meta = json.loads(topics["/agpipe/meta"][0][1].data)
    assert meta["scenario"] == "S1" and meta["noise"]["voltage_std_v"] == 0.0


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        ({"--scenario": "S9"}, "S9"),
        ({"--plan": "MISSING"}, "MISSING"),
        ({"--format": "bogus"}, "bogus"),
    ],
)
def test_cli_bad_input_is_one_clear_error(
    tmp_path: Path, change: dict[str, str], needle: str
) -> None:
    plan = write_plan(tmp_path / "plan")
    opts = {
        "--plan": str(plan),
        "--scenario": "S1",
        "--robot": str(TRUE_ROBOT),
        "--format": "ros1",
        "--out": str(tmp_path / "run.bag"),
    }
    if change.get("--plan") == "MISSING":
        change = {"--plan": str(tmp_path / "MISSING")}
    opts.update(change)
    args = ["simulate", *[s for kv in opts.items() for s in kv]]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 2
    assert needle in result.output
    assert "Traceback" not in result.output
    assert not (tmp_path / "run.bag").exists()


def test_cli_dem_gives_roll_from_the_terrain(tmp_path: Path) -> None:
    import rasterio
    from rasterio.transform import Affine
    from scipy.spatial.transform import Rotation

    # 2 m cells, ground rising 10% to the north across the eastward drive.
    rows, cols = 100, 100
    north = Y0 + 100.0
    ys = north - 2.0 * (np.arange(rows) + 0.5)
    elevation = np.repeat((Z0 + 0.1 * (ys - Y0))[:, None], cols, axis=1).astype(np.float32)
    dem = tmp_path / "dem.tif"
    profile = {
        "driver": "GTiff",
        "width": cols,
        "height": rows,
        "count": 1,
        "dtype": "float32",
        "crs": "EPSG:32611",
        "transform": Affine(2.0, 0.0, X0 - 50.0, 0.0, -2.0, north),
    }
    with rasterio.open(dem, "w", **profile) as ds:
        ds.write(elevation, 1)
    plan = write_plan(tmp_path / "plan")
    out = tmp_path / "run"
    args = [
        "simulate",
        "--plan",
        str(plan),
        "--scenario",
        "S1",
        "--robot",
        str(TRUE_ROBOT),
        "--format",
        "ros2-mcap",
        "--out",
        str(out),
        "--stop-at",
        "0.3",
        "--noise-scale",
        "0",
        "--dem",
        str(dem),
    ]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    odom = [m for _, m, _ in read_bag(out)["/odom"]]
    t = np.array([stamp_s(m) for m in odom]) - stamp_s(odom[0])
    q = np.array(
        [
            [
                m.pose.pose.orientation.x,
                m.pose.pose.orientation.y,
                m.pose.pose.orientation.z,
                m.pose.pose.orientation.w,
            ]
            for m in odom
        ]
    )
    roll = Rotation.from_quat(q).as_euler("ZYX", degrees=True)[:, 2]
    driving = (t > 3.0) & (t < 18.0)
    assert np.median(roll[driving]) == pytest.approx(math.degrees(math.atan(0.1)), abs=0.1)
