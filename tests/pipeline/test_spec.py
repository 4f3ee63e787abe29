"""Pipeline files: the typed stage graph, and one error naming the file and key for each kind
of mistake."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from agpipe.cli.main import app
from agpipe.errors import PipelineError
from agpipe.pipeline import load_pipeline
from agpipe.pipeline.stages import CompareStageParams, PlanBatchParams

REPO = Path(__file__).resolve().parents[2]

GOOD = """
[pipeline]
name = "p"
out = "out"

[stages.compare]
inputs.plans = "@plan.plans"
inputs.runs = "runs.csv"
outputs.compare = "cmp"
params.goal_tolerance_m = 3

[stages.plan]
kind = "plan-batch"
inputs.scenarios = "s.csv"
outputs.plans = "plans"
params.workers = 2
"""


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "p.toml"
    path.write_text(text)
    return path


def test_graph_orders_stages_by_dependency(tmp_path: Path) -> None:
    spec = load_pipeline(write(tmp_path, GOOD))
    assert [s.name for s in spec.stages] == ["plan", "compare"]
    plan, compare = spec.stages
    assert plan.params == PlanBatchParams(workers=2)
    assert compare.params == CompareStageParams(goal_tolerance_m=3.0)
    assert compare.depends_on == ("plan",)
    assert plan.output("plans") == tmp_path / "out" / "plans"
    (item,) = dict(compare.inputs)["runs"]
    assert item.path == tmp_path / "runs.csv"
    assert spec.dependants("plan") == ("compare",)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (("[pipeline]", "colour = 1\n[pipeline]"), "p.toml: colour: unknown key (valid: pipeline"),
        (('name = "p"', 'name = "p"\nversion = "1"'), "pipeline.version: unknown key"),
        (
            ("params.workers = 2", "params.cores = 2"),
            "stages.plan.params.cores: unknown key (valid: workers, scheduler, in_process",
        ),
        (
            ("params.workers = 2", 'params.workers = "two"'),
            "stages.plan.params.workers: expected int, got 'two'",
        ),
        (("params.workers = 2", "params.mcap = 1"), "stages.plan.params.mcap: expected bool"),
        (("params.workers = 2", "params.risk = 1.5"), "stages.plan.params: risk = 1.5: expected"),
        (('kind = "plan-batch"', 'kind = "plan"'), "stages.plan.kind: unknown stage kind 'plan'"),
        (
            ('inputs.scenarios = "s.csv"', 'inputs.csv = "s.csv"'),
            "stages.plan.inputs.csv: unknown key (valid: scenarios, robot)",
        ),
        (('inputs.scenarios = "s.csv"', ""), "stages.plan.inputs.scenarios: missing"),
        (
            ('inputs.scenarios = "s.csv"', 'inputs.scenarios = ["a.csv", "b.csv"]'),
            "stages.plan.inputs.scenarios: expected one path, got a list",
        ),
        (('"@plan.plans"', '"@planner.plans"'), "no stage named 'planner'"),
        (('"@plan.plans"', '"@plan.summary"'), "stage plan has no output 'summary'"),
        (('"@plan.plans"', '"@plan"'), "a stage output is written '@stage.output'"),
        (
            ('outputs.compare = "cmp"', 'outputs.compare = "../elsewhere"'),
            "is not inside the output folder",
        ),
        (
            ('outputs.compare = "cmp"', 'outputs.compare = "plans/cmp"'),
            "plans overlaps the output of compare.compare",
        ),
        (
            (
                'inputs.scenarios = "s.csv"',
                'inputs.scenarios = "s.csv"\ninputs.robot = "@compare.compare"',
            ),
            "dependency cycle",
        ),
        (("[stages.plan]", '[stages."bad name"]'), "a stage name is letters"),
        (('"@plan.plans"', '"out/plans"'), "is written by @plan.plans: refer to it as"),
    ],
)
def test_mistakes_name_the_file_and_key(
    tmp_path: Path, change: tuple[str, str], message: str
) -> None:
    old, new = change
    assert old in GOOD
    with pytest.raises(PipelineError) as info:
        load_pipeline(write(tmp_path, GOOD.replace(old, new, 1)))
    assert message in str(info.value)
    assert str(tmp_path / "p.toml") in str(info.value)


def test_unreadable_files(tmp_path: Path) -> None:
    with pytest.raises(PipelineError, match="does not exist"):
        load_pipeline(tmp_path / "none.toml")
    with pytest.raises(PipelineError, match="not valid TOML"):
        load_pipeline(write(tmp_path, "[pipeline\n"))
    with pytest.raises(PipelineError, match="stages: no stages defined"):
        load_pipeline(write(tmp_path, "[pipeline]\nname = 'x'\n"))
    result = CliRunner().invoke(app, ["run", str(write(tmp_path, "[stages.x]\nkind = 'y'\n"))])
    assert result.exit_code == 2
    assert "stages.x.kind: unknown stage kind 'y'" in result.stderr


def test_the_demo_pipeline_is_valid() -> None:
    spec = load_pipeline(REPO / "pipelines" / "demo.toml")
    assert [s.kind for s in spec.stages] == ["ingest", "calibrate", "plan-batch", "compare"]
    assert spec.out_dir == REPO / "demo_out"
    for stage in spec.stages:
        for _, items in stage.inputs:
            for item in items:
                assert item.stage is not None or item.path is not None
                if item.path is not None:
                    assert item.path.is_relative_to(REPO / "sample_data")
