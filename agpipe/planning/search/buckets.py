"""The bucket queue of the searches whose every edge costs at least a known positive amount.

Dial's / Dinitz's queue: nodes are kept in buckets of width ``W`` of their key, and a node of
the lowest bucket cannot be improved by any other open node when every edge raises the key by at
least ``W``, so it is final when taken, in any order. With the least edge cost ``L > 0`` that
holds for Dijkstra (key ``g``, ``W = L``) and for A* with a consistent heuristic ``h`` if the key
is ``g + a*h`` with ``a < 1`` (along any edge the key rises by ``c - a*(h(u) - h(v)) >= (1 - a)
c``, so ``W = (1 - a) L``; :data:`HEURISTIC_SHARE` is ``a``). The loops take this queue instead
of the heap when the caller gives them ``L > 0`` and nothing else depends on the order of
expansion (no take-off counter, no turn limit, no trap-escape stages); costs are the heap's, to
rounding. Pushes and pops are O(1): an entry is an int32 node and an int32 link, a bucket the
head of its list (last in, first out). A node improved again is pushed again; its older entry
is skipped when popped (the node is settled by then).

State: the arrays ``heads`` (one entry index per bucket, -1 empty; absolute bucket numbers from
the start's key, grown by :func:`bucket_heads` when a key goes past the end), ``entry`` and
``link`` (the entries; grown by :func:`bucket_room` once per expansion, as the heap is, so a
push never replaces an array), and four ints the loop keeps in its own variables (in memory
they cost the loop a fifth of its time): the current bucket ``cur``, the highest bucket pushed
``top``, the free list ``free`` and the entries used ``used``. :func:`bucket_new` gives the
start's entry in bucket 0.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "HEURISTIC_SHARE",
    "bucket_heads",
    "bucket_index",
    "bucket_new",
    "bucket_pop",
    "bucket_relax",
    "bucket_room",
    "bucket_width",
]

HEURISTIC_SHARE = 0.99  # a: the share of the heuristic an A* on buckets keeps
_SAFETY = 1.0 - 1e-9  # a width just below the bound, against the rounding of the keys
_START = 1 << 12


@njit(inline="always")
def bucket_width(least_edge: float, share: float) -> float:
    """``1 / W`` for edges of at least ``least_edge`` and a key ``g + share*h``."""
    return 1.0 / ((1.0 - share) * least_edge * _SAFETY)


@njit(inline="always")
def bucket_new(on: bool, start: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(heads, entry, link)`` of a queue holding ``start`` in bucket 0 (``cur = top = 0``,
    ``free = -1``, ``used = 1``); one-slot arrays when ``on`` is False (the loop runs on the
    heap)."""
    size = _START if on else 1
    heads = np.full(size, -1, dtype=np.int32)
    entry = np.empty(size, dtype=np.int32)
    link = np.empty(size, dtype=np.int32)
    heads[0] = 0
    entry[0] = start
    link[0] = -1
    return heads, entry, link


@njit(cache=True)
def bucket_room(
    entry: np.ndarray, link: np.ndarray, used: int, pushes: int
) -> tuple[np.ndarray, np.ndarray]:
    """The entry arrays with room for ``pushes`` more entries (call it when
    ``used + pushes > entry.shape[0]``)."""
    size = 2 * entry.shape[0] + pushes
    ne = np.empty(size, dtype=np.int32)
    nl = np.empty(size, dtype=np.int32)
    for i in range(used):  # a loop: a slice assignment compiles numba's shape-error message
        ne[i] = entry[i]
        nl[i] = link[i]
    return ne, nl


@njit(cache=True)
def bucket_heads(heads: np.ndarray, b: int) -> np.ndarray:
    """``heads`` long enough for bucket ``b`` (call it when ``b >= heads.shape[0]``)."""
    size = heads.shape[0]
    while size <= b:
        size *= 2
    out = np.full(size, -1, dtype=np.int32)
    for i in range(heads.shape[0]):
        out[i] = heads[i]
    return out


@njit(inline="always")
def bucket_pop(
    heads: np.ndarray, entry: np.ndarray, link: np.ndarray, cur: int, top: int, free: int
) -> tuple[int, int, int]:
    """``(node, cur, free)``: the node of an entry of the lowest non-empty bucket from ``cur``
    on (-1: the queue is empty), that bucket, and the free list with the entry on it."""
    while cur <= top:
        e = heads[cur]
        if e >= 0:
            heads[cur] = link[e]
            link[e] = free
            return int(entry[e]), cur, int(e)
        cur += 1
    return -1, cur, free


@njit(inline="always")
def bucket_index(key: float, key0: float, inv_width: float) -> int:
    """The bucket of ``key`` in a queue whose start had the key ``key0``."""
    b = int((key - key0) * inv_width)
    return b if b > 0 else 0  # a key below the start's by rounding: bucket 0


@njit(inline="always")
def bucket_relax(
    g: np.ndarray, parent: np.ndarray, stamp: np.ndarray, heads: np.ndarray, entry: np.ndarray,
    link: np.ndarray, free: int, used: int, top: int, seen: int, v: int, u: int, cost: float,
    b: int,
) -> tuple[int, int, int]:  # fmt: skip
    """Record the better cost ``cost`` of ``v`` reached from ``u`` (as
    :func:`~agpipe.planning.search.heap.heap_relax` does) and push ``v`` into bucket ``b``
    (``heads`` long enough, room for the entry); returns ``(free, used, top)``."""
    g[v] = cost
    parent[v] = u
    stamp[v] = seen
    e = free
    if e >= 0:
        free = int(link[e])
    else:
        e = used
        used += 1
    entry[e] = v
    link[e] = heads[b]
    heads[b] = e
    return free, used, (b if b > top else top)
