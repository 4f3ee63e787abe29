"""``agpipe plan``: plan one scenario on a DEM and write the plan output layout."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Annotated

import typer

from agpipe.batch.results import ResultStore, StoredResult, viewer_path
from agpipe.cli.options import (
    CellSizeOpt,
    CrsOpt,
    DemOpt,
    OutDirOpt,
    ResolutionOpt,
    RiskOpt,
    RobotOpt,
    SeedOpt,
    handle_errors,
    number,
    parse_xy,
    rate_option,
)
from agpipe.energy.band import band_note
from agpipe.errors import ScenarioError
from agpipe.files import ensure_output_dir
from agpipe.outputs.parquet import read_summary, safe_scenario_dir, write_waypoints
from agpipe.outputs.timeline import DEFAULT_RATE_HZ, check_rate
from agpipe.planning.names import DEFAULT_PLANNER
from agpipe.planning.optimise import OPTIMIZER_CHOICES
from agpipe.planning.planners import PLANNERS
from agpipe.ranges import EVALUATIONS
from agpipe.scenario import Scenario, ScenarioResult, name_problems, plan_scenario

__all__ = ["plan", "register"]


@handle_errors
def plan(
    dem: DemOpt,
    start: Annotated[
        str,
        typer.Option(
            "--start",
            help="Start as X,Y: easting,northing in the DEM's CRS, or lon,lat with --crs "
            "EPSG:4326 (any CRS with --crs).",
        ),
    ],
    goal: Annotated[str, typer.Option("--goal", help="Goal as X,Y, in the same CRS as --start.")],
    out: OutDirOpt,
    crs: CrsOpt = None,
    planner: Annotated[
        str,
        typer.Option(
            "--planner",
            help=(
                f"Planner: {' | '.join(PLANNERS)} (hybrid-energy: the default, energy-aware; "
                "hybrid: the paper's method; optimal: exact)."
            ),
        ),
    ] = DEFAULT_PLANNER.value,
    robot: RobotOpt = None,
    seed: SeedOpt = 0,
    scenario_id: Annotated[
        str, typer.Option("--id", help="Scenario id (a safe file name).")
    ] = "plan",
    cell_size: CellSizeOpt = None,
    resolution: ResolutionOpt = None,
    optimizer: Annotated[
        str,
        typer.Option(
            "--optimizer",
            help=(
                "Switching-point optimiser for hybrid-energy and hybrid plans: "
                f"{' | '.join(OPTIMIZER_CHOICES)} "
                "(bas: the paper's Beetle Antennae Search; none: keep the searches' points)."
            ),
        ),
    ] = "bas",
    evaluations: Annotated[
        int,
        typer.Option(
            "--evaluations",
            help=f"Fitness evaluations per switching point (optimiser budget), "
            f"{EVALUATIONS.text()}.",
            parser=number(EVALUATIONS),
        ),
    ] = 200,
    smooth: Annotated[
        bool,
        typer.Option(
            "--smooth/--no-smooth",
            help="Bezier-smooth each mode segment where the M-index and clearance still hold.",
        ),
    ] = False,
    mcap: Annotated[
        bool, typer.Option("--mcap", help="Also write DIR/mcap/ID.mcap (Foxglove).")
    ] = False,
    rrd: Annotated[
        bool, typer.Option("--rrd", help="Also write DIR/rerun/ID.rrd (Rerun).")
    ] = False,
    rate: Annotated[
        float, rate_option("the plan's timeline in the MCAP and .rrd files")
    ] = DEFAULT_RATE_HZ,
    risk: RiskOpt = None,
) -> None:
    """Plan a drive/fly path from START to GOAL and write DIR/summary.parquet,
    DIR/waypoints/scenario_id=ID/, DIR/switch_points.parquet and DIR/timings.parquet; with
    --mcap / --rrd also the viewer files, the plan's timeline sampled at --rate Hz.

    A DIR that already holds plans (of agpipe plan or plan-batch) keeps them: the scenario is
    added to its tables, or replaces the scenario of the same --id. A DIR whose summary lists
    scenarios without their records (an older agpipe's) is refused.

    The plan carries the band of the robot file's [uncertainty] (waypoint soc_p05/soc_p95,
    summary energy_j_p95 and reserve_breach_probability, on the terminal line too); without
    that table the line says "no uncertainty calibrated".

    Exit status 0 when the plan is ok, 1 when it is infeasible (the reason is printed, also a
    breach probability above --risk), 2 on bad input.
    """
    check_rate(rate)
    sx, sy = parse_xy(start, "--start")
    gx, gy = parse_xy(goal, "--goal")
    problems = name_problems({"planner": planner, "optimizer": optimizer})
    if problems:
        raise typer.BadParameter("; ".join(problems.values()))
    ensure_output_dir(out)  # an unusable --out fails now, not after planning
    safe_scenario_dir(out, scenario_id)
    if out.is_dir():  # and so does one whose plans this one could not keep (checked again)
        _other_plans(ResultStore(out.absolute()), scenario_id)
    scenario = Scenario(
        scenario_id=scenario_id,
        dem=dem,
        start_x=sx,
        start_y=sy,
        goal_x=gx,
        goal_y=gy,
        crs=crs,
        planner=planner,
        optimizer=optimizer,
        evaluations=evaluations,
        seed=seed,
        robot=robot,
        cell_size=cell_size,
        resolution=resolution,
        smooth=smooth,
        risk=risk,
    )
    _warm_up(planner)
    result = replace(plan_scenario(scenario), input_hash=scenario.input_hash())
    _write_into(out, result, mcap=mcap, rrd=rrd, rate_hz=rate)
    p = result.plan
    band = band_note(p, result.robot)
    if p.ok:
        typer.echo(
            f"{scenario_id}: ok, {p.energy_j / 1000:.1f} kJ, {p.duration_s:.0f} s, "
            f"drive {p.drive_distance_m:.0f} m, fly {p.fly_distance_m:.0f} m, "
            f"{p.n_switches} switches, SOC {p.soc_final:.3f}, {band}, "
            f"planned in {p.plan_time_s:.2f} s by {p.planner}"
        )
        for key in ("fallback", "risk_fallback"):
            if key in p.metadata:
                typer.echo(f"{scenario_id}: {key.replace('_', ' ')}: {p.metadata[key]}")
        return
    typer.echo(f"{scenario_id}: {p.status.value}: {p.reason}", err=True)
    raise typer.Exit(1)


def _warm_up(planner: str) -> None:
    """Compile the planner's kernels first when they are not cached, saying so, so that
    "planned in" is planning time (agpipe.warmup)."""
    from agpipe.warmup import ensure_compiled

    def say(text: str) -> None:
        typer.echo(text, err=True)

    took = ensure_compiled([planner], say)
    if took is not None:
        say(f"compiled in {took:.1f} s; later runs load them from the cache")


def _write_into(
    out: Path, result: ScenarioResult, *, mcap: bool, rrd: bool, rate_hz: float
) -> None:
    """Add ``result`` to the plan folder ``out`` as plan-batch records a scenario (waypoints,
    viewer files, its record), then rebuild the tables from every record there, holding the
    folder's lock: what was in ``out`` stays listed, nothing is left unlisted."""
    from agpipe.batch.tasks import write_result_viewer
    from agpipe.outputs.viewers import ViewerKind

    out = out.absolute()
    out.mkdir(parents=True, exist_ok=True)
    store = ResultStore(out)
    sid = result.scenario.scenario_id
    with store.locked():
        store.sweep_temporaries()
        others = _other_plans(store, sid)
        has: dict[ViewerKind, bool] = {}
        for kind, wanted in ((ViewerKind.MCAP, mcap), (ViewerKind.RRD, rrd)):
            has[kind] = wanted and result.grid is not None
            if has[kind]:
                write_result_viewer(out, result, kind, rate_hz=rate_hz)
            else:  # an earlier plan's file of this id would contradict this plan
                viewer_path(out, sid, kind).unlink(missing_ok=True)
        has_waypoints = write_waypoints(out, result) is not None
        stored = StoredResult.of(
            result,
            has_waypoints=has_waypoints,
            has_mcap=has[ViewerKind.MCAP],
            has_rrd=has[ViewerKind.RRD],
        )
        store.save(stored)
        store.write_tables([*others, stored])


def _other_plans(store: ResultStore, scenario_id: str) -> list[StoredResult]:
    """The recorded plans of ``store`` besides ``scenario_id``; a ScenarioError when its summary
    lists a scenario without a record (a folder written by an older agpipe)."""
    listed: set[str] = set()
    if (store.out_dir / "summary.parquet").is_file():
        listed = {str(r["scenario_id"]) for r in read_summary(store.out_dir)}
    others = [r for r in store.recorded() if r.scenario_id != scenario_id]
    unrecorded = sorted(listed - {r.scenario_id for r in others} - {scenario_id})
    if unrecorded:
        shown = ", ".join(unrecorded[:5]) + (" ..." if len(unrecorded) > 5 else "")
        raise ScenarioError(
            f"--out {store.out_dir}: its summary.parquet lists {len(unrecorded)} scenario(s) "
            f"without their records ({shown}), written by an older agpipe; plan into another "
            "folder, or re-plan them with plan-batch"
        )
    return others


def register(app: typer.Typer) -> None:
    app.command("plan")(plan)
