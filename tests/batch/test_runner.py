"""The batch loop on a local process pool: statuses, layout, resume, worker crashes."""

from __future__ import annotations

import json
import os
import shutil
import signal
from functools import partial
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.dataset as ds
import pyarrow.parquet as pq
import pytest
from mcap.reader import make_reader

from agpipe.batch import BatchOptions, ProcessPool, RowOutcome, WorkerCrashError, run_batch
from agpipe.outputs.schema import check_table
from tests.batch.crashing import kill_worker_on_boom
from tests.batch.files import (
    BAD_REASONS,
    COLUMNS,
    NE,
    SW,
    Inputs,
    Reference,
    bad_rows,
    comparable,
    good_rows,
    many_rows,
    mtimes,
    read_summary,
    row,
    write_csv,
)

EXPECTED_STATUS = {"s01": "ok", "s02": "ok", "s03": "infeasible", "s04": "ok", "s05": "ok"}


def test_mixed_csv_gives_one_summary_row_per_input_row(inputs: Inputs, tmp_path: Path) -> None:
    out = tmp_path / "out"
    report = run_batch(inputs.mixed_csv, out, partial(ProcessPool, 2), BatchOptions())
    summary = read_summary(out)
    rows = good_rows() + bad_rows()
    # Sorted by id; the two rows of the duplicated id s01 in CSV order (a stable sort).
    order = sorted(range(len(rows)), key=lambda i: str(rows[i]["scenario_id"]))
    assert [r["scenario_id"] for r in summary] == [rows[i]["scenario_id"] for i in order]
    n_good = len(good_rows())
    for i, r in zip(order, summary, strict=True):
        if i < n_good:
            assert r["status"] == EXPECTED_STATUS[r["scenario_id"]], r["reason"]
            assert (r["reason"] == "") == (r["status"] == "ok")
        else:
            assert r["status"] == "error"
            assert BAD_REASONS[r["scenario_id"]] in r["reason"], r["reason"]
    assert report.counts() == {"ok": 4, "infeasible": 1, "error": len(bad_rows())}
    assert not report.all_ok and not report.interrupted
    by_id = {r["scenario_id"]: r for i, r in zip(order, summary, strict=True) if i < n_good}
    assert by_id["s04"]["robot"] == "test-robot"
    assert by_id["s02"]["n_switches"] > 0 and by_id["s04"]["fly_distance_m"] > 0
    assert by_id["s01"]["input_hash"] and by_id["s01"]["dem"] == str(inputs.dem)


def test_outputs_conform_to_the_schemas_and_match_each_other(
    inputs: Inputs, tmp_path: Path
) -> None:
    out = tmp_path / "out"
    run_batch(inputs.mixed_csv, out, partial(ProcessPool, 2), BatchOptions())
    summary_table = pq.read_table(out / "summary.parquet")
    assert check_table(summary_table, "summary") == []
    switch_table = pq.read_table(out / "switch_points.parquet")
    assert check_table(switch_table, "switch_points") == []
    summary = summary_table.to_pylist()
    ok_ids = sorted(r["scenario_id"] for r in summary if r["status"] == "ok")
    waypoints = ds.dataset(out / "waypoints", partitioning="hive").to_table()
    assert sorted(set(waypoints.column("scenario_id").to_pylist())) == ok_ids
    for sid in ok_ids:
        part = pq.read_table(out / "waypoints" / f"scenario_id={sid}" / "part-0.parquet")
        assert check_table(part, "waypoints") == []
        (srow,) = [r for r in summary if r["scenario_id"] == sid and r["status"] == "ok"]
        assert part.column("soc").to_pylist()[-1] == srow["soc_final"]
        assert part.column("energy_j").to_pylist()[-1] == srow["energy_j"]
        n_switch = sum(1 for s in switch_table.column("scenario_id").to_pylist() if s == sid)
        assert n_switch == srow["n_switches"]
        check_mcap(out / "mcap" / f"{sid}.mcap", part, srow)
    infeasible = [r["scenario_id"] for r in summary if r["status"] == "infeasible"]
    assert infeasible == ["s03"] and (out / "mcap" / "s03.mcap").is_file()
    assert sorted(p.stem for p in (out / "mcap").iterdir()) == sorted([*ok_ids, "s03"])


