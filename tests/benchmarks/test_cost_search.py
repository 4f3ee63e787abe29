"""benchmarks/cost_search.py (the per-cell-cost bucket-queue search the old benchmark rows
time) against scikit-image MCP, scipy csgraph and pyastar2d, on the benchmark's problems scaled
down."""

from __future__ import annotations

import numpy as np
import pyastar2d
import pytest
from cost_search import (
    COST_ENTER,
    COST_MEAN_LENGTH,
    HEURISTIC_SHARE,
    cost_search,
    grid_search_ws,
)
from generic import generic_edge_table
from scipy import ndimage
from scipy.sparse.csgraph import dijkstra
from skimage.graph import MCP_Geometric

from agpipe.planning.graph import Workspace
from agpipe.planning.reference import table_to_csr
from agpipe.planning.search.ground import reconstruct_path
from tests.planning.terrains import smooth_costs


@pytest.mark.parametrize("contrast", [9.0, 1.0, 0.25])
def test_cost_search_equals_mcp_and_scipy(contrast: float) -> None:
    n = 80
    cost = smooth_costs(n, contrast, 0)
    blocked = np.random.default_rng(1).random((n, n)) < 0.1
    blocked[0, 0] = blocked[-1, -1] = False
    mcp_cost = np.where(blocked, np.inf, cost)
    mcp = MCP_Geometric(mcp_cost, fully_connected=True)
    expected, _ = mcp.find_costs([(0, 0)])
    ours_cost = np.where(blocked, np.nan, cost)
    ws = Workspace(n * n)
    # Dijkstra to every cell: the whole cost field equals MCP's.
    cost_search(ours_cost, (0, 0), None, COST_MEAN_LENGTH, ws.g, ws.parent, ws.stamp, ws.next_gen())
    field = ws.cost_field(n * n).reshape(n, n)
    assert np.array_equal(np.isfinite(field), np.isfinite(expected))
    # float32 costs are searched as they are (no copy), with float64 sums: the same field as
    # the same values given as float64.
    single = ours_cost.astype(np.float32)
    cost_search(single, (0, 0), None, COST_MEAN_LENGTH, ws.g, ws.parent, ws.stamp, ws.next_gen())
    from32 = ws.cost_field(n * n)
    cost_search(single.astype(np.float64), (0, 0), None, COST_MEAN_LENGTH, ws.g, ws.parent,
                ws.stamp, ws.next_gen())  # fmt: skip
    assert np.array_equal(from32, ws.cost_field(n * n))
    np.testing.assert_allclose(
        field[np.isfinite(field)], expected[np.isfinite(expected)], rtol=1e-12
    )
    # A* to the far corner: the same cost as MCP and as scipy on the explicit graph.
    table = generic_edge_table(~blocked, cost)
    sp = dijkstra(table_to_csr(table, n * n, n), indices=0)
    found, _ = cost_search(
        ours_cost, (0, 0), (n - 1, n - 1), COST_MEAN_LENGTH,
        ws.g, ws.parent, ws.stamp, ws.next_gen(),
    )  # fmt: skip
    assert found
    assert ws.g[n * n - 1] == pytest.approx(expected[-1, -1], rel=1e-12)
    assert ws.g[n * n - 1] == pytest.approx(sp[-1], rel=1e-12)
    path = reconstruct_path(ws.parent, n * n - 1)
    assert path[0] == 0 and not blocked.ravel()[path].any()


def test_cost_search_enter_cost_equals_pyastar2d() -> None:
    n = 120
    rng = np.random.default_rng(1)
    blocked = rng.random((n, n)) < 0.2
    blocked[0, 0] = blocked[-1, -1] = False
    weights = np.where(blocked, np.inf, 1.0 + rng.integers(0, 3, (n, n))).astype(np.float32)
    path = pyastar2d.astar_path(weights, (0, 0), (n - 1, n - 1), allow_diagonal=True)
    expected = float(weights[path[1:, 0], path[1:, 1]].sum())
    ws = Workspace(n * n)
    found, _ = cost_search(
        weights, (0, 0), (n - 1, n - 1), COST_ENTER, ws.g, ws.parent, ws.stamp, ws.next_gen()
    )
    assert found and ws.g[n * n - 1] == expected
    table = generic_edge_table(~blocked, weights.astype(np.float64), mean_cost_times_length=False)
    sp = dijkstra(table_to_csr(table, n * n, n), indices=0)
    assert ws.g[n * n - 1] == pytest.approx(sp[-1], rel=1e-12)


