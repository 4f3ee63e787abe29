"""Bezier smoothing: feasibility re-checked independently on the DEM, bookkeeping consistent."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.interpolate import RegularGridInterpolator

from agpipe.config import RobotParams
from agpipe.planning.graph import PlanningGrid, prepare
from agpipe.planning.paths import assemble_plan
from agpipe.planning.planners import plan_path
from agpipe.planning.smoothing import SmoothingParams, bezier_chain, smooth_plan
from agpipe.planning.switching import optimise_switch_points
from agpipe.terrain.grid import fractional_rowcol, xy
from agpipe.types import FloatArray, Plan, PlanStats
from tests.planning.terrains import flat, make_terrain, plateau, rough_hills
from tests.planning.test_switching import walls

ROBOT = RobotParams()


def _interp(grid: PlanningGrid, layer: FloatArray) -> RegularGridInterpolator:
    rows = np.arange(grid.rows, dtype=np.float64)
    cols = np.arange(grid.cols, dtype=np.float64)
    return RegularGridInterpolator((rows, cols), layer, bounds_error=False, fill_value=None)


def _at(grid: PlanningGrid, f: RegularGridInterpolator, x: FloatArray, y: FloatArray) -> FloatArray:
    r, c = fractional_rowcol(grid.terrain.grid, x, y)
    return np.asarray(f(np.column_stack([r - 0.5, c - 0.5])), dtype=np.float64)


def check_smoothed(grid: PlanningGrid, before: Plan, after: Plan, robot: RobotParams) -> None:
    """Every property a smoothed plan must keep, checked without the smoothing module's code."""
    wp, old = after.waypoints, before.waypoints
    assert wp is not None and old is not None
    cell = grid.cell_size_m
    # Continuous: no step skips a cell (a kept diagonal grid move is sqrt(2) cells); ends and
    # switching points unchanged.
    step = np.hypot(np.diff(wp.x), np.diff(wp.y))
    assert step.max() <= math.sqrt(2.0) * cell * (1 + 1e-9)
    assert np.all(np.abs(np.diff(wp.row)) <= 1) and np.all(np.abs(np.diff(wp.col)) <= 1)
    assert (wp.x[0], wp.y[0], wp.x[-1], wp.y[-1]) == (old.x[0], old.y[0], old.x[-1], old.y[-1])
    assert [(s.x, s.y, s.z) for s in after.switch_points] == [
        (s.x, s.y, s.z) for s in before.switch_points
    ]
    # Bookkeeping: SOC from energy and capacity, summary fields from the waypoints.
    q = robot.energy.battery_capacity_wh * 3600.0
    np.testing.assert_allclose(wp.soc, robot.battery.soc0 - wp.energy_j / q)
    assert wp.energy_j[0] == 0.0 and np.all(np.diff(wp.energy_j) >= 0.0)
    assert after.energy_j == pytest.approx(wp.energy_j[-1])
    assert after.soc_final == pytest.approx(wp.soc[-1]) and after.soc_min == pytest.approx(
        wp.soc.min()
    )
    assert np.all(np.diff(wp.t_s) > 0)
    info = after.metadata["smoothing"]
    extra = dict(after.stats.extra)
    assert info["energy_before_j"] == pytest.approx(before.energy_j)
    assert info["energy_after_j"] == pytest.approx(after.energy_j)
    assert extra["smoothing_energy_after_j"] == pytest.approx(after.energy_j)
    assert after.energy_j <= before.energy_j * (1 + 1e-12)  # default: never costlier
    # M-index on the DEM under every drive step (bilinear between cell centres; the grid edges
    # the planner itself chose are checked with the planner's rule, the mean of two cells).
    lim = robot.limits
    elev = _interp(grid, grid.terrain.elevation_m)
    gx, gy = _interp(grid, grid.layers.gx), _interp(grid, grid.layers.gy)
    cx, cy = xy(grid.terrain.grid, wp.row, wp.col)
    centred = np.isclose(cx, wp.x, rtol=0, atol=1e-6) & np.isclose(cy, wp.y, rtol=0, atol=1e-6)
    ground = wp.level < 0
    for i in np.flatnonzero(ground[:-1] & ground[1:]):
        dx, dy, dz = wp.x[i + 1] - wp.x[i], wp.y[i + 1] - wp.y[i], wp.z[i + 1] - wp.z[i]
        length = math.hypot(dx, dy)
        assert math.degrees(math.atan(abs(dz) / length)) <= lim.max_pitch_deg + 1e-6
        assert abs(dz) <= lim.max_step_m
        if centred[i] and centred[i + 1]:
            g = grid.gx.reshape(grid.rows, grid.cols), grid.gy.reshape(grid.rows, grid.cols)
            a, b = (wp.row[i], wp.col[i]), (wp.row[i + 1], wp.col[i + 1])
            gxm, gym = 0.5 * (g[0][a] + g[0][b]), 0.5 * (g[1][a] + g[1][b])
        else:
            mx, my = np.array([wp.x[i] + dx / 2]), np.array([wp.y[i] + dy / 2])
            gxm, gym = float(_at(grid, gx, mx, my)[0]), float(_at(grid, gy, mx, my)[0])
            assert wp.z[i + 1] == pytest.approx(float(_at(grid, elev, wp.x[i + 1 : i + 2],
                                                        wp.y[i + 1 : i + 2])[0]))  # fmt: skip
        roll = math.degrees(math.atan(abs(gxm * dy / length - gym * dx / length)))
        assert roll <= lim.max_roll_deg + 1e-6
    # Clearance in flight: above the highest terrain around the cell below.
    z = grid.terrain.elevation_m
    for r, c, zz in zip(wp.row[~ground], wp.col[~ground], wp.z[~ground], strict=True):
        window = z[max(r - 1, 0) : r + 2, max(c - 1, 0) : c + 2]
        assert zz >= np.nanmax(window) + robot.planner.clearance_m - 1e-9


