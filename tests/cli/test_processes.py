"""Issue 23 part 7 through the installed console script: workers start clean (never from the
working folder), nothing outlives a batch or an ingest killed with SIGKILL at any moment (the
fork server, the workers and multiprocessing's resource tracker included), and Ctrl-C at any
moment exits 130 without a traceback."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest

from agpipe.logs import read_runs
from tests.batch.files import COLUMNS, make_inputs, many_rows, write_csv
from tests.logs.conftest import write_run
from tests.logs.synthetic import ground_truth
from tests.processes import assert_session_ends, kill_session, needs_console_script, run, start

pytestmark = needs_console_script


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A scenario CSV of 6 rows and a folder of 3 logs."""
    folder = tmp_path_factory.mktemp("procs")
    made = make_inputs(folder / "in")
    csv = write_csv(made.folder / "six.csv", many_rows(6), COLUMNS)
    logs = folder / "logs"
    truth = ground_truth(seconds=1.0)
    for i, fmt in enumerate(("ros1", "mcap", "ros2-sqlite3")):
        (logs / str(i)).mkdir(parents=True)
        write_run(logs / str(i), fmt, truth)
    return csv, logs


def _decoy(folder: Path) -> Path:
    """A working folder holding an ``agpipe`` package that must never be imported."""
    pkg = folder / "agpipe"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("raise SystemExit('the working folder was imported')\n")
    (pkg / "lifeline.py").write_text("raise SystemExit('the working folder was imported')\n")
    return folder


def test_batch_and_ingest_from_a_folder_holding_an_agpipe_folder(
    inputs: tuple[Path, Path], tmp_path: Path
) -> None:
    csv, logs = inputs
    cwd = _decoy(tmp_path / "work")
    out = tmp_path / "plans"
    cmd = run(["plan-batch", csv, "--out", out, "--workers", "2"], tmp_path / "l", cwd=cwd)
    assert cmd.wait(0) == 0, cmd.err()
    assert "working folder" not in cmd.err()
    cmd = run(
        ["ingest", logs, "--out", tmp_path / "runs", "--workers", "2"], tmp_path / "l", cwd=cwd
    )
    assert cmd.wait(0) == 0, cmd.err()
    assert len(read_runs(tmp_path / "runs")) == 3


# Moments after the start (s): the interpreter starting, imports, the fork server preloading,
# the workers starting, planning. On a loaded machine each lands later in that sequence.
MOMENTS_S = (0.02, 0.1, 0.25, 0.5, 0.8, 1.5, 3.0, 6.0)


def _python_start_up(err: str) -> bool:
    """A KeyboardInterrupt traceback with no frame in agpipe: the signal landed while the
    interpreter was still starting (``site``, the environment's ``.pth`` files, the console
    script's own first import), before agpipe's first line, where agpipe cannot catch it."""
    return "KeyboardInterrupt" in err and f"{os.sep}agpipe{os.sep}" not in err


def _command(kind: str, inputs: tuple[Path, Path], out: Path) -> list[str | Path]:
    csv, logs = inputs
    if kind == "plan-batch":
        return ["plan-batch", csv, "--out", out, "--workers", "2", "--no-mcap"]
    return ["ingest", logs, "--out", out, "--workers", "2"]


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["plan-batch", "ingest"])
def test_sigkill_at_any_moment_leaves_no_process(
    kind: str, inputs: tuple[Path, Path], tmp_path: Path
) -> None:
    for i, delay in enumerate(MOMENTS_S):
        cmd = start(_command(kind, inputs, tmp_path / f"out{i}"), tmp_path / "logs")
        try:
            time.sleep(delay)
            os.kill(cmd.pid, signal.SIGKILL)  # the command alone, as the OOM killer would
            cmd.wait(60)
            assert_session_ends(cmd.pid)
        finally:
            kill_session(cmd.pid)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["plan-batch", "ingest"])
def test_ctrl_c_at_any_moment_exits_130_without_a_traceback(
    kind: str, inputs: tuple[Path, Path], tmp_path: Path
) -> None:
    for i, delay in enumerate(MOMENTS_S):
        cmd = start(_command(kind, inputs, tmp_path / f"out{i}"), tmp_path / "logs")
        try:
            time.sleep(delay)
            os.killpg(cmd.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the whole group
            status = cmd.wait(120)
            assert_session_ends(cmd.pid)
        finally:
            kill_session(cmd.pid)
        err = cmd.err()
        if _python_start_up(err):
            continue
        assert "Traceback" not in err, f"at {delay} s: {err}"
        # 0 when the command had finished before the signal landed.
        assert status in (130, 0), f"at {delay} s: exit {status}: {err}"
