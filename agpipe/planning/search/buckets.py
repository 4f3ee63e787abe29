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

State: ``heads`` (one entry index per bucket, -1 empty; absolute bucket numbers from the
start's key, grown when a key goes past the end), ``entry`` and ``link`` (the entries; grown
once per expansion, as the heap is, so a push never replaces an array), and ``meta`` (int64:
the current bucket, the free list, the entries used, the highest bucket pushed).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "HEURISTIC_SHARE",
    "bucket_grown",
    "bucket_new",
    "bucket_pop",
    "bucket_relax",
    "bucket_room",
    "bucket_width",
]

HEURISTIC_SHARE = 0.99  # a: the share of the heuristic an A* on buckets keeps
_SAFETY = 1.0 - 1e-9  # a width just below the bound, against the rounding of the keys
_CURRENT = 0
_FREE = 1
_USED = 2
_TOP = 3
_START = 1 << 12


@njit(inline="always")
def bucket_width(least_edge: float, share: float) -> float:
    """``1 / W`` for edges of at least ``least_edge`` and a key ``g + share*h``."""
    return 1.0 / ((1.0 - share) * least_edge * _SAFETY)


@njit(inline="always")
def bucket_new(
    on: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """An empty queue (one-slot arrays when ``on`` is False: the loop runs on the heap)."""
    size = _START if on else 1
    heads = np.full(size, -1, dtype=np.int32)
    entry = np.empty(size, dtype=np.int32)
    link = np.empty(size, dtype=np.int32)
    meta = np.zeros(4, dtype=np.int64)
    meta[_FREE] = -1
    return heads, entry, link, meta


@njit(cache=True)
def bucket_room(
    entry: np.ndarray, link: np.ndarray, meta: np.ndarray, pushes: int
) -> tuple[np.ndarray, np.ndarray]:
    """The entry arrays with room for ``pushes`` more entries (doubled when short)."""
    used = meta[_USED]
    if used + pushes <= entry.shape[0]:
        return entry, link
    size = 2 * entry.shape[0] + pushes
    ne = np.empty(size, dtype=np.int32)
    nl = np.empty(size, dtype=np.int32)
    ne[:used] = entry[:used]
    nl[:used] = link[:used]
    return ne, nl


@njit(inline="always")
def bucket_pop(heads: np.ndarray, entry: np.ndarray, link: np.ndarray, meta: np.ndarray) -> int:
    """The node of an entry of the lowest non-empty bucket (-1: the queue is empty)."""
    b = meta[_CURRENT]
    top = meta[_TOP]
    while b <= top:
        e = heads[b]
        if e >= 0:
            heads[b] = link[e]
            link[e] = meta[_FREE]
            meta[_FREE] = e
            meta[_CURRENT] = b
            return int(entry[e])
        b += 1
    meta[_CURRENT] = b
    return -1


@njit(inline="always")
def _push(
    heads: np.ndarray, entry: np.ndarray, link: np.ndarray, meta: np.ndarray, v: int, b: int
) -> None:
    e = meta[_FREE]
    if e >= 0:
        meta[_FREE] = link[e]
    else:
        e = meta[_USED]
        meta[_USED] = e + 1
    entry[e] = v
    link[e] = heads[b]
    heads[b] = e
    if b > meta[_TOP]:
        meta[_TOP] = b


@njit(inline="always")
def bucket_relax(
    g: np.ndarray, parent: np.ndarray, stamp: np.ndarray, heads: np.ndarray, entry: np.ndarray,
    link: np.ndarray, meta: np.ndarray, seen: int, v: int, u: int, cost: float, key: float,
    key0: float, inv_width: float,
) -> int:  # fmt: skip
    """Record the better cost ``cost`` of ``v`` reached from ``u`` (as :func:`heap_relax`
    does) and push ``v`` into the bucket of ``key``. Returns -1, or the bucket when it lies
    past ``heads`` (the caller then calls :func:`bucket_grown`)."""
    g[v] = cost
    parent[v] = u
    stamp[v] = seen
    b = int((key - key0) * inv_width)
    if b < 0:  # a key below the start's by rounding
        b = 0
    if b >= heads.shape[0]:
        return b
    _push(heads, entry, link, meta, v, b)
    return -1


@njit(cache=True)
def bucket_grown(
    heads: np.ndarray, entry: np.ndarray, link: np.ndarray, meta: np.ndarray, v: int, b: int
) -> np.ndarray:
    """``heads`` long enough for bucket ``b``, with ``v`` pushed there."""
    size = heads.shape[0]
    while size <= b:
        size *= 2
    out = np.full(size, -1, dtype=np.int32)
    out[: heads.shape[0]] = heads
    _push(out, entry, link, meta, v, b)
    return out