def check_mcap(path: Path, part: pa.Table, summary_row: dict[str, object]) -> None:
    """The MCAP reads back, its /soc series is the waypoints' SOC on the 10 Hz playback
    timeline (interpolated in time), its metadata names the scenario's input hash."""
    with path.open("rb") as fh:
        reader = make_reader(fh)
        got = [
            (m.log_time, json.loads(m.data)["soc"])
            for _, ch, m in reader.iter_messages(topics=["/soc"])
        ]
        (meta,) = [m for m in reader.iter_metadata() if m.name == "agpipe"]
    t_s = (np.array([t for t, _ in got]) - int(meta.metadata["time_origin_ns"])) / 1e9
    wp_t, soc = part.column("t_s").to_numpy(), part.column("soc").to_numpy()
    assert t_s[-1] == pytest.approx(wp_t[-1], abs=1e-9)
    np.testing.assert_allclose([v for _, v in got], np.interp(t_s, wp_t, soc), atol=1e-12)
    assert meta.metadata["input_hash"] == summary_row["input_hash"]
    assert meta.metadata["scenario_id"] == summary_row["scenario_id"]


def test_unsafe_ids_never_write_outside_the_output_folder(inputs: Inputs, tmp_path: Path) -> None:
    work = tmp_path / "work"
    work.mkdir()
    shutil.copy(inputs.dem, work / "dem.tif")
    ids = ["../x", "a/b", "..", "../../etc/y", "ok1"]
    csv = write_csv(work / "s.csv", [row(sid, SW, NE) for sid in ids], COLUMNS)
    out = work / "deep" / "out"
    before = {p for p in tmp_path.rglob("*")}
    run_batch(csv, out, partial(ProcessPool, 1), BatchOptions())
    created = {p for p in tmp_path.rglob("*")} - before
    assert created and all(out == p or out in p.parents or p == out.parent for p in created)
    names = {p.name for p in created}
    assert "x.json" not in names and "scenario_id=a" not in names and "x.mcap" not in names
    statuses = [(r["scenario_id"], r["status"]) for r in read_summary(out)]
    assert statuses == [(i, "ok" if i == "ok1" else "error") for i in sorted(ids)]


def test_each_worker_loads_the_dem_once(reference: Reference) -> None:
    timings = [r.timing for r in reference.report.rows if r.timing is not None]
    assert len(timings) == len(many_rows())
    workers = {t.worker for t in timings}
    loads = [t for t in timings if t.loaded_terrain]
    assert len(loads) == len(workers)
    assert all(t.task_index == 0 for t in loads)