@pytest.mark.parametrize(
    ("make", "start", "goal"),
    [
        (rough_hills, (5, 5), (75, 95)),
        (rough_hills, (70, 10), (10, 90)),
        (plateau, (30, 2), (30, 30)),
        (walls, (20, 5), (20, 85)),
    ],
)
def test_smoothing_never_breaks_the_m_index_or_the_clearance(
    make: object, start: tuple[int, int], goal: tuple[int, int]
) -> None:
    grid = prepare(make())  # type: ignore[operator]
    searched = plan_path(grid, start, goal, ROBOT, "hybrid")
    assert searched.ok, searched.reason
    optimised = optimise_switch_points(
        grid, ROBOT, searched, start, goal, optimizer="bas", evaluations=60
    )
    for plan in (searched, optimised):
        smoothed = smooth_plan(grid, ROBOT, plan)
        assert smoothed.ok
        check_smoothed(grid, plan, smoothed, ROBOT)
        segments = smoothed.metadata["smoothing"]["segments"]
        assert any(s["mode"] == "drive" and s["smoothed_moves"] > 0 for s in segments)


def test_a_straight_drive_is_resampled_but_keeps_its_energy() -> None:
    grid = prepare(flat())
    plan = plan_path(grid, (20, 5), (20, 55), ROBOT, "ground")
    smoothed = smooth_plan(grid, ROBOT, plan)
    check_smoothed(grid, plan, smoothed, ROBOT)
    assert smoothed.energy_j == pytest.approx(plan.energy_j, rel=1e-12)
    assert smoothed.duration_s == pytest.approx(plan.duration_s, rel=1e-12)
    assert smoothed.waypoints is not None and len(smoothed.waypoints) > 2 * 50


def test_a_corner_over_nodata_keeps_the_original_waypoints() -> None:
    """An L-shaped drive around a nodata cell: the Bezier around the corner would pass over the
    hole, so that part stays on the grid; the straight legs are still smoothed."""
    z = np.full((30, 30), 100.0)
    z[10, 10] = np.nan
    grid = prepare(make_terrain(z))
    # Legs of unequal length, so the bisection of a rejected run does not split at the corner.
    cells = [(11, c) for c in range(3, 11)] + [(r, 11) for r in range(11, 4, -1)]
    nodes = np.array([r * grid.cols + c for r, c in cells], dtype=np.int64)
    plan = assemble_plan(grid, ROBOT, nodes, planner="test", stats=PlanStats())
    smoothed = smooth_plan(grid, ROBOT, plan)
    check_smoothed(grid, plan, smoothed, ROBOT)
    wp = smoothed.waypoints
    assert wp is not None
    corner = xy(grid.terrain.grid, 11, 11)
    at_corner = np.isclose(wp.x, float(corner[0]), rtol=0, atol=1e-6) & np.isclose(
        wp.y, float(corner[1]), rtol=0, atol=1e-6
    )
    assert at_corner.any()
    segments = smoothed.metadata["smoothing"]["segments"]
    assert segments[0]["smoothed_moves"] > 0 and not segments[0]["accepted"]
    # No smoothed point sits where the DEM under it has a nodata corner.
    r, c = fractional_rowcol(grid.terrain.grid, wp.x, wp.y)
    near_hole = (np.abs(r - 0.5 - 10) < 1) & (np.abs(c - 0.5 - 10) < 1)
    assert not near_hole.any()


def test_bezier_chain_keeps_the_ends_and_the_spacing() -> None:
    pts = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [20.0, 10.0], [20.0, 20.0]])
    curve = bezier_chain(pts, 2.0)
    np.testing.assert_array_equal(curve[0], pts[0])
    np.testing.assert_array_equal(curve[-1], pts[-1])
    assert np.hypot(*np.diff(curve, axis=0).T).max() <= 2.0
    # Shorter than the polygon (corners cut) and never more than half an edge away from it.
    assert np.hypot(*np.diff(curve, axis=0).T).sum() < np.hypot(*np.diff(pts, axis=0).T).sum()
    assert np.all((curve >= -1e-12) & (curve <= 20.0 + 1e-12))


def test_allowing_costlier_pieces_smooths_at_least_as_much() -> None:
    grid = prepare(rough_hills())
    plan = plan_path(grid, (70, 10), (10, 90), ROBOT, "hybrid")
    strict = smooth_plan(grid, ROBOT, plan)
    loose = smooth_plan(grid, ROBOT, plan, SmoothingParams(max_energy_increase=1.0))

    def moves(p: Plan) -> int:
        return sum(s["smoothed_moves"] for s in p.metadata["smoothing"]["segments"])

    assert moves(loose) >= moves(strict)
    assert smooth_plan(grid, ROBOT, plan).energy_j == strict.energy_j  # deterministic
