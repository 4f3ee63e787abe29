"""``agpipe simulate``: run a planned path with a "true" robot and write it as a ROS bag."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.markup import escape
from rich.progress import Progress

from agpipe.cli.options import (
    PlanDirOpt,
    ScenarioOpt,
    handle_errors,
    number,
    one_line,
    out_path,
    stderr_console,
)
from agpipe.config import load_robot
from agpipe.files import ensure_output_dir, ensure_output_file
from agpipe.ranges import MODE_RATE_HZ, NOISE_SCALE, SEED, STOP_FRACTION
from agpipe.simulate import (
    BagFormat,
    NoiseParams,
    SensorRates,
    TerrainSampler,
    read_planned_run,
    simulate_run,
    terrain_sampler,
)

__all__ = ["register", "simulate"]


@handle_errors
def simulate(
    plan: PlanDirOpt,
    scenario: ScenarioOpt,
    robot: Annotated[
        Path,
        typer.Option(
            "--robot",
            help="Parameter TOML of the true robot that drives and flies.",
            dir_okay=False,
        ),
    ],
    fmt: Annotated[
        BagFormat,
        typer.Option("--format", help="ros1 (.bag file), ros2-sqlite or ros2-mcap (bag folder)."),
    ],
    out: Annotated[
        Path,
        typer.Option("--out", help="Bag to write (file for ros1, else folder).", parser=out_path),
    ],
    seed: Annotated[
        int,
        typer.Option(
            "--seed",
            help=f"Seed of the sensor noise and of the start time, {SEED.text()}.",
            parser=number(SEED),
        ),
    ] = 0,
    noise_scale: Annotated[
        float,
        typer.Option(
            "--noise-scale",
            help=f"Multiply every sensor noise (0: noise-free), {NOISE_SCALE.text()}.",
            parser=number(NOISE_SCALE),
        ),
    ] = 1.0,
    stop_at: Annotated[
        float,
        typer.Option(
            "--stop-at",
            help=f"End the run after this fraction of its duration, {STOP_FRACTION.text()}.",
            parser=number(STOP_FRACTION),
        ),
    ] = 1.0,
    dem: Annotated[
        Path | None,
        typer.Option(
            "--dem", help="DEM under the path: body roll from its cross slope.", dir_okay=False
        ),
    ] = None,
    compress: Annotated[
        bool, typer.Option("--compress", help="LZ4 (ros1) or zstd (ros2) compression.")
    ] = False,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="Replace OUT once the new bag is complete.")
    ] = False,
    mode_rate: Annotated[
        float,
        typer.Option(
            "--mode-rate",
            help="Repeat /mode at this rate in Hz (0: only at the start and at every change), "
            f"{MODE_RATE_HZ.text()}.",
            parser=number(MODE_RATE_HZ),
        ),
    ] = 0.0,
) -> None:
    """Execute scenario SCENARIO of a plan with the true robot ROBOT (its own speeds, energy
    model, battery sag and sensor noise) and write /battery (10 Hz), /odom (50 Hz), /imu/data
    (100 Hz), /fix (5 Hz; only when the plan has a CRS), /mode (on change, or at --mode-rate)
    and /agpipe/meta,
    whose metadata marks the run as simulated."""
    if fmt is BagFormat.ROS1:
        ensure_output_file(out)  # an unusable --out fails now, not after simulating
    else:
        ensure_output_dir(out)
    planned = read_planned_run(plan, scenario)
    true_robot = load_robot(robot)
    terrain: TerrainSampler | None = None
    if dem is not None:
        from agpipe.terrain import load_dem

        wp = planned.waypoints
        box = (float(wp.x.min()), float(wp.y.min()), float(wp.x.max()), float(wp.y.max()))
        cell = (
            planned.cell_size_m
            if planned.crs_wkt is None and np.isfinite(planned.cell_size_m)
            else None
        )
        loaded = load_dem(
            dem, cell_size_m=cell, bounds=box, bounds_crs=planned.crs_wkt, margin_m=50.0
        )
        terrain = terrain_sampler(loaded, planned.crs_wkt)
    with (
        Progress(console=stderr_console(), transient=True) as bar,
        warnings.catch_warnings(record=True) as caught,
    ):
        warnings.simplefilter("always")
        task = bar.add_task(f"writing {escape(out.name)}", total=None)
        result = simulate_run(
            planned.waypoints,
            true_robot,
            crs_wkt=planned.crs_wkt,
            fmt=fmt,
            out=out,
            seed=seed,
            noise=NoiseParams().scaled(noise_scale),
            stop_fraction=stop_at,
            scenario_id=scenario,
            terrain=terrain,
            compress=compress,
            overwrite=overwrite,
            rates=SensorRates(mode_hz=mode_rate),
            progress=lambda done, total: bar.update(task, completed=done, total=total),
        )
    for w in caught:
        typer.echo(f"warning: {one_line(str(w.message))}", err=True)
    counts = ", ".join(f"{topic} {n}" for topic, n in result.message_counts.items())
    typer.echo(
        f"wrote {result.path} ({result.format.value}, simulated {result.duration_s:.1f} s, "
        f"{result.n_messages} messages: {counts})"
    )
    typer.echo(
        f"energy {result.energy_j / 1000:.1f} kJ (true model of the whole path "
        f"{result.model_energy_j / 1000:.1f} kJ, plan {result.planned_energy_j / 1000:.1f} kJ), "
        f"final SOC {result.soc_final:.3f}"
    )


def register(app: typer.Typer) -> None:
    app.command("simulate")(simulate)
