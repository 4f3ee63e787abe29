"""The plain drive-graph search: 8-connected A* or Dijkstra on a drive-edge table, forward or
reverse, without the take-off counter or the turn limit.

It is the inner loop of :func:`agpipe.planning.kernels.ground_search_ws` when neither is armed
(the ``ground`` and ``optimal`` planners' drive searches, the benchmarks) and of the cost fields
of :mod:`agpipe.planning.fields`: one search loop for both (issue 14). Without the counter's
bookkeeping per neighbour it runs about 1.5x faster than the full kernel (measured on the
1000x1000 benchmark of ``benchmarks/bench_search.py``).

Workspace protocol as in :func:`agpipe.planning.kernels.ground_search_ws`: ``stamp >= 2*gen``
marks a node reached in this search, ``== 2*gen + 1`` settled; ``g``, ``parent`` and ``pos``
are meaningful only there.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from agpipe.planning.heap import HEAP_START, heap_grow, heap_sift_up
from agpipe.planning.neighbours import DC8, DR8, H_OCTILE, H_ZERO, h2d_cells

__all__ = ["DRIVE_BUDGET", "DRIVE_EMPTY", "DRIVE_GOAL", "DRIVE_TARGETS", "drive_search_ws"]

DRIVE_GOAL = 0  # the goal was settled
DRIVE_EMPTY = 2  # the open list ran empty (same codes as kernels.GROUND_*)
DRIVE_BUDGET = 3  # more than max_expansions nodes settled
DRIVE_TARGETS = 4  # every target was settled

_TIE = 1e-12  # tie-break towards larger g, as the other kernels


@njit(cache=True)
def drive_search_ws(
    table: np.ndarray,
    landable: np.ndarray,
    rows: int,
    cols: int,
    start: int,
    goal: int,
    hkind: int,
    hscale: float,
    max_expansions: int,
    reverse: bool,
    targets: np.ndarray,
    n_targets: int,
    g: np.ndarray,
    parent: np.ndarray,
    stamp: np.ndarray,
    pos: np.ndarray,
    gen: int,
) -> tuple[int, int, int, int]:
    """Search from ``start`` until ``goal`` is settled (``goal = -1``: no goal), every node with
    ``targets[node]`` is settled (``n_targets > 0``), the open list is empty or more than
    ``max_expansions`` nodes were settled. Returns ``(status, end, best_landable, expansions)``
    like the full kernel.

    Forward: ``g[v]`` is the least cost from ``start`` to ``v`` along table edges, ``parent`` the
    predecessor. ``reverse=True``: ``g[u]`` is the least cost from ``u`` to ``start`` (the edge
    driven is ``v -> u``, direction ``7 - k``), ``parent`` the successor towards ``start``.
    Edges with a negative or NaN entry are absent. The heuristic is ``hscale`` (cost per cell)
    times the grid distance ``hkind`` to ``goal``.
    """
    seen = 2 * gen
    done = seen + 1
    keys = np.empty(HEAP_START, dtype=np.float64)
    nodes = np.empty(HEAP_START, dtype=np.int32)
    off = np.empty(8, dtype=np.int64)
    for k in range(8):
        off[k] = DR8[k] * cols + DC8[k]
    if goal < 0:
        hkind = H_ZERO
    grow = goal // cols if goal >= 0 else 0
    gcol = goal % cols if goal >= 0 else 0
    g[start] = 0.0
    parent[start] = -1
    stamp[start] = seen
    h0 = hscale * h2d_cells(start // cols - grow, start % cols - gcol, hkind)
    heap_sift_up(keys, nodes, pos, 0, h0, start)
    size = 1
    left = n_targets
    expansions = 0
    best_landable = -1
    best_h = np.inf
    status = DRIVE_EMPTY
    end = -1
    while size > 0:
        u = nodes[0]  # heap_pop_min, inlined by hand (see heap.py)
        size -= 1
        if size > 0:
            hkey = keys[size]
            hnode = nodes[size]
            i = 0
            while True:
                c = 4 * i + 1
                if c >= size:
                    break
                m = c
                km = keys[c]
                for j in range(c + 1, min(c + 4, size)):
                    if keys[j] < km:
                        km = keys[j]
                        m = j
                if km >= hkey:
                    break
                keys[i] = km
                x = nodes[m]
                nodes[i] = x
                pos[x] = i
                i = m
            keys[i] = hkey
            nodes[i] = hnode
            pos[hnode] = i
        stamp[u] = done
        expansions += 1
        if u == goal:
            status = DRIVE_GOAL
            end = u
            break
        ur = u // cols
        uc = u % cols
        if landable[u]:
            hu = h2d_cells(ur - grow, uc - gcol, H_OCTILE)
            if hu < best_h:
                best_h = hu
                best_landable = u
        if n_targets > 0 and targets[u]:
            left -= 1
            if left <= 0:
                status = DRIVE_TARGETS
                end = u
                break
        if expansions > max_expansions:
            status = DRIVE_BUDGET
            end = u
            break
        gu = g[u]
        row = u * 8
        for k in range(8):
            e = table[row + k]
            if reverse:
                if not e >= -1.0:  # NaN: no neighbour there (off the grid or nodata)
                    continue
                e = table[(u + off[k]) * 8 + 7 - k]
            if not e >= 0.0:  # rejected by the M-index (-1) or no edge (NaN)
                continue
            v = u + off[k]
            sv = stamp[v]
            if sv == done:
                continue
            ng = gu + e
            if sv != seen:
                if size == keys.shape[0]:
                    keys, nodes = heap_grow(keys, nodes)
                i = size
                size += 1
            elif ng < g[v]:
                i = pos[v]
            else:
                continue
            g[v] = ng
            parent[v] = u
            stamp[v] = seen
            hv = 0.0
            if hkind != H_ZERO:
                hv = hscale * h2d_cells(ur + DR8[k] - grow, uc + DC8[k] - gcol, hkind)
            hkey = ng + hv - _TIE * ng  # heap_sift_up, inlined by hand (see heap.py)
            while i > 0:
                p = (i - 1) >> 2
                if keys[p] <= hkey:
                    break
                keys[i] = keys[p]
                x = nodes[p]
                nodes[i] = x
                pos[x] = i
                i = p
            keys[i] = hkey
            nodes[i] = v
            pos[v] = i
    return status, end, best_landable, expansions
