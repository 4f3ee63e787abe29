"""``agpipe compare`` on the command line: one pair, a runs CSV with a bad row, bad input."""

from __future__ import annotations

from pathlib import Path

import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from agpipe.cli.main import app
from agpipe.errors import ScenarioError
from agpipe.outputs.schema import check_table
from tests.compare.conftest import Compared, Scene

runner = CliRunner()


def test_one_pair(scene: Scene, same_robot: Compared, tmp_path: Path) -> None:
    out = tmp_path / "one"
    args = ["compare", "--plan", str(scene.plan_dir), "--scenario", "S1"]
    args += ["--run", str(same_robot.run), "--out", str(out), "--align", "start", "--no-rrd"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "S1: complete, energy error" in result.stdout
    assert (out / "compare.mcap").is_file() and not (out / "compare.rrd").exists()
    row = pq.read_table(out / "metrics.parquet").to_pylist()[0]
    assert row["align"] == "start" and row["time_offset_s"] == 0.0


def test_batch_keeps_going_past_a_bad_pair(
    scene: Scene, same_robot: Compared, halfway: Compared, tmp_path: Path
) -> None:
    runs = tmp_path / "runs.csv"
    runs.write_text(
        "scenario_id,run,align\n"
        f"S1,{same_robot.run},\n"
        f"S1,{halfway.run},auto\n"
        f"nope,{same_robot.run},\n"
    )
    out = tmp_path / "batch"
    args = ["compare", "--batch", str(scene.plan_dir), "--runs", str(runs), "--out", str(out)]
    result = runner.invoke(app, [*args, "--no-mcap", "--no-rrd"])
    assert result.exit_code == 1, result.output
    assert "compared 2 of 3 pairs (0 mismatched, 1 failed)" in result.stdout
    table = pq.read_table(out / "metrics.parquet")
    assert check_table(table, "compare_metrics") == []
    rows = table.to_pylist()
    assert [r["status"] for r in rows] == ["ok", "ok", "error"]
    assert [r["complete"] for r in rows] == [True, False, False]
    assert "line 4" in rows[2]["reason"] and "'nope'" in rows[2]["reason"]
    assert (out / "S1" / "report.md").is_file() and (out / "S1-2" / "report.md").is_file()
    report = (out / "report.md").read_text()
    assert "[S1](S1/report.md)" in report and "[S1](S1-2/report.md)" in report
    assert "error: line 4" in report


def test_bad_input_is_one_error_line(scene: Scene, tmp_path: Path) -> None:
    plan = ["--plan", str(scene.plan_dir), "--scenario", "S1"]
    cases = [
        ([*plan, "--out", str(tmp_path)], "give --plan DIR --scenario ID --run PATH"),
        ([*plan, "--run", "x.bag", "--batch", str(tmp_path), "--out", str(tmp_path)], "not both"),
        ([*plan, "--run", str(tmp_path / "none.bag"), "--out", str(tmp_path)], "does not exist"),
        (
            [*plan, "--run", "x.bag", "--align", "later", "--out", str(tmp_path)],
            "expected auto, start or an offset",
        ),
        (
            ["--plan", str(tmp_path), "--scenario", "S1", "--run", "x.bag", "--out", str(tmp_path)],
            "has no summary.parquet",
        ),
    ]
    for args, message in cases:
        result = runner.invoke(app, ["compare", *args])
        assert result.exit_code == 2, (args, result.output)
        assert message in result.stderr, (args, result.stderr)
    runs = tmp_path / "runs.csv"
    runs.write_text("scenario_id,run,robot\nS1,x.bag,r.toml\n")
    result = runner.invoke(
        app,
        [
            "compare",
            "--batch",
            str(scene.plan_dir),
            "--runs",
            str(runs),
            "--out",
            str(tmp_path / "b"),
        ],
    )
    assert result.exit_code == 2
    assert "unknown column(s) robot; valid columns: scenario_id, run, align, dem" in result.stderr


def test_runs_csv_rows_that_cannot_be_compared(scene: Scene, tmp_path: Path) -> None:
    from agpipe.compare import compare_batch, read_runs_csv

    runs = tmp_path / "runs.csv"
    runs.write_text(
        "scenario_id,run,align\n../escape,run.bag,\nS1,,\nS1,run.bag,soon\nS1,run.bag\n\n"
    )
    pairs = read_runs_csv(runs)
    assert [p.line for p in pairs] == [2, 3, 4, 5]
    assert "run is empty" in pairs[1].error and "align 'soon'" in pairs[2].error
    assert pairs[3].error == "line 5: 2 cells, header has 3"
    out = tmp_path / "out"
    result = compare_batch(scene.plan_dir, runs, out)
    assert result.n_failed == 4
    assert "not a safe file name" in result.rows[0]["reason"]
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "metrics.parquet", "report.md"]
    assert not (tmp_path / "escape").exists()
    runs.write_text("")
    with pytest.raises(ScenarioError, match="empty file"):
        read_runs_csv(runs)
    runs.write_text("run\nx.bag\n")
    with pytest.raises(ScenarioError, match="missing column"):
        read_runs_csv(runs)
