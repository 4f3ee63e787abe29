"""Grid search on per-cell costs in 2D and 3D, edges computed on the fly, on a bucket queue.

The kernel of the search family for cost surfaces given per cell, as other libraries define
them: ``COST_MEAN_LENGTH`` is scikit-image's ``MCP_Geometric`` (edge ``u -> v`` costs
``0.5*(c[u] + c[v])`` times the step length in cells times the cell size) and ``COST_ENTER``
is pyastar2d's (entering ``v`` costs ``c[v]``, straight and diagonal alike). A cell with a NaN
or infinite cost is blocked; every other cost must be positive. 2D grids are 8-connected (the
order of :mod:`agpipe.planning.search.neighbours`), 3D grids ``(rows, cols, levels)`` 26-connected.

Why a bucket queue and why it is exact. Every edge costs at least ``L`` per cell of length
(``L = cell * min(cost)``, or ``min(cost)`` per step for ``COST_ENTER``). A* orders nodes by
``f = g + a*L*d`` with ``d`` the grid distance to the goal (octile, or Chebyshev in steps for
``COST_ENTER``), which is consistent. Along any edge ``f`` then grows by at least
``W = (1 - a)*L`` (the edge pays ``>= L`` per cell of length, ``d`` drops by at most the
length). Nodes are kept in buckets of width ``W`` of their ``f`` (Dial's / Dinitz's queue): a
node in the lowest bucket cannot be improved by another node of that bucket or a later one
(that would take an edge cheaper than ``W``), so it is final when taken, in any order. Pushes
and pops are O(1) and touch one int per entry instead of a heap's log-many slots: measured
1.5-2x faster than the 4-ary heap it replaced, on the same grids and with the same costs to the
last digit (``benchmarks/bench_search.py``). ``a = 0`` is Dijkstra; the A* default
``a = 0.99`` keeps 99 % of the heuristic and buckets of 1 % of ``L``. Ties within a bucket go
last in, first out, which follows the newest (deepest) node, as a heap with ties broken toward
larger ``g`` does.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from numba import njit

from agpipe.planning.search.neighbours import DC8, DR8

__all__ = [
    "COST_ENTER",
    "COST_MEAN_LENGTH",
    "HEURISTIC_SHARE",
    "cost_search",
    "edge_cost_bounds",
    "grid_search_ws",
    "neighbour_steps",
]

COST_MEAN_LENGTH = 0
COST_ENTER = 1
HEURISTIC_SHARE = 0.99  # the share a of the admissible heuristic kept by A* (see above)
_RING_MAX = 1 << 22  # buckets in the ring at most; farther keys wait in their slot
_W_SAFETY = 1.0 - 1e-9  # bucket width just below the bound, against rounding of the keys


@njit(cache=True)
def neighbour_steps(levels: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(dr, dc, dl)`` of the neighbours of a grid with ``levels`` levels (1: the 8 of the 2D
    order in :mod:`agpipe.planning.search.neighbours`; more: all 26 of a 3D grid)."""
    if levels == 1:
        return DR8.copy(), DC8.copy(), np.zeros(8, dtype=np.int64)
    dr = np.empty(26, dtype=np.int64)
    dc = np.empty(26, dtype=np.int64)
    dl = np.empty(26, dtype=np.int64)
    k = 0
    for a in range(-1, 2):
        for b in range(-1, 2):
            for c in range(-1, 2):
                if a != 0 or b != 0 or c != 0:
                    dr[k] = a
                    dc[k] = b
                    dl[k] = c
                    k += 1
    return dr, dc, dl


@njit(cache=True, inline="always")
def _grid_distance(dr: int, dc: int, dl: int, mode: int) -> float:
    """Grid distance in cells (octile in 2D/3D; Chebyshev steps for ``COST_ENTER``)."""
    a = abs(dr)
    b = abs(dc)
    c = abs(dl)
    if mode == COST_ENTER:
        return float(max(a, b, c))
    hi = max(a, b)
    lo = min(a, b)
    if c == 0:  # every 2D distance: no sort of three
        return (hi - lo) + 1.4142135623730951 * lo
    if lo < c:
        lo, c = c, lo
    if hi < lo:
        hi, lo = lo, hi
    return (hi - lo) + 1.4142135623730951 * (lo - c) + 1.7320508075688772 * c


