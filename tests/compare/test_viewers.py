"""compare.mcap and compare.rrd read back (mcap reader, rerun.chunk.RrdReader): /plan/* and
/real/* channels on one time line with both SOC and power series."""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from rerun.chunk import RrdReader

from tests.compare.conftest import Compared, Scene


def read_mcap(
    path: Path,
) -> tuple[
    dict[str, tuple[str, str]], dict[str, list[tuple[int, bytes]]], dict[str, dict[str, str]]
]:
    """topic -> (schema name, message encoding), topic -> [(log time, data)], metadata."""
    channels: dict[str, tuple[str, str]] = {}
    messages: dict[str, list[tuple[int, bytes]]] = defaultdict(list)
    with path.open("rb") as fh:
        reader = make_reader(fh)
        for schema, channel, message in reader.iter_messages():
            assert schema is not None
            channels[channel.topic] = (schema.name, channel.message_encoding)
            messages[channel.topic].append((message.log_time, message.data))
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return channels, dict(messages), metadata


def json_series(messages: list[tuple[int, bytes]], key: str) -> tuple[np.ndarray, np.ndarray]:
    t = np.array([t for t, _ in messages], dtype=np.int64)
    v = np.array([json.loads(d)[key] for _, d in messages], dtype=float)
    return t, v


def test_compare_mcap_has_plan_and_real_channels_on_one_time_line(
    scene: Scene, same_robot: Compared
) -> None:
    path = same_robot.result.out_dir / "compare.mcap"
    channels, messages, metadata = read_mcap(path)
    expected = {
        "/terrain/grid": "foxglove.Grid",
        "/terrain/mesh": "foxglove.SceneUpdate",
        "/plan/path": "foxglove.SceneUpdate",
        "/real/path": "foxglove.SceneUpdate",
        "/plan/tf": "foxglove.FrameTransform",
        "/real/tf": "foxglove.FrameTransform",
        "/plan/location": "foxglove.LocationFix",
        "/real/location": "foxglove.LocationFix",
        "/plan/soc": "agpipe.Soc",
        "/real/soc": "agpipe.Soc",
        "/plan/power": "agpipe.Power",
        "/real/power": "agpipe.Power",
        "/plan/energy": "agpipe.Energy",
        "/real/energy": "agpipe.Energy",
        "/real/cross_track": "agpipe.CrossTrack",
    }
    for topic, schema in expected.items():
        assert channels[topic][0] == schema, topic
    assert channels["/plan/soc"][1] == "json" and channels["/plan/tf"][1] == "protobuf"
    wp = scene.planned.plan.waypoints
    assert wp is not None
    record = metadata["agpipe"]
    t0 = int(record["time_origin_ns"])
    # Plan SOC: the plan's timeline at 10 Hz from t0, the waypoints interpolated in time.
    t, soc = json_series(messages["/plan/soc"], "soc")
    t_s = (t - t0) / 1e9
    np.testing.assert_allclose(np.diff(t_s)[:-1], 0.1, atol=1e-9)
    assert t_s[-1] == pytest.approx(wp.t_s[-1], abs=1e-9)
    assert soc == pytest.approx(np.interp(t_s, wp.t_s, wp.soc))
    # Both robots on one playback grid: pose rates within a factor of 2 (here equal).
    rates = {}
    for who in ("plan", "real"):
        stamps = np.array([ts for ts, _ in messages[f"/{who}/robot/pose"]], dtype=np.int64)
        rates[who] = (len(stamps) - 1) / ((stamps[-1] - stamps[0]) / 1e9)
    print(f"pose rates in compare.mcap: {rates}")
    assert 0.5 < rates["plan"] / rates["real"] < 2.0
    # The differences: the same robot stays within a cell of the plan at the same time.
    _, position_error = json_series(messages["/diff/position"], "position_error_m")
    print(
        f"position error: median {np.median(position_error):.2f} m, "
        f"max {position_error.max():.2f} m"
    )
    assert (
        np.median(position_error) < 2.0
        and position_error.max() < 2 * scene.planned.grid.cell_size_m
    )
    _, energy_error = json_series(messages["/diff/energy"], "energy_error_j")
    m = same_robot.result.metrics
    assert abs(energy_error[-1]) < 0.02 * m.energy_predicted_j
    _, soc_error = json_series(messages["/diff/soc"], "soc_error")
    assert np.max(np.abs(soc_error)) < 0.01
    # Real SOC and power: measured values over the same span of time.
    t_real, soc_real = json_series(messages["/real/soc"], "soc")
    assert t_real[0] >= t0 and abs(t_real[-1] - t[-1]) < 2e9
    assert np.all(np.isfinite(soc_real))
    assert soc_real[-1] == pytest.approx(same_robot.result.metrics.soc_final_measured, abs=1e-4)
    assert np.max(np.abs(soc_real - np.interp(t_real, t, soc))) < 0.005
    _, p_real = json_series(messages["/real/power"], "power_w")
    _, p_plan = json_series(messages["/plan/power"], "power_w")
    assert p_real.max() == pytest.approx(p_plan.max(), rel=0.05)  # flight power, both
    assert len(messages["/real/power"]) > 1000  # the 10 Hz battery samples
    _, cross = json_series(messages["/real/cross_track"], "cross_track_m")
    assert cross.max() <= same_robot.result.metrics.cross_track_max_m + 1e-9
    metrics = json.loads(record["metrics"])
    assert metrics["energy_error_pct"] == pytest.approx(same_robot.result.metrics.energy_error_pct)
    assert record["position_source"] == "odometry"


