"""Issue 13's cases through the real entry point (``agpipe.cli.main.main``): the message, the exit
status, and what was (not) written."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from agpipe.cli.main import main
from agpipe.errors import ExitStatus
from agpipe.files import clean_stale_staging
from agpipe.logs import read_runs
from tests.batch.files import make_inputs, many_rows, write_csv
from tests.cli.mounts import tmpfs
from tests.logs.conftest import write_run
from tests.logs.synthetic import ground_truth

REPO = Path(__file__).resolve().parents[2]
SAMPLE = REPO / "sample_data"
DEM = SAMPLE / "dem.tif"
PLAN = ["plan", "--dem", str(DEM), "--start", "396042.5,3796497.5", "--goal", "396352.5,3796497.5"]
SHARED_ULOG = REPO.parent / "shared/data/logs/px4_quad_flight_9s.ulg"


def _run(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    status = main(args)
    captured = capsys.readouterr()
    return status, captured.err


def _one_error(err: str) -> str:
    lines = [line for line in err.splitlines() if line.startswith("error: ")]
    assert len(lines) == 1, err
    assert "Traceback" not in err and "╭" not in err
    return lines[0]


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["plan", "--dem", str(DEM)], "Missing option '--start'"),
        ([*PLAN, "--out", "o", "--resolution", "-1"], "Invalid value for '--resolution'"),
        (["plan-batch", "missing.csv", "--out", "o"], "'missing.csv' does not exist"),
        (["teleport"], "No such command 'teleport'"),
    ],
)
def test_usage_errors_are_one_error_line_naming_the_flag(
    args: list[str], says: str, capsys: pytest.CaptureFixture[str]
) -> None:
    status, err = _run(args, capsys)
    assert status == ExitStatus.BAD_INPUT
    assert says in _one_error(err)


def test_out_that_is_a_file_or_under_proc_fails_before_planning(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    a_file = tmp_path / "taken"
    a_file.write_text("keep me")
    for out, says in ((a_file, "is an existing file"), (Path("/proc/agpipe"), "kernel file")):
        for command in (PLAN, ["plan-batch", str(SAMPLE / "scenarios.csv")]):
            t0 = time.perf_counter()
            status, err = _run([*command, "--out", str(out)], capsys)
            assert status == ExitStatus.BAD_INPUT
            line = _one_error(err)
            assert f"--out {out}" in line and says in line
            assert time.perf_counter() - t0 < 20.0  # refused up front, nothing planned
    assert a_file.read_text() == "keep me"
    logs = tmp_path / "logs"
    logs.mkdir()
    write_run(logs, "ros1", ground_truth(seconds=1.0))
    status, err = _run(["ingest", str(logs), "--out", str(a_file)], capsys)
    assert status == ExitStatus.BAD_INPUT and "is an existing file" in _one_error(err)


def _as_nobody(args: list[str], env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    """Run ``agpipe args`` as an unprivileged user (root writes anywhere, so the test needs one)."""

    def drop() -> None:
        os.setgid(65534)
        os.setuid(65534)

    return subprocess.run(
        [sys.executable, "-c", "from agpipe.cli.main import run; run()", *args],
        capture_output=True,
        text=True,
        env=env,
        cwd="/tmp",
        preexec_fn=drop if os.getuid() == 0 else None,
        timeout=600,
        check=False,
    )


def test_numba_gets_a_cache_folder_when_none_is_writable(monkeypatch: pytest.MonkeyPatch) -> None:
    from agpipe.resources import ensure_numba_cache

    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setenv("HOME", "/proc/nonexistent")
    monkeypatch.setenv("XDG_CACHE_HOME", "/proc/nonexistent/.cache")
    ensure_numba_cache(Path("/proc/agpipe/planning"))  # a package dir nobody can write
    folder = Path(os.environ["NUMBA_CACHE_DIR"])
    assert folder.parent == Path(tempfile.gettempdir())
    monkeypatch.setenv("NUMBA_CACHE_DIR", "/mine")
    ensure_numba_cache(Path("/proc/agpipe/planning"))
    assert os.environ["NUMBA_CACHE_DIR"] == "/mine"  # an explicit choice wins


def _nobody_runs_python() -> bool:
    try:
        return _as_nobody(["--version"], dict(os.environ)).returncode == 0
    except PermissionError:
        return False


def test_unwritable_out_and_no_writable_home(tmp_path: Path) -> None:
    env = {**os.environ, "HOME": "/nonexistent", "PYTHONPATH": str(REPO)}
    env.pop("NUMBA_CACHE_DIR", None)
    if os.getuid() == 0 and not _nobody_runs_python():
        # Root writes through permissions, and user nobody cannot run this Python (CI): the
        # kernel makes the folder unwritable instead, a read-only tmpfs.
        _unwritable_as_root(tmp_path, env)
        return
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    tmp_path.chmod(0o755)
    denied = _as_nobody([*PLAN, "--out", str(locked / "plan")], env)
    assert denied.returncode == ExitStatus.BAD_INPUT, denied.stderr
    assert f"--out {locked / 'plan'}: cannot create the folder, {locked} is not writable" in (
        denied.stderr
    )
    assert "Traceback" not in denied.stderr
    # Planning itself with no writable home and a read-only package: numba gets a temp cache.
    writable = tmp_path / "open"
    writable.mkdir(mode=0o777)
    writable.chmod(0o777)
    ok = _as_nobody([*PLAN, "--out", str(writable / "plan")], env)
    assert ok.returncode == ExitStatus.OK, ok.stderr
    assert (writable / "plan" / "summary.parquet").is_file()


def _unwritable_as_root(tmp_path: Path, env: dict[str, str]) -> None:
    def agpipe(args: list[str]) -> subprocess.CompletedProcess[str]:
        command = [sys.executable, "-c", "from agpipe.cli.main import run; run()", *args]
        return subprocess.run(
            command, capture_output=True, text=True, env=env, cwd="/tmp", timeout=600, check=False
        )

    with tmpfs(tmp_path / "locked", read_only=True) as locked:
        cases = ((locked / "plan", "create the folder"), (locked, "write into the folder"))
        for out, what in cases:
            denied = agpipe([*PLAN, "--out", str(out)])
            assert denied.returncode == ExitStatus.BAD_INPUT, denied.stderr
            line = _one_error(denied.stderr)
            assert f"--out {out}: cannot {what}, {locked} is not writable" in line
            assert "Read-only file system" in line
    # Planning itself with no writable home (HOME under /proc: not even root can create it).
    env["HOME"] = "/proc/nonexistent"
    ok = agpipe([*PLAN, "--out", str(tmp_path / "open" / "plan")])
    assert ok.returncode == ExitStatus.OK, ok.stderr
    assert (tmp_path / "open" / "plan" / "summary.parquet").is_file()


def test_bug_is_exit_3_with_the_saved_traceback(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import agpipe.cli.plan as plan_module

    def broken(*_args: object, **_kwargs: object) -> None:
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(plan_module, "plan_scenario", broken)
    status, err = _run([*PLAN, "--out", "/tmp/agpipe-test-bug"], capsys)
    assert status == ExitStatus.INTERNAL
    line = _one_error(err)
    assert "internal error" in line and "ZeroDivisionError: a bug" in line
    saved = Path(line.split("traceback saved to ")[1].split(";")[0])
    assert "Traceback" in saved.read_text() and "broken" in saved.read_text()
    saved.unlink()


def test_non_utf8_robot_file_is_a_config_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    robot = tmp_path / "robot.toml"
    robot.write_bytes(DEM.read_bytes()[:4096])  # a .tif renamed
    status, err = _run([*PLAN, "--out", str(tmp_path / "o"), "--robot", str(robot)], capsys)
    assert status == ExitStatus.BAD_INPUT
    assert f"robot file {robot} is not UTF-8 text" in _one_error(err)
    assert not (tmp_path / "o" / "summary.parquet").exists()


def test_dem_resolution_limits_are_checked_up_front(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    status, err = _run([*PLAN, "--out", str(tmp_path / "a"), "--resolution", "0.001"], capsys)
    assert status == ExitStatus.BAD_INPUT
    line = _one_error(err)
    assert "of memory but" in line and "bytes per cell" in line and "coarser resolution" in line
    # Outside the range of any cell size: refused when the command line is read.
    status, err = _run([*PLAN, "--out", str(tmp_path / "c"), "--resolution", "1e-4"], capsys)
    assert status == ExitStatus.BAD_INPUT
    assert "'--resolution': 1e-4 is not in the range 0.001 to 100000 m" in _one_error(err)
    status, err = _run([*PLAN, "--out", str(tmp_path / "b"), "--resolution", "1e5"], capsys)
    assert status == ExitStatus.BAD_INPUT
    line = _one_error(err)
    assert "coarser than the DEM itself" in line and "nodata" not in line


def test_lon_lat_without_crs_gets_the_hint(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["plan", "--dem", str(DEM), "--start", "-118.1,34.3", "--goal", "-118.0,34.3"]
    status, err = _run([*args, "--out", str(tmp_path / "o")], capsys)
    assert status == ExitStatus.BAD_INPUT
    assert "--crs EPSG:4326" in _one_error(err)


def test_folder_ingest_goes_past_broken_logs_and_says_every_loss(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    logs = tmp_path / "logs"
    logs.mkdir()
    truth = ground_truth(seconds=1.0)
    write_run(logs, "ros1", truth)
    empty_conn = logs / "empty"
    empty_conn.mkdir()
    sqlite = write_run(empty_conn, "ros2-sqlite3", truth)
    db = next(sqlite.glob("*.db3"))
    db.write_bytes(db.read_bytes()[: db.stat().st_size // 3])  # cut: some topics lose all
    (logs / "garbage.mcap").write_bytes(b"\x89MCAP0\r\n" + os.urandom(300))
    if SHARED_ULOG.exists():
        raw = SHARED_ULOG.read_bytes()
        (logs / "cut.ulg").write_bytes(raw[: len(raw) // 2])
    out = tmp_path / "out"
    status = main(["ingest", str(logs), "--out", str(out), "--workers", "1"])
    captured = capsys.readouterr()
    assert status in (ExitStatus.OK, ExitStatus.NOT_OK)
    assert "Traceback" not in captured.err
    runs = read_runs(out)
    assert "run" in set(runs["run_id"])  # the good log behind the broken ones
    if SHARED_ULOG.exists():
        row = runs[runs["run_id"] == "cut"].iloc[0]
        assert "cut short" in row["warnings"] and "cut short" in captured.out
    for line in captured.err.splitlines():
        assert not line.strip() or line.startswith("error: ") or "could not be ingested" in line


def test_parallel_ingest_equals_one_worker_and_resumes(tmp_path: Path) -> None:
    from agpipe.logs import ingest_paths
    from agpipe.logs.parallel import ingest_pool

    logs = tmp_path / "logs"
    truth = ground_truth(seconds=1.0)
    for i, fmt in enumerate(("ros1", "ros2-sqlite3", "ros2-mcap", "mcap")):
        (logs / str(i)).mkdir(parents=True)
        write_run(logs / str(i), fmt, truth)
    one = ingest_paths([logs], tmp_path / "one")
    two = ingest_paths([logs], tmp_path / "two", pool=ingest_pool(2))
    keep = ["run_id", "format", "content_sha256", "start_ns", "end_ns", "n_battery", "n_pose"]
    a, b = read_runs(tmp_path / "one")[keep], read_runs(tmp_path / "two")[keep]
    assert a.equals(b) and len(one.runs) == len(two.runs) == 4
    again = ingest_paths([logs], tmp_path / "two", pool=ingest_pool(2), resume=True)
    assert len(again.unchanged) == 4 and not again.runs


def test_stale_staging_folders_of_dead_runs_are_removed(tmp_path: Path) -> None:
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        capture_output=True,
        text=True,
        check=True,
    )
    pid = int(dead.stdout)
    stale = tmp_path / f".run.partial-{pid}-abcdef123456"
    stale.mkdir()
    live = tmp_path / f".run.partial-{os.getpid()}-abcdef123456"
    live.mkdir()
    other = tmp_path / ".hidden"
    other.mkdir()
    assert clean_stale_staging(tmp_path) == [stale]
    assert live.exists() and other.exists()


def _descendants(pid: int) -> set[int]:
    found: set[int] = set()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            found.add(int(entry.name))
    return found


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs Linux /proc to list processes")
def test_sigkilled_batch_leaves_no_process_behind(tmp_path: Path) -> None:
    inputs = make_inputs(tmp_path / "in")
    csv = write_csv(tmp_path / "in" / "slow.csv", many_rows(24), list(many_rows(1)[0]))
    batch = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys; from agpipe.cli.main import run; run()",
            "plan-batch",
            str(csv),
            "--out",
            str(tmp_path / "out"),
            "--workers",
            "2",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        cwd=inputs.folder,
    )
    family: set[int] = set()
    deadline = time.time() + 240
    while time.time() < deadline and len(family) < 3:  # the fork server and two workers
        children = _descendants(batch.pid)
        family |= children
        for child in children:
            family |= _descendants(child)
        time.sleep(0.2)
    assert len(family) >= 3, "the batch never started its workers"
    os.kill(batch.pid, signal.SIGKILL)
    batch.wait()
    deadline = time.time() + 30
    while time.time() < deadline and any(_running(p) for p in family):
        time.sleep(0.2)
    alive = [p for p in family if _running(p)]
    assert not alive, f"processes left after SIGKILL: {alive}"


def _running(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"  # a zombie is gone, only not yet reaped by its (new) parent


def test_copies_of_one_log_get_distinct_run_ids(tmp_path: Path) -> None:
    from agpipe.logs import ingest_paths

    (tmp_path / "a").mkdir()
    first = write_run(tmp_path / "a", "ros1", ground_truth(seconds=1.0))
    for name in "bcd":
        (tmp_path / name).mkdir()
        (tmp_path / name / first.name).write_bytes(first.read_bytes())
    result = ingest_paths([tmp_path], tmp_path / "out")
    ids = [r.run_id for r in result.runs]
    assert len(set(ids)) == 4 and len(read_runs(tmp_path / "out")) == 4


def test_pymp_folders_of_dead_runs_are_removed(tmp_path: Path) -> None:
    import socket

    from agpipe.lifeline import clean_stale_mp_folders

    dead, fresh, live = (tmp_path / f"pymp-{name}" for name in ("dead", "fresh", "live"))
    for folder in (dead, fresh, live):
        folder.mkdir()
    (dead / "listener-1").write_bytes(b"")  # a socket file whose server is gone
    listener = socket.socket(socket.AF_UNIX)
    listener.bind(str(live / "listener-2"))
    listener.listen()
    try:
        old = time.time() - 3600
        for folder in (dead, live):
            os.utime(folder, (old, old))
        assert clean_stale_mp_folders(tmp_path) == [dead]
        assert fresh.exists() and live.exists()  # too young to judge; a live socket
    finally:
        listener.close()
