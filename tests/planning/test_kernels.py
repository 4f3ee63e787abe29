"""Every search kernel against an independent oracle (scipy csgraph, scikit-image MCP, pyastar2d)
on the problems of benchmarks/bench_search.py, scaled down."""

from __future__ import annotations

import numpy as np
import pytest
from generic import generic_edge_table, generic_flight_params, generic_ground_params
from numba import njit
from scipy import ndimage
from scipy.sparse.csgraph import dijkstra
from skimage.graph import MCP_Geometric

from agpipe.planning.graph import Workspace
from agpipe.planning.reference import table_to_csr
from agpipe.planning.search import ground, layered, params
from agpipe.planning.search.edges import least_edge
from agpipe.planning.search.ground import drive_search_ws
from agpipe.planning.search.heap import HEAP_START, heap_grow, heap_pop_min, heap_sift_up
from agpipe.planning.search.neighbours import DC8, DR8, REVERSE8, offsets8
from tests.planning.terrains import smooth_costs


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


@pytest.mark.parametrize("reverse", [False, True])
def test_drive_search_forward_and_reverse_equal_scipy(reverse: bool) -> None:
    n = 50
    cost = smooth_costs(n, 4.0, 3)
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
    least = least_edge(flat)
    assert least > 0.0
    # The heap (0), the bucket queue with the table's bound, and with a bound 1000x too small
    # (many more buckets than the first allocation: the queue grows).
    for bound in (0.0, least, least / 1000.0):
        drive_search_ws(
            flat, landable, n, n, source, -1, params.H_ZERO, 0.0, bound, 10**9, reverse,
            landable, 0, 0, -1.0, -1, 0.0, ws.buffers, ws.next_gen(),
        )  # fmt: skip
        got = ws.cost_field(n * n)
        assert np.array_equal(np.isfinite(got), np.isfinite(expected))
        np.testing.assert_allclose(
            got[np.isfinite(got)], expected[np.isfinite(expected)], rtol=1e-12
        )
    # A* on the bucket queue (99 % of the heuristic) finds the heap's cost to a far cell.
    goal = n * n - 1 - 3 * n
    costs = []
    for bound in (0.0, least):
        drive_search_ws(
            flat, landable, n, n, source, goal, params.H_OCTILE, least / np.sqrt(2.0), bound,
            10**9, reverse, landable, 0, 0, -1.0, -1, 0.0, ws.buffers, ws.next_gen(),
        )  # fmt: skip
        costs.append(float(ws.g[goal]))
    assert costs[1] == pytest.approx(costs[0], rel=1e-12)
    assert costs[0] == pytest.approx(expected[goal], rel=1e-12)
    # The full kernel (threshold armed far away, so it never fires) gives the same forward costs.
    if not reverse:
        gp = generic_ground_params(params.H_ZERO, 0.0)
        gp[params.G_THRESHOLD] = 10**9
        ground.ground_search_ws(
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
    status, end, _ = layered.layered_search_ws(
        np.full(n * 8, np.nan), np.zeros(n), np.zeros(n), zeros, zeros, cost.ravel(),
        rows, cols, levels, n, goal, generic_ground_params(params.H_OCTILE, 0.0), fp,
        False, np.zeros(1, dtype=np.uint8), 0, 0.0, 10**9, ws.buffers, ws.next_gen(),
    )  # fmt: skip
    mcp = MCP_Geometric(cost, fully_connected=True)
    expected, _ = mcp.find_costs([(0, 0, 0)])
    assert status == params.LAYER_FOUND and end == goal
    assert ws.g[goal] == pytest.approx(expected[-1, -1, -1], rel=1e-12)
    # The whole field by Dijkstra, on the heap and on the bucket queue (every edge costs at
    # least the least voxel cost x the shortest edge, 1).
    dijkstra_gp = generic_ground_params(params.H_ZERO, 0.0)
    for bound in (0.0, float(cost.min())):
        fp[params.F_LEAST_EDGE] = bound
        status, _, _ = layered.layered_search_ws(
            np.full(n * 8, np.nan), np.zeros(n), np.zeros(n), zeros, zeros, cost.ravel(),
            rows, cols, levels, n, -1, dijkstra_gp, fp,
            False, np.zeros(1, dtype=np.uint8), 0, 0.0, 10**9, ws.buffers, ws.next_gen(),
        )  # fmt: skip
        field = ws.cost_field(n * (levels + 1))[n:]
        np.testing.assert_allclose(field, expected.ravel(), rtol=1e-12)
