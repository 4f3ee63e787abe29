"""``agpipe run pipelines/NAME.toml``: run a declarative pipeline, skipping unchanged stages."""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import Annotated

import typer
from rich.status import Status

from agpipe.cli.options import handle_errors, one_line, stderr_console
from agpipe.pipeline import StageOutcome, StageSpec, StageStatus, load_pipeline, run_pipeline

__all__ = ["register", "run"]


@handle_errors
def run(
    pipeline: Annotated[
        Path,
        typer.Argument(help="Pipeline file (pipelines/NAME.toml).", dir_okay=False),
    ],
    force: Annotated[
        bool, typer.Option("--force", help="Re-run every stage, changed or not.")
    ] = False,
) -> None:
    """Run the stages of PIPELINE (ingest, calibrate, plan-batch, compare, export) in
    dependency order. A stage whose inputs (hashed by content) and parameters are unchanged
    since its last successful run, and whose outputs exist, is skipped; the record is
    OUT/.agpipe-state.json. A failed stage stops the stages that depend on it.

    Exit status 0 when every stage ran or was skipped, 1 when some stage failed (its line says
    why), 2 on a bad pipeline file.
    """
    spec = load_pipeline(pipeline)
    console = stderr_console()
    typer.echo(f"pipeline {spec.name}: {len(spec.stages)} stages, output {spec.out_dir}")
    status = Status("", console=console)
    if console.is_terminal:
        status.start()

    def on_start(stage: StageSpec) -> None:
        status.update(f"{stage.name} ({stage.kind})")

    def on_stage(o: StageOutcome) -> None:
        took = f" in {o.elapsed_s:.1f} s" if o.status is StageStatus.RAN else ""
        line = f"{o.stage} ({o.kind}): {o.status.value}{took}: {one_line(o.message)}"
        if o.status in (StageStatus.FAILED, StageStatus.BLOCKED):
            console.print(line, markup=False)
        else:
            typer.echo(line)

    try:
        report = run_pipeline(spec, force=force, on_start=on_start, on_stage=on_stage)
    finally:
        status.stop()
    counts = ", ".join(
        f"{len(report.by_status(s))} {s.value}" for s in StageStatus if report.by_status(s)
    )
    typer.echo(f"pipeline {spec.name}: {counts}")
    if not report.ok:
        failed = ", ".join(report.by_status(StageStatus.FAILED))
        typer.echo(f"error: stage {failed} failed", err=True)
        raise typer.Exit(1)


def _paragraphs(doc: str) -> str:
    """``doc`` with each paragraph on one line, so that the help text wraps to the terminal."""
    blocks = inspect.cleandoc(doc).split("\n\n")
    return "\n\n".join(" ".join(block.split()) for block in blocks)


def register(app: typer.Typer) -> None:
    app.command("run", help=_paragraphs(run.__doc__ or ""))(run)
