"""Issue 23 part 5: an ingest folder has one writer at a time, and a run is published with its
index row, so the index lists every run folder on disk after concurrent ingests and after an
ingest killed at any moment and resumed (through the installed console script)."""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import pytest

from agpipe.errors import OutputError
from agpipe.files import folder_lock
from agpipe.logs import ingest_paths, read_runs
from agpipe.logs.ingested import RUN_ROW_NAME, reconcile_index
from tests.logs.conftest import write_run
from tests.logs.synthetic import ground_truth
from tests.processes import (
    assert_session_ends,
    error_lines,
    kill_session,
    needs_console_script,
    run,
    start,
    tree_bytes,
)

N_LOGS = 12
FORMATS = ("ros1", "mcap", "ros2-sqlite3")


def run_folders(out: Path) -> set[str]:
    return {p.name for p in out.iterdir() if p.is_dir() and not p.name.startswith(".")}


def indexed(out: Path) -> set[str]:
    return set(read_runs(out)["run_id"].astype(str))


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``N_LOGS`` short logs in three formats, one per folder (distinct run ids)."""
    folder = tmp_path_factory.mktemp("ingest_logs")
    truth = ground_truth(seconds=1.0)
    for i in range(N_LOGS):
        sub = folder / f"day{i:02d}"
        sub.mkdir()
        path = write_run(sub, FORMATS[i % len(FORMATS)], truth)
        path.rename(sub / f"log{i:02d}{path.suffix}")
    return folder


@pytest.fixture(scope="module")
def clean(logs: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, bytes]:
    out = tmp_path_factory.mktemp("clean") / "out"
    ingest_paths([logs], out)
    files = tree_bytes(out, ("runs.parquet", "*/*.parquet"))
    assert len(indexed(out)) == N_LOGS and run_folders(out) == indexed(out)
    return files


def test_a_second_writer_is_refused_naming_the_folder(logs: Path, tmp_path: Path) -> None:
    with folder_lock(tmp_path), pytest.raises(OutputError, match="another agpipe process"):
        ingest_paths([logs / "day00"], tmp_path)
    assert not run_folders(tmp_path)


def test_a_published_run_missing_from_the_index_is_adopted(logs: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    ingest_paths([logs / "day00", logs / "day01"], out)
    rows = read_runs(out)
    # As a kill between publishing a run and indexing it leaves the folder: drop it from the
    # index; and a row whose folder is gone (killed while replacing it).
    keep = rows[rows["run_id"] != "log01"]
    from agpipe.logs.ingested import write_index

    (out / "runs.parquet").unlink()
    write_index(out, [{str(k): v for k, v in r.items()} for r in keep.to_dict("records")])
    ghost = json.loads((out / "log00" / RUN_ROW_NAME).read_text())
    ghost["run_id"] = "ghost"
    write_index(out, [ghost])
    assert indexed(out) == {"log00", "ghost"}
    assert reconcile_index(out) == (["log01"], ["ghost"])
    assert indexed(out) == run_folders(out) == {"log00", "log01"}
    assert reconcile_index(out) == ([], [])


@needs_console_script
@pytest.mark.slow
def test_two_concurrent_ingests_leave_every_run_indexed(logs: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    args = ["ingest", logs, "--out", out, "--workers", "1"]
    first, second = start(args, tmp_path / "logs"), start(args, tmp_path / "logs")
    try:
        codes = [first.wait(300), second.wait(300)]
        for cmd in (first, second):
            assert_session_ends(cmd.pid)
    finally:
        kill_session(first.pid)
        kill_session(second.pid)
    assert 0 in codes, [first.err(), second.err()]
    for code, cmd in zip(codes, (first, second), strict=True):
        if code != 0:  # refused: one line naming the folder and its lock
            assert code == 2, cmd.err()
            (line,) = error_lines(cmd.err())
            assert "another agpipe process is writing this folder" in line and str(out) in line
    assert run_folders(out) == indexed(out) and len(indexed(out)) == N_LOGS


@needs_console_script
@pytest.mark.slow
@pytest.mark.parametrize("moment", range(10))
def test_ingest_killed_at_any_moment_resumes_to_a_clean_ingest(
    logs: Path, clean: dict[str, bytes], tmp_path: Path, moment: int
) -> None:
    out = tmp_path / "out"
    args = ["ingest", logs, "--out", out, "--workers", "2"]
    cmd = start(args, tmp_path / "logs")
    try:
        # Moments 0-1: during start-up; then after about one more published run each, a few
        # ms later each time (between a publish and its index update, for some).
        deadline = time.monotonic() + 120
        while cmd.proc.poll() is None and time.monotonic() < deadline:
            if out.is_dir() and len(run_folders(out)) >= max(0, moment - 1):
                time.sleep(0.003 * moment)
                break
            time.sleep(0.002)
        os.kill(cmd.pid, signal.SIGKILL)
        cmd.wait(60)
        assert_session_ends(cmd.pid)
    finally:
        kill_session(cmd.pid)
    resumed = run([*args, "--resume"], tmp_path / "logs")
    assert resumed.wait(0) == 0, resumed.err()
    assert run_folders(out) == indexed(out)
    assert tree_bytes(out, ("runs.parquet", "*/*.parquet")) == clean
    assert not [p for p in out.iterdir() if p.name.startswith(".") and p.name != ".agpipe"]
