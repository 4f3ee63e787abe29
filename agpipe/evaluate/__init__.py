"""The paper's switching-point experiment: regions, pairs, every optimiser, report and figures."""

from agpipe.evaluate.artifacts import EvaluationOutputs, evaluate, write_outputs
from agpipe.evaluate.experiment import (
    REGION_KINDS,
    ExperimentResult,
    ExperimentSpec,
    Pair,
    Region,
    RunRecord,
    run_experiment,
    select_regions,
    total_runs,
)
from agpipe.evaluate.markdown import comparison_rows, markdown_report, wilcoxon_vs

__all__ = [
    "REGION_KINDS",
    "EvaluationOutputs",
    "ExperimentResult",
    "ExperimentSpec",
    "Pair",
    "Region",
    "RunRecord",
    "comparison_rows",
    "evaluate",
    "markdown_report",
    "run_experiment",
    "select_regions",
    "total_runs",
    "wilcoxon_vs",
    "write_outputs",
]
