"""``agpipe export-rerun``: Rerun recordings for a finished batch (or ``agpipe plan`` output)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from agpipe.batch.export import ExportOutcome, export_rerun
from agpipe.cli.options import fail, handle_errors, out_path, rate_option, stderr_console
from agpipe.errors import OutputError
from agpipe.files import ensure_output_dir
from agpipe.outputs.timeline import DEFAULT_RATE_HZ, check_rate

__all__ = ["export_rerun_command", "register"]


@handle_errors
def export_rerun_command(
    out: Annotated[
        Path,
        typer.Argument(help="Output folder of agpipe plan-batch or agpipe plan.", parser=out_path),
    ],
    rate: Annotated[float, rate_option("each plan's timeline in the .rrd files")] = DEFAULT_RATE_HZ,
) -> None:
    """Write DIR/rerun/<scenario_id>.rrd for every ok or infeasible scenario of DIR, from
    DIR/summary.parquet, the waypoints dataset and DIR/switch_points.parquet; each DEM is read
    again from the summary's dem column.

    Exit status 0 when every such scenario was written, 1 when some could not be (each is
    named on stderr), 2 when DIR holds no summary.
    """
    ensure_output_dir(out, "DIR")  # before any DEM is read
    ensure_output_dir(out / "rerun", "DIR")
    console = stderr_console()
    progress = Progress(
        TextColumn("export-rerun"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        console=console,
        disable=not console.is_terminal,
    )
    task = progress.add_task("export", total=None)

    def on_row(outcome: ExportOutcome) -> None:
        progress.advance(task)
        if outcome.error:
            console.print(f"{outcome.scenario_id}: error: {outcome.error}", markup=False)

    written_before = 0

    def counted(outcome: ExportOutcome) -> None:
        nonlocal written_before
        written_before += outcome.path is not None
        on_row(outcome)

    try:
        with progress:
            outcomes = export_rerun(out, counted, rate_hz=check_rate(rate))
    except OutputError as err:  # a full disk: the files after it are not written
        raise fail(f"{err}; {written_before} .rrd files were written before it", 1) from err
    written = sum(o.path is not None for o in outcomes)
    skipped = sum(bool(o.skipped) for o in outcomes)
    failed = sum(bool(o.error) for o in outcomes)
    typer.echo(
        f"wrote {written} .rrd files to {out / 'rerun'} ({skipped} skipped: error rows or "
        f"repeated ids, {failed} failed)"
    )
    if failed:
        raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    app.command("export-rerun")(export_rerun_command)
