"""Search kernels: pure numba functions on flat arrays with the 4-ary heap of
:mod:`agpipe.planning.heap`.

Two kernels serve every planner:

* :func:`ground_search_ws`: 8-connected A* (or Dijkstra with ``H_ZERO``) on the ground grid, with
  the M-index edge checks and the paper's take-off decision counter (Algorithm 1).
* :func:`layered_search_ws`: one search over the layered graph of the ground grid plus ``K`` flight
  levels (take-off and landing edges with the transform energy). With admissible heuristic it is
  the exact ``optimal`` planner and the ``air`` baseline; with the trap-escape heuristic (paper
  Algorithm 2: dummy altitude, three stages, SOC rule) it is the flight phase of ``hybrid``.

Node numbering: ground cell ``(r, c)`` is ``r*C + c``; flight node ``(r, c, k)`` is
``N + (r*C + c)*K + k`` with ``N = R*C``. The flight level ``k`` of column ``i`` is at altitude
``base[i] + clearance + k*dz`` (terrain-following levels over the highest terrain of the 3x3
neighbourhood, so every level keeps the clearance).

Edge costs are the affine energy model of :mod:`agpipe.energy.model` plus two optional generic
terms used by the benchmarks against other libraries (mean node cost times length, as
scikit-image's MCP_Geometric; node entering cost, as pyastar2d). Parameters travel in small
float64 arrays indexed by the ``G_*`` and ``F_*`` constants, built by :mod:`agpipe.planning.graph`.

Nothing here does I/O, allocates global state, or prints.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from agpipe.planning.drive_search import drive_search_ws
from agpipe.planning.heap import (
    heap_grow,
    heap_new,
    heap_pop_min,
    heap_relax,
    heap_sift_up,
)
from agpipe.planning.neighbours import (
    DC8,
    DR8,
    H_CHEBYSHEV,
    H_MANHATTAN,
    H_OCTILE,
    H_ZERO,
    h2d_cells,
)

__all__ = [
    "F_ALLOW_DRIVE",
    "F_CLEARANCE",
    "F_CLIMB",
    "F_C_ESCAPE",
    "F_C_LANDING",
    "F_DZ",
    "F_EPSILON",
    "F_H2D_TAKEOFF",
    "F_HMODE",
    "F_H_SCALE",
    "F_LAND_MIN",
    "F_NODE_W",
    "F_PER_M",
    "F_SIZE",
    "F_SOC_REF_J",
    "F_TRANSFORM",
    "F_UP",
    "GROUND_BUDGET",
    "GROUND_GOAL",
    "GROUND_OPEN_EMPTY",
    "GROUND_TAKEOFF",
    "G_CELL",
    "G_COS_TURN",
    "G_HKIND",
    "G_H_SCALE",
    "G_SIZE",
    "G_THRESHOLD",
    "HMODE_ADMISSIBLE",
    "HMODE_TRAP",
    "H_CHEBYSHEV",
    "H_MANHATTAN",
    "H_OCTILE",
    "H_ZERO",
    "LAYER_BUDGET",
    "LAYER_FOUND",
    "LAYER_NONE",
    "ground_search_ws",
    "h2d_cells",
    "layered_search_ws",
    "reconstruct_path",
]

# Ground parameter vector (the edge energies themselves come from the drive-edge table).
G_H_SCALE = 0  # heuristic J per metre
G_HKIND = 1  # H_OCTILE | H_MANHATTAN | H_CHEBYSHEV | H_ZERO
G_THRESHOLD = 2  # take-off decision threshold (0 disables)
G_CELL = 3  # cell size in metres
G_COS_TURN = 4  # cos(max turn); -1 disables the turn check
G_SIZE = 5

# Flight parameter vector (layered search).
F_PER_M = 0  # J per metre of 3D flight
F_UP = 1  # J per metre climbed in flight
F_CLEARANCE = 2  # metres above the flight base for level 0
F_DZ = 3  # metres between levels
F_TRANSFORM = 4  # J per take-off or landing
F_H_SCALE = 5  # heuristic J per metre
F_HMODE = 6  # HMODE_ADMISSIBLE | HMODE_TRAP
F_C_ESCAPE = 7  # metres
F_C_LANDING = 8  # metres
F_EPSILON = 9  # metres
F_SOC_REF_J = 10  # flight energy that forces the landing stage (inf disables)
F_ALLOW_DRIVE = 11  # 1: ground edges allowed
F_H2D_TAKEOFF = 12  # H2D at the take-off node (trap mode progress guard), metres
F_NODE_W = 13  # weight of mean flight-node cost x 3D length (benchmarks)
F_CLIMB = 14  # admissible J per metre the goal is above a node (least climb cost of any edge)
F_LAND_MIN = 15  # admissible J still due from a flight node: the least landing edge
F_SIZE = 16


HMODE_ADMISSIBLE = 0
HMODE_TRAP = 1

GROUND_GOAL = 0
GROUND_TAKEOFF = 1
GROUND_OPEN_EMPTY = 2
GROUND_BUDGET = 3

LAYER_FOUND = 0
LAYER_NONE = 1
LAYER_BUDGET = 2

_SQRT2 = np.sqrt(2.0)
_MOST_PUSHES = 27  # per expansion of the layered graph: 26 flight neighbours + landing
_DR8 = DR8  # module globals: numba freezes them into the compiled kernels
_DC8 = DC8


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
    :mod:`agpipe.planning.edges`) with the take-off decision function.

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
        max_expansions, False, landable, 0,
        int(gp[G_THRESHOLD]), gp[G_COS_TURN], excl_center, excl_radius_cells,
        ws, gen,
    )  # fmt: skip


@njit(cache=True)
def layered_search_ws(
    table: np.ndarray,
    elev: np.ndarray,
    base: np.ndarray,
    takeoff_mask: np.ndarray,
    landing_mask: np.ndarray,
    flight_node_cost: np.ndarray,
    rows: int,
    cols: int,
    levels: int,
    start: int,
    goal: int,
    gp: np.ndarray,
    fp: np.ndarray,
    max_expansions: int,
    ws: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    gen: int,
) -> tuple[int, int, int]:
    """Search the layered ground + flight graph from node ``start``.

    Ground edges come from the drive-edge ``table`` (M-index-rejected edges are simply absent
    here); take-off edges rise from a ground cell in ``takeoff_mask`` to its level 0, landing
    edges descend from level 0 to a cell in ``landing_mask``, each with ``F_TRANSFORM`` joules
    plus the vertical flight energy; flight edges join the 26 neighbours of a flight node.

    With ``fp[F_HMODE] == HMODE_ADMISSIBLE`` it is A* to node ``goal`` with the admissible
    heuristic ``octile distance x F_H_SCALE`` (exact minimum energy). With ``HMODE_TRAP`` it is
    the trap-escape search of the paper (Algorithm 2): the heuristic of a node ``v`` reached from
    ``u`` is ``(H2D(v) + |z_dummy - z(v)|) x F_H_SCALE`` with ``z_dummy`` chosen by the progress
    ``dH = H2D0 - H2D(v)`` (take-off stage ``z(u) + epsilon``, escape stage ``z(u)``, landing
    stage the ground under ``v``), ``H2D0`` the largest H2D popped so far; landing edges are open
    only in the landing stage and only where H2D is below its value at take-off; when the flight
    energy exceeds ``F_SOC_REF_J`` the landing stage is forced and any landable cell may be used.
    The trap search ends at the first ground node popped other than the start (the landing
    point) or at ``goal``.

    Works in the caller's workspace of at least ``N*(K+1)`` entries, with the stamps of
    :func:`ground_search_ws`. Returns ``(status, end_node, expansions)``.
    """
    g, parent, stamp, pos = ws  # the workspace (graph.Workspace.buffers)
    n = rows * cols
    seen = 2 * gen
    done = seen + 1
    keys, nodes = heap_new()
    off = DR8 * cols + DC8  # flat offsets of the 8 neighbours
    cell = gp[G_CELL]
    hkind = int(gp[G_HKIND])
    h_zero = hkind == H_ZERO
    if h_zero:
        hkind = H_OCTILE
    trap = int(fp[F_HMODE]) == HMODE_TRAP
    allow_drive = fp[F_ALLOW_DRIVE] > 0.0
    node_w = fp[F_NODE_W]
    per_m = fp[F_PER_M]
    up = fp[F_UP]
    transform = fp[F_TRANSFORM]
    clearance = fp[F_CLEARANCE]
    dzl = fp[F_DZ]
    goal_i = goal if goal < n else (goal - n) // levels
    grow = goal_i // cols
    gcol = goal_i % cols
    start_i = start if start < n else (start - n) // levels
    z_goal = elev[goal_i] if goal >= 0 else np.nan  # NaN: the climb term stays off
    h2d0 = cell * h2d_cells(start_i // cols - grow, start_i % cols - gcol, hkind)
    g[start] = 0.0
    parent[start] = -1
    stamp[start] = seen
    heap_sift_up(keys, nodes, pos, 0, 0.0, start)
    size = 1
    expansions = 0
    status = LAYER_NONE
    end = -1
    while size > 0:
        u = heap_pop_min(keys, nodes, pos, size)
        size -= 1
        # Room for this expansion's pushes: 8 drive + take-off, or 26 flight + landing.
        if size + _MOST_PUSHES > keys.shape[0]:
            keys, nodes = heap_grow(keys, nodes)
        stamp[u] = done  # decrease-key: a node is in the heap once, popped once
        expansions += 1
        if u == goal or (trap and u < n and u != start):
            status = LAYER_FOUND
            end = u
            break
        if expansions > max_expansions:
            status = LAYER_BUDGET
            end = u
            break
        if u < n:
            ui = u
            uk = -1
            zu = elev[ui]
        else:
            ui = (u - n) // levels
            uk = (u - n) % levels
            zu = base[ui] + clearance + uk * dzl
        ur = ui // cols
        uc = ui % cols
        h2u = cell * h2d_cells(ur - grow, uc - gcol, hkind)
        if h2u > h2d0:
            h2d0 = h2u
        gu = g[u]
        if uk < 0:
            # Ground node: drive edges, then the take-off edge.
            if allow_drive:
                row = ui * 8
                for k in range(8):
                    e = table[row + k]
                    if not e >= 0.0:  # no edge, or rejected by the M-index
                        continue
                    v = ui + off[k]
                    sv = stamp[v]
                    if sv == done:
                        continue
                    ng = gu + e
                    if sv != seen or ng < g[v]:
                        h2v = cell * h2d_cells(ur + _DR8[k] - grow, uc + _DC8[k] - gcol, hkind)
                        hv = _ground_h(h2v, elev[v], z_goal, h_zero, fp)
                        size = heap_relax(
                            g, parent, stamp, keys, nodes, pos, size, seen, sv != seen,
                            v, u, ng, hv,
                        )  # fmt: skip
            if takeoff_mask[ui]:
                v = n + ui * levels
                sv = stamp[v]
                if sv != done:
                    zv = base[ui] + clearance
                    lift = zv - zu
                    ng = gu + transform + per_m * lift + up * lift
                    if sv != seen or ng < g[v]:
                        hv = _flight_h(
                            h2u, zv, elev[ui], base[ui], zu, ng, h2d0, z_goal, trap, h_zero, fp
                        )
                        size = heap_relax(
                            g, parent, stamp, keys, nodes, pos, size, seen, sv != seen, v, u, ng, hv
                        )
            continue
        # Flight node: 26 neighbours, then the landing edge from level 0.
        k_lo = uk - 1 if uk > 0 else 0
        k_hi = uk + 1 if uk + 1 < levels else levels - 1
        for dr in range(-1, 2):
            vr = ur + dr
            if vr < 0 or vr >= rows:
                continue
            for dc in range(-1, 2):
                vc = uc + dc
                if vc < 0 or vc >= cols:
                    continue
                vi = vr * cols + vc
                lxy2 = (dr * dr + dc * dc) * cell * cell
                zbase = base[vi] + clearance
                vrow = n + vi * levels
                h2v = -1.0
                for vk in range(k_lo, k_hi + 1):
                    v = vrow + vk
                    sv = stamp[v]
                    if v == u or sv == done:
                        continue
                    zv = zbase + vk * dzl
                    dz = zv - zu
                    length = np.sqrt(lxy2 + dz * dz)
                    e = per_m * length
                    if dz > 0.0:
                        e += up * dz
                    if node_w != 0.0:
                        e += (
                            node_w
                            * 0.5
                            * (flight_node_cost[u - n] + flight_node_cost[v - n])
                            * length
                        )
                    ng = gu + e
                    if sv != seen or ng < g[v]:
                        if h2v < 0.0:  # once per column, when a node of it improves
                            h2v = cell * h2d_cells(vr - grow, vc - gcol, hkind)
                        hv = _flight_h(
                            h2v, zv, elev[vi], base[vi], zu, ng, h2d0, z_goal, trap, h_zero, fp
                        )
                        size = heap_relax(
                            g, parent, stamp, keys, nodes, pos, size, seen, sv != seen, v, u, ng, hv
                        )
        if uk == 0 and landing_mask[ui] and stamp[ui] != done:
            allowed = True
            if trap:
                forced = gu > fp[F_SOC_REF_J]
                landing_stage = (h2d0 - h2u) >= fp[F_C_LANDING]
                progress = h2u < fp[F_H2D_TAKEOFF]
                allowed = forced or (landing_stage and progress)
            if allowed:
                drop = zu - elev[ui]
                ng = gu + transform + per_m * drop
                sl = stamp[ui]
                if sl != seen or ng < g[ui]:
                    hv = _ground_h(h2u, elev[ui], z_goal, h_zero, fp)
                    size = heap_relax(
                        g, parent, stamp, keys, nodes, pos, size, seen, sl != seen,
                        ui, u, ng, hv,
                    )  # fmt: skip
    return status, end, expansions


@njit(inline="always")
def _ground_h(h2: float, z: float, z_goal: float, h_zero: bool, fp: np.ndarray) -> float:
    """The admissible heuristic of a ground node at altitude ``z``, ``h2`` metres from the goal:
    the least energy per metre times ``h2`` and the least climb to the goal's altitude (0 for
    Dijkstra)."""
    if h_zero:
        return 0.0
    hv = fp[F_H_SCALE] * h2
    if fp[F_CLIMB] > 0.0 and z_goal > z:
        hv += fp[F_CLIMB] * (z_goal - z)
    return hv


@njit(inline="always")
def _flight_h(
    h2v: float, zv: float, ground_v: float, base_v: float, z_curr: float, energy_used: float,
    h2d0: float, z_goal: float, trap: bool, h_zero: bool, fp: np.ndarray,
) -> float:  # fmt: skip
    """The heuristic of a flight node at altitude ``zv``, ``h2v`` metres from the goal: the
    trap-escape one (:func:`_trap_h`), none (Dijkstra), or the admissible one (the least energy
    per metre, the least landing still due, and the least climb to the goal's altitude)."""
    if trap:
        return _trap_h(h2v, h2d0, z_curr, zv, ground_v, base_v, energy_used, fp)
    if h_zero:
        return 0.0
    hv = fp[F_H_SCALE] * h2v + fp[F_LAND_MIN]
    if fp[F_CLIMB] > 0.0 and z_goal > zv:
        hv += fp[F_CLIMB] * (z_goal - zv)
    return hv


@njit(cache=True)
def _trap_h(
    h2v: float,
    h2d0: float,
    z_curr: float,
    zv: float,
    ground_v: float,
    base_v: float,
    energy_used: float,
    fp: np.ndarray,
) -> float:
    """Trap-escape heuristic (paper Algorithm 2) of a flight node at altitude ``zv``."""
    dh = h2d0 - h2v
    if energy_used > fp[F_SOC_REF_J] or dh >= fp[F_C_LANDING]:
        z_dummy = ground_v if not np.isnan(ground_v) else base_v
    elif dh < fp[F_C_ESCAPE]:
        z_dummy = z_curr + fp[F_EPSILON]
    else:
        z_dummy = z_curr
    return fp[F_H_SCALE] * (h2v + abs(z_dummy - zv))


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
