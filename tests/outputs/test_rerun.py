"""Rerun writer: every .rrd is read back with ``rerun.chunk.RrdReader``."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pytest
import rasterio.warp
from rerun.chunk import RrdReader

from agpipe.outputs import _scene
from agpipe.outputs import rerun as rrw
from agpipe.outputs.timeline import PathDrawing, Track
from agpipe.terrain.layers import derive_layers
from agpipe.types import Plan, PlanStatus, Terrain, Waypoints
from tests.outputs import scenes
from tests.outputs.scenes import UTM11, drive_fly_plan


def hill_terrain(rows: int = 60, cols: int = 80, cell: float = 10.0) -> Terrain:
    return scenes.hill_terrain(rows, cols, cell, nodata_corner=False)


def chunks_by_entity(path: Path, *, blueprint: bool = False) -> dict[str, list[dict[str, Any]]]:
    """Record batches of every chunk of the first recording (or blueprint), by entity path."""
    reader = RrdReader(path)
    store = reader.blueprints()[0] if blueprint else None
    out: dict[str, list[dict[str, Any]]] = {}
    for chunk in reader.stream(store=store).to_chunks():
        out.setdefault(chunk.entity_path, []).append(chunk.to_record_batch().to_pydict())
    return out


def column(chunks: list[dict[str, Any]], name: str) -> list[Any]:
    return [v for c in chunks for v in c[name]]


class Written(NamedTuple):
    path: Path
    plan: Plan
    wp: Waypoints


def waypoints(plan: Plan) -> Waypoints:
    assert plan.waypoints is not None
    return plan.waypoints


@pytest.fixture(scope="module")
def rrd_file(tmp_path_factory: pytest.TempPathFactory) -> Written:
    plan = drive_fly_plan()
    path = tmp_path_factory.mktemp("rrd") / "rerun" / "s1.rrd"
    written = rrw.write_plan_rrd(
        path,
        scenario_id="s1",
        plan=plan,
        terrain=hill_terrain(),
        metadata={"robot_file": "demo.toml"},
    )
    assert written == path
    return Written(path, plan, waypoints(plan))


def test_entities_and_one_recording(rrd_file: Written) -> None:
    path = rrd_file.path
    reader = RrdReader(path)
    assert [r.application_id for r in reader.recordings()] == ["agpipe"]
    assert len(reader.blueprints()) == 1
    entities = chunks_by_entity(path)
    expected = {
        "/world/terrain",
        "/world/path",
        "/world/switch_points",
        "/world/robot",
        "/plots/soc",
        "/plots/energy_j",
    }
    assert expected <= set(entities)


def test_series_are_the_plan_timeline_at_10_hz(rrd_file: Written) -> None:
    """SOC, energy, power and mode on the 10 Hz playback grid, against the waypoints
    interpolated in time (np.interp) and each edge's energy over its time."""
    path, wp = rrd_file.path, rrd_file.wp
    entities = chunks_by_entity(path)
    ticks = int(np.floor(wp.t_s[-1] * 10.0 + 1e-9)) + 1
    t = np.append(np.arange(ticks) / 10.0, wp.t_s[-1])
    edge = np.clip(np.searchsorted(wp.t_s, t, side="right") - 1, 0, len(wp) - 2)
    power = np.diff(wp.energy_j)[edge] / np.diff(wp.t_s)[edge]
    for entity, values in (
        ("/plots/soc", np.interp(t, wp.t_s, wp.soc)),
        ("/plots/energy_j", np.interp(t, wp.t_s, wp.energy_j)),
        ("/plots/power_w", power),
        ("/plots/mode", wp.fly[edge + 1].astype(float)),
    ):
        chunks = entities[entity]
        rows = sorted(
            zip(
                (t.value for t in column(chunks, rrw.TIMELINE)),
                column(chunks, "Scalars:scalars"),
                strict=True,
            )
        )
        assert [ns for ns, _ in rows] == np.rint(t * 1e9).astype(np.int64).tolist(), entity
        np.testing.assert_allclose([v for _, (v,) in rows], values, rtol=1e-12, atol=1e-12)
    robot = entities["/world/robot"]
    assert len(column(robot, "Points3D:positions")) == len(t)
    # The map view: the same samples in WGS 84 (rasterio as the oracle).
    geo = column(entities["/map/robot"], "GeoPoints:positions")
    assert len(geo) == len(t)
    lon, lat = rasterio.warp.transform(UTM11, "EPSG:4326", [wp.x[0]], [wp.y[0]])
    np.testing.assert_allclose(geo[0][0], [lat[0], lon[0]], atol=1e-9)


