"""The drive-graph search: 8-connected A* or Dijkstra on a drive-edge table, forward or
reverse, with the paper's take-off decision counter and the turn limit when they are armed.

It is the one ground search loop: :func:`ground_search_ws` (every planner's ground searches, the
benchmarks) and :func:`agpipe.planning.search.fields.ground_field` (the cost fields) run it. The
counter's bookkeeping costs 0-5 % of the loop's time on the 1000x1000 benchmark of
``benchmarks/bench_search.py`` (armed with a threshold never reached, against not armed, same
run).

Workspace protocol (:class:`agpipe.planning.graph.Workspace`): ``stamp >= 2*gen`` marks a node
reached in this search, ``== 2*gen + 1`` settled; ``g``, ``parent`` and ``pos`` are meaningful
only there, so no array is cleared between searches. ``gen`` must grow from search to search on
the same workspace.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from agpipe.planning.search.buckets import (
    HEURISTIC_SHARE,
    bucket_heads,
    bucket_index,
    bucket_new,
    bucket_pop,
    bucket_room,
    bucket_width,
)
from agpipe.planning.search.heap import heap_grow, heap_new, heap_pop_min, heap_relax, heap_sift_up
from agpipe.planning.search.neighbours import DC8, DR8, h2d_cells
from agpipe.planning.search.params import (
    G_CELL,
    G_COS_TURN,
    G_H_SCALE,
    G_HKIND,
    G_LEAST_EDGE,
    G_THRESHOLD,
    GROUND_BUDGET,
    GROUND_GOAL,
    GROUND_OPEN_EMPTY,
    GROUND_TAKEOFF,
    GROUND_TARGETS,
    H_OCTILE,
    H_ZERO,
)

__all__ = ["drive_search_ws", "ground_search_ws", "reconstruct_path"]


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
    least_edge: float,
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
    like :func:`ground_search_ws`.

    Forward: ``g[v]`` is the least cost from ``start`` to ``v`` along table edges, ``parent`` the
    predecessor. ``reverse=True``: ``g[u]`` is the least cost from ``u`` to ``start`` (the edge
    driven is ``v -> u``, direction ``7 - k``), ``parent`` the successor towards ``start``.
    Edges with a negative or NaN entry are absent. The heuristic is ``hscale`` (cost per cell)
    times the grid distance ``hkind`` to ``goal``.

    ``least_edge > 0`` (the caller's bound on every edge's cost) runs the search on the bucket
    queue of :mod:`agpipe.planning.search.buckets` (exact; an A* keeps
    :data:`~agpipe.planning.search.buckets.HEURISTIC_SHARE` of its heuristic) unless the
    take-off counter or the turn limit is armed (they depend on the order of expansion, so
    those searches stay on the heap); ``0`` runs it on the heap.

    The paper's take-off decision (``threshold > 0``): a counter of consecutive rejected edges
    (table entry -1, or a turn sharper than ``acos(cos_turn)`` from the move into the node when
    ``cos_turn > -1``; nodata, off-grid and closed neighbours are not evaluations) is kept
    across expansions and reset whenever a neighbour is recorded with a better cost; when it
    passes ``threshold`` while a node is expanded, the search stops there with
    ``GROUND_TAKEOFF``. It is not armed within ``excl_radius_cells`` of ``excl_center``.
    """
    g, parent, stamp, pos = ws  # the workspace (graph.Workspace.buffers)
    seen = 2 * gen
    done = seen + 1
    off = DR8 * cols + DC8  # flat offsets of the 8 neighbours
    if goal < 0:
        hkind = H_ZERO
    bucket = least_edge > 0.0 and threshold <= 0 and not cos_turn > -1.0
    keys, nodes = heap_new()
    heads, entry, link = bucket_new(bucket, start)
    cur, top, free, used = 0, 0, -1, 1
    share = 0.0
    if bucket and hkind != H_ZERO:
        share = HEURISTIC_SHARE
        hscale *= share
    inv_width = bucket_width(least_edge, share) if bucket else 0.0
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
    if not bucket:
        heap_sift_up(keys, nodes, pos, 0, h0, start)
    size = 1
    left = n_targets
    expansions = 0
    best_landable = -1
    best_h = np.inf
    status = GROUND_OPEN_EMPTY
    end = -1
    while size > 0:
        if bucket:
            u, cur, free = bucket_pop(heads, entry, link, cur, top, free)
            if u < 0:
                break
            if stamp[u] == done:  # an older entry of a node improved since
                continue
            if used + 8 > entry.shape[0]:  # room for this expansion's pushes (8 at most)
                entry, link = bucket_room(entry, link, used, 8)
        else:
            u = heap_pop_min(keys, nodes, pos, size)
            size -= 1
            if size + 8 > keys.shape[0]:  # room for this expansion's pushes (8 at most)
                keys, nodes = heap_grow(keys, nodes)
        stamp[u] = done
        expansions += 1
        if u == goal:
            status = GROUND_GOAL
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
                status = GROUND_TARGETS
                end = u
                break
        if expansions > max_expansions:
            status = GROUND_BUDGET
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
            if bucket:
                # bucket_relax written out: as a call it costs this loop a fifth of its time.
                g[v] = ng
                parent[v] = u
                stamp[v] = seen
                b = bucket_index(ng + hv, h0, inv_width)
                if b >= heads.shape[0]:
                    heads = bucket_heads(heads, b)
                slot = free
                if slot >= 0:
                    free = link[slot]
                else:
                    slot = used
                    used += 1
                entry[slot] = v
                link[slot] = heads[b]
                heads[b] = slot
                if b > top:
                    top = b
            else:
                size = heap_relax(
                    g, parent, stamp, keys, nodes, pos, size, seen, sv != seen,
                    v, u, ng, hv,
                )  # fmt: skip
            count = 0
        if triggered:
            status = GROUND_TAKEOFF
            end = u
            break
    return status, end, best_landable, expansions