def chunks_by_entity(path: Path, *, blueprint: bool = False) -> dict[str, list[dict[str, Any]]]:
    reader = RrdReader(path)
    store = reader.blueprints()[0] if blueprint else None
    out: dict[str, list[dict[str, Any]]] = {}
    for chunk in reader.stream(store=store).to_chunks():
        out.setdefault(chunk.entity_path, []).append(chunk.to_record_batch().to_pydict())
    return out


def scalars(chunks: list[dict[str, Any]]) -> tuple[list[int], list[float]]:
    rows = sorted(
        (t.value, v[0])
        for c in chunks
        for t, v in zip(c["time"], c["Scalars:scalars"], strict=True)
    )
    return [t for t, _ in rows], [v for _, v in rows]


def test_compare_rrd_has_terrain_both_paths_and_both_series(
    scene: Scene, same_robot: Compared
) -> None:
    path = same_robot.result.out_dir / "compare.rrd"
    reader = RrdReader(path)
    assert [r.application_id for r in reader.recordings()] == ["agpipe"]
    entities = chunks_by_entity(path)
    for entity in (
        "/world/terrain",
        "/world/plan/path",
        "/world/real/path",
        "/world/plan/robot",
        "/world/real/robot",
        "/world/plan/switch_points",
        "/plots/soc/plan",
        "/plots/soc/real",
        "/plots/power_w/plan",
        "/plots/power_w/real",
        "/plots/energy_j/plan",
        "/plots/energy_j/real",
        "/plots/cross_track_m/real",
        "/plots/mode/plan",
        "/plots/mode/real",
        "/plots/error/position_m",
        "/plots/error/soc",
        "/plots/error/energy_j",
        "/map/plan/path",
        "/map/real/robot",
    ):
        assert entity in entities, entity
    wp = scene.planned.plan.waypoints
    assert wp is not None
    t_plan, soc_plan = scalars(entities["/plots/soc/plan"])
    assert soc_plan == pytest.approx(np.interp(np.array(t_plan) / 1e9, wp.t_s, wp.soc))
    assert len(t_plan) > 10 * len(wp)
    t_real, soc_real = scalars(entities["/plots/soc/real"])
    assert t_real[0] >= 0 and abs(t_real[-1] - t_plan[-1]) < 2e9
    assert soc_real[-1] == pytest.approx(same_robot.result.metrics.soc_final_measured, abs=1e-4)
    _, power_real = scalars(entities["/plots/power_w/real"])
    _, power_plan = scalars(entities["/plots/power_w/plan"])
    assert max(power_real) == pytest.approx(max(power_plan), rel=0.05)
    # The blueprint: the 3D view of /world beside the time-series views.
    bp = chunks_by_entity(path, blueprint=True)
    views = sorted(
        (c[0]["ViewBlueprint:class_identifier"][0][0], c[0]["ViewBlueprint:space_origin"][0][0])
        for e, c in bp.items()
        if e.startswith("/view/") and "ViewBlueprint:class_identifier" in c[0]
    )
    assert views == [
        ("3D", "/world"),
        ("Map", "/map"),
        ("TimeSeries", "/plots/cross_track_m"),
        ("TimeSeries", "/plots/energy_j"),
        ("TimeSeries", "/plots/error/energy_j"),
        ("TimeSeries", "/plots/error/position_m"),
        ("TimeSeries", "/plots/error/soc"),
        ("TimeSeries", "/plots/mode"),
        ("TimeSeries", "/plots/power_w"),
        ("TimeSeries", "/plots/soc"),
    ]


def test_every_compare_topic_is_documented(same_robot: Compared) -> None:
    schemas = Path(__file__).resolve().parents[2] / "schemas"
    plan_doc = json.loads((schemas / "mcap_channels.json").read_text())
    compare_doc = json.loads((schemas / "compare_channels.json").read_text())
    documented: dict[str, str] = {}
    for t in plan_doc["topics"]:
        for prefix in compare_doc["prefixes"] if t["prefixed"] else [""]:
            documented[t["topic"].replace("{prefix}", prefix)] = t["schema"]
    documented |= {t["topic"]: t["schema"] for t in compare_doc["topics"]}
    channels, _, metadata = read_mcap(same_robot.result.out_dir / "compare.mcap")
    for topic, (schema, _) in channels.items():
        assert documented.get(topic) == schema, topic
    for key in ("kind", "metrics", "notes", "align_mode", "position_source", "time_origin_ns"):
        assert key in metadata["agpipe"]


@pytest.fixture(scope="module")
def node_root() -> Path:
    from tests.viewers.node_reader import install

    return install()


