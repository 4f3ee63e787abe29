"""The M-index means the same at every cell size: slopes are slopes, steps are checked only where
the DEM resolves them."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from agpipe.config import RobotKind, RobotParams
from agpipe.planning.graph import prepare
from agpipe.planning.names import PlannerName
from agpipe.planning.planners import plan_path
from agpipe.planning.search.edges import DC8, DR8
from tests.planning.terrains import make_terrain, plane

ROBOT = RobotParams()


def allowed_directions(slope_deg: float, cell: float) -> list[bool]:
    """Whether each of the 8 moves is allowed at an interior cell of the plane."""
    grid = prepare(plane(slope_deg, cell))
    table = grid.drive_table(ROBOT).reshape(grid.rows, grid.cols, 8)
    inner = table[2:-2, 2:-2]
    verdicts = []
    for k in range(8):
        ok = inner[:, :, k] >= 0.0
        assert ok.all() or not ok.any(), "a plane has one verdict per direction"
        verdicts.append(bool(ok.all()))
    return verdicts


def expected_directions(slope_deg: float) -> list[bool]:
    """The M-index of the true plane (rising east at slope_deg), from geometry alone."""
    lim = ROBOT.limits
    g = math.tan(math.radians(slope_deg))
    out = []
    for dr, dc in zip(DR8, DC8, strict=True):
        norm = math.hypot(dr, dc)
        along = abs(g * dc / norm)  # east component of the unit move times the gradient
        across = abs(g * dr / norm)  # the north-south component is across the move
        out.append(
            math.degrees(math.atan(along)) <= lim.max_pitch_deg
            and math.degrees(math.atan(across)) <= lim.max_roll_deg
        )
    return out


@pytest.mark.parametrize("slope_deg", [5.0, 14.0, 19.0, 21.0, 24.0, 27.0, 33.0])
def test_limits_act_the_same_at_5_m_and_50_m(slope_deg: float) -> None:
    fine = allowed_directions(slope_deg, 5.0)
    coarse = allowed_directions(slope_deg, 50.0)
    assert fine == coarse == expected_directions(slope_deg)


def test_a_20_degree_slope_is_drivable_uphill_on_50_m_cells() -> None:
    """The old per-move step check (15 m) capped slopes at 16.7 deg on 50 m cells."""
    grid = prepare(plane(20.0, 50.0))
    plan = plan_path(grid, (10, 2), (10, 17), ROBOT, PlannerName.OPTIMAL)
    assert plan.ok and plan.n_switches == 0
    fine = prepare(plane(20.0, 5.0))
    plan5 = plan_path(fine, (100, 20), (100, 170), ROBOT, PlannerName.OPTIMAL)
    assert plan5.ok and plan5.n_switches == 0
    # Same terrain, same route: the climb term dominates, so the energies agree to within the
    # per-move standby (documented as the one resolution-dependent energy term).
    standby = ROBOT.energy.standby_energy_j * (150 - 15)
    assert abs(plan5.energy_j - plan.energy_j) <= standby + 1e-6 * plan.energy_j


def test_a_step_is_checked_only_where_the_cell_resolves_it() -> None:
    # A 0.3 m ledge on 0.5 m cells: its pitch (31 deg) passes a 45 deg limit, its step fails 0.2 m.
    z = np.full((20, 20), 10.0)
    z[:, 10:] += 0.3
    terrain = make_terrain(z, cell=0.5)
    base = ROBOT.with_overrides("limits", max_pitch_deg=45.0, max_roll_deg=45.0, max_step_m=0.2)
    resolved = base.with_overrides("limits", step_span_m=1.0)
    unresolved = base.with_overrides("limits", step_span_m=0.4)
    grid = prepare(terrain)
    east = 4  # direction (0, +1)
    node = grid.node(10, 9)
    assert grid.drive_table(resolved)[node * 8 + east] == -1.0
    assert grid.drive_table(unresolved)[node * 8 + east] >= 0.0
    rover = replace(resolved, kind=RobotKind.ROVER)
    cut = plan_path(grid, (10, 2), (10, 17), rover)
    assert not cut.ok and "rover" in cut.reason
    assert plan_path(grid, (10, 2), (10, 17), replace(unresolved, kind=RobotKind.ROVER)).ok
