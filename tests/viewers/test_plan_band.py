"""A plan's SOC band in the viewer files, read back by the viewers' own readers: the MCAP's
``/soc_p05`` and ``/soc_p95`` by the TypeScript @mcap/core reader (and ``rerun mcap check``),
the .rrd's ``plots/soc/p05`` and ``plots/soc/p95`` by ``rerun.chunk.RrdReader`` (and
``rerun rrd verify``), each against the plan's timeline."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from agpipe.outputs import foxglove as fx
from agpipe.outputs import rerun as rrw
from agpipe.outputs.timeline import plan_track
from agpipe.types import Waypoints
from tests.outputs.scenes import banded_drive_fly_plan, hill_terrain
from tests.viewers.node_reader import install, read_mcap_with_node, rerun_cli
from tests.viewers.test_plan_files import check_plan_mcap


def banded() -> tuple[Waypoints, np.ndarray, np.ndarray]:
    plan = banded_drive_fly_plan()
    wp = plan.waypoints
    assert wp is not None and wp.soc_p05 is not None and wp.soc_p95 is not None
    return wp, wp.soc_p05, wp.soc_p95


def test_the_band_reads_back_from_the_mcap_in_the_typescript_reader(tmp_path: Path) -> None:
    root = install()
    plan = banded_drive_fly_plan()
    path = fx.write_plan_mcap(
        tmp_path / "b.mcap", scenario_id="b", plan=plan, terrain=hill_terrain()
    )
    wp, lo, hi = banded()
    check_plan_mcap(root, path, wp, 10.0)  # every documented topic, the band's included
    topics = read_mcap_with_node(root, path)["topics"]
    track = plan_track(wp)
    assert track.soc_p05 is not None and track.soc_p95 is not None
    for topic, values in (("/soc_p05", track.soc_p05), ("/soc_p95", track.soc_p95)):
        entry = topics[topic]
        assert (entry["schema"], entry["count"]) == (topics["/soc"]["schema"], len(track))
        assert entry["first"] == {"soc": 1.0}  # nothing spent yet: no spread
        assert entry["last"]["soc"] == pytest.approx(float(values[-1]), abs=1e-12)
    assert topics["/soc_p05"]["last"]["soc"] < topics["/soc"]["last"]["soc"]
    assert topics["/soc"]["last"]["soc"] < topics["/soc_p95"]["last"]["soc"]
    assert (float(lo[-1]), float(hi[-1])) == pytest.approx(
        (topics["/soc_p05"]["last"]["soc"], topics["/soc_p95"]["last"]["soc"])
    )
    rerun_cli("mcap", "check", "--full", path)


def test_the_band_reads_back_from_the_rrd(tmp_path: Path) -> None:
    plan = banded_drive_fly_plan()
    path = rrw.write_plan_rrd(
        tmp_path / "b.rrd", scenario_id="b", plan=plan, terrain=hill_terrain()
    )
    assert "verified without error" in rerun_cli("rrd", "verify", path)
    wp, _, _ = banded()
    track = plan_track(wp)
    series: dict[str, list[float]] = {}
    for chunk in RrdReader(path).stream().to_chunks():
        if chunk.entity_path.startswith("/plots/soc"):
            batch = chunk.to_record_batch().to_pydict()
            column = next(k for k in batch if k.endswith("Scalars:scalars"))
            series.setdefault(chunk.entity_path, []).extend(v[0] for v in batch[column])
    assert set(series) == {"/plots/soc", "/plots/soc/p05", "/plots/soc/p95"}
    assert track.soc_p05 is not None and track.soc_p95 is not None
    np.testing.assert_allclose(series["/plots/soc/p05"], track.soc_p05, rtol=0, atol=1e-12)
    np.testing.assert_allclose(series["/plots/soc/p95"], track.soc_p95, rtol=0, atol=1e-12)
    assert np.all(np.asarray(series["/plots/soc/p05"]) <= np.asarray(series["/plots/soc"]))


def test_agpipe_plan_writes_the_band_to_all_three_files(tmp_path: Path) -> None:
    """Through the real CLI: the band in the Parquet waypoints, the MCAP (TypeScript reader)
    and the .rrd (RrdReader) ends at the same values."""
    import pyarrow.parquet as pq

    from agpipe.config import save_robot
    from tests.cli.test_plan_risk import ACROSS_WALL, UNCERTAINTY, plan, robot, write_wall_tif

    root = install()
    write_wall_tif(tmp_path / "wall.tif")
    save_robot(robot().with_uncertainty(UNCERTAINTY), tmp_path / "robot.toml")
    result = plan(tmp_path, ACROSS_WALL, "v", "--mcap", "--rrd")
    assert result.exit_code == 0, result.output
    part = pq.read_table(tmp_path / "v" / "waypoints" / "scenario_id=v" / "part-0.parquet")
    lo, hi = (float(part.column(c).to_numpy()[-1]) for c in ("soc_p05", "soc_p95"))
    topics = read_mcap_with_node(root, tmp_path / "v" / "mcap" / "v.mcap")["topics"]
    assert topics["/soc_p05"]["count"] == topics["/soc"]["count"] > 2
    assert topics["/soc_p05"]["decode_errors"] == topics["/soc_p95"]["decode_errors"] == 0
    assert (topics["/soc_p05"]["last"]["soc"], topics["/soc_p95"]["last"]["soc"]) == (
        pytest.approx(lo, abs=1e-12),
        pytest.approx(hi, abs=1e-12),
    )
    rrd = tmp_path / "v" / "rerun" / "v.rrd"
    assert "verified without error" in rerun_cli("rrd", "verify", rrd)
    last: dict[str, float] = {}
    for chunk in RrdReader(rrd).stream().to_chunks():
        if chunk.entity_path in ("/plots/soc/p05", "/plots/soc/p95"):
            batch = chunk.to_record_batch().to_pydict()
            column = next(k for k in batch if k.endswith("Scalars:scalars"))
            last[chunk.entity_path] = batch[column][-1][0]
    assert last == {
        "/plots/soc/p05": pytest.approx(lo, abs=1e-12),
        "/plots/soc/p95": pytest.approx(hi, abs=1e-12),
    }
