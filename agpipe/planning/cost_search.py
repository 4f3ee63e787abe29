"""Grid search on per-cell costs, edge costs computed on the fly (no 8-per-cell edge table).

The kernel of the search family for cost surfaces given per cell, as other libraries define
them: ``COST_MEAN_LENGTH`` is scikit-image's ``MCP_Geometric`` (edge ``u -> v`` costs
``0.5*(c[u] + c[v])`` times the step length in cells) and ``COST_ENTER`` is pyastar2d's (entering
``v`` costs ``c[v]``, straight and diagonal alike). A cell with a NaN or infinite cost is
blocked. Reading one float per cell instead of eight table entries cuts the memory traffic of a
search by about 8x; only cells on the grid's rim pay the bounds checks.

Same heap, neighbour order, tie-break and workspace protocol as
:func:`agpipe.planning.drive_search.drive_search_ws`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from agpipe.planning.heap import HEAP_START, heap_grow, heap_sift_up
from agpipe.planning.neighbours import DC8, DR8, H_ZERO, h2d_cells

__all__ = ["COST_ENTER", "COST_MEAN_LENGTH", "cost_search_ws"]

COST_MEAN_LENGTH = 0
COST_ENTER = 1

_TIE = 1e-12
_LEN8 = np.where((DR8 != 0) & (DC8 != 0), np.sqrt(2.0), 1.0)


@njit(cache=True)
def cost_search_ws(
    cost: np.ndarray,
    rows: int,
    cols: int,
    start: int,
    goal: int,
    mode: int,
    hkind: int,
    hscale: float,
    cell: float,
    g: np.ndarray,
    parent: np.ndarray,
    stamp: np.ndarray,
    pos: np.ndarray,
    gen: int,
) -> tuple[bool, int]:
    """A* (``hkind = H_ZERO``: Dijkstra) from ``start`` to ``goal`` (-1: every reachable cell)
    on the flat row-major ``cost`` of a ``rows x cols`` grid with cells ``cell`` long.

    The heuristic is ``hscale`` times the grid distance ``hkind`` in cells; it is admissible
    when ``hscale`` is at most the least edge cost per cell of length (``cell * min(cost)`` for
    ``COST_MEAN_LENGTH``, ``min(cost)`` with Chebyshev distance for ``COST_ENTER``). Returns
    ``(found, expansions)``; ``g`` holds the costs to come and ``parent`` the predecessors of
    the cells reached (``stamp >= 2*gen``).
    """
    seen = 2 * gen
    done = seen + 1
    keys = np.empty(HEAP_START, dtype=np.float64)
    nodes = np.empty(HEAP_START, dtype=np.int32)
    off = np.empty(8, dtype=np.int64)
    step = np.empty(8, dtype=np.float64)
    for k in range(8):
        off[k] = DR8[k] * cols + DC8[k]
        step[k] = _LEN8[k] * cell * 0.5 if mode == COST_MEAN_LENGTH else 1.0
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
    expansions = 0
    found = False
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
            found = True
            break
        ur = u // cols
        uc = u % cols
        rim = ur == 0 or uc == 0 or ur == rows - 1 or uc == cols - 1
        gu = g[u]
        cu = cost[u] if mode == COST_MEAN_LENGTH else 0.0
        for k in range(8):
            if rim:
                vr = ur + DR8[k]
                vc = uc + DC8[k]
                if vr < 0 or vr >= rows or vc < 0 or vc >= cols:
                    continue
            v = u + off[k]
            sv = stamp[v]
            if sv == done:
                continue
            cv = cost[v]
            if not np.isfinite(cv):
                continue
            ng = gu + (cu + cv) * step[k]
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
    return found, expansions
