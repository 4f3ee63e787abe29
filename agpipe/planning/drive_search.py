"""The drive-graph search: 8-connected A* or Dijkstra on a drive-edge table, forward or
reverse, with the paper's take-off decision counter and the turn limit when they are armed.

It is the one ground search loop: :func:`agpipe.planning.kernels.ground_search_ws` (every
planner's ground searches, the benchmarks) and the cost fields of :mod:`agpipe.planning.fields`
run it (issue 14). The counter's bookkeeping costs 0-5 % of the loop's time on the 1000x1000
benchmark of ``benchmarks/bench_search.py`` (armed with a threshold never reached, against not
armed, same run).

Workspace protocol as in :func:`agpipe.planning.kernels.ground_search_ws`: ``stamp >= 2*gen``
marks a node reached in this search, ``== 2*gen + 1`` settled; ``g``, ``parent`` and ``pos``
are meaningful only there.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from agpipe.planning.heap import heap_grow, heap_new, heap_pop_min, heap_relax, heap_sift_up
from agpipe.planning.neighbours import DC8, DR8, H_OCTILE, H_ZERO, h2d_cells

__all__ = [
    "DRIVE_BUDGET",
    "DRIVE_EMPTY",
    "DRIVE_GOAL",
    "DRIVE_TAKEOFF",
    "DRIVE_TARGETS",
    "drive_search_ws",
]

DRIVE_GOAL = 0  # the goal was settled
DRIVE_TAKEOFF = 1  # the take-off decision counter passed its threshold (kernels.GROUND_TAKEOFF)
DRIVE_EMPTY = 2  # the open list ran empty (same codes as kernels.GROUND_*)
DRIVE_BUDGET = 3  # more than max_expansions nodes settled
DRIVE_TARGETS = 4  # every target was settled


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
    threshold: int,
    cos_turn: float,
    excl_center: int,
    excl_radius_cells: float,
    ws: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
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

    The paper's take-off decision (``threshold > 0``): a counter of consecutive rejected edges
    (table entry -1, or a turn sharper than ``acos(cos_turn)`` from the move into the node when
    ``cos_turn > -1``; nodata, off-grid and closed neighbours are not evaluations) is kept
    across expansions and reset whenever a neighbour is recorded with a better cost; when it
    passes ``threshold`` while a node is expanded, the search stops there with
    ``DRIVE_TAKEOFF``. It is not armed within ``excl_radius_cells`` of ``excl_center``.
    """
    g, parent, stamp, pos = ws  # the workspace (graph.Workspace.buffers)
    seen = 2 * gen
    done = seen + 1
    keys, nodes = heap_new()
    off = DR8 * cols + DC8  # flat offsets of the 8 neighbours
    if goal < 0:
        hkind = H_ZERO
    grow = goal // cols if goal >= 0 else 0
    gcol = goal % cols if goal >= 0 else 0
    er = excl_center // cols if excl_center >= 0 else -1
    ec = excl_center % cols if excl_center >= 0 else -1
    ex2 = excl_radius_cells * excl_radius_cells
    count = 0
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
        u = heap_pop_min(keys, nodes, pos, size)
        size -= 1
        if size + 8 > keys.shape[0]:  # room for this expansion's pushes (8 at most)
            keys, nodes = heap_grow(keys, nodes)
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
        armed = threshold > 0 and (er < 0 or (ur - er) ** 2 + (uc - ec) ** 2 > ex2)
        pu = parent[u]
        check_turn = cos_turn > -1.0 and pu >= 0
        pdr = ur - pu // cols if check_turn else 0
        pdc = uc - pu % cols if check_turn else 0
        gu = g[u]
        row = u * 8
        triggered = False
        for k in range(8):
            e = table[row + k]
            if reverse:
                if not e >= -1.0:  # NaN: no neighbour there (off the grid or nodata)
                    continue
                e = table[(u + off[k]) * 8 + 7 - k]
            if not e >= -1.0:  # NaN: no edge (off the grid or nodata)
                continue
            v = u + off[k]
            sv = stamp[v]
            if sv == done:
                continue
            if check_turn and e >= 0.0:
                dot = pdr * DR8[k] + pdc * DC8[k]
                lens = np.sqrt(float(pdr * pdr + pdc * pdc) * float(DR8[k] ** 2 + DC8[k] ** 2))
                if dot < cos_turn * lens - 1e-9:
                    e = -1.0
            if e < 0.0:  # rejected by the M-index or the turn limit: one evaluation
                count += 1
                if armed and count > threshold:
                    triggered = True
                    break
                continue
            ng = gu + e
            if sv == seen and ng >= g[v]:
                continue
            hv = 0.0
            if hkind != H_ZERO:
                hv = hscale * h2d_cells(ur + DR8[k] - grow, uc + DC8[k] - gcol, hkind)
            size = heap_relax(
                g, parent, stamp, keys, nodes, pos, size, seen, sv != seen,
                v, u, ng, hv,
            )  # fmt: skip
            count = 0
        if triggered:
            status = DRIVE_TAKEOFF
            end = u
            break
    return status, end, best_landable, expansions
