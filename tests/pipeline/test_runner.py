"""``agpipe run``: a pipeline over generated inputs runs end to end, skips every stage the
second time, re-runs only a changed stage and what follows it, and stops the dependants of a
failed stage."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from agpipe.cli.main import app
from agpipe.config import load_robot
from agpipe.pipeline import STATE_NAME, StageStatus, hash_path, load_pipeline, run_pipeline
from tests.pipeline.conftest import Inputs

PIPELINE = """
[pipeline]
name = "test"
root = "data"
out = "../out"

[stages.ingest]
inputs.logs = ["runs"]
outputs.runs = "ingested"

[stages.calibrate]
inputs.runs = ["@ingest.runs"]
inputs.prior = "prior.toml"
inputs.dem = "dem.tif"
outputs.robot = "robot.toml"
outputs.report = "calibration"

[stages.plan]
kind = "plan-batch"
inputs.scenarios = "scenarios.csv"
inputs.robot = "@calibrate.robot"
outputs.plans = "plans"
params.in_process = true
params.mcap = false

[stages.compare]
inputs.plans = "@plan.plans"
inputs.runs = "runs.csv"
inputs.ingested = "@ingest.runs"
outputs.compare = "compare"
params.rrd = false

[stages.export]
inputs.plans = "@plan.plans"
outputs.viewers = "viewers"
"""
STAGES = ("ingest", "calibrate", "plan", "compare", "export")


def statuses(report: object) -> dict[str, str]:
    return {o.stage: o.status.value for o in report.outcomes}  # type: ignore[attr-defined]


def test_second_run_skips_and_a_changed_input_reruns_only_what_follows(
    pipeline_inputs: Inputs, tmp_path: Path
) -> None:
    pipeline_inputs.copy_to(tmp_path / "data")
    path = tmp_path / "pipeline.toml"
    path.write_text(PIPELINE)
    spec = load_pipeline(path)
    assert [s.name for s in spec.stages] == list(STAGES)
    out = tmp_path / "out"

    first = run_pipeline(spec)
    assert statuses(first) == dict.fromkeys(STAGES, "ran"), first.outcomes
    calibrated = load_robot(out / "robot.toml")
    assert calibrated.calibration  # written by calibrate, read by plan-batch
    summary = pq.read_table(out / "plans" / "summary.parquet").to_pylist()
    assert [r["status"] for r in summary] == ["ok"]
    assert summary[0]["param_hash"] == calibrated.param_hash()
    metrics = pq.read_table(out / "compare" / "metrics.parquet").to_pylist()
    assert [(m["scenario_id"], m["status"], m["complete"]) for m in metrics] == [("S1", "ok", True)]
    notes = json.loads(metrics[0]["notes"])
    assert any("run read from" in n and "ingested" in n for n in notes)
    assert (out / "viewers" / "S1.rrd").is_file()
    assert (out / "calibration" / "report.md").is_file()
    leftovers = [p.name for p in out.iterdir() if ".partial-" in p.name or ".old-" in p.name]
    assert leftovers == []
    state = json.loads((out / STATE_NAME).read_text())
    assert set(state["stages"]) == set(STAGES)
    assert state["stages"]["plan"]["inputs"]["robot"][0]["path"] == "@calibrate.robot"

    second = run_pipeline(spec)
    assert statuses(second) == dict.fromkeys(STAGES, "skipped")

    # A new modification time alone is not a change: inputs are hashed by content.
    os.utime(tmp_path / "data" / "scenarios.csv")
    assert statuses(run_pipeline(spec)) == dict.fromkeys(STAGES, "skipped")

    # Change the scenario CSV: plan-batch and what depends on it run again, nothing before it.
    csv = tmp_path / "data" / "scenarios.csv"
    csv.write_text(csv.read_text().replace("hybrid,0,", "hybrid,5,"))
    third = run_pipeline(spec)
    assert statuses(third) == {
        "ingest": "skipped",
        "calibrate": "skipped",
        "plan": "ran",
        "compare": "ran",
        "export": "ran",
    }
    assert pq.read_table(out / "plans" / "summary.parquet").column("seed").to_pylist() == [5]

    # Change the prior robot: calibration and everything after it run again; ingest does not.
    prior = tmp_path / "data" / "prior.toml"
    prior.write_text(prior.read_text().replace('name = "paper-hexacopter"', 'name = "prior-2"'))
    fourth = run_pipeline(spec)
    assert statuses(fourth) == {
        "ingest": "skipped",
        "calibrate": "ran",
        "plan": "ran",
        "compare": "ran",
        "export": "ran",
    }
    forced = run_pipeline(spec, force=True)
    assert statuses(forced) == dict.fromkeys(STAGES, "ran")


def test_failed_stage_blocks_its_dependants_only(pipeline_inputs: Inputs, tmp_path: Path) -> None:
    data = pipeline_inputs.copy_to(tmp_path / "data")
    (data / "scenarios.csv").write_text("scenario_id,dem,start_x,colour\nS1,dem.tif,1,red\n")
    text = PIPELINE.replace('inputs.robot = "@calibrate.robot"\n', "")
    path = tmp_path / "pipeline.toml"
    path.write_text(text)
    spec = load_pipeline(path)
    report = run_pipeline(spec)
    by = {o.stage: o for o in report.outcomes}
    assert by["plan"].status is StageStatus.FAILED
    assert "scenarios.csv" in by["plan"].message and "colour" in by["plan"].message
    assert by["compare"].status is StageStatus.BLOCKED
    assert by["compare"].message == "not run: it depends on plan, which failed"
    assert by["export"].status is StageStatus.BLOCKED
    assert by["ingest"].status is by["calibrate"].status is StageStatus.RAN
    assert not report.ok
    state = json.loads((tmp_path / "out" / STATE_NAME).read_text())
    assert set(state["stages"]) == {"ingest", "calibrate"}
    assert not (tmp_path / "out" / "compare").exists()

    result = CliRunner().invoke(app, ["run", str(path)])
    assert result.exit_code == 1
    assert "ingest (ingest): skipped" in result.stdout
    assert "plan (plan-batch): failed" in result.stderr
    assert "error: stage plan failed" in result.stderr


def test_hash_path_follows_content_not_names_of_temporaries(tmp_path: Path) -> None:
    folder = tmp_path / "f"
    (folder / "sub").mkdir(parents=True)
    (folder / "a.txt").write_text("a")
    (folder / "sub" / "b.txt").write_text("b")
    before = hash_path(folder)
    (folder / ".a.txt.1234.tmp").write_text("half written")
    assert hash_path(folder) == before
    (folder / "sub" / "b.txt").write_text("B")
    assert hash_path(folder) != before
    (folder / "sub" / "b.txt").write_text("b")
    (folder / "sub" / "b.txt").rename(folder / "sub" / "c.txt")
    assert hash_path(folder) != before
    with pytest.raises(Exception, match="does not exist"):
        hash_path(tmp_path / "missing")
