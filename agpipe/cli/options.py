"""Options and helpers shared by the CLI commands (one ``Annotated`` definition each)."""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, ParamSpec, TypeVar

import typer

from agpipe.errors import AgpipeError

__all__ = [
    "PLAN_DIR_OPTION",
    "SCENARIO_OPTION",
    "CellSizeOpt",
    "CrsOpt",
    "DemOpt",
    "OutDirOpt",
    "PlanDirOpt",
    "ResolutionOpt",
    "RiskOpt",
    "RobotOpt",
    "ScenarioOpt",
    "SeedOpt",
    "fail",
    "handle_errors",
    "parse_xy",
]

P = ParamSpec("P")
R = TypeVar("R")

RobotOpt = Annotated[
    Path | None,
    typer.Option(
        "--robot", help="Robot parameter TOML (default: the paper's robot).", dir_okay=False
    ),
]
OutDirOpt = Annotated[Path, typer.Option("--out", help="Output folder (created if missing).")]
DemOpt = Annotated[Path, typer.Option("--dem", help="DEM raster (GeoTIFF or any GDAL format).")]
CrsOpt = Annotated[
    str | None,
    typer.Option(
        "--crs",
        help="CRS of the given coordinates, e.g. EPSG:4326 for lon,lat (default: the DEM's).",
    ),
]
CellSizeOpt = Annotated[
    float | None,
    typer.Option(
        "--cell-size", help="Cell size in metres for a DEM without a usable CRS.", min=0.0
    ),
]
ResolutionOpt = Annotated[
    float | None,
    typer.Option("--resolution", help="Resample the DEM to this cell size in metres.", min=0.0),
]
SeedOpt = Annotated[int, typer.Option("--seed", help="Random seed (optimisers).")]


def _risk(value: float | None) -> float | None:
    from agpipe.energy.band import check_risk

    try:
        return check_risk(value)
    except ValueError as err:
        raise typer.BadParameter(str(err)) from None


RiskOpt = Annotated[
    float | None,
    typer.Option(
        "--risk",
        help="Largest accepted probability of falling below the battery reserve, e.g. 0.05: "
        "the planner prices every edge at its mode's 1-P energy quantile, and a plan above P "
        "is infeasible. Needs the robot file's [uncertainty] (docs/robot.md).",
        callback=_risk,
    ),
]

PLAN_DIR_OPTION = typer.Option(
    "--plan",
    help="Plan folder (agpipe plan / plan-batch output: summary.parquet, waypoints/).",
    file_okay=False,
)
"""``--plan DIR``, for ``Annotated[Path, ...]`` or ``Annotated[Path | None, ...]`` (typer
copies the option for each use)."""
PlanDirOpt = Annotated[Path, PLAN_DIR_OPTION]
SCENARIO_OPTION = typer.Option("--scenario", help="Scenario id in the plan folder.")
"""``--scenario ID`` of a plan folder, as :data:`PLAN_DIR_OPTION`."""
ScenarioOpt = Annotated[str, SCENARIO_OPTION]


def fail(message: str, code: int = 2) -> typer.Exit:
    """Print one ``error:`` line on stderr and return the Exit to raise."""
    typer.echo(f"error: {message}", err=True)
    return typer.Exit(code)


def handle_errors(func: Callable[P, R]) -> Callable[P, R]:
    """Turn an :class:`AgpipeError` raised by a command into one ``error:`` line and exit 2."""

    @functools.wraps(func)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        try:
            return func(*args, **kwargs)
        except AgpipeError as err:
            raise fail(str(err)) from err

    return wrapper


def parse_xy(text: str, what: str) -> tuple[float, float]:
    """Parse ``"X,Y"`` into two finite floats; a bad value names the option."""
    parts = text.split(",")
    if len(parts) != 2:
        raise typer.BadParameter(
            f"{what} must be X,Y (two numbers separated by a comma), got {text!r}"
        )
    try:
        x, y = float(parts[0]), float(parts[1])
    except ValueError as err:
        raise typer.BadParameter(f"{what} must be X,Y with numbers, got {text!r}") from err
    if not (abs(x) < float("inf") and abs(y) < float("inf")):
        raise typer.BadParameter(f"{what} must be finite, got {text!r}")
    return x, y
