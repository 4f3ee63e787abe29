"""Cost fields for switching-point optimisation: one Dijkstra gives the energy to or from many
cells.

The fitness of a candidate switching point needs the energy of the whole path through it. With
the path split at the candidate, that is a cost-to-come from the previous anchor plus a
cost-to-go to the next one; each is one Dijkstra over the planner's graph (same edges, same
affine energy), after which one evaluation is a few array look-ups.

* :func:`ground_field`: the drive graph, read from a drive-edge table (``table[u*8 + k]`` is the
  energy in joules of the edge from cell ``u`` in direction ``k`` of :data:`DR8`/:data:`DC8`,
  ``-1`` when the M-index rejects it, NaN when there is no edge; see
  :func:`agpipe.planning.search.edges.drive_edge_table`). Forward: energy from ``source`` to
  every cell;
  reverse: energy from every cell to ``source``. The turn limit is not applied (it depends on
  the incoming edge, so it is not a property of a cell); callers that need it check the
  reconstructed path.
* :func:`flight_field`: the flight levels only (no ground nodes, no take-off or landing edges),
  forward or reverse: a reverse (or forward) Dijkstra of the layered loop,
  :func:`agpipe.planning.search.layered.layered_search_ws`. Flight node ``j`` is
  ``cell*levels + level``, at altitude ``base[cell] + clearance + level*dz``.

Both stop early once every node marked in ``targets`` is settled (``n_targets`` of them; 0 runs
to exhaustion), so a field is only as large as the candidates need. ``link`` holds the
predecessor (forward) or the successor towards ``source`` (reverse) of each reached node, -1 at
the source and where unreached. Pure functions: arrays in, arrays out; no I/O, no global state.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from agpipe.planning.search.ground import drive_search_ws
from agpipe.planning.search.layered import layered_search_ws
from agpipe.planning.search.params import (
    F_ALLOW_DRIVE,
    F_DOWN,
    F_DZ,
    F_HMODE,
    F_LEAST_EDGE,
    F_NODE_W,
    F_PER_M,
    F_STEP,
    G_CELL,
    G_COS_TURN,
    G_HKIND,
    G_SIZE,
    H_ZERO,
    HMODE_ADMISSIBLE,
)

__all__ = ["flight_field", "follow_links", "ground_field"]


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
    least_edge: float,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Drive energy (J) between ``source`` and every cell; returns ``(dist, link, expansions)``.

    ``reverse=False``: ``dist[v]`` is the least energy from ``source`` to ``v``. ``reverse=True``:
    ``dist[u]`` is the least energy from ``u`` to ``source``. ``inf`` where unreached (cut off by
    the M-index or nodata, or not reached before every target was settled). The search loop is
    :func:`agpipe.planning.search.ground.drive_search_ws` (Dijkstra, forward or reverse), on
    the bucket queue when ``least_edge > 0`` (no edge of ``table`` costs less:
    :func:`agpipe.planning.search.edges.least_edge`), else on the heap.
    """
    n = rows * cols
    g = np.empty(n, dtype=np.float64)
    parent = np.empty(n, dtype=np.int32)
    stamp = np.zeros(n, dtype=np.int32)
    pos = np.empty(n, dtype=np.int32)
    no_landing = np.zeros(n, dtype=np.uint8)  # the kernel reads it per node
    _, _, _, expansions = drive_search_ws(
        table, no_landing, rows, cols, source, -1, H_ZERO, 0.0, least_edge, max_expansions, reverse,
        targets, n_targets, 0, -1.0, -1, 0.0, (g, parent, stamp, pos), 1,
    )  # fmt: skip
    dist = np.full(n, np.inf)
    link = np.full(n, -1, dtype=np.int64)
    for i in range(n):
        if stamp[i] >= 2:
            dist[i] = g[i]
            link[i] = parent[i]
    return dist, link, expansions


def _read_only(a: np.ndarray) -> np.ndarray:
    """``a`` as a read-only view: the planners pass the grid's read-only arrays, and numba
    compiles one specialisation per writability, so the field passes the same kind."""
    if not a.flags.writeable:
        return a
    view = a.view()
    view.setflags(write=False)
    return view


_NO_TABLE = _read_only(np.empty(0))  # the flight field has no drive edges


def flight_field(
    base: np.ndarray,
    rows: int,
    cols: int,
    levels: int,
    cell_m: float,
    fp: np.ndarray,
    source: int,
    source_cost_j: float,
    reverse: bool,
    targets: np.ndarray,
    n_targets: int,
    max_expansions: int,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Flight energy (J) between flight node ``source`` and every flight node: the layered loop
    (:func:`agpipe.planning.search.layered.layered_search_ws`) as a Dijkstra on the flight levels
    alone (no drive, take-off or landing edges), forward or reverse.

    ``fp`` is the robot's flight parameter vector (:func:`agpipe.planning.graph.flight_params`;
    its clearance, level spacing and flight coefficients are read). ``dist`` starts at
    ``source_cost_j`` at the source (the take-off and climb before it, or the descent and
    landing after it), so a look-up is already the energy of the whole flight. It runs on the
    bucket queue (every flight edge costs at least ``per_m * min(cell, dz)``). Flight node
    ``j`` here is ``cell*levels + level`` (the layered graph's node ``N + j``).

    A Python function around the kernel, called with the same argument types as the planners'
    own layered searches, so the kernel is compiled once (a jitted caller passed literal
    constants and a writable table: a second specialisation, a third of the cold compile).
    """
    n = rows * cols
    total = n * (levels + 1)
    g = np.empty(total, dtype=np.float64)
    parent = np.empty(total, dtype=np.int32)
    stamp = np.zeros(total, dtype=np.int32)
    pos = np.empty(total, dtype=np.int32)
    marks = np.zeros(total, dtype=np.uint8)
    marks[n:] = targets
    no_edges = np.zeros(n, dtype=np.uint8)
    gp = np.zeros(G_SIZE, dtype=np.float64)
    gp[G_CELL] = cell_m
    gp[G_HKIND] = H_ZERO
    gp[G_COS_TURN] = -1.0
    flight = np.array(fp, dtype=np.float64)  # a copy
    flight[F_HMODE] = HMODE_ADMISSIBLE
    flight[F_ALLOW_DRIVE] = 0.0
    flight[F_NODE_W] = 0.0
    if flight[F_STEP] >= 0.0 and flight[F_DOWN] >= 0.0:
        # Every flight edge is at least min(cell, dz) long and pays per_m per metre: the field
        # runs on the bucket queue.
        flight[F_LEAST_EDGE] = flight[F_PER_M] * min(cell_m, flight[F_DZ])
    ground = _read_only(np.ascontiguousarray(base, dtype=np.float64))
    _, _, expansions = layered_search_ws(
        _NO_TABLE, ground, ground, no_edges, no_edges, np.zeros(1), int(rows), int(cols),
        int(levels), int(n + source), -1, gp, flight, bool(reverse), marks, int(n_targets),
        float(source_cost_j), int(max_expansions), (g, parent, stamp, pos), 1,
    )  # fmt: skip
    settled = stamp[n:] >= 2
    dist = np.where(settled, g[n:], np.inf)
    links = parent[n:].astype(np.int64)
    link = np.where(settled & (links >= 0), links - n, -1)
    return dist, link, int(expansions)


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
