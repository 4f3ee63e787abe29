"""The layered loop: one search over the ground grid plus ``K`` flight levels (numba), with the
4-ary heap of :mod:`agpipe.planning.search.heap`.

Every layered search runs :func:`layered_search_ws`: the exact ``optimal`` planner and the
``air`` baseline (admissible heuristic), the flight phases of ``hybrid`` and ``hybrid-energy``
(the paper's trap-escape heuristic, Algorithm 2: dummy altitude, three stages, SOC rule), and the
flight cost fields of switching-point optimisation
(:func:`agpipe.planning.search.fields.flight_field`: a forward or reverse Dijkstra on the flight
levels alone, from a source with a cost, until its targets are settled).

Node numbering: ground cell ``(r, c)`` is ``r*C + c``; flight node ``(r, c, k)`` is
``N + (r*C + c)*K + k`` with ``N = R*C``. The flight level ``k`` of column ``i`` is at altitude
``base[i] + clearance + k*dz`` (terrain-following levels over the highest terrain of the 3x3
neighbourhood, so every level keeps the clearance). Edges: the drive-edge table's on the ground
(:mod:`agpipe.planning.search.edges`), the 26 flight neighbours of the one neighbour table
(:data:`agpipe.planning.search.neighbours.DR9`), a take-off edge up and a landing edge down each
column. Flight, take-off and landing edges are priced by the energy model's one affine formula
(:func:`agpipe.planning.search.energy.edge_energy_nb`, the flight coefficients ``F_STEP``,
``F_PER_M``, ``F_UP``, ``F_DOWN``), plus ``F_TRANSFORM`` per take-off or landing and an optional
generic term used by the benchmarks against scikit-image's 3D MCP (mean node cost times length).
Parameters travel in small float64 vectors indexed by the constants of
:mod:`agpipe.planning.search.params`, built by :mod:`agpipe.planning.graph`.

Nothing here does I/O, allocates global state, or prints.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from agpipe.planning.search.buckets import (
    bucket_heads,
    bucket_index,
    bucket_new,
    bucket_pop,
    bucket_relax,
    bucket_room,
    bucket_width,
)
from agpipe.planning.search.energy import edge_energy_nb
from agpipe.planning.search.heap import heap_grow, heap_new, heap_pop_min, heap_relax, heap_sift_up
from agpipe.planning.search.neighbours import DC8, DC9, DR8, DR9, h2d_cells
from agpipe.planning.search.params import (
    F_ALLOW_DRIVE,
    F_C_ESCAPE,
    F_C_LANDING,
    F_CLEARANCE,
    F_CLIMB,
    F_DOWN,
    F_DZ,
    F_EPSILON,
    F_H2D_TAKEOFF,
    F_H_SCALE,
    F_HMODE,
    F_LAND_MIN,
    F_LEAST_EDGE,
    F_NODE_W,
    F_PER_M,
    F_SOC_REF_J,
    F_STEP,
    F_TRANSFORM,
    F_UP,
    G_CELL,
    G_HKIND,
    H_OCTILE,
    H_ZERO,
    HMODE_TRAP,
    LAYER_BUDGET,
    LAYER_FOUND,
    LAYER_NONE,
    LAYER_TARGETS,
)

__all__ = ["layered_search_ws"]

_MOST_PUSHES = 27  # per expansion of the layered graph: 26 flight neighbours + landing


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
    reverse: bool,
    targets: np.ndarray,
    n_targets: int,
    source_cost: float,
    max_expansions: int,
    ws: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    gen: int,
) -> tuple[int, int, int]:
    """Search the layered ground + flight graph from node ``start``, which costs
    ``source_cost``.

    Ground edges come from the drive-edge ``table`` (M-index-rejected edges are simply absent
    here); take-off edges rise from a ground cell in ``takeoff_mask`` to its level 0, landing
    edges descend from level 0 to a cell in ``landing_mask``, each with ``F_TRANSFORM`` joules
    plus the vertical flight energy; flight edges join the 26 neighbours of a flight node.

    Forward (``reverse=False``): ``g[v]`` is the least energy from ``start`` to ``v`` and
    ``parent`` the predecessor. Reverse: ``g[u]`` is the least energy from ``u`` to ``start``
    (every edge is taken against its direction and priced in the direction flown or driven) and
    ``parent`` the successor towards ``start``; a reverse search is a Dijkstra (no heuristic,
    no trap-escape stages).

    With ``fp[F_HMODE] == HMODE_ADMISSIBLE`` it is A* to node ``goal`` (``-1``: none) with the
    admissible heuristic ``octile distance x F_H_SCALE`` (exact minimum energy; ``H_ZERO`` in
    ``gp``: Dijkstra). With ``HMODE_TRAP`` it is the trap-escape search of the paper (Algorithm
    2): the heuristic of a node ``v`` reached from ``u`` is ``(H2D(v) + |z_dummy - z(v)|) x
    F_H_SCALE`` with ``z_dummy`` chosen by the progress ``dH = H2D0 - H2D(v)`` (take-off stage
    ``z(u) + epsilon``, escape stage ``z(u)``, landing stage the ground under ``v``), ``H2D0`` the
    largest H2D popped so far; landing edges are open only in the landing stage and only where
    H2D is below its value at take-off; when the flight energy exceeds ``F_SOC_REF_J`` the
    landing stage is forced and any landable cell may be used. The trap search ends at the
    first ground node popped other than the start (the landing point) or at ``goal``.

    A Dijkstra (``H_ZERO``, or reverse) with ``fp[F_LEAST_EDGE] > 0`` (the caller's bound on
    every edge's cost) runs on the bucket queue of :mod:`agpipe.planning.search.buckets`
    (exact, costs equal to the heap's to rounding); everything else on the heap.

    The search also stops once every node with ``targets[node]`` is settled (``n_targets > 0``;
    status ``LAYER_TARGETS``) or more than ``max_expansions`` nodes were settled
    (``LAYER_BUDGET``). Works in the caller's workspace of at least ``N*(K+1)`` entries, with
    the stamps of :func:`agpipe.planning.search.ground.ground_search_ws`. Returns ``(status,
    end_node, expansions)``.
    """
    g, parent, stamp, pos = ws  # the workspace (graph.Workspace.buffers)
    n = rows * cols
    seen = 2 * gen
    done = seen + 1
    keys, nodes = heap_new()
    off = DR8 * cols + DC8  # flat offsets of the 8 neighbours
    cell = gp[G_CELL]
    hkind = int(gp[G_HKIND])
    h_zero = hkind == H_ZERO or reverse
    if hkind == H_ZERO:
        hkind = H_OCTILE
    trap = int(fp[F_HMODE]) == HMODE_TRAP and not reverse
    allow_drive = fp[F_ALLOW_DRIVE] > 0.0
    node_w = fp[F_NODE_W]
    f_step = fp[F_STEP]
    per_m = fp[F_PER_M]
    up = fp[F_UP]
    down = fp[F_DOWN]
    transform = fp[F_TRANSFORM]
    clearance = fp[F_CLEARANCE]
    dzl = fp[F_DZ]
    goal_i = goal if goal < n else (goal - n) // levels
    grow = goal_i // cols
    gcol = goal_i % cols
    start_i = start if start < n else (start - n) // levels
    z_goal = elev[goal_i] if goal >= 0 else np.nan  # NaN: the climb term stays off
    h2d0 = cell * h2d_cells(start_i // cols - grow, start_i % cols - gcol, hkind)
    g[start] = source_cost
    parent[start] = -1
    stamp[start] = seen
    # A Dijkstra whose every edge costs at least F_LEAST_EDGE > 0 runs on the bucket queue.
    bucket = h_zero and not trap and fp[F_LEAST_EDGE] > 0.0
    heads, entry, link = bucket_new(bucket, start)
    cur, top, free, used = 0, 0, -1, 1
    inv_width = bucket_width(fp[F_LEAST_EDGE], 0.0) if bucket else 0.0
    if not bucket:
        heap_sift_up(keys, nodes, pos, 0, source_cost, start)
    size = 1
    left = n_targets
    expansions = 0
    status = LAYER_NONE
    end = -1
    while size > 0:
        # Room for this expansion's pushes: 8 drive + take-off, or 26 flight + landing.
        if bucket:
            u, cur, free = bucket_pop(heads, entry, link, cur, top, free)
            if u < 0:
                break
            if stamp[u] == done:  # an older entry of a node improved since
                continue
            if used + _MOST_PUSHES > entry.shape[0]:
                entry, link = bucket_room(entry, link, used, _MOST_PUSHES)
        else:
            u = heap_pop_min(keys, nodes, pos, size)
            size -= 1
            if size + _MOST_PUSHES > keys.shape[0]:
                keys, nodes = heap_grow(keys, nodes)
        stamp[u] = done  # decrease-key: a node is in the heap once, popped once
        expansions += 1
        if u == goal or (trap and u < n and u != start):
            status = LAYER_FOUND
            end = u
            break
        if n_targets > 0 and targets[u]:
            left -= 1
            if left <= 0:
                status = LAYER_TARGETS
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
            # Ground node: drive edges, then the edge up the column (forward: the take-off;
            # reverse: the landing that arrives here).
            if allow_drive:
                row = ui * 8
                for k in range(8):
                    e = table[row + k]
                    if reverse and e >= -1.0:  # a neighbour there: its edge back to u
                        e = table[(ui + off[k]) * 8 + 7 - k]
                    if not e >= 0.0:  # no edge, or rejected by the M-index
                        continue
                    v = ui + off[k]
                    sv = stamp[v]
                    if sv == done:
                        continue
                    ng = gu + e
                    if sv != seen or ng < g[v]:
                        hv = 0.0
                        if not h_zero:
                            h2v = cell * h2d_cells(ur + DR8[k] - grow, uc + DC8[k] - gcol, hkind)
                            hv = _ground_h(h2v, elev[v], z_goal, fp)
                        if bucket:
                            b = bucket_index(ng, source_cost, inv_width)
                            if b >= heads.shape[0]:
                                heads = bucket_heads(heads, b)
                            free, used, top = bucket_relax(
                                g,
                                parent,
                                stamp,
                                heads,
                                entry,
                                link,
                                free,
                                used,
                                top,
                                seen,
                                v,
                                u,
                                ng,
                                b,
                            )
                        else:
                            size = heap_relax(
                                g, parent, stamp, keys, nodes, pos, size, seen, sv != seen,
                                v, u, ng, hv,
                            )  # fmt: skip
            if landing_mask[ui] if reverse else takeoff_mask[ui]:
                v = n + ui * levels
                sv = stamp[v]
                if sv != done:
                    zv = base[ui] + clearance
                    lift = zv - zu
                    if reverse:  # the landing from level 0 down to this cell
                        e = edge_energy_nb(f_step, per_m, up, down, lift, -lift, 1.0)
                    else:
                        e = edge_energy_nb(f_step, per_m, up, down, lift, lift, 1.0)
                    ng = gu + transform + e
                    if sv != seen or ng < g[v]:
                        hv = _flight_h(
                            h2u, zv, elev[ui], base[ui], zu, ng, h2d0, z_goal, trap, h_zero, fp
                        )
                        if bucket:
                            b = bucket_index(ng, source_cost, inv_width)
                            if b >= heads.shape[0]:
                                heads = bucket_heads(heads, b)
                            free, used, top = bucket_relax(
                                g,
                                parent,
                                stamp,
                                heads,
                                entry,
                                link,
                                free,
                                used,
                                top,
                                seen,
                                v,
                                u,
                                ng,
                                b,
                            )
                        else:
                            size = heap_relax(
                                g, parent, stamp, keys, nodes, pos, size, seen, sv != seen,
                                v, u, ng, hv,
                            )  # fmt: skip
            continue
        # Flight node: the 26 neighbours of the 9 columns, then the edge down from level 0.
        k_lo = uk - 1 if uk > 0 else 0
        k_hi = uk + 1 if uk + 1 < levels else levels - 1
        for j in range(9):
            vr = ur + DR9[j]
            vc = uc + DC9[j]
            if vr < 0 or vr >= rows or vc < 0 or vc >= cols:
                continue
            vi = vr * cols + vc
            lxy2 = (DR9[j] * DR9[j] + DC9[j] * DC9[j]) * cell * cell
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
                rise = -dz if reverse else dz  # in the direction flown
                e = edge_energy_nb(f_step, per_m, up, down, length, rise, 1.0)
                if node_w != 0.0:
                    e += node_w * 0.5 * (flight_node_cost[u - n] + flight_node_cost[v - n]) * length
                ng = gu + e
                if sv != seen or ng < g[v]:
                    if h2v < 0.0:  # once per column, when a node of it improves
                        h2v = cell * h2d_cells(vr - grow, vc - gcol, hkind)
                    hv = _flight_h(
                        h2v, zv, elev[vi], base[vi], zu, ng, h2d0, z_goal, trap, h_zero, fp
                    )
                    if bucket:  # bucket_relax written out on the hot path (a call costs more)
                        g[v] = ng
                        parent[v] = u
                        stamp[v] = seen
                        b = bucket_index(ng, source_cost, inv_width)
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
        if uk == 0 and (takeoff_mask[ui] if reverse else landing_mask[ui]) and stamp[ui] != done:
            allowed = True
            if trap:
                forced = gu > fp[F_SOC_REF_J]
                landing_stage = (h2d0 - h2u) >= fp[F_C_LANDING]
                progress = h2u < fp[F_H2D_TAKEOFF]
                allowed = forced or (landing_stage and progress)
            if allowed:
                drop = zu - elev[ui]
                if reverse:  # the take-off from this cell up to level 0
                    e = edge_energy_nb(f_step, per_m, up, down, drop, drop, 1.0)
                else:
                    e = edge_energy_nb(f_step, per_m, up, down, drop, -drop, 1.0)
                ng = gu + transform + e
                sl = stamp[ui]
                if sl != seen or ng < g[ui]:
                    hv = 0.0 if h_zero else _ground_h(h2u, elev[ui], z_goal, fp)
                    if bucket:
                        b = bucket_index(ng, source_cost, inv_width)
                        if b >= heads.shape[0]:
                            heads = bucket_heads(heads, b)
                        free, used, top = bucket_relax(
                            g,
                            parent,
                            stamp,
                            heads,
                            entry,
                            link,
                            free,
                            used,
                            top,
                            seen,
                            ui,
                            u,
                            ng,
                            b,
                        )
                    else:
                        size = heap_relax(
                            g, parent, stamp, keys, nodes, pos, size, seen, sl != seen,
                            ui, u, ng, hv,
                        )  # fmt: skip
    return status, end, expansions


@njit(inline="always")
def _ground_h(h2: float, z: float, z_goal: float, fp: np.ndarray) -> float:
    """The admissible heuristic of a ground node at altitude ``z``, ``h2`` metres from the goal:
    the least energy per metre times ``h2`` and the least climb to the goal's altitude."""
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