@njit(cache=True)
def ground_search_ws(
    table: np.ndarray,
    landable: np.ndarray,
    rows: int,
    cols: int,
    start: int,
    goal: int,
    gp: np.ndarray,
    excl_center: int,
    excl_radius_cells: float,
    max_expansions: int,
    ws: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    gen: int,
) -> tuple[int, int, int, int]:
    """8-connected A* from ``start`` to ``goal`` on the drive-edge ``table`` (see
    :mod:`agpipe.planning.search.edges`) with the take-off decision function.

    Works in the caller's workspace ``g``/``parent``/``stamp`` (at least ``rows*cols`` long):
    a node was reached in this search when ``stamp >= 2*gen`` (closed when ``== 2*gen + 1``),
    ``pos`` is the heap index of each open node;
    ``g`` and ``parent`` are meaningful only there, so no array is cleared between searches.
    ``gen`` must grow from search to search on the same workspace.

    Returns ``(status, end_node, best_landable, expansions)``. ``status`` is
    ``GROUND_GOAL`` (end_node is the goal), ``GROUND_TAKEOFF`` (the counter of consecutive
    M-index rejections exceeded the threshold while expanding end_node), ``GROUND_OPEN_EMPTY``
    or ``GROUND_BUDGET``. ``best_landable`` is the closed landable node nearest the goal by
    octile distance (-1 if none). ``parent`` is the predecessor of each reached node (-1 for
    the start). ``goal = -1`` searches everything (a cost-to-come field).

    The counter is kept across expansions: +1 for each neighbour evaluation the M-index rejects
    (table entry -1, or the turn limit; nodata and off-grid neighbours are not evaluations, nor
    are closed ones), reset to 0 whenever a neighbour is recorded (pushed with a better cost).
    It is not armed while expanding nodes within ``excl_radius_cells`` of ``excl_center``.
    Ties in f are broken towards larger g (deeper nodes), which changes no cost by more than a
    relative 1e-12.
    """
    return drive_search_ws(
        table, landable, rows, cols, start, goal,
        int(gp[G_HKIND]) if goal >= 0 else H_ZERO, gp[G_H_SCALE] * gp[G_CELL],
        gp[G_LEAST_EDGE], max_expansions, False, landable, 0,
        int(gp[G_THRESHOLD]), gp[G_COS_TURN], excl_center, excl_radius_cells,
        ws, gen,
    )  # fmt: skip


@njit(cache=True)
def reconstruct_path(parent: np.ndarray, end: int) -> np.ndarray:
    """Nodes from the search start to ``end`` following ``parent`` (start has parent -1)."""
    count = 0
    node = end
    while node >= 0:
        count += 1
        node = parent[node]
    out = np.empty(count, dtype=np.int64)
    node = end
    for i in range(count - 1, -1, -1):
        out[i] = node
        node = parent[node]
    return out
