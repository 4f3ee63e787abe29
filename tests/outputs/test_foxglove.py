"""Foxglove MCAP writer: every file is read back with the mcap reader and decoded.

No protobuf runtime is installed, so the Foxglove messages are decoded with a small wire-format
reader driven by the FileDescriptorSet each channel's schema carries.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pytest
import rasterio.crs
import rasterio.warp

from agpipe.outputs import _mcap, _scene
from agpipe.outputs import foxglove as fx
from agpipe.outputs.timeline import PathDrawing, Track
from agpipe.terrain.layers import derive_layers
from agpipe.types import Plan, PlanStatus, Terrain, Waypoints
from tests.outputs.mcap_files import ProtoDecoder, decode, read_mcap
from tests.outputs.scenes import drive_fly_plan, hill_terrain

REPO = Path(__file__).resolve().parents[2]


def documented_topics(prefix: str, *, band: bool = False) -> dict[str, dict[str, Any]]:
    """The documented topics under ``prefix``; the SOC band's only for a path with a band."""
    doc = json.loads((REPO / "schemas" / "mcap_channels.json").read_text())
    return {
        t["topic"].replace("{prefix}", prefix): t
        for t in doc["topics"]
        if band or "band" not in t["written"]
    }


# --- tests ------------------------------------------------------------------------------------


class Written(NamedTuple):
    path: Path
    plan: Plan
    wp: Waypoints
    terrain: Terrain


def waypoints(plan: Plan) -> Waypoints:
    assert plan.waypoints is not None
    return plan.waypoints


@pytest.fixture(scope="module")
def plan_file(tmp_path_factory: pytest.TempPathFactory) -> Written:
    terrain, plan = hill_terrain(), drive_fly_plan()
    path = tmp_path_factory.mktemp("mcap") / "mcap" / "s1.mcap"
    written = fx.write_plan_mcap(
        path, scenario_id="s1", plan=plan, terrain=terrain, metadata={"robot_file": "demo.toml"}
    )
    assert written == path
    return Written(path, plan, waypoints(plan), terrain)


def test_every_channel_is_a_documented_foxglove_or_json_schema(plan_file: Written) -> None:
    path = plan_file.path
    data = read_mcap(path)
    documented = documented_topics("")
    assert set(data["channels"]) == set(documented)
    for topic, channel in data["channels"].items():
        schema, doc = data["schemas"][topic], documented[topic]
        assert (schema.name, schema.encoding, channel.message_encoding) == (
            doc["schema"],
            doc["schema_encoding"],
            doc["message_encoding"],
        )
        if schema.encoding == "jsonschema":
            assert json.loads(schema.data) == doc["json_schema"]
        else:
            assert schema.name.startswith("foxglove.")
            assert schema.name in ProtoDecoder(schema.data).types


def _track(wp: Waypoints) -> Any:
    from agpipe.outputs.timeline import plan_track

    return plan_track(wp)


def test_message_counts(plan_file: Written) -> None:
    path, wp = plan_file.path, plan_file.wp
    data = read_mcap(path)
    # The timeline at the default 10 Hz: every 0.1 s from 0 to the end, plus the end.
    ticks = int(np.floor(wp.t_s[-1] * 10.0 + 1e-9)) + 1
    n = ticks + int(wp.t_s[-1] - (ticks - 1) / 10.0 > 1e-9)
    assert n > 10 * len(wp)
    counts = {t: len(m) for t, m in data["messages"].items()}
    per_sample = {"/robot/pose", "/tf", "/soc", "/energy", "/power", "/mode", "/location"}
    assert counts == {t: (n if t in per_sample else 1) for t in data["channels"]}