def test_terrain_path_and_switch_points(rrd_file: Written) -> None:
    path, plan, _ = rrd_file
    entities = chunks_by_entity(path)
    (mesh,) = entities["/world/terrain"]
    assert (
        len(mesh["Mesh3D:vertex_positions"][0]) == 60 * 80 == len(mesh["Mesh3D:vertex_colors"][0])
    )
    assert len(mesh["Mesh3D:triangle_indices"][0]) == 2 * 59 * 79
    (lines,) = entities["/world/path"]
    strips = lines["LineStrips3D:strips"][0]
    assert [len(s) for s in strips] == [10, 12, 11]  # the take-off drawn vertical
    assert lines["LineStrips3D:labels"][0] == ["drive", "fly", "drive"]
    to_rgb = [round(255 * c) for c in _scene.FLY_RGBA[:3]]
    fly_colour = lines["LineStrips3D:colors"][0][1]
    assert [(fly_colour >> s) & 0xFF for s in (24, 16, 8)] == to_rgb
    (switch,) = entities["/world/switch_points"]
    assert switch["Points3D:labels"][0] == ["takeoff 1", "landing 1"]
    np.testing.assert_allclose(
        switch["Points3D:positions"][0][0],
        [plan.switch_points[0].x - 400_000.0, plan.switch_points[0].y - 3_779_400.0, 520.0],
        atol=1e-3,
    )


def test_metadata_property(rrd_file: Written) -> None:
    path, plan, _ = rrd_file
    (props,) = chunks_by_entity(path)["/__properties/agpipe"]
    record = {k: v[0][0] for k, v in props.items() if k != "rerun.controls.RowId"}
    assert (record["scenario_id"], record["planner"], record["status"], record["reason"]) == (
        "s1",
        "hybrid",
        "ok",
        "",
    )
    assert json.loads(record["parameters"]) == plan.metadata
    assert record["robot_file"] == "demo.toml"
    assert "rerun-sdk" in json.loads(record["versions"])


def test_blueprint_puts_3d_view_beside_plots(rrd_file: Written) -> None:
    path = rrd_file.path
    bp = chunks_by_entity(path, blueprint=True)
    views = {
        e[1:]: (
            c[0]["ViewBlueprint:class_identifier"][0][0],
            c[0]["ViewBlueprint:space_origin"][0][0],
        )
        for e, c in bp.items()
        if e.startswith("/view/") and "ViewBlueprint:class_identifier" in c[0]
    }
    assert sorted(views.values()) == [
        ("3D", "/world"),
        ("Map", "/map"),
        ("TimeSeries", "/plots/energy_j"),
        ("TimeSeries", "/plots/mode"),
        ("TimeSeries", "/plots/power_w"),
        ("TimeSeries", "/plots/soc"),
    ]
    containers = {e[1:]: c[0] for e, c in bp.items() if e.startswith("/container/")}
    root = next(c for c in containers.values() if "ContainerBlueprint:col_shares" in c)
    assert root["ContainerBlueprint:container_kind"] == [[2]]  # horizontal
    left, right = root["ContainerBlueprint:contents"][0]
    # Left: the 3D view above the map view; right: the plots.
    assert containers[left]["ContainerBlueprint:container_kind"] == [[3]]  # vertical
    assert [views[v][0] for v in containers[left]["ContainerBlueprint:contents"][0]] == [
        "3D",
        "Map",
    ]
    assert containers[right]["ContainerBlueprint:container_kind"] == [[3]]  # vertical
    assert {views[v][0] for v in containers[right]["ContainerBlueprint:contents"][0]} == {
        "TimeSeries"
    }


def test_large_dem_mesh_is_downsampled(tmp_path: Path) -> None:
    path = rrw.write_plan_rrd(
        tmp_path / "big.rrd",
        scenario_id="b",
        plan=drive_fly_plan(),
        terrain=hill_terrain(rows=600, cols=520, cell=2.0),
    )
    (mesh,) = chunks_by_entity(path)["/world/terrain"]
    assert len(mesh["Mesh3D:vertex_positions"][0]) == 200 * 174  # factor 3, at most 256 a side


def test_layers_add_a_hidden_slope_mesh(tmp_path: Path) -> None:
    terrain = hill_terrain()
    layers = derive_layers(terrain)
    path = rrw.write_plan_rrd(
        tmp_path / "l.rrd", scenario_id="l", plan=drive_fly_plan(), terrain=terrain, layers=layers
    )
    entities = chunks_by_entity(path)
    (elevation,), (slope,) = entities["/world/terrain"], entities["/world/terrain_slope"]
    assert slope["Mesh3D:vertex_positions"] == elevation["Mesh3D:vertex_positions"]
    assert slope["Mesh3D:vertex_colors"] != elevation["Mesh3D:vertex_colors"]
    hidden = {
        e.split("/overrides/")[1]: c[0]["EntityBehavior:visible"]
        for e, c in chunks_by_entity(path, blueprint=True).items()
        if "/overrides/" in e
    }
    assert hidden == {"world/terrain_slope/visualizers": [[False]]}


