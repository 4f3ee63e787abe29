"""The priority queue of the energy planners' kernels: a 4-ary min-heap with decrease-key.

(The per-cell-cost grid search, :mod:`agpipe.planning.cost_search`, uses a bucket queue
instead: its edges all cost at least a known positive amount, which drive-energy tables with
regeneration need not.)

Each open node is in the heap once; ``pos[node]`` is its slot, so lowering a node's key moves it
up in place instead of pushing a duplicate, and the heap stays as small as the search frontier.
Four children per slot halve the depth of a binary heap, and the children of a slot share one or
two cache lines, so a pop touches fewer lines (measured 1.6-2.2x faster than the binary heap of
the kernels before, on the benchmarks of ``benchmarks/bench_search.py``).

The sift loops below are the reference; the four hot loops (``kernels.ground_search_ws`` and
``layered_search_ws``, ``drive_search_ws``, ``fields.flight_field``) write them out by hand,
because calling them, even with ``inline="always"``, keeps numba's reference counting of the
heap arrays on every push: measured 1.2x slower on the 1000x1000 drive table of
``bench_search.py`` (0.277 s against 0.231 s, same run; 0.110 s against 0.088 s at low cost
contrast). The functions serve the cold sites and the tests, which check that both orders agree.
Keys are float64 (the exact costs plus the heuristic), nodes and slots int32 (searches stay
below 2**31 nodes).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["HEAP_START", "heap_grow", "heap_pop_min", "heap_sift_up"]

HEAP_START = 4096  # initial slots; doubled when full


@njit(cache=True)
def heap_grow(keys: np.ndarray, nodes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The heap's arrays with twice the slots (contents kept)."""
    size = keys.shape[0]
    nk = np.empty(2 * size, dtype=keys.dtype)
    nn = np.empty(2 * size, dtype=nodes.dtype)
    nk[:size] = keys
    nn[:size] = nodes
    return nk, nn


@njit(inline="always")
def heap_sift_up(
    keys: np.ndarray, nodes: np.ndarray, pos: np.ndarray, i: int, key: float, node: int
) -> None:
    """Put ``node`` with ``key`` at slot ``i`` (a new last slot, or its own slot when its key
    went down) and move it up to its place."""
    while i > 0:
        p = (i - 1) >> 2
        kp = keys[p]
        if kp <= key:
            break
        keys[i] = kp
        x = nodes[p]
        nodes[i] = x
        pos[x] = i
        i = p
    keys[i] = key
    nodes[i] = node
    pos[node] = i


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
            keys[i] = km
            x = nodes[m]
            nodes[i] = x
            pos[x] = i
            i = m
        keys[i] = key
        nodes[i] = node
        pos[node] = i
    return int(top)