def test_series_follow_the_waypoints_at_the_playback_rate(plan_file: Written) -> None:
    """SOC and energy are the waypoints' values interpolated in time (np.interp as the
    oracle), power is each edge's energy over its time, the pose moves along the path at the
    planned times, and the take-off edge climbs vertically first."""
    path, wp = plan_file.path, plan_file.wp
    data = read_mcap(path)
    got = data["messages"]["/soc"]
    t = (np.array([ns for ns, _ in got]) - fx.PLAN_EPOCH_NS) / 1e9
    np.testing.assert_allclose(np.diff(t)[:-1], 0.1, atol=1e-9)
    assert t[0] == 0.0 and t[-1] == pytest.approx(wp.t_s[-1], abs=1e-9)
    soc = [json.loads(d)["soc"] for _, d in got]
    np.testing.assert_allclose(soc, np.interp(t, wp.t_s, wp.soc), atol=1e-12)
    energy = [json.loads(d)["energy_j"] for _, d in data["messages"]["/energy"]]
    np.testing.assert_allclose(energy, np.interp(t, wp.t_s, wp.energy_j), atol=1e-9)
    power = np.array([json.loads(d)["power_w"] for _, d in data["messages"]["/power"]])
    edge = np.clip(np.searchsorted(wp.t_s, t, side="right") - 1, 0, len(wp) - 2)
    expected = np.diff(wp.energy_j)[edge] / np.diff(wp.t_s)[edge]
    np.testing.assert_allclose(power, expected, rtol=1e-12)
    modes = [json.loads(d) for _, d in data["messages"]["/mode"]]
    assert [m["fly"] for m in modes] == wp.fly[edge + 1].astype(int).tolist()
    poses = decode(data, "/robot/pose")
    stamps = [
        p["timestamp"].get("seconds", 0) * 10**9 + p["timestamp"].get("nanos", 0) for p in poses
    ]
    assert stamps == [ns for ns, _ in got]
    tfs = decode(data, "/tf")
    assert {(t["parent_frame_id"], t["child_frame_id"]) for t in tfs} == {("map", "base_link")}
    origin = _scene.MapFrame.of_grid(plan_file.terrain.grid)
    xs = np.array([t["translation"].get("x", 0.0) for t in tfs]) + origin.origin_x_m
    zs = np.array([t["translation"].get("z", 0.0) for t in tfs])
    takeoff = (t > wp.t_s[9]) & (t < wp.t_s[10])
    np.testing.assert_allclose(xs[~takeoff], np.interp(t, wp.t_s, wp.x)[~takeoff], atol=1e-6)
    # Vertical take-off: above the take-off waypoint until the flight height is reached.
    climbing = takeoff & (zs < wp.z[10] - 1e-6)
    assert np.any(climbing)
    np.testing.assert_allclose(xs[climbing], wp.x[9], atol=1e-6)
    # Heading from the direction of motion: the path runs east-south-east throughout.
    yaw = [
        2 * np.arctan2(p["pose"]["orientation"].get("z", 0.0), p["pose"]["orientation"]["w"])
        for p in poses
    ]
    np.testing.assert_allclose(yaw, np.arctan2(-7.3, 13.7), atol=1e-6)


def test_metadata_record(plan_file: Written) -> None:
    path, plan, _, terrain = plan_file
    record = read_mcap(path)["metadata"]["agpipe"]
    assert record["scenario_id"] == "s1"
    assert (record["planner"], record["status"]) == ("hybrid", "ok")
    assert json.loads(record["parameters"]) == plan.metadata
    versions = json.loads(record["versions"])
    assert {"agpipe", "foxglove-sdk", "mcap", "numpy"} <= set(versions)
    assert record["robot_file"] == "demo.toml"
    assert record["time_origin_ns"] == str(fx.PLAN_EPOCH_NS)
    assert record["crs"] == terrain.grid.crs
    assert (float(record["map_origin_x_m"]), float(record["map_origin_y_m"])) == (
        400_000.0,
        3_779_400.0,
    )
    assert record["grid_downsample_factor"] == "1"
    assert record["location_fix"].startswith("written")


def test_grid_decodes_to_the_dem(plan_file: Written) -> None:
    path, terrain = plan_file.path, plan_file.terrain
    (grid,) = decode(read_mcap(path), "/terrain/grid")
    assert grid["frame_id"] == "map"
    assert grid["column_count"] == 80
    assert (grid["cell_size"]["x"], grid["cell_size"]["y"]) == (10.0, 10.0)
    assert (
        grid["pose"]["position"].get("x", 0.0) == 0.0
        and grid["pose"]["position"].get("y", 0.0) == 0.0
    )
    assert [(f["name"], f.get("offset", 0), f["type"]) for f in grid["fields"]] == [
        ("elevation", 0, 7)
    ]
    assert (grid["cell_stride"], grid["row_stride"]) == (4, 320)
    values = np.frombuffer(grid["data"], dtype="<f4").reshape(-1, 80)
    assert values.shape == (60, 80)
    # Row 0 of the grid is the south edge: the DEM flipped upside down.
    np.testing.assert_array_equal(values, terrain.elevation_m[::-1].astype(np.float32))


def test_mesh_path_and_switch_points_decode(plan_file: Written) -> None:
    path, wp = plan_file.path, plan_file.wp
    data = read_mcap(path)
    (mesh,) = decode(data, "/terrain/mesh")
    tri = mesh["entities"][0]["triangles"][0]
    assert len(tri["points"]) == 60 * 80 == len(tri["colors"])
    # Every quad but the one touching the nodata corner, two triangles each.
    assert len(tri["indices"]) == 3 * 2 * (59 * 79 - 1)
    (scene,) = decode(data, "/path")
    lines = scene["entities"][0]["lines"]
    colours = [(round(ln["color"]["r"], 2), round(ln["color"]["g"], 2)) for ln in lines]
    drive, fly = _scene.DRIVE_RGBA, _scene.FLY_RGBA
    assert colours == [(round(c[0], 2), round(c[1], 2)) for c in (drive, fly, drive)]
    # The take-off is drawn vertical: one more corner, above the take-off waypoint.
    assert [len(ln["points"]) for ln in lines] == [10, 12, 11]
    (switch,) = decode(data, "/switch_points")
    entities = {e["id"]: e for e in switch["entities"]}
    assert set(entities) == {"takeoff_1", "landing_1"}
    assert entities["takeoff_1"]["texts"][0]["text"] == "takeoff 1"
    assert "cubes" in entities["takeoff_1"] and "cubes" not in entities["landing_1"]
    (poses,) = decode(data, "/path/poses")
    assert len(poses["poses"]) == len(wp) + 1


