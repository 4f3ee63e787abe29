"""``agpipe ingest``: robot logs (ROS1, ROS2, MCAP, PX4 ULog, CSV/Parquet telemetry) into
canonical Parquet tables."""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import Annotated

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from agpipe.batch.errors import SchedulerLostError
from agpipe.cli.options import (
    OutDirOpt,
    SchedulerOpt,
    fail,
    handle_errors,
    number,
    one_line,
    stderr_console,
)
from agpipe.errors import ExitStatus
from agpipe.files import ensure_output_dir
from agpipe.logs.formats import LogPath, discover_logs
from agpipe.logs.ingest import (
    IngestFailure,
    RunRecord,
    resolve_profile,
    without_facts_tables,
)
from agpipe.logs.modes import ModeInference
from agpipe.logs.parallel import ingest_paths, ingest_pool
from agpipe.ranges import FLY_HEIGHT_M, WORKERS

__all__ = ["ingest", "register"]


@handle_errors
def ingest(
    paths: Annotated[
        list[Path],
        typer.Argument(
            help="Logs: ROS1 .bag files, ROS2 bag folders (metadata.yaml), .mcap files, PX4 .ulg "
            "files, .csv/.parquet telemetry tables (with a table --profile), or folders searched "
            "recursively for them.",
            show_default=False,
        ),
    ],
    out: OutDirOpt,
    profile: Annotated[
        str,
        typer.Option(
            "--profile",
            help="Topic profile: auto (detect per log), ros, px4-ros2, ulog, ardupilot, table, "
            "or a profile TOML file (see docs/ingest.md; a table profile maps CSV/Parquet "
            "columns).",
        ),
    ] = "auto",
    fly_height_m: Annotated[
        float,
        typer.Option(
            "--fly-height",
            help="Mode inference without a mode topic or land detector: height above the "
            "take-off point (m) above which the robot counts as flying (with the vertical speed "
            f"and the IMU; see docs/ingest.md, Mode), {FLY_HEIGHT_M.text()}.",
            parser=number(FLY_HEIGHT_M),
        ),
    ] = ModeInference.fly_height_m,
    workers: Annotated[
        int | None,
        typer.Option(
            "--workers",
            help="Local worker processes, one log per task (default: all cores; 1 reads the "
            f"logs one after the other in one worker), {WORKERS.text()}.",
            parser=number(WORKERS),
        ),
    ] = None,
    scheduler: SchedulerOpt = None,
    resume: Annotated[
        bool,
        typer.Option(
            "--resume",
            help="Skip logs already in OUT/runs.parquet with the same content (an interrupted "
            "ingest keeps every run it finished).",
        ),
    ] = False,
    quiet: Annotated[
        bool, typer.Option("--quiet", "-q", help="No progress bar or summary.")
    ] = False,
) -> None:
    """Read robot logs and write OUT/<run_id>/{battery,pose,imu,gnss,wind,mode}.parquet (the streams
    each run has) and the run index OUT/runs.parquet.

    Only the topics of the profile are read. Conventions found in the data (battery current
    sign, SOC scale, frames, time stamps) are applied and listed in runs.parquet notes;
    repairs and losses (truncated files, unsorted or missing time stamps) in its warnings.
    Logs are read one per task on local worker processes (or a Dask cluster), with the same
    results as on one worker. A log that cannot be read is reported and the others are still
    ingested. Exit status 0 when every log was ingested, 1 when some could not be, 2 when none
    could (or on bad options), 3 on an internal error, 130 when interrupted (the finished runs
    are kept; --resume skips them next time).
    """
    if scheduler is not None and workers is not None:
        raise fail("--workers sets local processes; a --scheduler cluster has its own workers")
    chosen = resolve_profile(profile)
    found = discover_logs(paths, tables=chosen is not None and chosen.table is not None)
    logs = without_facts_tables(found.logs, chosen)
    ensure_output_dir(out)  # before any log is read
    console = stderr_console(quiet=quiet)
    done: list[RunRecord] = []

    with Progress(
        TextColumn("{task.description}", markup=False),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=console,
        transient=True,
    ) as progress:
        task = progress.add_task("ingesting", total=len(logs))

        def advance(log: LogPath, outcome: RunRecord | IngestFailure) -> None:
            if isinstance(outcome, RunRecord):
                done.append(outcome)
            progress.update(task, advance=1, description=f"ingested {log.path.name}")

        try:
            result = ingest_paths(
                paths,
                out,
                chosen if chosen is not None else "auto",
                inference=ModeInference(fly_height_m=fly_height_m),
                on_log=advance,
                logs=logs,
                pool=ingest_pool(workers, scheduler),
                resume=resume,
            )
        except KeyboardInterrupt:
            raise fail(
                f"interrupted after {len(done)} runs; they are in {out / 'runs.parquet'}, run "
                "again with --resume to finish",
                ExitStatus.INTERRUPTED,
            ) from None
        except SchedulerLostError as err:
            raise fail(
                f"{err}; the {len(done)} runs ingested so far are in {out / 'runs.parquet'}: "
                "run again with --resume on a running scheduler to finish",
                ExitStatus.NOT_OK,
            ) from None
    failures = [IngestFailure(p, str(err)) for p, err in found.rejected] + list(result.failures)
    if not quiet:
        for run in done:
            missing = f", missing {','.join(run.streams_missing)}" if run.streams_missing else ""
            warned = f", {len(run.warnings)} warnings" if run.warnings else ""
            counts = " ".join(f"{s}={run.counts[s]}" for s in run.streams)
            notices = "".join(f"; {n}" for n in run.notices)
            typer.echo(
                f"{run.run_id}: {run.format} ({run.profile}) {run.duration_s:.1f} s, "
                f"{counts}{missing}{warned}{notices}"
            )
            for warning in run.warnings:
                typer.echo(f"  warning: {one_line(warning)}")
        skipped = f", {len(result.unchanged)} unchanged (resume)" if result.unchanged else ""
        typer.echo(f"{len(done)} runs in {out / 'runs.parquet'}{skipped}")
    for failure in failures:
        typer.echo(f"error: {one_line(failure.reason)}", err=True)
    if any(f.internal for f in failures):
        raise typer.Exit(ExitStatus.INTERNAL)
    if failures:
        total = len(failures) + len(done) + len(result.unchanged)
        typer.echo(f"{len(failures)} of {total} logs could not be ingested", err=True)
        ingested_any = bool(done or result.unchanged)
        raise typer.Exit(ExitStatus.NOT_OK if ingested_any else ExitStatus.BAD_INPUT)


def _paragraphs(doc: str) -> str:
    """A docstring with its wrapped lines joined, so that ``--help`` re-wraps it cleanly."""
    blocks = inspect.cleandoc(doc).split("\n\n")
    return "\n\n".join(" ".join(block.split()) for block in blocks)


def register(app: typer.Typer) -> None:
    """Add ``agpipe ingest`` to ``app``."""
    app.command("ingest", help=_paragraphs(ingest.__doc__ or ""))(ingest)
