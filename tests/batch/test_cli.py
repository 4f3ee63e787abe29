"""``agpipe plan-batch`` and ``agpipe export-rerun`` through the command line."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from distributed import LocalCluster
from rerun.chunk import RrdReader
from typer.testing import CliRunner

from agpipe.batch import OPTIONAL_COLUMNS, REQUIRED_COLUMNS
from agpipe.cli.main import app
from tests.batch.files import (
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


def invoke(*args: str | Path) -> tuple[int, str, str]:
    result = CliRunner().invoke(app, [str(a) for a in args])
    return result.exit_code, result.stdout, result.stderr


def test_exit_status_and_last_line_count_the_statuses(inputs: Inputs, tmp_path: Path) -> None:
    code, stdout, stderr = invoke(
        "plan-batch", inputs.mixed_csv, "--out", tmp_path / "out", "--workers", "2"
    )
    assert code == 1, stderr
    n_rows = len(good_rows()) + len(bad_rows())
    last = stdout.strip().splitlines()[-1]
    assert last.startswith(f"{n_rows} scenarios: 4 ok, 1 infeasible, {len(bad_rows())} error")
    assert "b_num: error: line 7: start_x: expected a number" in stderr
    code, stdout, _ = invoke(
        "plan-batch", inputs.mixed_csv, "--out", tmp_path / "out", "--resume", "--no-mcap"
    )
    assert code == 1
    # b_outside is a well-formed row whose error comes from the DEM: final, so unchanged too.
    assert "(6 unchanged, 6 bad rows)" in stdout.strip().splitlines()[-1]


def test_all_ok_exits_zero(inputs: Inputs, tmp_path: Path) -> None:
    csv = write_csv(inputs.folder / "ok.csv", [row("only", SW, NE)], COLUMNS)
    code, stdout, stderr = invoke("plan-batch", csv, "--out", tmp_path / "out", "--no-mcap")
    assert code == 0, stderr
    assert stdout.strip().splitlines()[-1].startswith("1 scenarios: 1 ok, 0 infeasible, 0 error")
    assert not (tmp_path / "out" / "mcap").exists()


def test_unknown_column_is_one_error_listing_the_valid_columns(
    inputs: Inputs, tmp_path: Path
) -> None:
    csv = write_csv(inputs.folder / "bad_header.csv", [row("a", SW, NE)], (*COLUMNS, "speed"))
    code, _, stderr = invoke("plan-batch", csv, "--out", tmp_path / "out")
    assert code == 2
    (line,) = stderr.strip().splitlines()
    assert line.startswith("error: ") and "unknown column(s) 'speed'" in line
    assert all(c in line for c in REQUIRED_COLUMNS + OPTIONAL_COLUMNS)
    assert not (tmp_path / "out").exists()


def test_workers_and_scheduler_are_exclusive(inputs: Inputs, tmp_path: Path) -> None:
    code, _, stderr = invoke(
        "plan-batch", inputs.mixed_csv, "--out", tmp_path, "--workers", "1", "--scheduler",
        "tcp://127.0.0.1:8786",
    )  # fmt: skip
    assert code == 2 and "--workers" in stderr
    code, _, stderr = invoke("plan-batch", inputs.mixed_csv, "--out", tmp_path, "--scheduler", "x")
    assert code == 2 and "'x' is not a Dask scheduler address" in stderr


def test_dask_cluster_gives_the_same_summary_as_the_process_pool(
    inputs: Inputs, reference: Reference, tmp_path: Path
) -> None:
    with LocalCluster(  # type: ignore[no-untyped-call]
        n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None
    ) as cluster:
        code, _, stderr = invoke(
            "plan-batch",
            inputs.many_csv,
            "--out",
            tmp_path / "out",
            "--scheduler",
            cluster.scheduler_address,
        )
    assert code == 1, stderr  # the CSV has one bad row
    assert "Dask cluster" in stderr
    assert comparable(read_summary(tmp_path / "out")) == comparable(reference.summary)


def test_killed_batch_resumes_to_identical_results(
    inputs: Inputs, reference: Reference, tmp_path: Path
) -> None:
    out = tmp_path / "out"
    agpipe = Path(sys.executable).with_name("agpipe")
    if not agpipe.is_file():
        pytest.skip(f"the agpipe console script is not installed beside {sys.executable}")
    cmd = [str(agpipe), "plan-batch", str(inputs.many_csv), "--out", str(out), "--workers", "1"]
    proc = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    results = out / ".agpipe" / "results"
    deadline = time.monotonic() + 60.0
    try:
        while not (results.is_dir() and any(results.glob("*.json"))):
            assert proc.poll() is None, "the batch ended before writing any result"
            assert time.monotonic() < deadline, "no result after 60 s"
            time.sleep(0.005)
    finally:
        # The whole session: the batch process, its fork server and its workers.
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    finished = mtimes(results)
    assert 1 <= len(finished) < len(many_rows()), "the kill did not land midway"
    code, stdout, stderr = invoke("plan-batch", inputs.many_csv, "--out", out, "--resume")
    assert code == 1, stderr
    assert f"{len(finished)} unchanged" in stdout.strip().splitlines()[-1]
    after = mtimes(results)
    assert all(after[name] == t for name, t in finished.items())
    assert comparable(read_summary(out)) == comparable(reference.summary)
    leftovers = [p for p in out.rglob("*") if p.name.endswith(".tmp")]
    assert leftovers == []


def test_export_rerun_writes_readable_recordings(inputs: Inputs, tmp_path: Path) -> None:
    out = tmp_path / "out"
    invoke("plan-batch", inputs.mixed_csv, "--out", out, "--no-mcap")
    code, stdout, stderr = invoke("export-rerun", out)
    assert code == 0, stderr
    expected = sorted(r["scenario_id"] for r in good_rows())  # ok and infeasible rows
    assert sorted(p.stem for p in (out / "rerun").glob("*.rrd")) == expected
    assert stdout.strip().startswith(f"wrote {len(expected)} .rrd files")
    for sid in expected:
        reader = RrdReader(out / "rerun" / f"{sid}.rrd")
        assert [r.application_id for r in reader.recordings()] == ["agpipe"]
    shutil.rmtree(out / "rerun")
    (out / "waypoints" / "scenario_id=s01" / "part-0.parquet").unlink()
    code, _, stderr = invoke("export-rerun", out)
    assert code == 1 and "s01: error:" in stderr and "part-0.parquet is missing" in stderr