def test_location_fix_matches_rasterio_projection(plan_file: Written) -> None:
    path, _, wp, terrain = plan_file
    fixes = decode(read_mcap(path), "/location")
    track = _track(wp)
    lon, lat = rasterio.warp.transform(terrain.grid.crs, "EPSG:4326", track.x, track.y)
    np.testing.assert_allclose([f["longitude"] for f in fixes], lon, atol=1e-9)
    np.testing.assert_allclose([f["latitude"] for f in fixes], lat, atol=1e-9)
    assert 34.0 < lat[0] < 34.2 and -118.2 < lon[0] < -118.0


def test_no_crs_writes_no_location_fix(tmp_path: Path) -> None:
    path = fx.write_plan_mcap(
        tmp_path / "nocrs.mcap",
        scenario_id="n",
        plan=drive_fly_plan(),
        terrain=hill_terrain(crs=None),
    )
    data = read_mcap(path)
    assert "/location" not in data["channels"]
    assert "/soc" in data["channels"]
    assert data["metadata"]["agpipe"]["location_fix"] == "omitted: the terrain has no CRS"


def test_large_dem_is_downsampled_and_says_so(tmp_path: Path) -> None:
    terrain = hill_terrain(rows=1100, cols=700, cell=2.0)
    path = fx.write_plan_mcap(
        tmp_path / "big.mcap", scenario_id="b", plan=drive_fly_plan(), terrain=terrain
    )
    data = read_mcap(path)
    (grid,) = decode(data, "/terrain/grid")
    rows = len(grid["data"]) // grid["row_stride"]
    assert (rows, grid["column_count"]) == (367, 234)
    assert grid["cell_size"]["x"] == 6.0
    record = data["metadata"]["agpipe"]
    assert record["grid_downsample_factor"] == "3"
    assert "downsampled from 1100x700" in record["grid_note"]
    assert record["mesh_shape"] == "123x78"


def test_layers_add_slope_and_roughness_fields(tmp_path: Path) -> None:
    terrain = hill_terrain()
    layers = derive_layers(terrain)
    path = tmp_path / "layers.mcap"
    fx.write_plan_mcap(path, scenario_id="l", plan=drive_fly_plan(), terrain=terrain, layers=layers)
    (grid,) = decode(read_mcap(path), "/terrain/grid")
    assert [f["name"] for f in grid["fields"]] == ["elevation", "slope_deg", "roughness_m"]
    cells = np.frombuffer(grid["data"], dtype="<f4").reshape(60, 80, 3)
    np.testing.assert_array_equal(cells[..., 1], layers.slope_deg[::-1].astype(np.float32))


def test_prefixed_plan_and_real_in_one_file(tmp_path: Path) -> None:
    terrain, plan = hill_terrain(), drive_fly_plan()
    wp = waypoints(plan)
    scene = fx.build_terrain_scene(terrain)
    path = tmp_path / "compare.mcap"
    with fx.open_mcap_atomic(path) as target:
        fx.add_terrain_channels(target, scene, start_ns=fx.PLAN_EPOCH_NS)
        for prefix, soc in (("/plan", wp.soc), ("/real", wp.soc - 0.01)):
            samples = Track(wp.t_s, wp.x, wp.y, wp.z, wp.fly, soc, wp.energy_j)
            power = np.gradient(wp.energy_j, wp.t_s)
            drawing = PathDrawing(samples, marker_size_m=20.0, power_w=power)
            counts = fx.add_path_channels(target, prefix, drawing, frame=scene.frame)
            assert counts[f"{prefix}/soc"] == len(wp)
    data = read_mcap(path)
    expected = set(documented_topics("/plan")) | set(documented_topics("/real"))
    assert set(data["channels"]) == expected
    real = [json.loads(d)["soc"] for _, d in data["messages"]["/real/soc"]]
    assert real == (wp.soc - 0.01).tolist()
    assert {t["child_frame_id"] for t in decode(data, "/real/tf")} == {"real/base_link"}


