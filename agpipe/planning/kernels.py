"""Search kernels: pure numba functions on flat arrays with a binary heap.

Two kernels serve every planner:

* :func:`ground_search`: 8-connected A* (or Dijkstra with ``H_ZERO``) on the ground grid, with the
  M-index edge checks and the paper's take-off decision counter (Algorithm 1).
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
from agpipe.planning.heap import HEAP_START, heap_grow, heap_sift_up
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
    "ground_search",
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
_TIE = 1e-12  # tie-break towards larger g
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
    g: np.ndarray,
    parent: np.ndarray,
    stamp: np.ndarray,
    pos: np.ndarray,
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
    hkind = int(gp[G_HKIND]) if goal >= 0 else H_ZERO
    hscale = gp[G_H_SCALE] * gp[G_CELL]
    cos_turn = gp[G_COS_TURN]
    threshold = int(gp[G_THRESHOLD])
    if threshold <= 0 and cos_turn <= -1.0:
        # Neither the counter nor the turn limit: the plain loop (same result, faster).
        return drive_search_ws(
            table,
            landable,
            rows,
            cols,
            start,
            goal,
            hkind,
            hscale,
            max_expansions,
            False,
            landable,
            0,
            g,
            parent,
            stamp,
            pos,
            gen,
        )
    seen = 2 * gen
    done = seen + 1
    keys = np.empty(HEAP_START, dtype=np.float64)
    nodes = np.empty(HEAP_START, dtype=np.int32)
    off = np.empty(8, dtype=np.int64)
    for k in range(8):
        off[k] = _DR8[k] * cols + _DC8[k]
    grow = goal // cols if goal >= 0 else 0
    gcol = goal % cols if goal >= 0 else 0
    er = excl_center // cols if excl_center >= 0 else -1
    ec = excl_center % cols if excl_center >= 0 else -1
    ex2 = excl_radius_cells * excl_radius_cells
    g[start] = 0.0
    parent[start] = -1
    stamp[start] = seen
    h0 = hscale * h2d_cells(start // cols - grow, start % cols - gcol, hkind)
    heap_sift_up(keys, nodes, pos, 0, h0, start)
    size = 1
    count = 0
    expansions = 0
    best_landable = -1
    best_h = np.inf
    status = GROUND_OPEN_EMPTY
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
        stamp[u] = done  # decrease-key: a node is in the heap once, popped once
        expansions += 1
        if u == goal:
            status = GROUND_GOAL
            end = u
            break
        if expansions > max_expansions:
            status = GROUND_BUDGET
            end = u
            break
        ur = u // cols
        uc = u % cols
        if landable[u]:
            hu = h2d_cells(ur - grow, uc - gcol, H_OCTILE)
            if hu < best_h:
                best_h = hu
                best_landable = u
        armed = threshold > 0 and (er < 0 or (ur - er) ** 2 + (uc - ec) ** 2 > ex2)
        pu = parent[u]
        check_turn = cos_turn > -1.0 and pu >= 0
        pdr = 0
        pdc = 0
        if check_turn:
            pdr = ur - pu // cols
            pdc = uc - pu % cols
        gu = g[u]
        row = u * 8
        triggered = False
        for k in range(8):
            e = table[row + k]
            if not e >= -1.0:  # NaN: no edge
                continue
            v = u + off[k]
            sv = stamp[v]
            if sv == done:
                continue
            if e >= 0.0 and check_turn:
                dr = _DR8[k]
                dc = _DC8[k]
                dot = pdr * dr + pdc * dc
                lens = np.sqrt(float(pdr * pdr + pdc * pdc) * float(dr * dr + dc * dc))
                if dot < cos_turn * lens - 1e-9:
                    e = -1.0
            if e < 0.0:
                count += 1
                if armed and count > threshold:
                    triggered = True
                    break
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
                hv = hscale * h2d_cells(ur + _DR8[k] - grow, uc + _DC8[k] - gcol, hkind)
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
            count = 0
        if triggered:
            status = GROUND_TAKEOFF
            end = u
            break
    return status, end, best_landable, expansions


@njit(cache=True)
def ground_search(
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
) -> tuple[int, int, int, np.ndarray, np.ndarray, int]:
    """:func:`ground_search_ws` in a fresh workspace; returns
    ``(status, end_node, best_landable, g, parent, expansions)`` with ``g`` the cost to come
    (inf where unreached)."""
    n = rows * cols
    g = np.empty(n)
    parent = np.empty(n, dtype=np.int64)
    stamp = np.zeros(n, dtype=np.int64)
    pos = np.empty(n, dtype=np.int64)
    status, end, best, expansions = ground_search_ws(
        table,
        landable,
        rows,
        cols,
        start,
        goal,
        gp,
        excl_center,
        excl_radius_cells,
        max_expansions,
        g,
        parent,
        stamp,
        pos,
        1,
    )
    for i in range(n):
        if stamp[i] < 2:
            g[i] = np.inf
            parent[i] = -1
    return status, end, best, g, parent, expansions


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
    g: np.ndarray,
    parent: np.ndarray,
    stamp: np.ndarray,
    pos: np.ndarray,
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
    n = rows * cols
    seen = 2 * gen
    done = seen + 1
    keys = np.empty(HEAP_START, dtype=np.float64)
    nodes = np.empty(HEAP_START, dtype=np.int32)
    off = np.empty(8, dtype=np.int64)
    for k in range(8):
        off[k] = _DR8[k] * cols + _DC8[k]
    cell = gp[G_CELL]
    hkind = int(gp[G_HKIND])
    h_zero = hkind == H_ZERO
    if h_zero:
        hkind = H_OCTILE
    hscale = fp[F_H_SCALE]
    climb = fp[F_CLIMB]
    land_min = fp[F_LAND_MIN]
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
                        g[v] = ng
                        parent[v] = u
                        stamp[v] = seen
                        hv = 0.0
                        if not h_zero:
                            hv = (
                                hscale
                                * cell
                                * h2d_cells(ur + _DR8[k] - grow, uc + _DC8[k] - gcol, hkind)
                            )
                            if climb > 0.0 and z_goal > elev[v]:
                                hv += climb * (z_goal - elev[v])
                        if sv != seen:
                            if size == keys.shape[0]:
                                keys, nodes = heap_grow(keys, nodes)
                            i = size
                            size += 1
                        else:
                            i = pos[v]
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
            if takeoff_mask[ui]:
                v = n + ui * levels
                sv = stamp[v]
                if sv != done:
                    zv = base[ui] + clearance
                    lift = zv - zu
                    ng = gu + transform + per_m * lift + up * lift
                    if sv != seen or ng < g[v]:
                        g[v] = ng
                        parent[v] = u
                        stamp[v] = seen
                        hv = 0.0
                        if trap:
                            hv = _trap_h(h2u, h2d0, zu, zv, elev[ui], base[ui], ng, fp)
                        elif not h_zero:
                            hv = hscale * h2u + land_min
                            if climb > 0.0 and z_goal > zv:
                                hv += climb * (z_goal - zv)
                        if sv != seen:
                            if size == keys.shape[0]:
                                keys, nodes = heap_grow(keys, nodes)
                            i = size
                            size += 1
                        else:
                            i = pos[v]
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
                        g[v] = ng
                        parent[v] = u
                        stamp[v] = seen
                        if h2v < 0.0:
                            h2v = cell * h2d_cells(vr - grow, vc - gcol, hkind)
                        hv = 0.0
                        if trap:
                            hv = _trap_h(h2v, h2d0, zu, zv, elev[vi], base[vi], ng, fp)
                        elif not h_zero:
                            hv = hscale * h2v + land_min
                            if climb > 0.0 and z_goal > zv:
                                hv += climb * (z_goal - zv)
                        if sv != seen:
                            if size == keys.shape[0]:
                                keys, nodes = heap_grow(keys, nodes)
                            i = size
                            size += 1
                        else:
                            i = pos[v]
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
                    g[ui] = ng
                    parent[ui] = u
                    stamp[ui] = seen
                    hv = 0.0
                    if not h_zero:
                        hv = hscale * h2u
                        if climb > 0.0 and z_goal > elev[ui]:
                            hv += climb * (z_goal - elev[ui])
                    if sl != seen:
                        if size == keys.shape[0]:
                            keys, nodes = heap_grow(keys, nodes)
                        i = size
                        size += 1
                    else:
                        i = pos[ui]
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
                    nodes[i] = ui
                    pos[ui] = i
    return status, end, expansions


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
