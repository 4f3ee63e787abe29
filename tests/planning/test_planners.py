"""The planners on generated terrain: what a user of each planner relies on."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.sparse.csgraph import dijkstra

from agpipe.config import RobotParams
from agpipe.energy.model import drive_edge_energy
from agpipe.errors import PlanningError
from agpipe.planning.graph import PlanningGrid, Workspace, flight_levels, ground_params, prepare
from agpipe.planning.planners import PLANNERS, plan_path, trap_landing_mask
from agpipe.planning.reference import edge_list, table_to_csr
from agpipe.planning.search import params
from agpipe.planning.search.ground import ground_search_ws
from agpipe.types import Plan, PlanStatus
from tests.planning.terrains import flat, lake, make_terrain, plateau, rough_hills

ROBOT = RobotParams()


@pytest.fixture(scope="module")
def hills() -> PlanningGrid:
    return prepare(rough_hills())


@pytest.fixture(scope="module")
def plateau_grid() -> PlanningGrid:
    return prepare(plateau())


def check_plan_invariants(grid: PlanningGrid, plan: Plan, robot: RobotParams = ROBOT) -> None:
    """What every ok plan must satisfy, whatever the planner."""
    wp = plan.waypoints
    assert wp is not None
    # Continuity: each step moves at most one cell horizontally.
    assert np.all(np.abs(np.diff(wp.row)) <= 1)
    assert np.all(np.abs(np.diff(wp.col)) <= 1)
    # Never on nodata; the ground z is the terrain when driving.
    elev = grid.terrain.elevation_m
    ground = ~wp.fly | (wp.level < 0)
    assert np.all(np.isfinite(elev[wp.row[wp.level < 0], wp.col[wp.level < 0]]))
    np.testing.assert_allclose(wp.z[wp.level < 0], elev[wp.row[wp.level < 0], wp.col[wp.level < 0]])
    # Flight keeps the clearance above the highest terrain of the 3x3 neighbourhood.
    fl = wp.level >= 0
    if fl.any():
        base = grid.layers.flight_base_m[wp.row[fl], wp.col[fl]]
        assert np.all(wp.z[fl] >= base + robot.planner.clearance_m - 1e-9)
        for r, c, z in zip(wp.row[fl], wp.col[fl], wp.z[fl], strict=True):
            window = elev[max(r - 1, 0) : r + 2, max(c - 1, 0) : c + 2]
            if np.isfinite(window).any():
                assert z >= np.nanmax(window) + robot.planner.clearance_m - 1e-9
    # Energy and SOC bookkeeping.
    assert np.all(np.diff(wp.soc) <= 1e-12), "SOC never increases"
    assert np.all(np.diff(wp.t_s) > 0)
    assert wp.energy_j[0] == 0.0
    assert plan.energy_j == pytest.approx(wp.energy_j[-1], rel=1e-12)
    q = robot.energy.battery_capacity_wh * 3600.0
    np.testing.assert_allclose(wp.soc, robot.battery.soc0 - wp.energy_j / q)
    assert plan.soc_final == pytest.approx(wp.soc[-1])
    assert plan.soc_min == pytest.approx(wp.soc.min())
    # Driven edges respect the M-index.
    table = grid.drive_table(robot)
    drive = (wp.level[:-1] < 0) & (wp.level[1:] < 0)
    for i in np.flatnonzero(drive):
        u = grid.node(int(wp.row[i]), int(wp.col[i]))
        dr, dc = int(wp.row[i + 1] - wp.row[i]), int(wp.col[i + 1] - wp.col[i])
        k = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)].index((dr, dc))
        assert table[u * 8 + k] >= 0.0, f"drive edge {i} violates the M-index"
    # Switch points alternate take-off / landing on landable cells.
    kinds = [sp.kind for sp in plan.switch_points]
    assert kinds == ["takeoff", "landing"] * (len(kinds) // 2)
    assert not ground.all() or not kinds


def test_flat_terrain_drives_straight_without_flying() -> None:
    grid = prepare(flat())
    for planner in ("hybrid", "optimal", "ground"):
        plan = plan_path(grid, (20, 5), (20, 55), ROBOT, planner)
        assert plan.ok, plan.reason
        check_plan_invariants(grid, plan)
        wp = plan.waypoints
        assert wp is not None
        assert not wp.fly.any()
        assert plan.n_switches == 0
        assert np.all(wp.row == 20)
        assert plan.drive_distance_m == pytest.approx(500.0)
        # 50 edges of 10 m: standby per step + friction and drag per metre.
        per_edge = ROBOT.energy.standby_energy_j + 10.0 * (
            ROBOT.energy.friction_coefficient * ROBOT.energy.mass_kg * ROBOT.energy.gravity_mps2
            + 0.5 * 1.2 * 0.05 * 1.5 * 1.0
        )
        assert plan.energy_j == pytest.approx(50 * per_edge)
        assert plan.duration_s == pytest.approx(500.0 / ROBOT.energy.v_drive_mps)


def test_plateau_ground_infeasible_hybrid_and_optimal_fly_up(plateau_grid: PlanningGrid) -> None:
    start, goal = (30, 2), (30, 30)
    ground = plan_path(plateau_grid, start, goal, ROBOT, "ground")
    assert ground.status is PlanStatus.INFEASIBLE
    assert "unreachable on the ground" in ground.reason
    top = 180.0
    for planner in ("hybrid", "optimal"):
        plan = plan_path(plateau_grid, start, goal, ROBOT, planner)
        assert plan.ok, plan.reason
        check_plan_invariants(plateau_grid, plan)
        landings = [sp for sp in plan.switch_points if sp.kind == "landing"]
        assert landings, f"{planner} must fly onto the plateau"
        assert landings[-1].z == pytest.approx(top), "the last landing is on the plateau"
        wp = plan.waypoints
        assert wp is not None
        assert (wp.row[-1], wp.col[-1]) == goal
        assert wp.fly.any()


def test_nodata_lake_is_never_driven_or_landed_on() -> None:
    terrain = lake()
    grid = prepare(terrain)
    for planner in PLANNERS:
        plan = plan_path(grid, (30, 5), (30, 55), ROBOT, planner)
        assert plan.ok, f"{planner}: {plan.reason}"
        check_plan_invariants(grid, plan)
        wp = plan.waypoints
        assert wp is not None
        on_ground = wp.level < 0
        assert not np.isnan(terrain.elevation_m[wp.row[on_ground], wp.col[on_ground]]).any()
        for sp in plan.switch_points:
            assert math.isfinite(sp.z)


def test_bad_endpoints_give_clear_reasons() -> None:
    terrain = lake()
    grid = prepare(terrain)
    plan = plan_path(grid, (20, 30), (30, 55), ROBOT, "hybrid")
    assert plan.status is PlanStatus.INFEASIBLE
    assert "start is on a nodata cell" in plan.reason
    plan = plan_path(grid, (30, 5), (20, 30), ROBOT, "optimal")
    assert "goal is on a nodata cell" in plan.reason
    with pytest.raises(PlanningError, match="outside the DEM"):
        plan_path(grid, (30, 5), (99, 30), ROBOT, "hybrid")
    with pytest.raises(PlanningError, match="unknown planner"):
        plan_path(grid, (30, 5), (30, 55), ROBOT, "teleport")


def test_goal_on_a_cliff_face_is_reported() -> None:
    z = np.full((30, 40), 100.0)
    cols = np.arange(40)
    # A 60-degree face between columns 20 and 30.
    face = (cols >= 20) & (cols <= 30)
    z[:, face] = 100.0 + (cols[face] - 19) * 10.0 * math.tan(math.radians(60.0))
    z[:, cols > 30] = z[0, 30]
    grid = prepare(make_terrain(z))
    for planner in ("hybrid", "optimal", "ground"):
        plan = plan_path(grid, (15, 5), (15, 25), ROBOT, planner)
        assert plan.status is PlanStatus.INFEASIBLE
        assert "goal is on a cliff" in plan.reason
        plan = plan_path(grid, (15, 25), (15, 5), ROBOT, planner)
        assert "start is on a cliff" in plan.reason


SCENARIOS = [
    ("hills", (5, 5), (75, 95)),
    ("hills", (70, 10), (10, 90)),
    ("hills", (40, 3), (41, 97)),
    ("plateau", (30, 2), (30, 30)),
    ("plateau", (2, 2), (58, 58)),
]


@pytest.mark.parametrize(("name", "start", "goal"), SCENARIOS)
def test_optimal_is_a_lower_bound_of_every_planner(
    name: str,
    start: tuple[int, int],
    goal: tuple[int, int],
    hills: PlanningGrid,
    plateau_grid: PlanningGrid,
) -> None:
    grid = hills if name == "hills" else plateau_grid
    robot = ROBOT.with_overrides("limits", landing_max_slope_deg=25.0)
    best = plan_path(grid, start, goal, robot, "optimal")
    assert best.ok, best.reason
    check_plan_invariants(grid, best, robot)
    compared = 0
    for planner in ("hybrid", "ground", "air"):
        other = plan_path(grid, start, goal, robot, planner)
        if other.waypoints is None:
            continue
        check_plan_invariants(grid, other, robot)
        assert best.energy_j <= other.energy_j * (1 + 1e-9), f"{planner} beat optimal"
        compared += 1
    assert compared >= 2


def _ground(grid: PlanningGrid, s: int, g: int, gp: np.ndarray, robot: RobotParams = ROBOT):  # type: ignore[no-untyped-def]
    """``(status, end, best_landable, cost field, parent, expansions)`` of a ground search."""
    ws = Workspace(grid.n)
    status, end, best, expansions = ground_search_ws(
        grid.drive_table(robot), grid.landable(robot), grid.rows, grid.cols, s, g, gp, -1, 0.0,
        10**9, ws.buffers, ws.next_gen(),
    )  # fmt: skip
    return status, end, best, ws.cost_field(grid.n), ws.parent, expansions


def test_astar_cost_equals_dijkstra_and_scipy(hills: PlanningGrid) -> None:
    gp = ground_params(ROBOT, hills.cell_size_m, takeoff_decision=False)
    gp_dij = gp.copy()
    gp_dij[params.G_HKIND] = params.H_ZERO
    matrix = table_to_csr(hills.drive_table(ROBOT), hills.n, hills.cols)
    rng = np.random.default_rng(7)
    checked = 0
    for _ in range(12):
        s, g = (int(v) for v in rng.integers(0, hills.n, 2))
        a = _ground(hills, s, g, gp)
        d = _ground(hills, s, g, gp_dij)
        ref = dijkstra(matrix, indices=s)[g]
        if not np.isfinite(ref):
            assert a[0] == params.GROUND_OPEN_EMPTY and d[0] == params.GROUND_OPEN_EMPTY
            continue
        assert a[0] == params.GROUND_GOAL
        assert a[3][g] == pytest.approx(ref, rel=1e-9)
        assert d[3][g] == pytest.approx(ref, rel=1e-9)
        assert a[5] <= d[5], "A* expands no more nodes than Dijkstra"
        checked += 1
    assert checked >= 6


def test_edge_table_matches_energy_model_and_m_index(hills: PlanningGrid) -> None:
    """The table's costs are the energy model's drive energy; its verdicts are the M-index."""
    edges = edge_list(hills, hills.drive_table(ROBOT))
    lim = ROBOT.limits
    allowed = edges.cost >= 0.0
    expected = (
        (edges.pitch_deg <= lim.max_pitch_deg + 1e-9)
        & (edges.roll_deg <= lim.max_roll_deg + 1e-9)
        & (np.abs(edges.dh_m) <= lim.max_step_m)
    )
    assert 0.05 < allowed.mean() < 0.98, "the test terrain exercises both verdicts"
    np.testing.assert_array_equal(allowed, expected)
    energy = drive_edge_energy(ROBOT.energy, edges.length_m[allowed], edges.dh_m[allowed])
    np.testing.assert_allclose(edges.cost[allowed], energy, rtol=1e-12)


def test_takeoff_decision_fires_at_the_cliff(plateau_grid: PlanningGrid) -> None:
    """The paper's counter: the ground phase stops next to the cliff ring, not at the start."""
    gp = ground_params(ROBOT, plateau_grid.cell_size_m, takeoff_decision=True)
    s, g = plateau_grid.node(30, 2), plateau_grid.node(30, 30)
    status, end, *_ = _ground(plateau_grid, s, g, gp)
    assert status == params.GROUND_TAKEOFF
    r, c = divmod(end, plateau_grid.cols)
    dist_to_ring = abs(math.hypot(r - 30, c - 30) - 10)
    assert dist_to_ring <= 2.5
    # With the decision disabled the same search exhausts the open list instead.
    gp[params.G_THRESHOLD] = 0
    status, *_ = _ground(plateau_grid, s, g, gp)
    assert status == params.GROUND_OPEN_EMPTY