def test_plan_without_waypoints_writes_terrain_and_reason(tmp_path: Path) -> None:
    plan = Plan(status=PlanStatus.INFEASIBLE, planner="hybrid", reason="SOC below reserve")
    path = fx.write_plan_mcap(
        tmp_path / "inf.mcap", scenario_id="i", plan=plan, terrain=hill_terrain()
    )
    data = read_mcap(path)
    assert set(data["channels"]) == {"/terrain/grid", "/terrain/mesh"}
    record = data["metadata"]["agpipe"]
    assert (record["status"], record["reason"], record["n_waypoints"]) == (
        "infeasible",
        "SOC below reserve",
        "0",
    )


def test_bad_inputs_are_refused(tmp_path: Path) -> None:
    terrain, plan = hill_terrain(), drive_fly_plan()
    with pytest.raises(ValueError, match="reserved"):
        fx.write_plan_mcap(
            tmp_path / "a.mcap",
            scenario_id="a",
            plan=plan,
            terrain=terrain,
            metadata={"status": "x"},
        )
    other = fx.build_terrain_scene(hill_terrain(rows=40))
    with pytest.raises(ValueError, match="another grid"):
        fx.write_plan_mcap(
            tmp_path / "b.mcap", scenario_id="b", plan=plan, terrain=terrain, scene=other
        )
    assert list(tmp_path.iterdir()) == []


def test_failed_write_leaves_no_half_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    terrain, plan = hill_terrain(), drive_fly_plan()
    target = tmp_path / "s.mcap"
    fx.write_plan_mcap(target, scenario_id="s", plan=plan, terrain=terrain)
    before = target.read_bytes()
    calls = {"n": 0}
    real_compress = _mcap._compress

    def failing_compress(*args: Any) -> bytes:
        calls["n"] += 1
        if calls["n"] > 1:  # after the static messages' chunk, in the timeline's
            raise RuntimeError("disk full (simulated)")
        return real_compress(*args)

    monkeypatch.setattr(_mcap, "_compress", failing_compress)
    with pytest.raises(RuntimeError, match="simulated"):
        fx.write_plan_mcap(target, scenario_id="s", plan=plan, terrain=terrain)
    assert calls["n"] == 2
    assert target.read_bytes() == before
    fresh = tmp_path / "new.mcap"
    with pytest.raises(RuntimeError, match="simulated"):
        fx.write_plan_mcap(fresh, scenario_id="s", plan=plan, terrain=terrain)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.mcap"]


def test_files_do_not_accumulate_sdk_channels(tmp_path: Path) -> None:
    # The SDK keeps every generic channel in a process-wide registry; a batch worker writing
    # hundreds of files must not grow it.
    import foxglove.channel

    terrain, plan = hill_terrain(), drive_fly_plan()
    scene = fx.build_terrain_scene(terrain)
    fx.write_plan_mcap(
        tmp_path / "0.mcap", scenario_id="0", plan=plan, terrain=terrain, scene=scene
    )
    before = len(foxglove.channel._channels_by_id)
    for i in range(1, 4):
        fx.write_plan_mcap(
            tmp_path / f"{i}.mcap", scenario_id=str(i), plan=plan, terrain=terrain, scene=scene
        )
    assert len(foxglove.channel._channels_by_id) == before


def test_layout_refers_to_written_topics(plan_file: Written) -> None:
    layout = json.loads((REPO / "layouts" / "agpipe-plan.json").read_text())
    configs = layout["configById"]
    kinds = {panel_id.split("!")[0] for panel_id in configs}
    assert {"3D", "map", "Plot"} <= kinds

    def leaves(node: Any) -> Iterator[str]:
        if isinstance(node, str):
            yield node
        else:
            yield from leaves(node["first"])
            yield from leaves(node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(configs)
    data = read_mcap(plan_file.path)
    three_d = next(v for k, v in configs.items() if k.startswith("3D!"))
    visible = {t for t, s in three_d["topics"].items() if s.get("visible")}
    assert {"/terrain/mesh", "/path", "/switch_points", "/robot/model"} <= visible
    assert three_d["topics"]["/terrain/grid"]["colorField"] == "elevation"
    assert set(three_d["topics"]) <= set(data["channels"])
    map_panel = next(v for k, v in configs.items() if k.startswith("map!"))
    assert map_panel["followTopic"] == "/location"
    plotted = [p["value"] for k, v in configs.items() if k.startswith("Plot!") for p in v["paths"]]
    assert {"/soc.soc", "/energy.energy_j", "/power.power_w"} <= set(plotted)
    band = documented_topics("", band=True)
    for value in plotted:
        topic, field = value.split(".", 1)
        if topic not in data["schemas"]:  # the SOC band: written for a plan with a band only
            assert "band" in band[topic]["written"] and band[topic]["schema"] == "agpipe.Soc"
            continue
        assert field in json.loads(data["schemas"][topic].data)["properties"]
