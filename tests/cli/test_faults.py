"""Issue 23's bad-input cases (parts 2 and 8) through the installed console script: exit 2 (or
1) with exactly one ``error:`` line, no traceback, nothing written, before any work.

Full disks and unusable mounts are in ``test_full_disk.py``."""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import typer

from agpipe.cli.main import command_modules, main
from agpipe.cli.options import out_path
from agpipe.errors import ExitStatus

REPO = Path(__file__).resolve().parents[2]
SAMPLE = REPO / "sample_data"
DEM = SAMPLE / "dem.tif"
ROBOT = SAMPLE / "robots" / "paper.toml"
START, GOAL = "396042.5,3796497.5", "396352.5,3796497.5"
PLAN = ["plan", "--dem", str(DEM), "--start", START, "--goal", GOAL]
AGPIPE = Path(sys.executable).with_name("agpipe")
LONG = "d" * 500
SIMULATE = ["simulate", "--plan", "p", "--scenario", "s", "--robot", "r.toml", "--format", "ros1"]


def agpipe(*args: object, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    """Run the installed ``agpipe`` console script with ``args`` from a neutral folder."""
    if not AGPIPE.is_file():
        pytest.skip(f"the agpipe console script is not installed beside {sys.executable}")
    return subprocess.run(
        [str(AGPIPE), *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
        cwd="/",
        env={**os.environ, "COLUMNS": "200"},
    )


def one_error(done: subprocess.CompletedProcess[str], status: int) -> str:
    """The one ``error:`` line of a run that exited ``status`` with no traceback or panel."""
    assert done.returncode == status, (done.returncode, done.stderr)
    lines = [line for line in done.stderr.splitlines() if line.startswith("error: ")]
    assert len(lines) == 1, done.stderr
    both = done.stdout + done.stderr
    assert "Traceback" not in both and "╭" not in both and "internal error" not in both
    return lines[0]


def leftovers(folder: Path) -> list[Path]:
    """Temporary and staging files under ``folder`` (agpipe's and the SDKs')."""
    marks = (".tmp", ".partial-", ".old-", "agpipe-write-test")
    return [p for p in folder.rglob(".*") if any(m in p.name for m in marks)]


@pytest.fixture(scope="module")
def plan_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("plan") / "plan"
    done = agpipe(*PLAN, "--out", out)
    assert done.returncode == 0, done.stderr
    return out


@pytest.mark.parametrize(
    ("args", "says"),
    [
        ([*PLAN, "--cell-size", "1e308"], "'--cell-size': 1e308 is not in the range 0.001 to"),
        ([*PLAN, "--cell-size", "1e-30"], "'--cell-size': 1e-30 is not in the range 0.001 to"),
        ([*PLAN, "--seed", str(2**70)], f"'--seed': {2**70} is not in the range 0 to 4294967295"),
        ([*PLAN, "--rate", "nan"], "'--rate': nan is not in the range above 0 and at most 1000"),
        (
            [*SIMULATE, "--noise-scale", "1e300"],
            "'--noise-scale': 1e300 is not in the range 0 to 1000",
        ),
        (
            [*SIMULATE, "--mode-rate", "1e300"],
            "'--mode-rate': 1e300 is not in the range 0 to 1000 Hz",
        ),
        (["ingest", str(SAMPLE / "runs"), "--workers", "-3"], "'--workers': -3 is not in the"),
        (
            ["plan-batch", str(SAMPLE / "scenarios.csv"), "--scheduler", "notaurl"],
            "'notaurl' is not a Dask scheduler address",
        ),
        (
            ["ingest", str(SAMPLE / "runs"), "--scheduler", "tcp://localhost:99999"],
            "port 99999 is not in the range 1 to 65535",
        ),
    ],
)
def test_bad_numbers_and_addresses_exit_2_at_parse_time(
    args: list[str], says: str, tmp_path: Path
) -> None:
    t0 = time.monotonic()
    done = agpipe(*args, "--out", tmp_path / "out")
    assert says in one_error(done, ExitStatus.BAD_INPUT)
    assert time.monotonic() - t0 < 60  # no connection attempt, no planning
    assert not (tmp_path / "out").exists()


def test_every_numeric_option_has_a_range_and_every_output_refuses_empty() -> None:
    for name, module in command_modules().items():
        sub = typer.Typer()
        importlib.import_module(module).register(sub)
        for param in typer.main.get_command(sub).params:
            described = param.type_descriptor  # type: ignore[attr-defined]
            parser = described.parameter_info.parser
            if described.annotation in (int, float):
                assert getattr(parser, "bounds", None) is not None, f"{name} {param.name}"
            if param.name in ("out", "report"):
                assert parser is out_path, f"{name} --{param.name}"


def _out_cases(tmp_path: Path, *, file_out: bool = False) -> list[tuple[str, str]]:
    """Unusable ``--out`` values and what the error says; ``file_out``: the output is a file
    (calibrate's robot TOML), so an existing folder is the case, not an existing file."""
    a_file = tmp_path / "taken"
    a_file.write_text("keep me")
    (tmp_path / "folder").mkdir(exist_ok=True)
    first = (
        (str(tmp_path / "folder"), "is an existing folder, not a file")
        if file_out
        else (str(a_file), "is an existing file")
    )
    return [
        first,
        (str(a_file / "sub"), f"{a_file} is a file, not a folder"),
        ("/proc/agpipe", "kernel file system"),
        ("/sys/agpipe", "kernel file system"),
        (str(tmp_path / LONG), "File name too long"),
        ("", "an empty path is not an output"),
    ]


def _commands(plan_dir: Path, run: Path) -> dict[str, list[str]]:
    plan = ["--plan", str(plan_dir), "--scenario", "plan"]
    return {
        "plan": PLAN,
        "plan-batch": ["plan-batch", str(SAMPLE / "scenarios.csv")],
        "simulate": ["simulate", *plan, "--robot", str(ROBOT), "--format", "ros2-mcap"],
        "compare": ["compare", *plan, "--run", str(run)],
        "evaluate": ["evaluate", "--dem", str(DEM)],
        "ingest": ["ingest", str(SAMPLE / "runs")],
        "calibrate": ["calibrate", str(SAMPLE / "runs")],
    }


def test_every_out_is_checked_before_work(
    plan_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # Every command and every kind of unusable --out, in process (the same main() the console
    # script runs); then a few through the console script itself.
    for name, command in _commands(plan_dir, tmp_path / "run.bag").items():
        for out, says in _out_cases(tmp_path, file_out=name == "calibrate"):
            status = main([*command, "--out", out])
            err = capsys.readouterr().err
            lines = [line for line in err.splitlines() if line.startswith("error: ")]
            assert status == ExitStatus.BAD_INPUT and len(lines) == 1, (name, out, err)
            assert says in lines[0] and "Traceback" not in err, (name, out, err)
    assert (tmp_path / "taken").read_text() == "keep me"
    for out, _ in _out_cases(tmp_path)[2:]:
        status = main(["export-rerun", out])
        assert status == ExitStatus.BAD_INPUT, (out, capsys.readouterr().err)
    capsys.readouterr()
    for args in (
        [
            "simulate",
            "--plan",
            plan_dir,
            "--scenario",
            "plan",
            "--robot",
            ROBOT,
            "--format",
            "ros1",
            "--out",
            "/proc/x.bag",
        ],
        [*PLAN, "--out", ""],
        ["export-rerun", ""],
    ):
        line = one_error(agpipe(*args), ExitStatus.BAD_INPUT)
        assert "kernel file system" in line or "an empty path is not an output" in line


def test_non_utf8_runs_csv_is_one_error_line(plan_dir: Path, tmp_path: Path) -> None:
    runs = tmp_path / "runs.csv"
    runs.write_bytes(b"scenario_id,run\n\xff\xfe,x.bag\n")
    done = agpipe("compare", "--batch", plan_dir, "--runs", runs, "--out", tmp_path / "c")
    assert "not UTF-8 text" in one_error(done, ExitStatus.BAD_INPUT)
    runs.write_bytes(b"run_id,mass_kg\n\xff\xfe,3\n")
    done = agpipe(
        "calibrate", SAMPLE / "runs", "--out", tmp_path / "r.toml", "--runs", runs, "--workers", 1
    )
    assert f"{runs}: not a readable CSV file: not UTF-8 text" in one_error(done, 2)
    assert not (tmp_path / "r.toml").exists()


def test_symlink_loops_and_long_names_are_one_error_line(tmp_path: Path) -> None:
    (tmp_path / "a.tif").symlink_to(tmp_path / "b.tif")
    (tmp_path / "b.tif").symlink_to(tmp_path / "a.tif")
    loop = ["plan", "--dem", tmp_path / "a.tif", "--start", START, "--goal", GOAL]
    done = agpipe(*loop, "--out", tmp_path / "p")
    assert "a symlink loop" in one_error(done, ExitStatus.BAD_INPUT)
    long_dem = ["plan", "--dem", tmp_path / f"{LONG}.tif", "--start", START, "--goal", GOAL]
    done = agpipe(*long_dem, "--out", tmp_path / "p")
    assert "File name too long" in one_error(done, ExitStatus.BAD_INPUT)
    done = agpipe("ingest", tmp_path / LONG, "--out", tmp_path / "i")
    assert "File name too long" in one_error(done, ExitStatus.BAD_INPUT)
    # In a scenario CSV: the rows are error rows that say why (exit 1), the batch goes on.
    csv = tmp_path / "s.csv"
    head = "scenario_id,dem,start_x,start_y,goal_x,goal_y,robot\n"
    xy = f"{START},{GOAL}"
    csv.write_text(
        f"{head}long_dem,{LONG}.tif,{xy},\nlong_robot,{DEM},{xy},{LONG}.toml\n"
        f"loop,{tmp_path / 'a.tif'},{xy},\n"
    )
    done = agpipe("plan-batch", csv, "--out", tmp_path / "b")
    assert done.returncode == ExitStatus.NOT_OK, done.stderr
    assert "Traceback" not in done.stderr
    assert done.stderr.count("File name too long") == 2, done.stderr
    assert "a.tif: Too many levels of symbolic links" in done.stderr


def test_robot_values_out_of_physical_range(tmp_path: Path) -> None:
    robot = tmp_path / "r.toml"
    for table, says in (
        ("[energy]\nmass_kg = 1e308\n", "[energy] mass_kg = 1e+308 is out of range"),
        ("[energy]\nmotor_efficiency = 1.5\n", "[energy] motor_efficiency = 1.5 is out of range"),
        ("[energy]\narea_fly_m2 = 1e12\n", "[energy] area_fly_m2 = 1000000000000.0 is out of"),
    ):
        robot.write_text(table)
        done = agpipe(*PLAN, "--robot", robot, "--out", tmp_path / "p")
        assert f"{robot}: {says}" in one_error(done, ExitStatus.BAD_INPUT)
        assert not (tmp_path / "p").exists()


def test_bare_agpipe_is_plain_help_and_exit_2() -> None:
    done = agpipe()
    line = one_error(done, ExitStatus.BAD_INPUT)
    assert "no command given" in line
    assert done.stderr.startswith("Usage: agpipe [OPTIONS] COMMAND")
    assert "plan-batch" in done.stderr and "\x1b[" not in done.stderr and done.stdout == ""


def test_user_strings_are_printed_literally(tmp_path: Path) -> None:
    csv = tmp_path / "s.csv"
    csv.write_text(
        f"scenario_id,dem,start_x,start_y,goal_x,goal_y\n:thumbs_up:[b],none.tif,{START},{GOAL}\n"
    )
    done = agpipe("plan-batch", csv, "--out", tmp_path / "b")
    assert done.returncode == ExitStatus.NOT_OK, done.stderr
    assert ":thumbs_up:[b]: error: line 2: scenario id ':thumbs_up:[b]'" in done.stderr
    assert "\N{THUMBS UP SIGN}" not in done.stderr


def test_yaml_errors_are_one_line(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "metadata.yaml").write_text(
        "rosbag2_bagfile_information:\n  version: 5\n  files: [a, b\n  x: : :\n"
    )
    done = agpipe("ingest", bag, "--out", tmp_path / "i")
    assert "metadata.yaml: not a readable ROS2 bag metadata file" in one_error(done, 2)


PIPELINE = """
[pipeline]
name = "p"
out = "out"

[stages.ingest]
inputs.logs = ["{runs}"]
outputs.runs = "ingested"

[stages.plan]
kind = "plan-batch"
inputs.scenarios = "{scenarios}"
outputs.plans = "plans"
params.workers = {workers}
"""


@pytest.mark.parametrize(
    ("change", "says"),
    [
        ({"workers": "-3"}, "stages.plan.params.workers: -3 is not in the range 1 to 1024"),
        ({"scenarios": "missing.csv"}, "stages.plan.inputs.scenarios: "),
        ({"runs": "missing"}, "stages.ingest.inputs.logs: "),
        ({"out": '""'}, "pipeline.out: an empty path is not a folder"),
    ],
)
def test_run_checks_every_stage_before_the_first(
    tmp_path: Path, change: dict[str, str], says: str
) -> None:
    values = {"runs": str(SAMPLE / "runs"), "scenarios": str(SAMPLE / "scenarios.csv")}
    values["workers"] = "1"
    values.update({k: v for k, v in change.items() if k != "out"})
    text = PIPELINE.format(**values)
    if "out" in change:
        text = text.replace('out = "out"', f"out = {change['out']}")
    pipeline = tmp_path / "p.toml"
    pipeline.write_text(text)
    t0 = time.monotonic()
    line = one_error(agpipe("run", pipeline), ExitStatus.BAD_INPUT)
    assert f"{pipeline}: {says}" in line
    assert time.monotonic() - t0 < 60
    assert not (tmp_path / "out" / "ingested").exists()  # the first stage did not run