@njit(cache=True)
def grid_search_ws(
    cost: np.ndarray,
    rows: int,
    cols: int,
    levels: int,
    start: int,
    goal: int,
    mode: int,
    share: float,
    least: float,
    most: float,
    cell: float,
    g: np.ndarray,
    parent: np.ndarray,
    stamp: np.ndarray,
    gen: int,
) -> tuple[bool, int]:
    """A* with a share ``share`` of the heuristic (0: Dijkstra) from ``start`` to ``goal`` (-1:
    every reachable node) on the flat C-order ``cost`` of a ``rows x cols x levels`` grid.

    ``least`` is a lower bound of every edge's cost per cell of length (``cell * min(cost)``
    for ``COST_MEAN_LENGTH``, ``min(cost)`` per step for ``COST_ENTER``); it must be positive.
    ``most`` estimates the largest finite cell cost (it sizes the ring of buckets).
    Returns ``(found, expansions)``; ``g`` holds the costs to come and ``parent`` the
    predecessors of the nodes reached (``stamp >= 2*gen``).
    """
    seen = 2 * gen
    done = seen + 1
    if not np.isfinite(cost[start]):
        return False, 0  # a blocked start reaches nothing (MCP: every cost from it is inf)
    dr, dc, dl = neighbour_steps(levels)
    nn = dr.shape[0]
    plane = cols * levels
    off = np.empty(nn, dtype=np.int64)
    step = np.empty(nn, dtype=np.float64)
    for k in range(nn):
        off[k] = dr[k] * plane + dc[k] * levels + dl[k]
        length = np.sqrt(float(dr[k] * dr[k] + dc[k] * dc[k] + dl[k] * dl[k]))
        step[k] = 0.5 * cell * length if mode == COST_MEAN_LENGTH else 1.0
    if goal < 0:
        share = 0.0
    hs = share * least
    inv = 1.0 / ((1.0 - share) * least * _W_SAFETY)
    # The largest rise of f along one edge, in buckets: a ring that long never wraps onto a
    # live key (``most`` is an estimate: keys beyond the ring are deferred, never misplaced).
    span = (2.0 * most * step.max() + hs * 2.0) * inv
    ring = int(min(span + 3.0, _RING_MAX))
    head = np.full(ring, -1, dtype=np.int32)
    enode = np.empty(1 << 14, dtype=np.int32)
    enext = np.empty(1 << 14, dtype=np.int32)
    free = -1
    used = 0
    gr = goal // plane if goal >= 0 else 0
    gc = (goal // levels) % cols if goal >= 0 else 0
    gl = goal % levels if goal >= 0 else 0
    g[start] = 0.0
    parent[start] = -1
    stamp[start] = seen
    r0 = start // plane
    c0 = (start // levels) % cols
    b = int(hs * _grid_distance(r0 - gr, c0 - gc, start % levels - gl, mode) * inv)
    head[b % ring] = 0
    enode[0] = start
    enext[0] = -1
    used = 1
    live = 1
    wrapped = False
    idle = 0  # buckets passed without a node; a whole ring of them: jump to the least key
    deferred = -1  # entries of the current slot that belong to a later turn of the ring
    expansions = 0
    found = False
    while live > 0:
        slot = b % ring
        e = head[slot]
        if e < 0:
            head[slot] = deferred
            deferred = -1
            b += 1
            idle += 1
            if idle > ring:
                b = _least_bucket(head, enode, enext, g, hs, inv, plane, cols, levels,
                                  gr, gc, gl, mode)  # fmt: skip
                idle = 0
            continue
        head[slot] = enext[e]
        u = enode[e]
        if stamp[u] == done:
            enext[e] = free
            free = e
            live -= 1
            continue
        ur = u // plane
        uc = u - ur * plane
        ul = 0
        if levels > 1:  # no second division on a 2D grid
            ul = uc % levels
            uc //= levels
        gu = g[u]
        # Once some key went past the ring: is this entry of a later turn of it?
        if wrapped and int((gu + hs * _grid_distance(ur - gr, uc - gc, ul - gl, mode)) * inv) > b:
            enext[e] = deferred  # back into its slot after this turn
            deferred = e
            continue
        enext[e] = free
        free = e
        live -= 1
        idle = 0
        stamp[u] = done
        expansions += 1
        if u == goal:
            found = True
            break
        rim = ur == 0 or uc == 0 or ur == rows - 1 or uc == cols - 1
        if levels > 1:
            rim = rim or ul == 0 or ul == levels - 1
        cu = cost[u] if mode == COST_MEAN_LENGTH else 0.0
        for k in range(nn):
            if rim:
                vr = ur + dr[k]
                vc = uc + dc[k]
                vl = ul + dl[k]
                if vr < 0 or vr >= rows or vc < 0 or vc >= cols or vl < 0 or vl >= levels:
                    continue
            v = u + off[k]
            sv = stamp[v]
            if sv == done:
                continue
            cv = cost[v]
            if not np.isfinite(cv):
                continue
            ng = gu + (cu + cv) * step[k]
            if sv == seen and ng >= g[v]:
                continue
            g[v] = ng
            parent[v] = u
            stamp[v] = seen
            key = ng
            if hs > 0.0:
                key += hs * _grid_distance(ur + dr[k] - gr, uc + dc[k] - gc, ul + dl[k] - gl, mode)
            if free >= 0:
                e = free
                free = enext[e]
            else:
                if used == enode.shape[0]:
                    enode = _grown(enode, used)
                    enext = _grown(enext, used)
                e = used
                used += 1
            bi = int(key * inv)
            if bi - b >= ring:
                wrapped = True
            s = bi % ring
            enode[e] = v
            enext[e] = head[s]
            head[s] = e
            live += 1
    return found, expansions


@njit(cache=True)
def _grown(a: np.ndarray, used: int) -> np.ndarray:
    out = np.empty(2 * used, dtype=a.dtype)
    out[:used] = a[:used]
    return out


@njit(cache=True)
def _least_bucket(
    head: np.ndarray,
    enode: np.ndarray,
    enext: np.ndarray,
    g: np.ndarray,
    hs: float,
    inv: float,
    plane: int,
    cols: int,
    levels: int,
    gr: int,
    gc: int,
    gl: int,
    mode: int,
) -> int:
    """The least bucket of any listed entry (after a whole ring of empty buckets)."""
    least = np.inf
    for s in range(head.shape[0]):
        e = head[s]
        while e >= 0:
            u = enode[e]
            d = _grid_distance(u // plane - gr, (u // levels) % cols - gc, u % levels - gl, mode)
            least = min(least, g[u] + hs * d)
            e = enext[e]
    return int(least * inv)


def edge_cost_bounds(cost: npt.NDArray[np.floating], mode: int, cell: float) -> tuple[float, float]:
    """``(least, most)`` of :func:`grid_search_ws` for the flat per-cell ``cost``: ``least``
    exact (it makes the queue exact), ``most`` from a sample of about 65k cells (it only sizes
    the bucket ring; a key beyond the ring waits in its slot).

    Raises ValueError when a usable cell's cost is not positive (the bucket queue needs every
    edge to cost something; scikit-image accepts zero costs, pyastar2d requires >= 1).
    """
    low = float(np.min(cost))
    if np.isnan(low):
        low = float(np.nanmin(cost))
    if not np.isfinite(low) and low > 0.0:
        return 1.0, 1.0  # nothing to search: every cell is blocked
    if low <= 0.0:
        raise ValueError(f"cell costs must be positive (least cost {low:g})")
    sample = cost[:: max(1, cost.shape[0] // 65536)]
    sample = sample[np.isfinite(sample)]
    high = float(sample.max()) if sample.size else low
    return (low * cell if mode == COST_MEAN_LENGTH else low), max(high, low)


def cost_search(
    cost: npt.NDArray[np.float64],
    start: tuple[int, ...],
    goal: tuple[int, ...] | None,
    mode: int,
    ws_g: np.ndarray,
    ws_parent: np.ndarray,
    ws_stamp: np.ndarray,
    gen: int,
    *,
    heuristic: bool = True,
    cell: float = 1.0,
) -> tuple[bool, int]:
    """Search the 2D ``(rows, cols)`` or 3D ``(rows, cols, levels)`` per-cell ``cost`` from the
    cell ``start`` to ``goal`` (None: every reachable cell) in a workspace of at least
    ``cost.size`` nodes (:class:`agpipe.planning.graph.Workspace` arrays and its next
    generation). Node ``i`` of the workspace is the cell ``np.unravel_index(i, cost.shape)``.
    Returns ``(found, expansions)``.
    """
    if cost.ndim not in (2, 3):
        raise ValueError(f"cost must be 2D or 3D, got {cost.ndim} dimensions")
    shape = cost.shape + (1,) * (3 - cost.ndim)
    flat = np.ascontiguousarray(cost).ravel()
    if flat.dtype not in (np.float32, np.float64):
        flat = flat.astype(np.float64)  # float32 stays: the kernel adds in float64 anyway
    least, most = edge_cost_bounds(flat, mode, cell)
    s = int(np.ravel_multi_index(start, cost.shape))
    t = -1 if goal is None else int(np.ravel_multi_index(goal, cost.shape))
    share = HEURISTIC_SHARE if heuristic else 0.0
    return grid_search_ws(
        flat, shape[0], shape[1], shape[2], s, t, mode, share, least, most, cell,
        ws_g, ws_parent, ws_stamp, gen,
    )  # fmt: skip