@pytest.mark.parametrize("heuristic", [True, False])
def test_cost_search_3d_equals_mcp_3d(heuristic: bool) -> None:
    shape = (24, 20, 9)
    rng = np.random.default_rng(2)
    f = ndimage.gaussian_filter(rng.random(shape), 2)
    cost = 1.0 + (f - f.min()) / (f.max() - f.min()) * 4.0
    cost[rng.random(shape) < 0.1] = np.inf
    cost[0, 0, 0] = cost[-1, -1, -1] = 2.0
    expected, _ = MCP_Geometric(cost, fully_connected=True).find_costs([(0, 0, 0)])
    ws = Workspace(cost.size)
    found, _ = cost_search(
        cost, (0, 0, 0), (23, 19, 8), COST_MEAN_LENGTH, ws.g, ws.parent, ws.stamp,
        ws.next_gen(), heuristic=heuristic, cell=2.5,
    )  # fmt: skip
    assert found
    assert ws.g[cost.size - 1] == pytest.approx(2.5 * expected[-1, -1, -1], rel=1e-12)
    path = reconstruct_path(ws.parent, cost.size - 1)
    cells = np.array(np.unravel_index(path, shape)).T
    assert np.abs(np.diff(cells, axis=0)).max() == 1 and np.isfinite(cost.ravel()[path]).all()
    # The whole field (no goal) equals MCP's, blocked cells unreached.
    cost_search(cost, (0, 0, 0), None, COST_MEAN_LENGTH, ws.g, ws.parent, ws.stamp, ws.next_gen())
    field = ws.cost_field(cost.size).reshape(shape)
    assert np.array_equal(np.isfinite(field), np.isfinite(expected))
    reached = np.isfinite(expected)
    np.testing.assert_allclose(field[reached], expected[reached], rtol=1e-12)


def test_cost_search_keys_past_the_bucket_ring_stay_exact() -> None:
    """Expensive cells that the estimate of the largest cost misses: their keys lie beyond the
    ring of buckets and must wait for their turn, not be taken early."""
    n = 90
    cost = smooth_costs(n, 1.0, 7)
    rng = np.random.default_rng(8)
    cost[rng.integers(0, n, 40), rng.integers(0, n, 40)] = 5e4
    cost[0, 1] = cost[1, 0] = cost[1, 1] = 5e4  # the start is walled in by expensive cells
    table = generic_edge_table(np.ones((n, n), bool), cost)
    sp = dijkstra(table_to_csr(table, n * n, n), indices=0)
    ws = Workspace(n * n)
    for goal in (n * n - 1, -1):
        # most = 2: the ring is sized for cells of cost <= 2 (as a sample could suggest).
        found, _ = grid_search_ws(
            cost.ravel(), n, n, 1, 0, goal, COST_MEAN_LENGTH, HEURISTIC_SHARE, 1.0, 2.0, 1.0,
            ws.g, ws.parent, ws.stamp, ws.next_gen(),
        )  # fmt: skip
        assert found == (goal >= 0)
        if goal < 0:
            np.testing.assert_allclose(ws.cost_field(n * n), sp, rtol=1e-12)
        else:
            assert ws.g[n * n - 1] == pytest.approx(sp[-1], rel=1e-12)


def test_cost_search_refuses_costs_that_are_not_positive() -> None:
    cost = np.ones((5, 5))
    cost[2, 2] = 0.0
    ws = Workspace(25)
    with pytest.raises(ValueError, match="positive"):
        cost_search(cost, (0, 0), (4, 4), COST_MEAN_LENGTH, ws.g, ws.parent, ws.stamp, 1)


def test_cost_search_edge_cases() -> None:
    ws = Workspace(64)
    # Start == goal: found at once, cost 0.
    one = np.full((4, 4), 3.0)
    assert cost_search(one, (1, 1), (1, 1), COST_MEAN_LENGTH, ws.g, ws.parent, ws.stamp,
                       ws.next_gen()) == (True, 1)  # fmt: skip
    assert ws.g[5] == 0.0
    # A goal walled off by blocked cells (NaN and inf): not found, every reachable cell expanded.
    walled = np.ones((5, 5), dtype=np.float32)
    walled[:, 2] = np.inf
    walled[2, 2] = np.nan
    found, expansions = cost_search(walled, (0, 0), (4, 4), COST_ENTER, ws.g, ws.parent,
                                    ws.stamp, ws.next_gen())  # fmt: skip
    assert not found and expansions == 10
    # A single row and a single column behave as 1D searches.
    row = np.array([[1.0, 2.0, 3.0, 4.0]])
    assert cost_search(row, (0, 0), (0, 3), COST_MEAN_LENGTH, ws.g, ws.parent, ws.stamp,
                       ws.next_gen())[0]  # fmt: skip
    assert ws.g[3] == pytest.approx(0.5 * (1 + 2) + 0.5 * (2 + 3) + 0.5 * (3 + 4))
    col = row.T.copy()
    assert cost_search(col, (3, 0), (0, 0), COST_ENTER, ws.g, ws.parent, ws.stamp,
                       ws.next_gen())[0]  # fmt: skip
    assert ws.g[0] == 3.0 + 2.0 + 1.0
    # A blocked start reaches nothing, even with free neighbours; all blocked: no error either.
    free_but_start = np.ones((3, 3))
    free_but_start[0, 0] = np.inf
    for grid in (free_but_start, np.full((3, 3), np.inf)):
        assert cost_search(grid, (0, 0), (2, 2), COST_MEAN_LENGTH, ws.g, ws.parent, ws.stamp,
                           ws.next_gen()) == (False, 0)  # fmt: skip
