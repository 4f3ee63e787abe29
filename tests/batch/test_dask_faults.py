"""Issue 23 part 6 on a real cluster: ``dask scheduler`` and two ``dask worker`` processes on
loopback, ``agpipe plan-batch --scheduler`` through the installed console script.

* The scheduler killed mid-batch: one ``error:`` line naming it within 60 s, exit 1, the rows
  finished so far kept; ``--resume`` on a new scheduler gives the bytes of a clean run.
* A worker stopped with SIGSTOP while it holds a task: the batch still ends, within the
  ``--task-timeout`` it was given (twice, plus start-up), with every row accounted for.
"""

from __future__ import annotations

import os
import signal
import socket
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from tests.batch.files import COLUMNS, make_inputs, many_rows, write_csv
from tests.processes import (
    DASK,
    Command,
    assert_session_ends,
    error_lines,
    kill_session,
    needs_console_script,
    run,
    start,
    tree_bytes,
    wait_for,
)

pytestmark = [
    needs_console_script,
    pytest.mark.slow,
    pytest.mark.skipif(not DASK.is_file(), reason="needs the dask command line"),
]

N_ROWS = 10
PLAN_FILES = ("summary.parquet", "switch_points.parquet", "waypoints/*/part-0.parquet")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Cluster:
    address: str
    scheduler: Command
    workers: list[Command]

    def stop(self) -> None:
        for cmd in (self.scheduler, *self.workers):
            kill_session(cmd.pid)
            cmd.proc.wait(30)


def start_cluster(logs: Path, n_workers: int = 2) -> Cluster:
    """A scheduler and ``n_workers`` one-thread workers (no nanny, so the pid is the worker's),
    all on 127.0.0.1, ready when this returns."""
    from distributed import Client

    address = f"tcp://127.0.0.1:{free_port()}"
    port = address.rsplit(":", 1)[1]
    scheduler = start(
        ["scheduler", "--host", "127.0.0.1", "--port", port, "--no-dashboard"], logs, program=DASK
    )
    worker_args = ["worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard"]
    worker_args += ["--memory-limit", "0", "--host", "127.0.0.1", "--death-timeout", "60"]
    workers = [start(worker_args, logs, program=DASK, cwd=logs) for _ in range(n_workers)]
    cluster = Cluster(address, scheduler, workers)
    try:
        with Client(address, timeout=60) as client:  # type: ignore[no-untyped-call]
            client.wait_for_workers(n_workers, timeout=120)
    except Exception:
        cluster.stop()
        raise
    return cluster


@pytest.fixture
def cluster(tmp_path: Path) -> Iterator[Cluster]:
    c = start_cluster(tmp_path / "cluster")
    yield c
    c.stop()


@pytest.fixture(scope="module")
def batch(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, bytes]]:
    """The scenario CSV and the outputs of a clean run on the local process pool."""
    folder = tmp_path_factory.mktemp("dask")
    inputs = make_inputs(folder / "in")
    csv = write_csv(inputs.folder / "batch.csv", many_rows(N_ROWS), COLUMNS)
    out = folder / "clean"
    cmd = run(["plan-batch", csv, "--out", out, "--workers", "2", "--no-mcap"], folder / "logs")
    assert cmd.wait(0) == 0, cmd.err()
    return csv, tree_bytes(out, PLAN_FILES)


def _finished(out: Path) -> int:
    results = out / ".agpipe" / "results"
    return len(list(results.glob("*.json"))) if results.is_dir() else 0


def test_lost_scheduler_is_one_line_and_resume_on_a_new_one_completes(
    batch: tuple[Path, dict[str, bytes]], cluster: Cluster, tmp_path: Path
) -> None:
    csv, clean = batch
    out = tmp_path / "out"
    args = ["plan-batch", csv, "--out", out, "--no-mcap"]
    cmd = start([*args, "--scheduler", cluster.address], tmp_path / "logs")
    try:
        wait_for(lambda: _finished(out) >= 2, "2 finished rows", cmd, timeout=180)
        os.kill(cluster.scheduler.pid, signal.SIGKILL)
        killed_at = time.monotonic()
        status = cmd.wait(90)
        took = time.monotonic() - killed_at
        assert_session_ends(cmd.pid)
    finally:
        kill_session(cmd.pid)
        cluster.stop()
    err = cmd.err()
    assert status == 1, err
    assert took < 60, f"the batch took {took:.0f} s to notice"
    (line,) = error_lines(err)
    assert cluster.address in line and "--resume" in line, line
    assert "Traceback" not in err
    kept = _finished(out)
    assert kept >= 2
    assert len(pq.read_table(out / "summary.parquet")) == kept  # the rows done so far, listed
    again = start_cluster(tmp_path / "cluster2")
    try:
        resumed = run([*args, "--scheduler", again.address, "--resume"], tmp_path / "logs")
    finally:
        again.stop()
    assert resumed.wait(0) == 0, resumed.err()
    assert f"{kept} unchanged" in resumed.out()
    assert tree_bytes(out, PLAN_FILES) == clean


def test_stopped_worker_does_not_hang_the_batch(
    batch: tuple[Path, dict[str, bytes]], cluster: Cluster, tmp_path: Path
) -> None:
    csv, _ = batch
    out = tmp_path / "out"
    timeout_s = 15
    args = ["plan-batch", csv, "--out", out, "--no-mcap", "--task-timeout", str(timeout_s)]
    cmd = start([*args, "--scheduler", cluster.address], tmp_path / "logs")
    stopped = cluster.workers[0]
    try:
        wait_for(lambda: _finished(out) >= 1, "a finished row", cmd, timeout=180)
        os.kill(stopped.pid, signal.SIGSTOP)  # both workers are busy: it holds a task
        stopped_at = time.monotonic()
        status = cmd.wait(2 * timeout_s + 120)
        took = time.monotonic() - stopped_at
        assert_session_ends(cmd.pid)
    finally:
        kill_session(cmd.pid)
        os.kill(stopped.pid, signal.SIGCONT)
    assert status in (0, 1), cmd.err()
    assert took < 2 * timeout_s + 90
    rows = pq.read_table(out / "summary.parquet").to_pylist()
    assert len(rows) == N_ROWS  # every row accounted for
    for r in rows:
        assert r["status"] == "ok" or "--task-timeout" in r["reason"], r
