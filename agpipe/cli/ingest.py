"""``agpipe ingest``: robot logs (ROS1, ROS2, MCAP, PX4 ULog) into canonical Parquet tables."""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from agpipe.cli.options import OutDirOpt, fail, handle_errors
from agpipe.logs.formats import LogPath, discover_logs
from agpipe.logs.ingest import IngestFailure, RunRecord, ingest_paths, resolve_profile
from agpipe.logs.modes import ModeInference

__all__ = ["ingest", "register"]


@handle_errors
def ingest(
    paths: Annotated[
        list[Path],
        typer.Argument(
            help="Logs: ROS1 .bag files, ROS2 bag folders (metadata.yaml), .mcap files, PX4 .ulg "
            "files, or folders searched recursively for them.",
            show_default=False,
        ),
    ],
    out: OutDirOpt,
    profile: Annotated[
        str,
        typer.Option(
            "--profile",
            help="Topic profile: auto (detect per log), ros, px4-ros2, ulog, or a profile TOML "
            "file (see docs/ingest.md).",
        ),
    ] = "auto",
    fly_height_m: Annotated[
        float,
        typer.Option(
            "--fly-height",
            help="Mode inference without a mode topic or land detector: height above the start "
            "(m) above which the robot counts as flying.",
            min=0.0,
        ),
    ] = ModeInference.fly_height_m,
    quiet: Annotated[
        bool, typer.Option("--quiet", "-q", help="No progress bar or summary.")
    ] = False,
) -> None:
    """Read robot logs and write OUT/<run_id>/{battery,pose,imu,gnss,mode}.parquet (the streams
    each run has) and the run index OUT/runs.parquet.

    Only the topics of the profile are read. Conventions found in the data (battery current
    sign, SOC scale, frames, time stamps) are applied and listed in runs.parquet notes;
    repairs and losses (truncated files, unsorted or missing time stamps) in its warnings.
    A log that cannot be read is reported and the others are still ingested; the exit status
    is then 2.
    """
    chosen = resolve_profile(profile)
    found = discover_logs(paths)
    console = Console(stderr=True, quiet=quiet)
    done: list[RunRecord] = []

    with Progress(
        TextColumn("[progress.description]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=console,
        transient=True,
    ) as progress:
        task = progress.add_task("ingesting", total=len(found.logs))

        def advance(log: LogPath, outcome: RunRecord | IngestFailure) -> None:
            if isinstance(outcome, RunRecord):
                done.append(outcome)
            progress.update(task, advance=1, description=f"ingested {log.path.name}")

        result = ingest_paths(
            paths,
            out,
            chosen if chosen is not None else "auto",
            inference=ModeInference(fly_height_m=fly_height_m),
            on_log=advance,
            logs=found.logs,
        )
    failures = [IngestFailure(p, str(err)) for p, err in found.rejected] + list(result.failures)
    if not quiet:
        for run in done:
            missing = f", missing {','.join(run.streams_missing)}" if run.streams_missing else ""
            warned = f", {len(run.warnings)} warnings" if run.warnings else ""
            counts = " ".join(f"{s}={run.counts[s]}" for s in run.streams)
            typer.echo(
                f"{run.run_id}: {run.format} ({run.profile}) {run.duration_s:.1f} s, "
                f"{counts}{missing}{warned}"
            )
            for warning in run.warnings:
                typer.echo(f"  warning: {warning}")
        typer.echo(f"{len(done)} runs in {out / 'runs.parquet'}")
    for failure in failures:
        typer.echo(f"error: {failure.reason}", err=True)
    if failures:
        raise fail(f"{len(failures)} of {len(failures) + len(done)} logs could not be ingested")


def _paragraphs(doc: str) -> str:
    """A docstring with its wrapped lines joined, so that ``--help`` re-wraps it cleanly."""
    blocks = inspect.cleandoc(doc).split("\n\n")
    return "\n\n".join(" ".join(block.split()) for block in blocks)


def register(app: typer.Typer) -> None:
    """Add ``agpipe ingest`` to ``app``."""
    app.command("ingest", help=_paragraphs(ingest.__doc__ or ""))(ingest)
