"""Cost fields for switching-point optimisation: one Dijkstra gives the energy to or from many
cells.

The fitness of a candidate switching point needs the energy of the whole path through it. With
the path split at the candidate, that is a cost-to-come from the previous anchor plus a
cost-to-go to the next one; each is one Dijkstra over the planner's graph (same edges, same
affine energy), after which one evaluation is a few array look-ups.

* :func:`ground_field`: the drive graph, read from a drive-edge table (``table[u*8 + k]`` is the
  energy in joules of the edge from cell ``u`` in direction ``k`` of :data:`DR8`/:data:`DC8`,
  ``-1`` when the M-index rejects it, NaN when there is no edge; see
  :func:`agpipe.planning.edges.drive_edge_table`). Forward: energy from ``source`` to every cell;
  reverse: energy from every cell to ``source``. The turn limit is not applied (it depends on
  the incoming edge, so it is not a property of a cell); callers that need it check the
  reconstructed path.
* :func:`flight_field`: the flight levels only (no ground nodes, no take-off or landing edges),
  forward or reverse, 26-connected as in :func:`agpipe.planning.kernels.layered_search`. Flight
  node ``j`` is ``cell*levels + level``, at altitude ``base[cell] + clearance + level*dz``.

Both stop early once every node marked in ``targets`` is settled (``n_targets`` of them; 0 runs
to exhaustion), so a field is only as large as the candidates need. ``link`` holds the
predecessor (forward) or the successor towards ``source`` (reverse) of each reached node, -1 at
the source and where unreached. Pure functions: arrays in, arrays out; no I/O, no global state.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from agpipe.planning.drive_search import drive_search_ws
from agpipe.planning.heap import heap_grow, heap_new, heap_pop_min, heap_push, heap_sift_up
from agpipe.planning.neighbours import DC8, DR8, H_ZERO

__all__ = ["DC8", "DR8", "flight_field", "follow_links", "ground_field"]


@njit(cache=True)
def ground_field(
    table: np.ndarray,
    rows: int,
    cols: int,
    source: int,
    reverse: bool,
    targets: np.ndarray,
    n_targets: int,
    max_expansions: int,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Drive energy (J) between ``source`` and every cell; returns ``(dist, link, expansions)``.

    ``reverse=False``: ``dist[v]`` is the least energy from ``source`` to ``v``. ``reverse=True``:
    ``dist[u]`` is the least energy from ``u`` to ``source``. ``inf`` where unreached (cut off by
    the M-index or nodata, or not reached before every target was settled). The search loop is
    :func:`agpipe.planning.drive_search.drive_search_ws` (Dijkstra, forward or reverse).
    """
    n = rows * cols
    g = np.empty(n, dtype=np.float64)
    parent = np.empty(n, dtype=np.int32)
    stamp = np.zeros(n, dtype=np.int32)
    pos = np.empty(n, dtype=np.int32)
    no_landing = np.zeros(n, dtype=np.uint8)  # the kernel reads it per node
    _, _, _, expansions = drive_search_ws(
        table, no_landing, rows, cols, source, -1, H_ZERO, 0.0, max_expansions, reverse,
        targets, n_targets, 0, -1.0, -1, 0.0, (g, parent, stamp, pos), 1,
    )  # fmt: skip
    dist = np.full(n, np.inf)
    link = np.full(n, -1, dtype=np.int64)
    for i in range(n):
        if stamp[i] >= 2:
            dist[i] = g[i]
            link[i] = parent[i]
    return dist, link, expansions


@njit(cache=True)
def flight_field(
    base: np.ndarray,
    rows: int,
    cols: int,
    levels: int,
    cell_m: float,
    clearance_m: float,
    dz_m: float,
    per_m_j: float,
    up_per_m_j: float,
    source: int,
    source_cost_j: float,
    reverse: bool,
    targets: np.ndarray,
    n_targets: int,
    max_expansions: int,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Flight energy (J) between flight node ``source`` and every flight node.

    ``dist`` starts at ``source_cost_j`` at the source (the take-off and climb before it, or the
    descent and landing after it), so a look-up is already the energy of the whole flight. Edge
    energy is ``per_m_j * length + up_per_m_j * max(rise, 0)`` with the rise in the direction
    flown, whichever way the field runs.
    """
    total = rows * cols * levels
    dist = np.full(total, np.inf)
    link = np.full(total, -1, dtype=np.int64)
    closed = np.zeros(total, dtype=np.uint8)
    pos = np.empty(total, dtype=np.int32)
    keys, nodes = heap_new()
    dist[source] = source_cost_j
    heap_sift_up(keys, nodes, pos, 0, source_cost_j, source)
    size = 1
    left = n_targets
    expansions = 0
    while size > 0:
        u = heap_pop_min(keys, nodes, pos, size)
        size -= 1
        if size + 26 > keys.shape[0]:  # room for this expansion's pushes (26 at most)
            keys, nodes = heap_grow(keys, nodes)
        closed[u] = 1
        expansions += 1
        if targets[u]:
            left -= 1
            if n_targets > 0 and left <= 0:
                break
        if expansions > max_expansions:
            break
        ui = u // levels
        uk = u % levels
        ur = ui // cols
        uc = ui % cols
        zu = base[ui] + clearance_m + uk * dz_m
        du = dist[u]
        for dr in range(-1, 2):
            vr = ur + dr
            if vr < 0 or vr >= rows:
                continue
            for dc in range(-1, 2):
                vc = uc + dc
                if vc < 0 or vc >= cols:
                    continue
                vi = vr * cols + vc
                lxy2 = (dr * dr + dc * dc) * cell_m * cell_m
                for dk in range(-1, 2):
                    if dr == 0 and dc == 0 and dk == 0:
                        continue
                    vk = uk + dk
                    if vk < 0 or vk >= levels:
                        continue
                    v = vi * levels + vk
                    if closed[v]:
                        continue
                    zv = base[vi] + clearance_m + vk * dz_m
                    rise = (zu - zv) if reverse else (zv - zu)
                    e = per_m_j * np.sqrt(lxy2 + rise * rise)
                    if rise > 0.0:
                        e += up_per_m_j * rise
                    nd = du + e
                    if nd < dist[v]:
                        fresh = dist[v] == np.inf
                        dist[v] = nd
                        link[v] = u
                        size = heap_push(keys, nodes, pos, size, fresh, nd, v)
    return dist, link, expansions


def follow_links(link: np.ndarray, node: int, source: int) -> np.ndarray:
    """Nodes from ``node`` along ``link`` to the field's ``source`` (both included), as int64.

    On a forward field this is the path reversed (target first); on a reverse field it is the
    path in travel order. Raises ValueError when the chain does not end at ``source`` (an
    unsettled node), so a broken field is never turned into a path.
    """
    out = [int(node)]
    cur = int(node)
    limit = link.shape[0]
    while link[cur] >= 0:
        cur = int(link[cur])
        out.append(cur)
        if len(out) > limit:
            raise ValueError("link chain has a cycle")
    if cur != source:
        raise ValueError(f"node {node} is not connected to the field source {source}")
    return np.asarray(out, dtype=np.int64)
