"""Memory of a plan, estimated before it is made, and the refusal when it would not fit.

A plan on a ``rows x cols`` DEM with ``K`` flight levels holds, per cell (bytes):

========================  =====  ==================================================
terrain and layers          57   elevation, valid mask, gx, gy, slope, aspect,
                                 roughness, flight base (float64)
planning grid flats          32   elev, gx, gy, base as flat float64 (views where the
                                 layer is already NaN-free and contiguous)
drive-edge table             64   8 float64 edges per cell (one table per robot)
layer temporaries            24   nearest-fill indices and the flight base's filter
                                 (the table and the surface layers are built by numba
                                 passes with no temporaries)
search workspace      20 (K+1)   g float64 + parent, stamp, heap slot int32 per node
                                 of the layered graph (ground + K levels)
========================  =====  ==================================================

so ``177 + 20 (K+1)`` bytes per cell at most: 397 B for the default 10 levels. The workspace is
allocated lazily (untouched pages cost nothing), so a search that explores a fraction of the
grid uses that fraction of it; the estimate counts all of it, as the worst case.
"""

from __future__ import annotations

import os
from pathlib import Path

from agpipe.errors import PlanningError

__all__ = [
    "BYTES_PER_CELL_FIXED",
    "BYTES_PER_NODE",
    "available_memory_bytes",
    "check_plan_fits",
    "plan_memory_bytes",
]

BYTES_PER_CELL_FIXED = 57 + 32 + 64 + 24
BYTES_PER_NODE = 8 + 4 + 4 + 4
MEMORY_ENV = "AGPIPE_MEMORY_LIMIT_GB"  # overrides the memory the check allows (GB)


def plan_memory_bytes(rows: int, cols: int, levels: int) -> int:
    """Peak bytes of a plan on a ``rows x cols`` grid with ``levels`` flight levels (a bound)."""
    cells = int(rows) * int(cols)
    return cells * (BYTES_PER_CELL_FIXED + BYTES_PER_NODE * (int(levels) + 1))


def available_memory_bytes() -> int:
    """Memory a plan may use: ``AGPIPE_MEMORY_LIMIT_GB`` when set, else the smaller of the
    kernel's MemAvailable and the cgroup limit (unknown: no limit)."""
    env = os.environ.get(MEMORY_ENV, "").strip()
    if env:
        try:
            return int(float(env) * 1e9)
        except ValueError as err:
            raise PlanningError(f"{MEMORY_ENV}={env!r} is not a number of GB") from err
    limits = []
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                limits.append(int(line.split()[1]) * 1024)
    except OSError:
        pass
    try:
        text = Path("/sys/fs/cgroup/memory.max").read_text().strip()
        if text.isdigit():
            limits.append(int(text))
    except OSError:
        pass
    return min(limits) if limits else 2**62


def check_plan_fits(rows: int, cols: int, levels: int, source: str) -> None:
    """Raise :class:`PlanningError` naming the memory needed when a plan on the grid would not
    fit in memory (instead of swapping or being killed)."""
    need = plan_memory_bytes(rows, cols, levels)
    have = available_memory_bytes()
    if need > have:
        raise PlanningError(
            f"{source}: a plan on {rows} x {cols} cells with {levels} flight levels needs about "
            f"{need / 1e9:.1f} GB of memory ({BYTES_PER_CELL_FIXED + BYTES_PER_NODE * (levels + 1)}"
            f" bytes per cell) but {have / 1e9:.1f} GB are available; use a coarser --resolution, "
            f"a smaller DEM window, or set {MEMORY_ENV}"
        )
