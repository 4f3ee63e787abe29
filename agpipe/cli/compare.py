"""``agpipe compare``: a plan against a recorded run (or many pairs), metrics and viewer files."""

from __future__ import annotations

import inspect
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, SpinnerColumn, TextColumn

from agpipe.cli.options import (
    PLAN_DIR_OPTION,
    SCENARIO_OPTION,
    OutDirOpt,
    fail,
    handle_errors,
    number,
    rate_option,
    stderr_console,
)
from agpipe.compare.align import AlignParams, TimeRequest
from agpipe.compare.comparison import CompareOptions, RunPair, compare_batch, compare_run
from agpipe.compare.metrics import CompareMetrics, MetricParams
from agpipe.compare.report import band_summary
from agpipe.files import ensure_output_dir
from agpipe.outputs.timeline import DEFAULT_RATE_HZ, check_rate
from agpipe.ranges import DISTANCE_M

__all__ = ["compare", "metrics_line", "register"]


def _pct(value: float) -> str:
    return "n/a" if not math.isfinite(value) else f"{value:+.2f}%"


def _num(value: float, unit: str, fmt: str = ".2f") -> str:
    return "n/a" if not math.isfinite(value) else f"{value:{fmt}} {unit}"


def metrics_line(scenario_id: str, m: CompareMetrics | Mapping[str, Any]) -> str:
    """One line with the headline metrics of a pair."""
    values = m.scalars() if isinstance(m, CompareMetrics) else m

    def get(key: str) -> Any:
        return values[key]

    state = (
        "complete"
        if get("complete")
        else f"incomplete ({math.floor(100 * get('completed_fraction'))}%)"
    )
    return (
        f"{scenario_id}: {state}, energy error {_pct(get('energy_error_pct'))} "
        f"(fly {_pct(get('fly_energy_error_pct'))}, drive {_pct(get('drive_energy_error_pct'))}), "
        f"SOC RMSE {_num(get('soc_rmse'), '', '.4f').strip()}, cross-track RMSE "
        f"{_num(get('cross_track_rmse_m'), 'm')} max {_num(get('cross_track_max_m'), 'm')}, "
        f"duration error {_num(get('duration_error_s'), 's', '+.1f')}, switch distance "
        f"{_num(get('switch_distance_m'), 'm')}; band: {band_summary(values)}"
    )


