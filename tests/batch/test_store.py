"""Per-scenario records, the input hash used by --resume, the lock and pruning."""

from __future__ import annotations

import math
import os
import shutil
from pathlib import Path

import pytest

from agpipe.batch import InputHasher, ResultStore, StoredResult, mcap_path
from agpipe.errors import OutputError
from agpipe.outputs.parquet import waypoints_path
from agpipe.outputs.schema import arrow_schema
from agpipe.scenario import Scenario
from tests.batch.files import NE, SW, Inputs, hill_and_plateau, write_dem


def scenario(inputs: Inputs, dem: Path | None = None, **extra: object) -> Scenario:
    return Scenario("a", dem or inputs.dem, *SW, *NE, **extra)  # type: ignore[arg-type]


def test_hash_agrees_with_scenario_input_hash(inputs: Inputs) -> None:
    hasher = InputHasher()
    for sc in (scenario(inputs), scenario(inputs, robot=inputs.robot, seed=3, soc0=0.8)):
        assert hasher(sc) == sc.input_hash()


def test_hash_follows_the_dem_and_robot_contents(inputs: Inputs, tmp_path: Path) -> None:
    dem = shutil.copy(inputs.dem, tmp_path / "dem.tif")
    robot = Path(shutil.copy(inputs.robot, tmp_path / "robot.toml"))
    sc = scenario(inputs, Path(dem), robot=robot)
    hasher = InputHasher()
    before = hasher(sc)
    assert hasher(sc) == before
    write_dem(Path(dem), hill_and_plateau(hill_m=31.0))
    after_dem = hasher(sc)
    assert after_dem != before
    robot.write_text(robot.read_text().replace("test-robot", "other-robot"))
    # Same size and (on a coarse clock) possibly the same mtime: force a different mtime.
    st = robot.stat()
    os.utime(robot, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000))
    assert hasher(sc) not in {before, after_dem}
    assert hasher(scenario(inputs, Path(dem), robot=robot, seed=1)) != hasher(sc)


def stored(sid: str = "a", status: str = "ok", **flags: bool) -> StoredResult:
    summary: dict[str, object] = {name: 0 for name in arrow_schema("summary").names}
    summary |= {"scenario_id": sid, "status": status, "reason": "", "energy_j": math.nan}
    point = {name: 0 for name in arrow_schema("switch_points").names} | {"x": 1.5}
    values = {"has_waypoints": True, "has_mcap": True, "has_rrd": False, "final": True} | flags
    return StoredResult(sid, "h1", summary, (point,), **values)


def test_record_round_trip_keeps_nan(tmp_path: Path) -> None:
    store = ResultStore(tmp_path)
    store.save(stored())
    back = store.load("a")
    assert back is not None
    assert math.isnan(back.summary["energy_j"])
    assert back.switch_points == stored().switch_points and back.switch_points[0]["x"] == 1.5
    assert (back.input_hash, back.has_mcap, back.has_rrd, back.final) == ("h1", True, False, True)
    store.record_path("a").write_text("{not json")
    assert store.load("a") is None
    # A record from before a schema change is planned again, not trusted.
    old = stored()
    del old.summary["expansions"]
    store.save(old)
    assert store.load("a") is None
    assert store.load("never") is None


def test_is_current_needs_same_hash_final_result_and_files(tmp_path: Path) -> None:
    store = ResultStore(tmp_path)
    rec = stored()
    assert not store.is_current(rec, "h1", mcap=True, rrd=False)  # files missing
    waypoints_path(tmp_path, "a").parent.mkdir(parents=True)
    waypoints_path(tmp_path, "a").write_bytes(b"x")
    mcap_path(tmp_path, "a").parent.mkdir()
    mcap_path(tmp_path, "a").write_bytes(b"x")
    assert store.is_current(rec, "h1", mcap=True, rrd=False)
    assert not store.is_current(rec, "h2", mcap=True, rrd=False)
    assert not store.is_current(rec, "h1", mcap=True, rrd=True)  # no rrd was written
    assert not store.is_current(stored(final=False), "h1", mcap=False, rrd=False)
    assert store.is_current(
        stored(status="infeasible", has_waypoints=False), "h1", mcap=False, rrd=False
    )


def test_prune_removes_only_scenarios_not_kept(tmp_path: Path) -> None:
    store = ResultStore(tmp_path)
    for sid in ("keep", "gone"):
        store.save(stored(sid))
        waypoints_path(tmp_path, sid).parent.mkdir(parents=True)
        waypoints_path(tmp_path, sid).write_bytes(b"x")
    assert store.prune({"keep"}) == ["gone"]
    assert store.load("keep") is not None and waypoints_path(tmp_path, "keep").is_file()
    assert store.load("gone") is None and not waypoints_path(tmp_path, "gone").parent.exists()


def test_lock_refuses_a_second_batch(tmp_path: Path) -> None:
    store = ResultStore(tmp_path)
    second = ResultStore(tmp_path)
    with (
        store.locked(),
        pytest.raises(OutputError, match="another agpipe process is writing this folder"),
        second.locked(),
    ):
        pass
    with store.locked():  # released
        pass


def test_sweep_removes_leftover_temporaries(tmp_path: Path) -> None:
    store = ResultStore(tmp_path)
    store.save(stored())
    leftover = store.results_dir / ".a.json.123.tmp"
    leftover.write_bytes(b"half")
    assert store.sweep_temporaries() == 1
    assert not leftover.exists() and store.load("a") is not None