def test_compare_mcap_and_rrd_read_in_the_viewers_readers(
    scene: Scene, same_robot: Compared, halfway: Compared, node_root: Path
) -> None:
    """compare.mcap through @mcap/core + protobufjs (what Foxglove and Lichtblick run):
    every topic documented, every message decoded, the plan and the real robot at the same
    playback rate over their own time spans, the differences over the compared part; the
    .rrd through ``rerun rrd verify`` and the MCAP through ``rerun mcap check``. The
    simulator's ROS 2 MCAP bag reads in the same reader."""
    from tests.viewers.node_reader import read_mcap_with_node, rerun_cli

    wp = scene.planned.plan.waypoints
    assert wp is not None
    for compared in (same_robot, halfway):
        out = compared.result.out_dir
        data = read_mcap_with_node(node_root, out / "compare.mcap")
        topics = data["topics"]
        channels, _, metadata = read_mcap(out / "compare.mcap")
        assert {t: (e["schema"], e["message_encoding"]) for t, e in topics.items()} == channels
        assert all(e["decode_errors"] == 0 for e in topics.values())
        t0 = int(data["metadata"]["agpipe"]["time_origin_ns"])
        assert data["metadata"]["agpipe"]["time_origin_clock"] == "utc"

        def span(topic: str, topics: Any = topics, t0: int = t0) -> tuple[float, float, int]:
            e = topics[topic]
            return (int(e["first_ns"]) - t0) / 1e9, (int(e["last_ns"]) - t0) / 1e9, e["count"]

        p0, p1, pn = span("/plan/robot/pose")
        assert (p0, p1) == (0.0, pytest.approx(wp.t_s[-1], abs=1e-6))
        assert pn == pytest.approx(wp.t_s[-1] * 10.0, abs=2)
        r0, r1, rn = span("/real/robot/pose")
        m = compared.result.metrics
        assert m is not None
        assert 0.0 <= r0 < 0.2 and r1 == pytest.approx(m.duration_run_s, abs=0.2)
        plan_rate, real_rate = (pn - 1) / (p1 - p0), (rn - 1) / (r1 - r0)
        assert 0.5 < plan_rate / real_rate < 2.0
        # The differences: on the real samples, within the plan's time.
        d0, d1, dn = span("/diff/position")
        assert d0 == r0 and d1 <= p1 + 1e-6 and dn == min(rn, round((p1 - r0) * 10.0) + 1)
        for topic in ("/plan/soc", "/plan/power", "/plan/mode", "/plan/tf", "/plan/location"):
            assert topics[topic]["count"] == pn, topic
        for topic in ("/real/soc", "/real/energy", "/real/mode", "/real/tf"):
            assert topics[topic]["count"] == rn, topic
        assert metadata["agpipe"]["rate_hz"] == "10.0"
        rerun_cli("mcap", "check", "--full", out / "compare.mcap")
        assert "verified without error" in rerun_cli("rrd", "verify", out / "compare.rrd")
    bag = read_mcap_with_node(node_root, next(halfway.run.glob("*.mcap")))
    assert {"/odom", "/battery", "/mode"} <= set(bag["topics"])
    assert bag["topics"]["/odom"]["schema"] == "nav_msgs/msg/Odometry"
    assert bag["topics"]["/odom"]["count"] > 100


def test_compare_layout_shows_plan_and_run_side_by_side(same_robot: Compared) -> None:
    """layouts/agpipe-compare.json: every panel placed, every topic and field it names is in
    compare.mcap, plan and run in the 3D, map, SOC, power and mode panels."""
    repo = Path(__file__).resolve().parents[2]
    layout = json.loads((repo / "layouts" / "agpipe-compare.json").read_text())
    configs = layout["configById"]

    def leaves(node: Any) -> list[str]:
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(configs)
    out = same_robot.result.out_dir / "compare.mcap"
    channels, messages, _ = read_mcap(out)
    with out.open("rb") as fh:
        schemas = {c.topic: s for s, c, _ in make_reader(fh).iter_messages()}
    three_d = next(v for k, v in configs.items() if k.startswith("3D!"))
    assert set(three_d["topics"]) <= set(channels)
    visible = {t for t, s in three_d["topics"].items() if s.get("visible")}
    assert {"/plan/path", "/real/path", "/plan/robot/model", "/real/robot/model"} <= visible
    children = {"real/base_link", "plan/base_link"}
    assert three_d["followTf"] in children
    map_panel = next(v for k, v in configs.items() if k.startswith("map!"))
    assert map_panel["followTopic"] in channels
    assert set(map_panel["topicColors"]) == {"/plan/location", "/real/location"}
    values = [
        p["value"]
        for k, v in configs.items()
        if k.startswith(("Plot!", "StateTransitions!"))
        for p in v["paths"]
    ]
    for needed in ("soc.soc", "power.power_w", "mode.mode"):
        assert {f"/plan/{needed}", f"/real/{needed}"} <= set(values), needed
    for value in values:
        topic, field = value.split(".", 1)
        assert topic in messages, value
        assert field in json.loads(schemas[topic].data)["properties"], value
