"""Issue 23 part 3 through the installed console script: the same inputs give byte-identical
``summary.parquet``, ``switch_points.parquet`` and waypoints, whatever the worker count, and
after a batch interrupted (SIGINT) or killed (SIGKILL) at several moments is resumed; no
process is left after any of it."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from tests.batch.files import COLUMNS, make_inputs, many_rows, write_csv
from tests.processes import (
    Command,
    assert_session_ends,
    kill_session,
    needs_console_script,
    run,
    start,
    tree_bytes,
    wait_for,
)

pytestmark = [needs_console_script, pytest.mark.slow]

N_ROWS = 12
PLAN_FILES = ("summary.parquet", "switch_points.parquet", "waypoints/*/part-0.parquet")


def plan_outputs(out: Path) -> dict[str, bytes]:
    files = tree_bytes(out, PLAN_FILES)
    assert len(files) == 2 + N_ROWS, sorted(files)
    return files


@pytest.fixture(scope="module")
def batch(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, bytes]]:
    """The scenario CSV (rows in reverse id order) and the outputs of a clean 2-worker run."""
    folder = tmp_path_factory.mktemp("determinism")
    inputs = make_inputs(folder / "in")
    rows = list(reversed(many_rows(N_ROWS)))  # CSV order is not id order
    csv = write_csv(inputs.folder / "batch.csv", rows, COLUMNS)
    out = folder / "clean"
    cmd = run(["plan-batch", csv, "--out", out, "--workers", "2", "--no-mcap"], folder / "logs")
    assert cmd.wait(0) == 0, cmd.err()
    return csv, plan_outputs(out)


def test_rows_are_sorted_by_scenario_id_and_timings_kept_apart(
    batch: tuple[Path, dict[str, bytes]], tmp_path: Path
) -> None:
    csv, clean = batch
    out = tmp_path / "out"
    cmd = run(["plan-batch", csv, "--out", out, "--workers", "2", "--no-mcap"], tmp_path / "logs")
    assert cmd.wait(0) == 0, cmd.err()
    ids = pq.read_table(out / "summary.parquet")["scenario_id"].to_pylist()
    assert ids == sorted(ids) and len(ids) == N_ROWS
    switch = pq.read_table(out / "switch_points.parquet").to_pylist()
    keys = [(r["scenario_id"], r["seq"]) for r in switch]
    assert keys == sorted(keys)
    assert "plan_time_s" not in pq.read_table(out / "summary.parquet").column_names
    timings = pq.read_table(out / "timings.parquet").to_pylist()
    assert [t["scenario_id"] for t in timings] == ids and all(t["plan_time_s"] > 0 for t in timings)
    assert plan_outputs(out) == clean  # two runs of the same inputs


def test_one_worker_gives_the_same_bytes_as_two(
    batch: tuple[Path, dict[str, bytes]], tmp_path: Path
) -> None:
    csv, clean = batch
    out = tmp_path / "out"
    cmd = run(["plan-batch", csv, "--out", out, "--workers", "1", "--no-mcap"], tmp_path / "logs")
    assert cmd.wait(0) == 0, cmd.err()
    assert plan_outputs(out) == clean


def _finished(out: Path) -> int:
    results = out / ".agpipe" / "results"
    return len(list(results.glob("*.json"))) if results.is_dir() else 0


@pytest.mark.parametrize(
    ("sig", "after_rows"),
    [
        (signal.SIGKILL, 0),
        (signal.SIGKILL, 1),
        (signal.SIGKILL, 5),
        (signal.SIGKILL, 9),
        (signal.SIGINT, 0),
        (signal.SIGINT, 3),
        (signal.SIGINT, 8),
    ],
)
def test_resumed_batch_gives_the_bytes_of_a_clean_run(
    batch: tuple[Path, dict[str, bytes]], tmp_path: Path, sig: signal.Signals, after_rows: int
) -> None:
    csv, clean = batch
    out = tmp_path / "out"
    args = ["plan-batch", csv, "--out", out, "--workers", "2", "--no-mcap"]
    cmd: Command = start(args, tmp_path / "logs")
    try:
        if after_rows == 0:  # while the pool starts: the fork server is importing
            wait_for(lambda: (out / ".agpipe" / "lock").exists(), "output folder", cmd)
        else:
            wait_for(lambda: _finished(out) >= after_rows, f"{after_rows} rows", cmd)
        if sig == signal.SIGKILL:
            os.kill(cmd.pid, sig)  # the batch alone: the rest must follow it
        else:
            os.killpg(cmd.pid, sig)  # Ctrl-C reaches the whole process group
        status = cmd.wait(120)
        assert_session_ends(cmd.pid)
    finally:
        kill_session(cmd.pid)
    if sig == signal.SIGINT:
        assert status in (0, 130), cmd.err()  # 0: the last rows finished before it landed
        assert "Traceback" not in cmd.err()
    resumed = run([*args, "--resume"], tmp_path / "logs")
    assert resumed.wait(0) == 0, resumed.err()
    assert plan_outputs(out) == clean
    assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")]
