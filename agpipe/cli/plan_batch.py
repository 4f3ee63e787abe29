"""``agpipe plan-batch``: plan every scenario of a CSV on local cores or a Dask cluster."""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from agpipe.batch import (
    BatchOptions,
    BatchReport,
    DaskPool,
    ProcessPool,
    RowOutcome,
    SchedulerLostError,
    WorkerPool,
    local_cores,
    run_batch,
)
from agpipe.cli.options import (
    OutDirOpt,
    RiskOpt,
    SchedulerOpt,
    WorkersOpt,
    fail,
    handle_errors,
    number,
    rate_option,
    stderr_console,
)
from agpipe.energy.band import NO_BAND_NOTE
from agpipe.errors import ExitStatus, OutputError
from agpipe.files import ensure_output_dir
from agpipe.outputs.timeline import DEFAULT_RATE_HZ, check_rate
from agpipe.ranges import TASK_TIMEOUT_S

__all__ = ["ProgressDisplay", "band_line", "plan_batch", "register", "report_line"]


class ProgressDisplay:
    """A rich progress bar on stderr with counts per status and an ETA, and one stderr line per
    row that is not ok. The bar is drawn only on a terminal; the lines are always printed."""

    def __init__(self, console: Console) -> None:
        self.console = console
        self.progress = Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[counts]}"),
            TimeElapsedColumn(),
            TextColumn("ETA"),
            TimeRemainingColumn(),
            console=console,
            disable=not console.is_terminal,
        )
        self._task = self.progress.add_task("planning", total=None, counts="")
        self._counts = {"ok": 0, "infeasible": 0, "error": 0}

    def __enter__(self) -> ProgressDisplay:
        self.progress.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.progress.stop()

    def note(self, text: str) -> None:
        """One line of its own (the kernels' compile, agpipe.warmup)."""
        self.console.print(text, markup=False, highlight=False)

    def started(self, total: int, to_plan: int, where: str) -> None:
        self.console.print(f"planning {to_plan} of {total} scenarios on {where}")
        self.progress.update(self._task, total=total)

    def row_done(self, row: RowOutcome) -> None:
        self._counts[row.status] = self._counts.get(row.status, 0) + 1
        counts = " ".join(f"{k} {v}" for k, v in self._counts.items())
        self.progress.update(self._task, advance=1, counts=counts)
        if row.status != "ok":
            reason = row.reason
            if not reason.startswith(f"line {row.line}:"):
                reason = f"line {row.line}: {reason}"
            self.console.print(f"{row.scenario_id}: {row.status}: {reason}", markup=False)

    def interrupted(self, running: int) -> None:
        self.console.print(
            f"interrupted: letting {running} running scenarios finish (Ctrl-C again to stop now)"
        )


def report_line(report: BatchReport) -> str:
    """The last line of the command: how many rows of each status, and what was planned."""
    counts = ", ".join(f"{v} {k}" for k, v in report.counts().items())
    sources = report.sources()
    how = ", ".join(
        f"{sources[k]} {label}"
        for k, label in (
            ("planned", "planned"),
            ("resumed", "unchanged"),
            ("invalid", "bad rows"),
            ("crashed", "crashed"),
        )
        if sources.get(k)
    )
    if report.interrupted:
        return (
            f"interrupted: {len(report.rows)} of {report.total} scenarios finished: {counts} "
            f"({how}); run again with --resume to finish"
        )
    band = band_line(report)
    return f"{report.total} scenarios: {counts} ({how}) in {report.elapsed_s:.1f} s{band}"


def band_line(report: BatchReport) -> str:
    """The band's part of the last line: how many plans carry a band and the highest reserve
    breach probability (``; band: 12 plans, breach up to 3.2 % (s7)``), or ``; no uncertainty
    calibrated`` when no plan has one; empty when nothing was planned."""
    banded = [r for r in report.rows if math.isfinite(r.breach_probability)]
    if not banded:
        planned = any(r.status in ("ok", "infeasible") for r in report.rows)
        return f"; {NO_BAND_NOTE}" if planned else ""
    worst = max(banded, key=lambda r: r.breach_probability)
    return (
        f"; band: {len(banded)} plans, breach up to {100 * worst.breach_probability:.1f} % "
        f"({worst.scenario_id})"
    )