class InterruptAfter:
    """Observer that sends this process SIGINT (Ctrl-C) after ``n`` planned scenarios."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.planned = 0
        self.interrupted_with: int | None = None

    def started(self, total: int, to_plan: int, where: str) -> None:
        pass

    def row_done(self, row: RowOutcome) -> None:
        if row.source == "planned":
            self.planned += 1
            if self.planned == self.n:
                os.kill(os.getpid(), signal.SIGINT)

    def interrupted(self, running: int) -> None:
        self.interrupted_with = running


def test_ctrl_c_keeps_finished_work_and_resume_replans_nothing_finished(
    inputs: Inputs, reference: Reference, tmp_path: Path
) -> None:
    out = tmp_path / "out"
    observer = InterruptAfter(2)
    first = run_batch(inputs.many_csv, out, partial(ProcessPool, 2), BatchOptions(), observer)
    assert first.interrupted and observer.interrupted_with is not None
    planned_first = [r.scenario_id for r in first.rows if r.source == "planned"]
    assert 2 <= len(planned_first) < len(many_rows())
    # Every scenario finished before the interrupt is in the summary already.
    done_ids = {r["scenario_id"] for r in read_summary(out)}
    assert set(planned_first) <= done_ids
    before = mtimes(out / ".agpipe" / "results")
    second = run_batch(inputs.many_csv, out, partial(ProcessPool, 2), BatchOptions(resume=True))
    assert not second.interrupted
    resumed = {r.scenario_id for r in second.rows if r.source == "resumed"}
    assert resumed == set(planned_first)
    after = mtimes(out / ".agpipe" / "results")
    assert all(after[name] == t for name, t in before.items())
    assert comparable(read_summary(out)) == comparable(reference.summary)


def test_resume_replans_only_the_changed_row_and_robot(inputs: Inputs, tmp_path: Path) -> None:
    work = tmp_path / "work"
    shutil.copytree(inputs.folder, work, ignore=shutil.ignore_patterns("*.csv"))
    rows = good_rows()
    csv = write_csv(work / "s.csv", rows, COLUMNS)
    out = tmp_path / "out"
    run_batch(csv, out, partial(ProcessPool, 2), BatchOptions())
    rows[1] = rows[1] | {"goal_x": NE[0], "goal_y": NE[1]}
    write_csv(csv, rows, COLUMNS)
    changed = run_batch(csv, out, partial(ProcessPool, 2), BatchOptions(resume=True))
    assert [r.scenario_id for r in changed.rows if r.source == "planned"] == ["s02"]
    summary = {r["scenario_id"]: r for r in read_summary(out)}
    assert summary["s02"]["goal_x"] == NE[0]
    robot = work / "robots" / "test.toml"
    robot.write_text(robot.read_text().replace("test-robot", "renamed-robot"))
    again = run_batch(csv, out, partial(ProcessPool, 2), BatchOptions(resume=True))
    assert [r.scenario_id for r in again.rows if r.source == "planned"] == ["s04"]
    assert {r["scenario_id"]: r["robot"] for r in read_summary(out)}["s04"] == "renamed-robot"


def test_killed_worker_marks_its_scenario_and_the_batch_goes_on(
    inputs: Inputs, tmp_path: Path
) -> None:
    work = tmp_path / "work"
    work.mkdir()
    shutil.copy(inputs.dem, work / "dem.tif")
    ids = ["c1", "c2", "boom", "c3", "c4", "c5"]
    csv = write_csv(work / "s.csv", [row(sid, SW, NE) for sid in ids], COLUMNS)
    out = tmp_path / "out"
    pool = partial(ProcessPool, 2, task=kill_worker_on_boom)
    report = run_batch(csv, out, pool, BatchOptions())
    assert report.pool_restarts >= 1
    statuses = {r["scenario_id"]: (r["status"], r["reason"]) for r in read_summary(out)}
    assert [r for r in statuses] == sorted(ids)
    status, reason = statuses.pop("boom")
    assert status == "error" and "worker process died" in reason
    assert all(s == "ok" for s, _ in statuses.values())
    # The crash is not final: --resume plans it again (and here it dies again).
    again = run_batch(csv, out, pool, BatchOptions(resume=True))
    assert [r.scenario_id for r in again.rows if r.source != "resumed"] == ["boom"]


def test_workers_that_keep_dying_stop_the_batch_keeping_results(
    inputs: Inputs, tmp_path: Path
) -> None:
    work = tmp_path / "work"
    work.mkdir()
    shutil.copy(inputs.dem, work / "dem.tif")
    ids = ["fine", "boom1", "boom2", "boom3", "late"]
    csv = write_csv(work / "s.csv", [row(sid, SW, NE) for sid in ids], COLUMNS)
    out = tmp_path / "out"
    pool = partial(ProcessPool, 1, task=kill_worker_on_boom)
    with pytest.raises(WorkerCrashError, match="2 scenarios in a row killed the worker"):
        run_batch(csv, out, pool, BatchOptions(max_worker_deaths=2))
    statuses = {r["scenario_id"]: r["status"] for r in read_summary(out)}
    assert statuses["fine"] == "ok"
    assert [s for s in statuses.values() if s == "error"] == ["error", "error"]
    assert "late" not in statuses