def test_soc_ref_forces_an_earlier_landing(plateau_grid: PlanningGrid) -> None:
    """With a tiny SOC_ref the trap escape must land as soon as it is allowed anywhere."""
    start, goal = (2, 2), (58, 58)
    robot = ROBOT.with_overrides(
        "planner", direct_flight_distance_m=0.0, c_landing_m=2000.0, c_escape_m=1000.0
    )
    relaxed = plan_path(plateau_grid, start, goal, robot, "hybrid")
    strict = plan_path(
        plateau_grid, start, goal, robot.with_overrides("planner", soc_ref=0.001), "hybrid"
    )
    assert strict.ok, strict.reason
    if relaxed.ok:
        assert strict.fly_distance_m <= relaxed.fly_distance_m
    first_flight = [sp for sp in strict.switch_points][:2]
    assert [sp.kind for sp in first_flight] == ["takeoff", "landing"]
    hop = math.hypot(first_flight[1].x - first_flight[0].x, first_flight[1].y - first_flight[0].y)
    assert hop <= 3 * plateau_grid.cell_size_m


def test_air_planner_flies_the_whole_way(hills: PlanningGrid) -> None:
    robot = ROBOT.with_overrides("limits", landing_max_slope_deg=40.0)
    plan = plan_path(hills, (5, 5), (75, 95), robot, "air")
    assert plan.ok, plan.reason
    check_plan_invariants(hills, plan, robot)
    assert plan.n_switches == 2
    assert plan.drive_distance_m == 0.0
    wp = plan.waypoints
    assert wp is not None
    assert wp.level.max() < flight_levels(robot)


def test_trap_escape_never_lands_in_a_pit() -> None:
    """A one-cell pit looks flat to central differences (landable) but has no drivable exit."""
    z = np.full((30, 30), 100.0)
    z[10, 10] = 70.0  # pit: 30 m below all eight neighbours
    grid = prepare(make_terrain(z))
    landable = grid.landable(ROBOT)
    pit = grid.node(10, 10)
    assert landable[pit], "the pit is landable by slope"
    goal = grid.node(20, 25)
    mask = trap_landing_mask(grid, ROBOT, landable, goal)
    assert mask[pit] == 0
    assert mask[grid.node(5, 5)] == 1 and mask[goal] == 1
    # Everything else that is landable stays a landing place.
    others = landable.astype(bool).copy()
    others[pit] = False
    assert np.array_equal(mask.astype(bool), others)
