"""Full disks and unusable mounts (issue 23 parts 4 and 9), through the installed console
script: every command on a 64 KiB tmpfs ends with one ``error:`` line naming the file it could
not write, exit 1 (some rows or files were written) or 2, no temporary file left, nothing hung.
Needs root with CAP_SYS_ADMIN to mount (as CI runs); skipped with the reason otherwise."""

from __future__ import annotations

from pathlib import Path

import pytest

from agpipe.errors import ExitStatus
from tests.cli.mounts import fill, immutable_folder, tmpfs
from tests.cli.test_faults import (
    DEM,
    GOAL,
    PLAN,
    ROBOT,
    SAMPLE,
    START,
    agpipe,
    leftovers,
    one_error,
)

FULL = "No space left on device"
CALIBRATE = ["calibrate", SAMPLE / "runs" / "run_drive.bag"]


@pytest.fixture(scope="module")
def plan_and_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A plan folder (scenario ``plan``) and a ROS1 bag simulated from it."""
    root = tmp_path_factory.mktemp("disk")
    done = agpipe(*PLAN, "--out", root / "plan")
    assert done.returncode == 0, done.stderr
    run = root / "run.bag"
    done = agpipe(
        "simulate", "--plan", root / "plan", "--scenario", "plan", "--robot", ROBOT,
        "--format", "ros1", "--out", run,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    return root / "plan", run


def _scenarios(folder: Path) -> Path:
    csv = folder / "two.csv"
    csv.write_text(
        "scenario_id,dem,start_x,start_y,goal_x,goal_y\n"
        f"east,{DEM},{START},{GOAL}\nwest,{DEM},{GOAL},{START}\n"
    )
    return csv


def _commands(plan: Path, run: Path, csv: Path, out: Path) -> dict[str, tuple[list[object], int]]:
    """Command -> (arguments writing into ``out``, exit status on a full disk)."""
    scenario = ["--plan", plan, "--scenario", "plan"]
    return {
        "plan --mcap": ([*PLAN, "--out", out / "p", "--mcap"], ExitStatus.BAD_INPUT),
        "plan --rrd": ([*PLAN, "--out", out / "p", "--rrd"], ExitStatus.BAD_INPUT),
        "plan-batch": (["plan-batch", csv, "--out", out / "b", "--workers", 1], ExitStatus.NOT_OK),
        "plan-batch --no-mcap": (
            ["plan-batch", csv, "--out", out / "b", "--workers", 1, "--no-mcap"],
            ExitStatus.NOT_OK,
        ),
        "calibrate": (
            [*CALIBRATE, "--out", out / "r.toml", "--report", out / "report", "--workers", 1],
            ExitStatus.BAD_INPUT,
        ),
        "compare": (["compare", *scenario, "--run", run, "--out", out / "c"], 2),
        "ingest": (
            ["ingest", SAMPLE / "runs/run_hop_ros2_sqlite", "--out", out / "i", "--workers", 1],
            ExitStatus.BAD_INPUT,
        ),
        "simulate": (
            ["simulate", *scenario, "--robot", ROBOT, "--format", "ros1", "--out", out / "x.bag"],
            ExitStatus.BAD_INPUT,
        ),
    }


@pytest.mark.parametrize(
    "name",
    [
        "plan --mcap",
        "plan --rrd",
        "plan-batch",
        "plan-batch --no-mcap",
        "calibrate",
        "compare",
        "ingest",
        "simulate",
    ],
)
def test_full_disk_is_one_error_line_and_no_temporary_file(
    name: str, plan_and_run: tuple[Path, Path], tmp_path: Path
) -> None:
    csv = _scenarios(tmp_path)
    with tmpfs(tmp_path / "disk", size="64k") as disk:
        args, status = _commands(*plan_and_run, csv, disk)[name]
        if name in ("calibrate", "plan-batch --no-mcap"):
            fill(disk)  # what these write fits in 64 KiB: leave no room at all
        done = agpipe(*args, timeout=600)  # nothing hangs
        line = one_error(done, status)
        assert FULL in line and f"{disk}/" in line, line
        assert leftovers(disk) == [], leftovers(disk)


def test_export_rerun_on_a_full_disk(tmp_path: Path) -> None:
    with tmpfs(tmp_path / "disk", size="256k") as disk:
        done = agpipe(*PLAN, "--out", disk / "p")
        assert done.returncode == 0, done.stderr
        fill(disk)
        done = agpipe("export-rerun", disk / "p", timeout=600)
        line = one_error(done, ExitStatus.NOT_OK)
        assert f"could not write {disk / 'p/rerun/plan.rrd'}: {FULL}" in line
        assert "0 .rrd files were written before it" in line
        assert leftovers(disk) == [], leftovers(disk)


def test_immutable_folder_as_root(tmp_path: Path) -> None:
    # Root writes through permissions, so an unwritable --out needs the kernel's help (the
    # read-only mount is in test_robustness.py's unwritable --out test).
    with immutable_folder(tmp_path / "frozen") as frozen:
        ingest = ["ingest", SAMPLE / "runs", "--out", frozen]
        for args in ([*PLAN, "--out", frozen / "plan"], ingest):
            line = one_error(agpipe(*args), ExitStatus.BAD_INPUT)
            assert f"{frozen} is not writable (Operation not permitted)" in line
        assert list(frozen.iterdir()) == []