@handle_errors
def compare(
    out: OutDirOpt,
    plan: Annotated[Path | None, PLAN_DIR_OPTION] = None,
    scenario: Annotated[str | None, SCENARIO_OPTION] = None,
    run: Annotated[
        Path | None,
        typer.Option(
            "--run",
            help="Recorded run (ROS1 bag, ROS2 bag folder, MCAP, ULog) or an ingested run folder.",
        ),
    ] = None,
    dem: Annotated[
        Path | None,
        typer.Option(
            "--dem",
            help="DEM for the viewers' terrain (default: the one the plan names).",
            dir_okay=False,
        ),
    ] = None,
    align: Annotated[
        str,
        typer.Option(
            "--align",
            help="auto (match motion onsets), start (plan starts at the run's first sample) or "
            "OFFSET (seconds into the run at which the plan starts).",
        ),
    ] = "auto",
    batch: Annotated[
        Path | None,
        typer.Option(
            "--batch", help="Plan folder of many scenarios (with --runs).", file_okay=False
        ),
    ] = None,
    runs: Annotated[
        Path | None,
        typer.Option(
            "--runs",
            help="CSV of pairs: scenario_id, run (relative to the CSV), optional align, dem.",
            dir_okay=False,
        ),
    ] = None,
    position: Annotated[
        str,
        typer.Option(
            "--position",
            help="Run position: auto (odometry in frame map, else GNSS, else local odometry "
            "moved to the plan's start), odometry or gnss.",
        ),
    ] = "auto",
    profile: Annotated[
        str, typer.Option("--profile", help="Ingest profile of recorded runs (see ingest).")
    ] = "auto",
    goal_tolerance: Annotated[
        float | None,
        typer.Option(
            "--goal-tolerance",
            help=f"Metres from the goal that count as arrived (default: one plan cell), "
            f"{DISTANCE_M.text()}.",
            parser=number(DISTANCE_M),
        ),
    ] = None,
    rate: Annotated[
        float, rate_option("the plan and the run in compare.mcap and compare.rrd")
    ] = DEFAULT_RATE_HZ,
    no_mcap: Annotated[bool, typer.Option("--no-mcap", help="Do not write compare.mcap.")] = False,
    no_rrd: Annotated[bool, typer.Option("--no-rrd", help="Do not write compare.rrd.")] = False,
) -> None:
    """Put a plan next to a real run on one time line: metrics (energy, SOC, cross-track,
    duration, switch places) in OUTDIR/metrics.parquet and metrics.json, Foxglove
    OUTDIR/compare.mcap (/plan/* and /real/*), Rerun OUTDIR/compare.rrd and OUTDIR/report.md
    with plots.

    One pair: --plan DIR --scenario ID --run PATH. Many: --batch DIR --runs RUNS.csv (one
    folder per pair under OUTDIR, and one table). A run that does not overlap the plan in space
    or time (after the alignment) is a mismatch: no metrics, its reason on the terminal and in
    the files. Exit status 0 when every pair was compared, 1 when some pair is a mismatch or
    failed (its row says why), 2 on bad input.
    """
    single = plan is not None or scenario is not None or run is not None
    if batch is not None or runs is not None:
        if single:
            raise fail("give either --plan/--scenario/--run or --batch/--runs, not both")
        if batch is None or runs is None:
            raise fail("--batch needs --runs (and --runs needs --batch)")
    elif plan is None or scenario is None or run is None:
        raise fail("give --plan DIR --scenario ID --run PATH (or --batch DIR --runs RUNS.csv)")
    ensure_output_dir(out)  # an unusable --out fails now, not after reading the runs
    options = CompareOptions(
        align=TimeRequest.parse(align),
        align_params=AlignParams(position=position),
        metric_params=MetricParams(goal_tolerance_m=goal_tolerance or None),
        profile=profile,
        write_mcap=not no_mcap,
        write_rrd=not no_rrd,
        rate_hz=check_rate(rate),
    )
    console = stderr_console()
    if batch is not None and runs is not None:
        progress = Progress(
            TextColumn("compare"),
            BarColumn(),
            MofNCompleteColumn(),
            console=console,
            disable=not console.is_terminal,
        )
        task = progress.add_task("pairs", total=None)

        def on_pair(pair: RunPair, row: dict[str, Any]) -> None:
            progress.advance(task)
            if row["status"] != "ok":
                console.print(f"{pair.scenario_id}: {row['status']}: {row['reason']}", markup=False)
            else:
                console.print(metrics_line(pair.scenario_id, row), markup=False)

        with progress:
            result = compare_batch(batch, runs, out, options=options, on_pair=on_pair)
        n_mismatch = sum(r["status"] == "mismatch" for r in result.rows)
        typer.echo(
            f"compared {len(result.rows) - result.n_failed} of {len(result.rows)} pairs "
            f"({n_mismatch} mismatched, {result.n_failed - n_mismatch} failed); wrote "
            f"{out / 'metrics.parquet'} and {out / 'report.md'}"
        )
        if result.n_failed:
            raise typer.Exit(1)
        return
    assert plan is not None and scenario is not None and run is not None
    with Progress(
        SpinnerColumn(),
        TextColumn("{task.description}"),
        console=console,
        transient=True,
        disable=not console.is_terminal,
    ) as bar:
        bar.add_task(f"comparing {scenario} with {run.name}", total=None)
        result_one = compare_run(plan, scenario, run, out, dem=dem, options=options)
    if result_one.metrics is None:
        typer.echo(f"{scenario}: mismatch: {result_one.reason}")
        typer.echo(f"wrote {', '.join(str(f) for f in result_one.files)}")
        raise typer.Exit(1)
    typer.echo(metrics_line(scenario, result_one.metrics))
    typer.echo(f"wrote {', '.join(str(f) for f in result_one.files)}")


def _paragraphs(doc: str) -> str:
    """``doc`` with each paragraph on one line, so that the help text wraps to the terminal."""
    blocks = inspect.cleandoc(doc).split("\n\n")
    return "\n\n".join(" ".join(block.split()) for block in blocks)


def register(app: typer.Typer) -> None:
    app.command("compare", help=_paragraphs(compare.__doc__ or ""))(compare)
