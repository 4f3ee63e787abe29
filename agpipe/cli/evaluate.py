"""``agpipe evaluate``: the paper's switching-point comparison on a DEM (report, CSV, figures)."""

from __future__ import annotations

import shlex
from typing import Annotated

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from agpipe.cli.options import (
    DemOpt,
    OutDirOpt,
    ResolutionOpt,
    RobotOpt,
    handle_errors,
    number,
    stderr_console,
)
from agpipe.config import load_robot
from agpipe.evaluate import ExperimentSpec, evaluate, total_runs
from agpipe.files import ensure_output_dir
from agpipe.planning.names import OptimizerName
from agpipe.planning.optimise import OPTIMIZERS
from agpipe.ranges import EVALUATIONS, REGION_SIZE_M, SEED, SEEDS, SWITCHES, Range

_PAIRS = Range(1, 1000, integer=True)

__all__ = ["evaluate_command", "register"]


def _pair_distance(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError as err:
        raise typer.BadParameter(
            f"--pair-distance must be MIN,MAX in metres, got {text!r}"
        ) from err
    if not 0.0 < lo <= hi:
        raise typer.BadParameter(f"--pair-distance needs 0 < MIN <= MAX, got {text!r}")
    return lo, hi


def _optimizers(text: str) -> tuple[str, ...]:
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    unknown = [n for n in names if n not in OPTIMIZERS]
    if unknown or not names:
        raise typer.BadParameter(
            f"--optimizers: unknown {', '.join(unknown) or '(none given)'}; choose from "
            f"{', '.join(OPTIMIZERS)} (none is always included)"
        )
    if OptimizerName.BAS not in names:
        raise typer.BadParameter("--optimizers must include bas (the Wilcoxon reference)")
    return names


@handle_errors
def evaluate_command(
    dem: DemOpt,
    out: OutDirOpt,
    seeds: Annotated[
        int,
        typer.Option(
            "--seeds", help=f"Seeds per optimiser and pair, {SEEDS.text()}.", parser=number(SEEDS)
        ),
    ] = 30,
    evaluations: Annotated[
        int,
        typer.Option(
            "--evaluations",
            help=f"Fitness evaluations per switching point, {EVALUATIONS.text()}.",
            parser=number(EVALUATIONS),
        ),
    ] = 200,
    resolution: ResolutionOpt = 12.0,
    region_size: Annotated[
        float,
        typer.Option(
            "--region-size",
            help=f"Side of each region, {REGION_SIZE_M.text()}.",
            parser=number(REGION_SIZE_M),
        ),
    ] = 3600.0,
    pairs: Annotated[
        int,
        typer.Option(
            "--pairs", help=f"Start/goal pairs per region, {_PAIRS.text()}.", parser=number(_PAIRS)
        ),
    ] = 3,
    pair_distance: Annotated[
        str, typer.Option("--pair-distance", help="MIN,MAX start-goal distance in metres.")
    ] = "1500,2500",
    max_switches: Annotated[
        int,
        typer.Option(
            "--max-switches",
            help=f"Keep pairs whose plan has at most this many, {SWITCHES.text()}.",
            parser=number(SWITCHES),
        ),
    ] = 6,
    optimizers: Annotated[
        str,
        typer.Option("--optimizers", help=f"Comma-separated, from {', '.join(OPTIMIZERS)}."),
    ] = ",".join(OPTIMIZERS),
    selection_seed: Annotated[
        int,
        typer.Option(
            "--selection-seed",
            help=f"Seed of the start/goal draws, {SEED.text()}.",
            parser=number(SEED),
        ),
    ] = 0,
    robot: RobotOpt = None,
) -> None:
    """Reproduce the paper's comparison of switching-point optimisers.

    Picks a low-altitude, a high-altitude and a composite region of the DEM (resampled to
    --resolution), fixed start/goal pairs where the hybrid plan flies and is ok, and runs every
    optimiser over --seeds seeds at --evaluations evaluations per switching point. Writes
    DIR/evaluation.md (tables: energy, saving against none, search time, R, Wilcoxon test
    against bas), DIR/runs.csv (one row per plan), DIR/paths.png and DIR/soc.png.
    """
    ensure_output_dir(out)  # an unusable --out fails now, not after an hour of runs
    spec = ExperimentSpec(
        dem=dem,
        resolution_m=float(resolution) if resolution else 12.0,
        region_size_m=region_size,
        pairs_per_region=pairs,
        pair_distance_m=_pair_distance(pair_distance),
        max_switches=max_switches,
        selection_seed=selection_seed,
        seeds=seeds,
        evaluations=evaluations,
        optimizers=_optimizers(optimizers),
        robot=load_robot(robot),
    )
    args = [
        f"--dem {shlex.quote(str(dem))}",
        f"--out {shlex.quote(str(out))}",
        f"--seeds {seeds}",
        f"--evaluations {evaluations}",
        f"--resolution {spec.resolution_m:g}",
        f"--region-size {region_size:g}",
        f"--pairs {pairs}",
        f"--pair-distance {pair_distance}",
        f"--max-switches {max_switches}",
        f"--optimizers {','.join(spec.optimizers)}",
        f"--selection-seed {selection_seed}",
    ]
    if robot is not None:
        args.append(f"--robot {shlex.quote(str(robot))}")
    command = "agpipe evaluate " + " ".join(args)
    console = stderr_console()
    with Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        console=console,
        transient=True,
    ) as bar:
        task = bar.add_task("selecting regions", total=total_runs(spec))

        def progress(label: str, steps: int) -> None:
            bar.update(task, advance=steps, description=label)

        result, outputs = evaluate(spec, out, command, progress)
    typer.echo(
        f"{len(result.records)} runs in {result.elapsed_s:.0f} s: {outputs.report}, "
        f"{outputs.runs}, {outputs.paths_png}, {outputs.soc_png}"
    )


def register(app: typer.Typer) -> None:
    app.command("evaluate")(evaluate_command)
