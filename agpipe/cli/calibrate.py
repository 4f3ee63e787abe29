"""``agpipe calibrate``: learn the robot's energy model and M-index from its logs."""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import Annotated

import typer
from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

from agpipe.calibration import CalibrationOptions, CalibrationOutput, calibrate_paths
from agpipe.cli.options import (
    CellSizeOpt,
    ResolutionOpt,
    SchedulerOpt,
    WorkersOpt,
    fail,
    handle_errors,
    number,
    one_line,
    out_path,
    stderr_console,
)
from agpipe.files import ensure_output_dir, ensure_output_file
from agpipe.logs import IngestFailure, LogPath, RunRecord
from agpipe.logs.parallel import ingest_pool
from agpipe.ranges import CELL_SIZE_M, PERCENTILE
from agpipe.run_facts import parse_runs_map

__all__ = ["calibrate", "register"]


def _mount(text: str | None) -> tuple[float, float, float] | None:
    if text is None:
        return None
    try:
        values = [float(p) for p in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 3 or not all(abs(v) < float("inf") for v in values):
        raise typer.BadParameter(f"--imu-mount must be ROLL,PITCH,YAW in degrees, got {text!r}")
    return values[0], values[1], values[2]


@handle_errors
def calibrate(
    paths: Annotated[
        list[Path],
        typer.Argument(
            help="Logs (ROS1 .bag, ROS2 bag folders, .mcap, PX4 .ulg, or folders of them) or "
            "folders written by agpipe ingest.",
            show_default=False,
        ),
    ],
    out: Annotated[
        Path, typer.Option("--out", help="Robot TOML to write (atomically).", parser=out_path)
    ],
    prior: Annotated[
        Path | None,
        typer.Option(
            "--prior",
            help="Robot TOML with what logs cannot tell (mass, rotors, battery capacity) and the "
            "starting values (default: the paper's robot).",
            dir_okay=False,
        ),
    ] = None,
    dem: Annotated[
        Path | None,
        typer.Option(
            "--dem",
            help="DEM the robot drove on: slopes under the track for the pitch/roll limits, the "
            "landing slope limit, and the grid step.",
            dir_okay=False,
        ),
    ] = None,
    cell_size: CellSizeOpt = None,
    resolution: ResolutionOpt = None,
    report: Annotated[
        Path | None,
        typer.Option("--report", help="Folder for report.md and the power plots.", parser=out_path),
    ] = None,
    profile: Annotated[
        str,
        typer.Option("--profile", help="Topic profile for logs not yet ingested (see ingest)."),
    ] = "auto",
    drive_step: Annotated[
        float | None,
        typer.Option(
            "--drive-step",
            help="Planner grid step in metres (default: the DEM's cell size); needed for a "
            f"per-step standby energy and for the turn limit; {CELL_SIZE_M.text()}.",
            parser=number(CELL_SIZE_M),
        ),
    ] = None,
    imu_mount: Annotated[
        str | None,
        typer.Option(
            "--imu-mount",
            help="IMU orientation in the robot body as ROLL,PITCH,YAW degrees (a base_link -> "
            "imu static transform); default: level a rotated IMU automatically.",
        ),
    ] = None,
    percentile: Annotated[
        float,
        typer.Option(
            "--percentile",
            help=f"Percentile of the sustained angles that becomes a limit, {PERCENTILE.text()}.",
            parser=number(PERCENTILE),
        ),
    ] = CalibrationOptions.limit_percentile,
    holdout: Annotated[
        list[Path] | None,
        typer.Option(
            "--holdout",
            help="Logs to predict with the fit and compare with their measured energy (never "
            "fitted on); repeat for several. Results in REPORT/calibration.json.",
        ),
    ] = None,
    runs_csv: Annotated[
        Path | None,
        typer.Option(
            "--runs",
            help="CSV of per-run facts: run_id (or the log's file name) and mass_kg or payload_kg "
            "(other layouts: --runs-map).",
            dir_okay=False,
        ),
    ] = None,
    runs_map: Annotated[
        str | None,
        typer.Option(
            "--runs-map",
            help="Columns of the --runs CSV as KEY=COLUMN[:UNIT],...: run_id, mass_kg or "
            "payload_kg with a unit kg|g|lb|oz (e.g. run_id=flight,payload_kg=payload:g). "
            "Default: the [runs] section of a table --profile, else run_id, mass_kg, payload_kg.",
        ),
    ] = None,
    accept_prior_mismatch: Annotated[
        bool,
        typer.Option(
            "--accept-prior-mismatch",
            help="Exit 0 even when the logs contradict the prior (the contradiction is still "
            "printed and recorded in the robot file).",
        ),
    ] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress or summary.")] = False,
    workers: WorkersOpt = None,
    scheduler: SchedulerOpt = None,
) -> None:
    """Fit the energy model (motor efficiency, drag, rolling friction, standby, switch energy)
    by robust least squares on the measured power of every run, and the M-index limits (pitch,
    roll, turn, landing slope) from where the robot drove; write the robot file OUT with a
    calibration table (sources, hashes, date, version, every estimate with its 95% interval)
    and, with --report, a Markdown report with plots.

    A parameter the logs cannot identify keeps its prior value and the report says why.
    Runs and flight segments are screened for energy (bench logs, zero or constant power while
    flying, SITL, clock jumps) the same alone or in a folder. When the logs contradict the prior
    (hover power below the ideal of its mass, a voltage that does not fit its cells, another
    robot kind), a warning line is printed, it is recorded in the robot file's [calibration]
    table, and the exit status is 1 unless --accept-prior-mismatch is given.
    """
    if runs_map is not None and runs_csv is None:
        raise fail("--runs-map says how to read a --runs CSV; give --runs too")
    ensure_output_file(out)  # before any log is read
    if report is not None:
        ensure_output_dir(report, "--report")
    options = CalibrationOptions(
        drive_step_m=drive_step, imu_mount_rpy_deg=_mount(imu_mount), limit_percentile=percentile
    )
    console = stderr_console(quiet=quiet)
    with Progress(
        SpinnerColumn(),
        TextColumn("{task.description}", markup=False),
        TimeElapsedColumn(),
        console=console,
        transient=True,
    ) as progress:
        task = progress.add_task("starting", total=None)

        def on_log(log: LogPath, outcome: RunRecord | IngestFailure) -> None:
            progress.update(task, description=f"ingested {log.path.name}")

        def on_stage(text: str) -> None:
            progress.update(task, description=text)

        output = calibrate_paths(
            paths,
            out,
            prior=prior,
            dem=dem,
            report=report,
            profile=profile,
            options=options,
            cell_size_m=cell_size,
            resolution_m=resolution,
            on_log=on_log,
            on_stage=on_stage,
            holdout=tuple(holdout or ()),
            runs_csv=runs_csv,
            runs_map=parse_runs_map(runs_map) if runs_map is not None else None,
            pool=ingest_pool(workers, scheduler),
        )
    for failure in (*output.failures, *output.warnings):
        typer.echo(f"warning: {one_line(failure)}", err=True)
    result = output.result
    typer.echo(result.screen_summary, err=True)
    for line in result.contradictions:
        typer.echo(f"warning: prior mismatch: {line}", err=True)
    if not quiet:
        _summary(output)
    if result.contradictions and not accept_prior_mismatch:
        typer.echo(
            "error: the logs contradict the prior (see the warnings; recorded in the robot "
            "file's [calibration] contradictions); exit 1 (--accept-prior-mismatch to accept)",
            err=True,
        )
        raise typer.Exit(1)


def _summary(output: CalibrationOutput) -> None:
    result = output.result
    if result.structure is not None:
        typer.echo(f"model structure: {result.structure.summary}")
    for e in result.energy.estimates:
        typer.echo(f"{e.name} = {e.value:.6g} ({e.status}: {e.reason})")
    for le in result.limits.estimates:
        if le.status != "reported":
            typer.echo(f"{le.name} = {le.value:.4g} ({le.status}: {le.reason})")
    written = f"wrote {output.robot_path}"
    if output.report_path is not None:
        written += f" and {output.report_path}"
    typer.echo(written)


def _paragraphs(doc: str) -> str:
    blocks = inspect.cleandoc(doc).split("\n\n")
    return "\n\n".join(" ".join(block.split()) for block in blocks)


def register(app: typer.Typer) -> None:
    """Add ``agpipe calibrate`` to ``app``."""
    app.command("calibrate", help=_paragraphs(calibrate.__doc__ or ""))(calibrate)