def test_prefixed_paths_share_plot_views(tmp_path: Path) -> None:
    terrain, plan = hill_terrain(), drive_fly_plan()
    wp = waypoints(plan)
    frame = _scene.MapFrame.of_grid(terrain.grid)
    path = tmp_path / "compare.rrd"
    with rrw.open_rrd_atomic(path, recording_name="cmp", blueprint=rrw.plan_blueprint()) as rec:
        rrw.log_terrain_entities(rec, terrain, frame=frame)
        for prefix, soc in (("plan", wp.soc), ("real", wp.soc - 0.02)):
            samples = Track(wp.t_s, wp.x, wp.y, wp.z, wp.fly, soc, wp.energy_j)
            rrw.log_path_entities(rec, prefix, PathDrawing(samples, 20.0), frame=frame)
    entities = chunks_by_entity(path)
    assert {"/world/plan/path", "/world/real/path", "/plots/soc/plan", "/plots/soc/real"} <= set(
        entities
    )
    real = sorted(
        zip(
            column(entities["/plots/soc/real"], rrw.TIMELINE),
            column(entities["/plots/soc/real"], "Scalars:scalars"),
            strict=True,
        )
    )
    assert [v for _, (v,) in real] == (wp.soc - 0.02).tolist()


def test_failed_write_leaves_no_half_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    terrain, plan = hill_terrain(), drive_fly_plan()
    target = tmp_path / "s.rrd"
    rrw.write_plan_rrd(target, scenario_id="s", plan=plan, terrain=terrain)
    before = target.read_bytes()

    def failing(*args: Any, **kwargs: Any) -> dict[str, int]:
        raise RuntimeError("disk full (simulated)")  # after the terrain mesh was logged

    monkeypatch.setattr(rrw, "log_path_entities", failing)
    with pytest.raises(RuntimeError, match="simulated"):
        rrw.write_plan_rrd(target, scenario_id="s", plan=plan, terrain=terrain)
    assert target.read_bytes() == before
    with pytest.raises(RuntimeError, match="simulated"):
        rrw.write_plan_rrd(tmp_path / "new.rrd", scenario_id="s", plan=plan, terrain=terrain)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.rrd"]


def test_plan_without_waypoints_writes_terrain_and_reason(tmp_path: Path) -> None:
    plan = Plan(status=PlanStatus.INFEASIBLE, planner="hybrid", reason="SOC below reserve")
    path = rrw.write_plan_rrd(
        tmp_path / "i.rrd", scenario_id="i", plan=plan, terrain=hill_terrain()
    )
    entities = chunks_by_entity(path)
    assert "/world/terrain" in entities
    assert not {"/world/path", "/plots/soc"} & set(entities)
    (props,) = entities["/__properties/agpipe"]
    assert (props["status"][0][0], props["reason"][0][0]) == ("infeasible", "SOC below reserve")


def test_files_do_not_accumulate_sdk_threads(tmp_path: Path) -> None:
    # The SDK never frees a recording's threads unless told to; a batch worker writing hundreds
    # of files must not grow.
    tasks = Path("/proc/self/task")
    if not tasks.is_dir():
        pytest.skip("needs /proc to count threads")
    terrain, plan = hill_terrain(rows=20, cols=20), drive_fly_plan()
    for i in range(2):
        rrw.write_plan_rrd(tmp_path / f"{i}.rrd", scenario_id=str(i), plan=plan, terrain=terrain)
    before = len(list(tasks.iterdir()))
    for i in range(2, 8):
        rrw.write_plan_rrd(tmp_path / f"{i}.rrd", scenario_id=str(i), plan=plan, terrain=terrain)
    assert len(list(tasks.iterdir())) <= before


def test_sdk_misuse_raises_instead_of_writing_a_partial_file(tmp_path: Path) -> None:
    target = tmp_path / "bad.rrd"
    with (
        pytest.raises(ValueError),
        rrw.open_rrd_atomic(target, recording_name="bad", blueprint=rrw.plan_blueprint()) as rec,
    ):
        rec.log("world/bad", rrd_points_of_wrong_shape())
    assert not target.exists()


def rrd_points_of_wrong_shape() -> Any:
    import rerun as rr

    return rr.Points3D(np.zeros((4, 2, 2)))


def test_rerun_cli_verifies_the_file(rrd_file: Written) -> None:
    cli = shutil.which("rerun", path=str(Path(sys.executable).parent))
    if cli is None:
        pytest.skip("the rerun CLI is not installed beside this Python")
    # CI=1 keeps the CLI from setting up usage analytics in the user's config folder.
    result = subprocess.run(
        [cli, "rrd", "verify", str(rrd_file.path)],
        capture_output=True,
        text=True,
        timeout=120,
        env=os.environ | {"CI": "1"},
    )
    assert result.returncode == 0, result.stderr
