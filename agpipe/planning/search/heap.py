"""The priority queue of the energy planners' kernels: a 4-ary min-heap with decrease-key.

(The loops take the bucket queue of :mod:`agpipe.planning.search.buckets` instead where it is
exact: every edge costs at least a known positive amount, which drive-energy tables with
regeneration need not, and nothing depends on the order of expansion.)

Each open node is in the heap once; ``pos[node]`` is its slot, so lowering a node's key moves it
up in place instead of pushing a duplicate, and the heap stays as small as the search frontier.
Four children per slot halve the depth of a binary heap, and the children of a slot share one or
two cache lines, so a pop touches fewer lines (measured 1.6-2.2x faster than the binary heap of
the kernels before, on the benchmarks of ``benchmarks/bench_search.py``).

Every kernel calls these functions (``inline="always"``). A push never reallocates: a kernel
grows the heap once per expansion by its most pushes (8 on the ground, 27 in the layered graph),
so the functions take no array they could replace. That was what made calls slower than the
loops written out by hand before (numba counts references of arrays a call may replace);
measured in one process against those loops: the layered kernel 1.4x faster (120x120x40 voxels,
0.21 s against 0.30 s), the 2D drive-table kernel at cost 1..10 up to 1.1x slower (0.24 s
against 0.22 s, with the take-off counter now in the same loop) and equal at cost 1..1.25.
Keys are float64 (the exact costs plus the heuristic), nodes and slots int32 (searches stay
below 2**31 nodes).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "HEAP_START",
    "TIE",
    "heap_grow",
    "heap_new",
    "heap_pop_min",
    "heap_push",
    "heap_relax",
    "heap_sift_up",
]

HEAP_START = 4096  # initial slots; doubled when full
TIE = 1e-12  # share of the cost taken off a key: ties in f go to the larger cost


@njit(inline="always")
def heap_new() -> tuple[np.ndarray, np.ndarray]:
    """An empty heap's key and node arrays (:data:`HEAP_START` slots)."""
    return np.empty(HEAP_START, dtype=np.float64), np.empty(HEAP_START, dtype=np.int32)


@njit(cache=True)
def heap_grow(keys: np.ndarray, nodes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The heap's arrays with twice the slots (contents kept)."""
    size = keys.shape[0]
    nk = np.empty(2 * size, dtype=keys.dtype)
    nn = np.empty(2 * size, dtype=nodes.dtype)
    for i in range(size):  # a loop, not a slice assignment: that compiles numba's shape-error
        nk[i] = keys[i]  # message formatting (str, unicode concat), seconds of a cold start
        nn[i] = nodes[i]
    return nk, nn


@njit(inline="always")
def _put(
    keys: np.ndarray, nodes: np.ndarray, pos: np.ndarray, i: int, key: float, node: int
) -> None:
    """Slot ``i`` holds ``node`` with ``key``."""
    keys[i] = key
    nodes[i] = node
    pos[node] = i


@njit(inline="always")
def heap_sift_up(
    keys: np.ndarray, nodes: np.ndarray, pos: np.ndarray, i: int, key: float, node: int
) -> None:
    """Put ``node`` with ``key`` at slot ``i`` (a new last slot, or its own slot when its key
    went down) and move it up to its place."""
    while i > 0:
        p = (i - 1) >> 2
        if keys[p] <= key:
            break
        _put(keys, nodes, pos, i, keys[p], nodes[p])
        i = p
    _put(keys, nodes, pos, i, key, node)


@njit(inline="always")
def heap_push(
    keys: np.ndarray, nodes: np.ndarray, pos: np.ndarray, size: int, fresh: bool, key: float,
    node: int,
) -> int:  # fmt: skip
    """Put ``node`` with ``key`` in the heap: a new slot when ``fresh``, else lowered in its own
    slot; returns the heap's new size. The caller made room: a kernel grows the heap once per
    expansion by its most pushes, so a push never reallocates."""
    if fresh:
        heap_sift_up(keys, nodes, pos, size, key, node)
        return size + 1
    heap_sift_up(keys, nodes, pos, pos[node], key, node)
    return size


@njit(inline="always")
def heap_relax(
    g: np.ndarray, parent: np.ndarray, stamp: np.ndarray, keys: np.ndarray, nodes: np.ndarray,
    pos: np.ndarray, size: int, seen: int, fresh: bool, v: int, u: int, cost: float, h: float,
) -> int:  # fmt: skip
    """Record the better cost ``cost`` of ``v`` reached from ``u`` in the search workspace
    (``g``, ``parent``, ``stamp = seen``) and push or lower ``v`` with the key ``cost + h``,
    ties broken towards the larger cost (the deeper node; it changes no cost by more than a
    relative 1e-12): the one way every kernel records an improvement. Returns the heap's new
    size."""
    g[v] = cost
    parent[v] = u
    stamp[v] = seen
    return heap_push(keys, nodes, pos, size, fresh, cost + h - TIE * cost, v)


@njit(inline="always")
def heap_pop_min(keys: np.ndarray, nodes: np.ndarray, pos: np.ndarray, size: int) -> int:
    """Remove the smallest key's node from a heap of ``size`` slots and return it (the caller
    decrements its size)."""
    top = nodes[0]
    last = size - 1
    if last > 0:
        key = keys[last]
        node = nodes[last]
        i = 0
        while True:
            c = 4 * i + 1
            if c >= last:
                break
            m = c
            km = keys[c]
            end = c + 4 if c + 4 < last else last
            for j in range(c + 1, end):
                kj = keys[j]
                if kj < km:
                    km = kj
                    m = j
            if km >= key:
                break
            _put(keys, nodes, pos, i, km, nodes[m])
            i = m
        _put(keys, nodes, pos, i, key, node)
    return int(top)
