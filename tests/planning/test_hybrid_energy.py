"""``hybrid-energy`` (the default planner) against the exact ``optimal`` on shaped terrain, the
robot kinds, and the fallback that the summary reports."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from agpipe.config import RobotKind, RobotParams
from agpipe.energy.model import joules_per_soc
from agpipe.outputs.parquet import summary_row
from agpipe.planning import planners
from agpipe.planning.graph import PlanningGrid, prepare
from agpipe.planning.hybrid_energy import flight_runs, plan_hybrid_energy
from agpipe.planning.names import DEFAULT_PLANNER, PlannerName
from agpipe.planning.planners import plan_path
from agpipe.scenario import Scenario, plan_scenario
from agpipe.types import Plan, PlanStatus
from tests.planning.terrains import (
    canyon,
    closed_lake,
    fault_scarp,
    flat,
    lake,
    make_terrain,
    plateau,
    ridges,
    rough_hills,
)
from tests.planning.test_planners import check_plan_invariants
from tests.planning.test_switching import _plateau_tif

ROBOT = RobotParams()
Cell = tuple[int, int]


def both(
    grid: PlanningGrid, start: Cell, goal: Cell, robot: RobotParams = ROBOT
) -> tuple[Plan, Plan]:
    """(hybrid-energy, optimal) of one scenario; the default planner's plan is checked against
    the exact one: feasible where it is, never cheaper, within 2 %."""
    e = plan_path(grid, start, goal, robot, PlannerName.HYBRID_ENERGY)
    o = plan_path(grid, start, goal, robot, PlannerName.OPTIMAL)
    assert o.ok, o.reason
    assert e.ok, e.reason
    assert e.planner == PlannerName.HYBRID_ENERGY and "fallback" not in e.metadata
    assert e.energy_j >= o.energy_j * (1 - 1e-9)
    assert e.energy_j <= 1.02 * o.energy_j
    check_plan_invariants(grid, e, robot)
    return e, o


def test_the_default_planner_is_hybrid_energy() -> None:
    assert DEFAULT_PLANNER is PlannerName.HYBRID_ENERGY
    assert PlannerName.HYBRID in planners.PLANNERS  # the paper's method stays available by name


def test_valley_where_driving_round_is_cheaper_than_flying_over() -> None:
    grid = prepare(canyon())
    start, goal = (10, 15), (10, 45)
    e, o = both(grid, start, goal)
    assert e.n_switches == 0 and o.n_switches == 0, "driving round the canyon head is cheaper"
    assert e.energy_j == pytest.approx(o.energy_j, rel=1e-9)
    assert e.waypoints is not None and e.waypoints.row.max() >= 45  # round the head
    # Flying straight over costs more than the drive round: the decision is by energy.
    air = plan_path(grid, start, goal, ROBOT, PlannerName.AIR)
    assert air.ok and air.energy_j > e.energy_j


@pytest.mark.parametrize(("start", "goal"), [((30, 5), (30, 30)), ((30, 30), (30, 55))])
def test_mesa_ringed_by_cliffs_flies_on_and_off(start: Cell, goal: Cell) -> None:
    grid = prepare(plateau())
    e, o = both(grid, start, goal)
    assert e.n_switches == 2 and o.n_switches == 2
    take_off, landing = e.switch_points
    assert take_off.kind == "takeoff" and landing.kind == "landing"
    top = 180.0
    on_top = [abs(sp.z - top) < 1e-6 for sp in (take_off, landing)]
    assert on_top == ([False, True] if start == (30, 5) else [True, False])


def test_lake_of_nodata_is_driven_round_when_open_and_flown_over_when_closed() -> None:
    grid = prepare(lake())
    e, _ = both(grid, (30, 10), (30, 50))
    assert e.n_switches == 0  # round the north end
    closed = prepare(closed_lake())
    e, o = both(closed, (20, 10), (20, 50))
    assert e.n_switches == 2 and o.n_switches == 2
    wp = e.waypoints
    assert wp is not None
    z = closed.terrain.elevation_m
    assert np.isfinite(z[wp.row[~wp.fly], wp.col[~wp.fly]]).all()
    # The ground search alone is cut off: it says so.
    ground = plan_path(closed, (20, 10), (20, 50), ROBOT, PlannerName.GROUND)
    assert ground.status is PlanStatus.INFEASIBLE


def test_fault_scarp_across_the_map_is_flown_up_once() -> None:
    grid = prepare(fault_scarp())
    e, o = both(grid, (25, 10), (25, 60))
    assert e.n_switches == 2
    # It drives to the scarp and hops it: the flight is short.
    assert e.fly_distance_m <= 0.2 * (e.drive_distance_m + e.fly_distance_m)
    assert e.energy_j <= 1.02 * o.energy_j


def test_feasible_wherever_optimal_is_on_rough_hills_with_cliffs() -> None:
    z = rough_hills().elevation_m.copy()
    z[20:60, 48:52] += 80.0  # a wall with cliffs on both sides
    grid = prepare(make_terrain(z))
    rng = np.random.default_rng(3)
    landable = np.flatnonzero(grid.landable(ROBOT))
    for _ in range(8):
        a, b = (int(v) for v in rng.choice(landable, 2, replace=False))
        both(grid, divmod(a, grid.cols), divmod(b, grid.cols))


def test_flight_runs_are_the_take_off_and_landing_indices_of_each_flight() -> None:
    n = 10  # ground nodes 0..9, flight nodes >= 10
    nodes = np.array([0, 1, 12, 13, 4, 5, 16, 7, 8], dtype=np.int64)
    assert flight_runs(nodes, n) == [(1, 4), (5, 7)]
    assert flight_runs(np.array([0, 1, 2], dtype=np.int64), n) == []


def _ridge_plans() -> tuple[PlanningGrid, Plan, Plan, Plan]:
    """hybrid-energy, optimal and the exact plan over the ground and one terrain-following
    flight level (what hybrid-energy's first step finds) across the ridge range."""
    grid = prepare(ridges())
    start, goal = RIDGE_TRIP
    e = plan_path(grid, start, goal, ROBOT, PlannerName.HYBRID_ENERGY)
    o = plan_path(grid, start, goal, ROBOT, PlannerName.OPTIMAL)
    one_level = ROBOT.with_overrides("planner", ceiling_agl_m=ROBOT.planner.clearance_m)
    lowest = plan_path(grid, start, goal, one_level, PlannerName.OPTIMAL)
    return grid, e, o, lowest


RIDGE_TRIP = ((15, 5), (15, 74))


def test_over_a_ridge_range_the_staged_3d_flight_holds_its_altitude() -> None:
    """What hybrid-energy is: the exact minimum over the ground and one terrain-following flight
    level, then each flight searched again by the paper's staged 3D search. Across sawtooth
    ridges the terrain-following flight climbs every ridge; the staged flight climbs once and
    holds its altitude, so it is kept; it is not the exact 3D flight, so optimal is cheaper
    still. (Replaced by optimal, or without the 3D step, this test fails.)"""
    grid, e, o, lowest = _ridge_plans()
    assert e.ok and o.ok and lowest.ok
    assert e.planner == PlannerName.HYBRID_ENERGY and "fallback" not in e.metadata
    check_plan_invariants(grid, e, ROBOT)
    assert e.n_switches == 2 and lowest.n_switches == 2
    assert e.energy_j < 0.9 * lowest.energy_j  # holding altitude beats following the ridges
    assert e.energy_j > 1.01 * o.energy_j  # the staged search is not the exact 3D search
    extra = dict(e.stats.extra)
    assert extra["flights"] == 1.0 and extra["flights_3d"] == 1.0, "the staged flight is kept"
    # The kept flight holds its altitude: it climbs once, to above the highest ridge, while the
    # terrain-following one climbs and sinks with every ridge.
    assert e.waypoints is not None and lowest.waypoints is not None

    def climbs(plan: Plan) -> float:
        assert plan.waypoints is not None
        air = plan.waypoints.z[plan.waypoints.level >= 0]  # the flight nodes, in order
        return float(np.clip(np.diff(air), 0.0, None).sum())

    assert climbs(e) < 0.5 * climbs(lowest)


def test_soc_reserve_decides_between_hybrid_energy_and_the_optimal_fallback() -> None:
    """A real fallback: from a low start SOC the staged flight's extra energy over the exact one
    takes the battery below its reserve, so plan_path plans with optimal and says why; from a
    little more SOC hybrid-energy's own plan keeps the reserve, which its terrain-following first
    step alone would not. (Replaced by optimal, or without the 3D step, this test fails.)"""
    grid, e, o, lowest = _ridge_plans()
    q = joules_per_soc(ROBOT.energy)
    reserve = ROBOT.battery.soc_reserve
    start, goal = RIDGE_TRIP
    assert o.energy_j < e.energy_j < lowest.energy_j
    # Enough for hybrid-energy's plan, not for the terrain-following one.
    soc0 = reserve + 0.5 * (e.energy_j + lowest.energy_j) / q
    ample = plan_path(grid, start, goal, ROBOT.with_overrides("battery", soc0=soc0))
    assert ample.ok and ample.planner == PlannerName.HYBRID_ENERGY, ample.metadata
    assert "fallback" not in ample.metadata
    assert ample.energy_j == pytest.approx(e.energy_j, rel=1e-12)
    assert ample.soc_min >= reserve
    # Enough for optimal's plan, not for hybrid-energy's: the fallback plans, and says why.
    soc0 = reserve + 0.5 * (o.energy_j + e.energy_j) / q
    low = ROBOT.with_overrides("battery", soc0=soc0)
    own = plan_hybrid_energy(grid, start, goal, low)
    assert own.status is PlanStatus.INFEASIBLE and "SOC falls below the reserve" in own.reason
    plan = plan_path(grid, start, goal, low)
    assert plan.ok and plan.planner == PlannerName.OPTIMAL
    assert plan.energy_j == pytest.approx(o.energy_j, rel=1e-12)
    assert plan.soc_min >= reserve
    assert plan.metadata["fallback"].startswith("hybrid-energy was infeasible: SOC falls below")
    assert plan.metadata["fallback"].endswith("; planned by optimal")


def test_fallback_to_optimal_is_said(monkeypatch: pytest.MonkeyPatch) -> None:
    grid = prepare(plateau())

    def failing(*_: object) -> Plan:
        return Plan(status=PlanStatus.INFEASIBLE, planner=PlannerName.HYBRID_ENERGY, reason="x")

    monkeypatch.setitem(planners.PLANNERS, PlannerName.HYBRID_ENERGY, failing)
    plan = plan_path(grid, (30, 5), (30, 30), ROBOT)
    assert plan.ok and plan.planner == PlannerName.OPTIMAL
    assert plan.metadata["fallback"] == "hybrid-energy was infeasible: x; planned by optimal"


def test_rover_never_takes_off_and_says_why_it_cannot_reach_the_mesa() -> None:
    rover = replace(ROBOT, kind=RobotKind.ROVER)
    grid = prepare(plateau())
    for name in (PlannerName.HYBRID_ENERGY, PlannerName.HYBRID, PlannerName.OPTIMAL):
        plan = plan_path(grid, (30, 5), (30, 30), rover, name)
        assert plan.status is PlanStatus.INFEASIBLE
        assert "rover" in plan.reason and "drive only" in plan.reason
        ok = plan_path(grid, (5, 5), (55, 55), rover, name)
        assert ok.ok and ok.n_switches == 0 and ok.planner == name
    air = plan_path(grid, (5, 5), (55, 55), rover, PlannerName.AIR)
    assert air.status is PlanStatus.INFEASIBLE and "rover drives only" in air.reason


def test_multirotor_flies_the_whole_way() -> None:
    drone = replace(ROBOT, kind=RobotKind.MULTIROTOR)
    grid = prepare(flat())
    for name in (PlannerName.HYBRID_ENERGY, PlannerName.OPTIMAL):
        plan = plan_path(grid, (5, 5), (30, 50), drone, name)
        assert plan.ok and plan.n_switches == 2
        assert plan.drive_distance_m == 0.0
    ground = plan_path(grid, (5, 5), (30, 50), drone, PlannerName.GROUND)
    assert ground.status is PlanStatus.INFEASIBLE and "multirotor flies only" in ground.reason


def test_the_summary_says_which_planner_ran_and_why_it_fell_back(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    dem = _plateau_tif(tmp_path / "plateau.tif")
    x0, y0 = 400_000.0, 3_800_000.0 + 600.0
    sc = Scenario("s", dem, x0 + 25.0, y0 - 305.0, x0 + 305.0, y0 - 305.0, evaluations=20)
    row = summary_row(plan_scenario(sc))
    assert (row["status"], row["planner"], row["fallback"]) == ("ok", "hybrid-energy", "")
    assert row["optimizer"] == "bas"

    def failing(*_: object) -> Plan:
        return Plan(status=PlanStatus.INFEASIBLE, planner=PlannerName.HYBRID_ENERGY, reason="x")

    monkeypatch.setitem(planners.PLANNERS, PlannerName.HYBRID_ENERGY, failing)
    row = summary_row(plan_scenario(sc))
    assert (row["status"], row["planner"], row["optimizer"]) == ("ok", "optimal", "none")
    assert row["fallback"] == "hybrid-energy was infeasible: x; planned by optimal"
