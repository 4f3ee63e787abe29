"""Every search kernel against an independent oracle (scipy csgraph, scikit-image MCP, pyastar2d)
on the problems of benchmarks/bench_search.py, scaled down."""

from __future__ import annotations

import numpy as np
import pyastar2d
import pytest
from numba import njit
from scipy import ndimage
from scipy.sparse.csgraph import dijkstra
from skimage.graph import MCP_Geometric

from agpipe.planning import kernels as K
from agpipe.planning.cost_search import (
    COST_ENTER,
    COST_MEAN_LENGTH,
    HEURISTIC_SHARE,
    cost_search,
    grid_search_ws,
)
from agpipe.planning.drive_search import drive_search_ws
from agpipe.planning.edges import generic_edge_table
from agpipe.planning.graph import Workspace, generic_flight_params, generic_ground_params
from agpipe.planning.heap import HEAP_START, heap_grow, heap_pop_min, heap_sift_up
from agpipe.planning.neighbours import DC8, DR8, REVERSE8, offsets8
from agpipe.planning.reference import table_to_csr


def _field(n: int, contrast: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    f = ndimage.gaussian_filter(rng.random((n, n)), 3)
    return 1.0 + (f - f.min()) / (f.max() - f.min()) * contrast


def test_neighbour_order_is_antisymmetric() -> None:
    assert np.array_equal(DR8[REVERSE8], -DR8) and np.array_equal(DC8[REVERSE8], -DC8)
    assert sorted(zip(DR8.tolist(), DC8.tolist(), strict=True)) == sorted(
        (dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if (dr, dc) != (0, 0)
    )
    assert np.array_equal(offsets8(7), DR8 * 7 + DC8)


@njit(cache=True)
def _heap_sort(values: np.ndarray, lower: np.ndarray) -> np.ndarray:
    n = values.shape[0]
    keys = np.empty(HEAP_START // 1024, dtype=np.float64)
    nodes = np.empty(HEAP_START // 1024, dtype=np.int32)
    pos = np.empty(n, dtype=np.int32)
    size = 0
    for i in range(n):
        if size == keys.shape[0]:
            keys, nodes = heap_grow(keys, nodes)
        heap_sift_up(keys, nodes, pos, size, values[i], i)
        size += 1
    for i in range(n):  # decrease some keys in place
        if lower[i] < values[i]:
            values[i] = lower[i]
            heap_sift_up(keys, nodes, pos, pos[i], lower[i], i)
    out = np.empty(n, dtype=np.int64)
    for j in range(n):
        out[j] = heap_pop_min(keys, nodes, pos, size)
        size -= 1
    return out


def test_heap_pops_in_key_order_after_decrease_key() -> None:
    rng = np.random.default_rng(5)
    values = rng.random(3000)
    lower = np.where(rng.random(3000) < 0.3, values - rng.random(3000), np.inf)
    order = _heap_sort(values.copy(), lower)
    final = np.minimum(values, lower)
    assert np.all(np.diff(final[order]) >= 0.0)
    assert sorted(order.tolist()) == list(range(3000))


@pytest.mark.parametrize("contrast", [9.0, 1.0, 0.25])
def test_cost_search_equals_mcp_and_scipy(contrast: float) -> None:
    n = 80
    cost = _field(n, contrast, 0)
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
    path = K.reconstruct_path(ws.parent, n * n - 1)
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
    path = K.reconstruct_path(ws.parent, cost.size - 1)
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
    cost = _field(n, 1.0, 7)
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


@pytest.mark.parametrize("reverse", [False, True])
def test_drive_search_forward_and_reverse_equal_scipy(reverse: bool) -> None:
    n = 50
    cost = _field(n, 4.0, 3)
    # An asymmetric table: uphill (in cost) edges cost more, some edges rejected (-1).
    table = generic_edge_table(np.ones((n, n), bool), cost).reshape(n * n, 8)
    rng = np.random.default_rng(4)
    table = table * (1.0 + rng.random(table.shape))
    table[rng.random(table.shape) < 0.05] = -1.0
    table[np.isnan(generic_edge_table(np.ones((n, n), bool), cost).reshape(n * n, 8))] = np.nan
    flat = table.ravel()
    matrix = table_to_csr(flat, n * n, n)
    source = n * (n // 2) + n // 3
    expected = dijkstra(matrix.T if reverse else matrix, indices=source)
    ws = Workspace(n * n)
    landable = np.zeros(n * n, dtype=np.uint8)
    drive_search_ws(
        flat, landable, n, n, source, -1, K.H_ZERO, 0.0, 10**9, reverse, landable, 0, 0, -1.0,
        -1, 0.0, ws.buffers, ws.next_gen(),
    )  # fmt: skip
    got = ws.cost_field(n * n)
    assert np.array_equal(np.isfinite(got), np.isfinite(expected))
    np.testing.assert_allclose(got[np.isfinite(got)], expected[np.isfinite(expected)], rtol=1e-12)
    # The full kernel (threshold armed far away, so it never fires) gives the same forward costs.
    if not reverse:
        gp = generic_ground_params(K.H_ZERO, 0.0)
        gp[K.G_THRESHOLD] = 10**9
        K.ground_search_ws(
            flat, landable, n, n, source, -1, gp, -1, 0.0, 10**9,
            ws.buffers, ws.next_gen(),
        )  # fmt: skip
        np.testing.assert_allclose(ws.cost_field(n * n), got, rtol=1e-12)


def test_layered_flight_search_equals_mcp_3d() -> None:
    rows, cols, levels = 14, 12, 5
    rng = np.random.default_rng(2)
    cost = 1.0 + 3.0 * ndimage.gaussian_filter(rng.random((rows, cols, levels)), 1)
    n = rows * cols
    fp = generic_flight_params(float(cost.min()))
    zeros = np.zeros(n, dtype=np.uint8)
    ws = Workspace(n * (levels + 1))
    goal = n + (n - 1) * levels + levels - 1
    status, end, _ = K.layered_search_ws(
        np.full(n * 8, np.nan), np.zeros(n), np.zeros(n), zeros, zeros, cost.ravel(),
        rows, cols, levels, n, goal, generic_ground_params(K.H_OCTILE, 0.0), fp, 10**9,
        ws.buffers, ws.next_gen(),
    )  # fmt: skip
    mcp = MCP_Geometric(cost, fully_connected=True)
    expected, _ = mcp.find_costs([(0, 0, 0)])
    assert status == K.LAYER_FOUND and end == goal
    assert ws.g[goal] == pytest.approx(expected[-1, -1, -1], rel=1e-12)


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
