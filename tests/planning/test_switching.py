"""Switching-point optimisation on generated terrain: what users of the optimised plan rely on."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import rasterio
from rasterio.transform import from_origin

from agpipe.config import RobotParams
from agpipe.errors import PlanningError
from agpipe.planning.graph import PlanningGrid, flight_levels, flight_params, prepare
from agpipe.planning.optimise import OPTIMIZERS
from agpipe.planning.planners import plan_path
from agpipe.planning.reference import table_to_csr
from agpipe.planning.search.fields import flight_field, ground_field
from agpipe.planning.smoothing import smooth_plan
from agpipe.planning.switching import optimise_switch_points, r_layer
from agpipe.scenario import Scenario, plan_scenario
from agpipe.types import Plan, Terrain
from tests.planning.terrains import make_terrain, plateau, rough_hills
from tests.planning.test_planners import check_plan_invariants

ROBOT = RobotParams()


def walls() -> Terrain:
    """A gentle ramp cut by two 80 m cliff bands: hybrid must fly over both (four switches)."""
    z = np.full((40, 90), 100.0) + 0.2 * np.arange(90)[None, :]
    for c in (25, 60):
        z[:, c : c + 3] += 80.0
    return make_terrain(z, name="walls")


CASES = {
    "plateau": (plateau, (30, 2), (30, 30)),
    "walls": (walls, (20, 5), (20, 85)),
    "hills": (rough_hills, (5, 5), (75, 95)),
}


@pytest.fixture(scope="module")
def searched() -> dict[str, tuple[PlanningGrid, Plan]]:
    out = {}
    for name, (make, start, goal) in CASES.items():
        grid = prepare(make())
        plan = plan_path(grid, start, goal, ROBOT, "hybrid")
        assert plan.ok and plan.n_switches >= 2, (name, plan.reason)
        out[name] = (grid, plan)
    return out


def optimise(
    searched: dict[str, tuple[PlanningGrid, Plan]], name: str, optimizer: str, seed: int = 0
) -> tuple[PlanningGrid, Plan, Plan]:
    grid, plan = searched[name]
    _, start, goal = CASES[name]
    new = optimise_switch_points(
        grid, ROBOT, plan, start, goal, optimizer=optimizer, evaluations=60, seed=seed
    )
    return grid, plan, new


@pytest.mark.parametrize("name", sorted(CASES))
@pytest.mark.parametrize("optimizer", ["none", *sorted(OPTIMIZERS)])
def test_optimised_points_are_never_worse_and_the_plan_stays_valid(
    searched: dict[str, tuple[PlanningGrid, Plan]], name: str, optimizer: str
) -> None:
    grid, plan, new = optimise(searched, name, optimizer)
    assert new.ok, new.reason
    check_plan_invariants(grid, new)  # continuity, M-index, clearance, SOC = soc0 - E/Q
    assert new.n_switches == plan.n_switches
    records = new.metadata["switch_optimisation"]
    landable = grid.landable(ROBOT).reshape(grid.rows, grid.cols)
    for sp, searched_sp, rec in zip(new.switch_points, plan.switch_points, records, strict=True):
        assert sp.kind == searched_sp.kind == rec["kind"]
        assert (sp.initial_x, sp.initial_y, sp.initial_z) == (
            searched_sp.x,
            searched_sp.y,
            searched_sp.z,
        )
        assert sp.fitness <= sp.initial_fitness
        assert math.isfinite(sp.r_value) and sp.r_value >= 0.0
        row, col, _ = rec["cell"]
        assert landable[row, col], "a chosen switching point is landable"
        if optimizer == "none":
            assert not rec["moved"] and sp.fitness == sp.initial_fitness
        else:
            assert rec["evaluations"] == 60
    # The energy the optimiser saw for the last point is the assembled plan's energy.
    assert new.energy_j == pytest.approx(records[-1]["energy_j"], rel=1e-9)
    # Least-energy segments between the searches' own points never cost more than the search.
    if optimizer == "none":
        assert new.energy_j <= plan.energy_j * (1 + 1e-12)


def test_the_optimisers_save_energy_where_the_searches_take_off_early(
    searched: dict[str, tuple[PlanningGrid, Plan]],
) -> None:
    """On the walls the direct flight lands at the goal; driving the last stretch is ~100x
    cheaper per metre, so every optimiser moves that landing back towards the wall."""
    _, plan, fixed = optimise(searched, "walls", "none")
    for optimizer in OPTIMIZERS:
        _, _, new = optimise(searched, "walls", optimizer)
        assert new.energy_j < 0.9 * fixed.energy_j, optimizer
        assert new.fly_distance_m < plan.fly_distance_m


def test_the_same_seed_gives_the_same_plan(
    searched: dict[str, tuple[PlanningGrid, Plan]],
) -> None:
    for optimizer in OPTIMIZERS:
        _, _, a = optimise(searched, "hills", optimizer, seed=5)
        _, _, b = optimise(searched, "hills", optimizer, seed=5)
        assert a.waypoints is not None and b.waypoints is not None
        np.testing.assert_array_equal(a.waypoints.x, b.waypoints.x)
        np.testing.assert_array_equal(a.waypoints.z, b.waypoints.z)
        assert a.energy_j == b.energy_j
        assert [sp.fitness for sp in a.switch_points] == [sp.fitness for sp in b.switch_points]


def test_unlandable_candidates_are_penalised_and_never_chosen() -> None:
    """A 2-degree landing limit makes most of the rough hills unlandable: the optimisers probe
    such cells (penalised) but the chosen points stay on landable ones."""
    robot = ROBOT.with_overrides("limits", landing_max_slope_deg=2.0)
    grid = prepare(rough_hills(seed=3))
    landable = grid.landable(robot).reshape(grid.rows, grid.cols)
    start, goal = (5, 5), (75, 95)
    plan = plan_path(grid, start, goal, robot, "hybrid")
    if not plan.ok:
        pytest.skip(f"no hybrid plan with the strict landing limit: {plan.reason}")
    assert landable.mean() < 0.5
    for optimizer in OPTIMIZERS:
        new = optimise_switch_points(
            grid, robot, plan, start, goal, optimizer=optimizer, evaluations=80, seed=1
        )
        for rec in new.metadata["switch_optimisation"]:
            row, col, _ = rec["cell"]
            assert landable[row, col]


def test_the_terrain_term_weights_move_the_points_to_flatter_ground(
    searched: dict[str, tuple[PlanningGrid, Plan]],
) -> None:
    grid, plan = searched["hills"]
    _, start, goal = CASES["hills"]
    plain = optimise_switch_points(
        grid, ROBOT, plan, start, goal, optimizer="pso", evaluations=150, seed=2, alpha=0.0
    )
    flat = optimise_switch_points(
        grid, ROBOT, plan, start, goal, optimizer="pso", evaluations=150, seed=2, alpha=1e8
    )
    r = r_layer(grid, (1.0, 1.0, 1.0)).reshape(grid.rows, grid.cols)

    def mean_r(p: Plan) -> float:
        cells = [rec["cell"] for rec in p.metadata["switch_optimisation"]]
        return float(np.mean([r[row, col] for row, col, _ in cells]))

    assert mean_r(flat) < mean_r(plain)
    assert [sp.r_value for sp in flat.switch_points] == pytest.approx(
        [r[row, col] for row, col, _ in (x["cell"] for x in flat.metadata["switch_optimisation"])]
    )


def test_the_cost_fields_agree_with_scipy_dijkstra(
    searched: dict[str, tuple[PlanningGrid, Plan]],
) -> None:
    from scipy.sparse.csgraph import dijkstra

    grid, _ = searched["hills"]
    table = grid.drive_table(ROBOT)
    matrix = table_to_csr(table, grid.n, grid.cols)
    src = grid.node(40, 50)
    none = np.zeros(grid.n, dtype=np.uint8)
    least = grid.least_drive_edge(ROBOT)
    assert least > 0.0  # the fields run on the bucket queue; 0 runs them on the heap
    for queue in (least, 0.0):
        fwd, _, _ = ground_field(table, grid.rows, grid.cols, src, False, none, 0, 10**9, queue)
        rev, _, _ = ground_field(table, grid.rows, grid.cols, src, True, none, 0, 10**9, queue)
        np.testing.assert_allclose(fwd, dijkstra(matrix, indices=src), rtol=1e-9)
        np.testing.assert_allclose(rev, dijkstra(matrix.T.tocsr(), indices=src), rtol=1e-9)
    # Flight: forward from a node to another equals reverse from the other back to it.
    levels = flight_levels(ROBOT)
    fp = flight_params(ROBOT, grid.cell_size_m, trap=False, allow_drive=False)
    args = (grid.base, grid.rows, grid.cols, levels, grid.cell_size_m, fp)
    nf = np.zeros(grid.n * levels, dtype=np.uint8)
    a, b = grid.node(10, 10) * levels + 2, grid.node(60, 80) * levels
    f_ab, _, _ = flight_field(*args, a, 0.0, False, nf, 0, 10**9)
    r_ab, _, _ = flight_field(*args, b, 0.0, True, nf, 0, 10**9)
    assert f_ab[b] == pytest.approx(r_ab[a], rel=1e-9)


def test_bad_requests_are_planning_errors(
    searched: dict[str, tuple[PlanningGrid, Plan]],
) -> None:
    grid, plan = searched["plateau"]
    _, start, goal = CASES["plateau"]
    with pytest.raises(PlanningError, match="unknown optimiser"):
        optimise_switch_points(grid, ROBOT, plan, start, goal, optimizer="hill-climb")
    with pytest.raises(PlanningError, match="at least 1"):
        optimise_switch_points(grid, ROBOT, plan, start, goal, evaluations=0)
    with pytest.raises(PlanningError, match="start_cell to goal_cell"):
        optimise_switch_points(grid, ROBOT, plan, (0, 0), goal)
    with pytest.raises(PlanningError, match="before smoothing"):
        optimise_switch_points(grid, ROBOT, smooth_plan(grid, ROBOT, plan), start, goal)
    with pytest.raises(PlanningError, match="no path"):
        optimise_switch_points(grid, ROBOT, replace(plan, waypoints=None), start, goal)


def _plateau_tif(path: Path) -> Path:
    terrain = plateau()
    a, _, c, _, e, f = terrain.grid.transform
    with rasterio.open(
        path, "w", driver="GTiff", height=60, width=60, count=1, dtype="float64",
        crs="EPSG:32611", transform=from_origin(c, f, a, -e),
    ) as dst:  # fmt: skip
        dst.write(terrain.elevation_m, 1)
    return path


def test_plan_scenario_runs_bas_for_hybrid_by_default_and_smooths_when_asked(
    tmp_path: Path,
) -> None:
    dem = _plateau_tif(tmp_path / "plateau.tif")
    x0, y0 = 400_000.0, 3_800_000.0 + 600.0
    base = Scenario(
        scenario_id="s",
        dem=dem,
        start_x=x0 + 25.0,
        start_y=y0 - 305.0,
        goal_x=x0 + 305.0,
        goal_y=y0 - 305.0,
        evaluations=40,
    )
    default = plan_scenario(base).plan
    assert default.ok and default.metadata["optimizer"] == "bas"
    assert dict(default.stats.phase_times_s)["optimise"] > 0
    assert all(math.isfinite(sp.fitness) for sp in default.switch_points)
    none = plan_scenario(replace(base, optimizer="none")).plan
    assert "optimizer" not in none.metadata
    assert all(math.isnan(sp.fitness) for sp in none.switch_points)
    smoothed = plan_scenario(replace(base, smooth=True)).plan
    assert smoothed.ok and "smoothing" in smoothed.metadata
    ground = plan_scenario(replace(base, planner="optimal")).plan
    assert "optimizer" not in ground.metadata
    with pytest.raises(PlanningError, match="unknown optimizer"):
        plan_scenario(replace(base, optimizer="newton"))


def test_the_batch_fitness_agrees_with_the_scalar_one(
    searched: dict[str, tuple[PlanningGrid, Plan]],
) -> None:
    """DE and PSO evaluate whole populations at once; that must not change a single value."""
    from agpipe.planning import switching
    from agpipe.planning.switch_fitness import fitness_context, switch_problem

    grid, plan = searched["hills"]
    ctx = fitness_context(grid, ROBOT, (1.0, 1.0, 1.0))
    nodes = switching._nodes_of(grid, ROBOT, plan)
    switches = switching._switches(nodes, grid.n, ctx.levels)
    rng = np.random.default_rng(0)
    for j in range(len(switches)):
        fit = switch_problem(ctx, nodes, switches, j, 1e4).fitness
        xs = rng.uniform(fit.lower, fit.upper, (200, 3))
        np.testing.assert_array_equal(fit.many(xs), [fit(x) for x in xs])
        assert fit(fit.x0) == fit.f_initial
        # Penalised exactly where the candidate cannot be used, and then above the initial F.
        for x, value in zip(xs, fit.many(xs), strict=True):
            if fit.feasible(*fit.decode(x)):
                assert value == fit.raw(*fit.decode(x))
            else:
                assert value >= fit.f_initial + ROBOT.optimiser.penalty_j