@handle_errors
def plan_batch(
    scenarios: Annotated[
        Path,
        typer.Argument(
            help="Scenario CSV: scenario_id, dem, start_x, start_y, goal_x, goal_y and optional "
            "crs, planner, optimizer, evaluations, seed, robot, soc0, soc_ref, cell_size, "
            "resolution, smooth, risk. Paths are relative to the CSV.",
            exists=True,
            dir_okay=False,
        ),
    ],
    out: OutDirOpt,
    workers: WorkersOpt = None,
    scheduler: SchedulerOpt = None,
    resume: Annotated[
        bool,
        typer.Option(
            "--resume",
            help="Skip scenarios already in DIR with the same inputs (row, DEM and robot file).",
        ),
    ] = False,
    rerun: Annotated[
        bool, typer.Option("--rerun", help="Also write DIR/rerun/<id>.rrd per scenario.")
    ] = False,
    no_mcap: Annotated[
        bool, typer.Option("--no-mcap", help="Do not write DIR/mcap/<id>.mcap.")
    ] = False,
    rate: Annotated[
        float, rate_option("each plan's timeline in the MCAP and .rrd files")
    ] = DEFAULT_RATE_HZ,
    task_timeout: Annotated[
        float,
        typer.Option(
            "--task-timeout",
            help="Seconds a scenario may go without a result after it was handed to a worker "
            "before it is handed to another (the first worker may be hung or stopped); a "
            "second timeout makes it an error row that --resume tries again; "
            f"{TASK_TIMEOUT_S.text()}.",
            parser=number(TASK_TIMEOUT_S),
        ),
    ] = BatchOptions.task_timeout_s,
    risk: RiskOpt = None,
) -> None:
    """Plan every row of SCENARIOS and write DIR/summary.parquet (one row per CSV row, sorted by
    scenario id), DIR/waypoints/scenario_id=ID/, DIR/switch_points.parquet, DIR/timings.parquet
    (the planning times) and DIR/mcap/ID.mcap. The same inputs give the same bytes in all but
    timings.parquet, on any number of workers and after any --resume.

    Each scenario's files are written as it finishes, so an interrupted batch keeps them and
    --resume finishes it. A bad row or a failed plan is a summary row with its status and
    reason; the others are still planned. Exit status 0 when every row is ok, 1 when some row is
    infeasible or an error or the Dask scheduler was lost midway (the finished rows are kept;
    --resume finishes), 2 on a bad CSV file or options, 130 when interrupted.
    """
    if scheduler is not None and workers is not None:
        raise fail("--workers sets local processes; a --scheduler cluster has its own workers")
    factory: Callable[[], WorkerPool]
    if scheduler is not None:
        factory = partial(DaskPool, scheduler)
    else:
        factory = partial(ProcessPool, workers or local_cores())
    ensure_output_dir(out)  # an unusable --out fails now, not after planning

    options = BatchOptions(
        resume=resume,
        write_mcap=not no_mcap,
        write_rrd=rerun,
        rate_hz=check_rate(rate),
        task_timeout_s=task_timeout,
        warm_up=scheduler is None,  # a Dask cluster's workers have their own caches
        risk=risk,
    )
    console = stderr_console()
    try:
        with ProgressDisplay(console) as display:
            report = run_batch(scenarios, out, factory, options, display)
    except KeyboardInterrupt:
        raise fail(
            "interrupted; finished scenarios are kept, run again with --resume", 130
        ) from None
    except OutputError as err:  # a full disk: some rows are not written
        raise fail(
            f"{err}; the scenarios finished before it are kept, free some space and run "
            "again with --resume",
            ExitStatus.NOT_OK,
        ) from err
    except SchedulerLostError as err:
        raise fail(
            f"{err}; the scenarios finished so far are kept in {out}: run again with --resume "
            "on a running scheduler to finish",
            ExitStatus.NOT_OK,
        ) from None
    typer.echo(report_line(report))
    if report.interrupted:
        raise typer.Exit(130)
    if not report.all_ok:
        raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    app.command("plan-batch")(plan_batch)
