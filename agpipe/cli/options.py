"""Options and helpers shared by the CLI commands (one ``Annotated`` definition each)."""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, ParamSpec, TypeVar

import typer

from agpipe.addresses import check_scheduler_address
from agpipe.errors import AgpipeError
from agpipe.ranges import CELL_SIZE_M, RATE_HZ, RISK, SEED, WORKERS, Range

if TYPE_CHECKING:
    from rich.console import Console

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
    "SchedulerOpt",
    "SeedOpt",
    "WorkersOpt",
    "fail",
    "handle_errors",
    "number",
    "one_line",
    "out_path",
    "parse_xy",
    "rate_option",
    "stderr_console",
]

P = ParamSpec("P")
R = TypeVar("R")


def number(bounds: Range) -> Callable[[str], Any]:
    """The ``parser`` of a numeric option: the text as a number inside ``bounds``, else a usage
    error naming the flag and the range (exit 2 before any work). Every numeric option of
    every command has one (tests/cli/test_options.py checks)."""

    def parse(text: str) -> Any:
        try:
            return bounds.parse(text)
        except ValueError as err:
            raise typer.BadParameter(str(err)) from None

    parse.bounds = bounds  # type: ignore[attr-defined]
    return parse


def _help(text: str, bounds: Range) -> str:
    return f"{text} Range: {bounds.text()}."


def out_path(text: str) -> Path:
    """The ``parser`` of every output option (``--out``, ``--report``, export-rerun's DIR): an
    empty value (an unset shell variable) is refused instead of meaning the current folder."""
    if not str(text).strip():
        raise typer.BadParameter("an empty path is not an output (an unset variable?)")
    return Path(text)


def rate_option(what: str) -> Any:
    """``--rate HZ``: the playback rate of ``what`` (viewer files' timelines)."""
    return typer.Option(
        "--rate",
        help=f"Playback rate (Hz) of {what}. {_help('', RATE_HZ).strip()}",
        parser=number(RATE_HZ),
    )


def _scheduler(text: str) -> str:
    try:
        return check_scheduler_address(text)
    except AgpipeError as err:
        raise typer.BadParameter(str(err)) from None


RobotOpt = Annotated[
    Path | None,
    typer.Option(
        "--robot", help="Robot parameter TOML (default: the paper's robot).", dir_okay=False
    ),
]
OutDirOpt = Annotated[
    Path, typer.Option("--out", help="Output folder (created if missing).", parser=out_path)
]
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
        "--cell-size",
        help=_help("Cell size in metres for a DEM without a usable CRS.", CELL_SIZE_M),
        parser=number(CELL_SIZE_M),
    ),
]
ResolutionOpt = Annotated[
    float | None,
    typer.Option(
        "--resolution",
        help=_help("Resample the DEM to this cell size in metres.", CELL_SIZE_M),
        parser=number(CELL_SIZE_M),
    ),
]
SeedOpt = Annotated[
    int,
    typer.Option("--seed", help=_help("Random seed (optimisers).", SEED), parser=number(SEED)),
]
WorkersOpt = Annotated[
    int | None,
    typer.Option(
        "--workers",
        help=_help("Local worker processes (default: all cores).", WORKERS),
        parser=number(WORKERS),
    ),
]
SchedulerOpt = Annotated[
    str | None,
    typer.Option(
        "--scheduler",
        help="Run on an existing Dask cluster at this address (tcp://HOST:PORT); its workers "
        "must see the input files and the output folder at the same paths.",
        parser=_scheduler,
    ),
]


RiskOpt = Annotated[
    float | None,
    typer.Option(
        "--risk",
        help="Largest accepted probability of falling below the battery reserve, e.g. 0.05: "
        "the planner prices every edge at its mode's 1-P energy quantile, and a plan above P "
        f"is infeasible. Needs the robot file's [uncertainty] (docs/robot.md). {RISK.text()}.",
        parser=number(RISK),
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
    """Print one ``error:`` line on stderr (a message that spans lines, a library's, is joined)
    and return the Exit to raise."""
    typer.echo(f"error: {one_line(message)}", err=True)
    return typer.Exit(code)


def one_line(message: str) -> str:
    """``message`` on one line: a library's multi-line message (a YAML parser's) joined, so
    that scripts can grep the ``error:`` lines."""
    return " ".join(message.split())


def handle_errors(func: Callable[P, R]) -> Callable[P, R]:
    """Turn an :class:`AgpipeError` raised by a command into one ``error:`` line and exit 2."""

    @functools.wraps(func)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        try:
            return func(*args, **kwargs)
        except AgpipeError as err:
            raise fail(str(err)) from err

    return wrapper


def stderr_console(*, quiet: bool = False) -> Console:
    """The console for progress and per-row lines on stderr. Strings from the user (scenario
    ids, file names, reasons) are printed as they are: no markup (``[bold]``), no emoji codes
    (``:thumbs_up:``), no highlighting."""
    from rich.console import Console

    return Console(
        stderr=True, quiet=quiet, soft_wrap=True, markup=False, emoji=False, highlight=False
    )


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
