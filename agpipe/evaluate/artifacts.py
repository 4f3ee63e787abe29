"""Run the experiment and write its outputs: the Markdown report, the per-run CSV, the figures."""

from __future__ import annotations

import csv
import dataclasses
import io
from pathlib import Path

from agpipe.evaluate.experiment import ExperimentResult, ExperimentSpec, Progress, run_experiment
from agpipe.evaluate.markdown import markdown_report
from agpipe.evaluate.plots import plot_paths, plot_soc
from agpipe.outputs.parquet import atomic_write_bytes

__all__ = ["EvaluationOutputs", "evaluate", "write_outputs"]


@dataclasses.dataclass(frozen=True)
class EvaluationOutputs:
    report: Path
    runs: Path
    paths_png: Path
    soc_png: Path


def _runs_csv(result: ExperimentResult) -> bytes:
    buf = io.StringIO()
    fields = [f.name for f in dataclasses.fields(result.records[0])] + ["saved_pct"]
    writer = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    writer.writeheader()
    for rec in result.records:
        writer.writerow({**dataclasses.asdict(rec), "saved_pct": rec.saved_pct})
    return buf.getvalue().encode()


def write_outputs(result: ExperimentResult, out_dir: Path, command: str) -> EvaluationOutputs:
    """Write ``evaluation.md``, ``runs.csv``, ``paths.png`` and ``soc.png`` into ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths_png = plot_paths(result, out_dir / "paths.png")
    soc_png = plot_soc(result, out_dir / "soc.png")
    runs = atomic_write_bytes(_runs_csv(result), out_dir / "runs.csv")
    text = markdown_report(result, command, [paths_png.name, soc_png.name])
    report = atomic_write_bytes(text.encode(), out_dir / "evaluation.md")
    return EvaluationOutputs(report, runs, paths_png, soc_png)


def evaluate(
    spec: ExperimentSpec, out_dir: Path, command: str, progress: Progress | None = None
) -> tuple[ExperimentResult, EvaluationOutputs]:
    """Run the experiment of ``spec`` and write its outputs."""
    result = run_experiment(spec, progress)
    return result, write_outputs(result, out_dir, command)
