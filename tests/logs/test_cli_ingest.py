"""``agpipe ingest`` through typer's CliRunner."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from agpipe.cli.main import app
from agpipe.logs import read_run, read_runs
from tests.logs.conftest import write_run
from tests.logs.synthetic import Truth

runner = CliRunner()


def test_ingest_folder_of_logs(tmp_path: Path, truth: Truth) -> None:
    logs = tmp_path / "logs"
    (logs / "day1").mkdir(parents=True)
    write_run(logs, "ros1", truth)
    write_run(logs / "day1", "ros2-mcap", truth, with_mode=False)
    out = tmp_path / "out"
    result = runner.invoke(app, ["ingest", str(logs), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "run: ros1 (ros) 4.0 s, battery=40 pose=200 imu=400 gnss=20 mode=3" in result.output
    assert "run_mcap: ros2-mcap (ros)" in result.output and "missing mode" in result.output
    assert f"2 runs in {out / 'runs.parquet'}" in result.output
    runs = read_runs(out)
    assert sorted(runs["run_id"]) == ["run", "run_mcap"]
    assert read_run(out, "run_mcap")["mode"]["inferred"].all()


def test_ingest_with_profile_and_fly_height(tmp_path: Path, truth: Truth) -> None:
    log = write_run(tmp_path, "ros1", truth, with_mode=False)
    profile = tmp_path / "p.toml"
    profile.write_text('name = "plain"\nbase = "ros"\n[imu]\ntopic = "/imu/data"\n')
    out = tmp_path / "out"
    args = ["ingest", str(log), "--out", str(out), "--profile", str(profile), "--fly-height", "9"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert read_runs(out)["profile"].tolist() == ["plain"]
    assert read_run(out, "run")["mode"]["mode"].tolist() == ["drive"]  # never 9 m up


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--profile", "rosx"], "error: unknown profile 'rosx'"),
        (["--profile", "missing.toml"], "error: profile file missing.toml does not exist"),
    ],
)
def test_bad_options(tmp_path: Path, truth: Truth, args: list[str], message: str) -> None:
    log = write_run(tmp_path, "mcap", truth)
    result = runner.invoke(app, ["ingest", str(log), "--out", str(tmp_path / "o"), *args])
    assert result.exit_code == 2
    assert message in result.output
    assert "Traceback" not in result.output


def test_bad_logs_in_a_folder_exit_1_and_keep_the_good_runs(tmp_path: Path, truth: Truth) -> None:
    logs = tmp_path / "logs"
    logs.mkdir()
    write_run(logs, "ros1", truth)
    (logs / "broken.ulg").write_bytes(b"ULog\x01\x12\x35" + b"\0" * 10)
    (logs / "empty.mcap").write_bytes(b"")
    out = tmp_path / "out"
    result = runner.invoke(app, ["ingest", str(logs), "--out", str(out), "--workers", "1"])
    assert result.exit_code == 1  # some logs not ok; 2 only when no log could be ingested
    assert "error: " in result.output and "broken.ulg: not a readable PX4 ULog" in result.output
    assert "empty.mcap: the file is empty" in result.output
    assert "2 of 3 logs could not be ingested" in result.output
    assert result.output.count("error: ") == 2  # one error line per failure
    assert read_runs(out)["run_id"].tolist() == ["run"]


def test_empty_folder_is_an_error(tmp_path: Path) -> None:
    result = runner.invoke(app, ["ingest", str(tmp_path), "--out", str(tmp_path / "out")])
    assert result.exit_code == 2
    assert f"error: {tmp_path}: no robot logs found in this folder" in result.output
    assert not (tmp_path / "out").exists()


def test_help_explains_the_outputs() -> None:
    result = runner.invoke(app, ["ingest", "--help"])
    assert result.exit_code == 0
    assert "runs.parquet" in result.output and "--profile" in result.output
