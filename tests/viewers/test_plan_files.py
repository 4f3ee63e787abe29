"""Every plan MCAP and .rrd agpipe writes, read by the viewers' own readers: the TypeScript
@mcap/core reader with protobufjs under node (topics, schemas, message counts, time ranges,
every message decoded), ``rerun mcap check`` and ``rerun rrd verify``; and a one-hour plan at
the default 10 Hz playback rate stays under 10 MB."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rasterio.warp

from agpipe.outputs import foxglove as fx
from agpipe.outputs import rerun as rrw
from agpipe.outputs.timeline import plan_track
from agpipe.types import Plan, PlanStatus, Waypoints
from tests.outputs.scenes import drive_fly_plan, hill_terrain
from tests.viewers.node_reader import install, read_mcap_with_node, rerun_cli

SCHEMAS = Path(__file__).resolve().parents[2] / "schemas"
PER_SAMPLE = ("/robot/pose", "/tf", "/soc", "/energy", "/power", "/mode", "/location")


@pytest.fixture(scope="session")
def node_root() -> Path:
    return install()


def documented(*, band: bool = False) -> dict[str, dict[str, Any]]:
    """The documented topics of a plan file; the SOC band's only for a plan with a band."""
    doc = json.loads((SCHEMAS / "mcap_channels.json").read_text())
    return {
        t["topic"].replace("{prefix}", ""): t
        for t in doc["topics"]
        if band or "band" not in t["written"]
    }


def hour_plan() -> Plan:
    """One hour: a waypoint every 30 s (30-80 m cells at a rover's speed), 10 minutes flown."""
    n = 121
    x = 400_100.0 + np.linspace(0.0, 700.0, n)
    y = 3_779_500.0 + 150.0 * np.sin(np.linspace(0.0, 6.0, n))
    fly = np.zeros(n, dtype=bool)
    fly[40:60] = True
    t = np.arange(n) * 30.0
    e = np.arange(n) * 1000.0
    wp = Waypoints(
        x=x, y=y, z=520.0 + 40.0 * fly, fly=fly, t_s=t, energy_j=e, soc=1.0 - e / 1e7,
        row=np.zeros(n, np.int64), col=np.zeros(n, np.int64), level=np.zeros(n, np.int64),
    )  # fmt: skip
    return Plan(PlanStatus.OK, "hybrid", waypoints=wp, energy_j=e[-1], duration_s=t[-1])


def check_plan_mcap(root: Path, path: Path, wp: Waypoints, rate_hz: float) -> dict[str, Any]:
    data = read_mcap_with_node(root, path)
    topics = data["topics"]
    docs = documented(band=wp.soc_p05 is not None)
    assert set(topics) == set(docs)
    track = plan_track(wp, rate_hz=rate_hz)
    end_ns = fx.PLAN_EPOCH_NS + round(float(wp.t_s[-1]) * 1e9)
    for topic, entry in topics.items():
        doc = docs[topic]
        assert (entry["schema"], entry["message_encoding"]) == (
            doc["schema"],
            doc["message_encoding"],
        ), topic
        assert entry["decode_errors"] == 0, topic
        assert int(entry["first_ns"]) == fx.PLAN_EPOCH_NS, topic
        if topic in PER_SAMPLE or topic in ("/soc_p05", "/soc_p95"):
            assert entry["count"] == len(track), topic
            assert int(entry["last_ns"]) == end_ns, topic
        else:
            assert entry["count"] == 1, topic
    assert data["metadata"]["agpipe"]["rate_hz"] == repr(rate_hz)
    # protobufjs and JSON.parse read the bulk-encoded values exactly (first and last sample).
    for key, topic, values in (
        ("soc", "/soc", track.soc),
        ("energy_j", "/energy", track.energy_j),
        ("power_w", "/power", track.power_w),
    ):
        assert topics[topic]["first"][key] == values[0], topic
        assert topics[topic]["last"][key] == values[-1], topic
    assert topics["/robot/pose"]["last"]["pose"]["position"]["z"] == track.z[-1]
    stamp = topics["/tf"]["last"]["timestamp"]
    assert int(stamp["seconds"]) * 10**9 + stamp["nanos"] == end_ns
    return data


def test_plan_mcap_reads_in_the_typescript_reader(node_root: Path, tmp_path: Path) -> None:
    terrain, plan = hill_terrain(), drive_fly_plan()
    path = fx.write_plan_mcap(tmp_path / "p.mcap", scenario_id="p", plan=plan, terrain=terrain)
    assert plan.waypoints is not None
    data = check_plan_mcap(node_root, path, plan.waypoints, 10.0)
    fix = data["topics"]["/location"]["first"]
    lon, lat = rasterio.warp.transform(
        terrain.grid.crs, "EPSG:4326", [plan.waypoints.x[0]], [plan.waypoints.y[0]]
    )
    assert (fix["latitude"], fix["longitude"]) == pytest.approx((lat[0], lon[0]), abs=1e-9)
    assert data["topics"]["/soc"]["first"] == {"soc": 1.0}
    rerun_cli("mcap", "check", "--full", path)


def test_plan_rrd_verifies(tmp_path: Path) -> None:
    path = rrw.write_plan_rrd(
        tmp_path / "p.rrd", scenario_id="p", plan=drive_fly_plan(), terrain=hill_terrain()
    )
    assert "verified without error" in rerun_cli("rrd", "verify", path)


def test_one_hour_plan_at_10_hz_is_under_10_mb(node_root: Path, tmp_path: Path) -> None:
    plan, terrain = hour_plan(), hill_terrain()
    assert plan.waypoints is not None
    path = fx.write_plan_mcap(tmp_path / "hour.mcap", scenario_id="h", plan=plan, terrain=terrain)
    empty = Plan(PlanStatus.INFEASIBLE, "hybrid", reason="no path")
    bare = fx.write_plan_mcap(tmp_path / "bare.mcap", scenario_id="h", plan=empty, terrain=terrain)
    mb, terrain_mb = path.stat().st_size / 1e6, bare.stat().st_size / 1e6
    print(f"one-hour plan at 10 Hz: {mb:.2f} MB MCAP ({mb - terrain_mb:.2f} MB beyond the terrain)")
    assert mb < 10.0
    data = check_plan_mcap(node_root, path, plan.waypoints, 10.0)
    assert data["topics"]["/tf"]["count"] == 36_001
    rrd = rrw.write_plan_rrd(tmp_path / "hour.rrd", scenario_id="h", plan=plan, terrain=terrain)
    print(f"one-hour plan at 10 Hz: {rrd.stat().st_size / 1e6:.2f} MB .rrd")
    assert rrd.stat().st_size / 1e6 < 10.0
    rerun_cli("rrd", "verify", rrd)
