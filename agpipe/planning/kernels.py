"""Search kernels: pure numba functions on flat arrays with a binary heap.

Two kernels serve every planner:

* :func:`ground_search`: 8-connected A* (or Dijkstra with ``H_ZERO``) on the ground grid, with the
  M-index edge checks and the paper's take-off decision counter (Algorithm 1).
* :func:`layered_search`: one search over the layered graph of the ground grid plus ``K`` flight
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

__all__ = [
    "F_ALLOW_DRIVE",
    "F_CEILING_LEVELS",
    "F_CLEARANCE",
    "F_C_ESCAPE",
    "F_C_LANDING",
    "F_DZ",
    "F_EPSILON",
    "F_H2D_TAKEOFF",
    "F_HMODE",
    "F_H_SCALE",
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
    "G_DIST_W",
    "G_DOWN",
    "G_ENTER_W",
    "G_HKIND",
    "G_H_SCALE",
    "G_MAX_STEP",
    "G_NODE_W",
    "G_PER_M",
    "G_SIZE",
    "G_STEP",
    "G_TAN_PITCH",
    "G_TAN_ROLL",
    "G_THRESHOLD",
    "G_UP",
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
    "h2d_cells",
    "layered_search",
    "reconstruct_path",
]

# Ground parameter vector.
G_STEP = 0  # J per edge (standby per step)
G_PER_M = 1  # J per metre of 3D edge length
G_UP = 2  # J per metre climbed
G_DOWN = 3  # J per metre descended (negative: regeneration); edge energy clamped at 0
G_NODE_W = 4  # weight of mean node cost x horizontal length (MCP_Geometric semantics)
G_ENTER_W = 5  # weight of the entered node's cost (pyastar2d semantics)
G_TAN_PITCH = 6  # tan(max pitch)
G_TAN_ROLL = 7  # tan(max roll)
G_MAX_STEP = 8  # metres
G_COS_TURN = 9  # cos(max turn); -1 disables the turn check
G_H_SCALE = 10  # heuristic J per metre
G_HKIND = 11  # H_OCTILE | H_MANHATTAN | H_CHEBYSHEV | H_ZERO
G_THRESHOLD = 12  # take-off decision threshold (0 disables)
G_CELL = 13  # cell size in metres
G_DIST_W = 14  # extra J per horizontal metre
G_SIZE = 15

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
F_CEILING_LEVELS = 14  # number of levels K (informational; K is passed explicitly)
F_SIZE = 15

H_OCTILE = 0
H_MANHATTAN = 1
H_CHEBYSHEV = 2
H_ZERO = 3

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
_DR8 = np.array([-1, -1, -1, 0, 0, 1, 1, 1], dtype=np.int64)
_DC8 = np.array([-1, 0, 1, -1, 1, -1, 0, 1], dtype=np.int64)


@njit(cache=True)
def _heap_push(
    keys: np.ndarray, vals: np.ndarray, size: int, key: float, val: int
) -> tuple[np.ndarray, np.ndarray, int]:
    if size >= keys.shape[0]:
        nk = np.empty(keys.shape[0] * 2, dtype=np.float64)
        nv = np.empty(vals.shape[0] * 2, dtype=np.int64)
        nk[:size] = keys[:size]
        nv[:size] = vals[:size]
        keys = nk
        vals = nv
    i = size
    while i > 0:
        p = (i - 1) >> 1
        if keys[p] <= key:
            break
        keys[i] = keys[p]
        vals[i] = vals[p]
        i = p
    keys[i] = key
    vals[i] = val
    return keys, vals, size + 1


@njit(cache=True)
def _heap_pop(keys: np.ndarray, vals: np.ndarray, size: int) -> tuple[float, int, int]:
    top_key = keys[0]
    top_val = vals[0]
    size -= 1
    if size > 0:
        key = keys[size]
        val = vals[size]
        i = 0
        while True:
            child = 2 * i + 1
            if child >= size:
                break
            if child + 1 < size and keys[child + 1] < keys[child]:
                child += 1
            if keys[child] >= key:
                break
            keys[i] = keys[child]
            vals[i] = vals[child]
            i = child
        keys[i] = key
        vals[i] = val
    return top_key, top_val, size


@njit(cache=True)
def h2d_cells(dr: float, dc: float, kind: int) -> float:
    """Horizontal grid distance in cells between two cells ``dr`` rows and ``dc`` cols apart."""
    a = abs(dr)
    b = abs(dc)
    if kind == H_OCTILE:
        lo = min(a, b)
        return max(a, b) - lo + _SQRT2 * lo
    if kind == H_MANHATTAN:
        return a + b
    if kind == H_CHEBYSHEV:
        return max(a, b)
    return 0.0


@njit(cache=True)
def _drive_edge(
    elev: np.ndarray,
    gx: np.ndarray,
    gy: np.ndarray,
    u: int,
    v: int,
    dr: int,
    dc: int,
    gp: np.ndarray,
) -> float:
    """Energy of the drive edge u->v, or -1.0 when the M-index rejects it (pitch, roll, step)."""
    zu = elev[u]
    zv = elev[v]
    norm = _SQRT2 if (dr != 0 and dc != 0) else 1.0
    lxy = gp[G_CELL] * norm
    dh = zv - zu
    adh = abs(dh)
    if adh > gp[G_MAX_STEP] or adh > gp[G_TAN_PITCH] * lxy:
        return -1.0
    ux = dc / norm
    uy = -dr / norm
    gxm = 0.5 * (gx[u] + gx[v])
    gym = 0.5 * (gy[u] + gy[v])
    if abs(gxm * uy - gym * ux) > gp[G_TAN_ROLL]:
        return -1.0
    e = gp[G_STEP] + gp[G_PER_M] * np.sqrt(lxy * lxy + dh * dh)
    if dh > 0.0:
        e += gp[G_UP] * dh
    else:
        e -= gp[G_DOWN] * dh
    if e < 0.0:
        e = 0.0
    return e + gp[G_DIST_W] * lxy


@njit(cache=True)
def ground_search(
    elev: np.ndarray,
    gx: np.ndarray,
    gy: np.ndarray,
    node_cost: np.ndarray,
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
    """8-connected A* from ``start`` to ``goal`` with the take-off decision function.

    Returns ``(status, end_node, best_landable, g, parent, expansions)``. ``status`` is
    ``GROUND_GOAL`` (end_node is the goal), ``GROUND_TAKEOFF`` (the counter of consecutive
    M-index rejections exceeded the threshold while expanding end_node), ``GROUND_OPEN_EMPTY``
    or ``GROUND_BUDGET``. ``best_landable`` is the closed landable node nearest the goal by the
    heuristic distance (-1 if none). ``g`` holds costs to come (inf where unreached), ``parent``
    the predecessor of each reached node (-1 for the start).

    The counter is kept across expansions: +1 for each neighbour evaluation the M-index rejects
    (pitch, roll, step or turn; nodata and off-grid neighbours are not evaluations), reset to 0
    whenever a neighbour is recorded (pushed with a better cost). It is not armed while
    expanding nodes within ``excl_radius_cells`` of ``excl_center`` (the last landing point).
    """
    n = rows * cols
    g = np.full(n, np.inf)
    parent = np.full(n, -1, dtype=np.int64)
    closed = np.zeros(n, dtype=np.uint8)
    keys = np.empty(1024, dtype=np.float64)
    vals = np.empty(1024, dtype=np.int64)
    size = 0
    grow = goal // cols
    gcol = goal % cols
    er = excl_center // cols if excl_center >= 0 else -1
    ec = excl_center % cols if excl_center >= 0 else -1
    ex2 = excl_radius_cells * excl_radius_cells
    hkind = int(gp[G_HKIND])
    hscale = gp[G_H_SCALE] * gp[G_CELL]
    node_w = gp[G_NODE_W]
    enter_w = gp[G_ENTER_W]
    cos_turn = gp[G_COS_TURN]
    threshold = int(gp[G_THRESHOLD])
    cell = gp[G_CELL]
    g[start] = 0.0
    sr = start // cols
    sc = start % cols
    keys, vals, size = _heap_push(
        keys, vals, size, hscale * h2d_cells(sr - grow, sc - gcol, hkind), start
    )
    count = 0
    expansions = 0
    best_landable = -1
    best_h = np.inf
    status = GROUND_OPEN_EMPTY
    end = -1
    while size > 0:
        _, u, size = _heap_pop(keys, vals, size)
        if closed[u]:
            continue
        closed[u] = 1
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
        hu = h2d_cells(ur - grow, uc - gcol, H_OCTILE)
        if landable[u] and hu < best_h:
            best_h = hu
            best_landable = u
        armed = threshold > 0 and (er < 0 or (ur - er) ** 2 + (uc - ec) ** 2 > ex2)
        pu = parent[u]
        pdr = 0
        pdc = 0
        if pu >= 0:
            pdr = ur - pu // cols
            pdc = uc - pu % cols
        triggered = False
        for k in range(8):
            dr = _DR8[k]
            dc = _DC8[k]
            vr = ur + dr
            vc = uc + dc
            if vr < 0 or vr >= rows or vc < 0 or vc >= cols:
                continue
            v = vr * cols + vc
            if closed[v] or np.isnan(elev[v]):
                continue
            e = _drive_edge(elev, gx, gy, u, v, dr, dc, gp)
            if e >= 0.0 and pu >= 0 and cos_turn > -1.0:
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
            norm = _SQRT2 if (dr != 0 and dc != 0) else 1.0
            if node_w != 0.0:
                e += node_w * 0.5 * (node_cost[u] + node_cost[v]) * cell * norm
            if enter_w != 0.0:
                e += enter_w * node_cost[v]
            ng = g[u] + e
            if ng < g[v]:
                g[v] = ng
                parent[v] = u
                keys, vals, size = _heap_push(
                    keys, vals, size, ng + hscale * h2d_cells(vr - grow, vc - gcol, hkind), v
                )
                count = 0
        if triggered:
            status = GROUND_TAKEOFF
            end = u
            break
    return status, end, best_landable, g, parent, expansions


@njit(cache=True)
def _flight_z(base: np.ndarray, i: int, k: int, fp: np.ndarray) -> float:
    return base[i] + fp[F_CLEARANCE] + k * fp[F_DZ]


@njit(cache=True)
def layered_search(
    elev: np.ndarray,
    gx: np.ndarray,
    gy: np.ndarray,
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
) -> tuple[int, int, np.ndarray, np.ndarray, int]:
    """Search the layered ground + flight graph from node ``start``.

    With ``fp[F_HMODE] == HMODE_ADMISSIBLE`` it is A* to node ``goal`` with the admissible
    heuristic ``octile distance x F_H_SCALE`` (exact minimum energy). With ``HMODE_TRAP`` it is
    the trap-escape search of the paper (Algorithm 2): the heuristic of a node ``v`` reached from
    ``u`` is ``(H2D(v) + |z_dummy - z(v)|) x F_H_SCALE`` with ``z_dummy`` chosen by the progress
    ``dH = H2D0 - H2D(v)`` (take-off stage ``z(u) + epsilon``, escape stage ``z(u)``, landing
    stage the ground under ``v``), ``H2D0`` the largest H2D popped so far; landing edges are open
    only in the landing stage and only where H2D is below its value at take-off; when the flight
    energy exceeds ``F_SOC_REF_J`` the landing stage is forced and any landable cell may be used.
    The search ends at the first ground node popped other than the start (the landing point) or
    at ``goal``.

    Returns ``(status, end_node, g, parent, expansions)``; ``g`` and ``parent`` cover all
    ``N*(K+1)`` nodes.
    """
    n = rows * cols
    total = n + n * levels
    g = np.full(total, np.inf)
    parent = np.full(total, -1, dtype=np.int64)
    closed = np.zeros(total, dtype=np.uint8)
    keys = np.empty(4096, dtype=np.float64)
    vals = np.empty(4096, dtype=np.int64)
    size = 0
    cell = gp[G_CELL]
    hkind = int(gp[G_HKIND])
    if hkind == H_ZERO:
        hkind = H_OCTILE
    hscale = fp[F_H_SCALE]
    trap = int(fp[F_HMODE]) == HMODE_TRAP
    allow_drive = fp[F_ALLOW_DRIVE] > 0.0
    node_w = fp[F_NODE_W]
    per_m = fp[F_PER_M]
    up = fp[F_UP]
    transform = fp[F_TRANSFORM]
    goal_i = goal if goal < n else (goal - n) // levels
    grow = goal_i // cols
    gcol = goal_i % cols
    h_zero = int(gp[G_HKIND]) == H_ZERO
    start_i = start if start < n else (start - n) // levels
    h2d0 = cell * h2d_cells(start_i // cols - grow, start_i % cols - gcol, hkind)
    g[start] = 0.0
    keys, vals, size = _heap_push(keys, vals, size, 0.0, start)
    expansions = 0
    status = LAYER_NONE
    end = -1
    while size > 0:
        _, u, size = _heap_pop(keys, vals, size)
        if closed[u]:
            continue
        closed[u] = 1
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
            zu = _flight_z(base, ui, uk, fp)
        ur = ui // cols
        uc = ui % cols
        h2u = cell * h2d_cells(ur - grow, uc - gcol, hkind)
        if h2u > h2d0:
            h2d0 = h2u
        gu = g[u]
        # Enumerate successors: (v, cost, horizontal offset) with v's column vi.
        if uk < 0:
            # Ground node: drive edges, then the take-off edge.
            if allow_drive:
                for k8 in range(8):
                    dr = _DR8[k8]
                    dc = _DC8[k8]
                    vr = ur + dr
                    vc = uc + dc
                    if vr < 0 or vr >= rows or vc < 0 or vc >= cols:
                        continue
                    v = vr * cols + vc
                    if closed[v] or np.isnan(elev[v]):
                        continue
                    e = _drive_edge(elev, gx, gy, ui, v, dr, dc, gp)
                    if e < 0.0:
                        continue
                    ng = gu + e
                    if ng < g[v]:
                        g[v] = ng
                        parent[v] = u
                        hv = 0.0
                        if not h_zero:
                            hv = hscale * cell * h2d_cells(vr - grow, vc - gcol, hkind)
                        keys, vals, size = _heap_push(keys, vals, size, ng + hv, v)
            if takeoff_mask[ui]:
                v = n + ui * levels
                if not closed[v]:
                    zv = _flight_z(base, ui, 0, fp)
                    lift = zv - zu
                    ng = gu + transform + per_m * lift + up * lift
                    if ng < g[v]:
                        g[v] = ng
                        parent[v] = u
                        hv = 0.0
                        if trap:
                            hv = _trap_h(h2u, h2d0, zu, zv, elev[ui], base[ui], ng, fp)
                        elif not h_zero:
                            hv = hscale * h2u
                        keys, vals, size = _heap_push(keys, vals, size, ng + hv, v)
            continue
        # Flight node: 26 neighbours, then the landing edge from level 0.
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
                h2v = -1.0
                for dk in range(-1, 2):
                    if dr == 0 and dc == 0 and dk == 0:
                        continue
                    vk = uk + dk
                    if vk < 0 or vk >= levels:
                        continue
                    v = n + vi * levels + vk
                    if closed[v]:
                        continue
                    zv = _flight_z(base, vi, vk, fp)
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
                    if ng < g[v]:
                        g[v] = ng
                        parent[v] = u
                        if h2v < 0.0:
                            h2v = cell * h2d_cells(vr - grow, vc - gcol, hkind)
                        hv = 0.0
                        if trap:
                            hv = _trap_h(h2v, h2d0, zu, zv, elev[vi], base[vi], ng, fp)
                        elif not h_zero:
                            hv = hscale * h2v
                        keys, vals, size = _heap_push(keys, vals, size, ng + hv, v)
        if uk == 0 and landing_mask[ui] and not closed[ui]:
            allowed = True
            if trap:
                forced = gu > fp[F_SOC_REF_J]
                landing_stage = (h2d0 - h2u) >= fp[F_C_LANDING]
                progress = h2u < fp[F_H2D_TAKEOFF]
                allowed = forced or (landing_stage and progress)
            if allowed:
                drop = zu - elev[ui]
                ng = gu + transform + per_m * drop
                if ng < g[ui]:
                    g[ui] = ng
                    parent[ui] = u
                    hv = 0.0
                    if not h_zero:
                        hv = hscale * h2u
                    keys, vals, size = _heap_push(keys, vals, size, ng + hv, ui)
    return status, end, g, parent, expansions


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
